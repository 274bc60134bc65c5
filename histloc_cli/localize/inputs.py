"""What the localizer reads: range readings, odometry, compass, sensor mounts and the map, as arrays.

:func:`read_inputs` gets them from any ROS 2 MCAP through :class:`histloc_cli.log.reader.LogReader`
(``sensor_msgs/Range`` per transducer firing and/or ``sensor_msgs/LaserScan``, ``nav_msgs/Odometry``,
``std_msgs/Float64`` compass, ``tf2_msgs/TFMessage`` on ``/tf_static``, ``nav_msgs/OccupancyGrid``);
:func:`inputs_from_simulation` from a :class:`~histloc_cli.log.records.SimulationRecord` in memory.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from histloc_cli.errors import LogFormatError, MapError
from histloc_cli.localize.config import LocalizerConfig
from histloc_cli.log import topics as T
from histloc_cli.log.records import SimulationRecord, sonar_frame
from histloc_cli.maps import GridMap, load_map


@dataclass
class LocalizerInputs:
    """Sensor data of one log, sorted by time. Readings are one row per beam (sonar firing or laser ray)."""

    reading_t_ns: np.ndarray  # int64 (K,)
    reading_mount: np.ndarray  # float64 (K, 3) sensor pose in base_link: x [m], y [m], yaw [rad]
    reading_range_m: np.ndarray  # float64 (K,); +inf = no echo
    reading_half_angle_rad: np.ndarray  # float64 (K,) half the cone angle
    reading_range_max_m: np.ndarray  # float64 (K,)
    reading_is_laser: np.ndarray  # bool (K,)
    odom_t_ns: np.ndarray  # int64 (M,)
    odom_pose: np.ndarray  # float64 (M, 3) frame odom
    compass_t_ns: np.ndarray  # int64 (C,)
    compass_heading_rad: np.ndarray  # float64 (C,)
    grid: GridMap
    source_log: str = ""
    source_metadata: dict[str, str] = field(default_factory=dict)

    @property
    def sonar_range_max_m(self) -> float | None:
        sonar = ~self.reading_is_laser
        return float(np.max(self.reading_range_max_m[sonar])) if sonar.any() else None


def inputs_from_simulation(record: SimulationRecord, *, source_log: str = "") -> LocalizerInputs:
    """Inputs straight from a simulation record (what the MCAP would hold)."""
    sonar = record.sonar
    idx = record.sonar_id.astype(np.int64)
    order = np.argsort(record.sonar_t_ns, kind="stable")
    k = idx.size
    return LocalizerInputs(
        reading_t_ns=record.sonar_t_ns[order].astype(np.int64),
        reading_mount=sonar.mounts[idx][order].astype(np.float64),
        reading_range_m=record.sonar_range_m[order].astype(np.float64),
        reading_half_angle_rad=np.full(k, 0.5 * sonar.beam_width_rad),
        reading_range_max_m=np.full(k, sonar.range_max_m),
        reading_is_laser=np.zeros(k, dtype=bool),
        odom_t_ns=record.odom_t_ns.astype(np.int64),
        odom_pose=record.odom_pose.astype(np.float64),
        compass_t_ns=record.compass_t_ns.astype(np.int64),
        compass_heading_rad=record.compass_heading_rad.astype(np.float64),
        grid=record.grid,
        source_log=source_log,
        source_metadata=dict(record.metadata),
    )


def _yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _get(msg: Any, *names: str) -> Any:
    """Attribute path of a decoded message, tolerant of dict- or object-style decoding."""
    cur = msg
    for name in names:
        cur = cur[name] if isinstance(cur, dict) else getattr(cur, name)
    return cur


def _stamp_ns(msg: Any) -> int:
    st = _get(msg, "header", "stamp")
    sec = st["sec"] if isinstance(st, dict) else st.sec
    nsec = st["nanosec"] if isinstance(st, dict) else st.nanosec
    return int(sec) * 1_000_000_000 + int(nsec)


Planar = tuple[float, float, float]  # x [m], y [m], yaw [rad]


def _compose(a: Planar, b: Planar) -> Planar:
    """Planar pose ``b`` (given in frame ``a``) in ``a``'s parent frame."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2])


def _inverse(a: Planar) -> Planar:
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-c * a[0] - s * a[1], s * a[0] - c * a[1], -a[2])


