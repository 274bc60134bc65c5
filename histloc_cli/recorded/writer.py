"""Imported recordings as arrays (:class:`RecordedLog`) and as ROS 2 MCAP logs (DESIGN.md "Real recorded
logs"), read back, and cut into time windows.

Topics of an imported log (in this order, which breaks ties between messages of equal stamps):

* ``/tf_static`` (``tf2_msgs/msg/TFMessage``): base_link -> ``laser`` or -> ``sonar_NN``, from the log's
  offsets; latched, once at the first stamp;
* ``/map`` (``nav_msgs/msg/OccupancyGrid``): when a map was given; latched;
* ``/ground_truth/pose`` (``geometry_msgs/msg/PoseStamped``): frame ``map``, from the corrected log;
* ``/odom`` (``nav_msgs/msg/Odometry``): the log's own odometry frame (``odom``), as recorded, child
  ``base_link``, twist (tv, rv);
* ``/tf`` (``tf2_msgs/msg/TFMessage``): odom -> base_link at the odometry stamps;
* ``/scan`` (``sensor_msgs/msg/LaserScan``): frame ``laser``; or, with a pseudo-sonar ring,
  ``/sonar/range`` (``sensor_msgs/msg/Range``): one per pseudo-sonar per scan, frame ``sonar_NN``.

Every ``header.stamp`` equals its message's ``log_time`` and ``publish_time``: the data set's own stamps
(repaired where needed, :mod:`~histloc_cli.recorded.carmen`). The metadata record ``histloc`` holds
``kind: recorded`` and what the caller adds (inputs, their sha256, options, importer version), plus the
exact float64 values that the messages carry as float32 (laser geometry, map resolution), so
:func:`load_recorded` gives back the arrays written. Same log = same bytes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from histloc_cli import __version__
from histloc_cli.errors import LogFormatError
from histloc_cli.log import cdr
from histloc_cli.log import topics as T
from histloc_cli.log.container import MESSAGE_RECORD_PREFIX
from histloc_cli.log.records import sonar_frame
from histloc_cli.log.writer import McapBuilder, write_parts_atomically
from histloc_cli.maps import GridMap

SCAN: str = "/scan"
LASER_FRAME: str = "laser"
KIND_RECORDED: str = "recorded"

#: Metadata keys the builder writes itself (the caller's ``metadata`` may not override them).
RECORDED_METADATA_KEYS = frozenset(
    {
        "kind",
        "histloc_version",
        "duration_s",
        "start_time_ns",
        "kidnaps",
        "map_name",
        "map_resolution_m",
        "laser_mount",
        "laser_angle_min_rad",
        "laser_angle_increment_rad",
        "laser_range_min_m",
        "laser_range_max_m",
        "sonar_mounts",
        "sonar_beam_width_rad",
        "sonar_range_min_m",
        "sonar_range_max_m",
    }
)


@dataclass
class LaserSeries:
    """Laser scans: one row of ranges per scan, all with the same geometry."""

    t_ns: np.ndarray  # int64 (N,)
    ranges_m: np.ndarray  # float32 (N, n); >= range_max_m: no return
    angle_min_rad: float
    angle_increment_rad: float
    range_min_m: float
    range_max_m: float
    mount: tuple[float, float, float]  # laser in base_link: x [m], y [m], yaw [rad]


@dataclass
class SonarSeries:
    """Range readings, one per transducer firing."""

    t_ns: np.ndarray  # int64 (K,)
    sonar_id: np.ndarray  # int16 (K,) index into mounts
    range_m: np.ndarray  # float32 (K,); +inf: no echo
    mounts: np.ndarray  # float64 (S, 3) in base_link
    beam_width_rad: float  # full cone (Range.field_of_view)
    range_min_m: float
    range_max_m: float


@dataclass
class RecordedLog:
    """An imported recording (see the module docstring for the topics it becomes)."""

    odom_t_ns: np.ndarray  # int64 (M,)
    odom_pose: np.ndarray  # float64 (M, 3) frame odom
    odom_twist: np.ndarray  # float64 (M, 2) v [m/s], omega [rad/s]
    gt_t_ns: np.ndarray  # int64 (G,)
    gt_pose: np.ndarray  # float64 (G, 3) frame map
    scan: LaserSeries | None = None
    sonar: SonarSeries | None = None
    grid: GridMap | None = None
    metadata: dict[str, str] = field(default_factory=dict)

    def span_ns(self) -> tuple[int, int]:
        """First and last stamp of any message."""
        stamps = [a for a in (self.odom_t_ns, self.gt_t_ns) if a.size]
        if self.scan is not None and self.scan.t_ns.size:
            stamps.append(self.scan.t_ns)
        if self.sonar is not None and self.sonar.t_ns.size:
            stamps.append(self.sonar.t_ns)
        if not stamps:
            return (0, 0)
        return (min(int(a.min()) for a in stamps), max(int(a.max()) for a in stamps))


def _f(x: float) -> str:
    return repr(float(x))


def _json(v: object) -> str:
    return json.dumps(v, separators=(",", ":"))


def recorded_metadata(log: RecordedLog) -> dict[str, str]:
    """The ``histloc`` metadata record of ``log``."""
    lo, hi = log.span_ns()
    meta = {
        "kind": KIND_RECORDED,
        "histloc_version": __version__,
        "duration_s": _f((hi - lo) / 1e9),
        "start_time_ns": str(lo),
        "kidnaps": "[]",
    }
    if log.grid is not None:
        meta["map_name"] = log.grid.name
        meta["map_resolution_m"] = _f(log.grid.resolution_m)
    if log.scan is not None:
        s = log.scan
        meta["laser_mount"] = _json([float(v) for v in s.mount])
        meta["laser_angle_min_rad"] = _f(s.angle_min_rad)
        meta["laser_angle_increment_rad"] = _f(s.angle_increment_rad)
        meta["laser_range_min_m"] = _f(s.range_min_m)
        meta["laser_range_max_m"] = _f(s.range_max_m)
    if log.sonar is not None:
        so = log.sonar
        meta["sonar_mounts"] = _json(np.asarray(so.mounts, dtype=np.float64).reshape(-1, 3).tolist())
        meta["sonar_beam_width_rad"] = _f(so.beam_width_rad)
        meta["sonar_range_min_m"] = _f(so.range_min_m)
        meta["sonar_range_max_m"] = _f(so.range_max_m)
    clash = sorted(set(meta) & set(log.metadata))
    if clash:
        raise ValueError(f"RecordedLog.metadata may not set the standard keys {', '.join(clash)}")
    return {**meta, **{str(k): str(v) for k, v in log.metadata.items()}}


def _mount3(values: Any) -> tuple[float, float, float]:
    x, y, yaw = (float(v) for v in values)
    return (x, y, yaw)


def _tf(stamp: cdr.Header, child: str, mount: Any) -> cdr.TransformStamped:
    x, y, yaw = (float(v) for v in mount)
    return cdr.TransformStamped(
        stamp, child, cdr.Transform(cdr.Vector3(x, y, 0.0), cdr.quaternion_from_yaw(yaw))
    )


def build_recorded(log: RecordedLog) -> McapBuilder:
    """The builder holding every channel, message and the metadata record of ``log``."""
    lo, _hi = log.span_ns()
    b = McapBuilder()
    msg_prefix = MESSAGE_RECORD_PREFIX
    ch_tf_static = b.add_channel(T.TF_STATIC, T.TF_MESSAGE)
    ch_map = b.add_channel(T.MAP, T.OCCUPANCY_GRID) if log.grid is not None else None
    ch_gt = b.add_channel(T.GROUND_TRUTH_POSE, T.POSE_STAMPED) if log.gt_t_ns.size else None
    ch_odom = b.add_channel(T.ODOM, T.ODOMETRY)
    ch_tf = b.add_channel(T.TF, T.TF_MESSAGE)
    ch_scan = b.add_channel(SCAN, T.LASER_SCAN) if log.scan is not None else None
    ch_sonar = b.add_channel(T.SONAR_RANGE, T.RANGE) if log.sonar is not None else None

    header = cdr.Header(cdr.stamp_from_ns(lo), T.BASE_FRAME)
    transforms = []
    if log.scan is not None:
        transforms.append(_tf(header, LASER_FRAME, log.scan.mount))
    if log.sonar is not None:
        mounts = np.asarray(log.sonar.mounts, dtype=np.float64).reshape(-1, 3)
        used = sorted(set(np.asarray(log.sonar.sonar_id).tolist())) if log.sonar.t_ns.size else []
        for i in used:
            transforms.append(_tf(header, sonar_frame(int(i)), tuple(mounts[int(i)].tolist())))
    b.add_messages(ch_tf_static, [lo], [cdr.encode(T.TF_MESSAGE, cdr.TFMessage(tuple(transforms)))])
    if ch_map is not None and log.grid is not None:
        g = log.grid
        msg = cdr.OccupancyGrid(
            cdr.Header(cdr.stamp_from_ns(lo), T.MAP_FRAME),
            cdr.MapMetaData(
                cdr.stamp_from_ns(lo),
                g.resolution_m,
                g.width,
                g.height,
                cdr.Pose(cdr.Point(g.origin_x_m, g.origin_y_m, 0.0), cdr.Quaternion(0.0, 0.0, 0.0, 1.0)),
            ),
            np.ascontiguousarray(g.occupancy, dtype=np.int8).reshape(-1),
        )
        b.add_messages(ch_map, [lo], [cdr.encode(T.OCCUPANCY_GRID, msg)])
    if ch_gt is not None:
        b.add_rows(
            ch_gt,
            log.gt_t_ns,
            cdr.pose_stamped_rows(log.gt_t_ns, log.gt_pose, frame_id=T.MAP_FRAME, prefix=msg_prefix),
        )
    b.add_rows(
        ch_odom,
        log.odom_t_ns,
        cdr.odometry_rows(
            log.odom_t_ns,
            log.odom_pose,
            log.odom_twist,
            frame_id=T.ODOM_FRAME,
            child_frame_id=T.BASE_FRAME,
            prefix=msg_prefix,
        ),
    )
    b.add_rows(
        ch_tf,
        log.odom_t_ns,
        cdr.tf_single_rows(
            log.odom_t_ns,
            log.odom_pose,
            frame_id=T.ODOM_FRAME,
            child_frame_id=T.BASE_FRAME,
            prefix=msg_prefix,
        ),
    )
    if ch_scan is not None and log.scan is not None:
        s = log.scan
        n = int(s.ranges_m.shape[1])
        a_max = s.angle_min_rad + (n - 1) * s.angle_increment_rad
        empty = np.zeros(0, dtype=np.float32)
        payloads = [
            cdr.encode(
                T.LASER_SCAN,
                cdr.LaserScan(
                    cdr.Header(cdr.stamp_from_ns(int(t)), LASER_FRAME),
                    s.angle_min_rad,
                    a_max,
                    s.angle_increment_rad,
                    0.0,
                    0.0,
                    s.range_min_m,
                    s.range_max_m,
                    np.ascontiguousarray(row, dtype=np.float32),
                    empty,
                ),
            )
            for t, row in zip(s.t_ns.tolist(), s.ranges_m, strict=True)
        ]
        b.add_messages(ch_scan, s.t_ns, payloads)
    if ch_sonar is not None and log.sonar is not None:
        so = log.sonar
        ids = np.asarray(so.sonar_id, dtype=np.int64)
        for i in np.unique(ids).tolist():
            sel = np.flatnonzero(ids == i)
            rows = cdr.range_rows(
                so.t_ns[sel],
                np.asarray(so.range_m, dtype=np.float32)[sel],
                frame_id=sonar_frame(int(i)),
                field_of_view_rad=so.beam_width_rad,
                min_range_m=so.range_min_m,
                max_range_m=so.range_max_m,
                prefix=msg_prefix,
            )
            b.add_rows(ch_sonar, so.t_ns[sel], rows, sequence=sel)
    b.add_metadata(T.METADATA_NAME, recorded_metadata(log))
    return b


def write_recorded(log: RecordedLog, path: str | Path) -> None:
    """Write ``log`` as an MCAP file, atomically and byte-deterministically."""
    write_parts_atomically(path, build_recorded(log).build())


# ============================================================================================ reading


def _meta_float(meta: dict[str, str], key: str, fallback: float) -> float:
    try:
        return float(meta[key])
    except (KeyError, ValueError):
        return fallback


def load_recorded(path: str | Path) -> RecordedLog:
    """Read a log written by :func:`write_recorded` back into its :class:`RecordedLog` (the other
    direction of the round trip; yaw angles come back wrapped to (-pi, pi])."""
    from histloc_cli.log.reader import LogReader

    p = Path(path)
    with LogReader(p) as r:
        meta = dict(r.metadata().get(T.METADATA_NAME, {}))
        if meta.get("kind") != KIND_RECORDED:
            raise LogFormatError(
                f"not an imported recording (metadata kind {meta.get('kind')!r}, expected {KIND_RECORDED!r})",
                file=p,
            )
        topics = r.topics()
        cols = r.read_columns_many([t for t in (T.ODOM, T.GROUND_TRUTH_POSE, T.SONAR_RANGE) if t in topics])
        od = cols[T.ODOM]
        gt = cols.get(T.GROUND_TRUTH_POSE)
        scan: LaserSeries | None = None
        if SCAN in topics:
            stamps: list[int] = []
            rows: list[np.ndarray] = []
            first = None
            for m in r.iter_messages([SCAN]):
                first = first or m.msg
                stamps.append(m.log_time_ns)
                rows.append(np.asarray(m.msg.ranges, dtype=np.float32))
            if first is not None:
                scan = LaserSeries(
                    t_ns=np.array(stamps, dtype=np.int64),
                    ranges_m=np.array(rows, dtype=np.float32),
                    angle_min_rad=_meta_float(meta, "laser_angle_min_rad", float(first.angle_min)),
                    angle_increment_rad=_meta_float(
                        meta, "laser_angle_increment_rad", float(first.angle_increment)
                    ),
                    range_min_m=_meta_float(meta, "laser_range_min_m", float(first.range_min)),
                    range_max_m=_meta_float(meta, "laser_range_max_m", float(first.range_max)),
                    mount=_mount3(json.loads(meta.get("laser_mount", "[0,0,0]"))),
                )
        sonar: SonarSeries | None = None
        if T.SONAR_RANGE in topics:
            so = cols[T.SONAR_RANGE]
            mounts = np.array(json.loads(meta.get("sonar_mounts", "[]")), dtype=np.float64).reshape(-1, 3)
            names = {sonar_frame(i): i for i in range(mounts.shape[0])}
            try:
                ids = np.array([names[str(f)] for f in so["frame_id"].tolist()], dtype=np.int16)
            except KeyError as exc:
                raise LogFormatError(f"{T.SONAR_RANGE} has frame {exc} without a mount", file=p) from None
            sonar = SonarSeries(
                t_ns=so["t_ns"].astype(np.int64),
                sonar_id=ids,
                range_m=so["range"].astype(np.float32),
                mounts=mounts,
                beam_width_rad=_meta_float(meta, "sonar_beam_width_rad", 0.0),
                range_min_m=_meta_float(meta, "sonar_range_min_m", 0.0),
                range_max_m=_meta_float(meta, "sonar_range_max_m", 0.0),
            )
        grid = None
        if T.MAP in topics:
            for m in r.iter_messages([T.MAP]):
                msg = m.msg
                w, h = int(msg.info.width), int(msg.info.height)
                occ = np.asarray(msg.data, dtype=np.int8).reshape(h, w).copy()
                grid = GridMap(
                    occ,
                    _meta_float(meta, "map_resolution_m", float(msg.info.resolution)),
                    float(msg.info.origin.position.x),
                    float(msg.info.origin.position.y),
                    name=meta.get("map_name", "map"),
                )
                break
    extra = {k: v for k, v in meta.items() if k not in RECORDED_METADATA_KEYS}
    return RecordedLog(
        odom_t_ns=od["t_ns"].astype(np.int64),
        odom_pose=np.column_stack([od["x"], od["y"], od["yaw"]]).astype(np.float64),
        odom_twist=np.column_stack([od["linear_x"], od["angular_z"]]).astype(np.float64),
        gt_t_ns=gt["t_ns"].astype(np.int64) if gt is not None else np.zeros(0, dtype=np.int64),
        gt_pose=(
            np.column_stack([gt["x"], gt["y"], gt["yaw"]]).astype(np.float64)
            if gt is not None
            else np.zeros((0, 3))
        ),
        scan=scan,
        sonar=sonar,
        grid=grid,
        metadata=extra,
    )


def window(
    log: RecordedLog, start_ns: int, end_ns: int, *, metadata: dict[str, str] | None = None
) -> RecordedLog:
    """The messages of ``log`` stamped in ``[start_ns, end_ns]``; ``metadata`` is added to its own."""

    def sel(t: np.ndarray) -> np.ndarray:
        return np.flatnonzero((t >= start_ns) & (t <= end_ns))

    o, g = sel(log.odom_t_ns), sel(log.gt_t_ns)
    scan = None
    if log.scan is not None:
        k = sel(log.scan.t_ns)
        scan = replace(log.scan, t_ns=log.scan.t_ns[k], ranges_m=log.scan.ranges_m[k])
    sonar = None
    if log.sonar is not None:
        k = sel(log.sonar.t_ns)
        sonar = replace(
            log.sonar, t_ns=log.sonar.t_ns[k], sonar_id=log.sonar.sonar_id[k], range_m=log.sonar.range_m[k]
        )
    return RecordedLog(
        odom_t_ns=log.odom_t_ns[o],
        odom_pose=log.odom_pose[o],
        odom_twist=log.odom_twist[o],
        gt_t_ns=log.gt_t_ns[g],
        gt_pose=log.gt_pose[g],
        scan=scan,
        sonar=sonar,
        grid=log.grid,
        metadata={**log.metadata, **(metadata or {})},
    )
