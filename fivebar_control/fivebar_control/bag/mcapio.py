"""A sequential (non-seeking) MCAP record scanner that survives truncated files.

It reads the file front to back, one record at a time (a chunk at a time: memory is bounded by the
largest chunk, never by the file), and hands out messages in batches: one batch per chunk (or per
~1 MiB of top-level messages) as numpy arrays of channel id, log time, publish time and the offset and
length of each message's CDR bytes in the batch buffer. That lets :mod:`.reader` decode whole batches
with numpy.

A file whose writer was killed ends anywhere: after the last flushed chunk (then nothing shows what
was lost), or inside a record. A cut inside a chunk is decompressed as far as the bytes go (zstd and
lz4 frames decode incrementally) and every complete message in it is used; the chunk header still
tells its end time, which gives the unread seconds. See :class:`ScanReport`.
"""
from __future__ import annotations

import dataclasses
import os
import struct
import zlib
from typing import BinaryIO, Iterator

import numpy as np

MAGIC = b"\x89MCAP0\r\n"

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_ATTACHMENT, OP_STATISTICS, OP_METADATA, OP_DATA_END = (
    0x07, 0x08, 0x09, 0x0B, 0x0C, 0x0F)

_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<BQHIQQ")      # opcode, length, channel id, sequence, log time, publish time
_MSG_HEAD = 2 + 4 + 8 + 8
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_CHUNK_HEAD = struct.Struct("<QQQI")  # start, end, uncompressed size, crc
#: Top-level (unchunked) messages are batched up to this many bytes.
TOPLEVEL_BATCH_BYTES = 1 << 20


class McapFormatError(ValueError):
    """Not an MCAP file, or a record that cannot be parsed."""


@dataclasses.dataclass(frozen=True)
class SchemaRec:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclasses.dataclass(frozen=True)
class ChannelRec:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict


@dataclasses.dataclass
class Batch:
    """Messages of one chunk: ``buffer[offset[i]:offset[i] + length[i]]`` is message i's data."""

    buffer: bytes
    channel_id: np.ndarray   # uint16
    log_time: np.ndarray     # int64 ns
    publish_time: np.ndarray # int64 ns
    offset: np.ndarray       # int64
    length: np.ndarray       # int64

    def __len__(self) -> int:
        return int(self.channel_id.shape[0])

    def data(self, i: int) -> bytes:
        o = int(self.offset[i])
        return self.buffer[o:o + int(self.length[i])]


@dataclasses.dataclass
class ScanReport:
    """What a scan found about the file's completeness (filled while scanning)."""

    file_size: int = 0
    complete: bool = False                   # footer and closing magic read
    summary_read: bool = False               # the summary section was parsed (seekable complete file)
    messages: int = 0
    chunks: int = 0
    first_log_time: int | None = None
    last_log_time: int | None = None
    end_of_data: int = 0                     # offset after the last complete record
    partial_record_opcode: int | None = None # the record that the file ends in, if any
    partial_chunk_start_time: int | None = None
    partial_chunk_end_time: int | None = None
    partial_chunk_messages: int = 0          # complete messages recovered from the cut chunk
    crc_errors: int = 0
    statistics: dict | None = None           # from the Statistics record, if read

    @property
    def truncated(self) -> bool:
        return not self.complete

    @property
    def unread_bytes(self) -> int:
        return max(0, self.file_size - self.end_of_data) if not self.complete else 0

    @property
    def unread_s(self) -> float:
        """Seconds of messages the file announces but does not hold (from a cut chunk's header)."""
        if self.partial_chunk_end_time is None:
            return 0.0
        read_until = self.last_log_time if self.last_log_time is not None else self.partial_chunk_start_time
        return max(0.0, (self.partial_chunk_end_time - max(read_until, self.partial_chunk_start_time or 0)) * 1e-9)


def _string(buf, pos: int) -> tuple[str, int]:
    n = _U32.unpack_from(buf, pos)[0]
    pos += 4
    return bytes(buf[pos:pos + n]).decode("utf-8", "replace"), pos + n


def _bytes32(buf, pos: int) -> tuple[bytes, int]:
    n = _U32.unpack_from(buf, pos)[0]
    pos += 4
    return bytes(buf[pos:pos + n]), pos + n


def _str_map(buf, pos: int) -> tuple[dict, int]:
    n = _U32.unpack_from(buf, pos)[0]
    pos += 4
    end = pos + n
    out = {}
    while pos < end:
        k, pos = _string(buf, pos)
        v, pos = _string(buf, pos)
        out[k] = v
    return out, end


def parse_schema(body) -> SchemaRec:
    sid = _U16.unpack_from(body, 0)[0]
    name, p = _string(body, 2)
    enc, p = _string(body, p)
    data, _ = _bytes32(body, p)
    return SchemaRec(sid, name, enc, data)


def parse_channel(body) -> ChannelRec:
    cid, sid = struct.unpack_from("<HH", body, 0)
    topic, p = _string(body, 4)
    enc, p = _string(body, p)
    meta, _ = _str_map(body, p)
    return ChannelRec(cid, sid, topic, enc, meta)


