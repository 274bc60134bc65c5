"""The localization procedure (§4): one update per ``update_period_s`` of log time.

Each update k:

1. odometry delta since update k-1; orientation prediction theta_bar (eq. 7); IMM mixing and prediction
   of every hypothesis (:mod:`imm`);
2. the local grid from the recent readings, aligned with the map by the compass or theta_bar (§2);
3. orientation: OVT polar histogram, mean threshold, chi^2 against the reference, Theta_M, eq. 8 (§3);
4. x/y histograms; each hypothesis matched inside its validation region around the nearest node
   (eq. 1), soft gating, IMM update with the matched position (eq. 2 gives its likelihood);
5. while the pose is not unique: the global step matches every node over +-global_shift cells, and the
   best matches are drawn as new hypotheses (initialization prior mixed with the temporal prior);
6. pruning (gamma from the mean probability), merging, uniqueness test; in tracking mode only the cube
   around the estimate is searched, and a tracked hypothesis that keeps failing its gate sends the
   localizer back to the global search (kidnapping).
"""

from __future__ import annotations

import copy
import math
import time
import warnings
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from histloc_cli.errors import LogFormatError, MapError
from histloc_cli.localize import imm, structure
from histloc_cli.localize.config import (
    FitMode,
    HeadingSource,
    LocalizerConfig,
    OrientationMethod,
    PolarReference,
    StructureMode,
    TrackingReference,
)
from histloc_cli.localize.gating import FeasibilityMonitor, FitReference, gate_half_cells, inside_gate
from histloc_cli.localize.heading_filter import HeadingFilter
from histloc_cli.localize.histograms import node_match
from histloc_cli.localize.hybrid_map import HybridMap, build_hybrid_map, expected_histograms
from histloc_cli.localize.hypotheses import (
    MODE_GLOBAL,
    MODE_NO_DATA,
    MODE_TRACKING,
    HypothesisSet,
    merge_same_headings,
    select_candidates,
)
from histloc_cli.localize.inputs import LocalizerInputs, read_inputs
from histloc_cli.localize.level import LEARNING_RULES, OK, LevelHold, warn_reason
from histloc_cli.localize.mcl.sensor import (
    COMBINE_PRODUCT,
    build_likelihood_field,
    likelihood_field_loglik,
    map_distance_m,
)
from histloc_cli.localize.ovt import OvtTables, orientation_update, ovt_polar_histogram, wrap_angle
from histloc_cli.localize.scan_fit import FitBeams, ScanFit
from histloc_cli.localize.step_kernels import (
    TRACK_OK,
    belief_add_hypotheses,
    belief_quantize,
    best_far_node,
    global_match,
    map_reference_polar,
    observe,
    search_step,
    tracking_step,
    weighted_histograms,
    window_match,
)
from histloc_cli.localize.step_kernels import matching_orientation as step_matching_orientation
from histloc_cli.log.records import LocalizationRecord

ProgressFn = Callable[[int, int], None]

#: The hypotheses' position update in one compiled call (:func:`step_kernels.tracking_step` while tracking,
#: :func:`step_kernels.search_step` while searching globally); the tests and the benchmark switch it off to
#: check that the general path gives the same bytes and to measure the difference.
FUSED_STEPS = True

#: fewer end points than this in a window: no 2-D fit in that update (:mod:`scan_fit`)
MIN_FIT_BEAMS = 10


def localize(
    run_path: str | Path,
    *,
    config: LocalizerConfig | None = None,
    map_path: str | Path | None = None,
    progress: ProgressFn | None = None,
    record_timing: bool = True,
) -> LocalizationRecord:
    """Replay the log at ``run_path`` through the localizer; the map comes from ``/map`` or ``map_path``."""
    cfg = config if config is not None else LocalizerConfig()
    inputs = read_inputs(run_path, cfg, map_path=map_path)
    return localize_inputs(inputs, config=cfg, progress=progress, record_timing=record_timing)


# ------------------------------------------------------------------------------------------- helpers


class _Odometry:
    """Odometry poses (frame odom) interpolated at any time; yaw interpolated unwrapped."""

    def __init__(self, t_ns: np.ndarray, pose: np.ndarray) -> None:
        self.t = (t_ns - t_ns[0]).astype(np.float64)
        self.t0 = int(t_ns[0])
        self.x = pose[:, 0]
        self.y = pose[:, 1]
        self.yaw = np.unwrap(pose[:, 2])

    def at(self, t_ns: np.ndarray) -> np.ndarray:
        tt = (np.asarray(t_ns, dtype=np.int64) - self.t0).astype(np.float64)
        return np.stack(
            [np.interp(tt, self.t, self.x), np.interp(tt, self.t, self.y), np.interp(tt, self.t, self.yaw)],
            axis=-1,
        )


#: The compiled tracking step's limit of misses in a row while a miss does not count (gating.fail_travel_m).
_NEVER_FAILS = 1 << 62


def _wrap(a: float) -> float:
    """Angle [rad] wrapped to [-pi, pi) (scalar twin of :func:`ovt.wrap_angle`)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _structural_headings(offsets: list[tuple[float, float]], yaw_odom: float) -> list[tuple[float, float]]:
    """The candidate headings (frame map, not wrapped) that structural rotations odom -> map (rad, with
    strength; :func:`structure.structural_offsets`) give at odometry yaw ``yaw_odom``: both halves of each
    peak, with its strength, strongest first."""
    return [(yaw_odom + d + half, st) for d, st in offsets for half in (0.0, math.pi)]


def _largest_eigenvalue_2x2(c: np.ndarray) -> float:
    """Largest eigenvalue of a symmetric 2 x 2 matrix (closed form), floored at 0."""
    a, b, d = float(c[0, 0]), 0.5 * float(c[0, 1] + c[1, 0]), float(c[1, 1])
    return max(0.5 * (a + d) + math.sqrt(0.25 * (a - d) ** 2 + b * b), 0.0)


def _rot(theta: float, v: np.ndarray) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


@dataclass
class _Match:
    z: np.ndarray  # (2,) matched position [m]
    score: float  # SCALE^2 M_x* M_y*, in [0, 1]
    score_at_prediction: float
    inside: bool
    sigma_m: np.ndarray  # (2,) std of z per axis [m]


def _smoothed(prev: float | None, new: float, alpha: float) -> float:
    """Exponential smoothing with the newest value's weight ``alpha`` (the first value as it is)."""
    return new if prev is None else (1 - alpha) * prev + alpha * new


