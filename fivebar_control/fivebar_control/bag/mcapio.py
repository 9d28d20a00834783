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

A damaged file (bit flips, swapped or foreign bytes) never raises past :class:`McapFormatError` for
a file that is not MCAP at all: a chunk whose CRC fails, whose size does not match or that does not
decompress is excluded as a whole (its messages are never used) and listed in
:attr:`ScanReport.damage` with its time range; so are records that do not parse, a summary whose CRC
fails (the scan then works without it), messages on channels the file never defines, and bytes after
the closing magic.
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
#: Opcodes of the MCAP specification (0x0A attachment index, 0x0D metadata index, 0x0E summary offset).
KNOWN_OPCODES = frozenset(range(0x01, 0x10))
#: Opcodes from 0x80 on are private to applications and skipped (MCAP specification).
FIRST_PRIVATE_OPCODE = 0x80

_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<BQHIQQ")      # opcode, length, channel id, sequence, log time, publish time
_MSG_HEAD = 2 + 4 + 8 + 8
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_CHUNK_HEAD = struct.Struct("<QQQI")  # start, end, uncompressed size, crc
#: Top-level (unchunked) messages are batched up to this many bytes.
TOPLEVEL_BATCH_BYTES = 1 << 20


class McapFormatError(ValueError):
    """Not an MCAP file."""


class RecordError(ValueError):
    """One record that cannot be used (a bad CRC, a chunk that does not decompress, a body that does
    not parse); the scan goes on and reports it as :class:`Damage`."""


