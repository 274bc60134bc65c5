"""Read ROS 2 MCAP logs: any file ``ros2`` + ``cdr``, histloc's own or another tool's.

:class:`LogReader` opens a file through its summary section (schemas, channels, chunk, metadata and
attachment indexes). A file without summary is scanned record by record. A file that is truncated
or whose footer/summary is damaged is, in non-strict mode, scanned up to the first incomplete or
corrupt record; the intact chunks are used and a :class:`~histloc_cli.log.errors.LogRecoveryWarning` is
issued through the :mod:`warnings` module (``warnings.catch_warnings`` / ``pytest.warns`` see it). In
strict mode the same file raises :class:`~histloc_cli.log.errors.TruncatedLogError`. Every problem is a
:class:`~histloc_cli.errors.LogFormatError` naming the file; nothing from deep inside a decoder escapes.

Messages are streamed chunk by chunk in log-time order (chunks whose time ranges overlap are merged,
so memory holds one group of overlapping chunks at a time). :meth:`LogReader.read_columns` decodes a
whole fixed-layout topic into numpy arrays without a Python loop per message.

:func:`load_simulation` and :func:`load_localization` turn histloc's own logs back into the records
written by :mod:`histloc_cli.log.writer`. They return every array exactly as written, except yaw
angles, which travel as quaternions: they come back wrapped to (-pi, pi] and within ~1e-15 rad.
"""

from __future__ import annotations

import json
import struct
import warnings
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO, NamedTuple

import numpy as np
from mcap.opcode import Opcode

from histloc_cli.log import cdr
from histloc_cli.log import container as mc
from histloc_cli.log import topics as T
from histloc_cli.log.errors import (
    BadMessageError,
    CdrDecodeError,
    CorruptLogError,
    LogRecoveryWarning,
    MissingTopicError,
    NotMcapError,
    NotRos2Error,
    TruncatedLogError,
    WrongLogKindError,
    WrongTopicTypeError,
)
from histloc_cli.log.records import KidnapMark, LocalizationRecord, SimulationRecord, SonarSetup, sonar_frame
from histloc_cli.maps import GridMap

#: Loose (unchunked) messages are read in spans of about this many bytes [B].
_LOOSE_SPAN = 4 * 1024 * 1024


class Message(NamedTuple):
    """One message: ``msg`` is the decoded NamedTuple of :mod:`histloc_cli.log.cdr`, or the raw CDR
    ``bytes`` for a type without decoder."""

    topic: str
    msgtype: str
    log_time_ns: int
    msg: Any


@dataclass(frozen=True)
class _Block:
    """A unit of reading: one Chunk record, or a span of loose records in the data section."""

    offset: int  # file offset of the first record
    length: int  # bytes
    start_time: int
    end_time: int
    channels: frozenset[int] | None  # channels with messages in it (None: unknown, must look)
    chunked: bool


#: Decompressed chunks a reader keeps (each up to the writer's 4 MiB): the localizer reads /tf_static and
#: /map (both in the first chunk) before the sensor columns, which then start from the kept chunk.
_RECENT_CHUNKS = 2