class _Localizer:
    """State of one replay (kept in one object so the update reads like the procedure above)."""

    def __init__(self, cfg: LocalizerConfig, hmap: HybridMap) -> None:
        self.cfg = cfg
        self.hmap = hmap
        self.n = cfg.local_grid.size_cells
        self.res = cfg.local_grid.resolution_m
        self.pad = hmap.params.pad_cells
        self.scale = (
            cfg.match.scale
            if cfg.match.scale is not None
            else 1.0 / (max(cfg.match.channel_weights) * self.n * self.n)
        )
        self.kappa = cfg.match.likelihood_exponent
        self.n_models = len(cfg.imm.models)
        self.trans = imm.transition_matrix(self.n_models, cfg.imm.p_stay)
        self.q_floor = np.array([m.sigma_floor_m for m in cfg.imm.models])
        self.q_per_m = np.array([m.sigma_per_m for m in cfg.imm.models])
        self.R = np.eye(2) * cfg.imm.measurement_sigma_m**2
        self.spread_max_m = cfg.imm.spread_sigma_max_m
        self.w = np.array(cfg.match.channel_weights, dtype=np.int32)
        # weighted copies: min(w a, w b) = w min(a, b), so weighting the histograms weights eq. 1's terms
        self.node_hx = (hmap.hx * self.w[None, :, None].astype(np.int16)).astype(np.int16)
        self.node_hy = (hmap.hy * self.w[None, :, None].astype(np.int16)).astype(np.int16)
        self.full = int((self.w.max()) * self.n * self.n)
        # node-major copies of the node histograms, filled per node when tracking first visits it
        # (step_kernels._node_major); np.empty: untouched pages cost nothing
        n_nodes, length = self.node_hx.shape[2], self.node_hx.shape[0]
        self.major = (
            np.empty((n_nodes, length, 3), dtype=np.int16),
            np.empty((n_nodes, length, 3), dtype=np.int16),
            np.zeros(n_nodes, dtype=np.bool_),
        )
        # the arguments every windowed match takes (step_kernels.window_match, tracking_step, search_step):
        # the hybrid map's histograms and lattice, then the gate and eq. 2 settings
        g, ic = cfg.gating, cfg.imm
        ox, oy = hmap.lattice_origin_m
        self._map_args = (self.node_hx, self.node_hy, *self.major, hmap.lattice_index, hmap.node_xy_m, ox, oy,
                          hmap.params.node_spacing_m)  # fmt: skip
        spread_new = 0.0 if ic.spread_sure_only else self.spread_max_m
        self._match_args = (self.pad, self.res, g.gate_chi2, g.min_gate_cells, g.max_gate_cells,
                            cfg.match.subcell, self.kappa, ic.measurement_sigma_m,
                            ic.measurement_sigma_max_m, spread_new)  # fmt: skip
        # imm.spread_sure_only: the spread widens the noise of a track once it has been reported sure
        self._match_args_sure = (*self._match_args[:-1], self.spread_max_m)
        self.fused_steps = FUSED_STEPS
        # the lattice points that hold a node (flat indices into lattice_index, row-major) and their node
        # ids, once per replay instead of once per belief image
        self.lattice_flat = np.flatnonzero(hmap.lattice_index.reshape(-1) >= 0)
        self.lattice_nodes = hmap.lattice_index.reshape(-1)[self.lattice_flat]
        # the 2-D fit of the end points (fit.mode; set by the replay, shared by the heading hypotheses)
        self.fitter: ScanFit | None = None
        self.fit_monitor_only = False
        # fit.mode monitor: the bound of the fit margin's level rule (fit.monitor_margin_unsure*; None: off)
        self.margin_bound: float | None = None
        self.margin_near_bound: float | None = None  # fit.monitor_margin_near_unsure (no compass)
        self.margin_track_m: float | None = None  # it holds over this much of a track's travel (None: all)
        self.margin_after: float | None = None  # the old-track bound (fit.monitor_margin_unsure_after)
        # fit.mode monitor: K of eq. 8 with the tracked pose's fitted rotation as Theta_M (1.0: not used;
        # fit.monitor_k_heading_no_compass)
        self.monitor_k_heading = 1.0
        # fit.mode monitor: the log's reference fit score on a sure track (shared by the heading hypotheses)
        self.fit_reference: FitReference | None = None
        self._reset_state()

    def branch(self, theta_hat: float, theta_var: float, log_w: float) -> _Localizer:
        """A new heading hypothesis: the same map and settings (arrays shared, not copied), a fresh state
        searching globally with heading ``theta_hat`` [rad] and branch log weight ``log_w``."""
        other = copy.copy(self)
        other._reset_state()
        other.theta_hat, other.theta_var, other.log_w = theta_hat, theta_var, log_w
        return other

    def _reset_state(self) -> None:
        """Everything a replay changes (hypotheses, mode, monitors, heading), as at the start."""
        cfg = self.cfg
        self.hyps = HypothesisSet(self.n_models)
        self._match_out = np.empty(6)  # step_kernels.window_match's result buffer
        # theta_hat [rad] and its variance [rad^2] of this heading hypothesis (eq. 7-8), its log weight
        # among the heading hypotheses, and the log of its hypotheses' total mass before the last
        # normalization (the update's evidence for this heading; None while tracking)
        self.theta_hat = 0.0
        self.theta_var = math.radians(10.0) ** 2
        self.log_w = 0.0
        self.last_log_mass: float | None = None
        self.mode = MODE_GLOBAL
        self.unique_count = 0
        self.travel_since_global_m = 0.0
        self.track_travel_m = 0.0  # travel since the switch to tracking
        # the tracked position's corrections against the odometry over the last fit.jump_window_s seconds:
        # (stamp [ns], dx, dy) [m]; a jump beyond fit.jump_m makes the track new again for the level rules
        self.corrections: deque[tuple[int, float, float]] = deque()
        self.n_track_jumps = 0
        self.jumped = False  # this track has jumped (fit.jump_ok_travel_m)
        self.monitor = FeasibilityMonitor(
            ratio=cfg.gating.feasible_ratio,
            length=cfg.gating.feasible_mean_updates,
            fail_updates=cfg.gating.fail_updates,
            fail_travel_m=cfg.gating.fail_travel_m,
        )
        self.prev_polar: np.ndarray | None = None
        self.last_node_log_l: np.ndarray | None = None
        self.heading_lost = False
        # the next global step starts afresh (the tracked hypothesis failed: no prior advantage left)
        self.fresh_search = False
        # the fresh global search's best alternative far from the best hypothesis, this update: its
        # position (2,) and the best hypothesis's log-likelihood margin over it [nats] (None: no global step)
        self.challenger_xy: np.ndarray | None = None
        self.challenger_margin: float | None = None
        # the compass's steady disagreement with theta_hat while searching globally: travel [m] so far,
        # first offset [rad], running mean of the later offsets relative to it [rad] and their count;
        # re-initializations done
        self.off_travel_m = 0.0
        self.off_first = self.off_mean = 0.0
        self.off_n = 0
        self.n_heading_reinit = 0
        # travel of the holding track over which the compass was refused in a row, and whether it is
        # distrusted (orientation.distrust_travel_m)
        self.refused_travel_m = 0.0
        self.compass_distrusted = False
        self.lost_track = False  # tracking dropped back to the global search in the last update
        # this track has been reported as sure (level OK); kept while the search after its loss goes on, where
        # it selects structure.lost_search_gate_deg and structure.lost_new_weight
        self.track_reported_ok = False
        self.pull_ema: np.ndarray | None = None  # imm.spread_pull_unsure_m: the smoothed match - estimate
        self.heading_filter: HeadingFilter | None = None  # structure.filter: the tracked heading's belief
        self.n_false_alarms = 0  # failed gates overruled by the exit challenger
        self.challenge_count = 0
        self.challenge_ema: float | None = None
        self.challenged = False  # the smoothed challenger margin is below challenge_unsure_nats: level WARN
        self.challenge_fails = 0
        self.n_challenge_exits = 0
        # this update's end points for the 2-D fit (None: no fit), and the tracked hypothesis's fitted
        # rotation [rad] (Theta_M - theta_hat for eq. 8; None: none this update)
        self.beams: FitBeams | None = None
        self.fit_rotation: float | None = None
        self.fit_score: float | None = None  # the tracked fit's geometric-mean likelihood this update
        # the last global step's fitted candidates: mean log-likelihood per end point (as its positions)
        self.candidate_fit = np.zeros(0)
        self.far_fit_score: float | None = None  # the challenger's geometric-mean likelihood (last margin)
        # fit.mode monitor: the tracked pose's mean log-likelihood per end point minus that of the best far
        # place of the global step's fitted top nodes, smoothed over the challenges (fit.monitor_margin_*)
        self.fit_margin: float | None = None
        self.fit_margin_ema: float | None = None
        self.fit_margin_near: float | None = None  # the same over nearer places (fit.monitor_margin_near_*)
        self.fit_margin_near_ema: float | None = None
        # while tracking with the fit: the geometric-mean likelihood per end point at the fitted pose
        # against its running mean (fit.feasible_ratio); a histogram gate that fails while the fit holds is
        # a false alarm, a fit that fails fit.fail_updates times in a row is a lost track
        fc = cfg.fit
        self.fit_monitor = FeasibilityMonitor(ratio=fc.feasible_ratio,
                                              length=cfg.gating.feasible_mean_updates,
                                              fail_updates=fc.fail_updates,
                                              fail_travel_m=cfg.gating.fail_travel_m)  # fmt: skip

    # -------------------------------------------------------------------------------- matching

    def match_in_window(
        self, hx: np.ndarray, hy: np.ndarray, xp: np.ndarray, S: np.ndarray, widen: int = 1
    ) -> _Match | None:
        """Best eq. 1 match of the node nearest xp within the (widened) validation box around xp."""
        imm_cfg = self.cfg.imm
        if self.cfg.match.tracking_reference == TrackingReference.raycast:
            return self._match_raycast(hx, hy, xp, S, widen)
        out = self._match_out
        # the box of the validation ellipse (a redraw widens it, never past the cube P of max_gate_cells),
        # the nearest node, eq. 1 over the box per axis, the ellipse test: one compiled call
        inside = window_match(self._map_args, hx, hy, xp, S, widen, self.match_args(), self.scale**2, out)
        if math.isnan(out[0]):  # no node near xp
            return None
        sigma = out[4:6].copy() if imm_cfg.laplace_noise else np.full(2, imm_cfg.measurement_sigma_m)
        return _Match(out[0:2].copy(), float(out[2]), float(out[3]), bool(inside), sigma)

    def _match_raycast(
        self, hx: np.ndarray, hy: np.ndarray, xp: np.ndarray, S: np.ndarray, widen: int
    ) -> _Match:
        """:meth:`match_in_window` against histograms ray-cast at xp (``tracking_reference: raycast``)."""
        g = self.cfg.gating
        imm_cfg = self.cfg.imm
        gx, gy = gate_half_cells(
            S,
            gate_chi2=g.gate_chi2,
            resolution_m=self.res,
            min_cells=g.min_gate_cells,
            max_cells=g.max_gate_cells,
        )
        gx, gy = min(gx * widen, g.max_gate_cells), min(gy * widen, g.max_gate_cells)
        pad = min(max(gx, gy), self.pad)
        gx, gy = min(gx, pad), min(gy, pad)
        ref_hx, ref_hy = expected_histograms(self.hmap, float(xp[0]), float(xp[1]), n=self.n, pad=pad)
        ref_hx = (ref_hx * self.w[None, :, None]).astype(np.int16)
        ref_hy = (ref_hy * self.w[None, :, None]).astype(np.int16)
        # per axis: best shift [cells from xp], M*, M at the prediction, Laplace std [m]
        res = node_match(
            ref_hx,
            ref_hy,
            0,
            hx,
            hy,
            pad=pad,
            center_cells=(0, 0),
            half_cells=(gx, gy),
            subcell=self.cfg.match.subcell,
            kappa=self.kappa,
            resolution_m=self.res,
            sigma_min_m=imm_cfg.measurement_sigma_m,
            sigma_max_m=imm_cfg.measurement_sigma_max_m,
            spread_max_m=self.match_args()[-1],
        )
        zs = xp + res[:, 0] * self.res
        sigma = res[:, 3] if imm_cfg.laplace_noise else np.full(2, imm_cfg.measurement_sigma_m)
        scale2 = self.scale**2
        inside = inside_gate(zs, xp, S, gate_chi2=g.gate_chi2 * widen * widen)
        return _Match(
            zs, float(res[0, 1] * res[1, 1] * scale2), float(res[0, 2] * res[1, 2] * scale2), inside, sigma
        )

    def _search_step(self, hx: np.ndarray, hy: np.ndarray, u: np.ndarray, dist_m: float) -> np.ndarray:
        """The general path's hypothesis loop while searching globally, in one compiled call
        (:func:`step_kernels.search_step`; the same numbers, tested); returns the log-likelihoods (H,)."""
        cfg, st = self.cfg, self.hyps.state
        h = len(self.hyps)
        x_out, P_out, mu_out = np.empty_like(st.x), np.empty_like(st.P), np.empty_like(st.mu)
        xc, Pc, log_l = np.empty((h, 2)), np.empty((h, 2, 2)), np.empty(h)
        search_step(
            st.x,
            st.P,
            st.mu,
            self.trans,
            u,
            self.q_floor + self.q_per_m * dist_m,
            self.R,
            self._map_args,
            hx,
            hy,
            self._match_args,
            cfg.imm.laplace_noise,
            self.scale**2,
            x_out,
            P_out,
            mu_out,
            xc,
            Pc,
            log_l,
        )
        self.hyps.state = imm.ImmState.with_combination(x_out, P_out, mu_out, xc, Pc)
        return log_l

    def note_pull(self, hx: np.ndarray, hy: np.ndarray) -> None:
        """imm.spread_pull_unsure_m: the match at the tracked estimate against the estimate, smoothed
        (level only; nothing else reads it)."""
        if self.cfg.imm.spread_pull_unsure_m is None or self.match_args()[-1] <= 0.0 or len(self.hyps) != 1:
            self.pull_ema = None
            return
        xy, P = self.hyps.state.combined()
        m = self.match_in_window(hx, hy, xy[0], P[0] + self.R)
        if m is None:
            return
        d = m.z - xy[0]
        self.pull_ema = d if self.pull_ema is None else 0.7 * self.pull_ema + 0.3 * d

    def match_args(self) -> tuple:
        """The gate and eq. 2 settings of a windowed match now (the spread bound of a sure track may differ:
        ``imm.spread_sure_only``)."""
        return self._match_args_sure if self.track_reported_ok else self._match_args

    def _tracking_step(self, hx: np.ndarray, hy: np.ndarray, u: np.ndarray, dist_m: float) -> bool:
        """:meth:`position_update` of the one tracked hypothesis in one compiled call
        (:func:`step_kernels.tracking_step`; the same numbers as the general path, tested). False when
        the gate has failed ``fail_updates`` times in a row."""
        cfg, g, st = self.cfg, self.cfg.gating, self.hyps.state
        mon = self.monitor
        still, fails0 = mon.still, mon.fails
        mean = np.array([mon.mean])
        counts = np.array([mon.count, mon.fails], dtype=np.int64)
        x_out, P_out, mu_out = np.empty_like(st.x), np.empty_like(st.P), np.empty_like(st.mu)
        xc, Pc = np.empty((1, 2)), np.empty((1, 2, 2))
        status = tracking_step(
            st.x,
            st.P,
            st.mu,
            self.trans,
            u,
            self.q_floor + self.q_per_m * dist_m,
            self.R,
            self._map_args,
            hx,
            hy,
            self.match_args(),
            cfg.imm.laplace_noise,
            self.scale**2,
            g.feasible_ratio,
            g.feasible_mean_updates,
            _NEVER_FAILS if still else g.fail_updates,
            g.redraw_attempts,
            mean,
            counts,
            x_out,
            P_out,
            mu_out,
            xc,
            Pc,
        )
        mon.mean, mon.count = float(mean[0]), int(counts[0])
        mon.settle(int(counts[1]), fails_before=fails0, still=still)
        if status != TRACK_OK:
            return False
        self.hyps.state = imm.ImmState.with_combination(x_out, P_out, mu_out, xc, Pc)
        return True

    def global_step(self, hx: np.ndarray, hy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Eq. 1-2 at every node over +-global_shift cells: best positions (N, 2) and log-likelihoods (N,)."""
        gs = self.cfg.match.global_shift_cells
        if not 0 <= gs <= self.pad:
            raise ValueError(f"match.global_shift_cells must be in [0, pad={self.pad}], got {gs}")
        xy = np.empty((self.hmap.n_nodes, 2))
        score = np.empty(self.hmap.n_nodes)
        global_match(
            self.node_hx,
            self.node_hy,
            hx,
            hy,
            self.pad,
            gs,
            self.cfg.match.subcell,
            self.hmap.node_xy_m,
            self.res,
            self.scale**2,
            xy,
            score,
        )
        return xy, self.kappa * np.log(score)

    def fitting(self) -> bool:
        """Whether this update fits the end points to the map (:mod:`scan_fit`) as evidence and measurement
        (not in ``fit.mode: monitor``, where the fit only judges the tracked estimate's level)."""
        return (self.fitter is not None and not self.fit_monitor_only and self.beams is not None
                and self.beams.ex.size >= MIN_FIT_BEAMS)  # fmt: skip

    def score_tracked(self) -> None:
        """The tracked estimate's fit score (:attr:`fit_score`), changing nothing else: every update in
        ``fit.mode: monitor``, and in every mode the update that switches to tracking (its level)."""
        self.fit_rotation = self.fit_score = None
        if self.fitter is None or self.beams is None or self.beams.ex.size < MIN_FIT_BEAMS:
            return
        if self.mode != MODE_TRACKING or len(self.hyps) != 1:
            return
        xy, _ = self.hyps.state.combined()
        r = self.fitter.fit(self.beams, xy, tracking=True)
        self.fit_score = math.exp(float(r.mean_loglik[0]))
        if self.monitor_k_heading < 1.0 and self.fit_score >= self.hold_bound():
            self.fit_rotation = float(r.rotation[0])

    def reference_fit(self) -> float | None:
        """fit.mode monitor: the log's reference fit score (:class:`FitReference`), once it holds
        ``fit.monitor_reference_min`` scores (None before, and off monitor mode)."""
        ref = self.fit_reference
        if ref is None or ref.count < self.cfg.fit.monitor_reference_min:
            return None
        return ref.median()

    def hold_bound(self) -> float:
        """fit.mode monitor: the tracked pose's fit score from which missed histogram gates are a false alarm:
        ``fit.monitor_hold_score``, lowered to ``fit.monitor_hold_ratio`` x the log's reference once it exists
        (a sensor whose sure tracks fit the map worse is held to less; never to more)."""
        fc, ref = self.cfg.fit, self.reference_fit()
        if fc.monitor_hold_ratio is None or ref is None:
            return fc.monitor_hold_score
        return min(fc.monitor_hold_score, fc.monitor_hold_ratio * ref)

    def unsure_reference_bound(self) -> float:
        """fit.mode monitor: ``fit.monitor_unsure_ratio`` x the log's reference once it exists; the level is
        WARN below it (or below the absolute bound). 0 while it does not apply."""
        fc, ref = self.cfg.fit, self.reference_fit()
        if fc.monitor_unsure_ratio is None or ref is None:
            return 0.0
        return fc.monitor_unsure_ratio * ref

    def fit_update(self, log_l: np.ndarray | None) -> np.ndarray | None:
        """The 2-D fit around every hypothesis (``fit.*``): the fitted position is a Kalman update of its IMM,
        ``fit.weight`` x the mean log-likelihood of the end points there is added to ``log_l`` (its
        evidence this update), and while tracking the fitted rotation is kept for eq. 8."""
        if self.fit_monitor_only:
            self.score_tracked()
            return log_l
        self.fit_rotation = self.fit_score = None
        if not self.fitting() or not len(self.hyps):
            return log_l
        assert self.fitter is not None and self.beams is not None
        fc, st = self.cfg.fit, self.hyps.state
        xy, _ = st.combined()
        tracking = self.mode == MODE_TRACKING
        r = self.fitter.fit(self.beams, xy, tracking=tracking)
        h = xy.shape[0]
        sigma = fc.sigma_xy_m
        if tracking and h == 1:
            mon = self.fit_monitor
            score = math.exp(float(r.mean_loglik[0]))
            ok = mon.feasible(score)
            if not ok and fc.wide_half_m > 0:
                # soft gating of the fit: the pose again in the wide box (odometry that slipped, or that
                # reported driving forwards while the robot backed off, is more than the tracking box away)
                wide = self.fitter.fit_wide(self.beams, xy)
                w_score = math.exp(float(wide.mean_loglik[0]))
                if mon.feasible(w_score):
                    r, score, ok = wide, w_score, True
                    sigma = 2.0 * fc.sigma_xy_m
            self.fit_rotation, self.fit_score = float(r.rotation[0]), score
            mon.record(score, ok)
        R = np.repeat((np.eye(2) * sigma**2)[None], h, axis=0)
        self.hyps.state = imm.update(st, st.mu, r.xy, R, np.ones(h, dtype=bool))
        return None if log_l is None else log_l + fc.weight * r.mean_loglik

    def global_candidates(self, hx: np.ndarray, hy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The global step (:meth:`global_step`); with the 2-D fit, only its ``fit.top_nodes`` best nodes,
        each at its fitted position with the fit's evidence added (the belief image keeps eq. 1-2's)."""
        node_xy, node_log_l = self.global_step(hx, hy)
        self.last_node_log_l = node_log_l
        if not self.fitting():
            return node_xy, node_log_l
        assert self.fitter is not None and self.beams is not None
        top = np.argsort(-node_log_l, kind="stable")[: self.cfg.fit.top_nodes]
        r = self.fitter.fit(self.beams, node_xy[top])
        self.candidate_fit = r.mean_loglik
        return r.xy, node_log_l[top] + self.cfg.fit.weight * r.mean_loglik

    # ------------------------------------------------------------------------------ one update

    def position_update(
        self, hx: np.ndarray, hy: np.ndarray, u: np.ndarray, dist_m: float, have_data: bool
    ) -> None:
        cfg = self.cfg
        hyps = self.hyps
        log_l = np.zeros(0)
        if self.mode == MODE_TRACKING and have_data:
            self.monitor.moved(dist_m)
            self.fit_monitor.moved(dist_m)
        if (
            have_data
            and self.fused_steps
            and self.mode == MODE_TRACKING
            and len(hyps) == 1
            and self.cfg.match.tracking_reference == TrackingReference.node
        ):
            if self._tracking_step(hx, hy, u, dist_m):
                self.fit_update(None)
                if self.fit_monitor.fails >= self.fit_monitor.fail_updates:
                    # the misses start again (the running mean stays: a false alarm keeps its history)
                    self.fit_monitor.fails = 0
                    if not self.false_alarm(hx, hy, fit_failed=True):
                        self.enter_global()
                return
            return self._track_failed(hx, hy, u, dist_m, have_data)
        search_fused = (
            have_data
            and self.fused_steps
            and self.mode == MODE_GLOBAL
            and self.cfg.match.tracking_reference == TrackingReference.node
        )
        if len(hyps) and search_fused:
            h = len(hyps)
            log_l = self._search_step(hx, hy, u, dist_m)
        elif len(hyps):
            pred, c = imm.mix_predict(hyps.state, self.trans, u, self.q_floor + self.q_per_m * dist_m)
            if not have_data:
                hyps.state = imm.ImmState(pred.x, pred.P, c)
                if self.challenger_xy is not None:  # the alternative moves with the robot too
                    self.challenger_xy = self.challenger_xy + u
                return
            xp, Pp = pred.combined()
            h = len(hyps)
            z = np.zeros((h, 2))
            valid = np.zeros(h, dtype=bool)
            log_l = np.zeros(h)
            R = np.empty((h, 2, 2))
            R[:] = self.R
            for i in range(h):
                S = Pp[i] + self.R
                m = self.match_in_window(hx, hy, xp[i], S)
                if m is None:  # predicted off the map's free space: no node to match against
                    log_l[i] = self.kappa * math.log(1e-6)
                    if self.mode == MODE_TRACKING and self.monitor.record(0.0, False):
                        return self._track_failed(hx, hy, u, dist_m, have_data)
                    continue
                ok = m.inside
                if self.mode == MODE_TRACKING:
                    ok = ok and self.monitor.feasible(m.score)
                    # a redrawn candidate keeps the estimate going, but the gate still counts as missed:
                    # fail_updates misses in a row mean the hypothesis is lost (kidnapping)
                    failed = self.monitor.record(m.score, ok)
                    widen = 1
                    while not ok and widen <= cfg.gating.redraw_attempts:
                        # soft gating: draw a new candidate from a wider region until it is feasible
                        widen += 1
                        m2 = self.match_in_window(hx, hy, xp[i], S, widen=widen)
                        if m2 is not None and self.monitor.feasible(m2.score):
                            m, ok = m2, True
                            R[i] = self.R * widen * widen
                    if failed:
                        return self._track_failed(hx, hy, u, dist_m, have_data)
                if ok:
                    # R[i] @ diag(d): each column scaled (the same products, without a matrix product)
                    R[i] = R[i] * ((m.sigma_m / self.cfg.imm.measurement_sigma_m) ** 2)[None, :]
                    z[i] = m.z
                    valid[i] = True
                    log_l[i] = self.kappa * math.log(max(m.score, 1e-12))
                else:
                    log_l[i] = self.kappa * math.log(max(m.score_at_prediction, 1e-12))
            hyps.state = imm.update(pred, c, z, R, valid)
        if len(hyps) and have_data:
            fitted = self.fit_update(log_l)
            assert fitted is not None
            log_l = fitted
        if len(hyps) and have_data:
            if self.mode == MODE_GLOBAL and self.fresh_search:
                # after a failure the incumbents are candidates like the new ones: same prior, own likelihood
                hyps.log_p = log_l - math.log(self._prior_nodes())
            elif self.mode == MODE_GLOBAL:
                cap = cfg.hypotheses.max_loglik_drop
                if cap is not None and h > 1:
                    # robust likelihood (outlier mixture): one update can lower a hypothesis by at most
                    # `cap` nats against the best one, so a single bad window cannot drop the true place
                    log_l = np.maximum(log_l, float(log_l.max()) - cap)
                hyps.log_p = hyps.log_p + math.log(1.0 - cfg.hypotheses.init_prior_weight) + log_l
        if not have_data or self.mode != MODE_GLOBAL:
            return
        # global step: the initialization prior, drawn where the nodes match best
        node_xy, node_log_l = self.global_candidates(hx, hy)
        hc = cfg.hypotheses
        self.challenger_xy, self.challenger_margin = None, None
        if len(hyps):
            # the challenger: the best node of this global step away from the best hypothesis
            b = hyps.best()
            xb, _ = hyps.state.combined()
            j = best_far_node(node_xy, node_log_l, float(xb[b, 0]), float(xb[b, 1]), hc.challenger_distance_m)
            if j >= 0:
                self.challenger_xy = node_xy[j].copy()
                self.challenger_margin = float(log_l[b] - node_log_l[j])
        sel = select_candidates(
            node_xy, node_log_l, count=hc.candidates_per_global_step, separation_m=hc.candidate_separation_m
        )
        eps = hc.init_prior_weight if len(hyps) and not self.fresh_search else 1.0
        self.fresh_search = False
        log_w = math.log(eps) - math.log(self._prior_nodes()) + node_log_l[sel]
        hyps.add(node_xy[sel], log_w, sigma_m=cfg.imm.initial_sigma_m)
        if len(hyps):
            top = float(hyps.log_p.max())
            self.last_log_mass = top + math.log(float(np.exp(hyps.log_p - top).sum()))
        hyps.normalize()
        hyps.merge(hc.merge_distance_m)
        hyps.prune(gamma_factor=hc.gamma_factor, max_count=hc.max_hypotheses)

    def challenge(self, hx: np.ndarray, hy: np.ndarray) -> None:
        """While tracking: the tracked position against the best far node of a global step (smoothed margin
        [nats], ``gating.challenge_*``); sets :attr:`challenged` (level WARN) and leaves the track when the
        margin stays below the exit bound."""
        g = self.cfg.gating
        self.challenge_count += 1
        if g.challenge_every <= 0 or self.challenge_count % g.challenge_every or len(self.hyps) != 1:
            return
        self.fit_margin = self.fit_margin_near = None
        margin = self._track_margin(hx, hy, fit_margin=self.margin_rule())
        a = self.cfg.fit.monitor_margin_alpha
        if self.fit_margin is not None:
            self.fit_margin_ema = _smoothed(self.fit_margin_ema, self.fit_margin, a)
        if self.fit_margin_near is not None:
            self.fit_margin_near_ema = _smoothed(self.fit_margin_near_ema, self.fit_margin_near, a)
        if margin is None:
            return
        self.challenge_ema = _smoothed(self.challenge_ema, margin, g.challenge_alpha)
        self.challenged = self.challenge_ema < g.challenge_unsure_nats
        self.challenge_fails = self.challenge_fails + 1 if self.challenge_ema < g.challenge_exit_nats else 0
        if self.challenge_fails >= g.challenge_exit_checks:
            self.n_challenge_exits += 1
            self.enter_global()

    def _track_margin(self, hx: np.ndarray, hy: np.ndarray, *, fit_margin: bool = False) -> float | None:
        """The tracked position's eq. 2 log-likelihood minus that of the best node of a fresh global step
        farther than ``challenger_distance_m`` [nats]; None when nothing is to compare. With ``fit_margin``
        (a challenge under the fit margin's level rule) also sets :attr:`fit_margin` from the same step."""
        xp, P = self.hyps.state.combined()
        m = self.match_in_window(hx, hy, xp[0], P[0] + self.R)
        if m is None:
            return None
        own = self.kappa * math.log(max(m.score, 1e-12))
        if self.fitting():
            assert self.fitter is not None and self.beams is not None
            own += self.cfg.fit.weight * float(self.fitter.fit(self.beams, xp[:1]).mean_loglik[0])
        node_xy, node_log_l = self.global_candidates(hx, hy)
        j = best_far_node(node_xy, node_log_l, float(xp[0, 0]), float(xp[0, 1]),
                          self.cfg.hypotheses.challenger_distance_m)  # fmt: skip
        if j < 0:
            return None
        if self.fitting():
            self.far_fit_score = math.exp(float(self.candidate_fit[j]))
            if fit_margin and self.fit_score is not None:
                far = np.hypot(node_xy[:, 0] - xp[0, 0], node_xy[:, 1] - xp[0, 1])
                far_fit = self.candidate_fit[far > self.cfg.hypotheses.challenger_distance_m]
                self.fit_margin = math.log(self.fit_score) - float(far_fit.max())
        elif fit_margin:
            self.fit_margin = self._monitor_fit_margin(node_xy, node_log_l, xp[0])
        return own - float(node_log_l[j])

    def tracked_xy(self) -> np.ndarray | None:
        """The tracked hypothesis's combined position (float64 (2,)), None without one."""
        if self.mode != MODE_TRACKING or len(self.hyps) != 1:
            return None
        return self.hyps.state.combined()[0][0].copy()

    def note_correction(self, t_ns: int, corr: np.ndarray) -> None:
        """Keeps this update's correction of the tracked position against the odometry; when the corrections
        of the last ``fit.jump_window_s`` sum to more than ``fit.jump_m`` (the estimate jumped while the
        odometry did not), the track counts as new again for the level rules (its travel restarts), so it
        must prove itself as a new one does. The estimates are not changed."""
        jump_m = self.cfg.fit.jump_m
        if jump_m is None:
            return
        window_ns = int(self.cfg.fit.jump_window_s * 1e9)
        self.corrections.append((t_ns, float(corr[0]), float(corr[1])))
        while self.corrections and self.corrections[0][0] < t_ns - window_ns:
            self.corrections.popleft()
        sx = sum(c[1] for c in self.corrections)
        sy = sum(c[2] for c in self.corrections)
        if math.hypot(sx, sy) > jump_m:
            self.track_travel_m = 0.0
            self.corrections.clear()
            self.n_track_jumps += 1
            self.jumped = True

    def margin_rule(self, *, after: bool = True) -> bool:
        """Whether a fit margin's level rule holds this update (fit.monitor_margin_*): the new-track rule
        (over the first ``margin_track_m`` of a track) or, with ``after``, the old-track one beyond it."""
        if self.margin_bound is None:
            return False
        if self.margin_track_m is None or self.track_travel_m < self.margin_track_m:
            return True
        return after and self.margin_after is not None

    def _monitor_fit_margin(
        self, node_xy: np.ndarray, node_log_l: np.ndarray, xy: np.ndarray
    ) -> float | None:
        """fit.mode monitor: the mean log-likelihood per end point of the tracked pose's fit minus the best
        of the global step's ``fit.top_nodes`` nodes (each fitted) farther than
        ``hypotheses.challenger_distance_m`` [nats per end point]; None without end points or far nodes.
        The tracked pose's fit is this update's :attr:`fit_score` (:meth:`score_tracked`). Without a compass
        it also sets :attr:`fit_margin_near`, the same over the nodes farther than
        ``fit.monitor_margin_near_m`` (from the same fits)."""
        if self.fitter is None or self.beams is None or self.fit_score is None:
            return None
        top = np.argsort(-node_log_l, kind="stable")[: self.cfg.fit.top_nodes]
        r = self.fitter.fit(self.beams, node_xy[top])
        dist = np.hypot(r.xy[:, 0] - xy[0], r.xy[:, 1] - xy[1])
        own = math.log(self.fit_score)
        near = dist > self.cfg.fit.monitor_margin_near_m
        if self.margin_near_bound is not None and near.any():
            self.fit_margin_near = own - float(r.mean_loglik[near].max())
        far = dist > self.cfg.hypotheses.challenger_distance_m
        if not far.any():
            return None
        return own - float(r.mean_loglik[far].max())

    def _track_failed(
        self, hx: np.ndarray, hy: np.ndarray, u: np.ndarray, dist_m: float, have_data: bool
    ) -> None:
        """The tracked hypothesis failed its gate fail_updates times in a row (the state is as before this
        update): a false alarm keeps the track (the monitor restarts and the update is made again),
        otherwise the global search starts (kidnapping)."""
        if self.false_alarm(hx, hy):
            self.monitor.reset()
            self.n_false_alarms += 1
        else:
            self.enter_global()
        return self.position_update(hx, hy, u, dist_m, have_data)

    def false_alarm(self, hx: np.ndarray, hy: np.ndarray, *, fit_failed: bool = False) -> bool:
        """After fail_updates missed gates: True when the tracked position still matches at least as well as
        the best place of a fresh global step away from it (``gating.exit_challenger_margin_nats``), i.e.
        nothing says the robot is elsewhere (clutter, people, a stretch the map does not have). With the 2-D
        fit, missed histogram gates while the fit holds (its monitor has not failed) are a false alarm."""
        margin = self.cfg.gating.exit_challenger_margin_nats
        if margin is None or len(self.hyps) != 1:
            return False
        if self.fitting() and not fit_failed and self.fit_monitor.count >= 3:
            return True
        if self.fit_monitor_only and not fit_failed:
            # fit.mode monitor: the tracked pose's fit to the map still good (fit.monitor_unsure_score) says
            # the missed gates are a false alarm (a door, a room entered, people)
            self.score_tracked()
            if self.fit_score is not None and self.fit_score >= self.hold_bound():
                return True
        self.far_fit_score = None
        hold_margin = self.cfg.fit.monitor_hold_margin if self.fit_monitor_only and not fit_failed else None
        ratio, ref = self.cfg.fit.monitor_hold_margin_ratio, self.reference_fit()
        if hold_margin is not None and ratio is not None and (
            ref is None or self.fit_score is None or self.fit_score < ratio * ref
        ):
            hold_margin = None  # a fit far below this sensor's sure tracks is not held by a margin
        self.fit_margin = None
        found = self._track_margin(hx, hy, fit_margin=hold_margin is not None)
        if hold_margin is not None and self.fit_margin is not None and self.fit_margin >= hold_margin:
            # fit.mode monitor: the end points fit the tracked pose at least as well as any far place of a
            # fresh global step (fit.monitor_hold_margin), and not far below the log's sure tracks
            # (fit.monitor_hold_margin_ratio): nothing says the robot is elsewhere
            return True
        far_poor = self.far_fit_score is not None and self.far_fit_score < self.cfg.fit.unsure_score
        if found is not None and far_poor:
            # no far place explains the end points either (a stretch the map does not have): nothing says the
            # robot is elsewhere
            return True
        if found is not None and self.fitting() and self.challenge_ema is not None:
            # with the fit the margin of one update is noisy next to the challenger's smoothed history
            # (gating.challenge_alpha): the track is left on the smoothed margin
            a = self.cfg.gating.challenge_alpha
            found = _smoothed(self.challenge_ema, found, a)
        return found is not None and found >= margin

    def _prior_nodes(self) -> int:
        """N of the initialization prior eps L / N: all nodes, or ``hypotheses.init_prior_nodes``."""
        n = self.cfg.hypotheses.init_prior_nodes
        return max(self.hmap.n_nodes if n is None else min(n, self.hmap.n_nodes), 1)

    def enter_global(self) -> None:
        """The tracked hypothesis failed its gate: search globally again. It stays as a hypothesis (it may
        have been a false alarm); after a real kidnap its likelihood falls far below the new candidates'."""
        self.mode = MODE_GLOBAL
        self.challenge_ema, self.challenged, self.challenge_fails = None, False, 0
        self.fit_margin_ema = self.fit_margin_near_ema = None
        self.fit_monitor.reset()
        self.heading_lost = True  # a kidnap moves the heading too: the compass re-initializes it
        self.unique_count = 0
        self.travel_since_global_m = 0.0
        self.monitor.reset()
        self.fresh_search = self.cfg.hypotheses.restart_on_fail

    def lone_unbeaten(self) -> bool:
        """True when a single surviving hypothesis has not beaten this update's fresh challenger: its
        probability 1 then only says that the alternatives were pruned, not that they were worse."""
        margin = self.cfg.hypotheses.lone_challenger_margin_nats
        if margin is None or len(self.hyps) != 1 or self.challenger_margin is None:
            return False
        return self.challenger_margin < margin

    def check_unique(self, branch_p: float = 1.0) -> bool:
        """§4's uniqueness test; ``branch_p`` is this heading hypothesis's probability (1 with a compass).
        True when the localizer switched to tracking in this call."""
        hc = self.cfg.hypotheses
        if self.mode != MODE_GLOBAL or not len(self.hyps):
            return False
        if self.lone_unbeaten():
            return False  # no evidence either way: the count neither grows nor restarts
        if float(np.exp(self.hyps.log_p.max())) * branch_p >= hc.unique_probability:
            self.unique_count += 1
        else:
            self.unique_count = 0
        if self.unique_count >= hc.unique_updates and self.travel_since_global_m >= hc.unique_min_travel_m:
            # the pose is uniquely determined: keep only the cube P around the estimate
            self.mode = MODE_TRACKING
            self.track_reported_ok = self.jumped = False
            self.pull_ema = None
            self.hyps.keep(np.array([self.hyps.best()], dtype=np.int64))
            self.hyps.log_p = np.zeros(1)
            self.monitor.reset()
            self.fit_monitor.reset()
            self.fit_margin_ema = self.fit_margin_near_ema = None
            self.track_travel_m = 0.0
            self.score_tracked()  # this update's level is judged by the fit as well
            return True
        return False


def _sensor_poses_odom(inputs: LocalizerInputs, odom: _Odometry) -> np.ndarray:
    """Each reading's sensor pose in frame odom at its own stamp: float64 (K, 3)."""
    robot = odom.at(inputs.reading_t_ns)
    c, s = np.cos(robot[:, 2]), np.sin(robot[:, 2])
    m = inputs.reading_mount
    return np.stack(
        [
            robot[:, 0] + c * m[:, 0] - s * m[:, 1],
            robot[:, 1] + s * m[:, 0] + c * m[:, 1],
            robot[:, 2] + m[:, 2],
        ],
        axis=1,
    )


def _previous_sample(
    t_ns: np.ndarray, values: np.ndarray, at_ns: int | np.ndarray
) -> np.ndarray | float | None:
    if t_ns.size == 0:
        return None
    i = np.searchsorted(t_ns, at_ns, side="right") - 1
    i = np.clip(i, 0, t_ns.size - 1)
    return values[i]


# --------------------------------------------------------------------------------------- main loop


def localize_inputs(
    inputs: LocalizerInputs,
    *,
    config: LocalizerConfig | None = None,
    hybrid_map: HybridMap | None = None,
    progress: ProgressFn | None = None,
    record_timing: bool = True,
) -> LocalizationRecord:
    """Run the localizer over already-read inputs (see :func:`localize`)."""
    cfg = config if config is not None else LocalizerConfig()
    if inputs.reading_is_laser.any() and cfg.match.channel_weights_laser != cfg.match.channel_weights:
        # a laser log matches with its own channel weights (the configuration stored says what was used)
        match = cfg.match.model_copy(update={"channel_weights": cfg.match.channel_weights_laser})
        cfg = cfg.model_copy(update={"match": match})
    if inputs.reading_is_laser.any() and cfg.imm.spread_sigma_max_m_laser != cfg.imm.spread_sigma_max_m:
        # and its own bound on the match's spread as its noise (imm.spread_sigma_max_m_laser)
        imm_cfg = cfg.imm.model_copy(update={"spread_sigma_max_m": cfg.imm.spread_sigma_max_m_laser})
        cfg = cfg.model_copy(update={"imm": imm_cfg})
    hmap = (
        hybrid_map
        if hybrid_map is not None
        else build_hybrid_map(inputs.grid, cfg, range_max_m=inputs.sonar_range_max_m)
    )
    if hmap.n_nodes == 0:
        raise MapError(
            "the map has no place for a hybrid-map node (free cells with hybrid_map.node_clearance_m "
            f"= {cfg.hybrid_map.node_clearance_m} m of clearance): nothing to localize against",
            file=inputs.source_log or None,
            field="hybrid_map",
        )
    replay = _Replay(inputs, cfg, hmap)
    replay.load_kernels()
    for k in range(replay.n_upd):
        t0 = time.thread_time() if record_timing else 0.0
        replay.update(k)
        if record_timing:
            replay.diag_cpu[k] = (time.thread_time() - t0) * 1e3
        if progress is not None:
            progress(k + 1, replay.n_upd)
    record = replay.record()
    bad = ~np.isfinite(record.pose).all(axis=1)
    if bad.any():  # never write a NaN estimate (inputs are checked where they enter; this is the last net)
        k = int(np.flatnonzero(bad)[0])
        raise LogFormatError(
            f"the localizer produced a non-finite estimate at update {k} "
            f"(t = {(int(record.pose_t_ns[k]) - int(record.pose_t_ns[0])) / 1e9:.2f} s); no output written",
            file=inputs.source_log or None,
        )
    return record


@dataclass
class _Motion:
    """The odometry increment of one update: translation dp (2,) in the robot frame at the previous update
    [m], rotation dth [rad], distance [m]."""

    dp: np.ndarray
    dth: float
    dist: float


@dataclass
class _Observation:
    """What one heading hypothesis saw in one update: the local grid (n, n) and its thresholded OVT polar
    histogram (sectors,) along the heading used, for the snapshots."""

    states: np.ndarray | None = None
    polar: np.ndarray | None = None


class _Replay:
    """One replay of a log, update by update, in the paper's steps (module docstring). Without a compass
    the heading comes from the building's structure (:mod:`structure`) and the global search runs one
    :class:`_Localizer` per candidate heading (heading hypotheses), weighed by their evidence."""

    def __init__(self, inputs: LocalizerInputs, cfg: LocalizerConfig, hmap: HybridMap) -> None:
        lg, oc = cfg.local_grid, cfg.orientation
        if lg.size_cells <= 0 or lg.size_cells % 2 or lg.resolution_m <= 0:
            raise ValueError("local_grid.size_cells must be even and > 0, resolution_m > 0")
        self.inputs, self.cfg, self.hmap = inputs, cfg, hmap
        self._map_dist: np.ndarray | None = None
        self.odom = _Odometry(inputs.odom_t_ns, inputs.odom_pose)
        rng = inputs.reading_range_m
        echo = np.isfinite(rng) & (rng > 0) & (rng < inputs.reading_range_max_m * 0.999)
        self.rng_used = np.ascontiguousarray(np.where(echo, rng, lg.no_echo_free_m), dtype=np.float64)
        self.echo = np.ascontiguousarray(echo, dtype=np.bool_)
        self.sensor_odom = np.ascontiguousarray(_sensor_poses_odom(inputs, self.odom), dtype=np.float64)
        self.half_angle = np.ascontiguousarray(inputs.reading_half_angle_rad, dtype=np.float64)
        self.range_max = np.ascontiguousarray(inputs.reading_range_max_m, dtype=np.float64)
        # the inverse sensor model's settings, in the order step_kernels.observe takes them
        self.grid_args = (int(lg.size_cells), float(lg.resolution_m), 0.5 * float(lg.arc_thickness_m),
                          float(lg.logodds_occupied), float(lg.logodds_free), float(lg.occupied_threshold),
                          float(lg.free_threshold))  # fmt: skip
        t_read = inputs.reading_t_ns
        laser = bool(inputs.reading_is_laser.any())
        window = lg.window_readings_laser if laser else lg.window_readings
        self.cone_rays = oc.cone_rays_laser if laser else oc.cone_rays
        period_ns = int(round(cfg.update_period_s * 1e9))
        self.t_start = t_start = int(max(inputs.odom_t_ns[0], t_read[0]))
        self.upd_t = np.arange(t_start + period_ns, int(inputs.odom_t_ns[-1]) + 1, period_ns, dtype=np.int64)
        self.n_upd = n_upd = int(self.upd_t.size)
        self.alpha = 2.0 * math.pi / oc.sectors
        self.max_shift_sectors = int(math.floor(math.radians(oc.max_shift_deg) / self.alpha))
        self.want_polar = oc.method == OrientationMethod.ovt
        tables = OvtTables(lg.size_cells, lg.resolution_m, oc.sectors)
        self.ovt_tables = (tables.d, tables.k0, tables.k1)
        self.gate_rad = math.radians(lg.compass_gate_deg)

        # everything that depends only on the update times, for all updates at once: odometry poses, compass
        # samples, the reading window [lo, hi) and whether it holds enough echoes
        self.odo_upd = self.odom.at(self.upd_t)
        self.compass_upd = _previous_sample(inputs.compass_t_ns, inputs.compass_heading_rad, self.upd_t)
        self.win_hi = np.searchsorted(t_read, self.upd_t, side="right")
        lo = self.win_hi - window
        if not laser and lg.window_s > 0:
            # at least window_readings, and all of the last window_s seconds (a faster ring)
            lo = np.minimum(lo, np.searchsorted(t_read, self.upd_t - int(lg.window_s * 1e9), side="right"))
        self.win_lo = np.maximum(
            np.searchsorted(t_read, self.upd_t - int(lg.window_max_age_s * 1e9), side="right"), lo
        )
        echo_cum = np.concatenate([[0], np.cumsum((self.rng_used > 0) & self.echo)])
        self.have_data_upd = (echo_cum[self.win_hi] - echo_cum[self.win_lo]) >= cfg.min_readings_per_update
        self.structure = self._structure_setup()

        # theta_hat(0) belongs to the time of prev_odo (t_start): the first update adds the odometry turn
        # since then (eq. 7), so the compass must be read at t_start too, not at the first update (that
        # counted the first 0.64 s of turning twice: a 30 deg heading error on paper_office, measured)
        compass0 = _previous_sample(inputs.compass_t_ns, inputs.compass_heading_rad, t_start)
        self.prev_odo = self.odom.at(np.array([t_start]))[0]
        first = _Localizer(cfg, hmap)
        first.theta_hat = float(compass0) if compass0 is not None else float(self.prev_odo[2])
        fc = cfg.fit
        self.fit_on = fc.mode == FitMode.on or (fc.mode == FitMode.auto and laser)
        monitor = fc.mode == FitMode.monitor or (fc.mode == FitMode.auto and not laser)
        first.fit_monitor_only = monitor and not self.fit_on
        if first.fit_monitor_only:
            first.fit_reference = FitReference(length=fc.monitor_reference_updates)
            if inputs.compass_t_ns.size == 0:
                first.margin_bound = fc.monitor_margin_unsure_no_compass
                first.margin_near_bound = fc.monitor_margin_near_unsure
                first.monitor_k_heading = fc.monitor_k_heading_no_compass
            else:
                first.margin_bound, first.margin_track_m = fc.monitor_margin_unsure, fc.monitor_margin_track_m
                first.margin_after = fc.monitor_margin_unsure_after
        if self.fit_on and fc.laser_margin_unsure is not None:
            first.margin_bound, first.margin_track_m = fc.laser_margin_unsure, fc.laser_margin_track_m
        if self.fit_on or first.fit_monitor_only:
            first.fitter = ScanFit(inputs.grid, sigma_m=fc.sigma_m, max_dist_m=fc.max_dist_m, z_hit=fc.z_hit,
                                   z_rand=1.0 - fc.z_hit,
                                   range_max_m=float(np.median(inputs.reading_range_max_m)), beams=fc.beams,
                                   search_half_m=fc.search_half_m,
                                   search_step_m=fc.search_step_m, search_half_deg=fc.search_half_deg,
                                   search_step_deg=fc.search_step_deg, track_half_m=fc.track_half_m,
                                   track_step_m=fc.track_step_m, track_half_deg=fc.track_half_deg,
                                   track_step_deg=fc.track_step_deg, wide_half_m=fc.wide_half_m,
                                   wide_step_m=fc.wide_step_m, wide_half_deg=fc.wide_half_deg,
                                   wide_step_deg=fc.wide_step_deg, dist_m=self.map_distance())  # fmt: skip
        self.branches = [first]
        # heading hypotheses are (re)made at the next structural reading: at the start, and after the tracked
        # hypothesis was lost (without a compass a kidnap leaves the heading open too)
        self.spawn_pending = self.structure is not None

        # outputs
        self.pose = np.zeros((n_upd, 3))
        self.pose_cov = np.zeros((n_upd, 3, 3))
        self.hyp_offsets = np.zeros(n_upd + 1, dtype=np.int64)
        self.hyp_pose_list: list[np.ndarray] = []
        self.hyp_prob_list: list[np.ndarray] = []
        self.diag_n = np.zeros(n_upd, dtype=np.int32)
        self.diag_maxp = np.zeros(n_upd)
        self.diag_cpu = np.zeros(n_upd)
        self.diag_level = np.zeros(n_upd, dtype=np.uint8)
        self.last_sure = False  # the last update's level OK by every rule but fit.monitor_unsure_ratio
        self.level_hold = LevelHold(cfg.output.ok_hold_s, cfg.output.ok_hold_after_warn_s)
        self.diag_reason: list[str] = []  # per update: the level rule that made it WARN ("" at OK)
        self.diag_mode: list[str] = []
        self.belief_t: list[int] = []
        self.belief: list[np.ndarray] = []
        self.grid_t: list[int] = []
        self.grids: list[np.ndarray] = []
        self.grid_origin: list[tuple[float, float]] = []
        self.polar_t: list[int] = []
        self.polars: list[np.ndarray] = []
        self.next_belief = self.next_snapshot = t_start
        self.belief_ns = int(round(cfg.output.belief_period_s * 1e9))
        self.snapshot_ns = int(round(cfg.output.snapshot_period_s * 1e9))
        self.first_tracking_update = -1
        self.following = False  # the published estimate continues a lost track (published_hypothesis)
        self.n_total = 0
        self.n_compass_gated = 0  # heading_source auto: updates whose compass reading failed the gate
        self.drift_rad_per_m = 0.0  # odometry's heading drift per metre, learnt while tracking (drift_*)
        self.drift_learnt_m = 0.0  # the travel it was learnt over
        self.n_structure = 0  # updates with a structural heading reading
        self.n_spawns = 0  # times heading hypotheses were made
        self.n_branch_merges = 0  # heading hypotheses merged into a twin at the same heading
        self.max_branches = 1

    # ----------------------------------------------------------------------------- set-up pieces

    def _structure_setup(self) -> _StructureInputs | None:
        """The wall directions of the map and the readings' end points (frame odom), when the heading comes
        from the structure (``structure.mode``: ``auto`` without a compass topic, or ``on``)."""
        sc = self.cfg.structure
        has_compass = self.inputs.compass_t_ns.size > 0
        if sc.mode == StructureMode.off or (sc.mode == StructureMode.auto and has_compass):
            return None
        if self.cfg.local_grid.heading_source == HeadingSource.estimate:
            return None
        if not has_compass:
            warnings.warn(
                f"{self.inputs.source_log or 'the log'}: no compass ({self.cfg.topics.compass!r} is absent "
                "or empty): the heading comes from the walls' directions against the map, with one heading "
                "hypothesis per candidate (structure.mode)",
                stacklevel=2,
            )
        s = self.sensor_odom
        r = self.inputs.reading_range_m
        use = self.echo & (r <= sc.max_range_m)
        idx = np.flatnonzero(use)
        end_x = s[idx, 0] + r[idx] * np.cos(s[idx, 2])
        end_y = s[idx, 1] + r[idx] * np.sin(s[idx, 2])
        grid = self.hmap.occupancy
        mapdirs = structure.MapDirections(grid, self.hmap.params.resolution_m, pair_min_m=sc.pair_min_m,
                                          pair_max_m=sc.pair_max_m, smooth_deg=sc.smooth_deg)  # fmt: skip
        t = self.inputs.reading_t_ns[idx]
        field, far = build_likelihood_field(self.inputs.grid, sigma_hit_m=sc.evidence_sigma_m, max_dist_m=2.0,
                                            dist_m=self.map_distance())
        return _StructureInputs(mapdirs, t, end_x, end_y, field, far)

    def map_distance(self) -> np.ndarray:
        """The map's distance transform, once per replay (shared by the structural evidence and the fit)."""
        if self._map_dist is None:
            self._map_dist = map_distance_m(self.inputs.grid)
        return self._map_dist

    def load_kernels(self) -> None:
        """Load every per-update kernel once before the loop (:func:`_load_kernels`)."""
        data_upd = np.flatnonzero(self.have_data_upd)
        if not (data_upd.size and self.hmap.n_nodes):
            return
        k0 = int(data_upd[0])
        lo0, hi0 = int(self.win_lo[k0]), int(self.win_hi[k0])
        window = (self.sensor_odom[lo0:hi0], self.odo_upd[k0], 0.0, self.rng_used[lo0:hi0],
                  self.half_angle[lo0:hi0], self.echo[lo0:hi0])  # fmt: skip
        _load_kernels(self.cfg, self.hmap, window, self.range_max[lo0:hi0], self.grid_args, self.ovt_tables,
                      self.max_shift_sectors)  # fmt: skip
        if self.structure is not None:
            self.structural_offsets(k0)

    # ------------------------------------------------------------------------------ one update

    def update(self, k: int) -> None:
        """Update k: odometry increment, then every heading hypothesis's §2-§4 steps, their weights, the
        outputs."""
        odo = self.odo_upd[k]
        prev = self.prev_odo
        dp = _rot(-float(prev[2]), odo[:2] - prev[:2])
        dth = float(odo[2] - prev[2])
        motion = _Motion(dp, dth, float(math.hypot(dp[0], dp[1])))
        self.prev_odo = odo
        have_data = bool(self.have_data_upd[k])
        # with the 2-D fit a tracked heading is measured by the fit itself (eq. 8 with the fitted rotation):
        # the structural reading is needed only while searching (and to make heading hypotheses)
        fit_tracks = self.fit_on and all(b.mode == MODE_TRACKING for b in self.branches)
        offsets = (self.structural_offsets(k) if self.structure is not None and have_data and not fit_tracks
                   else None)  # fmt: skip
        if offsets and self.spawn_pending:
            self.spawn_heading_hypotheses(k, offsets)
        seen: list[_Observation] = []
        for loc in self.branches:
            seen.append(self.branch_update(loc, k, motion, have_data, offsets))
        best = self.weigh_heading_hypotheses(have_data)
        self.record_update(k, have_data, seen[best] if best < len(seen) else _Observation())

    def structural_offsets(self, k: int) -> list[tuple[float, float]]:
        """The rotations odom -> map (rad, with strength) that the wall directions of the last
        ``structure.window_s`` give at update k; empty when too few point pairs (:mod:`structure`)."""
        st, sc = self.structure, self.cfg.structure
        assert st is not None
        t = int(self.upd_t[k])
        lo = int(np.searchsorted(st.t_ns, t - int(sc.window_s * 1e9), side="right"))
        hi = int(np.searchsorted(st.t_ns, t, side="right"))
        if hi - lo > sc.max_points:
            pick = lo + (np.arange(sc.max_points) * (hi - lo)) // sc.max_points
        else:
            pick = np.arange(lo, hi)
        h_obs, n_pairs = structure.observed_histogram(
            st.end_x[pick], st.end_y[pick], pair_min_m=sc.pair_min_m, pair_max_m=sc.pair_max_m,
            smooth_bins=st.mapdirs.smooth_bins,
        )  # fmt: skip
        if n_pairs < sc.min_pairs:
            return []
        self.n_structure += 1
        return structure.structural_offsets(h_obs, st.mapdirs, min_ratio=sc.peak_ratio,
                                            max_peaks=sc.max_peaks)  # fmt: skip

    def spawn_heading_hypotheses(self, k: int, offsets: list[tuple[float, float]]) -> None:
        """One heading hypothesis (a :class:`_Localizer` searching globally) per candidate heading
        yaw_odom + delta (+ pi). At the start they replace the odometry-yaw guess; after a lost track the
        lost hypothesis stays (a false alarm keeps its place) and the others join it at equal weight."""
        yaw = float(self.odo_upd[k][2])
        candidates = [_wrap(h) for h, _ in _structural_headings(offsets, yaw)]
        var = math.radians(self.cfg.structure.gate_deg) ** 2
        keep = [b for b in self.branches if self.n_spawns > 0 and b.mode == MODE_GLOBAL and len(b.hyps)]
        w0 = max((b.log_w for b in keep), default=0.0)
        new = list(keep)
        sep = math.radians(self.cfg.structure.branch_separation_deg)
        for theta in candidates:
            if any(abs(_wrap(theta - b.theta_hat)) < sep for b in new):
                continue
            new.append(self.branches[0].branch(theta, var, w0))
        eps = self.cfg.structure.lost_new_weight
        if eps is not None and len(new) > len(keep) and any(b.track_reported_ok for b in keep):
            # a sure track was lost: its heading keeps the weight 1 - eps, the new ones share eps (the
            # initialization prior of eq. 1's hypotheses, for the heading)
            for b in keep:
                b.log_w += math.log(1.0 - eps)
            share = math.log(eps / (len(new) - len(keep)))
            for b in new[len(keep):]:
                b.log_w = w0 + share
        self.branches = new
        self._normalize_branch_weights()
        self.spawn_pending = False
        self.n_spawns += 1
        self.max_branches = max(self.max_branches, len(new))

    def _normalize_branch_weights(self) -> None:
        w = np.array([b.log_w for b in self.branches])
        m = float(w.max())
        lse = m + math.log(float(np.exp(w - m).sum()))
        for b in self.branches:
            b.log_w -= lse

    def merge_heading_hypotheses(self) -> list[_Localizer]:
        """Heading hypotheses that came to the same heading (within ``structure.branch_merge_deg``: searching,
        each follows its nearest structural heading) are one: the more probable one stays, with both
        weights. Two copies would split one heading's probability between them, and the uniqueness test,
        which weighs a place by its heading hypothesis's probability, would never pass."""
        tol = self.cfg.structure.branch_merge_deg
        if tol is None or len(self.branches) < 2:
            return self.branches
        headings = np.array([b.theta_hat for b in self.branches])
        weights = np.array([b.log_w for b in self.branches])
        idx, log_w = merge_same_headings(headings, weights, math.radians(tol))
        if idx.size < len(self.branches):
            self.n_branch_merges += len(self.branches) - idx.size
            self.branches = [self.branches[int(i)] for i in idx]
            for b, w in zip(self.branches, log_w, strict=True):
                b.log_w = float(w)
        return self.branches

    def weigh_heading_hypotheses(self, have_data: bool) -> int:
        """Bayes over the heading hypotheses: each one's weight times its update evidence (its hypotheses'
        mass before normalization), the drop per update capped like ``hypotheses.max_loglik_drop``; the
        improbable ones dropped; a unique one (it switched to tracking) ends the others. Returns the index
        of the most probable."""
        branches = self.branches
        if len(branches) == 1:
            b = branches[0]
            if b.mode == MODE_TRACKING:
                self.spawn_pending = False
            elif self.structure is not None and b.mode == MODE_GLOBAL and b.lost_track:
                b.lost_track = False
                self.spawn_pending = True
            return 0
        tracking = [i for i, b in enumerate(branches) if b.mode == MODE_TRACKING]
        if tracking:
            winner = branches[tracking[0]]
            winner.log_w = 0.0
            self.branches = [winner]
            return 0
        if have_data:
            incr = np.array([-math.inf if b.last_log_mass is None else b.last_log_mass for b in branches])
            if np.isfinite(incr).any():
                cap = self.cfg.hypotheses.max_loglik_drop
                if cap is not None:
                    incr = np.maximum(incr, float(incr.max()) - cap)
                for b, d in zip(branches, incr, strict=True):
                    b.log_w += float(d)
                self._normalize_branch_weights()
            for b in branches:
                b.last_log_mass = None
        branches = self.merge_heading_hypotheses()
        # a heading the structure offers stays a hypothesis while the search goes on: its weight is floored,
        # not dropped (once dropped, nothing would bring the true heading back)
        floor = math.log(self.cfg.structure.branch_min_probability)
        if any(b.log_w < floor for b in branches):
            for b in branches:
                b.log_w = max(b.log_w, floor)
            self._normalize_branch_weights()
        return int(np.argmax([b.log_w for b in branches]))

    def branch_update(
        self,
        loc: _Localizer,
        k: int,
        motion: _Motion,
        have_data: bool,
        offsets: list[tuple[float, float]] | None,
    ) -> _Observation:
        """§2-§4 for one heading hypothesis: eq. 7, the heading reading, the local grid, the orientation
        (eq. 3-8), the position (eq. 1-2, IMM, soft gating, hypotheses) and the uniqueness test."""
        lg, oc = self.cfg.local_grid, self.cfg.orientation
        odo = self.odo_upd[k]
        dth = motion.dth + self.drift_rad_per_m * motion.dist  # the odometry turn, its learnt drift added
        u = _rot(loc.theta_hat + 0.5 * dth, motion.dp)
        theta_bar = loc.theta_hat + dth  # eq. 7
        theta_pred = theta_bar
        loc.theta_var += (oc.sigma_per_rad * abs(motion.dth)) ** 2 + (oc.sigma_per_m * motion.dist) ** 2
        loc.travel_since_global_m += motion.dist
        loc.track_travel_m += motion.dist
        if self.fit_on:
            # with the fit, turning on the spot shows new walls as driving does (fit.turn_travel_m_per_rad)
            loc.travel_since_global_m += self.cfg.fit.turn_travel_m_per_rad * abs(motion.dth)

        compass = None if self.compass_upd is None else float(self.compass_upd[k])  # type: ignore[index]
        reading, compass_ok = self.heading_reading(compass, offsets, theta_bar, odo, loc.mode,
                                                   loc.track_reported_ok)  # fmt: skip
        if compass is not None and self.structure is None:
            self.judge_compass(loc, compass_ok, motion.dist)
        hf = self.predict_heading_filter(loc, motion)
        theta_used = reading if (compass_ok and reading is not None) else theta_bar
        if hf is not None:
            theta_used = theta_bar  # the structural candidates go into the filter, all of them
            self.filter_structure(hf, offsets, theta_bar, odo)
        elif self.structure is not None and compass_ok and reading is not None:
            # the structural heading is the measurement of eq. 8 (Theta_M := reading) in every mode
            theta_bar = orientation_update(reading, theta_bar, self.cfg.structure.k)
            theta_used = theta_bar
        elif lg.heading_source == HeadingSource.auto and compass_ok and loc.mode != MODE_TRACKING:
            # no OVT reference while searching globally: the accepted compass is the measurement of eq. 8
            # (Theta_M := compass), so odometry drift cannot carry theta_bar out of the gate
            theta_bar = orientation_update(theta_used, theta_bar, oc.k)

        seen = _Observation()
        placed = ref = None
        n_occ = ref_sectors = 0
        lo_k, hi_k = int(self.win_lo[k]), int(self.win_hi[k])
        if have_data:
            seen, placed, n_occ = self.observe(k, theta_used)
            tracking = loc.mode == MODE_TRACKING and len(loc.hyps) > 0
            if self.want_polar and oc.reference == PolarReference.map and tracking:
                ref, ref_sectors = self.map_reference(loc, k, placed)
        # ---- orientation (§3)
        theta_hat = theta_bar
        if oc.method == OrientationMethod.compass and compass is not None:
            theta_hat = float(compass)
            loc.theta_var = math.radians(oc.theta_m_sigma_deg) ** 2
        elif oc.method == OrientationMethod.ovt and seen.states is not None and seen.polar is not None:
            if oc.reference == PolarReference.previous and loc.prev_polar is not None:
                ref = loc.prev_polar
                ref_sectors = int(np.count_nonzero(ref))
            if ref is not None and n_occ >= oc.min_occupied_cells and ref_sectors >= 3:
                theta_m = step_matching_orientation(
                    seen.polar, ref, theta_used, theta_bar, self.max_shift_sectors, oc.tie_tolerance
                )
                if hf is not None:
                    sc = self.cfg.structure
                    if sc.filter_ovt_sigma_deg is not None:
                        hf.add_headings(np.array([_wrap(theta_m - theta_bar)]), np.ones(1),
                                        math.radians(sc.filter_ovt_sigma_deg), sc.filter_floor)  # fmt: skip
                else:
                    theta_hat = float(orientation_update(theta_m, theta_bar, oc.k))  # eq. 8
                    loc.theta_var = (oc.k**2 * loc.theta_var
                                     + (1 - oc.k) ** 2 * math.radians(oc.theta_m_sigma_deg) ** 2)  # fmt: skip
            if hf is not None:
                theta_hat = self.filter_estimate(loc, hf, k, theta_bar, placed, u)
            if oc.reference == PolarReference.previous:
                loc.prev_polar = np.roll(seen.polar, -int(round(_wrap(theta_used - theta_hat) / self.alpha)))
            rebuild = not compass_ok or hf is not None
            if rebuild and abs(_wrap(theta_hat - theta_used)) >= math.radians(oc.rebuild_grid_deg):
                # the grid again, along the corrected heading (the polar histogram is not needed again)
                observe(self.sensor_odom[lo_k:hi_k], odo, theta_hat, self.rng_used[lo_k:hi_k],
                        self.half_angle[lo_k:hi_k], self.echo[lo_k:hi_k], self.grid_args, self.ovt_tables,
                        oc.mean_threshold, False, np.empty((3, hi_k - lo_k)), seen.states,
                        np.empty(0))  # fmt: skip
        theta_hat = self.compass_reinit(loc, compass, theta_hat, motion.dist)
        loc.theta_hat = _wrap(theta_hat)
        loc.beams = None
        if have_data and loc.fitter is not None and placed is not None:
            loc.beams = loc.fitter.beams(placed, self.inputs.reading_range_m[lo_k:hi_k],
                                         self.range_max[lo_k:hi_k], self.echo[lo_k:hi_k],
                                         rotate_rad=_wrap(loc.theta_hat - theta_used))  # fmt: skip

        # ---- position (§2, §4)
        n = lg.size_cells
        if seen.states is not None:
            hx = np.empty((n, 3), dtype=np.int32)
            hy = np.empty((n, 3), dtype=np.int32)
            weighted_histograms(seen.states, loc.w, hx, hy)
        else:
            hx = hy = np.zeros((n, 3), dtype=np.int32)
        was = loc.mode
        xy0 = loc.tracked_xy() if was == MODE_TRACKING else None
        loc.position_update(hx, hy, u, motion.dist, have_data)
        if xy0 is not None and loc.mode == MODE_TRACKING:
            xy1 = loc.tracked_xy()
            if xy1 is not None:
                loc.note_correction(int(self.upd_t[k]), xy1 - xy0 - u)
        if was == MODE_TRACKING and loc.mode == MODE_TRACKING and loc.fit_rotation is not None:
            # the fitted rotation is Theta_M of eq. 8 (Theta_M = theta_hat + rotation)
            kf = self.cfg.fit.k_heading if self.fit_on else loc.monitor_k_heading
            loc.theta_hat = _wrap(loc.theta_hat + (1.0 - kf) * loc.fit_rotation)
            loc.theta_var = kf**2 * loc.theta_var + (1 - kf) ** 2 * math.radians(oc.theta_m_sigma_deg) ** 2
        sure_track = (was == MODE_TRACKING and loc.mode == MODE_TRACKING and k > 0
                      and self.last_sure)  # fmt: skip
        # searching globally, an accepted compass is an absolute heading measurement of its own
        compass_search = (self.cfg.orientation.drift_from_compass and was == MODE_GLOBAL and compass_ok
                          and self.structure is None and not loc.compass_distrusted)  # fmt: skip
        learns = self.cfg.orientation.drift_with_fit or not self.fit_on
        if learns and len(self.branches) == 1 and (sure_track or compass_search):
            # only from a track the localizer is sure of (level OK the update before), or from the compass
            self.learn_drift(_wrap(loc.theta_hat - theta_pred), motion.dist)
        if placed is not None and len(self.branches) > 1:
            loc.last_log_mass = self.heading_evidence(loc, k, placed)
        if have_data and was == MODE_TRACKING and loc.mode == MODE_TRACKING:
            loc.challenge(hx, hy)
            loc.note_pull(hx, hy)
        if was == MODE_TRACKING and loc.mode == MODE_GLOBAL:
            loc.lost_track = True
        if have_data:
            loc.check_unique(math.exp(loc.log_w) if len(self.branches) > 1 else 1.0)
        return seen

    def predict_heading_filter(self, loc: _Localizer, motion: _Motion) -> HeadingFilter | None:
        """``structure.filter``: the heading belief of a tracked heading hypothesis without a compass, begun
        at the first tracked update around theta_hat (std from its variance), and its prediction (eq. 7's
        variance, plus ``filter_process_deg``); None while searching globally (the belief is dropped), and
        where the 2-D fit measures the heading itself (``fit.mode`` on: laser logs; the same accuracy on
        their windows with the filter, 11-13 % slower)."""
        sc, oc = self.cfg.structure, self.cfg.orientation
        if self.structure is None or not sc.filter or self.fit_on:
            return None
        if loc.mode != MODE_TRACKING or not len(loc.hyps):
            loc.heading_filter = None
            return None
        hf = loc.heading_filter
        if hf is None:
            hf = loc.heading_filter = HeadingFilter(sc.filter_half_deg, sc.filter_step_deg)
            hf.start(math.sqrt(loc.theta_var))
        var = ((oc.sigma_per_rad * motion.dth) ** 2 + (oc.sigma_per_m * motion.dist) ** 2
               + math.radians(sc.filter_process_deg) ** 2)  # fmt: skip
        hf.predict(math.sqrt(var))
        return hf

    def filter_structure(
        self, hf: HeadingFilter, offsets: list[tuple[float, float]] | None, theta_bar: float, odo: np.ndarray
    ) -> None:
        """Every structural candidate heading (both halves of each correlation peak) as one reading of the
        heading filter, weighted by its peak's strength."""
        sc = self.cfg.structure
        if not offsets or sc.filter_sigma_deg is None:
            return
        yaw = float(odo[2])
        cands = _structural_headings(offsets, yaw)
        c = np.array([_wrap(h - theta_bar) for h, _ in cands])
        s = np.array([st for _, st in cands])
        near = np.abs(c) <= math.radians(sc.filter_half_deg) + 3 * math.radians(sc.filter_sigma_deg)
        if near.any():
            hf.add_headings(c[near], s[near], math.radians(sc.filter_sigma_deg), sc.filter_floor)

    def filter_estimate(
        self, loc: _Localizer, hf: HeadingFilter, k: int, theta_bar: float, placed: np.ndarray | None,
        u: np.ndarray,
    ) -> float:
        """The window's end points scored in the likelihood field at the tracked position (moved by this
        update's odometry) for every offset of the filter, then the filter's estimate: theta_hat = theta_bar
        + the belief's mean (its variance becomes theta_var), and the belief re-centred on it."""
        if placed is not None:
            xy, _ = loc.hyps.state.combined()
            best = int(np.argmax(loc.hyps.log_p))
            poses = np.zeros((hf.offsets.size, 3))
            poses[:, 0] = xy[best, 0] + u[0]
            poses[:, 1] = xy[best, 1] + u[1]
            poses[:, 2] = hf.offsets  # the placement is along theta_bar: yaw = the offset
            scored = self.echo_loglik(k, placed, poses)
            if scored is not None:
                hf.add_log_likelihood(scored[0] * (self.cfg.structure.filter_evidence_weight / scored[1]))
        mean, var = hf.estimate()
        hf.recentre(mean)
        loc.theta_var = var
        return theta_bar + mean

    def learn_drift(self, correction_rad: float, dist_m: float) -> None:
        """An update's heading correction (after eq. 8, minus eq. 7's prediction) moves the learnt odometry
        drift per metre by correction / L (an integral term: a constant drift leaves no steady heading error);
        L is ``orientation.drift_travel_m`` plus the travel learnt so far, at most ``drift_travel_max_m``."""
        oc = self.cfg.orientation
        if oc.drift_travel_m is None or dist_m < oc.drift_min_step_m:
            return
        if abs(correction_rad) > math.radians(oc.drift_max_correction_deg):
            return
        bound = math.radians(oc.drift_max_deg_per_m)
        scale = oc.drift_travel_m
        if oc.drift_travel_max_m is not None:
            scale = min(max(oc.drift_travel_max_m, scale), scale + self.drift_learnt_m)
        self.drift_learnt_m += dist_m
        self.drift_rad_per_m = min(bound, max(-bound, self.drift_rad_per_m + correction_rad / scale))

    def echo_loglik(self, k: int, placed: np.ndarray, poses: np.ndarray) -> tuple[np.ndarray, int] | None:
        """The log-likelihood of update k's echo end points (placed along a heading, (3, K) from
        :meth:`observe`; at most ``structure.evidence_beams``, evenly thinned) in the map's likelihood field
        at each of ``poses`` (N, 3: map position, and a rotation about the robot), and how many end points
        it sums; None without echoes."""
        st, sc = self.structure, self.cfg.structure
        assert st is not None
        lo_k, hi_k = int(self.win_lo[k]), int(self.win_hi[k])
        echo = np.flatnonzero(self.echo[lo_k:hi_k])
        if echo.size == 0:
            return None
        if echo.size > sc.evidence_beams:
            echo = echo[(np.arange(sc.evidence_beams) * echo.size) // sc.evidence_beams]
        beams = np.ascontiguousarray(placed[:, echo].T)
        out = np.empty(poses.shape[0])
        g = self.inputs.grid
        ranges = np.ascontiguousarray(self.inputs.reading_range_m[lo_k:hi_k][echo])
        likelihood_field_loglik(poses, beams, ranges,
                                np.ascontiguousarray(self.range_max[lo_k:hi_k][echo]), st.field, st.field_far,
                                g.origin_x_m, g.origin_y_m, g.resolution_m, sc.evidence_z_hit,
                                1.0 - sc.evidence_z_hit, COMBINE_PRODUCT, out)  # fmt: skip
        return out, int(echo.size)

    def heading_evidence(self, loc: _Localizer, k: int, placed: np.ndarray) -> float | None:
        """log sum_j P(h_j) p(z | h_j, theta): the window's echo end points (placed along this heading
        hypothesis's theta, (3, K) from :meth:`observe`) scored in the map's likelihood field at each of its
        hypotheses (``structure.evidence_*``); None without hypotheses or echoes."""
        if self.structure is None or not len(loc.hyps):
            return None
        xy, _ = loc.hyps.state.combined()
        poses = np.zeros((xy.shape[0], 3))
        poses[:, :2] = xy  # the placement is map-aligned already: the pose's yaw is 0
        scored = self.echo_loglik(k, placed, poses)
        if scored is None:
            return None
        score = loc.hyps.log_p + scored[0] * (self.cfg.structure.evidence_weight / scored[1])
        top = float(score.max())
        return top + math.log(float(np.exp(score - top).sum()))

    def heading_reading(
        self,
        compass: float | None,
        offsets: list[tuple[float, float]] | None,
        theta_bar: float,
        odo: np.ndarray,
        mode: str,
        lost_sure_track: bool = False,
    ) -> tuple[float | None, bool]:
        """The absolute heading measurement of this update [rad] and whether it is used: the compass (per
        ``local_grid.heading_source``, gated against eq. 7's theta_bar in ``auto``), or without one the
        structural heading nearest theta_bar, gated by ``structure.gate_deg`` (``search_gate_deg`` while
        searching globally, ``lost_search_gate_deg`` while the search began with a lost sure track)."""
        hs = self.cfg.local_grid.heading_source
        if self.structure is None:
            if compass is None:
                return None, False
            if hs == HeadingSource.compass:
                return compass, True
            if hs == HeadingSource.auto:
                ok = abs(_wrap(compass - theta_bar)) <= self.gate_rad  # innovation gate against eq. 7
                self.n_compass_gated += not ok
                return compass, ok
            return compass, False
        if not offsets:
            return None, False
        yaw = float(odo[2])
        cands = [h for h, _ in _structural_headings(offsets, yaw)]
        sc = self.cfg.structure
        if mode == MODE_TRACKING:
            gate_deg = sc.gate_deg
        elif lost_sure_track and sc.lost_search_gate_deg is not None:
            gate_deg = sc.lost_search_gate_deg
        else:
            gate_deg = sc.search_gate_deg
        gate = math.radians(gate_deg)
        nearest = min(cands, key=lambda c: abs(_wrap(c - theta_bar)))
        reading = theta_bar + _wrap(nearest - theta_bar)
        return reading, abs(reading - theta_bar) <= gate

    def observe(self, k: int, heading: float) -> tuple[_Observation, np.ndarray, int]:
        """§2 and eq. 3-5: the local grid of update k's window along ``heading`` and its OVT polar histogram;
        also the readings placed relative to the robot (3, K) and the occupied cell count."""
        lg, oc = self.cfg.local_grid, self.cfg.orientation
        lo_k, hi_k = int(self.win_lo[k]), int(self.win_hi[k])
        placed = np.empty((3, hi_k - lo_k))
        states = np.empty((lg.size_cells, lg.size_cells), dtype=np.int8)
        polar = np.empty(oc.sectors) if self.want_polar else None
        n_occ = observe(self.sensor_odom[lo_k:hi_k], self.odo_upd[k], heading, self.rng_used[lo_k:hi_k],
                        self.half_angle[lo_k:hi_k], self.echo[lo_k:hi_k], self.grid_args, self.ovt_tables,
                        oc.mean_threshold, self.want_polar, placed, states,
                        polar if polar is not None else np.empty(0))  # fmt: skip
        return _Observation(states, polar), placed, n_occ

    def map_reference(self, loc: _Localizer, k: int, placed: np.ndarray) -> tuple[np.ndarray, int]:
        """The reference of eq. 6: the polar histogram of the local grid the map predicts for the same
        readings, seen from the tracked estimate; and its number of non-zero sectors."""
        oc, hmap = self.cfg.orientation, self.hmap
        lo_k, hi_k = int(self.win_lo[k]), int(self.win_hi[k])
        bxy, _ = loc.hyps.state.combined()
        ref = np.empty(oc.sectors)
        n = map_reference_polar(hmap.occupancy, hmap.origin_x_m, hmap.origin_y_m, hmap.params.resolution_m,
                                placed, float(bxy[0, 0]), float(bxy[0, 1]), self.half_angle[lo_k:hi_k],
                                self.range_max[lo_k:hi_k], self.cone_rays, self.grid_args, self.ovt_tables,
                                oc.mean_threshold, ref)  # fmt: skip
        return ref, n

    def judge_compass(self, loc: _Localizer, accepted: bool, dist: float) -> None:
        """A compass that its gate refuses over ``orientation.distrust_travel_m`` of a holding track is
        distrusted until a reading passes the gate again."""
        limit = self.cfg.orientation.distrust_travel_m
        if accepted or limit is None:
            loc.refused_travel_m, loc.compass_distrusted = 0.0, False
        elif loc.mode == MODE_TRACKING:
            loc.refused_travel_m += dist
            loc.compass_distrusted = loc.compass_distrusted or loc.refused_travel_m >= limit

    def compass_reinit(self, loc: _Localizer, compass: float | None, theta_hat: float, dist: float) -> float:
        """A kidnap turns the robot too: after a lost track the compass re-initializes theta_hat when they
        differ by more than ``orientation.reinit_deg``; while searching globally, a compass that disagrees by
        a steady offset over ``reinit_travel_m`` does so as well (a magnetic disturbance is local)."""
        oc = self.cfg.orientation
        if loc.compass_distrusted:
            compass = None  # biased for a stretch: the heading is the track's (judge_compass)
        if loc.heading_lost:
            loc.heading_lost = False
            if compass is not None and abs(_wrap(float(compass) - theta_hat)) > math.radians(oc.reinit_deg):
                theta_hat = float(compass)
                loc.theta_var = math.radians(10.0) ** 2
        if compass is not None and loc.mode == MODE_GLOBAL and oc.reinit_travel_m is not None:
            # A kidnap during the global search (or right after a false alarm) is not a gate failure, so
            # nothing above re-initializes theta_hat, and the gated compass is refused for ever. A compass
            # that disagrees by > reinit_deg by a *constant* offset over reinit_travel_m of travel is a
            # turned robot; a magnetic disturbance changes with position (§1, §6) and stays local.
            off = _wrap(float(compass) - theta_hat)
            if abs(off) > math.radians(oc.reinit_deg):
                if loc.off_travel_m == 0.0:
                    loc.off_first, loc.off_mean, loc.off_n = off, 0.0, 0
                rel = _wrap(off - loc.off_first)  # offsets relative to the first: no wrap at +-pi
                loc.off_n += 1
                loc.off_mean += (rel - loc.off_mean) / loc.off_n
                loc.off_travel_m += max(dist, 1e-9)
                if abs(rel - loc.off_mean) > math.radians(oc.reinit_spread_deg):
                    loc.off_travel_m = 0.0  # the offset moved: a disturbance, not a turned robot
                elif loc.off_travel_m >= oc.reinit_travel_m:
                    theta_hat = _wrap(loc.off_first + loc.off_mean + theta_hat)
                    loc.theta_var = math.radians(10.0) ** 2
                    loc.off_travel_m = 0.0
                    loc.n_heading_reinit += 1
            else:
                loc.off_travel_m = 0.0
        return theta_hat

    # ------------------------------------------------------------------------------- outputs

    def published_hypothesis(
        self, k: int, mode: str, hp_all: np.ndarray, pr_all: np.ndarray, best_i: int, sure: bool
    ) -> int:
        """Which hypothesis of update k (rows of ``hp_all`` (H, 3), probabilities ``pr_all`` (H,), the most
        probable heading's best at ``best_i``; ``mode`` the heading hypothesis's, tracking or global) is the
        published estimate: the best one, except while searching after a track reported sure (``sure``,
        that track's; ``output.switch_ratio``). Then the estimate
        continues the last published one: the most probable hypothesis within ``output.follow_radius_m``
        and ``follow_heading_deg`` of it, of any heading hypothesis, until the best is ``switch_ratio``
        times as probable. A search that moves off it publishes the best until the next track."""
        ratio = self.cfg.output.switch_ratio
        if mode == MODE_TRACKING:
            self.following = ratio is not None and (sure or not self.cfg.output.follow_sure_only)
            return best_i
        if not self.following or ratio is None or k == 0:
            return best_i
        oc = self.cfg.output
        prev = self.pose[k - 1]
        d = np.hypot(hp_all[:, 0] - prev[0], hp_all[:, 1] - prev[1])
        turn = np.abs(wrap_angle(hp_all[:, 2] - prev[2]))
        near = np.flatnonzero((d <= oc.follow_radius_m) & (turn <= math.radians(oc.follow_heading_deg)))
        if near.size == 0:
            self.following = False
            return best_i
        j = int(near[np.argmax(pr_all[near])])
        if pr_all[best_i] > ratio * pr_all[j]:
            self.following = False
            return best_i
        return j

    def record_update(self, k: int, have_data: bool, seen: _Observation) -> None:
        """The outputs of update k: the published position and heading (:meth:`published_hypothesis`: the
        most probable heading hypothesis's best, or while searching the one continuing a lost track), the
        covariance of the whole belief around it, every live hypothesis, diagnostics, belief and snapshots."""
        cfg, hmap = self.cfg, self.hmap
        lg, oc = cfg.local_grid, cfg.orientation
        t = int(self.upd_t[k])
        weights = [math.exp(b.log_w) for b in self.branches]
        bi = 0 if len(weights) == 1 else max(range(len(weights)), key=weights.__getitem__)
        loc = self.branches[bi]
        if loc.mode == MODE_TRACKING and self.first_tracking_update < 0:
            self.first_tracking_update = k
        hyps = loc.hyps
        mode = loc.mode if have_data else MODE_NO_DATA
        pose, pose_cov = self.pose, self.pose_cov
        if len(hyps):
            xy, P = hyps.state.combined()
            p = hyps.p
            b = hyps.best()
            several = len(self.branches) > 1
            hp_list, pr_list = [], []
            best_i = b
            if not several:  # one heading: its hypotheses as they are
                hp = np.empty((len(hyps), 3))
                hp[:, :2] = xy
                hp[:, 2] = loc.theta_hat
                hp_list.append(hp)
                pr_list.append(p)
            n_before = 0
            others = []  # the other headings' (weight, probabilities, positions, covariances)
            for wb, other in zip(weights, self.branches if several else [], strict=False):
                if not len(other.hyps):
                    continue
                if other is loc:
                    best_i = n_before + b
                oxy, o_cov = other.hyps.state.combined()
                if other is not loc:
                    others.append((wb, other.hyps.p, oxy, o_cov))
                hp = np.empty((len(other.hyps), 3))
                hp[:, :2] = oxy
                hp[:, 2] = other.theta_hat
                hp_list.append(hp)
                pr_list.append(other.hyps.p * wb)
                n_before += hp.shape[0]
            hp_all = hp_list[0] if len(hp_list) == 1 else np.concatenate(hp_list)
            pr_all = pr_list[0] if len(pr_list) == 1 else np.concatenate(pr_list)
            j = self.published_hypothesis(k, loc.mode, hp_all, pr_all, best_i, loc.track_reported_ok)
            centre = hp_all[j, :2]
            d = xy - centre
            if len(hyps) == 1:  # what einsum gives for one term (0.0 + the product), without its set-up cost
                cov_xy = 0.0 + p[0] * (P[0] + d[0, :, None] * d[0, None, :])
            else:
                cov_xy = np.einsum("h,hab->ab", p, P + d[:, :, None] * d[:, None, :])
            c_xy, c_margin = loc.challenger_xy, loc.challenger_margin
            if loc.mode == MODE_GLOBAL and c_xy is not None and c_margin is not None:
                # not unique yet: the fresh search's best alternative is part of the belief, weighted by
                # its likelihood against the best hypothesis (logistic of the margin)
                w_c = 1.0 / (1.0 + math.exp(min(c_margin, 50.0)))
                dc = c_xy - centre
                cov_xy = (1.0 - w_c) * cov_xy + w_c * np.outer(dc, dc)
            if several:
                cov_xy = weights[bi] * cov_xy
            for wb, o_p, oxy, o_cov in others:
                # the other headings' hypotheses are part of the belief: their mass around the estimate
                do = oxy - centre
                cov_xy = cov_xy + np.einsum("h,hab->ab", o_p * wb, o_cov + do[:, :, None] * do[:, None, :])
            pose[k] = hp_all[j]
            pose_cov[k, :2, :2] = cov_xy
            self.hyp_pose_list.append(hp_all)
            self.hyp_prob_list.append(pr_all)
            self.n_total += hp_all.shape[0]
            self.diag_maxp[k] = float(pr_all.max())
        else:
            pose[k] = (pose[k - 1, 0], pose[k - 1, 1], loc.theta_hat) if k else (0.0, 0.0, loc.theta_hat)
            big = float(max(hmap.occupancy.shape) * hmap.params.resolution_m) ** 2
            pose_cov[k, :2, :2] = np.eye(2) * big
        pose_cov[k, 2, 2] = loc.theta_var
        self.hyp_offsets[k + 1] = self.n_total
        self.diag_n[k] = self.n_total - int(self.hyp_offsets[k])
        sigma_max = math.sqrt(_largest_eigenvalue_2x2(pose_cov[k, :2, :2]))
        compass = self.inputs.compass_t_ns.size > 0
        reason = warn_reason(cfg, loc, mode=mode, sigma_max_m=sigma_max, compass=compass, fit_on=self.fit_on)
        # the odometry drift and the log's fit reference learn from the updates the first rules let through
        self.last_sure = reason not in LEARNING_RULES
        reason = self.level_hold.apply(t, reason)
        unsure = reason != OK
        self.diag_reason.append(reason)
        self.diag_level[k] = 1 if unsure else 0
        loc.track_reported_ok = loc.track_reported_ok or (mode == MODE_TRACKING and not unsure)
        if self.last_sure and loc.fit_reference is not None and loc.fit_score is not None:
            loc.fit_reference.add(loc.fit_score)  # a sure track: the log's reference (fit.monitor_hold_*)
        self.diag_mode.append(mode)
        if t >= self.next_belief:
            self.belief_t.append(t)
            self.belief.append(_belief_image(loc))
            self.next_belief += self.belief_ns
        if t >= self.next_snapshot and seen.states is not None:
            self.grid_t.append(t)
            self.grids.append(seen.states.copy())
            half_m = 0.5 * lg.size_cells * lg.resolution_m
            self.grid_origin.append((float(pose[k, 0]) - half_m, float(pose[k, 1]) - half_m))
            polar = seen.polar
            if polar is None:
                polar, _ = ovt_polar_histogram(seen.states, resolution_m=lg.resolution_m, sectors=oc.sectors)
            self.polar_t.append(t)
            self.polars.append(polar.astype(np.float32))
            self.next_snapshot += self.snapshot_ns

    def record(self) -> LocalizationRecord:
        """The replay's :class:`LocalizationRecord` (after the last update)."""
        cfg, hmap, inputs = self.cfg, self.hmap, self.inputs
        lg, oc = cfg.local_grid, cfg.orientation
        base_t, base_odom, base_compass, anchor = _baselines(
            inputs, self.odom, self.upd_t, self.pose, self.first_tracking_update
        )
        sp = hmap.params.node_spacing_m
        meta = {  # the writer adds the standard keys (source_log, source_seed, ...)
            "hybrid_map_key": hmap.key,
            "hybrid_map_nodes": str(hmap.n_nodes),
            "baseline_anchor_t_ns": str(anchor),
            "compass_gated_updates": str(self.n_compass_gated),
            "heading_reinitializations": str(sum(b.n_heading_reinit for b in self.branches)),
            "false_alarms_overruled": str(sum(b.n_false_alarms for b in self.branches)),
            "challenger_exits": str(sum(b.n_challenge_exits for b in self.branches)),
            "track_jumps": str(sum(b.n_track_jumps for b in self.branches)),
            # the 2-D fit as resolved from fit.mode for this log: on, monitor or off
            "fit": "on" if self.fit_on else ("monitor" if self.branches[0].fit_monitor_only else "off"),
        }
        if oc.drift_travel_m is not None and (oc.drift_with_fit or not self.fit_on):
            # the odometry heading drift learnt by the end (orientation.drift_*), added to eq. 7
            meta["odometry_drift_deg_per_m"] = f"{math.degrees(self.drift_rad_per_m):.4f}"
        if self.structure is not None:
            meta["heading_source"] = "structure"
            meta["structure_readings"] = str(self.n_structure)
            meta["heading_hypotheses_made"] = str(self.n_spawns)
            meta["heading_hypotheses_max"] = str(self.max_branches)
            meta["heading_hypotheses_merged"] = str(self.n_branch_merges)
        return LocalizationRecord(
            source_log=inputs.source_log,
            source_metadata=dict(inputs.source_metadata),
            config_yaml=cfg.to_yaml(),
            grid=inputs.grid,
            pose_t_ns=self.upd_t.copy(),
            pose=self.pose,
            pose_cov=self.pose_cov,
            hyp_offsets=self.hyp_offsets,
            hyp_pose=np.concatenate(self.hyp_pose_list) if self.hyp_pose_list else np.zeros((0, 3)),
            hyp_prob=np.concatenate(self.hyp_prob_list) if self.hyp_prob_list else np.zeros(0),
            diag_n_hypotheses=self.diag_n,
            diag_max_probability=self.diag_maxp,
            diag_cpu_ms=self.diag_cpu,
            diag_level=self.diag_level,
            diag_mode=self.diag_mode,
            belief_t_ns=np.asarray(self.belief_t, dtype=np.int64),
            belief=self.belief,
            belief_resolution_m=sp,
            belief_origin=(hmap.lattice_origin_m[0] - 0.5 * sp, hmap.lattice_origin_m[1] - 0.5 * sp),
            baseline_odom_t_ns=base_t,
            baseline_odom_pose=base_odom,
            baseline_compass_pose=base_compass,
            local_grid_t_ns=np.asarray(self.grid_t, dtype=np.int64),
            local_grids=self.grids,
            local_grid_resolution_m=lg.resolution_m,
            polar_t_ns=np.asarray(self.polar_t, dtype=np.int64),
            polar_histograms=np.asarray(self.polars, dtype=np.float32).reshape(-1, oc.sectors),
            metadata=meta,
            local_grid_origin_m=np.asarray(self.grid_origin, dtype=np.float64).reshape(-1, 2),
            diag_reason=self.diag_reason,
        )


@dataclass
class _StructureInputs:
    """The map's wall directions and the echo end points (frame odom, stamps ascending) they are compared
    with (:mod:`structure`)."""

    mapdirs: structure.MapDirections
    t_ns: np.ndarray  # int64 (E,)
    end_x: np.ndarray  # float64 (E,) [m], frame odom
    end_y: np.ndarray  # float64 (E,) [m]
    field: np.ndarray  # float32 (H, W) likelihood field of the map (mcl.sensor.build_likelihood_field)
    field_far: float  # its value off the map


def _kernels_loaded() -> bool:
    """Whether this process already has the per-update kernels (or runs them as plain Python)."""
    loaded = getattr(tracking_step, "signatures", None)
    return loaded is None or len(loaded) > 0


def _load_kernels(
    cfg: LocalizerConfig,
    hmap: HybridMap,
    window: tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray, np.ndarray],
    range_max: np.ndarray,
    grid_args: tuple[int, float, float, float, float, float, float],
    ovt_tables: tuple[np.ndarray, np.ndarray, np.ndarray],
    max_shift_sectors: int,
) -> None:
    """Call every per-update kernel once on the first window and a throwaway localizer, before the loop.

    A fresh process loads each compiled kernel from numba's cache on its first call (5-70 ms each): without
    this, the first updates' CPU times in /diagnostics carry that one-time cost (the first global update
    70 ms, the first tracking update 48 ms, measured) and the per-update mean says 0.35 instead of 0.25 ms.
    The outputs are discarded; nothing of the replay's state is touched. Skipped when the kernels are
    already loaded in this process (or run as plain Python, NUMBA_DISABLE_JIT=1)."""
    if _kernels_loaded():
        return
    n = cfg.local_grid.size_cells
    oc = cfg.orientation
    placed = np.empty((3, window[0].shape[0]))
    states = np.empty((n, n), dtype=np.int8)
    polar = np.empty(oc.sectors)
    sensor, robot, heading, rng, half, echo = window
    observe(sensor, robot, heading, rng, half, echo, grid_args, ovt_tables, oc.mean_threshold, True, placed,
            states, polar)  # fmt: skip
    ref = np.empty(oc.sectors)
    node_xy = hmap.node_xy_m
    map_reference_polar(
        hmap.occupancy,
        hmap.origin_x_m,
        hmap.origin_y_m,
        hmap.params.resolution_m,
        placed,
        float(node_xy[0, 0]),
        float(node_xy[0, 1]),
        window[4],
        range_max,
        oc.cone_rays,
        grid_args,
        ovt_tables,
        oc.mean_threshold,
        ref,
    )
    step_matching_orientation(polar, ref, 0.0, 0.0, max_shift_sectors, oc.tie_tolerance)
    warm = _Localizer(cfg, hmap)
    hx = np.empty((n, 3), dtype=np.int32)
    hy = np.empty((n, 3), dtype=np.int32)
    weighted_histograms(states, warm.w, hx, hy)
    u = np.zeros(2)
    for count in (1, 2):
        warm.hyps = HypothesisSet(warm.n_models)
        warm.hyps.add(node_xy[:count].copy(), np.zeros(count), sigma_m=cfg.imm.initial_sigma_m)
        warm.mode = MODE_TRACKING if count == 1 else MODE_GLOBAL
        if count == 1:
            warm._tracking_step(hx, hy, u, 0.0)
        else:
            warm._search_step(hx, hy, u, 0.0)
            warm.match_in_window(hx, hy, node_xy[0].copy(), np.eye(2))
            imm.update(*imm.mix_predict(warm.hyps.state, warm.trans, u, warm.q_floor), np.zeros((2, 2)),
                       np.repeat(warm.R[None], 2, axis=0), np.zeros(2, dtype=bool))  # fmt: skip
    xy, log_l = warm.global_step(hx, hy)
    best_far_node(xy, log_l, 0.0, 0.0, cfg.hypotheses.challenger_distance_m)
    select_candidates(xy, log_l, count=cfg.hypotheses.candidates_per_global_step,
                      separation_m=cfg.hypotheses.candidate_separation_m)  # fmt: skip
    warm.hyps.merge(cfg.hypotheses.merge_distance_m)
    warm.last_node_log_l = log_l
    _belief_image(warm)


def _belief_image(loc: _Localizer) -> np.ndarray:
    """Probability over the node lattice, scaled 0..100 (int8 (LH, LW)).

    While searching globally: the posterior of every node from the last global step (its likelihood under
    the initialization prior) mixed with the hypotheses' mass; while tracking: the hypotheses' mass.
    """
    hmap = loc.hmap
    lh, lw = hmap.lattice_index.shape
    img = np.zeros((lh, lw))
    eps = loc.cfg.hypotheses.init_prior_weight
    if loc.mode == MODE_GLOBAL and loc.last_node_log_l is not None and hmap.n_nodes:
        w = np.exp(loc.last_node_log_l - loc.last_node_log_l.max())
        img.reshape(-1)[loc.lattice_flat] = eps * (w / w.sum())[loc.lattice_nodes]
    hyps = loc.hyps
    if len(hyps):
        xy, _ = hyps.state.combined()
        mass = (1.0 - eps if loc.mode == MODE_GLOBAL else 1.0) * hyps.p
        ox, oy = hmap.lattice_origin_m
        belief_add_hypotheses(img, xy, mass, ox, oy, hmap.params.node_spacing_m)
    out = np.empty((lh, lw), dtype=np.int8)
    belief_quantize(img, float(img.sum()), out)
    return out


def _baselines(
    inputs: LocalizerInputs, odom: _Odometry, upd_t: np.ndarray, pose: np.ndarray, first_tracking: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Calibrated odometry and odometry with compass heading, in frame map.

    Both are anchored at the localizer's pose at its first convergence (the first tracking update; the
    last update if it never converged): the true start is not known to the localizer. The compass
    baseline integrates the odometry's translation increments along the compass heading.
    """
    t = inputs.odom_t_ns
    op = inputs.odom_pose
    if upd_t.size == 0:
        return t.copy(), op.copy(), op.copy(), int(t[0])
    a = first_tracking if first_tracking >= 0 else upd_t.size - 1
    anchor_t = int(upd_t[a])
    ax, ay, ath = pose[a]
    o_a = odom.at(np.array([anchor_t]))[0]
    # odometry: A * O_a^-1 * O(t)
    rot = ath - o_a[2]
    c, s = math.cos(rot), math.sin(rot)
    dx = op[:, 0] - o_a[0]
    dy = op[:, 1] - o_a[1]
    base_odom = np.column_stack([ax + c * dx - s * dy, ay + s * dx + c * dy, wrap_angle(op[:, 2] + rot)])
    # compass: translation increments in the robot frame, rotated by the compass heading
    comp = _previous_sample(inputs.compass_t_ns, inputs.compass_heading_rad, t)
    if comp is None:
        return t.copy(), base_odom, base_odom.copy(), anchor_t
    heading = np.asarray(comp, dtype=np.float64)
    yaw = np.unwrap(op[:, 2])
    ddx = np.diff(op[:, 0])
    ddy = np.diff(op[:, 1])
    cy, sy = np.cos(yaw[:-1]), np.sin(yaw[:-1])
    fwd = cy * ddx + sy * ddy
    left = -sy * ddx + cy * ddy
    hmid = heading[:-1]
    px = np.concatenate([[0.0], np.cumsum(np.cos(hmid) * fwd - np.sin(hmid) * left)])
    py = np.concatenate([[0.0], np.cumsum(np.sin(hmid) * fwd + np.cos(hmid) * left)])
    j = int(np.clip(np.searchsorted(t, anchor_t, side="right") - 1, 0, t.size - 1))
    base_compass = np.column_stack([px - px[j] + ax, py - py[j] + ay, wrap_angle(heading)])
    return t.copy(), base_odom, base_compass, anchor_t
