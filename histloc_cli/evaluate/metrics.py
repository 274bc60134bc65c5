"""Error metrics of localization estimates against ground truth (maths only: arrays in, numbers out).

Everything ``histloc report`` writes into ``metrics.json`` is computed here, per *method*: each
localization estimate file (named after the method that made it, ``histloc`` or ``mcl``, or after the file
stem when several files share a method) and the two baselines the paper compares with, calibrated odometry
(``odometry``) and odometry with the compass heading (``compass``), both rebuilt from the run's ``/odom``
and ``/compass/heading`` and anchored at the true start pose (:mod:`histloc_cli.evaluate.baselines`), so
they do not depend on any estimate file. A run without odometry has no baselines, one without a compass
no ``compass``. The run may be any ROS 2 log (:mod:`histloc_cli.evaluate.truth`).

Definitions (binding; the report repeats them, from :data:`METRIC_DEFINITIONS`):

* **Pairing.** Each estimate stamp ``t_k`` is paired with the ground truth *interpolated at* ``t_k``
  (:mod:`histloc_cli.evaluate.sync`: linear in x, y, yaw, never across a kidnap). There is **no SE(2)
  alignment**: a global localizer must find the absolute pose, so any offset is error. Estimates stamped
  outside the ground truth's time span are not evaluated (``samples`` counts the ones that are). Every
  statistic is over samples (one per estimate), not weighted by time, like evo's APE.
* **Position error** ``e_k = ||(x, y)_est - (x, y)_gt||`` [m]; **orientation error**
  ``|wrap(yaw_est - yaw_gt)|`` [deg], wrapped to [0, 180]. For both: RMSE, mean, median, max, std
  (population, ``ddof = 0``). ``position_rmse_m`` equals evo's APE (translation part, RMSE) on the TUM pair
  the report exports.
* **Segments.** Kidnaps cut the run into segments; a sample stamped at or after a kidnap belongs to the
  segment that kidnap opens.
* **Convergence** (first segment) and **recovery** (each later segment): the first estimate stamp after
  which the position error stays below ``converge_threshold_m`` (default 0.5 m) for every remaining
  estimate of the segment. If the segment's last estimate is at or above the threshold, the method did
  not converge (recover) there. ``convergence_time_s`` is measured from the run start (first ground-truth
  stamp), ``recovery_time_s`` from the kidnap; the ``_distance_m`` twins are the ground-truth distance
  travelled over the same interval. ``converged`` / ``recovered`` are ``false`` and the times ``null`` when
  it never happened. With several kidnaps ``recovered`` means all were recovered and ``recovery_time_s``
  / ``recovery_distance_m`` are the worst (largest) of them; ``kidnaps`` lists each.
* **After convergence.** ``position_rmse_converged_m`` and ``orientation_rmse_converged_deg`` use only the
  samples from the convergence (recovery) stamp to the end of each segment; ``null`` if there are none.
  ``position_nees_mean`` is the mean over those samples of ``e^T Sigma_xy^-1 e`` with the logged
  position covariance (2 for a consistent estimator; localizers only).
* **Relative error per metre** (``relative_error_per_m``, ``relative_yaw_error_deg_per_m``): for every
  estimate ``i`` the first later estimate ``j`` of the same segment at least ``rpe_delta_m`` (default
  1 m) further along the ground truth; the relative motions ``inv(P_i) P_j`` of estimate and ground truth
  are compared (translation norm, yaw difference) and divided by the distance travelled between them.
  Means over all such pairs (evo's RPE with ``delta`` in metres, normalised per metre).
* **Confidently wrong** (localizers only): the time during which the position error is above
  ``wrong_threshold_m`` (default 1 m) *and* the localizer reports itself certain, i.e. its diagnostics
  level is OK (0, tracking) rather than WARN (global search) or ERROR. Each estimate is taken to hold from
  its stamp to the next estimate (the last one to the end of the ground truth).
  ``confidently_wrong_fraction`` divides by the time so covered.
* **Held lock** (every method; DESIGN.md "Real recorded logs", one definition used everywhere): the
  *lock* is the first estimate ``k`` whose position error is below ``LOCK_ENTER_M`` (0.5 m) and after
  which every estimate over the next ``LOCK_HOLD_DISTANCE_M`` (10 m) of ground-truth travel stays below
  ``LOCK_HOLD_M`` (1 m): every ``j >= k`` with ``path_m[j] <= path_m[k] + 10 m`` has error < 1 m, and the
  evaluated estimates must reach that far (``path_m[last] >= path_m[k] + 10 m``; a lock the run cannot
  confirm is no lock). ``held_lock_time_s`` is the lock's stamp from the run start,
  ``held_lock_distance_m`` the ground-truth distance travelled until then; both ``null`` if never.
  Kidnaps play no part: the rule is applied to the error as it is. From the lock on (all estimates
  ``j >= k``): ``position_rmse_after_lock_m``, ``orientation_rmse_after_lock_deg``, and
  ``fraction_over_1m_after_lock``, the *time-weighted* fraction with position error > 1 m (each estimate
  holds until the next one, the last one until the end of the ground truth).
* **Relations** (with ``histloc report --relations FILE``): Kümmerle et al. (2009)'s metric over the
  relation pairs whose two stamps lie inside the method's own time span, the trajectory interpolated at
  the stamps, each relation estimated as ``inv(P(t1)) P(t2)``: ``relations_trans_error_m`` =
  ``{mean, std, squared_mean, squared_std, n}`` of ``||t_est - t_rel||`` and ``relations_rot_error_deg``
  the same of ``|wrap(yaw_est - yaw_rel)|`` in degrees (:mod:`histloc_cli.evaluate.relations`). The
  baselines are evaluated on their own stamps; the rigid anchoring does not change a relative motion.
* **CPU** (localizers only): ``cpu_ms_per_update`` is the mean of the per-update CPU time in
  ``/diagnostics``; median, 95th percentile and max beside it. ``null`` when the localizer ran with timing
  recording off (all zeros).
* **Hypotheses** (localizers only): live hypotheses per update from ``/diagnostics``: mean, max, final.

Undefined values are ``None`` (``null`` in JSON), never NaN.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from histloc_cli.evaluate.baselines import anchored_baselines
from histloc_cli.evaluate.relations import Relations, relations_metrics, resolve_stamps
from histloc_cli.evaluate.sync import GroundTruth, wrap_angle_rad
from histloc_cli.evaluate.truth import RunLog
from histloc_cli.log.records import LocalizationRecord, SimulationRecord

METRICS_SCHEMA_VERSION = 1

#: Default convergence threshold [m] (DESIGN.md: "below 0.5 m").
CONVERGE_THRESHOLD_M = 0.5
#: Default "wrong" threshold [m] for the confidently-wrong time (the issue: "error above 1 m").
WRONG_THRESHOLD_M = 1.0
#: Default path length [m] over which the relative error is taken: 1 m, so the number reads literally as
#: "error per metre travelled". The ratio depends on the length, so compare methods at the same setting.
#: Measured on the 120 s fixture run (tests/eval_fixtures.py): calibrated odometry 0.0106 m/m at 1 m,
#: 0.0116 at 2 m, 0.0154 at 5 m (its heading error makes the drift grow faster than the distance); a
#: localizer's value is dominated by its pose noise and its jumps before convergence, which do not grow
#: with distance (0.45 m/m at 1 m, 0.08 at 5 m).
RPE_DELTA_M = 1.0

#: Held lock (DESIGN.md "Real recorded logs"): enter below 0.5 m, then stay below 1 m for 10 m of travel.
#: Fixed by the contract (the key names say "1m"), so not settings.
LOCK_ENTER_M = 0.5
LOCK_HOLD_M = 1.0
LOCK_HOLD_DISTANCE_M = 10.0

DIAG_OK = 0  # diagnostic_msgs/DiagnosticStatus.OK: the localizer is tracking (certain)


class MethodKind(StrEnum):
    """What a compared method is: an estimate file of the localizer, or a built-in baseline."""

    localizer = "localizer"
    baseline = "baseline"


#: (key, unit, definition) of every per-method metric, in report order.
METRIC_DEFINITIONS: tuple[tuple[str, str, str], ...] = (
    ("samples", "-", "estimates inside the ground truth's time span (each is one error sample)"),
    (
        "position_rmse_m",
        "m",
        "RMSE of the position error against ground truth interpolated at each "
        "estimate stamp, no alignment (= evo APE translation RMSE on the exported TUM pair)",
    ),
    ("position_mean_m", "m", "mean position error"),
    ("position_median_m", "m", "median position error"),
    ("position_max_m", "m", "largest position error"),
    ("position_std_m", "m", "standard deviation of the position error (ddof = 0)"),
    ("orientation_rmse_deg", "deg", "RMSE of |wrap(yaw_est - yaw_gt)|"),
    ("orientation_mean_deg", "deg", "mean orientation error"),
    ("orientation_median_deg", "deg", "median orientation error"),
    ("orientation_max_deg", "deg", "largest orientation error"),
    ("orientation_std_deg", "deg", "standard deviation of the orientation error"),
    (
        "converged",
        "bool",
        "before the first kidnap, the position error ends below the convergence threshold and stays there",
    ),
    (
        "convergence_time_s",
        "s",
        "run time of the first estimate after which the position error stays "
        "below the threshold until the end of the run or the next kidnap",
    ),
    ("convergence_distance_m", "m", "ground-truth distance travelled until convergence"),
    (
        "position_rmse_converged_m",
        "m",
        "position RMSE over the samples after convergence (and after each recovery)",
    ),
    ("orientation_rmse_converged_deg", "deg", "orientation RMSE over the same samples"),
    (
        "position_nees_mean",
        "-",
        "mean e^T Sigma^-1 e of the position after convergence, with the logged covariance (2 if consistent)",
    ),
    (
        "relative_error_per_m",
        "m/m",
        "relative translation error over pairs of estimates about "
        "rpe_delta_m apart along the ground truth, divided by the distance between them",
    ),
    ("relative_yaw_error_deg_per_m", "deg/m", "relative heading error over the same pairs, per metre"),
    ("relative_error_pairs", "-", "pairs behind the relative errors"),
    ("recovered", "bool", "after every kidnap the position error ends below the threshold and stays there"),
    ("recovery_time_s", "s", "time from the kidnap to recovery (worst kidnap)"),
    ("recovery_distance_m", "m", "ground-truth distance from the kidnap to recovery (worst kidnap)"),
    (
        "held_lock_time_s",
        "s",
        "run time of the first estimate with error < 0.5 m after which every estimate over the next 10 m "
        "of travel stays < 1 m",
    ),
    ("held_lock_distance_m", "m", "ground-truth distance travelled until the held lock"),
    ("position_rmse_after_lock_m", "m", "position RMSE over the estimates from the held lock on"),
    ("orientation_rmse_after_lock_deg", "deg", "orientation RMSE over the estimates from the held lock on"),
    (
        "fraction_over_1m_after_lock",
        "-",
        "time-weighted fraction from the held lock on with position error > 1 m",
    ),
    (
        "confidently_wrong_s",
        "s",
        "time with position error above the wrong threshold while the "
        "localizer's diagnostics say OK (tracking)",
    ),
    ("confidently_wrong_fraction", "-", "confidently wrong time over the evaluated time"),
    ("cpu_ms_per_update", "ms", "mean CPU time per localization update (from /diagnostics)"),
    ("cpu_ms_per_update_median", "ms", "median CPU time per update"),
    ("cpu_ms_per_update_p95", "ms", "95th percentile of the CPU time per update"),
    ("cpu_ms_per_update_max", "ms", "largest CPU time of one update"),
    ("updates", "-", "localization updates logged"),
    ("hypotheses_mean", "-", "mean number of live hypotheses per update"),
    ("hypotheses_max", "-", "largest number of live hypotheses"),
    ("hypotheses_final", "-", "live hypotheses at the last update"),
)

#: (key, unit, definition) of the relations metrics (only with ``--relations``); each value is a dict
#: ``{mean, std, squared_mean, squared_std, n}``.
RELATION_DEFINITIONS: tuple[tuple[str, str, str], ...] = (
    (
        "relations_trans_error_m",
        "m",
        "Kümmerle et al. 2009: ||t(inv(P(t1)) P(t2)) - t_rel|| over the relation pairs inside the "
        "method's time span (mean, std; squared errors: squared_mean, squared_std [m^2])",
    ),
    (
        "relations_rot_error_deg",
        "deg",
        "|wrap(yaw(inv(P(t1)) P(t2)) - yaw_rel)| over the same pairs (squared errors in deg^2)",
    ),
)


@dataclass(frozen=True)
class EvaluationSettings:
    """The evaluation's free parameters (defaults and how they were chosen: see the constants above)."""

    converge_threshold_m: float = CONVERGE_THRESHOLD_M
    wrong_threshold_m: float = WRONG_THRESHOLD_M
    rpe_delta_m: float = RPE_DELTA_M

    def __post_init__(self) -> None:
        for name in ("converge_threshold_m", "wrong_threshold_m", "rpe_delta_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")

    def as_dict(self) -> dict[str, float]:
        return {
            "converge_threshold_m": self.converge_threshold_m,
            "wrong_threshold_m": self.wrong_threshold_m,
            "rpe_delta_m": self.rpe_delta_m,
        }