class LogReader:
    """A ROS 2 MCAP log opened for reading (use as a context manager, or call :meth:`close`).

    ``strict``: raise on a truncated or damaged file instead of recovering its intact part.
    ``validate_crcs``: check each chunk's CRC (and attachments') when they are read.
    """

    def __init__(self, path: str | Path, *, strict: bool = False, validate_crcs: bool = True) -> None:
        self._fh: BinaryIO | None = None
        self.path = Path(path)
        self.strict = strict
        self.validate_crcs = validate_crcs
        self._schemas: dict[int, mc.SchemaRec] = {}
        self._channels: dict[int, mc.ChannelRec] = {}
        self._blocks: list[_Block] = []
        self._metadata_at: list[mc.MetadataIndexRec] = []
        self._metadata_found: list[tuple[str, dict[str, str]]] = []
        self._attachments_at: list[mc.AttachmentIndexRec] = []
        self._profile = ""
        # the last decompressed chunks (offset -> header, records, table), so reading a few topics one
        # after the other does not decompress the same chunk again
        self._recent: dict[int, tuple[mc.ChunkHeader, np.ndarray, mc.RecordTable]] = {}
        if not self.path.is_file():
            raise NotMcapError(self.path, None)
        try:
            self._fh = self.path.open("rb")
        except OSError as exc:
            raise CorruptLogError(self.path, f"the file cannot be read ({exc.strerror})") from None
        try:
            self._size = self.path.stat().st_size
            self._open()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------------------------ lifecycle

    def close(self) -> None:
        self._recent = {}
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def __del__(self) -> None:
        self.close()

    def __enter__(self) -> LogReader:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    # ------------------------------------------------------------------------------------ file access

    def _read(self, offset: int, n: int) -> bytes:
        if self._fh is None:
            raise ValueError(f"LogReader for {self.path} is closed")
        self._fh.seek(offset)
        return self._fh.read(n)

    def _read_exact(self, offset: int, n: int, what: str) -> bytes:
        data = self._read(offset, n)
        if len(data) != n:
            raise CorruptLogError(self.path, f"{what} at byte {offset} runs past the end of the file")
        return data

    # -------------------------------------------------------------------------------------- opening

    def _open(self) -> None:
        head = self._read(0, len(mc.MAGIC))
        if head != mc.MAGIC:
            raise NotMcapError(self.path, head)
        prefix = self._read(8, mc.RECORD_PREFIX)
        if len(prefix) < mc.RECORD_PREFIX:
            raise TruncatedLogError(self.path, "it ends inside the Header record; nothing to recover")
        op, length = struct.unpack("<BQ", prefix)
        if op != Opcode.HEADER:
            raise CorruptLogError(
                self.path, f"expected the Header record after the magic, found opcode {op:#x}"
            )
        body = self._read(8 + mc.RECORD_PREFIX, min(length, self._size))
        if len(body) < length:
            raise TruncatedLogError(self.path, "it ends inside the Header record; nothing to recover")
        try:
            self._profile = mc.parse_header(body).profile
        except mc.ParseError as exc:
            raise CorruptLogError(self.path, f"bad Header record ({exc})") from None
        if self._profile not in ("ros2", ""):
            raise NotRos2Error(self.path, f"its MCAP profile is {self._profile!r}, expected 'ros2'")
        data_start = 8 + mc.RECORD_PREFIX + length

        footer = self._footer()
        if footer is None:
            detail = "expected the MCAP footer and closing magic at the end of the file"
            if self.strict:
                raise TruncatedLogError(self.path, detail)
            self._scan(data_start, self._size, recovering=detail)
        elif footer.summary_start == 0 or not self._read_summary(footer, data_start):
            self._scan(data_start, self._size - len(mc.MAGIC) - mc.FOOTER_SIZE, recovering=None)
        self._check_ros2()

    def _footer(self) -> mc.FooterRec | None:
        n = mc.FOOTER_SIZE + len(mc.MAGIC)
        if self._size < 8 + n:
            return None
        tail = self._read(self._size - n, n)
        if tail[-8:] != mc.MAGIC or tail[0] != Opcode.FOOTER or struct.unpack_from("<Q", tail, 1)[0] != 20:
            return None
        return mc.parse_footer(tail[mc.RECORD_PREFIX : mc.FOOTER_SIZE])

    def _damaged(self, detail: str, data_start: int) -> bool:
        """A damaged summary: raise (strict) or recover by scanning; returns True (handled)."""
        if self.strict:
            raise TruncatedLogError(self.path, detail)
        self._scan(data_start, self._size, recovering=detail)
        return True

    def _read_summary(self, footer: mc.FooterRec, data_start: int) -> bool:
        """Load the summary section. False: it does not index the messages (the caller scans)."""
        footer_at = self._size - len(mc.MAGIC) - mc.FOOTER_SIZE
        if not data_start <= footer.summary_start <= footer_at:
            return self._damaged(
                f"the footer points at a summary at byte {footer.summary_start}, outside the file's data",
                data_start,
            )
        raw = self._read(footer.summary_start, footer_at + mc.RECORD_PREFIX + 16 - footer.summary_start)
        if footer.summary_crc != 0 and zlib.crc32(raw) != footer.summary_crc:
            return self._damaged("the summary section fails its CRC", data_start)
        buf = np.frombuffer(raw, dtype=np.uint8)
        table = mc.scan_records(buf, footer_at - footer.summary_start)
        if table.end != footer_at - footer.summary_start:
            return self._damaged("the summary section is not a sequence of whole records", data_start)
        chunk_index: list[mc.ChunkIndexRec] = []
        stats: mc.StatisticsRec | None = None
        try:
            for s, op, n in zip(
                table.start.tolist(), table.opcode.tolist(), table.length.tolist(), strict=True
            ):
                body = raw[s + mc.RECORD_PREFIX : s + mc.RECORD_PREFIX + n]
                if op == Opcode.SCHEMA:
                    rec = mc.parse_schema(body)
                    self._schemas[rec.id] = rec
                elif op == Opcode.CHANNEL:
                    ch = mc.parse_channel(body)
                    self._channels[ch.id] = ch
                elif op == Opcode.CHUNK_INDEX:
                    chunk_index.append(mc.parse_chunk_index(body))
                elif op == Opcode.STATISTICS:
                    stats = mc.parse_statistics(body)
                elif op == Opcode.METADATA_INDEX:
                    self._metadata_at.append(mc.parse_metadata_index(body))
                elif op == Opcode.ATTACHMENT_INDEX:
                    self._attachments_at.append(mc.parse_attachment_index(body))
        except mc.ParseError as exc:
            return self._damaged(f"a summary record is malformed ({exc})", data_start)
        counted = stats is not None and stats.message_count > 0
        needed = {c for c, k in stats.channel_message_counts.items() if k} if stats else set()
        if (
            (counted and not chunk_index)  # messages outside chunks
            or (stats is None and not chunk_index)  # nothing indexed
            or (chunk_index and not self._channels)  # channels not repeated in the summary
            or not needed <= set(self._channels)
        ):
            self._schemas.clear()
            self._channels.clear()
            self._metadata_at.clear()
            self._attachments_at.clear()
            return False  # the caller scans the data section instead
        for ci in chunk_index:
            known = frozenset(ci.message_index_offsets) if ci.message_index_length else None
            self._blocks.append(
                _Block(ci.chunk_start, ci.chunk_length, ci.start_time, ci.end_time, known, True)
            )
        return True

    def _scan(self, start: int, limit: int, *, recovering: str | None) -> None:
        """Walk the data section from ``start`` to ``limit`` (or DataEnd), collecting schemas, channels,
        chunks, loose messages, metadata and attachments. With ``recovering`` (why the summary could
        not be used), stop at the first incomplete or corrupt record and warn."""
        self._schemas.clear()
        self._channels.clear()
        self._blocks.clear()
        self._metadata_at.clear()
        self._attachments_at.clear()
        pos = start
        stop_reason = ""
        loose: list[tuple[int, int, int, int]] = []  # offset, length, log_time, channel

        def flush_loose() -> None:
            if loose:
                first, last = loose[0], loose[-1]
                times = [m[2] for m in loose]
                self._blocks.append(
                    _Block(
                        first[0],
                        last[0] + last[1] - first[0],
                        min(times),
                        max(times),
                        frozenset(m[3] for m in loose),
                        False,
                    )
                )
                loose.clear()

        while True:
            if pos + mc.RECORD_PREFIX > limit:
                if pos < limit:
                    stop_reason = f"it ends inside a record at byte {pos}"
                elif recovering:
                    stop_reason = f"it ends at byte {pos} without a DataEnd record"
                break
            op, length = struct.unpack("<BQ", self._read(pos, mc.RECORD_PREFIX))
            end = pos + mc.RECORD_PREFIX + length
            if end > limit:
                stop_reason = f"the record at byte {pos} (opcode {op:#x}) is cut off"
                break
            if op in (Opcode.DATA_END, Opcode.FOOTER) or (op == Opcode.HEADER):
                break
            body_at = pos + mc.RECORD_PREFIX
            try:
                if op == Opcode.CHUNK:
                    flush_loose()
                    block = self._scan_chunk(pos, end - pos)
                    if block is None:
                        stop_reason = f"the chunk at byte {pos} is corrupt"
                        break
                    self._blocks.append(block)
                elif op == Opcode.MESSAGE:
                    head = self._read(body_at, mc.MESSAGE_HEADER)
                    cid, _, log_time, _ = struct.unpack("<HIQQ", head)
                    if loose and pos - loose[0][0] > _LOOSE_SPAN:
                        flush_loose()
                    loose.append((pos, end - pos, log_time, cid))
                elif op == Opcode.SCHEMA:
                    rec = mc.parse_schema(self._read(body_at, length))
                    self._schemas[rec.id] = rec
                elif op == Opcode.CHANNEL:
                    ch = mc.parse_channel(self._read(body_at, length))
                    self._channels[ch.id] = ch
                elif op == Opcode.METADATA:
                    self._metadata_found.append(mc.parse_metadata(self._read(body_at, length)))
                elif op == Opcode.ATTACHMENT:
                    body = self._read(body_at, length)
                    name, media_type, data, _, _ = mc.parse_attachment(body)
                    self._attachments_at.append(
                        mc.AttachmentIndexRec(pos, end - pos, 0, 0, len(data), name, media_type)
                    )
            except (mc.ParseError, struct.error) as exc:
                stop_reason = f"the record at byte {pos} (opcode {op:#x}) is malformed ({exc})"
                break
            pos = end
        flush_loose()
        if stop_reason and not recovering:
            raise CorruptLogError(self.path, stop_reason)
        if recovering:
            if self.strict:
                raise TruncatedLogError(self.path, f"{recovering}; {stop_reason}")
            n_chunks = sum(1 for b in self._blocks if b.chunked)
            end_note = f"; {stop_reason}" if stop_reason else ""
            warnings.warn(
                f"{self.path}: the log is truncated or its summary is damaged ({recovering}{end_note}); "
                f"using the intact part up to byte {pos}: {n_chunks} chunk(s), "
                f"{len(self._channels)} channel(s).",
                LogRecoveryWarning,
                stacklevel=4,
            )

    def _scan_chunk(self, offset: int, length: int) -> _Block | None:
        """Decompress the chunk at ``offset`` to learn its channels and schemas (None: corrupt)."""
        try:
            header, buf, table = self._chunk_records(offset, length)
        except CorruptLogError:
            return None
        raw = (
            buf.tobytes()
            if table.start.size and np.any((table.opcode == Opcode.SCHEMA) | (table.opcode == Opcode.CHANNEL))
            else b""
        )
        for s, op, n in zip(table.start.tolist(), table.opcode.tolist(), table.length.tolist(), strict=True):
            if op == Opcode.SCHEMA:
                rec = mc.parse_schema(raw[s + mc.RECORD_PREFIX : s + mc.RECORD_PREFIX + n])
                self._schemas[rec.id] = rec
            elif op == Opcode.CHANNEL:
                ch = mc.parse_channel(raw[s + mc.RECORD_PREFIX : s + mc.RECORD_PREFIX + n])
                self._channels[ch.id] = ch
        _, channel, _, _, _, _ = mc.message_columns(buf, table)
        return _Block(
            offset, length, header.start_time, header.end_time, frozenset(np.unique(channel).tolist()), True
        )

    def _check_ros2(self) -> None:
        for ch in self._channels.values():
            if ch.message_encoding != "cdr":
                raise NotRos2Error(
                    self.path,
                    f"channel {ch.topic} uses message encoding {ch.message_encoding!r}, expected 'cdr'",
                )
        if (
            self._profile == ""
            and self._channels
            and not any(s.encoding in ("ros2msg", "ros2idl") for s in self._schemas.values())
        ):
            raise NotRos2Error(self.path, "it has no ros2 profile and no ros2msg/ros2idl schemas")

    # ------------------------------------------------------------------------------------- blocks

    def _chunk_records(self, offset: int, length: int) -> tuple[mc.ChunkHeader, np.ndarray, mc.RecordTable]:
        hit = self._recent.get(offset)
        if hit is not None:
            return hit
        got = self._read_chunk(offset, length)
        if len(self._recent) >= _RECENT_CHUNKS:
            del self._recent[next(iter(self._recent))]  # the oldest
        self._recent[offset] = got
        return got

    def _read_chunk(self, offset: int, length: int) -> tuple[mc.ChunkHeader, np.ndarray, mc.RecordTable]:
        raw = self._read_exact(offset, length, "a chunk")
        if raw[0] != Opcode.CHUNK:
            raise CorruptLogError(
                self.path, f"expected a Chunk record at byte {offset}, found opcode {raw[0]:#x}"
            )
        body = memoryview(raw)[mc.RECORD_PREFIX :]
        try:
            header = mc.parse_chunk_header(body)
        except mc.ParseError as exc:
            raise CorruptLogError(self.path, f"bad Chunk record at byte {offset} ({exc})") from None
        payload = body[header.records_offset : header.records_offset + header.records_size]
        data = self._decompress(header, payload, offset)
        if len(data) != header.uncompressed_size:
            raise CorruptLogError(
                self.path,
                f"the chunk at byte {offset} decompresses to {len(data)} bytes, "
                f"its header says {header.uncompressed_size}",
            )
        if self.validate_crcs and header.uncompressed_crc and zlib.crc32(data) != header.uncompressed_crc:
            raise CorruptLogError(self.path, f"the chunk at byte {offset} fails its CRC")
        buf = np.frombuffer(data, dtype=np.uint8)
        table = mc.scan_records(buf)
        if table.end != buf.size:
            raise CorruptLogError(self.path, f"the chunk at byte {offset} ends inside a record")
        return header, buf, table

    def _decompress(self, header: mc.ChunkHeader, payload: memoryview, offset: int) -> bytes:
        try:
            if header.compression == "":
                return bytes(payload)
            if header.compression == "zstd":
                import zstandard

                return zstandard.ZstdDecompressor().decompress(
                    payload, max_output_size=header.uncompressed_size
                )
            if header.compression == "lz4":
                import lz4.frame

                return bytes(lz4.frame.decompress(bytes(payload)))
        except ImportError:
            pass
        except Exception as exc:  # zstd/lz4 raise their own error types
            raise CorruptLogError(
                self.path, f"the chunk at byte {offset} does not decompress ({exc})"
            ) from None
        raise CorruptLogError(
            self.path,
            f"the chunk at byte {offset} uses compression {header.compression!r}; expected zstd, lz4 or none",
        )

    def _block_records(self, block: _Block) -> tuple[np.ndarray, mc.RecordTable]:
        if block.chunked:
            _, buf, table = self._chunk_records(block.offset, block.length)
            return buf, table
        buf = np.frombuffer(self._read_exact(block.offset, block.length, "a message"), dtype=np.uint8)
        return buf, mc.scan_records(buf)

    def _block_messages(self, block: _Block, wanted: set[int]) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """(buffer, (channel, log_time, data_start, data_end)) of the wanted messages in a block, in
        (log_time, file order) order."""
        buf, table = self._block_records(block)
        try:
            idx, channel, _, log_time, d0, d1 = mc.message_columns(buf, table)
        except mc.ParseError as exc:
            raise CorruptLogError(self.path, f"in the block at byte {block.offset}: {exc}") from None
        sel = np.flatnonzero(np.isin(channel, np.fromiter(wanted, dtype=np.int64)))
        order = sel[np.lexsort((idx[sel], log_time[sel]))]
        return buf, (channel[order], log_time[order], d0[order], d1[order])

    def _groups(self, wanted: set[int]) -> Iterator[list[_Block]]:
        """Blocks holding wanted channels, grouped so that groups do not overlap in time."""
        blocks = sorted(
            (b for b in self._blocks if b.channels is None or b.channels & wanted),
            key=lambda b: (b.start_time, b.offset),
        )
        group: list[_Block] = []
        group_end = -1
        for b in blocks:
            if group and b.start_time > group_end:
                yield group
                group = []
            group.append(b)
            group_end = max(group_end, b.end_time) if len(group) > 1 else b.end_time
        if group:
            yield group

    def _channel_ids(self, topics: Sequence[str] | None) -> set[int]:
        if topics is None:
            return set(self._channels)
        have = {ch.topic for ch in self._channels.values()}
        missing = set(topics) - have
        if missing:
            raise MissingTopicError(self.path, missing, have)
        return {cid for cid, ch in self._channels.items() if ch.topic in set(topics)}

    def _msgtype(self, channel_id: int) -> str:
        sch = self._schemas.get(self._channels[channel_id].schema_id)
        return cdr.normalize_msgtype(sch.name) if sch is not None else ""

    # ------------------------------------------------------------------------------------ public API

    def topics(self) -> dict[str, str]:
        """Topic -> message type (``pkg/msg/Type``) of every channel."""
        out: dict[str, str] = {}
        for cid in sorted(self._channels):
            out.setdefault(self._channels[cid].topic, self._msgtype(cid))
        return out

    def channel_metadata(self, topic: str) -> dict[str, str]:
        """The channel metadata (e.g. ``offered_qos_profiles``) of ``topic``'s first channel."""
        for cid in sorted(self._channels):
            if self._channels[cid].topic == topic:
                return dict(self._channels[cid].metadata)
        raise MissingTopicError(self.path, [topic], self.topics())

    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records by name (a later record of the same name wins)."""
        out: dict[str, dict[str, str]] = {}
        for idx in self._metadata_at:
            raw = self._read_exact(idx.offset, idx.length, "a Metadata record")
            if raw[0] != Opcode.METADATA:
                raise CorruptLogError(self.path, f"the metadata index points at opcode {raw[0]:#x}")
            try:
                name, data = mc.parse_metadata(raw[mc.RECORD_PREFIX :])
            except mc.ParseError as exc:
                raise CorruptLogError(
                    self.path, f"bad Metadata record at byte {idx.offset} ({exc})"
                ) from None
            out[name] = data
        for name, data in self._metadata_found:
            out[name] = data
        return out

    def attachment(self, name: str) -> bytes | None:
        """The data of the first attachment called ``name``, or None."""
        for idx in self._attachments_at:
            if idx.name != name:
                continue
            raw = self._read_exact(idx.offset, idx.length, "an Attachment record")
            if raw[0] != Opcode.ATTACHMENT:
                raise CorruptLogError(self.path, f"the attachment index points at opcode {raw[0]:#x}")
            try:
                _, _, data, crc, computed = mc.parse_attachment(raw[mc.RECORD_PREFIX :])
            except mc.ParseError as exc:
                raise CorruptLogError(
                    self.path, f"bad Attachment record at byte {idx.offset} ({exc})"
                ) from None
            if self.validate_crcs and crc and crc != computed:
                raise CorruptLogError(self.path, f"attachment {name!r} fails its CRC")
            return data
        return None

    def message_count(self, topic: str) -> int:
        """Number of messages on ``topic`` (reads the blocks holding it)."""
        wanted = self._channel_ids([topic])
        n = 0
        for group in self._groups(wanted):
            for block in group:
                n += self._block_messages(block, wanted)[1][0].size
        return n

    def iter_raw(self, topics: Sequence[str] | None = None) -> Iterator[tuple[str, str, int, bytes]]:
        """(topic, msgtype, log_time_ns, CDR bytes) in log-time order; ties keep file order."""
        wanted = self._channel_ids(topics)
        if not wanted:
            return
        names = {cid: (self._channels[cid].topic, self._msgtype(cid)) for cid in wanted}
        for group in self._groups(wanted):
            loaded = [self._block_messages(b, wanted) for b in group]
            sizes = [m[1][0].size for m in loaded]
            which = np.repeat(np.arange(len(loaded)), sizes)
            within = np.concatenate([np.arange(n) for n in sizes]) if sizes else np.zeros(0, np.int64)
            times = np.concatenate([m[1][1] for m in loaded])
            order = np.lexsort((within, which, times)) if len(loaded) > 1 else np.arange(times.size)
            raw = [_bytes_of(m[0]) for m in loaded]
            cols = [tuple(a.tolist() for a in m[1]) for m in loaded]
            for k, i in zip(which[order].tolist(), within[order].tolist(), strict=True):
                channel, lt, d0, d1 = cols[k]
                topic, msgtype = names[channel[i]]
                yield topic, msgtype, lt[i], raw[k][d0[i] : d1[i]]

    def iter_messages(self, topics: Sequence[str] | None = None) -> Iterator[Message]:
        """Stream messages (all, or of ``topics``) in log-time order, decoded where a decoder exists."""
        for topic, msgtype, t, data in self.iter_raw(topics):
            if msgtype in cdr.KNOWN_TYPES:
                try:
                    msg = cdr.decode(msgtype, data)
                except CdrDecodeError as exc:
                    raise BadMessageError(self.path, topic, msgtype, t, str(exc)) from None
                yield Message(topic, msgtype, t, msg)
            else:
                yield Message(topic, msgtype, t, data)

    def read_columns(self, topic: str) -> dict[str, np.ndarray]:
        """Decode every message of ``topic`` (a fixed-layout type: Range, PoseStamped,
        PoseWithCovarianceStamped, Odometry, Float64) into arrays in log-time order.

        Keys: ``t_ns`` int64 log time, plus :data:`histloc_cli.log.cdr.COLUMN_KEYS` of the type --
        ``stamp_ns`` (header stamp, int64 ns), ``frame_id`` (str), ``x``, ``y``, ``z`` [m], ``qx``..``qw``,
        ``yaw`` [rad] in (-pi, pi]; Range ``range`` [m] (inf = no echo), ``field_of_view`` [rad],
        ``min_range``/``max_range`` [m], ``radiation_type`` (float32/uint8); PoseWithCovarianceStamped
        ``covariance`` float64 (N, 6, 6); Odometry ``child_frame_id``, ``linear_x|y|z`` [m/s],
        ``angular_x|y|z`` [rad/s] (covariances skipped); Float64 ``data``.
        """
        return self.read_columns_many([topic])[topic]

    def read_columns_many(self, topics: Sequence[str]) -> dict[str, dict[str, np.ndarray]]:
        """:meth:`read_columns` of several topics in one pass over the file (each chunk is read and
        decompressed once instead of once per topic)."""
        types = self.topics()
        ids = {topic: np.fromiter(self._channel_ids([topic]), dtype=np.int64) for topic in topics}
        for topic in topics:
            if types[topic] not in cdr.COLUMN_KEYS:
                raise WrongTopicTypeError(self.path, topic, types[topic], cdr.COLUMN_KEYS)
        wanted = {int(c) for v in ids.values() for c in v.tolist()}
        pieces: dict[str, list[dict[str, np.ndarray]]] = {topic: [] for topic in topics}
        backwards: dict[str, int] = {}  # log times that run backwards in file order, per topic
        for group in self._groups(wanted):
            for block in group:
                buf, table = self._block_records(block)
                try:
                    idx, channel, _, log_time, d0, d1 = mc.message_columns(buf, table)
                except mc.ParseError as exc:
                    raise CorruptLogError(self.path, f"in the block at byte {block.offset}: {exc}") from None
                for topic in topics:
                    sel = np.flatnonzero(np.isin(channel, ids[topic]))
                    if sel.size == 0:
                        continue
                    in_file = log_time[sel[np.argsort(idx[sel], kind="stable")]]
                    back = int(np.count_nonzero(in_file[1:] < in_file[:-1]))
                    if back:
                        backwards[topic] = backwards.get(topic, 0) + back
                    order = sel[np.lexsort((idx[sel], log_time[sel]))]
                    try:
                        cols = cdr.decode_columns(types[topic], buf, d0[order], d1[order])
                    except CdrDecodeError as exc:
                        raise BadMessageError(
                            self.path, topic, types[topic], int(log_time[order[0]]), str(exc)
                        ) from None
                    cols["t_ns"] = log_time[order]
                    pieces[topic].append(cols)
        if backwards:
            warnings.warn(
                f"{self.path}: log times run backwards "
                + ", ".join(f"{n} time(s) on {t}" for t, n in sorted(backwards.items()))
                + "; those messages are read in log-time order",
                UserWarning,
                stacklevel=3,
            )
        return {topic: _join_columns(types[topic], pieces[topic]) for topic in topics}


def _join_columns(msgtype: str, pieces: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Concatenate per-block columns and put them in log-time order (stable)."""
    if not pieces:
        empty = cdr.decode_columns(
            msgtype, np.zeros(0, np.uint8), np.zeros(0, np.int64), np.zeros(0, np.int64)
        )
        empty["t_ns"] = np.zeros(0, dtype=np.int64)
        return empty
    if len(pieces) == 1:
        out = pieces[0]
    else:
        out = {}
        for k in pieces[0]:
            vals = [p[k] for p in pieces]
            out[k] = np.concatenate(vals).astype(str) if vals[0].dtype.kind == "U" else np.concatenate(vals)
    t = out["t_ns"]
    if t.size > 1 and np.any(t[1:] < t[:-1]):
        order = np.argsort(t, kind="stable")
        out = {k: v[order] for k, v in out.items()}
    return out