def _mounts_in_base(edges: dict[str, tuple[str, Planar]], base: str) -> dict[str, Planar]:
    """Every child frame of the ``/tf_static`` tree ``edges`` (child -> (parent, pose in parent)) as a planar
    pose in ``base``, composing chains such as ``base_footprint -> base_link -> laser_mount -> laser``.

    A frame whose tree does not contain ``base`` keeps its own transform, as if its parent were ``base``.
    """

    def in_root(frame: str) -> tuple[str, Planar]:
        pose: Planar = (0.0, 0.0, 0.0)
        for _ in range(len(edges) + 1):  # a cycle (a broken tree) stops after visiting every edge
            if frame not in edges:
                break
            parent, rel = edges[frame]
            pose = _compose(rel, pose)
            frame = parent
        return frame, pose

    base_root, base_pose = in_root(base)
    to_base = _inverse(base_pose)
    out: dict[str, Planar] = {}
    for child, (_parent, rel) in edges.items():
        root, pose = in_root(child)
        out[child] = _compose(to_base, pose) if root == base_root else rel
    return out


def _check_topic_types(
    path: Path, available: dict[str, str], config: LocalizerConfig, *, map_from_log: bool
) -> None:
    """Each configured topic the log has must carry the type the localizer reads from it."""
    tc = config.topics
    wanted = [
        (tc.sonar, T.RANGE, "topics.sonar"),
        (tc.laser, T.LASER_SCAN, "topics.laser"),
        (tc.odom, T.ODOMETRY, "topics.odom"),
        (tc.compass, T.FLOAT64, "topics.compass"),
    ]
    if config.sensor.use_tf_static:
        wanted.append((tc.tf_static, T.TF_MESSAGE, "topics.tf_static"))
    if map_from_log:
        wanted.append((tc.map, T.OCCUPANCY_GRID, "topics.map"))
    for topic, msgtype, setting in wanted:
        found = available.get(topic)
        if found is not None and found != msgtype:
            raise LogFormatError(
                f"topic {topic!r} has type {found}, but the localizer reads it as {msgtype}; "
                f"set {setting} in the localizer config to a {msgtype} topic",
                file=path,
                field=setting,
            )


