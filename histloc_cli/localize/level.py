"""The reported level of an update (``/diagnostics``: OK or WARN) and the rule that made it WARN.

The paper reports a pose; a user also needs to know when not to trust it. Every rule below can only turn
the level from OK to WARN, and each has a name that is written to the log with the level (the diagnostic
key ``warn_reason``) and summed per rule by ``histloc report``, so a reader can see which rule held an
estimate back and for how long. The rules are tried in this order and the first that holds is the reason:

=====================  =================================================================================
``searching``          not tracking: the global search (or no data, ``no_data``)
``position_std``       the belief's largest position std above ``output.unsure_sigma_m``
``challenged``         a far place challenges the track (``gating.challenge_unsure_nats``)
``fit_poor``           the end points fit the map poorly at the estimate (``fit.*unsure_score*``)
``new_track_margin``   a new track has not yet fitted at least as well as every far place
                       (``fit.monitor_margin_unsure*``)
``fit_below_log``      the fit is below ``fit.monitor_unsure_ratio`` x this log's sure fits
``far_place_ties``     over a new track's first metres a far place nearly ties
                       (``fit.monitor_margin_unsure_level*``; ``fit.monitor_margin_level_until_sure``)
``matches_pull``       the matches pull the spread-noise estimate away (``imm.spread_pull_unsure_m``)
``search_travel``      no compass: too little travel since the search that found the track began
                       (``fit.monitor_ok_travel_m_no_compass``)
``track_travel``       no compass: too little travel on this track (``fit.ok_track_travel_m_no_compass*``)
``jumped``             the track jumped against the odometry and has not travelled far since
                       (``fit.jump_ok_travel_m``)
``nearer_place``       nearer places (along a corridor) fit better (``fit.monitor_margin_near_unsure``)
``old_track_margin``   a far place fits an old track's end points clearly better
                       (``fit.monitor_margin_unsure_after``)
``hold``               no rule held, but the update is within a probation after a long WARN
                       (``output.ok_hold_after_warn_s``, ``output.ok_hold_s``; :class:`LevelHold`)
=====================  =================================================================================

The odometry drift and the log's fit reference learn only from updates that the rules up to
``new_track_margin`` let through (:data:`LEARNING_RULES`): the later rules judge the report, not the
track itself.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from histloc_cli.localize.config import LocalizerConfig
from histloc_cli.localize.hypotheses import MODE_NO_DATA, MODE_TRACKING

OK = ""  # the reason of an update at level OK
REASONS: tuple[str, ...] = (
    "no_data",
    "searching",
    "position_std",
    "challenged",
    "fit_poor",
    "new_track_margin",
    "fit_below_log",
    "far_place_ties",
    "matches_pull",
    "search_travel",
    "track_travel",
    "jumped",
    "nearer_place",
    "old_track_margin",
    "hold",
)
# the rules whose WARN also keeps the update from teaching the drift and the fit reference
LEARNING_RULES = frozenset(REASONS[: REASONS.index("new_track_margin") + 1])


class TrackState(Protocol):
    """What the level rules read of the published heading hypothesis's localizer."""

    challenged: bool
    fit_monitor_only: bool
    fit_score: float | None
    fit_margin_ema: float | None
    fit_margin_near_ema: float | None
    margin_bound: float | None
    margin_near_bound: float | None
    margin_after: float | None
    track_travel_m: float
    travel_since_global_m: float
    track_reported_ok: bool
    jumped: bool
    pull_ema: np.ndarray | None

    def margin_rule(self, *, after: bool = True) -> bool: ...

    def unsure_reference_bound(self) -> float: ...