def _bytes_of(buf: np.ndarray) -> bytes:
    """The bytes object under a buffer made by ``np.frombuffer`` (no copy), else a copy."""
    base = buf.base
    if isinstance(base, bytes) and len(base) == buf.size:
        return base
    return buf.tobytes()


# ============================================================================================ records


def _float32_exact(value: float) -> float:
    """The shortest decimal that rounds to the same float32 (0.05 for float32(0.05)): the best guess of
    a float64 setting that was written as float32, when the exact value is not in the metadata."""
    return float(np.format_float_positional(np.float32(value), unique=True, trim="-"))


def _meta_float(meta: dict[str, str], key: str, fallback: float) -> float:
    try:
        return float(meta[key])
    except (KeyError, ValueError):
        return fallback


def _histloc_meta(r: LogReader, kind: str) -> dict[str, str]:
    meta = r.metadata().get(T.METADATA_NAME)
    if meta is None or meta.get("kind") != kind:
        raise WrongLogKindError(r.path, kind, None if meta is None else meta.get("kind"))
    return meta


def _require(r: LogReader, topics: dict[str, str]) -> None:
    have = r.topics()
    missing = [t for t in topics if t not in have]
    if missing:
        raise MissingTopicError(r.path, missing, have)
    for topic, msgtype in topics.items():
        if have[topic] != msgtype:
            raise WrongTopicTypeError(r.path, topic, have[topic], [msgtype])