def read_inputs(
    run_path: str | Path, config: LocalizerConfig, *, map_path: str | Path | None = None
) -> LocalizerInputs:
    """Read the sensor topics of a ROS 2 MCAP (any producer) into :class:`LocalizerInputs`.

    Fixed-layout topics (Range, Odometry, Float64) are decoded column-wise; ``/tf_static``, LaserScan and the
    map message by message. A truncated log gives whatever the reader recovers. Sensor mounts are composed
    along ``/tf_static`` chains into the odometry's ``child_frame_id``. Each configured topic the log has
    must carry its type (else one :class:`LogFormatError` naming file, topic and setting); LaserScan beams
    that are NaN or below ``range_min`` are dropped (REP 117).
    """
    import warnings

    from histloc_cli.log.reader import LogReader

    path = Path(run_path)
    if not path.is_file():
        raise LogFormatError("log file not found", file=path)
    tc = config.topics
    # the reader warns (LogRecoveryWarning) each time it meets a truncated file; pass each text on once
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        reader = LogReader(path)
        available = reader.topics()
        _check_topic_types(path, available, config, map_from_log=map_path is None)
        meta_all = reader.metadata()
        metadata = dict(meta_all.get("histloc", {}))
        if tc.odom not in available:
            raise LogFormatError(
                f"the log has no {tc.odom!r} topic (nav_msgs/Odometry), which the localizer needs; "
                "set topics.odom in the localizer config",
                file=path,
                field="topics.odom",
            )
        # /tf_static and /map first: both sit at the start of the log, and the reader keeps that chunk for
        # the column pass below (one decompression of it instead of three)
        edges: dict[str, tuple[str, Planar]] = {}
        if config.sensor.use_tf_static and tc.tf_static in available:
            for m in reader.iter_messages([tc.tf_static]):
                for tf in _get(m.msg, "transforms"):
                    tr = _get(tf, "transform", "translation")
                    q = _get(tf, "transform", "rotation")
                    edges[str(_get(tf, "child_frame_id"))] = (
                        str(_get(tf, "header", "frame_id")),
                        (
                            float(_get(tr, "x")),
                            float(_get(tr, "y")),
                            _yaw_from_quaternion(
                                float(_get(q, "x")),
                                float(_get(q, "y")),
                                float(_get(q, "z")),
                                float(_get(q, "w")),
                            ),
                        ),
                    )
        grid = _load_grid(reader, path, tc.map, set(available), map_path, metadata)
        # the fixed-layout topics in one pass over the file: each chunk is decompressed once, not once per
        # topic (paper_office seed 1, read_inputs median of 15: 73 ms -> 42 ms)
        column_topics = [tc.odom] + [t for t in (tc.sonar, tc.compass) if t in available and t != tc.odom]
        columns = reader.read_columns_many(list(dict.fromkeys(column_topics)))
        odom_cols = columns[tc.odom]
        # sensor poses are wanted in the frame the odometry tracks (its child_frame_id; base_link if unset)
        children = odom_cols["child_frame_id"]
        base_frame = str(children[0]) if children.size and str(children[0]) else T.BASE_FRAME

        mounts: dict[str, tuple[float, float, float]] = {}
        if config.sensor.use_tf_static and tc.tf_static in available:
            mounts = _mounts_in_base(edges, base_frame)
        for i, (mx, my, myaw_deg) in enumerate(config.sensor.sonar_mounts):
            mounts.setdefault(sonar_frame(i), (mx, my, math.radians(myaw_deg)))

        parts_t: list[np.ndarray] = []
        parts_mount: list[np.ndarray] = []
        parts_rng: list[np.ndarray] = []
        parts_half: list[np.ndarray] = []
        parts_max: list[np.ndarray] = []
        parts_laser: list[np.ndarray] = []
        if tc.sonar in available:
            cols = columns[tc.sonar]
            frames = cols["frame_id"]
            # one dictionary lookup per distinct frame, not per reading
            names, which = np.unique(frames, return_inverse=True)
            mount_of = np.array([mounts.get(str(f), (np.nan, np.nan, np.nan)) for f in names]).reshape(-1, 3)
            known = np.array([str(f) in mounts for f in names], dtype=bool)[which.reshape(-1)]
            if frames.size and not known.any():
                raise LogFormatError(
                    f"no sensor pose for the frames of {tc.sonar!r} (e.g. {str(frames[0])!r}); the log has "
                    f"no matching {tc.tf_static!r} transform and sensor.sonar_mounts does not name it",
                    file=path,
                    field="sensor.sonar_mounts",
                )
            fov = cols["field_of_view"].astype(np.float64)[known]
            rmax = cols["max_range"].astype(np.float64)[known]
            parts_t.append(cols["stamp_ns"].astype(np.int64)[known])
            parts_mount.append(mount_of[which.reshape(-1)[known]].astype(np.float64).reshape(-1, 3))
            parts_rng.append(cols["range"].astype(np.float64)[known])
            parts_half.append(
                np.where(fov > 0, 0.5 * fov, 0.5 * math.radians(config.sensor.sonar_beam_width_deg))
            )
            parts_max.append(np.where(rmax > 0, rmax, config.sensor.sonar_range_max_m))
            parts_laser.append(np.zeros(int(known.sum()), dtype=bool))
        if tc.laser in available:
            lx, ly, lyaw_deg = config.sensor.laser_mount
            laser_half = 0.5 * math.radians(config.sensor.laser_beam_width_deg)
            for m in reader.iter_messages([tc.laser]):
                msg = m.msg
                base = mounts.get(str(_get(msg, "header", "frame_id")), (lx, ly, math.radians(lyaw_deg)))
                ranges = np.asarray(_get(msg, "ranges"), dtype=np.float64)
                rmax_l = float(_get(msg, "range_max"))
                # REP 117 / LaserScan: NaN (invalid) and values below range_min (-inf: too close) carry no
                # range; they are dropped. +inf and values >= range_max: no echo within range.
                with np.errstate(invalid="ignore"):
                    keep = ~(np.isnan(ranges) | (ranges < float(_get(msg, "range_min"))))
                beam: np.ndarray = np.flatnonzero(keep)
                ranges = ranges[keep]
                t0 = _stamp_ns(msg)
                parts_t.append(
                    t0 + np.round(beam * float(_get(msg, "time_increment")) * 1e9).astype(np.int64)
                )
                angles = base[2] + float(_get(msg, "angle_min")) + beam * float(_get(msg, "angle_increment"))
                parts_mount.append(
                    np.column_stack([np.full(beam.size, base[0]), np.full(beam.size, base[1]), angles])
                )
                parts_rng.append(np.where(ranges < rmax_l, ranges, np.inf))
                parts_half.append(np.full(beam.size, laser_half))
                parts_max.append(np.full(beam.size, rmax_l))
                parts_laser.append(np.ones(beam.size, dtype=bool))
        comp_t = np.zeros(0, dtype=np.int64)
        comp_h = np.zeros(0)
        if tc.compass in available:
            cc = columns[tc.compass]
            comp_t, comp_h = cc["t_ns"].astype(np.int64), cc["data"].astype(np.float64)
    for w in {str(w.message): w for w in caught}.values():
        warnings.warn(w.message, stacklevel=2)  # the instance keeps its category (LogRecoveryWarning)

    if odom_cols["t_ns"].size < 2:
        raise LogFormatError(
            f"fewer than two odometry messages on {tc.odom!r}", file=path, field="topics.odom"
        )
    if not parts_t or sum(p.size for p in parts_t) == 0:
        have = ", ".join(f"{k} ({v})" for k, v in sorted(available.items())) or "none"
        raise LogFormatError(
            f"no range readings on {tc.sonar!r} (sensor_msgs/Range) or {tc.laser!r} "
            f"(sensor_msgs/LaserScan); set topics.sonar / topics.laser (the log has: {have})",
            file=path,
            field="topics.sonar",
        )
    t_arr = np.concatenate(parts_t)
    order = np.argsort(t_arr, kind="stable")
    o_t = odom_cols["stamp_ns"].astype(np.int64)
    o_order = np.argsort(o_t, kind="stable")
    odom_pose = np.column_stack([odom_cols["x"], odom_cols["y"], odom_cols["yaw"]]).astype(np.float64)
    c_order = np.argsort(comp_t, kind="stable")
    return LocalizerInputs(
        reading_t_ns=t_arr[order],
        reading_mount=np.concatenate(parts_mount)[order],
        reading_range_m=np.concatenate(parts_rng)[order],
        reading_half_angle_rad=np.concatenate(parts_half)[order],
        reading_range_max_m=np.concatenate(parts_max)[order],
        reading_is_laser=np.concatenate(parts_laser)[order],
        odom_t_ns=o_t[o_order],
        odom_pose=odom_pose[o_order],
        compass_t_ns=comp_t[c_order],
        compass_heading_rad=comp_h[c_order],
        grid=grid,
        source_log=path.name,
        source_metadata={str(k): str(v) for k, v in metadata.items()},
    )


