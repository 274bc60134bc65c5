"""Ground truth for a raw CARMEN log from its corrected twin (laser SLAM output).

The corrected log holds a subset of the raw log's scans (those the SLAM kept: Intel 910 of 13 631) with
corrected poses, and its stamps have fewer digits than the raw log's (``32.9068`` for ``976052890.244111``,
counted from the raw log's start), so stamps alone cannot pair them. Scans are therefore paired by
**content**: the range vector rounded to :data:`KEY_RESOLUTION_M` is a key, and a corrected scan whose key
matches exactly one raw scan is paired with it. Keys that match several raw scans (the robot standing
still in a static scene) take the candidate nearest in time, and corrected scans without a content match
fall back to the raw scan nearest in time within ``tolerance_s``; both use the offset between the two
logs' clocks measured on the unique content pairs (their median).

The corrected pose of a paired scan is the truth at that raw scan's stamp. Between two paired scans the
truth is **carried along the raw odometry** (:func:`carry_truth`): from each end the odometry increment
to the scan is applied to that end's truth, and the two estimates are blended linearly in time, so the
truth is exact at paired scans and follows the robot's turns between them. Nothing is extrapolated
before the first or after the last paired scan.

Poses are planar ``(x [m], y [m], theta [rad])``. Both corrected logs shipped write the same pose as laser
pose and robot pose; :func:`corrected_base_poses` reads it as the laser's (what the SLAM aligned) and
moves it to the robot's reference point with the raw log's laser mount.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Rounding of ranges for the content key [m]; the logs print centimetres ("1.07", corrected: "1").
KEY_RESOLUTION_M = 0.01
#: Default largest stamp difference [s] for a pairing by time (the corrected stamps have about 10 ms of
#: resolution on the Intel log, "2683.77").
DEFAULT_TOLERANCE_S = 0.05


@dataclass(frozen=True)
class Pairing:
    """Raw scan paired with each corrected scan (-1: none) and how."""

    raw_index: np.ndarray  # int64 (C,)
    by_content: int  # pairs found by range content (unique key, or nearest in time among equal keys)
    by_time: int  # pairs found by time alone (no content match)
    clock_offset_ns: int  # raw stamp - corrected stamp, median over unique content pairs

    @property
    def n_paired(self) -> int:
        return int((self.raw_index >= 0).sum())


def range_keys(ranges_m: np.ndarray) -> list[bytes]:
    """One hashable key per scan: the ranges (N, n) rounded to :data:`KEY_RESOLUTION_M`, as bytes."""
    q = np.round(np.asarray(ranges_m, dtype=np.float64) / KEY_RESOLUTION_M).astype(np.int64)
    return [row.tobytes() for row in q]


def pair_scans(
    raw_ranges_m: np.ndarray,
    raw_t_ns: np.ndarray,
    cor_ranges_m: np.ndarray,
    cor_t_ns: np.ndarray,
    *,
    tolerance_s: float = DEFAULT_TOLERANCE_S,
) -> Pairing:
    """Pair corrected scans with raw scans (module docstring). Arrays: ranges (N, n) / (C, n), stamps
    int64 (N,) / (C,). Scans of different beam counts never pair by content."""
    raw_t = np.asarray(raw_t_ns, dtype=np.int64)
    cor_t = np.asarray(cor_t_ns, dtype=np.int64)
    out = np.full(cor_t.size, -1, dtype=np.int64)
    by_key: dict[bytes, list[int]] = {}
    same_width = (
        raw_ranges_m.ndim == 2 and cor_ranges_m.ndim == 2 and (raw_ranges_m.shape[1] == cor_ranges_m.shape[1])
    )
    cor_keys: list[bytes] = []
    if same_width:
        for i, k in enumerate(range_keys(raw_ranges_m)):
            by_key.setdefault(k, []).append(i)
        cor_keys = range_keys(cor_ranges_m)
    unique = [(c, by_key[k][0]) for c, k in enumerate(cor_keys) if len(by_key.get(k, ())) == 1]
    for c, r in unique:
        out[c] = r
    if unique:
        offset = int(np.median([int(raw_t[r]) - int(cor_t[c]) for c, r in unique]))
    elif raw_t.size and cor_t.size:
        # no content match at all: corrected stamps far smaller than the raw ones count from the raw start
        offset = int(raw_t.min()) if cor_t.max() < 0.5 * raw_t.min() else 0
    else:
        offset = 0
    n_content = len(unique)
    for c, k in enumerate(cor_keys):
        cands = by_key.get(k, [])
        if len(cands) > 1:
            dt = np.abs(raw_t[cands] - (cor_t[c] + offset))
            out[c] = cands[int(np.argmin(dt))]
            n_content += 1
    n_time = 0
    tol_ns = int(round(tolerance_s * 1e9))
    order = np.argsort(raw_t, kind="stable")
    sorted_t = raw_t[order]
    taken = set(out[out >= 0].tolist())
    for c in np.flatnonzero(out < 0).tolist():
        if sorted_t.size == 0:
            break
        target = int(cor_t[c]) + offset
        j = int(np.searchsorted(sorted_t, target))
        best = None
        for jj in (j - 1, j):
            if 0 <= jj < sorted_t.size and abs(int(sorted_t[jj]) - target) <= tol_ns:
                if best is None or abs(int(sorted_t[jj]) - target) < abs(int(sorted_t[best]) - target):
                    best = jj
        if best is not None and int(order[best]) not in taken:
            out[c] = int(order[best])
            taken.add(int(order[best]))
            n_time += 1
    return Pairing(out, n_content, n_time, offset)


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Planar poses ``a ⊕ b`` (b given in frame a), arrays (N, 3) or (3,) broadcasting."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack(
        [
            a[..., 0] + c * b[..., 0] - s * b[..., 1],
            a[..., 1] + s * b[..., 0] + c * b[..., 1],
            a[..., 2] + b[..., 2],
        ],
        axis=-1,
    )


def inverse(a: np.ndarray) -> np.ndarray:
    """Planar pose inverse ``a^-1``, (N, 3) or (3,)."""
    a = np.asarray(a, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack([-c * a[..., 0] - s * a[..., 1], s * a[..., 0] - c * a[..., 1], -a[..., 2]], axis=-1)


def wrap(angle_rad: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-pi, pi]."""
    return -np.remainder(-np.asarray(angle_rad, dtype=np.float64) + np.pi, 2.0 * np.pi) + np.pi