def _first(r: LogReader, topic: str) -> Any:
    for m in r.iter_messages([topic]):
        return m.msg
    raise MissingTopicError(r.path, [f"{topic} (with at least one message)"], r.topics())


def _grid_of(msg: cdr.OccupancyGrid, r: LogReader, topic: str) -> np.ndarray:
    h, w = msg.info.height, msg.info.width
    if msg.data.size != h * w:
        raise CorruptLogError(r.path, f"an OccupancyGrid on {topic} has {msg.data.size} cells for {w} x {h}")
    return msg.data.reshape(h, w)


def _map_of(r: LogReader, meta: dict[str, str]) -> GridMap:
    msg: cdr.OccupancyGrid = _first(r, T.MAP)
    occ = _grid_of(msg, r, T.MAP)
    origin = msg.info.origin.position
    res = _meta_float(meta, "map_resolution_m", _float32_exact(msg.info.resolution))
    return GridMap(np.ascontiguousarray(occ), res, origin.x, origin.y, name=meta.get("map_name", "map"))


def _xy_yaw(cols: dict[str, np.ndarray]) -> np.ndarray:
    return np.stack([cols["x"], cols["y"], cols["yaw"]], axis=1)


def _extra(meta: dict[str, str], standard: frozenset[str]) -> dict[str, str]:
    return {k: v for k, v in meta.items() if k not in standard}