def parse_metadata(body) -> tuple[str, dict]:
    name, p = _string(body, 0)
    meta, _ = _str_map(body, p)
    return name, meta


def parse_statistics(body) -> dict:
    (count,) = _U64.unpack_from(body, 0)
    schema_count, channel_count, attachment_count, metadata_count, chunk_count = struct.unpack_from("<HIIII", body, 8)
    start, end = struct.unpack_from("<QQ", body, 26)
    n = _U32.unpack_from(body, 42)[0]
    counts = {}
    p = 46
    while p < 46 + n:
        cid, c = struct.unpack_from("<HQ", body, p)
        counts[cid] = c
        p += 10
    return {"message_count": count, "schema_count": schema_count, "channel_count": channel_count,
            "attachment_count": attachment_count, "metadata_count": metadata_count, "chunk_count": chunk_count,
            "message_start_time": start, "message_end_time": end, "channel_message_counts": counts}


def _decompress(compression: str, data: bytes, size: int, partial: bool) -> bytes:
    if compression == "":
        return bytes(data)
    if compression == "zstd":
        import zstandard
        if partial:
            return zstandard.ZstdDecompressor().decompressobj().decompress(bytes(data))
        return zstandard.ZstdDecompressor().decompress(bytes(data), max_output_size=size)
    if compression == "lz4":
        import lz4.frame
        if partial:
            d = lz4.frame.LZ4FrameDecompressor()
            try:
                return d.decompress(bytes(data))
            except RuntimeError:
                return b""
        return lz4.frame.decompress(bytes(data))
    raise McapFormatError(f"unsupported chunk compression {compression!r}")


