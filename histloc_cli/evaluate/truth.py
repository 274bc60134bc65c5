"""The run side of a report, read from any ROS 2 MCAP: ground truth, odometry, compass, map, kidnaps.

``histloc report`` needs only the two logs (README): the run log gives the truth, the estimate logs the
estimates. A histloc simulation log is read exactly as before (:func:`~histloc_cli.log.reader.
load_simulation`, so its metrics do not change by a bit); any other ROS 2 MCAP (an imported CARMEN log,
a bag recorded by another tool, a log written by ``rosbags``) is read topic by topic:

* **ground truth** from ``/ground_truth/pose`` or the topic named by ``--truth-topic``, of type
  ``geometry_msgs/PoseStamped``, ``geometry_msgs/PoseWithCovarianceStamped``, ``nav_msgs/Odometry``
  (its pose) or ``tf2_msgs/TFMessage`` (the ``map`` -> ``base_link`` transforms in it; leading ``/`` of
  frame ids ignored). The header stamp is the sample's time (the log time where stamps are all zero);
  samples are sorted by stamp and a repeated stamp keeps its first sample.
* **odometry** from ``/odom`` (``nav_msgs/Odometry``, in the log's own odometry frame), for the
  ``odometry`` baseline; absent: no baselines, no error.
* **compass** from ``/compass/heading`` (``std_msgs/Float64``, ENU yaw [rad], log time) when present; the
  ``compass`` baseline exists only then.
* **map** from ``/map`` (``nav_msgs/OccupancyGrid``) when present (for the figures); otherwise the
  report draws over the estimate file's map, or a blank grid around the truth.
* **kidnaps**, run name, seed and duration from a ``histloc`` metadata record when there is one, else
  no kidnaps, the file stem, no seed, and the truth's time span.
* **sensor stamps**: the header stamps of every ``sensor_msgs/LaserScan`` and ``sensor_msgs/Range``
  message, so a relations file's stamps can be matched to the scans they were taken at
  (:mod:`histloc_cli.evaluate.relations`).

The result is a :class:`RunLog`: a :class:`~histloc_cli.log.records.SimulationRecord` (sensor fields of a
foreign log left empty) plus what the report needs to say where each input came from.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from histloc_cli.errors import LogFormatError
from histloc_cli.log import topics as T
from histloc_cli.log.records import KidnapMark, SimulationRecord, SonarSetup
from histloc_cli.maps import GridMap

DEFAULT_TRUTH_TOPIC = T.GROUND_TRUTH_POSE
DEFAULT_ODOM_TOPIC = T.ODOM
DEFAULT_COMPASS_TOPIC = T.COMPASS_HEADING
DEFAULT_MAP_TOPIC = T.MAP

#: Message types accepted as ground truth.
TRUTH_TYPES: tuple[str, ...] = (T.POSE_STAMPED, T.POSE_WITH_COVARIANCE_STAMPED, T.ODOMETRY, T.TF_MESSAGE)
#: Message types whose header stamps are sensor stamps (relations are matched against these).
SENSOR_TYPES: tuple[str, ...] = (T.LASER_SCAN, T.RANGE)

#: ``source`` of a :class:`RunLog`.
SOURCE_SIMULATION = "histloc simulation log"
SOURCE_HISTLOC = "histloc log"  # a histloc metadata record of another kind (e.g. an imported log)
SOURCE_FOREIGN = "ROS 2 log"  # no histloc metadata record

#: A blank figure background is at most this many cells (the resolution grows to fit).
_BLANK_GRID_MAX_CELLS = 4_000_000


class MissingTruthError(LogFormatError):
    """The run log has no ground-truth topic the report can use."""


@dataclass(frozen=True)
class RunTopics:
    """Topics the run side is read from (the report's ``--truth-topic`` etc.)."""

    truth: str = DEFAULT_TRUTH_TOPIC
    odom: str = DEFAULT_ODOM_TOPIC
    compass: str = DEFAULT_COMPASS_TOPIC
    map: str = DEFAULT_MAP_TOPIC

    @property
    def is_default(self) -> bool:
        return self == RunTopics()


@dataclass
class RunLog:
    """A run log as the report sees it."""

    record: SimulationRecord  # truth, odometry, compass, map, kidnaps (foreign: sensors empty)
    file_name: str  # as the report shows it (no directories)
    source: str  # SOURCE_SIMULATION, SOURCE_HISTLOC or SOURCE_FOREIGN
    name: str  # run name: the scenario name, else the metadata's name, else the file stem
    seed: int | None  # None when the log does not say
    topics: RunTopics
    has_odometry: bool
    has_compass: bool
    has_map: bool
    histloc_metadata: dict[str, str] = field(default_factory=dict)  # the full record ({} if none)
    sensor_t_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # sorted, unique
    path: Path | None = None  # where it was read from (for the file's SHA-256)

    @property
    def is_simulation(self) -> bool:
        return self.source == SOURCE_SIMULATION

    def file_sha256(self) -> str | None:
        """SHA-256 (hex) of the run file's bytes; None when the run was not read from a file."""
        if self.path is None or not self.path.is_file():
            return None
        h = hashlib.sha256()
        with open(self.path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        return h.hexdigest()

    @classmethod
    def from_simulation(
        cls, record: SimulationRecord, *, file_name: str = "run.mcap", path: Path | None = None
    ) -> RunLog:
        """Wrap a simulation record (what ``histloc simulate`` wrote) as a run log."""
        meta = dict(record.metadata)
        meta.setdefault("kind", T.KIND_SIMULATION)
        meta.setdefault("scenario_name", record.scenario_name)
        meta.setdefault("seed", str(record.seed))
        sensor = np.unique(np.asarray(record.sonar_t_ns, dtype=np.int64))
        return cls(
            record=record,
            file_name=file_name,
            source=SOURCE_SIMULATION,
            name=record.scenario_name,
            seed=int(record.seed),
            topics=RunTopics(),
            has_odometry=np.asarray(record.odom_t_ns).size > 0,
            has_compass=bool(np.any(np.isfinite(np.asarray(record.compass_heading_rad, dtype=np.float64)))),
            has_map=True,
            histloc_metadata=meta,
            sensor_t_ns=sensor,
            path=path,
        )


# ------------------------------------------------------------------------------------------- helpers


def _norm_frame(frame: str) -> str:
    return frame[1:] if frame.startswith("/") else frame


def header_stamp_ns(data: bytes | memoryview) -> int:
    """``header.stamp`` [ns] of a serialized message that starts with a ``std_msgs/Header``.

    CDR: 4-byte encapsulation (byte 1 = 1 little endian, 0 big endian), then ``int32 sec``,
    ``uint32 nanosec``.
    """
    if len(data) < 12:
        raise ValueError("a message is shorter than a header")
    order: Literal["little", "big"] = "little" if data[1] == 1 else "big"
    sec = int.from_bytes(bytes(data[4:8]), order, signed=True)
    nsec = int.from_bytes(bytes(data[8:12]), order, signed=False)
    return sec * 1_000_000_000 + nsec


def _stamps(cols: dict[str, np.ndarray]) -> np.ndarray:
    """Header stamps of a column block, or the log times where the stamps are all zero."""
    stamp = np.asarray(cols.get("stamp_ns", np.zeros(0)), dtype=np.int64)
    if stamp.size and bool(np.any(stamp != 0)):
        return stamp
    return np.asarray(cols["t_ns"], dtype=np.int64)


def sorted_unique(t_ns: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Samples sorted by stamp (stable), a repeated stamp keeping its first sample."""
    t = np.asarray(t_ns, dtype=np.int64)
    order = np.argsort(t, kind="stable")
    t, v = t[order], np.asarray(values)[order]
    keep = np.ones(t.size, dtype=bool)
    keep[1:] = t[1:] != t[:-1]
    return t[keep], v[keep]


def _truth_from_tf(reader: Any, topic: str, path: Path) -> tuple[np.ndarray, np.ndarray]:
    from histloc_cli.log import cdr

    stamps: list[int] = []
    poses: list[tuple[float, float, float, float, float, float]] = []
    for m in reader.iter_messages([topic]):
        for tr in m.msg.transforms:
            if (
                _norm_frame(tr.header.frame_id) != T.MAP_FRAME
                or _norm_frame(tr.child_frame_id) != T.BASE_FRAME
            ):
                continue
            st = tr.header.stamp
            t = int(st.sec) * 1_000_000_000 + int(st.nanosec)
            q = tr.transform.rotation
            stamps.append(t if t != 0 else int(m.log_time_ns))
            poses.append((tr.transform.translation.x, tr.transform.translation.y, q.x, q.y, q.z, q.w))
    if not stamps:
        raise MissingTruthError(
            f"has no {T.MAP_FRAME} -> {T.BASE_FRAME} transform; expected the ground truth as "
            f"{T.MAP_FRAME} -> {T.BASE_FRAME} transforms in this TFMessage topic",
            file=path,
            field=topic,
        )
    arr = np.array(poses, dtype=np.float64)
    yaw = cdr.yaw_from_quaternions(arr[:, 2:6])
    return np.array(stamps, dtype=np.int64), np.column_stack([arr[:, 0], arr[:, 1], yaw])


def _float32_exact(value: float) -> float:
    return float(np.format_float_positional(np.float32(value), unique=True, trim="-"))


def _read_map(reader: Any, topic: str, name: str) -> GridMap | None:
    for m in reader.iter_messages([topic]):
        msg = m.msg
        h, w = int(msg.info.height), int(msg.info.width)
        if h * w == 0 or msg.data.size != h * w:
            return None
        occ = np.ascontiguousarray(np.asarray(msg.data, dtype=np.int8).reshape(h, w))
        origin = msg.info.origin.position
        return GridMap(occ, _float32_exact(msg.info.resolution), float(origin.x), float(origin.y), name=name)
    return None


def blank_grid(pose: np.ndarray, *, margin_m: float = 2.0, resolution_m: float = 0.1) -> GridMap:
    """An all-unknown grid around the positions ``pose`` ``(N, 3)`` (a figure background, no map)."""
    p = np.asarray(pose, dtype=np.float64).reshape(-1, 3)
    lo = (p[:, :2].min(axis=0) if p.size else np.zeros(2)) - margin_m
    hi = (p[:, :2].max(axis=0) if p.size else np.zeros(2)) + margin_m
    res = resolution_m
    while math.ceil((hi[0] - lo[0]) / res) * math.ceil((hi[1] - lo[1]) / res) > _BLANK_GRID_MAX_CELLS:
        res *= 2.0
    w = max(1, math.ceil((hi[0] - lo[0]) / res))
    h = max(1, math.ceil((hi[1] - lo[1]) / res))
    return GridMap(np.full((h, w), -1, dtype=np.int8), res, float(lo[0]), float(lo[1]), name="none")


def _kidnaps(meta: dict[str, str]) -> list[KidnapMark]:
    try:
        items = json.loads(meta.get("kidnaps", "[]"))
        return [
            KidnapMark(int(k["t_ns"]), (float(k["to"][0]), float(k["to"][1]), float(k["to"][2])))
            for k in items
        ]
    except (ValueError, TypeError, KeyError, IndexError):
        return []


def _int_or_none(text: str | None) -> int | None:
    try:
        return None if text is None else int(str(text).strip())
    except ValueError:
        return None


# --------------------------------------------------------------------------------------------- loader


def load_run(path: str | Path, *, topics: RunTopics | None = None) -> RunLog:
    """Read the run side of a report from the ROS 2 MCAP at ``path`` (module docstring).

    Raises :class:`MissingTruthError` (one line naming the file and the topics it has) when the truth
    topic is missing or of a type that carries no pose, and other
    :class:`~histloc_cli.errors.LogFormatError` for unreadable files.
    """
    from histloc_cli.log.reader import LogReader, load_simulation

    p = Path(path)
    tp = topics or RunTopics()
    with LogReader(p) as r:
        meta_all = r.metadata()
        meta = dict(meta_all.get(T.METADATA_NAME, {}))
        have = r.topics()
        if meta.get("kind") == T.KIND_SIMULATION and tp.is_default:
            simulation = True
        else:
            simulation = False
            run = _load_generic(r, p, tp, meta, have)
    if simulation:
        record = load_simulation(p)
        out = RunLog.from_simulation(record, file_name=p.name, path=p)
        out.histloc_metadata = meta
        return out
    return run


def _load_generic(r: Any, path: Path, tp: RunTopics, meta: dict[str, str], have: dict[str, str]) -> RunLog:
    if tp.truth not in have:
        listing = ", ".join(f"{t} ({have[t]})" for t in sorted(have)) or "none"
        raise MissingTruthError(
            f"no ground truth: expected a {' / '.join(TRUTH_TYPES)} topic (name it with --truth-topic); "
            f"the log has: {listing}",
            file=path,
            field=tp.truth,
        )
    truth_type = have[tp.truth]
    if truth_type not in TRUTH_TYPES:
        raise MissingTruthError(
            f"has type {truth_type}, which carries no pose; expected one of {', '.join(TRUTH_TYPES)}",
            file=path,
            field=tp.truth,
        )
    column_topics = [tp.truth] if truth_type != T.TF_MESSAGE else []
    odom_ok = have.get(tp.odom) == T.ODOMETRY
    compass_ok = have.get(tp.compass) == T.FLOAT64
    column_topics += [
        t for t, ok in ((tp.odom, odom_ok), (tp.compass, compass_ok)) if ok and t not in column_topics
    ]
    cols = r.read_columns_many(column_topics) if column_topics else {}
    if truth_type == T.TF_MESSAGE:
        gt_t, gt_pose = _truth_from_tf(r, tp.truth, path)
    else:
        c = cols[tp.truth]
        gt_t = _stamps(c)
        gt_pose = np.column_stack([c["x"], c["y"], c["yaw"]]).astype(np.float64).reshape(-1, 3)
    gt_t, gt_pose = sorted_unique(gt_t, gt_pose)
    if odom_ok:
        od = cols[tp.odom]
        od_t, od_v = sorted_unique(
            _stamps(od),
            np.column_stack([od["x"], od["y"], od["yaw"], od["linear_x"], od["angular_z"]]).astype(
                np.float64
            ),
        )
    else:
        od_t, od_v = np.zeros(0, np.int64), np.zeros((0, 5))
    if compass_ok:
        co = cols[tp.compass]
        co_t, co_h = sorted_unique(np.asarray(co["t_ns"], dtype=np.int64), np.asarray(co["data"], np.float64))
    else:
        co_t, co_h = np.zeros(0, np.int64), np.zeros(0)
    grid = _read_map(r, tp.map, meta.get("map_name", "map")) if have.get(tp.map) == T.OCCUPANCY_GRID else None
    sensor: list[int] = []
    sensor_topics = [t for t, ty in have.items() if ty in SENSOR_TYPES]
    for _topic, _ty, log_t, data in r.iter_raw(sensor_topics) if sensor_topics else ():
        try:
            st = header_stamp_ns(data)
        except ValueError:
            st = 0
        sensor.append(st if st != 0 else int(log_t))
    name = meta.get("scenario_name") or meta.get("name") or path.stem
    seed = _int_or_none(meta.get("seed"))
    try:
        duration_s = float(meta["duration_s"])
    except (KeyError, ValueError):
        duration_s = float(gt_t[-1] - gt_t[0]) / 1e9 if gt_t.size else 0.0
    compass_finite = bool(np.any(np.isfinite(co_h)))
    record = SimulationRecord(
        scenario_name=name,
        scenario_yaml="",
        seed=seed if seed is not None else 0,
        duration_s=duration_s,
        grid=grid if grid is not None else blank_grid(gt_pose),
        sonar=SonarSetup(mounts=np.zeros((0, 3)), beam_width_rad=0.0, range_min_m=0.0, range_max_m=0.0),
        compass_mount=(0.0, 0.0),
        gt_t_ns=gt_t,
        gt_pose=gt_pose,
        odom_t_ns=od_t,
        odom_pose=np.ascontiguousarray(od_v[:, :3]),
        odom_twist=np.ascontiguousarray(od_v[:, 3:5]),
        sonar_t_ns=np.zeros(0, np.int64),
        sonar_id=np.zeros(0, np.int16),
        sonar_range_m=np.zeros(0, np.float32),
        compass_t_ns=co_t,
        compass_heading_rad=co_h,
        kidnaps=_kidnaps(meta),
        metadata={},
    )
    return RunLog(
        record=record,
        file_name=path.name,
        source=SOURCE_HISTLOC if meta else SOURCE_FOREIGN,
        name=name,
        seed=seed,
        topics=tp,
        has_odometry=od_t.size > 0,
        has_compass=compass_finite,
        has_map=grid is not None,
        histloc_metadata=meta,
        sensor_t_ns=np.unique(np.array(sensor, dtype=np.int64)),
        path=path,
    )