def _finite_rows(cols: dict[str, np.ndarray], keys: Sequence[str]) -> np.ndarray:
    """bool (N,): the messages whose values under ``keys`` are all finite."""
    ok = np.ones(cols["t_ns"].shape[0], dtype=bool)
    for k in keys:
        v = np.asarray(cols[k], dtype=np.float64)
        ok &= np.isfinite(v.reshape(v.shape[0], int(np.prod(v.shape[1:])))).all(axis=1)  # also for N = 0
    return ok


def _drop_nonfinite(path: Path, topics: dict[str, dict[str, np.ndarray]],
                    keys: dict[str, tuple[str, ...]]) -> dict[str, dict[str, np.ndarray]]:
    """Drop the messages of each topic whose ``keys`` values are not finite, with ONE warning that counts
    them (issue 11: a NaN in one /odom quaternion went on to become a NaN baseline the report hid)."""
    out: dict[str, dict[str, np.ndarray]] = {}
    notes: list[str] = []
    for topic, cols in topics.items():
        ok = _finite_rows(cols, keys[topic])
        if ok.all():
            out[topic] = cols
            continue
        notes.append(f"{int(np.count_nonzero(~ok))} of {ok.size} on {topic}")
        out[topic] = {k: v[ok] for k, v in cols.items()}
    if notes:
        warnings.warn(f"{path}: skipped messages with non-finite values: {'; '.join(notes)}",
                      UserWarning, stacklevel=3)
    return out