# ------------------------------------------------------------------------------------------ primitives


def summary_statistics(values: np.ndarray) -> dict[str, float | None]:
    """``rmse``, ``mean``, ``median``, ``max``, ``std`` (ddof 0) of ``values`` ``float64 (n,)``.

    All None if ``n = 0``.
    """
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return {"rmse": None, "mean": None, "median": None, "max": None, "std": None}
    return {
        "rmse": float(np.sqrt(np.mean(v * v))),
        "mean": float(np.mean(v)),
        "median": float(np.median(v)),
        "max": float(np.max(v)),
        "std": float(np.std(v)),
    }


def rmse(values: np.ndarray) -> float | None:
    """Root mean square of ``values`` ``(n,)``; None if empty."""
    v = np.asarray(values, dtype=np.float64)
    return float(np.sqrt(np.mean(v * v))) if v.size else None


def settle_index(below: np.ndarray) -> int | None:
    """Index of the first element after which ``below`` ``bool (n,)`` is True to the end; None if never.

    The convergence rule: ``below[i:]`` all True and ``below[i - 1]`` False (or ``i = 0``). Returns None
    when ``below`` is empty or its last element is False.
    """
    b = np.asarray(below, dtype=bool)
    if b.size == 0 or not bool(b[-1]):
        return None
    above = np.flatnonzero(~b)
    return int(above[-1] + 1) if above.size else 0


