"""Write histloc's records as ROS 2 MCAP logs (DESIGN.md "Log format", ARCHITECTURE.md metadata).

The file is assembled in memory from numpy blocks rather than message by message: each high-rate topic
(ground truth, odometry, tf, sonar, compass, poses) becomes one structured array whose rows are complete
MCAP Message records (record header + CDR payload, :mod:`histloc_cli.log.cdr`); low-rate topics (maps,
grids, hypotheses, diagnostics) are encoded one by one. All messages are then put in the order
``(log_time, fixed topic order, sequence)`` with one ``lexsort``, copied into one buffer by a numba
kernel, cut into zstd chunks with message indexes, and closed with the summary section (schemas,
channels, statistics, chunk/attachment/metadata indexes, summary offsets) and the footer.

Layout of the data section: magic, Header, Schemas, Channels, Metadata, Attachment, then the chunks,
each followed by its MessageIndex records, then DataEnd (with the data section CRC). Nothing depends on
the wall clock and the zstd level is fixed, so the same record gives the same bytes (with the same
zstandard library). Files are written atomically: a temporary file in the target folder, then rename.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zlib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zstandard
from mcap.opcode import Opcode

from histloc_cli import __version__
from histloc_cli.errors import InputError
from histloc_cli.log import cdr
from histloc_cli.log import container as mc
from histloc_cli.log import topics as T
from histloc_cli.log.records import EPOCH_NS, LocalizationRecord, SimulationRecord, sonar_frame
from histloc_cli.maps import GridMap

#: Uncompressed bytes per chunk. Chosen with ``bench/bench_log.py`` on a 300 s record (55.5k messages,
#: 15.6 MB of records; level 1, 2 threads; medians of two runs on a shared 2-core machine): layout + zstd
#: take 34.7 / 24.0 ms with 1 MiB chunks, 22.4 / 24.1 ms with 4 MiB, 31.1 / 30.2 ms with 16 MiB (a single
#: chunk: no parallel compression); sizes differ by < 0.5 %. 4 MiB is as fast as any and bounds a
#: streaming reader's memory to a few MB.
DEFAULT_CHUNK_SIZE = 4 * 1024 * 1024
#: zstd level. Same bench: level 3 takes 29.9 / 26.6 ms against 22.4 / 24.1 ms for level 1 and gives the
#: same size (2.890 vs 2.888 MB: the payload is float noise and zeros).
DEFAULT_ZSTD_LEVEL = 1
#: Threads compressing chunks (zstd and CRC-32 release the GIL; each chunk is an independent zstd
#: frame, so the bytes do not depend on it). Same bench: 30.0 / 28.9 ms with 1 thread, 22.4 / 24.1 ms
#: with 2.
DEFAULT_THREADS = 2
PROFILE = "ros2"
LIBRARY = f"histloc {__version__}"

_MSG_PREFIX = mc.MESSAGE_RECORD_PREFIX


# ============================================================================================ builder


@dataclass
class _Block:
    """All messages of one channel: records ``flat[start[i] : start[i] + length[i]]``."""

    channel_id: int
    log_time: np.ndarray  # int64 (N,)
    sequence: np.ndarray  # int64 (N,)
    flat: np.ndarray  # uint8
    start: np.ndarray  # int64 (N,)
    length: np.ndarray  # int64 (N,)


class McapBuilder:
    """Collects channels and messages, then lays out a complete ROS 2 MCAP file (see module docstring).

    Channels are ranked in the order they are added: that rank breaks ties between messages of equal
    log time.
    """

    def __init__(self) -> None:
        self._schemas: dict[str, int] = {}
        self._channels: list[tuple[int, int, str, str, bool]] = []  # id, schema id, topic, type, latched
        self._blocks: list[_Block] = []
        self._metadata: list[tuple[str, dict[str, str]]] = []
        self._attachments: list[tuple[str, str, bytes]] = []

    def add_channel(self, topic: str, msgtype: str) -> int:
        if any(c[2] == topic for c in self._channels):
            raise ValueError(f"channel {topic} added twice")
        if msgtype not in self._schemas:
            self._schemas[msgtype] = len(self._schemas) + 1
        cid = len(self._channels) + 1
        self._channels.append((cid, self._schemas[msgtype], topic, msgtype, topic in T.LATCHED_TOPICS))
        return cid

    def add_rows(
        self, channel_id: int, log_time_ns: np.ndarray, rows: np.ndarray, sequence: np.ndarray | None = None
    ) -> None:
        """Messages whose rows were built with ``prefix=MESSAGE_RECORD_PREFIX`` (fills that prefix);
        ``publish_time = log_time``."""
        n = rows.shape[0]
        t = np.asarray(log_time_ns, dtype=np.int64)
        if t.shape != (n,):
            raise ValueError(f"expected {n} log times, got shape {t.shape}")
        seq = np.arange(n, dtype=np.int64) if sequence is None else np.asarray(sequence, dtype=np.int64)
        rows["_op"] = Opcode.MESSAGE
        rows["_length"] = rows.dtype.itemsize - mc.RECORD_PREFIX
        rows["_channel_id"] = channel_id
        rows["_sequence"] = seq
        rows["_log_time"] = t
        rows["_publish_time"] = t
        size = rows.dtype.itemsize
        flat = cdr.row_bytes(rows).reshape(-1)
        flat.flags.writeable = False  # all blocks read-only: one specialization of the copy kernel
        self._blocks.append(
            _Block(
                channel_id,
                t,
                seq,
                flat,
                np.arange(n, dtype=np.int64) * size,
                np.full(n, size, dtype=np.int64),
            )
        )

    def add_messages(
        self, channel_id: int, log_time_ns: Sequence[int] | np.ndarray, payloads: Sequence[bytes]
    ) -> None:
        """Messages serialized one by one (``payloads[i]`` is the CDR of message i)."""
        t = np.asarray(log_time_ns, dtype=np.int64).reshape(-1)
        if t.size != len(payloads):
            raise ValueError(f"{t.size} log times for {len(payloads)} payloads")
        recs = [
            mc.message_record(channel_id, i, int(ti), int(ti), p)
            for i, (ti, p) in enumerate(zip(t.tolist(), payloads, strict=True))
        ]
        length = np.array([len(r) for r in recs], dtype=np.int64)
        start = np.zeros(len(recs), dtype=np.int64)
        if len(recs) > 1:
            np.cumsum(length[:-1], out=start[1:])
        flat = np.frombuffer(b"".join(recs), dtype=np.uint8)
        self._blocks.append(_Block(channel_id, t, np.arange(t.size, dtype=np.int64), flat, start, length))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._metadata.append((name, dict(data)))

    def add_attachment(self, name: str, media_type: str, data: bytes) -> None:
        self._attachments.append((name, media_type, data))

    # ------------------------------------------------------------------------------------------ layout

    def build(
        self,
        *,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        zstd_level: int = DEFAULT_ZSTD_LEVEL,
        threads: int = DEFAULT_THREADS,
        attachment_time_ns: int = EPOCH_NS,
    ) -> list[bytes | memoryview]:
        """The file as a list of byte parts (write them in order). ``threads`` compress chunks in
        parallel; the bytes do not depend on it (each chunk is its own zstd frame)."""
        if chunk_size <= 0:
            raise ValueError(f"chunk_size must be > 0, got {chunk_size}")
        parts: list[bytes | memoryview] = []
        pos = 0
        crc = 0

        def put(b: bytes | memoryview) -> int:
            nonlocal pos, crc
            at = pos
            parts.append(b)
            pos += len(b)
            crc = zlib.crc32(b, crc)
            return at

        put(mc.MAGIC)
        put(mc.header_record(profile=PROFILE, library=LIBRARY))
        schema_recs = [
            mc.schema_record(sid, name, "ros2msg", cdr.message_definition(name).encode())
            for name, sid in self._schemas.items()
        ]
        channel_recs = [
            mc.channel_record(cid, sid, topic, "cdr", {T.QOS_METADATA_KEY: T.qos_profile_yaml(latched=lat)})
            for cid, sid, topic, _, lat in self._channels
        ]
        for r in schema_recs + channel_recs:
            put(r)
        metadata_index = []
        for name, entries in self._metadata:
            rec = mc.metadata_record(name, entries)
            metadata_index.append(mc.metadata_index_record(offset=put(rec), length=len(rec), name=name))
        attachment_index = []
        for name, media_type, data in self._attachments:
            rec = mc.attachment_record(
                log_time=attachment_time_ns,
                create_time=attachment_time_ns,
                name=name,
                media_type=media_type,
                data=data,
            )
            attachment_index.append(
                mc.attachment_index_record(
                    offset=put(rec),
                    length=len(rec),
                    log_time=attachment_time_ns,
                    create_time=attachment_time_ns,
                    data_size=len(data),
                    name=name,
                    media_type=media_type,
                )
            )

        chunk_index, stats = self._write_chunks(
            put, chunk_size=chunk_size, zstd_level=zstd_level, threads=threads
        )
        put(mc.data_end_record(crc))

        summary_start = pos
        groups: list[tuple[int, list[bytes]]] = [
            (Opcode.SCHEMA, schema_recs),
            (Opcode.CHANNEL, channel_recs),
            (
                Opcode.STATISTICS,
                [
                    mc.statistics_record(
                        schema_count=len(schema_recs),
                        channel_count=len(channel_recs),
                        attachment_count=len(self._attachments),
                        metadata_count=len(self._metadata),
                        chunk_count=len(chunk_index),
                        **stats,
                    )
                ],
            ),
            (Opcode.CHUNK_INDEX, chunk_index),
            (Opcode.ATTACHMENT_INDEX, attachment_index),
            (Opcode.METADATA_INDEX, metadata_index),
        ]
        summary: list[bytes] = []
        offsets: list[bytes] = []
        at = summary_start
        for op, recs in groups:
            if not recs:
                continue
            size = sum(len(r) for r in recs)
            offsets.append(mc.summary_offset_record(op, at, size))
            summary.extend(recs)
            at += size
        summary_offset_start = at
        body = b"".join(summary + offsets) + mc.footer_prefix(summary_start, summary_offset_start)
        parts.append(body)
        parts.append(zlib.crc32(body).to_bytes(4, "little"))
        parts.append(mc.MAGIC)
        return parts

    def _write_chunks(
        self, put_: Callable[[bytes | memoryview], int], *, chunk_size: int, zstd_level: int, threads: int
    ) -> tuple[list[bytes], dict[str, Any]]:
        blocks = self._blocks
        sizes = [blk.log_time.size for blk in blocks]
        t = np.concatenate([blk.log_time for blk in blocks] or [np.zeros(0, np.int64)])
        # channel ids follow the topic order, so they double as the tie-breaking rank
        rank = np.repeat(np.array([blk.channel_id for blk in blocks], dtype=np.int64), sizes)
        seq = np.concatenate([blk.sequence for blk in blocks] or [np.zeros(0, np.int64)])
        length = np.concatenate([blk.length for blk in blocks] or [np.zeros(0, np.int64)])
        order = np.lexsort((seq, rank, t))
        t, channel, length = t[order], rank[order], length[order]
        d_start = np.zeros(t.size, dtype=np.int64)
        if t.size > 1:
            np.cumsum(length[:-1], out=d_start[1:])
        dst_of = np.empty(t.size, dtype=np.int64)  # destination of each message, in block order
        dst_of[order] = d_start
        stream = np.empty(int(length.sum()), dtype=np.uint8)
        base = 0
        for blk, n in zip(blocks, sizes, strict=True):
            mc.copy_segments(blk.flat, blk.start, blk.length, stream, dst_of[base : base + n])
            base += n

        chunk_of = d_start // chunk_size
        bounds = np.flatnonzero(np.diff(chunk_of)) + 1
        starts = np.concatenate([[0], bounds]).astype(np.int64) if t.size else np.zeros(0, dtype=np.int64)
        ends = np.concatenate([bounds, [t.size]]).astype(np.int64) if t.size else np.zeros(0, dtype=np.int64)
        view = stream.data  # memoryview of the whole message stream
        spans = [
            (int(d_start[a]), int(d_start[b - 1] + length[b - 1]))
            for a, b in zip(starts.tolist(), ends.tolist(), strict=True)
        ]
        packed = _compress_chunks([view[lo:hi] for lo, hi in spans], zstd_level=zstd_level, threads=threads)
        chunk_index: list[bytes] = []
        for (a, b), (lo, hi), (compressed, raw_crc) in zip(
            zip(starts.tolist(), ends.tolist(), strict=True), spans, packed, strict=True
        ):
            t_lo, t_hi = int(t[a:b].min()), int(t[a:b].max())
            head, payload = mc.chunk_record(
                start_time=t_lo,
                end_time=t_hi,
                uncompressed_size=hi - lo,
                uncompressed_crc=raw_crc,
                compression="zstd",
                compressed=compressed,
            )
            chunk_start = put_(head)
            put_(payload)
            index_start = chunk_start + len(head) + len(payload)
            index_offsets: dict[int, int] = {}
            index_end = index_start
            ch = channel[a:b]
            for cid in np.unique(ch).tolist():
                sel = np.flatnonzero(ch == cid)
                rec = mc.message_index_record(cid, t[a:b][sel], d_start[a:b][sel] - lo)
                index_offsets[cid] = put_(rec)
                index_end += len(rec)
            chunk_index.append(
                mc.chunk_index_record(
                    start_time=t_lo,
                    end_time=t_hi,
                    chunk_start=chunk_start,
                    chunk_length=index_start - chunk_start,
                    message_index_offsets=index_offsets,
                    message_index_length=index_end - index_start,
                    compression="zstd",
                    compressed_size=len(payload),
                    uncompressed_size=hi - lo,
                )
            )
        counts = {cid: 0 for cid, *_ in self._channels}
        for cid, n in zip(*np.unique(channel, return_counts=True), strict=True):
            counts[int(cid)] = int(n)
        stats = {
            "message_count": int(t.size),
            "start_time": int(t.min()) if t.size else 0,
            "end_time": int(t.max()) if t.size else 0,
            "channel_message_counts": counts,
        }
        return chunk_index, stats


def _compress_chunks(raws: list[memoryview], *, zstd_level: int, threads: int) -> list[tuple[bytes, int]]:
    """(zstd frame, CRC-32 of the uncompressed bytes) of each chunk; both release the GIL, so chunks
    are handled by ``threads`` threads when there are several."""

    def one(raw: memoryview) -> tuple[bytes, int]:
        c = zstandard.ZstdCompressor(level=zstd_level, write_checksum=False, write_content_size=True)
        return c.compress(raw), zlib.crc32(raw)

    if threads <= 1 or len(raws) <= 1:
        return [one(r) for r in raws]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=min(threads, len(raws))) as pool:
        return list(pool.map(one, raws))


def write_parts_atomically(path: str | Path, parts: Iterable[bytes | memoryview]) -> None:
    """Write ``parts`` to ``path`` through a temporary file in the same folder and a rename, so an
    interrupted run leaves either no file or the complete one."""
    p = Path(path)
    folder = p.parent if str(p.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"cannot write the log: folder {folder} does not exist", file=p)
    from histloc_cli.errors import OutputError  # pid in the name, OSError as one line: issue 11
    from histloc_cli.tempnames import temp_prefix

    try:
        fd, tmp = tempfile.mkstemp(prefix=temp_prefix(p.name), suffix=".tmp", dir=folder)
    except OSError as exc:
        raise OutputError(f"could not write: {exc.strerror}", file=p) from None
    try:
        with os.fdopen(fd, "wb") as fh:
            for part in parts:
                fh.write(part)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the log the usual permissions
        os.replace(tmp, p)
    except BaseException as exc:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise OutputError(f"could not write: {exc.strerror}", file=p) from None
        raise


# ============================================================================================ helpers


def _f(x: float) -> str:
    """Shortest text that parses back to the same float64."""
    return repr(float(x))


def _check(name: str, a: np.ndarray, dtype: str, shape: tuple[int | None, ...]) -> np.ndarray:
    arr = np.asarray(a)
    if arr.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, arr.shape, strict=True)):
        raise ValueError(f"record field {name}: expected shape {shape}, got {arr.shape}")
    if np.dtype(dtype).kind in "iu" and arr.dtype.kind not in "iu" and arr.size:
        raise ValueError(f"record field {name}: expected integers, got {arr.dtype}")
    return arr.astype(dtype, copy=False)


def _start_time(arrays: Iterable[np.ndarray]) -> int:
    """t0 of latched messages: EPOCH_NS (simulated t = 0) unless some message is stamped earlier."""
    t0 = EPOCH_NS
    for a in arrays:
        if a.size:
            t0 = min(t0, int(a.min()))
    return t0


def _grid_message(
    grid: np.ndarray,
    *,
    stamp_ns: int,
    load_time_ns: int,
    resolution_m: float,
    origin_x_m: float,
    origin_y_m: float,
    frame_id: str = T.MAP_FRAME,
) -> bytes:
    occ = np.asarray(grid)
    if occ.ndim != 2:
        raise ValueError(f"an occupancy grid must be 2-D, got shape {occ.shape}")
    h, w = occ.shape
    msg = cdr.OccupancyGrid(
        cdr.Header(cdr.stamp_from_ns(stamp_ns), frame_id),
        cdr.MapMetaData(
            cdr.stamp_from_ns(load_time_ns),
            resolution_m,
            w,
            h,
            cdr.Pose(cdr.Point(origin_x_m, origin_y_m, 0.0), cdr.Quaternion(0.0, 0.0, 0.0, 1.0)),
        ),
        np.ascontiguousarray(occ, dtype=np.int8).reshape(-1),
    )
    return cdr.encode(T.OCCUPANCY_GRID, msg)


def _map_message(grid: GridMap, t0: int) -> bytes:
    return _grid_message(
        grid.occupancy,
        stamp_ns=t0,
        load_time_ns=t0,
        resolution_m=grid.resolution_m,
        origin_x_m=grid.origin_x_m,
        origin_y_m=grid.origin_y_m,
    )


def _map_metadata(grid: GridMap) -> dict[str, str]:
    return {"map_name": grid.name, "map_resolution_m": _f(grid.resolution_m)}


def _merge_metadata(base: dict[str, str], extra: dict[str, str]) -> dict[str, str]:
    clash = sorted(set(base) & set(extra))
    if clash:
        raise ValueError(f"record.metadata may not override the standard keys {', '.join(clash)}")
    return {**base, **{str(k): str(v) for k, v in extra.items()}}


# ========================================================================================= simulation

#: Keys ``write_simulation`` puts in the ``histloc`` metadata record (everything else is record.metadata).
SIMULATION_METADATA_KEYS = frozenset(
    {
        "kind",
        "histloc_version",
        "scenario_name",
        "scenario_sha256",
        "seed",
        "duration_s",
        "kidnaps",
        "map_name",
        "map_resolution_m",
        "sonar_mounts",
        "sonar_beam_width_rad",
        "sonar_range_min_m",
        "sonar_range_max_m",
        "compass_mount",
    }
)


def simulation_metadata(record: SimulationRecord) -> dict[str, str]:
    """The ``histloc`` metadata record of a simulation log (ARCHITECTURE.md "Metadata"), plus the exact
    float64 values of what the messages carry as float32 (map resolution, sonar cone) or as quaternions
    (mount yaw), so :func:`~histloc_cli.log.reader.load_simulation` round-trips them."""
    s = record.sonar
    mounts = np.asarray(s.mounts, dtype=np.float64).reshape(-1, 3)
    meta = {
        "kind": T.KIND_SIMULATION,
        "histloc_version": __version__,
        "scenario_name": record.scenario_name,
        "scenario_sha256": hashlib.sha256(record.scenario_yaml.encode("utf-8")).hexdigest(),
        "seed": str(int(record.seed)),
        "duration_s": _f(record.duration_s),
        "kidnaps": json.dumps(
            [{"t_ns": int(k.t_ns), "to": [float(v) for v in k.to_pose]} for k in record.kidnaps],
            separators=(",", ":"),
        ),
        **_map_metadata(record.grid),
        "sonar_mounts": json.dumps(mounts.tolist(), separators=(",", ":")),
        "sonar_beam_width_rad": _f(s.beam_width_rad),
        "sonar_range_min_m": _f(s.range_min_m),
        "sonar_range_max_m": _f(s.range_max_m),
        # null: the robot has no compass (no /compass/heading, no compass_link)
        "compass_mount": json.dumps(
            None if record.compass_mount is None else [float(v) for v in record.compass_mount],
            separators=(",", ":"),
        ),
    }
    return _merge_metadata(meta, record.metadata)


def _tf_static_message(record: SimulationRecord, t0: int) -> bytes:
    stamp = cdr.Header(cdr.stamp_from_ns(t0), T.BASE_FRAME)
    transforms = []
    for i, (x, y, yaw) in enumerate(
        np.asarray(record.sonar.mounts, dtype=np.float64).reshape(-1, 3).tolist()
    ):
        transforms.append(
            cdr.TransformStamped(
                stamp, sonar_frame(i), cdr.Transform(cdr.Vector3(x, y, 0.0), cdr.quaternion_from_yaw(yaw))
            )
        )
    if record.compass_mount is not None:
        cx, cy = (float(v) for v in record.compass_mount)
        transforms.append(
            cdr.TransformStamped(
                stamp,
                T.COMPASS_FRAME,
                cdr.Transform(cdr.Vector3(cx, cy, 0.0), cdr.Quaternion(0.0, 0.0, 0.0, 1.0)),
            )
        )
    return cdr.encode(T.TF_MESSAGE, cdr.TFMessage(tuple(transforms)))


def build_simulation(record: SimulationRecord) -> McapBuilder:
    """The builder holding every channel, message, metadata record and attachment of ``record``."""
    gt_t = _check("gt_t_ns", record.gt_t_ns, "int64", (None,))
    gt_pose = _check("gt_pose", record.gt_pose, "float64", (gt_t.size, 3))
    od_t = _check("odom_t_ns", record.odom_t_ns, "int64", (None,))
    od_pose = _check("odom_pose", record.odom_pose, "float64", (od_t.size, 3))
    od_twist = _check("odom_twist", record.odom_twist, "float64", (od_t.size, 2))
    so_t = _check("sonar_t_ns", record.sonar_t_ns, "int64", (None,))
    so_id = _check("sonar_id", record.sonar_id, "int64", (so_t.size,))
    so_r = _check("sonar_range_m", record.sonar_range_m, "float32", (so_t.size,))
    co_t = _check("compass_t_ns", record.compass_t_ns, "int64", (None,))
    co_h = _check("compass_heading_rad", record.compass_heading_rad, "float64", (co_t.size,))
    n_sonars = int(np.asarray(record.sonar.mounts).reshape(-1, 3).shape[0])
    if so_id.size and (so_id.min() < 0 or so_id.max() >= n_sonars):
        raise ValueError(f"record field sonar_id: values must lie in [0, {n_sonars}) (one per mount)")

    t0 = _start_time([gt_t, od_t, so_t, co_t])
    b = McapBuilder()
    ch = {
        topic: b.add_channel(topic, msgtype)
        for topic, msgtype in T.SIMULATION_TOPICS.items()
        if record.compass_mount is not None or topic != T.COMPASS_HEADING  # no compass: no topic
    }
    b.add_messages(ch[T.TF_STATIC], [t0], [_tf_static_message(record, t0)])
    b.add_messages(ch[T.MAP], [t0], [_map_message(record.grid, t0)])
    b.add_rows(
        ch[T.GROUND_TRUTH_POSE],
        gt_t,
        cdr.pose_stamped_rows(gt_t, gt_pose, frame_id=T.MAP_FRAME, prefix=_MSG_PREFIX),
    )
    b.add_rows(
        ch[T.ODOM],
        od_t,
        cdr.odometry_rows(
            od_t, od_pose, od_twist, frame_id=T.ODOM_FRAME, child_frame_id=T.BASE_FRAME, prefix=_MSG_PREFIX
        ),
    )
    b.add_rows(
        ch[T.TF],
        od_t,
        cdr.tf_single_rows(
            od_t, od_pose, frame_id=T.ODOM_FRAME, child_frame_id=T.BASE_FRAME, prefix=_MSG_PREFIX
        ),
    )
    s = record.sonar
    for i in np.unique(so_id).tolist():  # one fixed layout per transducer (its frame name)
        sel = np.flatnonzero(so_id == i)
        rows = cdr.range_rows(
            so_t[sel],
            so_r[sel],
            frame_id=sonar_frame(i),
            field_of_view_rad=s.beam_width_rad,
            min_range_m=s.range_min_m,
            max_range_m=s.range_max_m,
            prefix=_MSG_PREFIX,
        )
        b.add_rows(ch[T.SONAR_RANGE], so_t[sel], rows, sequence=sel)
    if T.COMPASS_HEADING in ch:
        b.add_rows(ch[T.COMPASS_HEADING], co_t, cdr.float64_rows(co_h, prefix=_MSG_PREFIX))
    elif co_t.size:
        raise ValueError("record field compass_t_ns: a record without compass (compass_mount None) has none")
    b.add_metadata(T.METADATA_NAME, simulation_metadata(record))
    b.add_attachment(T.SCENARIO_ATTACHMENT, T.YAML_MEDIA_TYPE, record.scenario_yaml.encode("utf-8"))
    return b


def write_simulation(
    record: SimulationRecord,
    path: str | Path,
    *,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    zstd_level: int = DEFAULT_ZSTD_LEVEL,
    threads: int = DEFAULT_THREADS,
) -> None:
    """Write ``record`` as the simulation log ``path`` (topics in :data:`topics.SIMULATION_TOPICS`),
    atomically and byte-deterministically."""
    parts = build_simulation(record).build(chunk_size=chunk_size, zstd_level=zstd_level, threads=threads)
    write_parts_atomically(path, parts)


# ======================================================================================= localization

LOCALIZATION_METADATA_KEYS = frozenset(
    {
        "kind",
        "histloc_version",
        "scenario_name",
        "scenario_sha256",
        "seed",
        "duration_s",
        "kidnaps",
        "source_log",
        "source_scenario_sha256",
        "source_seed",
        "source_metadata",
        "localizer_sha256",
        "map_name",
        "map_resolution_m",
        "belief_resolution_m",
        "belief_origin",
        "local_grid_resolution_m",
    }
)


def localization_metadata(record: LocalizationRecord) -> dict[str, str]:
    """The ``histloc`` metadata record of a localization log: the source run's scenario keys copied
    (so a localization log alone says what it evaluated), ``source_*`` keys, and exact float64 values of
    the grid geometry that messages carry as float32."""
    src = {str(k): str(v) for k, v in record.source_metadata.items()}
    meta = {
        "kind": T.KIND_LOCALIZATION,
        "histloc_version": __version__,
        **{
            k: src[k]
            for k in ("scenario_name", "scenario_sha256", "seed", "duration_s", "kidnaps")
            if k in src
        },
        "source_log": record.source_log,
        "source_scenario_sha256": src.get("scenario_sha256", ""),
        "source_seed": src.get("seed", ""),
        "source_metadata": json.dumps(src, sort_keys=True, separators=(",", ":")),
        "localizer_sha256": hashlib.sha256(record.config_yaml.encode("utf-8")).hexdigest(),
        **_map_metadata(record.grid),
        "belief_resolution_m": _f(record.belief_resolution_m),
        "belief_origin": json.dumps([float(v) for v in record.belief_origin], separators=(",", ":")),
        "local_grid_resolution_m": _f(record.local_grid_resolution_m),
    }
    return _merge_metadata(meta, record.metadata)


def _diagnostic_message(
    t_ns: int, level: int, mode: str, n_hyp: int, p_max: float, cpu_ms: float, reason: str | None
) -> bytes:
    values: tuple[cdr.KeyValue, ...] = (
        cdr.KeyValue(T.DIAG_KEY_HYPOTHESES, str(n_hyp)),
        cdr.KeyValue(T.DIAG_KEY_MAX_PROBABILITY, _f(p_max)),
        cdr.KeyValue(T.DIAG_KEY_CPU_MS, _f(cpu_ms)),
    )
    if reason is not None:
        values = (*values, cdr.KeyValue(T.DIAG_KEY_WARN_REASON, reason))
    status = cdr.DiagnosticStatus(level, T.DIAGNOSTIC_NAME, mode, "histloc", values)
    return cdr.encode(
        T.DIAGNOSTIC_ARRAY, cdr.DiagnosticArray(cdr.Header(cdr.stamp_from_ns(t_ns), ""), (status,))
    )


def _probabilities_message(p: np.ndarray) -> bytes:
    dim = cdr.MultiArrayDimension(T.HYPOTHESIS_DIM_LABEL, int(p.size), int(p.size))
    return cdr.encode(T.FLOAT64_MULTI_ARRAY, cdr.Float64MultiArray(cdr.MultiArrayLayout((dim,), 0), p))


def _local_grid_origins(record: LocalizationRecord, lg_t: np.ndarray) -> np.ndarray:
    """float64 (G, 2) lower-left corners of the local grids: ``record.local_grid_origin_m`` when given,
    else centred on the latest pose estimate at or before each snapshot (the first one before that)."""
    given = np.asarray(record.local_grid_origin_m, dtype=np.float64).reshape(-1, 2)
    if given.shape[0] == lg_t.size:
        return given
    if given.shape[0]:
        raise ValueError(f"record field local_grid_origin_m: expected {lg_t.size} rows, got {given.shape[0]}")
    out = np.zeros((lg_t.size, 2))
    pose_t = np.asarray(record.pose_t_ns, dtype=np.int64)
    if pose_t.size == 0:
        return out
    k = np.clip(np.searchsorted(pose_t, lg_t, side="right") - 1, 0, pose_t.size - 1)
    for g, grid in enumerate(record.local_grids):
        h, w = np.asarray(grid).shape
        out[g, 0] = record.pose[k[g], 0] - 0.5 * w * record.local_grid_resolution_m
        out[g, 1] = record.pose[k[g], 1] - 0.5 * h * record.local_grid_resolution_m
    return out


def build_localization(record: LocalizationRecord) -> McapBuilder:
    """The builder holding every channel, message, metadata record and attachment of ``record``."""
    u_t = _check("pose_t_ns", record.pose_t_ns, "int64", (None,))
    n_u = u_t.size
    pose = _check("pose", record.pose, "float64", (n_u, 3))
    cov = _check("pose_cov", record.pose_cov, "float64", (n_u, 3, 3))
    offsets = _check("hyp_offsets", record.hyp_offsets, "int64", (n_u + 1,))
    hyp_pose = _check("hyp_pose", record.hyp_pose, "float64", (None, 3))
    hyp_prob = _check("hyp_prob", record.hyp_prob, "float64", (hyp_pose.shape[0],))
    if offsets[0] != 0 or offsets[-1] != hyp_pose.shape[0] or np.any(np.diff(offsets) < 0):
        raise ValueError("record field hyp_offsets: must rise from 0 to len(hyp_pose)")
    n_hyp = _check("diag_n_hypotheses", record.diag_n_hypotheses, "int64", (n_u,))
    p_max = _check("diag_max_probability", record.diag_max_probability, "float64", (n_u,))
    cpu = _check("diag_cpu_ms", record.diag_cpu_ms, "float64", (n_u,))
    level = _check("diag_level", record.diag_level, "int64", (n_u,))
    if len(record.diag_mode) != n_u:
        raise ValueError(f"record field diag_mode: expected {n_u} entries, got {len(record.diag_mode)}")
    if record.diag_reason and len(record.diag_reason) != n_u:
        raise ValueError(f"record field diag_reason: expected {n_u} entries, got {len(record.diag_reason)}")
    reasons: list[str | None] = list(record.diag_reason) if record.diag_reason else [None] * n_u
    b_t = _check("belief_t_ns", record.belief_t_ns, "int64", (None,))
    if len(record.belief) != b_t.size:
        raise ValueError(f"record field belief: expected {b_t.size} grids, got {len(record.belief)}")
    o_t = _check("baseline_odom_t_ns", record.baseline_odom_t_ns, "int64", (None,))
    o_pose = _check("baseline_odom_pose", record.baseline_odom_pose, "float64", (o_t.size, 3))
    c_pose = _check("baseline_compass_pose", record.baseline_compass_pose, "float64", (o_t.size, 3))
    lg_t = _check("local_grid_t_ns", record.local_grid_t_ns, "int64", (None,))
    if len(record.local_grids) != lg_t.size:
        raise ValueError(
            f"record field local_grids: expected {lg_t.size} grids, got {len(record.local_grids)}"
        )
    p_t = _check("polar_t_ns", record.polar_t_ns, "int64", (None,))
    polar = _check("polar_histograms", record.polar_histograms, "float32", (p_t.size, T.POLAR_SECTORS))

    t0 = _start_time([u_t, b_t, o_t, lg_t, p_t])
    b = McapBuilder()
    ch = {topic: b.add_channel(topic, msgtype) for topic, msgtype in T.LOCALIZATION_TOPICS.items()}
    b.add_messages(ch[T.MAP], [t0], [_map_message(record.grid, t0)])
    b.add_rows(
        ch[T.LOCALIZATION_POSE],
        u_t,
        cdr.pose_with_covariance_stamped_rows(
            u_t,
            pose,
            cov,
            frame_id=T.MAP_FRAME,
            unestimated_variance=T.UNESTIMATED_VARIANCE,
            prefix=_MSG_PREFIX,
        ),
    )
    bounds = offsets.tolist()
    times = u_t.tolist()
    b.add_messages(
        ch[T.LOCALIZATION_HYPOTHESES],
        u_t,
        [
            cdr.encode_pose_array(times[u], T.MAP_FRAME, hyp_pose[bounds[u] : bounds[u + 1]])
            for u in range(n_u)
        ],
    )
    b.add_messages(
        ch[T.LOCALIZATION_HYPOTHESIS_PROBABILITIES],
        u_t,
        [_probabilities_message(hyp_prob[bounds[u] : bounds[u + 1]]) for u in range(n_u)],
    )
    bx, by = (float(v) for v in record.belief_origin)
    b.add_messages(
        ch[T.LOCALIZATION_BELIEF],
        b_t,
        [
            _grid_message(
                g,
                stamp_ns=t,
                load_time_ns=t0,
                resolution_m=record.belief_resolution_m,
                origin_x_m=bx,
                origin_y_m=by,
            )
            for t, g in zip(b_t.tolist(), record.belief, strict=True)
        ],
    )
    origins = _local_grid_origins(record, lg_t)
    b.add_messages(
        ch[T.LOCALIZATION_LOCAL_GRID],
        lg_t,
        [
            _grid_message(
                g,
                stamp_ns=t,
                load_time_ns=t,
                resolution_m=record.local_grid_resolution_m,
                origin_x_m=float(o[0]),
                origin_y_m=float(o[1]),
            )
            for t, g, o in zip(lg_t.tolist(), record.local_grids, origins, strict=True)
        ],
    )
    b.add_rows(
        ch[T.LOCALIZATION_POLAR_HISTOGRAM],
        p_t,
        cdr.float32_vector_rows(polar, label=T.POLAR_DIM_LABEL, prefix=_MSG_PREFIX),
    )
    b.add_messages(
        ch[T.DIAGNOSTICS],
        u_t,
        [
            _diagnostic_message(t, lv, mode, n, p, c, why)
            for t, lv, mode, n, p, c, why in zip(
                times,
                level.tolist(),
                record.diag_mode,
                n_hyp.tolist(),
                p_max.tolist(),
                cpu.tolist(),
                reasons,
                strict=True,
            )
        ],
    )
    b.add_rows(
        ch[T.BASELINE_ODOMETRY_POSE],
        o_t,
        cdr.pose_stamped_rows(o_t, o_pose, frame_id=T.MAP_FRAME, prefix=_MSG_PREFIX),
    )
    b.add_rows(
        ch[T.BASELINE_COMPASS_POSE],
        o_t,
        cdr.pose_stamped_rows(o_t, c_pose, frame_id=T.MAP_FRAME, prefix=_MSG_PREFIX),
    )
    b.add_metadata(T.METADATA_NAME, localization_metadata(record))
    b.add_attachment(T.LOCALIZER_ATTACHMENT, T.YAML_MEDIA_TYPE, record.config_yaml.encode("utf-8"))
    return b


def write_localization(
    record: LocalizationRecord,
    path: str | Path,
    *,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    zstd_level: int = DEFAULT_ZSTD_LEVEL,
    threads: int = DEFAULT_THREADS,
) -> None:
    """Write ``record`` as the localization log ``path`` (topics in :data:`topics.LOCALIZATION_TOPICS`),
    atomically and byte-deterministically (given deterministic ``diag_cpu_ms``)."""
    parts = build_localization(record).build(chunk_size=chunk_size, zstd_level=zstd_level, threads=threads)
    write_parts_atomically(path, parts)