def warn_reason(
    cfg: LocalizerConfig,
    loc: TrackState,
    *,
    mode: str,
    sigma_max_m: float,
    compass: bool,
    fit_on: bool,
) -> str:
    """The first level rule (module docstring) that holds for this update, or :data:`OK` ("") when none
    does; ``output.ok_hold_s`` is applied by :class:`LevelHold`. ``mode`` is the update's mode
    (``MODE_NO_DATA`` without readings), ``sigma_max_m`` the largest position std of the published belief,
    ``compass`` whether the log has a compass, ``fit_on`` whether the 2-D fit measures (a laser log)."""
    fc = cfg.fit
    tracking = mode == MODE_TRACKING
    if not tracking:
        return "no_data" if mode == MODE_NO_DATA else "searching"
    if sigma_max_m > cfg.output.unsure_sigma_m:
        return "position_std"
    if loc.challenged:
        return "challenged"
    if not loc.fit_monitor_only:
        bound = fc.unsure_score
    elif not compass:
        bound = fc.monitor_unsure_score_no_compass
    else:
        bound = fc.monitor_unsure_score
    if loc.fit_score is not None and loc.fit_score < bound:
        return "fit_poor"
    new_track = loc.margin_rule(after=False)
    m = loc.fit_margin_ema
    if new_track:
        assert loc.margin_bound is not None
        if m is None or m < loc.margin_bound:
            return "new_track_margin"
    if loc.fit_monitor_only and loc.fit_score is not None and loc.fit_score < loc.unsure_reference_bound():
        return "fit_below_log"
    level_bound: float | None = None
    first_m = fc.monitor_margin_track_m
    if not compass:
        if new_track and (first_m is None or loc.track_travel_m < first_m):
            level_bound = fc.monitor_margin_unsure_level_no_compass
    elif new_track:
        level_bound = fc.monitor_margin_unsure_level
    elif loc.margin_bound is not None and not loc.track_reported_ok:
        level_bound = fc.monitor_margin_level_until_sure
    if level_bound is not None and (m is None or m < level_bound):
        return "far_place_ties"
    pull = cfg.imm.spread_pull_unsure_m
    if pull is not None and loc.pull_ema is not None and float(np.hypot(*loc.pull_ema)) > pull:
        return "matches_pull"
    ok_travel = fc.monitor_ok_travel_m_no_compass
    if (ok_travel is not None and loc.fit_monitor_only and not compass
            and loc.travel_since_global_m < ok_travel):  # fmt: skip
        return "search_travel"
    ok_track = fc.ok_track_travel_m_no_compass_laser if fit_on else fc.ok_track_travel_m_no_compass
    if ok_track is not None and not compass and loc.track_travel_m < ok_track:
        return "track_travel"
    jump_travel = fc.jump_ok_travel_m
    if jump_travel is not None and loc.jumped and loc.track_travel_m < jump_travel:
        return "jumped"
    if loc.margin_near_bound is not None and loc.margin_rule():
        mn = loc.fit_margin_near_ema
        if mn is not None and mn < loc.margin_near_bound:
            return "nearer_place"
    if not new_track and loc.margin_after is not None and loc.margin_rule():
        if m is not None and m < loc.margin_after:
            return "old_track_margin"
    return OK


class LevelHold:
    """``output.ok_hold_s`` and ``output.ok_hold_after_warn_s``: after the level has been WARN for at least
    ``after_warn_s`` without a break (a long doubt: a search, a new track proving itself), it turns OK only
    once every rule has let the updates through for ``hold_s`` without a break; a short dip to WARN within
    that probation starts its count again. Short dips of a sure track (one update of WARN, as the per-update
    fit dips below its bound) do not start a probation. ``hold_s`` 0: OK at once. One per replay, fed every
    update in time order."""

    def __init__(self, hold_s: float, after_warn_s: float = 0.0) -> None:
        self.hold_ns = int(hold_s * 1e9)
        self.after_ns = int(after_warn_s * 1e9)
        self.warn_since_ns: int | None = None  # the start of the current WARN stretch
        self.sure_since_ns: int | None = None  # the start of the current stretch that every rule let through
        self.probation = False

    def apply(self, t_ns: int, reason: str) -> str:
        """``reason`` unchanged, or ``"hold"`` for an update every rule let through within a probation."""
        if not self.hold_ns:
            return reason
        if reason != OK:
            self.sure_since_ns = None
            if self.warn_since_ns is None:
                self.warn_since_ns = t_ns
            if t_ns - self.warn_since_ns >= self.after_ns:
                self.probation = True
            return reason
        if self.sure_since_ns is None:
            self.sure_since_ns = t_ns
        if self.probation and t_ns - self.sure_since_ns < self.hold_ns:
            return "hold"
        self.probation = False
        self.warn_since_ns = None
        return OK
