"""``histloc import rosbag1``: a ROS 1 bag (the other format real Pioneer data comes in) to histloc's topics.

Read with the ``rosbags`` package (pure Python; message definitions from the bag's own connection records,
Noetic's for the rest). Topics are named by options; left out, a sensor or odometry topic is taken when the
bag has exactly one of the needed type (the truth only when named):

* ``--odom-topic``: ``nav_msgs/Odometry`` -> ``/odom`` (pose and twist as recorded, in its own frame; its
  ``child_frame_id`` is the robot frame the mounts are expressed in);
* ``--scan-topic``: ``sensor_msgs/LaserScan`` -> ``/scan`` (frame ``laser``);
* ``--sonar-topic``: ``sensor_msgs/Range`` (one frame per transducer, numbered in sorted frame order) or
  ``sensor_msgs/PointCloud`` (RosAria's ``/RosAria/sonar``: one point per transducer in the robot frame,
  index order; the range is the distance from the Pioneer 2DX mount of DESIGN.md to the point, and a point
  at or beyond 5 m means no echo) -> ``/sonar/range``;
* ``--truth-topic``: ``geometry_msgs/PoseStamped``, ``PoseWithCovarianceStamped`` or ``nav_msgs/Odometry``
  -> ``/ground_truth/pose``.

Sensor mounts come from the bag's ``/tf_static`` and ``/tf`` (``tf2_msgs/TFMessage`` or ``tf/tfMessage``),
chains composed into the robot frame; a sensor frame the tree does not reach sits at the robot's origin
(the metadata lists such frames under ``mounts_missing``). Stamps are the messages' ``header.stamp`` (the
bag's receive time where a stamp is zero).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from histloc_cli.errors import InputError
from histloc_cli.maps import load_map
from histloc_cli.recorded import IMPORTER_VERSION
from histloc_cli.recorded.importer import dataset_name, input_record, odometry_clock, parse_odometry_lag
from histloc_cli.recorded.sonar_from_laser import RANGE_MAX_M, RANGE_MIN_M, pioneer_mounts
from histloc_cli.recorded.truth import compose, inverse
from histloc_cli.recorded.writer import LaserSeries, RecordedLog, SonarSeries

LASER_SCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
RANGE = "sensor_msgs/msg/Range"
POINT_CLOUD = "sensor_msgs/msg/PointCloud"
TRUTH_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped", ODOMETRY)
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
#: PointCloud sonar: a point at least this far from its transducer is "no echo" [m] (RosAria reports the
#: maximum range, 5 m, then).
POINT_CLOUD_NO_ECHO_M = RANGE_MAX_M - 1e-3


def _yaw(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _stamp_ns(msg: Any, fallback_ns: int) -> int:
    st = msg.header.stamp
    t = int(st.sec) * 1_000_000_000 + int(st.nanosec)
    return t if t > 0 else int(fallback_ns)


def _pick(
    topics: dict[str, str],
    wanted: str | None,
    types: tuple[str, ...],
    option: str,
    path: Path,
    *,
    required: bool,
) -> str | None:
    if wanted is not None:
        if wanted not in topics:
            have = ", ".join(f"{t} ({m})" for t, m in sorted(topics.items())) or "none"
            raise InputError(f"the bag has no topic {wanted!r} (it has: {have})", file=path, field=option)
        if topics[wanted] not in types:
            raise InputError(
                f"topic {wanted!r} has type {topics[wanted]}, expected {' or '.join(types)}",
                file=path,
                field=option,
            )
        return wanted
    found = sorted(t for t, m in topics.items() if m in types)
    if len(found) == 1:
        return found[0]
    if len(found) > 1:
        raise InputError(
            f"the bag has several {' / '.join(types)} topics ({', '.join(found)}); name one",
            file=path,
            field=option,
        )
    if required:
        raise InputError(f"the bag has no {' / '.join(types)} topic", file=path, field=option)
    return None


def _mounts_in(
    edges: dict[str, tuple[str, np.ndarray]], base: str, frames: list[str]
) -> tuple[dict[str, np.ndarray], list[str]]:
    """Pose of each of ``frames`` in ``base`` through the tf tree ``edges`` (child -> (parent, pose))."""

    def to_root(frame: str) -> tuple[str, np.ndarray]:
        pose = np.zeros(3)
        for _ in range(len(edges) + 1):
            if frame not in edges:
                break
            parent, rel = edges[frame]
            pose = compose(rel, pose)
            frame = parent
        return frame, pose

    base_root, base_pose = to_root(base)
    out: dict[str, np.ndarray] = {}
    missing: list[str] = []
    for f in frames:
        root, pose = to_root(f)
        if f == base:
            out[f] = np.zeros(3)
        elif root == base_root and (f in edges):
            out[f] = compose(inverse(base_pose), pose)
        else:
            out[f] = np.zeros(3)
            missing.append(f)
    return out, missing


def import_rosbag1(
    bag_path: str | Path,
    *,
    scan_topic: str | None = None,
    odom_topic: str | None = None,
    sonar_topic: str | None = None,
    truth_topic: str | None = None,
    map_path: str | Path | None = None,
    odometry_lag: str | float = "auto",
) -> tuple[RecordedLog, str]:
    """Read the ROS 1 bag ``bag_path`` into a :class:`RecordedLog` (module docstring); returns it and a
    one-line summary. ``odometry_lag`` as for ``histloc import carmen`` (measured from the laser scans;
    a bag without a LaserScan topic is not measured)."""
    odometry_lag = parse_odometry_lag(odometry_lag)
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    path = Path(bag_path)
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS1_NOETIC))
        reader.open()
    except Exception as exc:  # rosbags raises its own errors for anything that is not a readable bag
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"cannot read the ROS 1 bag: {first}", file=path) from None
    try:
        topics = {c.topic: c.msgtype for c in reader.connections}
        odom_t = _pick(topics, odom_topic, (ODOMETRY,), "--odom-topic", path, required=True)
        scan_t = _pick(topics, scan_topic, (LASER_SCAN,), "--scan-topic", path, required=False)
        sonar_t = _pick(topics, sonar_topic, (RANGE, POINT_CLOUD), "--sonar-topic", path, required=False)
        truth_t = (
            _pick(topics, truth_topic, TRUTH_TYPES, "--truth-topic", path, required=False)
            if (truth_topic is not None)
            else None
        )
        if scan_t is None and sonar_t is None:
            raise InputError(
                "the bag has no sensor_msgs/LaserScan topic and no --sonar-topic was found; name one with "
                "--scan-topic or --sonar-topic",
                file=path,
                field="--scan-topic",
            )
        tf_topics = [t for t, m in topics.items() if m in TF_TYPES and t in ("/tf", "/tf_static")]
        wanted = [t for t in (odom_t, scan_t, sonar_t, truth_t) if t is not None] + tf_topics
        conns = [c for c in reader.connections if c.topic in wanted]
        od: list[tuple[int, float, float, float, float, float]] = []
        child = ""
        scans: list[tuple[int, np.ndarray]] = []
        scan_geom: tuple[float, float, float, float] | None = None
        scan_frame = ""
        sonar_rows: list[tuple[int, str, float]] = []
        sonar_geom: tuple[float, float, float] | None = None
        clouds: list[tuple[int, np.ndarray]] = []
        cloud_frame = ""
        truth: list[tuple[int, float, float, float]] = []
        edges: dict[str, tuple[str, np.ndarray]] = {}
        for conn, log_ns, raw in reader.messages(connections=conns):
            msg: Any = reader.deserialize(raw, conn.msgtype)
            topic = conn.topic
            if topic in tf_topics:
                for tr in msg.transforms:
                    name = str(tr.child_frame_id).lstrip("/")
                    if name not in edges:
                        tt = tr.transform.translation
                        edges[name] = (
                            str(tr.header.frame_id).lstrip("/"),
                            np.array([tt.x, tt.y, _yaw(tr.transform.rotation)]),
                        )
                continue
            t = _stamp_ns(msg, log_ns)
            if topic == odom_t:
                p = msg.pose.pose
                od.append(
                    (
                        t,
                        p.position.x,
                        p.position.y,
                        _yaw(p.orientation),
                        msg.twist.twist.linear.x,
                        msg.twist.twist.angular.z,
                    )
                )
                child = child or str(msg.child_frame_id).lstrip("/")
            if topic == scan_t:
                ranges = np.asarray(msg.ranges, dtype=np.float32)
                geom = (
                    float(msg.angle_min),
                    float(msg.angle_increment),
                    float(msg.range_min),
                    float(msg.range_max),
                )
                if scan_geom is None:
                    scan_geom, scan_frame = geom, str(msg.header.frame_id).lstrip("/")
                elif ranges.size != scans[0][1].size:
                    raise InputError(
                        f"scan at {t} ns has {ranges.size} beams, the first had {scans[0][1].size}; "
                        "one laser must keep its beam count",
                        file=path,
                        field="--scan-topic",
                    )
                scans.append((t, ranges))
            if topic == sonar_t:
                if conn.msgtype == RANGE:
                    if sonar_geom is None:
                        sonar_geom = (float(msg.field_of_view), float(msg.min_range), float(msg.max_range))
                    sonar_rows.append((t, str(msg.header.frame_id).lstrip("/"), float(msg.range)))
                else:
                    pts = np.array([[q.x, q.y] for q in msg.points], dtype=np.float64).reshape(-1, 2)
                    cloud_frame = cloud_frame or str(msg.header.frame_id).lstrip("/")
                    clouds.append((t, pts))
            if topic == truth_t:
                p = msg.pose.pose if conn.msgtype != TRUTH_TYPES[0] else msg.pose
                truth.append((t, p.position.x, p.position.y, _yaw(p.orientation)))
    finally:
        reader.close()
    if len(od) < 2:
        raise InputError(f"fewer than two odometry messages on {odom_t!r}", file=path, field="--odom-topic")
    base = child or "base_link"
    od.sort(key=lambda r: r[0])
    oda = np.array([r[1:] for r in od], dtype=np.float64)
    odom_t_ns = np.array([r[0] for r in od], dtype=np.int64)
    frames = [f for f in {scan_frame, cloud_frame, *(r[1] for r in sonar_rows)} if f]
    mounts, missing = _mounts_in(edges, base, sorted(frames))

    scan_series = None
    lag_meta: dict[str, str] = {}
    if scans and scan_geom is not None:
        scans.sort(key=lambda s: s[0])
        a0, inc, rmin, rmax = scan_geom
        m = mounts.get(scan_frame, np.zeros(3))
        scan_series = LaserSeries(
            t_ns=np.array([s[0] for s in scans], dtype=np.int64),
            ranges_m=np.array([s[1] for s in scans], dtype=np.float32),
            angle_min_rad=a0,
            angle_increment_rad=inc,
            range_min_m=rmin,
            range_max_m=rmax,
            mount=(float(m[0]), float(m[1]), float(m[2])),
        )
        lag_s, lag_meta = odometry_clock(odometry_lag, scan_series, odom_t_ns, oda[:, 2])
        if lag_s:  # the odometry stamped t + lag describes the robot at the scans' t: stamp it t
            odom_t_ns = odom_t_ns - int(round(lag_s * 1e9))
    sonar_series = None
    if sonar_rows and sonar_geom is not None:
        names = sorted({r[1] for r in sonar_rows})
        index = {n: i for i, n in enumerate(names)}
        fov, lo, hi = sonar_geom
        rng = np.array([r[2] for r in sonar_rows], dtype=np.float32)
        rng = np.where(np.isfinite(rng) & (rng < hi), rng, np.inf).astype(np.float32)
        sonar_series = SonarSeries(
            t_ns=np.array([r[0] for r in sonar_rows], dtype=np.int64),
            sonar_id=np.array([index[r[1]] for r in sonar_rows], dtype=np.int16),
            range_m=rng,
            mounts=np.array([mounts[n] for n in names], dtype=np.float64).reshape(-1, 3),
            beam_width_rad=fov,
            range_min_m=lo,
            range_max_m=hi,
        )
    elif clouds:
        ring = pioneer_mounts()
        n_pts = {c[1].shape[0] for c in clouds}
        if len(n_pts) != 1 or next(iter(n_pts)) not in (8, 16):
            raise InputError(
                "sonar point clouds must hold 8 or 16 points (one per Pioneer transducer), got "
                f"{sorted(n_pts)}",
                file=path,
                field="--sonar-topic",
            )
        k = next(iter(n_pts))
        cm = mounts.get(cloud_frame, np.zeros(3))
        t_c = np.repeat(np.array([c[0] for c in clouds], dtype=np.int64), k)
        pts = np.concatenate([c[1] for c in clouds])
        pts_base = compose(np.broadcast_to(cm, (pts.shape[0], 3)), np.column_stack([pts, np.zeros(len(pts))]))
        ids = np.tile(np.arange(k, dtype=np.int16), len(clouds))
        d = np.hypot(pts_base[:, 0] - ring[ids, 0], pts_base[:, 1] - ring[ids, 1])
        d = np.where(d < POINT_CLOUD_NO_ECHO_M, d, np.inf).astype(np.float32)
        sonar_series = SonarSeries(
            t_ns=t_c,
            sonar_id=ids,
            range_m=d,
            mounts=ring[:k],
            beam_width_rad=math.radians(30.0),
            range_min_m=RANGE_MIN_M,
            range_max_m=RANGE_MAX_M,
        )
    truth.sort(key=lambda r: r[0])
    tr = np.array(truth, dtype=np.float64).reshape(-1, 4)
    grid = load_map(map_path) if map_path is not None else None
    inputs = [input_record("bag", path)] + ([input_record("map", map_path)] if map_path is not None else [])
    opts = {"scan_topic": scan_t, "odom_topic": odom_t, "sonar_topic": sonar_t, "truth_topic": truth_t,
            "odometry_lag": odometry_lag}
    metadata = {
        "source_format": "rosbag1",
        "importer_version": IMPORTER_VERSION,
        "scenario_name": dataset_name(path),
        "inputs": json.dumps(inputs, separators=(",", ":")),
        "options": json.dumps(opts, sort_keys=True, separators=(",", ":")),
        "sensor": "laser" if scan_series is not None else "sonar",
        "base_frame": base,
        "mounts_missing": json.dumps(sorted(missing), separators=(",", ":")),
        **lag_meta,
    }
    if truth_t is not None:
        metadata["truth_source"] = f"{truth_t} of the bag"
    log = RecordedLog(
        odom_t_ns=odom_t_ns,
        odom_pose=np.ascontiguousarray(oda[:, 0:3]),
        odom_twist=np.ascontiguousarray(oda[:, 3:5]),
        gt_t_ns=np.array([r[0] for r in truth], dtype=np.int64),
        gt_pose=np.ascontiguousarray(tr[:, 1:4]),
        scan=scan_series,
        sonar=sonar_series,
        grid=grid,
        metadata=metadata,
    )
    parts = [f"{odom_t_ns.size} odometry messages"]
    if scan_series is not None:
        parts.append(f"{scan_series.t_ns.size} scans")
    if sonar_series is not None:
        parts.append(f"{sonar_series.t_ns.size} sonar readings")
    if tr.shape[0]:
        parts.append(f"{tr.shape[0]} truth poses")
    if missing:
        parts.append(f"no mount for {', '.join(sorted(missing))} (placed at the robot origin)")
    return log, "; ".join(parts)