def _load_grid(
    reader: Any,
    path: Path,
    map_topic: str,
    available: set[str],
    map_path: str | Path | None,
    metadata: dict[str, str],
) -> GridMap:
    if map_path is not None:
        return load_map(map_path)
    if map_topic in available:
        for m in reader.iter_messages([map_topic]):
            msg = m.msg
            info = _get(msg, "info")
            width = int(_get(info, "width"))
            height = int(_get(info, "height"))
            data = np.asarray(_get(msg, "data"), dtype=np.int8)
            if data.size != width * height:
                raise LogFormatError(
                    f"map on {map_topic!r} has {data.size} cells, expected {width} x {height}",
                    file=path,
                    field=map_topic,
                )
            origin = _get(info, "origin", "position")
            occ = data.reshape(height, width).copy()
            occ[(occ != 100) & (occ != 0) & (occ > 50)] = 100
            occ[(occ != 100) & (occ != 0) & (occ >= 0)] = 0
            occ[occ < 0] = -1
            res = float(_get(info, "resolution"))
            try:
                res = float(metadata["map_resolution_m"])  # exact value; the message carries float32
            except (KeyError, ValueError):
                res = float(np.format_float_positional(np.float32(res), unique=True, trim="-"))
            return GridMap(occ, res, float(_get(origin, "x")), float(_get(origin, "y")), name=path.stem)
    raise MapError(
        f"the log has no {map_topic!r} topic (nav_msgs/OccupancyGrid) and no map was given; "
        "pass --map MAP.yaml",
        file=path,
        field="map",
    )