def _require_finite(path: Path, topic: str, cols: dict[str, np.ndarray], keys: Sequence[str]) -> None:
    """Refuse a localization log with non-finite estimates: a localizer that lost its estimate failed,
    and a report must not compute its metrics over the estimates that are left (issue 11)."""
    ok = _finite_rows(cols, keys)
    if not ok.all():
        first = int(np.flatnonzero(~ok)[0])
        raise CorruptLogError(
            path,
            f"{int(np.count_nonzero(~ok))} of {ok.size} messages on {topic} hold non-finite values (NaN or "
            f"inf), the first at log time {int(cols['t_ns'][first])} ns; the estimates were lost, so this "
            "run cannot be evaluated as if they were not",
        )


def load_simulation(path: str | Path) -> SimulationRecord:
    """Read a log written by :func:`~histloc_cli.log.writer.write_simulation` back into its record."""
    from histloc_cli.log.writer import SIMULATION_METADATA_KEYS

    with LogReader(path) as r:
        meta = _histloc_meta(r, T.KIND_SIMULATION)
        # a robot without a compass (metadata compass_mount null) logs no /compass/heading
        has_compass = meta.get("compass_mount", "") != "null"
        topics = {t: m for t, m in T.SIMULATION_TOPICS.items() if has_compass or t != T.COMPASS_HEADING}
        _require(r, topics)
        cols = r.read_columns_many([t for t in (T.GROUND_TRUTH_POSE, T.ODOM, T.SONAR_RANGE, T.COMPASS_HEADING)
                                    if t in topics])
        co = cols[T.COMPASS_HEADING] if has_compass else {"t_ns": np.zeros(0, np.int64), "data": np.zeros(0)}
        pose_keys = ("x", "y", "qx", "qy", "qz", "qw")
        checked = _drop_nonfinite(
            r.path,
            {T.GROUND_TRUTH_POSE: cols[T.GROUND_TRUTH_POSE], T.ODOM: cols[T.ODOM], T.COMPASS_HEADING: co},
            {T.GROUND_TRUTH_POSE: pose_keys, T.ODOM: (*pose_keys, "linear_x", "angular_z"),
             T.COMPASS_HEADING: ("data",)},
        )
        gt, od, co = checked[T.GROUND_TRUTH_POSE], checked[T.ODOM], checked[T.COMPASS_HEADING]
        so = cols[T.SONAR_RANGE]
        tf: cdr.TFMessage = _first(r, T.TF_STATIC)
        grid = _map_of(r, meta)
        yaml_bytes = r.attachment(T.SCENARIO_ATTACHMENT)

        mounts_tf: dict[str, tuple[float, float, float]] = {}
        for tr in tf.transforms:
            q = np.array(
                [
                    [
                        tr.transform.rotation.x,
                        tr.transform.rotation.y,
                        tr.transform.rotation.z,
                        tr.transform.rotation.w,
                    ]
                ]
            )
            mounts_tf[tr.child_frame_id] = (
                tr.transform.translation.x,
                tr.transform.translation.y,
                float(cdr.yaw_from_quaternions(q)[0]),
            )
        n_sonars = sum(1 for k in mounts_tf if k.startswith("sonar_"))
        try:
            mounts = np.array(json.loads(meta["sonar_mounts"]), dtype=np.float64).reshape(-1, 3)
        except (KeyError, ValueError):
            mounts = np.array([mounts_tf[sonar_frame(i)] for i in range(n_sonars)], dtype=np.float64).reshape(
                -1, 3
            )
        names = {sonar_frame(i): i for i in range(mounts.shape[0])}
        unknown = sorted(set(so["frame_id"].tolist()) - set(names))
        if unknown:
            raise CorruptLogError(r.path, f"{T.SONAR_RANGE} has frames {', '.join(unknown)} without a mount")
        sonar_id = np.array([names[f] for f in so["frame_id"].tolist()], dtype=np.int16)
        fov = float(so["field_of_view"][0]) if so["t_ns"].size else 0.0
        lo = float(so["min_range"][0]) if so["t_ns"].size else 0.0
        hi = float(so["max_range"][0]) if so["t_ns"].size else 0.0
        setup = SonarSetup(
            mounts=mounts,
            beam_width_rad=_meta_float(meta, "sonar_beam_width_rad", _float32_exact(fov)),
            range_min_m=_meta_float(meta, "sonar_range_min_m", _float32_exact(lo)),
            range_max_m=_meta_float(meta, "sonar_range_max_m", _float32_exact(hi)),
        )
        compass_mount: tuple[float, float] | None = None
        if has_compass:
            try:
                cx, cy = (float(v) for v in json.loads(meta["compass_mount"]))
            except (KeyError, ValueError, TypeError):
                cx, cy = mounts_tf.get(T.COMPASS_FRAME, (0.0, 0.0, 0.0))[:2]
            compass_mount = (cx, cy)
        kidnaps = [
            KidnapMark(int(k["t_ns"]), (float(k["to"][0]), float(k["to"][1]), float(k["to"][2])))
            for k in json.loads(meta.get("kidnaps", "[]"))
        ]
        return SimulationRecord(
            scenario_name=meta.get("scenario_name", ""),
            scenario_yaml=(yaml_bytes or b"").decode("utf-8"),
            seed=int(meta.get("seed", "0")),
            duration_s=_meta_float(meta, "duration_s", 0.0),
            grid=grid,
            sonar=setup,
            compass_mount=compass_mount,
            gt_t_ns=gt["t_ns"],
            gt_pose=_xy_yaw(gt),
            odom_t_ns=od["t_ns"],
            odom_pose=_xy_yaw(od),
            odom_twist=np.stack([od["linear_x"], od["angular_z"]], axis=1),
            sonar_t_ns=so["t_ns"],
            sonar_id=sonar_id,
            sonar_range_m=so["range"].astype(np.float32),
            compass_t_ns=co["t_ns"],
            compass_heading_rad=co["data"],
            kidnaps=kidnaps,
            metadata=_extra(meta, SIMULATION_METADATA_KEYS),
        )


