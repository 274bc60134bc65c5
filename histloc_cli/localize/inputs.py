"""What the localizer reads: range readings, odometry, compass, sensor mounts and the map, as arrays.

:func:`read_inputs` gets them from any ROS 2 MCAP through :class:`histloc_cli.log.reader.LogReader`
(``sensor_msgs/Range`` per transducer firing and/or ``sensor_msgs/LaserScan``, ``nav_msgs/Odometry``,
``std_msgs/Float64`` compass, ``tf2_msgs/TFMessage`` on ``/tf_static``, ``nav_msgs/OccupancyGrid``);
:func:`inputs_from_simulation` from a :class:`~histloc_cli.log.records.SimulationRecord` in memory.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from histloc_cli.errors import LogFormatError, MapError
from histloc_cli.localize.config import LocalizerConfig
from histloc_cli.log import topics as T
from histloc_cli.log.records import SimulationRecord, sonar_frame
from histloc_cli.maps import GridMap, check_map_size, check_resolution, load_map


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


@contextmanager
def _relayed_warnings() -> Iterator[None]:
    """Record the warnings raised inside, then re-emit each distinct text once (keeping its category),
    whether the block ends normally or by an exception."""
    import warnings

    seen: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                yield
            finally:
                seen = list({str(w.message): w for w in caught}.values())
    finally:
        for w in seen:
            warnings.warn(w.message, stacklevel=3)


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
    from histloc_cli.log.reader import LogReader

    path = Path(run_path)
    if not path.is_file():
        raise LogFormatError("log file not found", file=path)
    tc = config.topics
    # the reader warns (LogRecoveryWarning) each time it meets a truncated file: passed on once, also when
    # reading then fails (the truncation explains e.g. a topic that only the cut-off part held)
    with _relayed_warnings():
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

    if not parts_t or sum(p.size for p in parts_t) == 0:
        have = ", ".join(f"{k} ({v})" for k, v in sorted(available.items())) or "none"
        raise LogFormatError(
            f"no range readings on {tc.sonar!r} (sensor_msgs/Range) or {tc.laser!r} "
            f"(sensor_msgs/LaserScan); set topics.sonar / topics.laser (the log has: {have})",
            file=path,
            field="topics.sonar",
        )
    odom_pose = np.column_stack([odom_cols["x"], odom_cols["y"], odom_cols["yaw"]]).astype(np.float64)
    odom_quat = np.column_stack([odom_cols[k] for k in ("qx", "qy", "qz", "qw")]).astype(np.float64)
    raw = LocalizerInputs(
        reading_t_ns=np.concatenate(parts_t),
        reading_mount=np.concatenate(parts_mount),
        reading_range_m=np.concatenate(parts_rng),
        reading_half_angle_rad=np.concatenate(parts_half),
        reading_range_max_m=np.concatenate(parts_max),
        reading_is_laser=np.concatenate(parts_laser),
        odom_t_ns=odom_cols["stamp_ns"].astype(np.int64),
        odom_pose=odom_pose,
        compass_t_ns=comp_t,
        compass_heading_rad=comp_h,
        grid=grid,
        source_log=path.name,
        source_metadata={str(k): str(v) for k, v in metadata.items()},
    )
    return clean_inputs(raw, config, file=path, odom_quaternion=odom_quat,
                        topics=(tc.sonar if tc.sonar in available else tc.laser, tc.odom, tc.compass))


#: Largest |x|, |y| of an odometry pose or a sensor mount accepted from a log [m].
MAX_COORDINATE_M = 1e7
#: A quaternion whose norm is below this is no rotation (a zero quaternion, issue 11) [-].
MIN_QUATERNION_NORM = 1e-6
#: Cap on the memory the localization updates of one log may need (estimate of
#: :func:`update_memory_bytes`) [bytes].
UPDATE_MEMORY_CAP_BYTES = 4 * 2**30
#: Estimated bytes per localization update: the pose, covariance and diagnostics arrays, and the encoded
#: /localization/pose and /diagnostics messages (about 1 KiB), plus per live hypothesis its pose and
#: probability in memory and in /localization/hypotheses (about 64 bytes).
BYTES_PER_UPDATE = 1024
BYTES_PER_HYPOTHESIS = 64


def update_memory_bytes(span_ns: int, config: LocalizerConfig) -> tuple[int, float]:
    """(number of updates, estimated memory [bytes]) of localizing ``span_ns`` of log time with
    ``config`` (one update per ``update_period_s``)."""
    n_upd = max(0, int(span_ns // max(1, int(round(config.update_period_s * 1e9)))))
    per = BYTES_PER_UPDATE + BYTES_PER_HYPOTHESIS * config.hypotheses.max_hypotheses
    return n_upd, float(n_upd) * per


def _sorted_by_time(t_ns: np.ndarray) -> tuple[np.ndarray, int]:
    """Stable order by time and the number of messages stamped earlier than the one before them."""
    back = int(np.count_nonzero(t_ns[1:] < t_ns[:-1])) if t_ns.size > 1 else 0
    return np.argsort(t_ns, kind="stable"), back


def clean_inputs(
    raw: LocalizerInputs,
    config: LocalizerConfig,
    *,
    file: str | Path,
    odom_quaternion: np.ndarray | None = None,
    topics: tuple[str, str, str] = ("/sonar/range", "/odom", "/compass/heading"),
) -> LocalizerInputs:
    """Check every number of a log where it enters the localizer (issue 11), sort by stamp, and refuse
    what cannot give an estimate.

    Skipped, with their count in ONE ``warning:`` (a :class:`UserWarning`): range readings whose range is
    NaN, zero or negative (REP 117: +inf is "no echo" and kept, a finite range beyond ``max_range`` reads as
    no echo), whose sensor pose is not finite, or stamped before 0; odometry messages whose position or
    quaternion is not finite, whose quaternion is zero (norm < :data:`MIN_QUATERNION_NORM`), or whose
    position lies beyond :data:`MAX_COORDINATE_M`; compass readings that are not finite. Messages whose
    stamps run backwards are sorted (counted in the same line). A non-finite cone angle or maximum range
    falls back to the sensor config. Refused with one :class:`LogFormatError`: fewer than two usable
    odometry messages, odometry stamps spanning less than one ``update_period_s`` (e.g. all stamps 0), no
    reading with an echo within range inside the odometry's time span, a map without a free cell, and a
    log whose updates would need more than :data:`UPDATE_MEMORY_CAP_BYTES`. So the localizer never sees
    a NaN (which made every later estimate NaN).
    """
    import warnings

    range_topic, odom_topic, compass_topic = topics
    notes: list[str] = []

    # ---- odometry
    o_t = np.asarray(raw.odom_t_ns, dtype=np.int64)
    pose = np.asarray(raw.odom_pose, dtype=np.float64).reshape(-1, 3)
    ok = np.isfinite(pose).all(axis=1) & (np.abs(pose[:, :2]) <= MAX_COORDINATE_M).all(axis=1) & (o_t >= 0)
    if odom_quaternion is not None:
        q = np.asarray(odom_quaternion, dtype=np.float64).reshape(-1, 4)
        with np.errstate(over="ignore", invalid="ignore"):
            norm = np.sqrt(np.sum(q * q, axis=1))
        ok &= np.isfinite(q).all(axis=1) & (norm >= MIN_QUATERNION_NORM)
    if not ok.all():
        notes.append(f"{int(np.count_nonzero(~ok))} of {ok.size} odometry messages on {odom_topic!r} "
                     "(non-finite or too large position, non-finite or zero quaternion, or negative stamp)")
    o_t, pose = o_t[ok], pose[ok]
    if o_t.size < 2:
        raise LogFormatError(
            f"fewer than two usable odometry messages on {odom_topic!r} ({ok.size} in the log)",
            file=file, field="topics.odom",
        )
    order, back = _sorted_by_time(o_t)
    if back:
        notes.append(f"sorted {odom_topic!r}: {back} odometry stamps ran backwards")
    o_t, pose = o_t[order], pose[order]
    span_ns = int(o_t[-1] - o_t[0])
    period_ns = int(round(config.update_period_s * 1e9))
    if span_ns < period_ns:
        raise LogFormatError(
            f"the odometry stamps on {odom_topic!r} span {span_ns * 1e-9:g} s, less than one update_period_s "
            f"({config.update_period_s:g} s): no update to compute (are all stamps equal, e.g. 0?)",
            file=file, field="topics.odom",
        )
    n_upd, need = update_memory_bytes(span_ns, config)
    if need > UPDATE_MEMORY_CAP_BYTES:
        raise LogFormatError(
            f"{n_upd:,} updates (update_period_s {config.update_period_s:g} s over {span_ns * 1e-9:g} s of "
            f"odometry) need an estimated {need / 2**30:.3g} GiB, more than the cap of "
            f"{UPDATE_MEMORY_CAP_BYTES / 2**30:g} GiB; raise update_period_s",
            file=file, field="update_period_s",
        )

    # ---- range readings
    r_t = np.asarray(raw.reading_t_ns, dtype=np.int64)
    rng = np.asarray(raw.reading_range_m, dtype=np.float64)
    mount = np.asarray(raw.reading_mount, dtype=np.float64).reshape(-1, 3)
    with np.errstate(invalid="ignore"):
        keep = ~np.isnan(rng) & (rng > 0) & np.isfinite(mount).all(axis=1) & (r_t >= 0)
        keep &= (np.abs(mount[:, :2]) <= MAX_COORDINATE_M).all(axis=1)
    if not keep.all():
        notes.append(f"{int(np.count_nonzero(~keep))} of {keep.size} range readings on {range_topic!r} "
                     "(NaN, zero or negative range, non-finite sensor pose, or negative stamp)")
    half = np.asarray(raw.reading_half_angle_rad, dtype=np.float64)[keep]
    rmax = np.asarray(raw.reading_range_max_m, dtype=np.float64)[keep]
    is_laser = np.asarray(raw.reading_is_laser, dtype=bool)[keep]
    sonar_half = 0.5 * math.radians(config.sensor.sonar_beam_width_deg)
    laser_half = 0.5 * math.radians(config.sensor.laser_beam_width_deg)
    with np.errstate(invalid="ignore"):
        bad_half = ~(np.isfinite(half) & (half > 0) & (half < 0.5 * math.pi))
        bad_max = ~(np.isfinite(rmax) & (rmax > 0) & (rmax <= 1e3))
    half = np.where(bad_half, np.where(is_laser, laser_half, sonar_half), half)
    rmax = np.where(bad_max, config.sensor.sonar_range_max_m, rmax)
    r_t, rng, mount = r_t[keep], rng[keep], mount[keep]
    order, back = _sorted_by_time(r_t)
    if back:
        notes.append(f"sorted {range_topic!r}: {back} reading stamps ran backwards")
    r_t, rng, mount, half, rmax, is_laser = (a[order] for a in (r_t, rng, mount, half, rmax, is_laser))
    with np.errstate(invalid="ignore"):
        echo = np.isfinite(rng) & (rng < rmax * 0.999) & (r_t >= o_t[0]) & (r_t <= o_t[-1])
    if not echo.any():
        raise LogFormatError(
            f"no usable range reading on {range_topic!r}: none of the {raw.reading_t_ns.size} readings has "
            "a finite range within its maximum range inside the odometry's time span",
            file=file, field="topics.sonar",
        )

    # ---- compass
    c_t = np.asarray(raw.compass_t_ns, dtype=np.int64)
    c_h = np.asarray(raw.compass_heading_rad, dtype=np.float64)
    c_ok = np.isfinite(c_h) & (c_t >= 0)
    if not c_ok.all():
        notes.append(f"{int(np.count_nonzero(~c_ok))} of {c_ok.size} compass readings on {compass_topic!r} "
                     "(non-finite heading or negative stamp)")
    c_t, c_h = c_t[c_ok], c_h[c_ok]
    order, back = _sorted_by_time(c_t)
    if back:
        notes.append(f"sorted {compass_topic!r}: {back} compass stamps ran backwards")
    c_t, c_h = c_t[order], c_h[order]

    if not (raw.grid.occupancy == 0).any():
        raise MapError("the map has no free cell: nothing to localize in", file=file, field="map")
    if notes:
        skipped = [n for n in notes if not n.startswith("sorted ")]
        sorted_ = [n for n in notes if n.startswith("sorted ")]
        text = f"{file}: "
        if skipped:
            text += "skipped " + "; ".join(skipped)
        if sorted_:
            text += ("; " if skipped else "") + "; ".join(sorted_)
        warnings.warn(text, UserWarning, stacklevel=3)
    return LocalizerInputs(
        reading_t_ns=r_t,
        reading_mount=mount,
        reading_range_m=rng,
        reading_half_angle_rad=half,
        reading_range_max_m=rmax,
        reading_is_laser=is_laser,
        odom_t_ns=o_t,
        odom_pose=pose,
        compass_t_ns=c_t,
        compass_heading_rad=c_h,
        grid=raw.grid,
        source_log=raw.source_log,
        source_metadata=raw.source_metadata,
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
            check_map_size(width, height, file=path, field=map_topic)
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
            res = check_resolution(_get(info, "resolution"), file=path, field=f"{map_topic}: info.resolution")
            try:
                res = float(metadata["map_resolution_m"])  # exact value; the message carries float32
            except (KeyError, ValueError):
                res = float(np.format_float_positional(np.float32(res), unique=True, trim="-"))
            res = check_resolution(res, file=path, field="metadata map_resolution_m")
            ox, oy = float(_get(origin, "x")), float(_get(origin, "y"))
            if not (math.isfinite(ox) and math.isfinite(oy) and max(abs(ox), abs(oy)) <= MAX_COORDINATE_M):
                raise MapError(
                    f"map origin must be finite, within +-{MAX_COORDINATE_M:g} m, got ({ox}, {oy})",
                    file=path, field=f"{map_topic}: info.origin",
                )
            return GridMap(occ, res, ox, oy, name=path.stem)
    raise MapError(
        f"the log has no {map_topic!r} topic (nav_msgs/OccupancyGrid) and no map was given; "
        "pass --map MAP.yaml",
        file=path,
        field="map",
    )
