"""Read an MCAP file record by record and go on past damage.

mcap's own ``StreamReader`` stops at the first record it cannot read, so one garbled stretch
a third of the way in loses everything after it, although the later chunks are whole. MCAP
records are ``opcode (1 byte) + length (uint64) + body``, and a chunk carries the CRC-32 of its
uncompressed records. :class:`RecoveringReader` therefore walks the file record by record and,
where a record does not read (unknown opcode, a length past the end, a chunk whose CRC or
compression fails), scans forward for the next byte offset at which a whole chunk reads and
its CRC agrees, and goes on from there. Each stretch it could not read is handed out in the
record stream as a :class:`Gap`, so a caller knows what came before and after it.

Only a chunk that passes every check is ever used after a resynchronisation: its layout
(compression name, the length fields that must add up to the record's length, the
uncompressed size) and then its CRC. Damage can lose data, never invent it.
"""

from __future__ import annotations

import mmap
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"
_HEAD = struct.Struct("<BQ")  # opcode, body length
_CHUNK_FIXED = struct.Struct("<QQQII")  # start time, end time, uncompressed size, crc, len(name)
_U64 = struct.Struct("<Q")
_MESSAGE_FIXED = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_FOOTER_BODY = 20  # summary start (8), summary offset start (8), summary crc (4)
_MAX_UNCOMPRESSED = 1 << 32  # a damaged size field must not make us allocate gigabytes

_READERS = {
    Opcode.HEADER: Header.read,
    Opcode.FOOTER: Footer.read,
    Opcode.SCHEMA: Schema.read,
    Opcode.CHANNEL: Channel.read,
    Opcode.MESSAGE_INDEX: MessageIndex.read,
    Opcode.CHUNK_INDEX: ChunkIndex.read,
    Opcode.ATTACHMENT: Attachment.read,
    Opcode.ATTACHMENT_INDEX: AttachmentIndex.read,
    Opcode.STATISTICS: Statistics.read,
    Opcode.METADATA: Metadata.read,
    Opcode.METADATA_INDEX: MetadataIndex.read,
    Opcode.SUMMARY_OFFSET: SummaryOffset.read,
    Opcode.DATA_END: DataEnd.read,
}
# Index records only help a seeking reader; a sequential one has no use for them.
_INTERNAL = (MessageIndex, ChunkIndex, MetadataIndex, AttachmentIndex, SummaryOffset)


@dataclass(frozen=True)
class Gap:
    """Bytes ``offset`` to ``end`` of the file could not be read (``end``: the file size
    when nothing after ``offset`` could be). ``reason`` says what was met at ``offset``."""

    offset: int
    end: int
    reason: str
    cut_off: bool = False  # the file ends inside a record (a killed writer, a cut copy)

    @property
    def length(self) -> int:
        """Bytes skipped."""
        return self.end - self.offset


def _decompress(compression: bytes, data: bytes, size: int) -> bytes:
    if compression == b"":
        return data
    if compression == b"zstd":
        import zstandard

        return zstandard.decompress(data, max_output_size=size)
    import lz4.frame

    return lz4.frame.decompress(data)


def _chunk_records(buf, start: int, end: int) -> list[McapRecord] | None:
    """The records of the chunk whose body is ``buf[start:end]``, or None where anything
    about it fails to check out (layout, compression, size, CRC, inner records)."""
    n = end - start
    fixed = _CHUNK_FIXED.size
    if n < fixed + 8:
        return None
    t0, t1, size, crc, name_len = _CHUNK_FIXED.unpack_from(buf, start)
    if name_len not in (0, 3, 4) or t0 > t1 or size > _MAX_UNCOMPRESSED:
        return None
    compression = bytes(buf[start + fixed : start + fixed + name_len])
    if compression not in (b"", b"zstd", b"lz4"):
        return None
    data_at = start + fixed + name_len + 8
    (data_len,) = _U64.unpack_from(buf, data_at - 8)
    if data_at + data_len != end or (compression == b"" and data_len != size):
        return None
    try:
        raw = _decompress(compression, bytes(buf[data_at:end]), size)
    except Exception:  # noqa: BLE001 - any codec failure means: not a readable chunk
        return None
    if len(raw) != size or (crc != 0 and zlib.crc32(raw) != crc):
        return None
    return _inner_records(raw)


def _inner_records(raw: bytes) -> list[McapRecord] | None:
    """A chunk's records; None unless they fill it exactly."""
    records: list[McapRecord] = []
    pos = 0
    while pos < len(raw):
        if len(raw) - pos < _HEAD.size:
            return None
        op, length = _HEAD.unpack_from(raw, pos)
        body, end = pos + _HEAD.size, pos + _HEAD.size + length
        if end > len(raw):
            return None
        if op == Opcode.MESSAGE:
            # Parsed here rather than by Message.read: a chunk holds thousands, and going
            # through a stream per message costs several times the decompression.
            if length < _MESSAGE_FIXED.size:
                return None
            channel, sequence, log_time, publish_time = _MESSAGE_FIXED.unpack_from(raw, body)
            data = raw[body + _MESSAGE_FIXED.size : end]
            records.append(
                Message(
                    channel_id=channel,
                    log_time=log_time,
                    data=data,
                    publish_time=publish_time,
                    sequence=sequence,
                )
            )
            pos = end
            continue
        stream = ReadDataStream(BytesIO(raw[body:end]))
        try:
            if op == Opcode.CHANNEL:
                records.append(Channel.read(stream))
            elif op == Opcode.SCHEMA:
                records.append(Schema.read(stream))
        except Exception:  # noqa: BLE001 - a record that does not parse: the chunk is bad
            return None
        pos = end
    return records