@dataclasses.dataclass(frozen=True)
class Damage:
    """A part of the file that was found damaged and not used."""

    offset: int                    # file offset of the record
    record: str                    # 'chunk', 'channel', 'summary', ...
    reason: str
    start_time: int | None = None  # a chunk's announced message time range [ns]
    end_time: int | None = None

    @property
    def seconds(self) -> float:
        """Seconds of messages the excluded chunk announced (0 for other records)."""
        if self.start_time is None or self.end_time is None:
            return 0.0
        return max(0.0, (self.end_time - self.start_time) * 1e-9)

    def describe(self) -> str:
        span = f", {self.seconds:.3f} s of messages excluded" if self.start_time is not None else ""
        return f"{self.record} at byte {self.offset}: {self.reason}{span}"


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
    statistics: dict | None = None           # from the Statistics record, if read
    damage: list = dataclasses.field(default_factory=list)   # [Damage]: parts not used
    trailing_bytes: int = 0                  # bytes after the closing magic
    orphan_messages: int = 0                 # messages on a channel the file does not define

    @property
    def announced_messages(self) -> int | None:
        """The message count of the summary's Statistics record (None without one)."""
        return self.statistics["message_count"] if self.statistics else None

    @property
    def damaged(self) -> bool:
        """Something in the file was not used (see :meth:`problems`)."""
        return bool(self.problems())

    def problems(self) -> list[str]:
        """One line per damage found: excluded records, trailing bytes, orphans, missing messages."""
        out = [d.describe() for d in self.damage]
        if self.trailing_bytes:
            out.append(f"{self.trailing_bytes} bytes after the closing magic (not MCAP, ignored)")
        if self.orphan_messages:
            out.append(f"{self.orphan_messages} messages on channels the file does not define (not used)")
        announced = self.announced_messages
        if self.complete and announced is not None and announced != self.messages + self.orphan_messages:
            out.append(f"the summary announces {announced} messages, {self.messages + self.orphan_messages} "
                       f"were read")
        return out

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
    """A chunk's records; ``partial``: a cut frame, decoded as far as its bytes go. Raises RecordError."""
    if compression == "":
        return bytes(data)
    if compression == "zstd":
        import zstandard
        try:
            if partial:
                return zstandard.ZstdDecompressor().decompressobj().decompress(bytes(data))
            return zstandard.ZstdDecompressor().decompress(bytes(data), max_output_size=size)
        except (zstandard.ZstdError, MemoryError) as exc:
            raise RecordError(f"zstd data does not decompress ({exc})") from None
    if compression == "lz4":
        import lz4.frame
        try:
            if partial:
                return lz4.frame.LZ4FrameDecompressor().decompress(bytes(data))
            return lz4.frame.decompress(bytes(data))
        except (RuntimeError, MemoryError) as exc:
            raise RecordError(f"lz4 data does not decompress ({exc})") from None
    raise RecordError(f"unsupported chunk compression {compression[:40]!r}")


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
        if not os.path.isfile(self.path):   # a FIFO or a device would block or never end
            raise McapFormatError(f"{self.path}: not a regular file")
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
        summary_start, _, summary_crc = struct.unpack_from("<QQI", data, 9)
        if summary_start == 0:
            return
        if not 8 <= summary_start < size - tail:
            self._damage(size - tail, "footer", f"summary offset {summary_start} is outside the file")
            return
        self._f.seek(summary_start)
        blob = self._f.read(size - tail - summary_start)
        if summary_crc and zlib.crc32(data[:-12], zlib.crc32(blob)) != summary_crc:
            self._damage(summary_start, "summary", "CRC mismatch (the summary is not used)")
            return
        channels, schemas = {}, {}
        try:
            pos = 0
            while pos + 9 <= len(blob):
                op, ln = _REC.unpack_from(blob, pos)
                body = memoryview(blob)[pos + 9:pos + 9 + ln]
                if op == OP_STATISTICS:
                    self.report.statistics = parse_statistics(body)
                elif op == OP_CHANNEL:
                    ch = parse_channel(body)
                    channels.setdefault(ch.id, ch)
                elif op == OP_SCHEMA:
                    sc = parse_schema(body)
                    schemas.setdefault(sc.id, sc)
                pos += 9 + ln
        except (struct.error, ValueError) as exc:
            self.report.statistics = None
            self._damage(summary_start, "summary", f"does not parse ({exc}; the summary is not used)")
            return
        self.channels.update(channels)
        self.schemas.update(schemas)
        self.report.summary_read = True

    # ---- records -------------------------------------------------------------------------------
    def _damage(self, offset: int, record: str, reason: str, start: int | None = None,
                end: int | None = None) -> None:
        self.report.damage.append(Damage(offset, record, reason, start, end))

    def _record(self, op: int, body, offset: int) -> None:
        """A schema, channel, metadata, header or statistics record (others are skipped)."""
        try:
            if op == OP_SCHEMA:
                sc = parse_schema(body)
                if sc.id != 0:
                    self.schemas[sc.id] = sc
            elif op == OP_CHANNEL:
                ch = parse_channel(body)
                self.channels[ch.id] = ch
            elif op == OP_METADATA:
                self.metadata.append(parse_metadata(body))
            elif op == OP_HEADER:
                self.profile, p = _string(body, 0)
                self.library, _ = _string(body, p)
            elif op == OP_STATISTICS:
                self.report.statistics = parse_statistics(body)
            elif op not in KNOWN_OPCODES and op < FIRST_PRIVATE_OPCODE:
                self._damage(offset, "record", f"unknown opcode 0x{op:02x} ({len(body)} bytes skipped)")
        except (struct.error, ValueError) as exc:
            self._damage(offset, _RECORD_NAMES.get(op, "record"), f"does not parse ({exc})")

    def _walk(self, buf: bytes, offset: int) -> Batch:
        """Messages of a decompressed chunk (or run of top-level records) that starts at file ``offset``."""
        cids, logs, pubs, offs, lens = [], [], [], [], []
        pos, end = 0, len(buf)
        unpack_msg, unpack_rec = _MSG.unpack_from, _REC.unpack_from
        while pos + 9 <= end:
            if buf[pos] == OP_MESSAGE and pos + 31 <= end:
                _, ln, cid, _, lt, pt = unpack_msg(buf, pos)
                nxt = pos + 9 + ln
                if nxt > end or ln < _MSG_HEAD:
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
            self._record(op, memoryview(buf)[pos + 9:nxt], offset)
            pos = nxt
        if pos != end:
            self._damage(offset, "chunk", f"its records end {end - pos} bytes before the data does "
                                          f"(a record is cut)")
        return Batch(buf, np.array(cids, dtype=np.uint16), np.array(logs, dtype=np.int64),
                     np.array(pubs, dtype=np.int64), np.array(offs, dtype=np.int64), np.array(lens, dtype=np.int64))

    def _note(self, batch: Batch) -> Batch:
        """``batch`` without messages on unknown channels (counted as orphans), counted."""
        if len(batch):
            known = np.isin(batch.channel_id, np.fromiter(self.channels, dtype=np.uint16, count=len(self.channels)))
            if not known.all():
                self.report.orphan_messages += int(np.count_nonzero(~known))
                batch = Batch(batch.buffer, batch.channel_id[known], batch.log_time[known],
                              batch.publish_time[known], batch.offset[known], batch.length[known])
        if len(batch):
            r = self.report
            r.messages += len(batch)
            lo, hi = int(batch.log_time.min()), int(batch.log_time.max())
            r.first_log_time = lo if r.first_log_time is None else min(r.first_log_time, lo)
            r.last_log_time = hi if r.last_log_time is None else max(r.last_log_time, hi)
        return batch

    def batches(self) -> Iterator[Batch]:
        """Every usable message of the file, a batch per chunk, in file order."""
        f, r = self._f, self.report
        pos = 8
        f.seek(pos)
        top = bytearray()   # pending top-level message records, re-walked as one batch
        top_start = pos
        while True:
            head = f.read(9)
            if len(head) < 9:
                if head:
                    r.partial_record_opcode = head[0]
                break
            op, ln = _REC.unpack(head)
            if op == OP_FOOTER:
                rest = f.read(ln + 8) if ln <= r.file_size else b""
                if len(rest) == ln + 8 and rest[-8:] == MAGIC:
                    r.complete = True
                    r.end_of_data = pos + 9 + ln + 8
                    r.trailing_bytes = r.file_size - r.end_of_data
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
                        batch = self._note(batch)
                        if len(batch):
                            yield batch
                break
            if op == OP_MESSAGE:
                if not top:
                    top_start = pos
                top += head
                top += body
                if len(top) >= TOPLEVEL_BATCH_BYTES:
                    batch = self._note(self._walk(bytes(top), top_start))
                    top = bytearray()
                    if len(batch):
                        yield batch
            else:
                if top:
                    batch = self._note(self._walk(bytes(top), top_start))
                    top = bytearray()
                    if len(batch):
                        yield batch
                if op == OP_CHUNK:
                    r.chunks += 1
                    batch = self._chunk(body, pos)
                    if batch is not None:
                        batch = self._note(batch)
                        if len(batch):
                            yield batch
                else:
                    self._record(op, body, pos)
            pos += 9 + ln
            r.end_of_data = pos
        if top:
            batch = self._note(self._walk(bytes(top), top_start))
            if len(batch):
                yield batch

    def _chunk(self, body: bytes, offset: int) -> Batch | None:
        """The messages of a complete chunk, or None (damage reported) if it cannot be trusted."""
        try:
            start, end, usize, crc = _CHUNK_HEAD.unpack_from(body, 0)
            comp, p = _string(body, 28)
            (rlen,) = _U64.unpack_from(body, p)
        except struct.error:
            self._damage(offset, "chunk", "its header does not parse")
            return None
        try:
            if p + 8 + rlen > len(body):
                raise RecordError(f"its records ({rlen} bytes) overrun the chunk ({len(body)} bytes)")
            data = _decompress(comp, memoryview(body)[p + 8:p + 8 + rlen], usize, partial=False)
            if len(data) != usize:
                raise RecordError(f"{len(data)} bytes decompressed, the header announces {usize}")
            if self.verify_crc and crc and zlib.crc32(data) != crc:
                raise RecordError("CRC mismatch")
        except RecordError as exc:
            self._damage(offset, "chunk", str(exc), start, end)
            return None
        return self._walk(data, offset)

    def _partial_chunk(self, body: bytes) -> Batch | None:
        """The complete messages of the chunk the file is cut in (no CRC to check: it is cut)."""
        if len(body) < 28 + 4:
            return None
        start, end, usize, crc = _CHUNK_HEAD.unpack_from(body, 0)
        self.report.partial_chunk_start_time, self.report.partial_chunk_end_time = start, end
        comp, p = _string(body, 28)
        if p + 8 > len(body):
            return None
        try:
            data = _decompress(comp, memoryview(body)[p + 8:], usize, partial=True)
        except RecordError:   # a cut compressed frame that gives nothing: the unread seconds say it
            return None
        pos = len(self.report.damage)
        batch = self._walk(data, self.report.end_of_data)
        del self.report.damage[pos:]   # the cut record at its end is the truncation, not damage
        self.report.partial_chunk_messages = len(batch)
        return batch

    def messages(self) -> Iterator[tuple[ChannelRec, int, int, bytes]]:
        """(channel, log_time, publish_time, data) of every usable message, in file order."""
        for batch in self.batches():
            buf = batch.buffer
            for cid, lt, pt, o, n in zip(batch.channel_id.tolist(), batch.log_time.tolist(),
                                         batch.publish_time.tolist(), batch.offset.tolist(), batch.length.tolist()):
                yield self.channels[cid], lt, pt, buf[o:o + n]


_RECORD_NAMES = {OP_HEADER: "header", OP_SCHEMA: "schema", OP_CHANNEL: "channel", OP_METADATA: "metadata",
                 OP_STATISTICS: "statistics", OP_CHUNK: "chunk", OP_MESSAGE: "message"}