def corrected_base_poses(
    laser_pose: np.ndarray, robot_pose: np.ndarray, mount: tuple[float, float, float]
) -> np.ndarray:
    """Robot (base_link) poses (C, 3) of corrected scans: the logged robot pose where it differs from the
    laser pose, else the laser pose moved by the inverse of ``mount`` (laser pose in the robot frame)."""
    lp = np.asarray(laser_pose, dtype=np.float64).reshape(-1, 3)
    rp = np.asarray(robot_pose, dtype=np.float64).reshape(-1, 3)
    same = np.all(np.abs(lp - rp) < 1e-9, axis=1) & np.all(np.isfinite(lp), axis=1)
    from_laser = compose(lp, inverse(np.asarray(mount, dtype=np.float64)))
    out = np.where(same[:, None], from_laser, rp)
    out[:, 2] = wrap(out[:, 2])
    return out


def carry_truth(
    scan_t_ns: np.ndarray,
    scan_odom: np.ndarray,
    paired_index: np.ndarray,
    paired_truth: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Truth at every raw scan between the first and the last paired one (module docstring).

    ``scan_t_ns`` int64 (N,) and ``scan_odom`` (N, 3) are the raw scans' stamps and odometry poses;
    ``paired_index`` int64 (P,) the raw scans that have a corrected pose ``paired_truth`` (P, 3).
    Returns ``(t_ns (K,), pose (K, 3))`` sorted by time.
    """
    t = np.asarray(scan_t_ns, dtype=np.int64)
    odo = np.asarray(scan_odom, dtype=np.float64).reshape(-1, 3)
    idx = np.asarray(paired_index, dtype=np.int64)
    truth = np.asarray(paired_truth, dtype=np.float64).reshape(-1, 3)
    if idx.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
    order = np.argsort(t[idx], kind="stable")
    idx, truth = idx[order], truth[order]
    if idx.size == 1:
        return t[idx], truth.copy()
    lo_t, hi_t = int(t[idx[0]]), int(t[idx[-1]])
    span = np.flatnonzero((t >= lo_t) & (t <= hi_t))
    span = span[np.argsort(t[span], kind="stable")]
    ts = t[span]
    # segment k: between paired scans k and k + 1
    k = np.clip(np.searchsorted(t[idx], ts, side="right") - 1, 0, idx.size - 2)
    a, b = idx[k], idx[k + 1]
    fwd = compose(truth[k], compose(inverse(odo[a]), odo[span]))
    bwd = compose(truth[k + 1], compose(inverse(odo[b]), odo[span]))
    dt = (t[b] - t[a]).astype(np.float64)
    w = np.where(dt > 0, (ts - t[a]).astype(np.float64) / np.where(dt > 0, dt, 1.0), 0.0)
    w = np.clip(w, 0.0, 1.0)
    pose = np.empty((ts.size, 3))
    pose[:, :2] = (1.0 - w)[:, None] * fwd[:, :2] + w[:, None] * bwd[:, :2]
    dyaw = wrap(bwd[:, 2] - fwd[:, 2])
    pose[:, 2] = wrap(fwd[:, 2] + w * dyaw)
    # exact at the paired scans themselves
    exact = np.isin(span, idx)
    where = {int(r): j for j, r in enumerate(idx.tolist())}
    rows = [where[int(r)] for r in span[exact].tolist()]
    pose[exact] = truth[rows]
    pose[:, 2] = wrap(pose[:, 2])
    return ts, pose