def load_localization(path: str | Path) -> LocalizationRecord:
    """Read a log written by :func:`~histloc_cli.log.writer.write_localization` back into its record."""
    from histloc_cli.log.writer import LOCALIZATION_METADATA_KEYS

    with LogReader(path) as r:
        meta = _histloc_meta(r, T.KIND_LOCALIZATION)
        _require(r, T.LOCALIZATION_TOPICS)
        grid = _map_of(r, meta)
        cols = r.read_columns_many([T.LOCALIZATION_POSE, T.BASELINE_ODOMETRY_POSE, T.BASELINE_COMPASS_POSE])
        pose, base_o, base_c = (
            cols[t] for t in (T.LOCALIZATION_POSE, T.BASELINE_ODOMETRY_POSE, T.BASELINE_COMPASS_POSE)
        )
        if not np.array_equal(base_o["t_ns"], base_c["t_ns"]):
            raise CorruptLogError(r.path, "the two baseline topics are not stamped alike")
        for topic, c in ((T.LOCALIZATION_POSE, pose), (T.BASELINE_ODOMETRY_POSE, base_o),
                         (T.BASELINE_COMPASS_POSE, base_c)):
            _require_finite(r.path, topic, c, ("x", "y", "qx", "qy", "qz", "qw"))

        counts: list[int] = []
        hyp: list[np.ndarray] = []
        for _, msgtype, t, data in r.iter_raw([T.LOCALIZATION_HYPOTHESES]):
            try:
                _, poses = cdr.decode_pose_array(data)
            except CdrDecodeError as exc:
                raise BadMessageError(r.path, T.LOCALIZATION_HYPOTHESES, msgtype, t, str(exc)) from None
            counts.append(poses.shape[0])
            hyp.append(poses)
        probs = [m.msg.data for m in r.iter_messages([T.LOCALIZATION_HYPOTHESIS_PROBABILITIES])]
        hyp_pose7 = np.concatenate(hyp) if hyp else np.zeros((0, 7))
        hyp_prob = np.concatenate(probs) if probs else np.zeros(0)
        if hyp_prob.size != hyp_pose7.shape[0]:
            raise CorruptLogError(r.path, "hypothesis probabilities do not match the hypotheses one to one")

        levels, modes, n_hyp, p_max, cpu = [], [], [], [], []
        reasons: list[str] = []
        n_reasons = 0
        for m in r.iter_messages([T.DIAGNOSTICS]):
            st = next((s for s in m.msg.status if s.name == T.DIAGNOSTIC_NAME), None)
            if st is None:
                raise CorruptLogError(
                    r.path, f"a {T.DIAGNOSTICS} message lacks the status {T.DIAGNOSTIC_NAME}"
                )
            kv = {v.key: v.value for v in st.values}
            try:
                n_hyp.append(int(kv[T.DIAG_KEY_HYPOTHESES]))
                p_max.append(float(kv[T.DIAG_KEY_MAX_PROBABILITY]))
                cpu.append(float(kv[T.DIAG_KEY_CPU_MS]))
            except (KeyError, ValueError) as exc:
                raise CorruptLogError(r.path, f"a {T.DIAGNOSTICS} status lacks a numeric {exc}") from None
            levels.append(st.level)
            modes.append(st.message)
            why = kv.get(T.DIAG_KEY_WARN_REASON)
            n_reasons += why is not None
            reasons.append(why or "")
        if n_reasons not in (0, len(levels)):
            what = f"only some {T.DIAGNOSTICS} statuses name a {T.DIAG_KEY_WARN_REASON}"
            raise CorruptLogError(r.path, what)

        belief_t, belief = [], []
        belief_origin = (0.0, 0.0)
        belief_res = 0.0
        for m in r.iter_messages([T.LOCALIZATION_BELIEF]):
            belief_t.append(m.log_time_ns)
            belief.append(_grid_of(m.msg, r, T.LOCALIZATION_BELIEF))
            belief_origin = (m.msg.info.origin.position.x, m.msg.info.origin.position.y)
            belief_res = _float32_exact(m.msg.info.resolution)
        lg_t, lg, lg_origin = [], [], []
        lg_res = 0.0
        for m in r.iter_messages([T.LOCALIZATION_LOCAL_GRID]):
            lg_t.append(m.log_time_ns)
            lg.append(_grid_of(m.msg, r, T.LOCALIZATION_LOCAL_GRID))
            lg_origin.append((m.msg.info.origin.position.x, m.msg.info.origin.position.y))
            lg_res = _float32_exact(m.msg.info.resolution)
        polar_t, polar = [], []
        for m in r.iter_messages([T.LOCALIZATION_POLAR_HISTOGRAM]):
            polar_t.append(m.log_time_ns)
            polar.append(m.msg.data)
        try:
            bo = json.loads(meta["belief_origin"])
            belief_origin = (float(bo[0]), float(bo[1]))
        except (KeyError, ValueError, TypeError, IndexError):
            pass
        try:
            source_metadata = {str(k): str(v) for k, v in json.loads(meta["source_metadata"]).items()}
        except (KeyError, ValueError, AttributeError):
            source_metadata = {}
        config = r.attachment(T.LOCALIZER_ATTACHMENT)
        offsets = np.zeros(len(counts) + 1, dtype=np.int64)
        np.cumsum(counts, out=offsets[1:])
        return LocalizationRecord(
            source_log=meta.get("source_log", ""),
            source_metadata=source_metadata,
            config_yaml=(config or b"").decode("utf-8"),
            grid=grid,
            pose_t_ns=pose["t_ns"],
            pose=_xy_yaw(pose),
            pose_cov=cdr.planar_from_covariance6(pose["covariance"]),
            hyp_offsets=offsets,
            hyp_pose=np.stack(
                [hyp_pose7[:, 0], hyp_pose7[:, 1], cdr.yaw_from_quaternions(hyp_pose7[:, 3:7])], axis=1
            ),
            hyp_prob=hyp_prob,
            diag_n_hypotheses=np.array(n_hyp, dtype=np.int32),
            diag_max_probability=np.array(p_max, dtype=np.float64),
            diag_cpu_ms=np.array(cpu, dtype=np.float64),
            diag_level=np.array(levels, dtype=np.uint8),
            diag_mode=modes,
            diag_reason=reasons if n_reasons else [],
            belief_t_ns=np.array(belief_t, dtype=np.int64),
            belief=belief,
            belief_resolution_m=_meta_float(meta, "belief_resolution_m", belief_res),
            belief_origin=belief_origin,
            baseline_odom_t_ns=base_o["t_ns"],
            baseline_odom_pose=_xy_yaw(base_o),
            baseline_compass_pose=_xy_yaw(base_c),
            local_grid_t_ns=np.array(lg_t, dtype=np.int64),
            local_grids=lg,
            local_grid_resolution_m=_meta_float(meta, "local_grid_resolution_m", lg_res),
            polar_t_ns=np.array(polar_t, dtype=np.int64),
            polar_histograms=np.array(polar, dtype=np.float32).reshape(-1, T.POLAR_SECTORS),
            metadata=_extra(meta, LOCALIZATION_METADATA_KEYS),
            local_grid_origin_m=np.array(lg_origin, dtype=np.float64).reshape(-1, 2),
        )