def hold_durations_s(t_s: np.ndarray, end_s: float) -> np.ndarray:
    """How long each stamp of ``t_s`` ``float64 (n,)`` (sorted) stays in force: to the next one, the last to
    ``end_s``; ``float64 (n,)``, never negative."""
    t = np.asarray(t_s, dtype=np.float64)
    if t.size == 0:
        return np.zeros(0)
    nxt = np.append(t[1:], max(float(end_s), float(t[-1])))
    return np.maximum(nxt - t, 0.0)


def relative_errors(
    *,
    pose_est: np.ndarray,
    pose_gt: np.ndarray,
    path_m: np.ndarray,
    segment: np.ndarray,
    delta_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Relative pose errors over ``delta_m`` of travel (evo's RPE with ``delta`` in metres, in SE(2)).

    ``pose_est``, ``pose_gt`` ``float64 (n, 3)`` are paired samples, ``path_m`` ``(n,)`` the ground-truth
    distance travelled at each (non-decreasing), ``segment`` ``(n,)`` the kidnap segment. For each ``i``,
    ``j`` is the first sample with ``path_m[j] >= path_m[i] + delta_m``; pairs across segments are skipped.
    With ``D = inv(P_i) P_j``: translation error ``||t(D_est) - t(D_gt)||`` (both in their own frame ``i``,
    which is the translation of ``inv(D_gt) D_est`` rotated, so the same norm) and yaw error
    ``|wrap(yaw(D_est) - yaw(D_gt))|``.

    Returns ``trans_err_m``, ``yaw_err_rad`` and the distance ``dist_m`` between the pair, each ``(pairs,)``.
    """
    pe = np.asarray(pose_est, dtype=np.float64)
    pg = np.asarray(pose_gt, dtype=np.float64)
    s = np.asarray(path_m, dtype=np.float64)
    seg = np.asarray(segment)
    n = s.size
    i = np.arange(n)
    j = np.searchsorted(s, s + delta_m, side="left")
    ok = j < n
    i, j = i[ok], j[ok]
    same = seg[i] == seg[j]
    i, j = i[same], j[same]
    dist = s[j] - s[i]

    def local_delta(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        dx = p[j, 0] - p[i, 0]
        dy = p[j, 1] - p[i, 1]
        c, sn = np.cos(p[i, 2]), np.sin(p[i, 2])
        return c * dx + sn * dy, -sn * dx + c * dy, p[j, 2] - p[i, 2]

    ex, ey, eyaw = local_delta(pe)
    gx, gy, gyaw = local_delta(pg)
    trans = np.hypot(ex - gx, ey - gy)
    yaw = np.abs(wrap_angle_rad(eyaw - gyaw))
    return trans, yaw, dist


def held_lock_index(
    error_m: np.ndarray,
    path_m: np.ndarray,
    *,
    enter_m: float = LOCK_ENTER_M,
    hold_m: float = LOCK_HOLD_M,
    hold_distance_m: float = LOCK_HOLD_DISTANCE_M,
) -> int | None:
    """Index of the held lock (module docstring) in ``error_m`` ``(n,)`` with ``path_m`` ``(n,)``
    (non-decreasing ground-truth distance at each sample); None if there is none.

    ``k`` is the first index with ``error_m[k] < enter_m``, ``path_m[-1] >= path_m[k] + hold_distance_m``
    and ``error_m[j] < hold_m`` for every ``j >= k`` with ``path_m[j] <= path_m[k] + hold_distance_m``.
    """
    e = np.asarray(error_m, dtype=np.float64)
    s = np.asarray(path_m, dtype=np.float64)
    if e.size == 0:
        return None
    bad = np.concatenate(([0], np.cumsum(~(e < hold_m))))  # bad[i] = samples >= hold_m among [0, i)
    end = np.searchsorted(s, s + hold_distance_m, side="right")  # first index past each window
    ok = (e < enter_m) & (s[-1] >= s + hold_distance_m) & (bad[end] == bad[np.arange(e.size)])
    hit = np.flatnonzero(ok)
    return int(hit[0]) if hit.size else None


def position_nees(error_xy: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """``e^T Sigma^-1 e`` per sample for ``error_xy`` ``(n, 2)`` and ``cov`` ``(n, 3, 3)`` (its x/y block).

    Samples whose 2x2 block is not positive definite (or not finite) are dropped; returns ``(m,)``, m <= n.
    """
    e = np.asarray(error_xy, dtype=np.float64)
    c = np.asarray(cov, dtype=np.float64)[:, :2, :2]
    a, b, d = c[:, 0, 0], 0.5 * (c[:, 0, 1] + c[:, 1, 0]), c[:, 1, 1]
    det = a * d - b * b
    good = np.isfinite(det) & (a > 0) & (det > 0) & np.all(np.isfinite(e), axis=1)
    ex, ey = e[good, 0], e[good, 1]
    return np.asarray((d[good] * ex * ex - 2.0 * b[good] * ex * ey + a[good] * ey * ey) / det[good])


def _percentile(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q, method="linear"))


# ------------------------------------------------------------------------------------------- methods


@dataclass
class MethodSeries:
    """One method's estimates paired with the ground truth (what the figures plot)."""

    name: str
    kind: MethodKind
    t_ns: np.ndarray  # int64 (n,) stamps inside the run
    t_s: np.ndarray  # float64 (n,) seconds since the run start
    pose: np.ndarray  # float64 (n, 3) estimate, frame map
    gt_pose: np.ndarray  # float64 (n, 3) ground truth at t_ns
    path_m: np.ndarray  # float64 (n,) ground-truth distance travelled at t_ns
    segment: np.ndarray  # int64 (n,)
    position_error_m: np.ndarray  # float64 (n,)
    yaw_error_rad: np.ndarray  # float64 (n,) signed, wrap(yaw_est - yaw_gt)
    cov: np.ndarray | None = None  # float64 (n, 3, 3) localizers only
    certain: np.ndarray | None = None  # bool (n,) diagnostics level OK, localizers only
    reason: np.ndarray | None = None  # str (n,) the level rule that made it WARN ("" at OK), where recorded
    settle_t_s: list[float | None] = field(default_factory=list)  # per segment: convergence/recovery time
    converged_mask: np.ndarray | None = None  # bool (n,) samples after convergence/recovery
    lock_index: int | None = None  # first sample of the held lock (None: never)


@dataclass
class RunEvaluation:
    """Result of :func:`evaluate`: the metrics dict plus the series and ground truth for the figures."""

    metrics: dict[str, Any]
    ground_truth: GroundTruth
    series: dict[str, MethodSeries]
    settings: EvaluationSettings
    run: RunLog | None = None  # the run side as read (topics, source), for the report and figures


def pair_with_ground_truth(
    gt: GroundTruth,
    *,
    name: str,
    kind: MethodKind,
    t_ns: np.ndarray,
    pose: np.ndarray,
    cov: np.ndarray | None = None,
    level: np.ndarray | None = None,
    reason: Sequence[str] | None = None,
) -> MethodSeries:
    """Pair estimates ``t_ns`` ``int64 (m,)``, ``pose`` ``float64 (m, 3)`` (frame map) with ground truth.

    Samples outside the ground truth's span, or with a non-finite pose, are dropped. ``cov``
    ``(m, 3, 3)``, ``level`` ``uint8 (m,)`` (diagnostics) and ``reason`` (m strings: the level rule that
    made each update WARN) travel along for localizers.
    """
    t = np.asarray(t_ns, dtype=np.int64)
    p = np.asarray(pose, dtype=np.float64)
    if p.shape != (t.size, 3):
        raise ValueError(f"{name}: expected poses of shape ({t.size}, 3), got {p.shape}")
    keep = gt.inside(t) & np.all(np.isfinite(p), axis=1)
    order = np.argsort(t[keep], kind="stable")
    idx = np.flatnonzero(keep)[order]
    t, p = t[idx], p[idx]
    g, path, seg = gt.at(t)
    # optional per-update arrays are used only when they are one per estimate
    c = None if cov is None else np.asarray(cov, dtype=np.float64)
    cov_kept = c[idx] if c is not None and c.shape == (keep.size, 3, 3) else None
    lv = None if level is None else np.asarray(level)
    certain = (lv[idx] == DIAG_OK) if lv is not None and lv.shape == (keep.size,) else None
    why = np.asarray(reason, dtype=object) if reason is not None and len(reason) == keep.size else None
    err = np.hypot(p[:, 0] - g[:, 0], p[:, 1] - g[:, 1])
    yaw_err = wrap_angle_rad(p[:, 2] - g[:, 2])
    return MethodSeries(
        name=name,
        kind=kind,
        t_ns=t,
        t_s=gt.seconds(t),
        pose=p,
        gt_pose=g,
        path_m=path,
        segment=seg,
        position_error_m=err,
        yaw_error_rad=yaw_err,
        cov=cov_kept,
        certain=certain,
        reason=None if why is None else why[idx],
    )


def _method_metrics(
    series: MethodSeries, gt: GroundTruth, settings: EvaluationSettings, loc: LocalizationRecord | None
) -> dict[str, Any]:
    err = series.position_error_m
    yaw_deg = np.degrees(np.abs(series.yaw_error_rad))
    out: dict[str, Any] = {"kind": series.kind.value, "samples": int(err.size)}
    for prefix, values in (("position", err), ("orientation", yaw_deg)):
        unit = "m" if prefix == "position" else "deg"
        for stat, value in summary_statistics(values).items():
            out[f"{prefix}_{stat}_{unit}"] = value

    # convergence (segment 0) and recovery (segments 1..K)
    n_seg = gt.kidnap_t_ns.size + 1
    below = err < settings.converge_threshold_m
    converged_mask = np.zeros(err.size, dtype=bool)
    settle: list[float | None] = []
    per_segment: list[dict[str, Any]] = []
    seg_start_s = np.concatenate(([0.0], gt.seconds(gt.kidnap_t_ns)))
    # distance travelled is continuous across a kidnap, so clipping a kidnap into the span is exact
    kidnap_in_span = np.clip(gt.kidnap_t_ns, gt.t_ns[0], gt.t_ns[-1])
    seg_start_path = np.concatenate(([0.0], gt.at(kidnap_in_span)[1]))
    for s in range(n_seg):
        idx = np.flatnonzero(series.segment == s)
        k = settle_index(below[idx])
        if k is None:
            settle.append(None)
            per_segment.append({"settled": False, "time_s": None, "distance_m": None})
            continue
        first = idx[k]
        converged_mask[idx[k:]] = True
        t_settle = float(series.t_s[first])
        settle.append(t_settle)
        per_segment.append(
            {
                "settled": True,
                "time_s": t_settle - float(seg_start_s[s]),
                "distance_m": float(series.path_m[first] - seg_start_path[s]),
            }
        )
    series.settle_t_s = settle
    series.converged_mask = converged_mask
    out["converged"] = per_segment[0]["settled"]
    out["convergence_time_s"] = per_segment[0]["time_s"]
    out["convergence_distance_m"] = per_segment[0]["distance_m"]
    out["position_rmse_converged_m"] = rmse(err[converged_mask])
    out["orientation_rmse_converged_deg"] = rmse(yaw_deg[converged_mask])
    if gt.kidnap_t_ns.size:
        kid = per_segment[1:]
        recovered = all(k["settled"] for k in kid)
        out["recovered"] = recovered
        out["recovery_time_s"] = max(float(k["time_s"]) for k in kid) if recovered else None
        out["recovery_distance_m"] = max(float(k["distance_m"]) for k in kid) if recovered else None
        out["kidnaps"] = [
            {
                "t_s": float(seg_start_s[i + 1]),
                "recovered": k["settled"],
                "recovery_time_s": k["time_s"],
                "recovery_distance_m": k["distance_m"],
            }
            for i, k in enumerate(kid)
        ]

    lock = held_lock_index(err, series.path_m)
    series.lock_index = lock
    out["held_lock_time_s"] = None if lock is None else float(series.t_s[lock])
    out["held_lock_distance_m"] = None if lock is None else float(series.path_m[lock])
    out["position_rmse_after_lock_m"] = None if lock is None else rmse(err[lock:])
    out["orientation_rmse_after_lock_deg"] = None if lock is None else rmse(yaw_deg[lock:])
    out["fraction_over_1m_after_lock"] = None
    if lock is not None:
        hold = hold_durations_s(series.t_s, gt.duration_s)[lock:]
        total = float(np.sum(hold))
        if total > 0:
            out["fraction_over_1m_after_lock"] = float(np.sum(hold[err[lock:] > LOCK_HOLD_M])) / total

    trans, yaw, dist = relative_errors(
        pose_est=series.pose,
        pose_gt=series.gt_pose,
        path_m=series.path_m,
        segment=series.segment,
        delta_m=settings.rpe_delta_m,
    )
    out["relative_error_per_m"] = float(np.mean(trans / dist)) if dist.size else None
    out["relative_yaw_error_deg_per_m"] = float(np.degrees(np.mean(yaw / dist))) if dist.size else None
    out["relative_error_pairs"] = int(dist.size)

    # localizer-only metrics (null for the baselines, so every method has the same keys)
    for key in (
        "position_nees_mean",
        "confidently_wrong_s",
        "confidently_wrong_fraction",
        "cpu_ms_per_update",
        "cpu_ms_per_update_median",
        "cpu_ms_per_update_p95",
        "cpu_ms_per_update_max",
        "updates",
        "hypotheses_mean",
        "hypotheses_max",
        "hypotheses_final",
        "warn_by_reason",
    ):
        out[key] = None
    if loc is None:
        return out
    if series.cov is not None and converged_mask.any():
        e_xy = series.pose[converged_mask, :2] - series.gt_pose[converged_mask, :2]
        nees = position_nees(e_xy, series.cov[converged_mask])
        out["position_nees_mean"] = float(np.mean(nees)) if nees.size else None
    if series.certain is not None and err.size:
        hold = hold_durations_s(series.t_s, gt.duration_s)
        wrong = (err > settings.wrong_threshold_m) & series.certain
        out["confidently_wrong_s"] = float(np.sum(hold[wrong]))
        total = float(np.sum(hold))
        out["confidently_wrong_fraction"] = out["confidently_wrong_s"] / total if total > 0 else None
        if series.reason is not None:
            out["warn_by_reason"] = warn_by_reason(series.reason, hold, err, settings)
    cpu = np.asarray(loc.diag_cpu_ms, dtype=np.float64)
    cpu = cpu[np.isfinite(cpu)]
    if cpu.size and bool(np.any(cpu != 0.0)):
        out["cpu_ms_per_update"] = float(np.mean(cpu))
        out["cpu_ms_per_update_median"] = float(np.median(cpu))
        out["cpu_ms_per_update_p95"] = _percentile(cpu, 95.0)
        out["cpu_ms_per_update_max"] = float(np.max(cpu))
    out["updates"] = int(np.asarray(loc.pose_t_ns).size)
    hyp = hypotheses_per_update(loc)
    if hyp.size:
        out["hypotheses_mean"] = float(np.mean(hyp))
        out["hypotheses_max"] = int(np.max(hyp))
        out["hypotheses_final"] = int(hyp[-1])
    return out


def warn_by_reason(
    reason: np.ndarray, hold_s: np.ndarray, err_m: np.ndarray, settings: EvaluationSettings
) -> dict[str, dict[str, float]]:
    """Per level rule (histloc_cli.localize.level; the first that held in an update), the time it kept the
    level at WARN: ``warn_s`` in all, ``right_s`` of it while the estimate was within the convergence
    threshold (a right estimate held back) and ``wrong_s`` while more than the wrong threshold off (a
    wrong one caught). Sorted by rule name; rules that never held are left out."""
    out: dict[str, dict[str, float]] = {}
    for name in sorted({str(r) for r in reason.tolist()} - {""}):
        sel = reason == name
        out[name] = {
            "warn_s": float(np.sum(hold_s[sel])),
            "right_s": float(np.sum(hold_s[sel & (err_m < settings.converge_threshold_m)])),
            "wrong_s": float(np.sum(hold_s[sel & (err_m > settings.wrong_threshold_m)])),
        }
    return out


def hypotheses_per_update(loc: LocalizationRecord) -> np.ndarray:
    """Live hypotheses per update ``int64 (U,)``: ``/diagnostics``, else the PoseArray sizes."""
    n = np.asarray(loc.diag_n_hypotheses, dtype=np.int64)
    if n.size == np.asarray(loc.pose_t_ns).size:
        return n
    return np.diff(np.asarray(loc.hyp_offsets, dtype=np.int64))


def scenario_sha256(run: SimulationRecord) -> str:
    """The run's ``scenario_sha256`` (metadata, else the SHA-256 of the scenario text as UTF-8)."""
    stored = run.metadata.get("scenario_sha256")
    return stored if stored else hashlib.sha256(run.scenario_yaml.encode("utf-8")).hexdigest()


def _as_run_log(run: SimulationRecord | RunLog) -> RunLog:
    return run if isinstance(run, RunLog) else RunLog.from_simulation(run)


def _run_block(run: RunLog, gt: GroundTruth) -> dict[str, Any]:
    rec = run.record
    block: dict[str, Any] = {
        "scenario": run.name,
        "scenario_sha256": scenario_sha256(rec) if run.is_simulation else run.histloc_metadata.get(
            "scenario_sha256"
        ),
        "seed": run.seed,
        "duration_s": float(rec.duration_s),
        "distance_m": gt.distance_m,
        "ground_truth_samples": int(gt.t_ns.size),
        "kidnaps": [
            {"t_s": float(gt.seconds(np.array([k.t_ns]))[0]), "to": [float(v) for v in k.to_pose]}
            for k in sorted(rec.kidnaps, key=lambda k: k.t_ns)
        ],
    }
    if not run.is_simulation:
        # only for logs histloc did not simulate, so a simulation's metrics.json keeps its layout
        block["source"] = {
            "kind": run.source,
            "truth_topic": run.topics.truth,
            "odometry_topic": run.topics.odom if run.has_odometry else None,
            "compass_topic": run.topics.compass if run.has_compass else None,
            "map_topic": run.topics.map if run.has_map else None,
        }
    return block


def _baselines_text(run: RunLog) -> str:
    if not run.has_odometry:
        return f"none: the run has no odometry on {run.topics.odom}"
    if run.is_simulation and run.has_compass:
        return "rebuilt from the run's /odom and /compass/heading, anchored at the true start pose"
    if run.has_compass:
        return (
            f"rebuilt from the run's {run.topics.odom} and {run.topics.compass}, anchored at the true "
            "start pose"
        )
    return (
        f"odometry rebuilt from the run's {run.topics.odom}, anchored at the true start pose; no compass "
        f"baseline (no {run.topics.compass} in the run)"
    )


def evaluate(
    run: SimulationRecord | RunLog,
    locs: Mapping[str, LocalizationRecord],
    *,
    settings: EvaluationSettings | None = None,
    relations: Relations | None = None,
) -> RunEvaluation:
    """Evaluate every estimate in ``locs`` (name -> record) and the baselines against ``run``'s ground truth.

    ``run`` is a simulation record or a :class:`~histloc_cli.evaluate.truth.RunLog` read from any log. The
    baselines (``odometry``, ``compass``) come from the run itself (:func:`anchored_baselines`): none
    without odometry, no ``compass`` without a compass. With ``relations`` every method also gets the
    relations metric. Raises ``ValueError`` for unusable input (no ground truth, no estimates, clashing
    names); the report checks files first and raises input errors with file names.
    """
    cfg = settings or EvaluationSettings()
    rl = _as_run_log(run)
    rec = rl.record
    if not locs:
        raise ValueError("no localization record to evaluate")
    for name in locs:
        if name in ("odometry", "compass"):
            raise ValueError(f"estimate name {name!r} clashes with a baseline")
    kidnap_t = np.array(sorted(k.t_ns for k in rec.kidnaps), dtype=np.int64)
    gt = GroundTruth.from_arrays(rec.gt_t_ns, rec.gt_pose, kidnap_t)
    stamps = None
    if relations is not None:
        known = np.concatenate([rl.sensor_t_ns, np.asarray(rec.gt_t_ns, dtype=np.int64)])
        stamps = resolve_stamps(relations, known)
    series: dict[str, MethodSeries] = {}
    methods: dict[str, Any] = {}
    for name, loc in locs.items():
        s = pair_with_ground_truth(
            gt,
            name=name,
            kind=MethodKind.localizer,
            t_ns=loc.pose_t_ns,
            pose=loc.pose,
            cov=loc.pose_cov,
            level=loc.diag_level,
            reason=loc.diag_reason or None,
        )
        series[name] = s
        methods[name] = _method_metrics(s, gt, cfg, loc)
        if relations is not None and stamps is not None:
            methods[name].update(relations_metrics(loc.pose_t_ns, loc.pose, relations, stamps))
    if rl.has_odometry:
        base_t, base_odom, base_compass = anchored_baselines(rec, gt)
        candidates = [("odometry", base_odom)]
        if rl.has_compass and base_compass is not None:
            candidates.append(("compass", base_compass))
        for name, pose in candidates:
            if pose.shape[0] == 0:
                continue
            s = pair_with_ground_truth(gt, name=name, kind=MethodKind.baseline, t_ns=base_t, pose=pose)
            series[name] = s
            methods[name] = _method_metrics(s, gt, cfg, None)
            if relations is not None and stamps is not None:
                methods[name].update(relations_metrics(base_t, pose, relations, stamps))
    metrics: dict[str, Any] = {
        "schema_version": METRICS_SCHEMA_VERSION,
        "run": _run_block(rl, gt),
        "settings": cfg.as_dict(),
        "methods": methods,
        "baselines": _baselines_text(rl),
    }
    if relations is not None and stamps is not None:
        metrics["relations"] = {
            "file": relations.file_name,
            "relations": relations.size,
            "stamps_repaired": stamps.repaired,
            "stamps_unmatched": stamps.unmatched,
        }
    return RunEvaluation(metrics=metrics, ground_truth=gt, series=series, settings=cfg, run=rl)


def evaluate_run(
    run: SimulationRecord | RunLog,
    locs: Mapping[str, LocalizationRecord],
    *,
    converge_threshold_m: float = CONVERGE_THRESHOLD_M,
    wrong_threshold_m: float = WRONG_THRESHOLD_M,
    rpe_delta_m: float = RPE_DELTA_M,
) -> dict[str, Any]:
    """The ``metrics.json`` content for ``run`` and the estimates ``locs`` (name -> record).

    Keys as in DESIGN.md "Report" and the module docstring; undefined values are None.
    """
    settings = EvaluationSettings(
        converge_threshold_m=converge_threshold_m,
        wrong_threshold_m=wrong_threshold_m,
        rpe_delta_m=rpe_delta_m,
    )
    return evaluate(run, locs, settings=settings).metrics
