"""The paper's baselines, rebuilt by the evaluator from the run log and anchored at the true start pose.

The paper (Fig. 6, §6) compares the localizer with *calibrated odometry* and DESIGN.md adds *odometry with
the compass heading*. A fair comparison starts both where the robot really started: the evaluator knows
the ground truth, so it anchors them there (the localizer cannot, and logs its own
``/baseline/*/pose`` from its first converged pose instead; those are for viewing in Foxglove, not for
the report's numbers).

* ``odometry``: ``/odom`` (frame ``odom``) moved rigidly so that its first pose equals the ground truth at
  the same stamp: ``p_map(t) = A * inv(O_a) * O(t)`` with ``A = T_gt(t_a)``, ``O_a = T_odom(t_a)`` at the
  first odometry stamp ``t_a`` inside the truth. Nothing assumes ``odom == map``: the odometry frame may
  sit anywhere, rotated and shifted (as in a recorded log, or a simulation whose ``odom`` frame is
  offset from ``map``); the anchor removes that offset exactly.
* ``compass``: dead reckoning that takes each step's length and its direction relative to the robot
  from ``/odom``, and the robot's heading from ``/compass/heading`` (interpolated at the odometry stamps,
  on the unwrapped angle): ``x_k = x_{k-1} + ds_k cos(theta_c(t_k) + alpha_k)``, same for ``y``, where
  ``alpha_k`` is the step's direction minus the odometry heading (0 driving forward, pi backwards).

Neither knows about kidnaps: after one they are wrong, exactly as odometry on the robot would be. A run
without a compass has no ``compass`` baseline (``None``), not a copy of the odometry.
"""

from __future__ import annotations

import numpy as np

from histloc_cli.evaluate.sync import GroundTruth, wrap_angle_rad
from histloc_cli.log.records import SimulationRecord


def anchored_baselines(
    run: SimulationRecord, gt: GroundTruth
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """``(t_ns (N,), odometry (N, 3), compass (N, 3) or None)`` in frame ``map`` at the odometry stamps.

    Odometry stamps outside the ground truth's span are dropped. Returns empty arrays if the run has no
    odometry inside that span; ``compass`` is None when the run has no (finite) compass reading.
    """
    t = np.asarray(run.odom_t_ns, dtype=np.int64)
    p = np.asarray(run.odom_pose, dtype=np.float64).reshape(-1, 3)
    keep = (t >= gt.t_ns[0]) & (t <= gt.t_ns[-1])
    t, p = t[keep], p[keep]
    if t.size == 0:
        return t, np.zeros((0, 3)), None if _compass_at(run, t) is None else np.zeros((0, 3))
    start = gt.at(t[:1])[0][0]  # (x, y, yaw) of the truth at the first odometry stamp
    odom_yaw = np.unwrap(p[:, 2])
    dth = start[2] - odom_yaw[0]
    c, s = np.cos(dth), np.sin(dth)
    rel = p[:, :2] - p[0, :2]
    odom = np.empty_like(p)
    odom[:, 0] = start[0] + c * rel[:, 0] - s * rel[:, 1]
    odom[:, 1] = start[1] + s * rel[:, 0] + c * rel[:, 1]
    odom[:, 2] = wrap_angle_rad(odom_yaw + dth)

    heading = _compass_at(run, t)
    if heading is None:
        return t, odom, None
    compass = np.empty_like(p)
    step = np.diff(p[:, :2], axis=0)
    ds = np.hypot(step[:, 0], step[:, 1])
    yaw_mid = 0.5 * (odom_yaw[1:] + odom_yaw[:-1])
    alpha = np.where(ds > 0.0, np.arctan2(step[:, 1], step[:, 0]) - yaw_mid, 0.0)
    h_mid = 0.5 * (heading[1:] + heading[:-1])
    compass[0, :2] = start[:2]
    compass[1:, 0] = start[0] + np.cumsum(ds * np.cos(h_mid + alpha))
    compass[1:, 1] = start[1] + np.cumsum(ds * np.sin(h_mid + alpha))
    compass[:, 2] = wrap_angle_rad(heading)
    return t, odom, compass


def _compass_at(run: SimulationRecord, t_ns: np.ndarray) -> np.ndarray | None:
    """Unwrapped compass heading [rad] interpolated at ``t_ns`` (held at the ends); None without compass."""
    tc = np.asarray(run.compass_t_ns, dtype=np.int64)
    hc = np.asarray(run.compass_heading_rad, dtype=np.float64)
    ok = np.isfinite(hc)
    tc, hc = tc[ok], hc[ok]
    if tc.size == 0:
        return None
    base = int(tc[0])
    t_query = (t_ns - base).astype(np.float64)
    return np.asarray(np.interp(t_query, (tc - base).astype(np.float64), np.unwrap(hc)))


#: The terms of :func:`odometry_heading_drift`, in its order (all [deg]).
DRIFT_TERMS = ("per_m", "per_abs_rad", "per_rad", "per_s")


def odometry_heading_drift(
    odom_t_ns: np.ndarray, odom_pose: np.ndarray, gt_t_ns: np.ndarray, gt_pose: np.ndarray, *, parts: int = 1
) -> list[dict[str, float]]:
    """The odometry's systematic heading error against the truth: least squares over 1 s steps of (true turn
    - odometry turn) on distance driven, |turn|, turn and time (:data:`DRIFT_TERMS`, degrees per metre, per
    radian and per second), for the whole overlap cut into ``parts`` equal stretches of time."""
    t = np.arange(int(max(gt_t_ns[0], odom_t_ns[0])), int(min(gt_t_ns[-1], odom_t_ns[-1])), 1_000_000_000,
                  dtype=np.int64)  # fmt: skip
    ox, oy = (np.interp(t, odom_t_ns, odom_pose[:, i]) for i in (0, 1))
    oyaw = np.interp(t, odom_t_ns, np.unwrap(odom_pose[:, 2]))
    dth = np.diff(oyaw)
    err = np.diff(np.interp(t, gt_t_ns, np.unwrap(gt_pose[:, 2]))) - dth
    a = np.column_stack([np.hypot(np.diff(ox), np.diff(oy)), np.abs(dth), dth, np.ones_like(dth)])
    n = err.size
    out = []
    for q in range(parts):
        part = slice(q * n // parts, (q + 1) * n // parts)
        coef, *_ = np.linalg.lstsq(a[part], err[part], rcond=None)
        out.append(dict(zip(DRIFT_TERMS, np.degrees(coef).tolist(), strict=True)))
    return out
