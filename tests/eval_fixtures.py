"""Synthetic runs and localization records for the evaluation tests (no simulator, no MCAP).

The world is a 12 x 8 m room with a central block; the robot drives an ellipse around the block at
about 0.5 m/s. :func:`make_run` gives the :class:`SimulationRecord` (ground truth at 50 Hz, calibrated
odometry with a systematic error, a compass with bias and a disturbed region, optional kidnap that jumps
the robot half a lap ahead). :func:`make_localization` gives a :class:`LocalizationRecord` whose estimates
follow a known script, so tests can state the metrics they must produce:

* ``0 <= t < converge_s``: global search (diagnostics WARN), estimates far from the truth (> 2 m);
* ``converge_s <= t``: tracking (OK), truth plus Gaussian noise of ``sigma_m`` / ``sigma_deg``;
* after a kidnap at ``t_k``: ``wrong_ok_s`` seconds still tracking the old place (OK, confidently
  wrong), then global search (WARN, wrong) until ``t_k + recover_s``, then tracking again.

Belief grids (1 Hz), local occupancy grids and OVT polar histograms (every 2 s) are made from the map
around the true pose, so the paper's figures have realistic content.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from histloc_cli.log.records import (
    EPOCH_NS,
    KidnapMark,
    LocalizationRecord,
    SimulationRecord,
    SonarSetup,
)
from histloc_cli.maps import GridMap, parse_world

WORLD = """histloc-world 1
size 12 8
resolution 0.05
border 0.1
box 4 3 8 5
box 0.2 6.8 1.5 7.8
pillar 10.5 1.2 0.25
pillar 1.5 1.2 0.2
wall 10 5.5 11.8 5.5
"""

CENTER = (6.0, 4.0)
AXES_M = (4.0, 2.6)  # ellipse half axes a, b
LAP_S = 42.0


@dataclass(frozen=True)
class Script:
    """How the synthetic localizer behaves (times in seconds since the run start)."""

    converge_s: float = 8.0
    sigma_m: float = 0.05
    sigma_deg: float = 1.5
    wrong_ok_s: float = 3.0
    recover_s: float = 9.0
    rate_hz: float = 5.0
    cpu_global_ms: float = 4.0
    cpu_tracking_ms: float = 0.4
    record_timing: bool = True
    seed: int = 1


def world_map() -> GridMap:
    return parse_world(WORLD, name="eval_room")


def _ellipse(phase: np.ndarray) -> np.ndarray:
    a, b = AXES_M
    x = CENTER[0] + a * np.cos(phase)
    y = CENTER[1] + b * np.sin(phase)
    yaw = np.arctan2(b * np.cos(phase), -a * np.sin(phase))
    return np.stack([x, y, yaw], axis=1)


def truth_at(t_s: np.ndarray, kidnap_s: float | None) -> np.ndarray:
    """True pose ``(n, 3)`` at ``t_s``; a kidnap advances the phase by pi (half a lap)."""
    t = np.asarray(t_s, dtype=np.float64)
    phase = 2.0 * np.pi * t / LAP_S
    if kidnap_s is not None:
        phase = phase + np.where(t >= kidnap_s, np.pi, 0.0)
    return _ellipse(phase)


def scenario_yaml(name: str, duration_s: float, kidnap_s: float | None) -> str:
    """The scenario text (the seed is given on the command line, as ``simulate --seed``)."""
    text = (
        "schema_version: 1\n"
        f"name: {name}\n"
        "map: {file: eval_room.world}\n"
        f"duration_s: {duration_s}\n"
        "start: {x_m: 10.0, y_m: 4.0, yaw_deg: 90.0}\n"
        "goals: [{x_m: 2.0, y_m: 4.0}]\n"
    )
    if kidnap_s is not None:
        text += (
            f"events:\n  - {{type: kidnap, time_s: {kidnap_s}, to: {{x_m: 2.0, y_m: 4.0, yaw_deg: -90}}}}\n"
        )
    return text


def make_run(
    *, seed: int = 7, duration_s: float = 60.0, kidnap_s: float | None = 30.0, name: str = "eval_room_loop"
) -> SimulationRecord:
    """A complete synthetic :class:`SimulationRecord`."""
    rng = np.random.default_rng(seed)
    grid = world_map()
    gt_t_s = np.arange(int(round(duration_s * 50)) + 1) / 50.0
    gt_t_ns = EPOCH_NS + np.round(gt_t_s * 1e9).astype(np.int64)
    gt = truth_at(gt_t_s, kidnap_s)
    # calibrated odometry: local increments of the truth (the kidnap jump is not felt), small residual
    # systematic error (scale 1 %, yaw rate 2 %) plus slip noise, integrated from (0, 0, 0) in frame odom
    free = _ellipse(2.0 * np.pi * gt_t_s / LAP_S)  # the motion as the wheels feel it, no jump
    d = np.diff(free, axis=0)
    c, s = np.cos(free[:-1, 2]), np.sin(free[:-1, 2])
    fwd = c * d[:, 0] + s * d[:, 1]
    dyaw = np.diff(np.unwrap(free[:, 2]))
    fwd_meas = fwd * 1.01 * (1.0 + 0.01 * rng.standard_normal(fwd.size))
    dyaw_meas = dyaw * 1.02 + 0.0005 * rng.standard_normal(dyaw.size)
    odom = np.zeros((gt_t_s.size, 3))
    for k in range(fwd.size):
        th = odom[k, 2] + 0.5 * dyaw_meas[k]
        odom[k + 1] = odom[k] + (fwd_meas[k] * math.cos(th), fwd_meas[k] * math.sin(th), dyaw_meas[k])
    twist = np.zeros((gt_t_s.size, 2))
    twist[1:, 0] = fwd_meas / 0.02
    twist[1:, 1] = dyaw_meas / 0.02
    # compass at 10 Hz: bias 2 deg, noise 1 deg, a disturbance of 25 deg near (10, 4)
    comp_idx = np.arange(0, gt_t_s.size, 5)
    dist2 = (gt[comp_idx, 0] - 10.0) ** 2 + (gt[comp_idx, 1] - 4.0) ** 2
    comp = gt[comp_idx, 2] + np.radians(
        2.0 + 1.0 * rng.standard_normal(comp_idx.size) + 25.0 * np.exp(-dist2 / (2 * 1.0**2))
    )
    comp = (comp + np.pi) % (2 * np.pi) - np.pi
    kidnaps = []
    if kidnap_s is not None:
        to = truth_at(np.array([kidnap_s]), kidnap_s)[0]
        kidnaps.append(
            KidnapMark(int(EPOCH_NS + round(kidnap_s * 1e9)), (float(to[0]), float(to[1]), float(to[2])))
        )
    text = scenario_yaml(name, duration_s, kidnap_s)
    mounts = np.array([[0.069, 0.136, math.radians(90)], [0.114, 0.119, math.radians(50)]])
    return SimulationRecord(
        scenario_name=name,
        scenario_yaml=text,
        seed=seed,
        duration_s=duration_s,
        grid=grid,
        sonar=SonarSetup(mounts=mounts, beam_width_rad=math.radians(30.0), range_min_m=0.1, range_max_m=5.0),
        compass_mount=(0.0, 0.0),
        gt_t_ns=gt_t_ns,
        gt_pose=gt,
        odom_t_ns=gt_t_ns.copy(),
        odom_pose=odom,
        odom_twist=twist,
        sonar_t_ns=np.zeros(0, dtype=np.int64),
        sonar_id=np.zeros(0, dtype=np.int16),
        sonar_range_m=np.zeros(0, dtype=np.float32),
        compass_t_ns=gt_t_ns[comp_idx].copy(),
        compass_heading_rad=comp,
        kidnaps=kidnaps,
    )


def local_grid_at(
    grid: GridMap,
    pose: np.ndarray,
    *,
    n: int = 60,
    res_m: float = 0.1,
    range_m: float = 4.0,
    n_rays: int = 720,
) -> np.ndarray:
    """Local occupancy grid ``int8 (n, n)`` (100 / 0 / -1, map axes, row 0 at the bottom) seen from ``pose``.

    Rays from the robot centre are marched through the map; cells passed are empty, the first occupied
    cell is occupied, the rest unknown. Stands in for the localizer's sonar grid.
    """
    out = np.full((n, n), -1, dtype=np.int8)
    ang = np.arange(n_rays) * (2 * np.pi / n_rays)
    steps = np.arange(1, int(range_m / 0.025)) * 0.025
    px = pose[0] + np.cos(ang)[:, None] * steps[None, :]
    py = pose[1] + np.sin(ang)[:, None] * steps[None, :]
    mc = np.floor((px - grid.origin_x_m) / grid.resolution_m).astype(np.int64)
    mr = np.floor((py - grid.origin_y_m) / grid.resolution_m).astype(np.int64)
    inside_map = (mc >= 0) & (mc < grid.width) & (mr >= 0) & (mr < grid.height)
    occ = np.zeros(px.shape, dtype=bool)
    occ[inside_map] = grid.occupancy[mr[inside_map], mc[inside_map]] == 100
    occ |= ~inside_map
    first_hit = np.where(occ.any(axis=1), occ.argmax(axis=1), steps.size)
    lc = np.floor((px - pose[0]) / res_m + n / 2).astype(np.int64)
    lr = np.floor((py - pose[1]) / res_m + n / 2).astype(np.int64)
    in_local = (lc >= 0) & (lc < n) & (lr >= 0) & (lr < n)
    k = np.arange(steps.size)[None, :]
    free = in_local & (k < first_hit[:, None])
    out[lr[free], lc[free]] = 0
    hit = in_local & (k == first_hit[:, None])
    out[lr[hit], lc[hit]] = 100
    return out


def ovt_polar(local: np.ndarray, res_m: float) -> np.ndarray:
    """OVT polar histogram ``float32 (360,)`` of a local grid (eq. 3-5) after the mean threshold (§3.2)."""
    n = local.shape[0]
    rows, cols = np.nonzero(local == 100)
    x = (cols + 0.5 - n / 2) * res_m
    y = (rows + 0.5 - n / 2) * res_m
    beta = np.degrees(np.arctan2(y, x)) % 360.0
    d = np.hypot(x, y)
    hist = np.full(360, np.inf)
    np.minimum.at(hist, np.floor(beta).astype(np.int64) % 360, d)
    hist[~np.isfinite(hist)] = 0.0
    nz = hist > 0
    if nz.any():
        hist[hist < hist[nz].mean()] = 0.0
    return hist.astype(np.float32)


def make_localization(
    run: SimulationRecord, *, script: Script | None = None, source_log: str = "run.mcap"
) -> LocalizationRecord:
    """A :class:`LocalizationRecord` following ``script`` (see the module docstring)."""
    sc = script or Script()
    rng = np.random.default_rng(sc.seed)
    t0 = int(run.gt_t_ns[0])
    end_s = (int(run.gt_t_ns[-1]) - t0) / 1e9
    kid_s = [(k.t_ns - t0) / 1e9 for k in run.kidnaps]
    t_s = np.arange(int(math.floor(end_s * sc.rate_hz + 1e-9)) + 1) / sc.rate_hz
    t_ns = t0 + np.round(t_s * 1e9).astype(np.int64)
    truth = truth_at(t_s, kid_s[0] if kid_s else None)
    mode = np.where(t_s < sc.converge_s, "global", "tracking").astype(object)
    est = truth.copy()
    est[:, :2] += sc.sigma_m * rng.standard_normal((t_s.size, 2))
    est[:, 2] += np.radians(sc.sigma_deg) * rng.standard_normal(t_s.size)
    # global search: jump between wrong places, each held for a second, always > 2 m from the truth
    wrong_spots = np.array([[1.5, 6.0, 0.3], [10.5, 6.8, -2.0], [2.5, 1.0, 1.0], [11.0, 3.0, 2.5]])
    glob = t_s < sc.converge_s
    for k in kid_s:
        after = t_s - k
        ok_wrong = (after >= 0) & (after < sc.wrong_ok_s)
        searching = (after >= sc.wrong_ok_s) & (after < sc.recover_s)
        # still tracking the place before the kidnap: truth without the jump (half a lap off)
        est[ok_wrong] = truth_at(t_s[ok_wrong], None) + (0.02, -0.02, 0.01)
        glob |= searching
    mode[glob] = "global"
    spot = (np.floor(t_s).astype(np.int64)) % len(wrong_spots)
    for i in np.flatnonzero(glob):
        cand = wrong_spots[spot[i]]
        if math.hypot(cand[0] - truth[i, 0], cand[1] - truth[i, 1]) < 2.0:
            cand = wrong_spots[(spot[i] + 1) % len(wrong_spots)]
        est[i] = cand
    est[:, 2] = (est[:, 2] + np.pi) % (2 * np.pi) - np.pi
    level = np.where(mode == "global", 1, 0).astype(np.uint8)
    cov = np.zeros((t_s.size, 3, 3))
    var_xy = np.where(level == 0, sc.sigma_m**2, 4.0)
    cov[:, 0, 0] = var_xy
    cov[:, 1, 1] = var_xy
    cov[:, 2, 2] = np.where(level == 0, np.radians(sc.sigma_deg) ** 2, 1.0)
    # live hypotheses: many while searching, decaying; one to three while tracking
    n_hyp = np.where(level == 0, 1 + (np.arange(t_s.size) % 3), 0).astype(np.int32)
    since = np.zeros(t_s.size)
    starts = [0.0, *[k + sc.wrong_ok_s for k in kid_s]]
    for st in starts:
        m = glob & (t_s >= st)
        since[m] = t_s[m] - st
    n_hyp[glob] = np.maximum(4, (400 * np.exp(-since[glob] / 2.5))).astype(np.int32)
    offsets = [0]
    hyp_pose = []
    hyp_prob = []
    for i in range(t_s.size):
        m = int(min(n_hyp[i], 25))
        others = np.column_stack(
            [rng.uniform(0.5, 11.5, m - 1), rng.uniform(0.5, 7.5, m - 1), rng.uniform(-np.pi, np.pi, m - 1)]
        )
        pts = np.vstack([est[i : i + 1], others])
        hyp_pose.append(pts)
        p = np.full(m, 1.0 / m)
        hyp_prob.append(p)
        offsets.append(offsets[-1] + m)
    maxp = np.where(level == 0, 0.9, 1.0 / np.maximum(n_hyp, 1))
    cpu = np.where(level == 0, sc.cpu_tracking_ms, sc.cpu_global_ms) * (
        1 + 0.1 * rng.standard_normal(t_s.size)
    )
    if not sc.record_timing:
        cpu = np.zeros(t_s.size)
    # belief over a 0.25 m grid at 1 Hz: Gaussian blobs at the truth and the wrong places, sharpening
    res_b = 0.25
    hb, wb = int(8 / res_b), int(12 / res_b)
    yy, xx = np.mgrid[0:hb, 0:wb]
    cx = (xx + 0.5) * res_b
    cy = (yy + 0.5) * res_b
    free_b = (
        run.grid.occupancy[(cy / run.grid.resolution_m).astype(int), (cx / run.grid.resolution_m).astype(int)]
        == 0
    )
    belief_t_s = np.arange(0.0, end_s + 1e-9, 1.0)
    beliefs = []
    for tb in belief_t_s:
        i = min(int(round(tb * sc.rate_hz)), t_s.size - 1)
        width = 0.25 + 2.0 * math.exp(-tb / 3.0)
        w_true = 1.0 - 0.8 * math.exp(-tb / 3.0)
        b = w_true * np.exp(-((cx - truth[i, 0]) ** 2 + (cy - truth[i, 1]) ** 2) / (2 * width**2))
        for ws in wrong_spots:
            b += (
                (1 - w_true)
                * 0.6
                * np.exp(-((cx - ws[0]) ** 2 + (cy - ws[1]) ** 2) / (2 * (1.5 * width) ** 2))
            )
        b *= free_b
        beliefs.append(np.round(100.0 * b / b.max()).astype(np.int8))
    # local grids and polar histograms every 2 s, around the true pose
    lg_t_s = np.arange(1.0, end_s + 1e-9, 2.0)
    lg_truth = truth_at(lg_t_s, kid_s[0] if kid_s else None)
    locals_ = [local_grid_at(run.grid, p) for p in lg_truth]
    polars = np.stack([ovt_polar(g, 0.1) for g in locals_]) if locals_ else np.zeros((0, 360), np.float32)
    # baselines at 10 Hz: odometry placed at the start pose; compass: odometry steps along the compass heading
    start = run.gt_pose[0]
    idx = np.arange(0, run.odom_t_ns.size, 5)
    o = run.odom_pose
    c, s = math.cos(start[2]), math.sin(start[2])
    base_odom = np.stack(
        [start[0] + c * o[:, 0] - s * o[:, 1], start[1] + s * o[:, 0] + c * o[:, 1], o[:, 2] + start[2]],
        axis=1,
    )
    heading = np.interp(
        (run.odom_t_ns - t0) * 1e-9, (run.compass_t_ns - t0) * 1e-9, np.unwrap(run.compass_heading_rad)
    )
    step = np.hypot(np.diff(o[:, 0]), np.diff(o[:, 1]))
    base_comp = np.zeros_like(base_odom)
    base_comp[0] = start
    base_comp[1:, 0] = start[0] + np.cumsum(step * np.cos(heading[:-1]))
    base_comp[1:, 1] = start[1] + np.cumsum(step * np.sin(heading[:-1]))
    base_comp[:, 2] = heading
    base_odom[:, 2] = (base_odom[:, 2] + np.pi) % (2 * np.pi) - np.pi
    base_comp[:, 2] = (base_comp[:, 2] + np.pi) % (2 * np.pi) - np.pi
    source = {
        "kind": "simulation",
        "scenario_name": run.scenario_name,
        "scenario_sha256": hashlib.sha256(run.scenario_yaml.encode("utf-8")).hexdigest(),
        "seed": str(run.seed),
    }
    return LocalizationRecord(
        source_log=source_log,
        source_metadata=source,
        config_yaml="gamma: 0.5\nK: 0.3\n",
        grid=run.grid,
        pose_t_ns=t_ns,
        pose=est,
        pose_cov=cov,
        hyp_offsets=np.array(offsets, dtype=np.int64),
        hyp_pose=np.vstack(hyp_pose),
        hyp_prob=np.concatenate(hyp_prob),
        diag_n_hypotheses=n_hyp,
        diag_max_probability=maxp,
        diag_cpu_ms=cpu,
        diag_level=level,
        diag_mode=[str(m) for m in mode],
        belief_t_ns=t0 + np.round(belief_t_s * 1e9).astype(np.int64),
        belief=beliefs,
        belief_resolution_m=res_b,
        belief_origin=(0.0, 0.0),
        baseline_odom_t_ns=run.odom_t_ns[idx].copy(),
        baseline_odom_pose=base_odom[idx],
        baseline_compass_pose=base_comp[idx],
        local_grid_t_ns=t0 + np.round(lg_t_s * 1e9).astype(np.int64),
        local_grids=locals_,
        local_grid_resolution_m=0.1,
        polar_t_ns=t0 + np.round(lg_t_s * 1e9).astype(np.int64),
        polar_histograms=polars,
    )


def with_source(
    loc: LocalizationRecord, *, seed: int | None = None, sha: str | None = None
) -> LocalizationRecord:
    """A copy of ``loc`` claiming another source run (for the mismatch tests)."""
    meta = dict(loc.source_metadata)
    if seed is not None:
        meta["seed"] = str(seed)
    if sha is not None:
        meta["scenario_sha256"] = sha
    return replace(loc, source_metadata=meta)


# ------------------------------------------------------------------------------------ foreign logs


def _yaw_to_quaternion(ts: Any, yaw: float) -> Any:
    return ts.types["geometry_msgs/msg/Quaternion"](
        x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw)
    )


def _stamp_header(ts: Any, t_ns: int, frame: str) -> Any:
    stamp = ts.types["builtin_interfaces/msg/Time"](
        sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000)
    )
    return ts.types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)


def pose_messages(
    t_ns: np.ndarray, pose: np.ndarray, topic: str, msgtype: str, *, frame: str = "map"
) -> list[tuple[str, str, int, Any]]:
    """Poses ``(n, 3)`` as rosbags messages of ``msgtype``: PoseStamped, PoseWithCovarianceStamped, Odometry
    (child base_link) or TFMessage (``frame`` -> base_link, plus an odom -> base_link transform in the same
    message that a reader must skip)."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    g = ts.types
    out: list[tuple[str, str, int, Any]] = []
    for t, (x, y, yaw) in zip(np.asarray(t_ns).tolist(), np.asarray(pose).tolist(), strict=True):
        p = g["geometry_msgs/msg/Pose"](
            position=g["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=_yaw_to_quaternion(ts, yaw)
        )
        cov = np.zeros(36)
        cov[0] = cov[7] = 0.01
        cov[35] = 0.001
        if msgtype == "geometry_msgs/msg/PoseStamped":
            msg = g[msgtype](header=_stamp_header(ts, t, frame), pose=p)
        elif msgtype == "geometry_msgs/msg/PoseWithCovarianceStamped":
            msg = g[msgtype](
                header=_stamp_header(ts, t, frame),
                pose=g["geometry_msgs/msg/PoseWithCovariance"](pose=p, covariance=cov),
            )
        elif msgtype == "nav_msgs/msg/Odometry":
            vec = g["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
            msg = g[msgtype](
                header=_stamp_header(ts, t, frame),
                child_frame_id="base_link",
                pose=g["geometry_msgs/msg/PoseWithCovariance"](pose=p, covariance=cov),
                twist=g["geometry_msgs/msg/TwistWithCovariance"](
                    twist=g["geometry_msgs/msg/Twist"](linear=vec, angular=vec), covariance=np.zeros(36)
                ),
            )
        elif msgtype == "tf2_msgs/msg/TFMessage":
            tr = g["geometry_msgs/msg/Transform"](
                translation=g["geometry_msgs/msg/Vector3"](x=x, y=y, z=0.0),
                rotation=_yaw_to_quaternion(ts, yaw),
            )
            decoy = g["geometry_msgs/msg/Transform"](
                translation=g["geometry_msgs/msg/Vector3"](x=-x, y=3.0, z=0.0),
                rotation=_yaw_to_quaternion(ts, 1.0),
            )
            ts_type = g["geometry_msgs/msg/TransformStamped"]
            msg = g[msgtype](
                transforms=[
                    ts_type(header=_stamp_header(ts, t, "odom"), child_frame_id="base_link", transform=decoy),
                    ts_type(
                        header=_stamp_header(ts, t, "/" + frame), child_frame_id="base_link", transform=tr
                    ),
                ]
            )
        else:
            raise ValueError(msgtype)
        out.append((topic, msgtype, int(t), msg))
    return out


def rigid(pose: np.ndarray, offset: tuple[float, float, float]) -> np.ndarray:
    """``offset * pose``: poses ``(n, 3)`` seen from a frame moved by ``offset`` (x [m], y [m], yaw [rad])."""
    ox, oy, oth = offset
    c, s = math.cos(oth), math.sin(oth)
    p = np.asarray(pose, dtype=np.float64)
    return np.column_stack([ox + c * p[:, 0] - s * p[:, 1], oy + s * p[:, 0] + c * p[:, 1], p[:, 2] + oth])
