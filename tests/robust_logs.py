"""Rewrite an MCAP log message by message (for the bad-input tests of issue 11).

:func:`rewrite_mcap` reads every record of a log with the ``mcap`` package (not histloc's reader), lets a
callback change or drop each message (decoded with histloc's CDR codec, so the callback edits NamedTuples
with ``_replace``), and writes a new, valid ROS 2 MCAP with the same schemas, channels, metadata and
attachments. So a test can put one NaN into one ``/odom`` quaternion, run header stamps backwards or zero
the ranges, and the file is still well formed: only the values are bad.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from histloc_cli.log import cdr

#: ``edit(topic, msgtype, index_on_topic, log_time_ns, msg) -> (log_time_ns, msg)`` or None (drop).
Edit = Callable[[str, str, int, int, Any], "tuple[int, Any] | None"]


def rewrite_mcap(src: Path, dst: Path, edit: Edit, *, topics: set[str] | None = None) -> int:
    """Copy ``src`` to ``dst`` passing each message of ``topics`` (all when None) through ``edit``.

    Returns the number of messages changed or dropped. The messages are written in the order read
    (log time order), with the log time ``edit`` returns (publish time = log time).
    """
    changed = 0
    with open(src, "rb") as fin, open(dst, "wb") as fout:
        reader = make_reader(fin)
        header = reader.get_header()
        summary = reader.get_summary()
        writer = Writer(fout, compression=CompressionType.ZSTD)
        writer.start(profile=header.profile, library="histloc tests (robust_logs)")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        assert summary is not None
        for sid, sch in sorted(summary.schemas.items()):
            schema_ids[sid] = writer.register_schema(sch.name, sch.encoding, sch.data)
        for cid, ch in sorted(summary.channels.items()):
            channel_ids[cid] = writer.register_channel(
                ch.topic, ch.message_encoding, schema_ids.get(ch.schema_id, 0), ch.metadata
            )
        counts: dict[str, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            topic = channel.topic
            index = counts.get(topic, 0)
            counts[topic] = index + 1
            data: bytes = message.data
            log_time = message.log_time
            if topics is None or topic in topics:
                assert schema is not None
                msg = cdr.decode(schema.name, data)
                out = edit(topic, schema.name, index, log_time, msg)
                if out is None:
                    changed += 1
                    continue
                new_time, new_msg = out
                if new_time != log_time or new_msg is not msg:
                    changed += 1
                    data = cdr.encode(schema.name, new_msg)
                    log_time = new_time
            writer.add_message(channel_ids[channel.id], log_time=log_time, data=data,
                               publish_time=log_time, sequence=message.sequence)
        for meta in reader.iter_metadata():
            writer.add_metadata(meta.name, meta.metadata)
        for att in reader.iter_attachments():
            writer.add_attachment(att.create_time, att.log_time, att.name, att.media_type, att.data)
        writer.finish()
    return changed


def with_stamp(msg: Any, t_ns: int) -> Any:
    """``msg`` (any message with a header) stamped at ``t_ns``."""
    return msg._replace(header=msg.header._replace(stamp=cdr.stamp_from_ns(t_ns)))