def is_closed(path: str | Path) -> bool:
    """Whether the MCAP file ends with a footer record and the closing magic: what a writer's
    ``finish()`` leaves and a killed one never does."""
    with open(path, "rb") as f:
        f.seek(0, 2)
        size = f.tell()
        tail = _HEAD.size + _FOOTER_BODY + len(MAGIC)
        if size < len(MAGIC) + tail:
            return False
        f.seek(size - tail)
        data = f.read(tail)
    op, length = _HEAD.unpack_from(data, 0)
    return data[-len(MAGIC) :] == MAGIC and op == Opcode.FOOTER and length == _FOOTER_BODY


class RecoveringReader:
    """Sequential MCAP reader that resynchronises on the next intact chunk after damage.

    :meth:`records` yields the file's records in order, the records inside chunks instead
    of the chunks (as ``StreamReader`` does), and a :class:`Gap` where bytes were skipped.
    Index records are left out. After a full pass, ``chunks`` counts the chunks read,
    ``footer`` is the footer record where one was reached and ``closed`` says whether the
    closing magic followed it.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.chunks = 0
        self.footer: Footer | None = None
        self.closed = False  # the footer and the closing magic were read

    def records(self) -> Iterator[McapRecord | Gap]:
        """Every readable record in file order, with a :class:`Gap` for each unreadable
        stretch. Raises ValueError if the file does not start with the MCAP magic."""
        with open(self.path, "rb") as f:
            size = f.seek(0, 2)
            if size < len(MAGIC):
                raise ValueError(f"{self.path}: not an MCAP file (only {size} bytes)")
            buf = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            if buf[: len(MAGIC)] != MAGIC:
                raise ValueError(f"{self.path}: not an MCAP file")
            yield from self._walk(buf, size)
        finally:
            buf.close()

    def _walk(self, buf, size: int) -> Iterator[McapRecord | Gap]:
        pos = anchor = len(MAGIC)  # anchor: the end of the last record we can trust
        while pos < size:
            got, reason, cut = self._record_at(buf, pos, size)
            if got is None:
                # Search from the last trusted byte: a damaged length field before ``pos``
                # may have made the walk jump over an intact chunk.
                found = self._next_chunk(buf, anchor, size)
                if found is None:
                    yield Gap(pos, size, reason, cut)
                    return
                start, end, records = found
                yield Gap(pos if start > pos else anchor, start, reason, False)
                got, pos = records, end
            else:
                pos = got[1]
                got = got[0]
            anchor = pos
            for record in got:
                if isinstance(record, Footer):
                    self.footer = record
                    self.closed = buf[pos : pos + len(MAGIC)] == MAGIC
                    yield record
                    return  # the closing magic follows; nothing after it is ours to read
                if not isinstance(record, _INTERNAL):
                    yield record

    def _record_at(self, buf, pos: int, size: int):
        """((records, end), "", False) for the record at ``pos``, or (None, reason, cut_off)."""
        if size - pos < _HEAD.size:
            return None, "the file ends inside a record", True
        op, length = _HEAD.unpack_from(buf, pos)
        body, end = pos + _HEAD.size, pos + _HEAD.size + length
        if op not in _READERS and op not in (Opcode.CHUNK, Opcode.MESSAGE):
            return None, f"no MCAP record at byte {pos} (opcode 0x{op:02x})", False
        if end > size:
            return None, "the file ends inside a record", True
        if op == Opcode.CHUNK:
            records = _chunk_records(buf, body, end)
            if records is None:
                return None, f"a damaged chunk at byte {pos}", False
            self.chunks += 1
            return (records, end), "", False
        stream = ReadDataStream(BytesIO(buf[body:end]))
        try:
            if op == Opcode.MESSAGE:
                record = Message.read(stream, length)
            else:
                record = _READERS[op](stream)
        except Exception:  # noqa: BLE001 - a body that does not parse is damage
            return None, f"an unreadable record at byte {pos}", False
        if stream.count > length:
            return None, f"an unreadable record at byte {pos}", False
        return ([record], end), "", False

    def _next_chunk(self, buf, start: int, size: int):
        """(start, end, records) of the first whole chunk at or after ``start``, or None."""
        chunk = bytes([Opcode.CHUNK])
        p = start
        while True:
            p = buf.find(chunk, p, size - _HEAD.size)
            if p < 0:
                return None
            (length,) = _U64.unpack_from(buf, p + 1)
            end = p + _HEAD.size + length
            if end <= size:
                records = _chunk_records(buf, p + _HEAD.size, end)
                if records is not None:
                    self.chunks += 1
                    return p, end, records
            p += 1