class McapScanner:
    """Scan one MCAP file front to back. Use :meth:`batches` (or :meth:`messages`) once."""

    def __init__(self, path: str | os.PathLike, *, read_summary: bool = True, verify_crc: bool = True):
        self.path = os.fspath(path)
        self.schemas: dict[int, SchemaRec] = {}
        self.channels: dict[int, ChannelRec] = {}
        self.metadata: list[tuple[str, dict]] = []
        self.profile = ""
        self.library = ""
        self.report = ScanReport()
        self.verify_crc = verify_crc
        self._f: BinaryIO = open(self.path, "rb")
        try:
            self.report.file_size = os.fstat(self._f.fileno()).st_size
            magic = self._f.read(8)
            if magic != MAGIC:
                raise McapFormatError(f"{self.path}: not an MCAP file (no MCAP magic at the start)")
            if read_summary:
                self._read_summary()
            self._f.seek(8)
        except BaseException:
            self._f.close()
            raise

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> "McapScanner":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- summary (only for complete files; optional) -----------------------------------------
    def _read_summary(self) -> None:
        size = self.report.file_size
        tail = 9 + 20 + 8
        if size < 8 + tail:
            return
        self._f.seek(size - tail)
        data = self._f.read(tail)
        if data[-8:] != MAGIC or data[0] != OP_FOOTER:
            return
        summary_start, _, _ = struct.unpack_from("<QQI", data, 9)
        if summary_start == 0 or summary_start >= size - tail:
            return
        self._f.seek(summary_start)
        blob = self._f.read(size - tail - summary_start)
        pos = 0
        while pos + 9 <= len(blob):
            op, ln = _REC.unpack_from(blob, pos)
            body = memoryview(blob)[pos + 9:pos + 9 + ln]
            if op == OP_STATISTICS:
                self.report.statistics = parse_statistics(body)
            elif op == OP_CHANNEL:
                ch = parse_channel(body)
                self.channels.setdefault(ch.id, ch)
            elif op == OP_SCHEMA:
                sc = parse_schema(body)
                self.schemas.setdefault(sc.id, sc)
            pos += 9 + ln
        self.report.summary_read = True

    # ---- records -------------------------------------------------------------------------------
    def _add_schema(self, sc: SchemaRec) -> None:
        if sc.id != 0:
            self.schemas[sc.id] = sc

    def _add_channel(self, ch: ChannelRec) -> None:
        self.channels[ch.id] = ch

    def _walk(self, buf: bytes, in_chunk: bool) -> tuple[Batch, int]:
        """Messages of a decompressed chunk (or run of top-level records); returns (batch, bytes used)."""
        cids, logs, pubs, offs, lens = [], [], [], [], []
        pos, end = 0, len(buf)
        unpack_msg, unpack_rec = _MSG.unpack_from, _REC.unpack_from
        while pos + 9 <= end:
            if buf[pos] == OP_MESSAGE and pos + 31 <= end:
                _, ln, cid, _, lt, pt = unpack_msg(buf, pos)
                nxt = pos + 9 + ln
                if nxt > end:
                    break
                cids.append(cid)
                logs.append(lt)
                pubs.append(pt)
                offs.append(pos + 31)
                lens.append(ln - _MSG_HEAD)
                pos = nxt
                continue
            op, ln = unpack_rec(buf, pos)
            nxt = pos + 9 + ln
            if nxt > end:
                break
            body = memoryview(buf)[pos + 9:nxt]
            if op == OP_SCHEMA:
                self._add_schema(parse_schema(body))
            elif op == OP_CHANNEL:
                self._add_channel(parse_channel(body))
            pos = nxt
        batch = Batch(buf, np.array(cids, dtype=np.uint16), np.array(logs, dtype=np.int64),
                      np.array(pubs, dtype=np.int64), np.array(offs, dtype=np.int64), np.array(lens, dtype=np.int64))
        return batch, pos

    def _note(self, batch: Batch) -> None:
        if len(batch):
            r = self.report
            r.messages += len(batch)
            lo, hi = int(batch.log_time.min()), int(batch.log_time.max())
            r.first_log_time = lo if r.first_log_time is None else min(r.first_log_time, lo)
            r.last_log_time = hi if r.last_log_time is None else max(r.last_log_time, hi)

    def batches(self) -> Iterator[Batch]:
        """Every complete message of the file, a batch per chunk, in file order."""
        f, r = self._f, self.report
        pos = 8
        f.seek(pos)
        top = bytearray()   # pending top-level message records, re-walked as one batch
        while True:
            head = f.read(9)
            if len(head) < 9:
                if head:
                    r.partial_record_opcode = head[0]
                break
            op, ln = _REC.unpack(head)
            if op == OP_FOOTER:
                rest = f.read(ln + 8)
                if len(rest) == ln + 8 and rest[-8:] == MAGIC:
                    r.complete = True
                    r.end_of_data = pos + 9 + ln + 8
                else:
                    r.partial_record_opcode = op
                break
            remaining = r.file_size - (pos + 9)
            body = f.read(ln if ln <= remaining else max(remaining, 0))
            if len(body) < ln:
                r.partial_record_opcode = op
                if op == OP_CHUNK:
                    batch = self._partial_chunk(body)
                    if batch is not None and len(batch):
                        self._note(batch)
                        yield batch
                break
            if op == OP_MESSAGE:
                top += head
                top += body
                if len(top) >= TOPLEVEL_BATCH_BYTES:
                    batch, _ = self._walk(bytes(top), False)
                    top = bytearray()
                    self._note(batch)
                    yield batch
            else:
                if top:
                    batch, _ = self._walk(bytes(top), False)
                    top = bytearray()
                    self._note(batch)
                    yield batch
                if op == OP_CHUNK:
                    batch = self._chunk(body)
                    r.chunks += 1
                    self._note(batch)
                    if len(batch):
                        yield batch
                elif op == OP_SCHEMA:
                    self._add_schema(parse_schema(body))
                elif op == OP_CHANNEL:
                    self._add_channel(parse_channel(body))
                elif op == OP_METADATA:
                    self.metadata.append(parse_metadata(body))
                elif op == OP_HEADER:
                    self.profile, p = _string(body, 0)
                    self.library, _ = _string(body, p)
                elif op == OP_STATISTICS:
                    r.statistics = parse_statistics(body)
            pos += 9 + ln
            r.end_of_data = pos
        if top:
            batch, _ = self._walk(bytes(top), False)
            self._note(batch)
            yield batch

    def _chunk_fields(self, body) -> tuple[int, int, int, int, str, int, int]:
        start, end, usize, crc = _CHUNK_HEAD.unpack_from(body, 0)
        comp, p = _string(body, 28)
        (rlen,) = _U64.unpack_from(body, p)
        return start, end, usize, crc, comp, p + 8, rlen

    def _chunk(self, body: bytes) -> Batch:
        start, end, usize, crc, comp, p, rlen = self._chunk_fields(body)
        data = _decompress(comp, memoryview(body)[p:p + rlen], usize, partial=False)
        if self.verify_crc and crc and zlib.crc32(data) != crc:
            self.report.crc_errors += 1
        batch, _ = self._walk(data, True)
        return batch

    def _partial_chunk(self, body: bytes) -> Batch | None:
        if len(body) < 28 + 4:
            return None
        start, end, usize, crc = _CHUNK_HEAD.unpack_from(body, 0)
        self.report.partial_chunk_start_time, self.report.partial_chunk_end_time = start, end
        try:
            comp, p = _string(body, 28)
            if p + 8 > len(body):
                return None
            data = _decompress(comp, memoryview(body)[p + 8:], usize, partial=True)
        except Exception:  # a cut compressed frame: nothing usable
            return None
        batch, _ = self._walk(data, True)
        self.report.partial_chunk_messages = len(batch)
        return batch

    def messages(self) -> Iterator[tuple[ChannelRec, int, int, bytes]]:
        """(channel, log_time, publish_time, data) of every complete message, in file order."""
        for batch in self.batches():
            buf = batch.buffer
            for cid, lt, pt, o, n in zip(batch.channel_id.tolist(), batch.log_time.tolist(),
                                         batch.publish_time.tolist(), batch.offset.tolist(), batch.length.tolist()):
                yield self.channels[cid], lt, pt, buf[o:o + n]
