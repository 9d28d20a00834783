"""`fivebar bag recover IN OUT`: copy every complete message of a (truncated) bag into a new, indexed
MCAP file that every reader opens (mcap, mcap_ros2, rosbags, Foxglove, rosbag2).

The input is read front to back (:class:`.mcapio.McapScanner`, no summary needed): schemas, channels
(with their metadata: QoS, type hash) and messages are copied as they are, a chunk cut by the kill is
used as far as its bytes decompress, metadata records are copied, and a ``fivebar_recovered``
metadata record tells what was recovered. Damaged parts (a chunk whose CRC fails or that does not
decompress, records that do not parse, messages on undefined channels) are dropped, never rewritten
with fresh CRCs: the report's ``damage`` and the metadata say what was dropped. Attachments are not
copied.
"""
from __future__ import annotations

import os

from mcap.writer import Writer

from .mcapio import McapFormatError, McapScanner
from .reader import BagError
from .writer import COMPRESSIONS

RECOVERED_METADATA = "fivebar_recovered"


def recover(src: str | os.PathLike, dst: str | os.PathLike, *, compression: str = "zstd",
            overwrite: bool = False) -> dict:
    """Stream-copy ``src`` into ``dst``; returns a report (messages, truncated, unread_s, ...)."""
    src, dst = os.fspath(src), os.fspath(dst)
    if not os.path.exists(src):
        raise BagError(f"{src}: no such file")
    if os.path.abspath(src) == os.path.abspath(dst):
        raise BagError("recover: the output must be a new file, not the input")
    if os.path.exists(dst) and not overwrite:
        raise BagError(f"{dst}: exists (give a new file name)")
    try:
        scanner = McapScanner(src, read_summary=False)
    except McapFormatError as exc:
        raise BagError(str(exc)) from None
    tmp = dst + ".part"
    schema_map: dict[int, int] = {}
    channel_map: dict[int, int] = {}
    counts: dict[str, int] = {}
    with scanner, open(tmp, "wb") as f:
        writer = None

        def ensure():
            nonlocal writer
            if writer is None:
                writer = Writer(f, compression=COMPRESSIONS[compression])
                writer.start(profile=scanner.profile, library=scanner.library or "fivebar bag recover")
            return writer

        def channel(cid: int) -> int:
            new = channel_map.get(cid)
            if new is None:
                ch = scanner.channels[cid]
                sid = 0
                if ch.schema_id in scanner.schemas:
                    sid = schema_map.get(ch.schema_id)
                    if sid is None:
                        sc = scanner.schemas[ch.schema_id]
                        sid = schema_map[ch.schema_id] = ensure().register_schema(sc.name, sc.encoding, sc.data)
                new = channel_map[cid] = ensure().register_channel(ch.topic, ch.message_encoding, sid, ch.metadata)
                counts.setdefault(ch.topic, 0)
            return new

        for batch in scanner.batches():
            w = ensure()
            buf = batch.buffer
            for cid, lt, pt, o, n in zip(batch.channel_id.tolist(), batch.log_time.tolist(),
                                         batch.publish_time.tolist(), batch.offset.tolist(), batch.length.tolist()):
                w.add_message(channel(cid), lt, buf[o:o + n], pt)
                counts[scanner.channels[cid].topic] += 1
        w = ensure()
        for cid in scanner.channels:   # channels that never carried a message are kept too
            channel(cid)
        for name, data in scanner.metadata:
            w.add_metadata(name, data)
        rep = scanner.report
        report = {"source": src, "output": dst, "messages": rep.messages, "topics": counts,
                  "source_complete": rep.complete, "unread_s": rep.unread_s, "unread_bytes": rep.unread_bytes,
                  "partial_chunk_messages": rep.partial_chunk_messages, "damage": rep.problems()}
        w.add_metadata(RECOVERED_METADATA, {**{k: str(v) for k, v in report.items() if k not in ("topics", "damage")},
                                            "dropped": "\n".join(report["damage"])})
        w.finish()
    os.replace(tmp, dst)
    return report
