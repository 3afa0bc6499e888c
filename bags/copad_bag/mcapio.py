"""Bounded, strict reading of the mcap record format (https://mcap.dev/spec), own code.

Used where a bag comes from outside: :class:`copad_bag.reader.Bag` checks an mcap file's summary
with :func:`read_summary` before rosbags opens it and reads the messages itself
(:func:`iter_messages`, bounded decompression), and ``copad-bag repair`` scans a damaged file
record by record (:func:`scan`). Every error is a :class:`McapError` (a :class:`BagError`) that
names the file, the byte offset and the reason, never a traceback; a file without a footer /
summary (a crashed recorder, a cut copy) is an :class:`IncompleteBag` whose message names the fix.

Caps (documented in the README's "Bounded resources" table): one chunk decompresses to at most
:data:`MAX_CHUNK_BYTES`; the summary section and any other single record are at most
:data:`MAX_RECORD_BYTES`; strings at most :data:`MAX_STRING_BYTES`. A claimed length beyond the
file or over a cap is refused before anything is allocated for it.
"""
from __future__ import annotations

import heapq
import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path, PurePath

from .bagio import BagError

MAGIC = b'\x89MCAP0\r\n'
MAX_CHUNK_BYTES = 64 << 20       # decompressed size of one chunk
MAX_RECORD_BYTES = 64 << 20      # summary section / any non-chunk record
MAX_STRING_BYTES = 16 << 20      # one string / schema definition / metadata value

OP = dict(header=0x01, footer=0x02, schema=0x03, channel=0x04, message=0x05, chunk=0x06,
          message_index=0x07, chunk_index=0x08, attachment=0x09, attachment_index=0x0A,
          statistics=0x0B, metadata=0x0C, metadata_index=0x0D, summary_offset=0x0E,
          data_end=0x0F)
OP_NAME = {v: k for k, v in OP.items()}
COMPRESSIONS = ('', 'zstd', 'lz4')
FOOTER_BYTES = 9 + 20 + len(MAGIC)      # footer record + closing magic


class McapError(BagError):
    """The file is not a valid mcap where it was read: names file, offset and reason."""

    def __init__(self, path, offset, reason):
        self.path, self.offset, self.reason = str(path), offset, reason
        where = f'offset {offset}: ' if offset is not None else ''
        super().__init__(f'{path}: {where}{reason}')


class IncompleteBag(BagError):
    """A bag without its closing part (summary / footer / metadata.yaml); the message says how to
    repair it."""

    def __init__(self, path, reason):
        self.path, self.reason = str(path), reason
        super().__init__(f'{path}: incomplete bag ({reason}): a crashed or interrupted recording '
                         f'or a cut copy; recover its intact chunks with: copad-bag repair {path}')


class _Cursor:
    """Little-endian reads over ``buf[pos:end]``; ``base`` is the file offset of ``buf[0]`` (or
    None inside decompressed chunk data, then ``where`` says where)."""
    __slots__ = ('buf', 'pos', 'end', 'base', 'path', 'what')

    def __init__(self, buf, path, what, base=0, pos=0, end=None):
        self.buf, self.path, self.what, self.base = memoryview(buf), path, what, base
        self.pos, self.end = pos, len(buf) if end is None else end

    def fail(self, reason, pos=None):
        pos = self.pos if pos is None else pos
        raise McapError(self.path, None if self.base is None else self.base + pos,
                        f'{self.what}: {reason}')

    def need(self, n, name):
        if n > self.end - self.pos:
            self.fail(f'{name} needs {n} bytes, only {self.end - self.pos} left in the record')

    def _num(self, fmt, n, name):
        self.need(n, name)
        v = struct.unpack_from(fmt, self.buf, self.pos)[0]
        self.pos += n
        return v

    def u8(self, name):
        return self._num('<B', 1, name)

    def u16(self, name):
        return self._num('<H', 2, name)

    def u32(self, name):
        return self._num('<I', 4, name)

    def u64(self, name):
        return self._num('<Q', 8, name)

    def raw(self, n, name):
        self.need(n, name)
        out = self.buf[self.pos:self.pos + n]
        self.pos += n
        return out

    def bytes32(self, name, cap=MAX_STRING_BYTES):
        start = self.pos
        n = self.u32(f'{name} length')
        if n > cap:
            self.fail(f'{name} claims {n} bytes, over the cap of {cap}', start)
        return self.raw(n, name)

    def string(self, name):
        start = self.pos + 4
        data = self.bytes32(name)
        try:
            return bytes(data).decode('utf-8')
        except UnicodeDecodeError as e:
            self.fail(f'{name} is not UTF-8 text (byte 0x{data[e.start]:02x})', start + e.start)

    def str_map(self, name):
        n = self.u32(f'{name} length')
        self.need(n, name)
        sub = _Cursor(self.buf, self.path, self.what, self.base, self.pos, self.pos + n)
        self.pos += n
        out = {}
        while sub.pos < sub.end:
            k = sub.string(f'{name} key')
            out[k] = sub.string(f'{name}[{k!r}]')
        return out

    def u16_u64_map(self, name):
        n = self.u32(f'{name} length')
        if n % 10:
            self.fail(f'{name} length {n} is not a multiple of 10')
        self.need(n, name)
        out = {}
        for _ in range(n // 10):
            k = self.u16(f'{name} key')
            out[k] = self.u64(f'{name}[{k}]')
        return out


@dataclass
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict


@dataclass
class ChunkIndex:
    message_start_time: int
    message_end_time: int
    chunk_start_offset: int
    chunk_length: int
    compression: str
    compressed_size: int
    uncompressed_size: int
    message_index_offsets: dict = field(default_factory=dict)


@dataclass
class Summary:
    path: str
    size: int
    data_end: int                        # summary start (the end of the data section)
    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    chunks: list = field(default_factory=list)
    statistics: dict | None = None


def parse_schema(c: _Cursor) -> Schema:
    sid = c.u16('schema id')
    name = c.string('schema name')
    enc = c.string('schema encoding')
    at = c.pos + 4
    data = bytes(c.bytes32('schema data', MAX_STRING_BYTES))
    try:
        data.decode('utf-8')          # rosbags reads ros2msg / ros2idl definitions as text
    except UnicodeDecodeError as e:
        c.fail(f'schema {name!r} definition is not UTF-8 text (byte 0x{data[e.start]:02x})',
               at + e.start)
    if sid == 0:
        c.fail('schema id 0 is reserved')
    return Schema(sid, name, enc, data)


def parse_channel(c: _Cursor) -> Channel:
    cid = c.u16('channel id')
    sid = c.u16('schema id')
    topic = c.string('topic')
    enc = c.string('message encoding')
    meta = c.str_map('channel metadata')
    return Channel(cid, sid, topic, enc, meta)


def parse_chunk_index(c: _Cursor) -> ChunkIndex:
    start = c.u64('message start time')
    end = c.u64('message end time')
    off = c.u64('chunk start offset')
    length = c.u64('chunk length')
    offsets = c.u16_u64_map('message index offsets')
    c.u64('message index length')
    comp = c.string('compression')
    csize = c.u64('compressed size')
    usize = c.u64('uncompressed size')
    return ChunkIndex(start, end, off, length, comp, csize, usize, offsets)


def parse_chunk_header(c: _Cursor):
    """-> (start, end, uncompressed_size, crc, compression, compressed memoryview); checks the
    sizes against the record and the caps before anything is decompressed."""
    start = c.u64('message start time')
    end = c.u64('message end time')
    at_size = c.pos
    usize = c.u64('uncompressed size')
    if usize > MAX_CHUNK_BYTES:
        c.fail(f'chunk claims {usize} decompressed bytes, over the cap of {MAX_CHUNK_BYTES}',
               at_size)
    crc = c.u32('uncompressed crc')
    at_comp = c.pos
    comp = c.string('compression')
    if comp not in COMPRESSIONS:
        c.fail(f'unknown chunk compression {comp[:20]!r} (known: none, zstd, lz4)', at_comp)
    at = c.pos
    csize = c.u64('records length')
    if csize > c.end - c.pos:
        c.fail(f'chunk records claim {csize} bytes, only {c.end - c.pos} left in the record', at)
    data = c.raw(csize, 'records')
    return start, end, usize, crc, comp, data


def decompress(data, compression: str, size: int, crc: int, path, offset) -> bytes:
    """Chunk records, decompressed to exactly ``size`` bytes (<= MAX_CHUNK_BYTES) or McapError."""
    def bad(reason):
        raise McapError(path, offset, f'chunk: {reason}')
    if size > MAX_CHUNK_BYTES:
        bad(f'claims {size} decompressed bytes, over the cap of {MAX_CHUNK_BYTES}')
    if compression == '':
        out = bytes(data)
    else:
        try:
            if compression == 'zstd':
                from backports import zstd
                parts, total, rest = [], 0, bytes(data)
                while rest and total <= size:
                    d = zstd.ZstdDecompressor()
                    part = d.decompress(rest, max_length=size + 1 - total)
                    parts.append(part)
                    total += len(part)
                    if not d.eof:
                        break
                    rest = d.unused_data
                out = b''.join(parts)
            elif compression == 'lz4':
                import lz4.frame
                d = lz4.frame.LZ4FrameDecompressor()
                out = d.decompress(bytes(data), max_length=size + 1)
            else:
                bad(f'unknown compression {compression!r}')
        except McapError:
            raise
        except Exception as e:  # noqa: BLE001 - zstd / lz4 raise their own kinds
            bad(f'{compression} data is corrupt ({type(e).__name__}: {e})')
    if len(out) != size:
        bad(f'decompresses to {"more than " if len(out) > size else ""}{len(out)} bytes, '
            f'the chunk claims {size}')
    if crc and zlib.crc32(out) != crc:
        bad('checksum mismatch (the data is damaged)')
    return out


def iter_records(buf, path, what, base=0, start=0, end=None):
    """(opcode, position in buf, body memoryview) of the records in buf[start:end]."""
    c = _Cursor(buf, path, what, base, start, end)
    while c.pos < c.end:
        at = c.pos
        op = c.u8('opcode')
        n = c.u64('record length')
        if n > c.end - c.pos:
            c.fail(f'{OP_NAME.get(op, f"opcode 0x{op:02x}")} record claims {n} bytes, only '
                   f'{c.end - c.pos} left', at)
        body = c.raw(n, 'record')
        yield op, at, body


def _file_size(path) -> int:
    try:
        return os.stat(path).st_size
    except OSError as e:
        raise BagError(f'{path}: cannot read ({e.strerror})') from None


def read_summary(path) -> Summary:
    """Footer + summary section of an mcap file, checked: McapError / IncompleteBag otherwise."""
    path = str(path)
    size = _file_size(path)
    with open(path, 'rb') as f:
        head = f.read(len(MAGIC))
        if head != MAGIC:
            raise McapError(path, 0, 'not an mcap file (its first bytes are not the mcap magic)')
        if size < len(MAGIC) + FOOTER_BYTES:
            raise IncompleteBag(path, f'no footer: the file ends at byte {size}')
        f.seek(size - FOOTER_BYTES)
        tail = f.read(FOOTER_BYTES)
        foot_at = size - FOOTER_BYTES
        if tail[-8:] != MAGIC or tail[0] != OP['footer'] or \
                struct.unpack_from('<Q', tail, 1)[0] != 20:
            raise IncompleteBag(path, f'no footer at the end (the file ends at byte {size})')
        summary_start, _offset_start, crc = struct.unpack_from('<QQI', tail, 9)
        if summary_start == 0:
            raise IncompleteBag(path, 'no summary section (the file is not indexed)')
        if not len(MAGIC) < summary_start <= foot_at:
            raise McapError(path, foot_at, f'footer: summary start {summary_start} is outside '
                                           f'the file (data ends before byte {foot_at})')
        if foot_at - summary_start > MAX_RECORD_BYTES:
            raise McapError(path, summary_start, f'summary section of {foot_at - summary_start} '
                                                 f'bytes, over the cap of {MAX_RECORD_BYTES}')
        f.seek(summary_start)
        buf = f.read(foot_at - summary_start)
        if crc:
            if zlib.crc32(tail[:1 + 8 + 16], zlib.crc32(buf)) != crc:
                raise McapError(path, summary_start, 'summary section: checksum mismatch')
    s = Summary(path, size, summary_start)
    for op, at, body in iter_records(buf, path, 'summary', base=summary_start):
        c = _Cursor(body, path, OP_NAME.get(op, f'record 0x{op:02x}'),
                    summary_start + at + 9)
        if op == OP['schema']:
            sc = parse_schema(c)
            s.schemas[sc.id] = sc
        elif op == OP['channel']:
            ch = parse_channel(c)
            s.channels[ch.id] = ch
        elif op == OP['chunk_index']:
            ci = parse_chunk_index(c)
            if ci.compression not in COMPRESSIONS:
                c.fail(f'unknown chunk compression {ci.compression[:20]!r}')
            if ci.uncompressed_size > MAX_CHUNK_BYTES:
                c.fail(f'chunk claims {ci.uncompressed_size} decompressed bytes, over the cap '
                       f'of {MAX_CHUNK_BYTES}')
            if not (len(MAGIC) <= ci.chunk_start_offset
                    and ci.chunk_start_offset + ci.chunk_length <= summary_start):
                c.fail(f'chunk at {ci.chunk_start_offset} of {ci.chunk_length} bytes lies outside '
                       f'the data section (which ends at {summary_start})')
            if ci.compressed_size > ci.chunk_length:
                c.fail(f'chunk claims {ci.compressed_size} compressed bytes in a record of '
                       f'{ci.chunk_length}')
            s.chunks.append(ci)
        elif op == OP['statistics']:
            count = c.u64('message count')
            s.statistics = {'message_count': count}
    for ch in s.channels.values():
        if ch.schema_id and ch.schema_id not in s.schemas:
            raise McapError(path, summary_start, f'summary: channel {ch.id} ({ch.topic}) names '
                                                 f'schema {ch.schema_id}, which is not there')
    return s


def read_chunk(f, ci: ChunkIndex, path):
    """The decompressed records of the chunk ``ci`` points at (bounded)."""
    f.seek(ci.chunk_start_offset)
    hdr = f.read(9)
    if len(hdr) < 9:
        raise McapError(path, ci.chunk_start_offset, 'chunk index points past the end of the file')
    op, n = hdr[0], struct.unpack_from('<Q', hdr, 1)[0]
    if op != OP['chunk']:
        raise McapError(path, ci.chunk_start_offset, f'chunk index points at a '
                        f'{OP_NAME.get(op, f"0x{op:02x}")} record, not a chunk')
    if n + 9 != ci.chunk_length:
        raise McapError(path, ci.chunk_start_offset, f'chunk record of {n + 9} bytes, its index '
                                                     f'says {ci.chunk_length}')
    body = f.read(n)
    if len(body) != n:
        raise McapError(path, ci.chunk_start_offset, f'chunk claims {n} bytes, only '
                                                     f'{len(body)} left in the file')
    return chunk_records(body, path, ci.chunk_start_offset)


def chunk_records(body, path, offset) -> bytes:
    c = _Cursor(body, path, 'chunk', offset + 9)
    _s, _e, usize, crc, comp, data = parse_chunk_header(c)
    return decompress(data, comp, usize, crc, path, offset)


def chunk_messages(records: bytes, path, offset, defs=None):
    """[(log_time, seq, channel_id, data)] of decompressed chunk records, in record order. Schema /
    channel records inside are put into ``defs`` ({'schemas': {}, 'channels': {}}) if given."""
    out = []
    what = f'record in the chunk at offset {offset}'
    for op, at, body in iter_records(records, path, what, base=None):
        c = _Cursor(body, path, f'{what} (byte {at} of its data)', None)
        if op == OP['message']:
            cid = c.u16('channel id')
            c.u32('sequence')
            log_time = c.u64('log time')
            c.u64('publish time')
            out.append((log_time, len(out), cid, bytes(body[22:])))
        elif defs is not None and op == OP['schema']:
            sc = parse_schema(c)
            defs['schemas'].setdefault(sc.id, sc)
        elif defs is not None and op == OP['channel']:
            ch = parse_channel(c)
            defs['channels'].setdefault(ch.id, ch)
    return out


def iter_messages(summary: Summary, channel_ids, start_ns=None, stop_ns=None):
    """(log_time, channel_id, data) of the chunks, in log-time order (ties: chunk order, then
    record order, as rosbags); one chunk is decompressed at a time, when it is reached."""
    wanted = set(channel_ids)
    lo = -1 if start_ns is None else start_ns
    hi = 2 ** 64 if stop_ns is None else stop_ns
    path = summary.path
    f = open(path, 'rb')

    def source(ci):
        yield (ci.message_start_time, ci.chunk_start_offset, -1, 0, b'')
        recs = read_chunk(f, ci, path)
        msgs = [m for m in chunk_messages(recs, path, ci.chunk_start_offset)
                if m[2] in wanted and lo <= m[0] < hi]
        del recs
        msgs.sort(key=lambda m: m[0])
        for t, seq, cid, data in msgs:
            yield (t, ci.chunk_start_offset, seq, cid, data)

    try:
        chunks = [ci for ci in summary.chunks
                  if ci.message_end_time >= lo and ci.message_start_time < hi
                  and (not ci.message_index_offsets
                       or wanted & set(ci.message_index_offsets))]
        for t, _off, seq, cid, data in heapq.merge(*(source(ci) for ci in chunks)):
            if seq >= 0:
                yield t, cid, data
    finally:
        f.close()


# ------------------------------------------------------------------ sequential scan (repair)

@dataclass
class ScanResult:
    path: str
    size: int
    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    messages: list = field(default_factory=list)      # (log_time, channel_id, data) in file order
    chunks_kept: int = 0
    dropped: list = field(default_factory=list)       # (offset, length, reason)
    metadata: dict = field(default_factory=dict)      # name -> {key: value} of metadata records
    complete: bool = False                            # a footer was reached


def _plausible_chunk(f, pos, size) -> bool:
    f.seek(pos)
    hdr = f.read(9 + 28 + 4 + 4)
    if len(hdr) < 9 + 28 + 4 or hdr[0] != OP['chunk']:
        return False
    n = struct.unpack_from('<Q', hdr, 1)[0]
    if pos + 9 + n > size or n < 40:
        return False
    start, end, usize, _crc, clen = struct.unpack_from('<QQQII', hdr, 9)
    if start > end or usize > MAX_CHUNK_BYTES or clen > 4:
        return False
    f.seek(pos + 9 + 28 + 4)
    comp = f.read(clen + 8)
    if len(comp) < clen + 8:
        return False
    try:
        if comp[:clen].decode('ascii') not in COMPRESSIONS:
            return False
    except UnicodeDecodeError:
        return False
    csize = struct.unpack_from('<Q', comp, clen)[0]
    return 28 + 4 + clen + 8 + csize == n


def _resync(f, pos, size):
    """Offset of the next plausible chunk record after ``pos`` (or None)."""
    block = 1 << 20
    while pos < size:
        f.seek(pos)
        buf = f.read(block)
        if not buf:
            return None
        k = buf.find(b'\x06')
        while k >= 0:
            if _plausible_chunk(f, pos + k, size):
                return pos + k
            k = buf.find(b'\x06', k + 1)
        pos += len(buf)
    return None


def scan(path) -> ScanResult:
    """Read an mcap file record by record from the start, keeping every intact chunk and
    recording what had to be dropped (offset, length, reason); after a damaged stretch it looks
    for the next chunk that parses. Bounded: one record (<= the caps) in memory at a time besides
    the kept messages."""
    path = str(path)
    size = _file_size(path)
    res = ScanResult(path, size)
    with open(path, 'rb') as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise McapError(path, 0, 'not an mcap file (its first bytes are not the mcap magic)')
        pos = len(MAGIC)
        while pos < size:
            f.seek(pos)
            hdr = f.read(9)
            reason = None
            if len(hdr) < 9:
                reason = f'a record header cut short ({len(hdr)} of 9 bytes)'
            else:
                op, n = hdr[0], struct.unpack_from('<Q', hdr, 1)[0]
                cap = MAX_CHUNK_BYTES + (1 << 20) if op == OP['chunk'] else MAX_RECORD_BYTES
                if op not in OP_NAME:
                    reason = f'unknown opcode 0x{op:02x}'
                elif n > size - pos - 9:
                    reason = (f'{OP_NAME[op]} record claims {n} bytes, only {size - pos - 9} '
                              'left in the file (cut short)')
                elif n > cap:
                    reason = f'{OP_NAME[op]} record of {n} bytes, over the cap of {cap}'
            if reason is None:
                body = f.read(n)
                try:
                    _take(res, op, body, pos)
                except McapError as e:
                    reason = e.reason if e.offset in (None, pos) else f'{e.reason} (at {e.offset})'
                else:
                    pos += 9 + n
                    if op == OP['footer']:
                        res.complete = True
                        if size - pos not in (0, len(MAGIC)):
                            res.dropped.append((pos, size - pos, 'bytes after the footer'))
                        break
                    continue
            nxt = _resync(f, pos + 1, size)
            res.dropped.append((pos, (size if nxt is None else nxt) - pos, reason))
            if nxt is None:
                break
            pos = nxt
    return res


def _take(res: ScanResult, op, body, pos):
    path = res.path
    c = _Cursor(body, path, OP_NAME[op], pos + 9)
    if op == OP['chunk']:
        recs = chunk_records(body, path, pos)
        defs = {'schemas': res.schemas, 'channels': res.channels}
        msgs = chunk_messages(recs, path, pos, defs)
        res.messages.extend((t, cid, data) for t, _seq, cid, data in msgs)
        res.chunks_kept += 1
    elif op == OP['schema']:
        sc = parse_schema(c)
        res.schemas.setdefault(sc.id, sc)
    elif op == OP['channel']:
        ch = parse_channel(c)
        res.channels.setdefault(ch.id, ch)
    elif op == OP['message']:
        cid = c.u16('channel id')
        c.u32('sequence')
        t = c.u64('log time')
        c.u64('publish time')
        res.messages.append((t, cid, bytes(body[22:])))
    elif op == OP['metadata']:
        name = c.string('metadata name')
        res.metadata[name] = c.str_map('metadata')
    elif op == OP['footer'] and len(body) != 20:
        c.fail(f'footer of {len(body)} bytes, expected 20')


def storage_files(folder: Path) -> list[Path]:
    """Every .mcap / .db3 file in ``folder`` (sorted), whether the bag lists it or not."""
    return sorted(p for p in Path(folder).iterdir() if p.suffix in ('.mcap', '.db3')
                  and p.is_file())


def listed_storage_files(folder: Path, max_bytes: int = 16 << 20) -> list[Path] | None:
    """The storage files ``folder/metadata.yaml`` lists (``rosbag2_bagfile_information.
    relative_file_paths``, in that order, each taken by its name inside ``folder`` as rosbag2 and
    rosbags do); None where there is no metadata.yaml or it cannot be read as rosbag2 metadata
    (over ``max_bytes``, not YAML, no such list of names): the caller then lists the folder."""
    meta = Path(folder) / 'metadata.yaml'
    try:
        if not meta.is_file() or meta.stat().st_size > max_bytes:
            return None
        from ruamel.yaml import YAML
        dct = YAML(typ='safe').load(meta.read_text(encoding='utf-8'))
        names = dct['rosbag2_bagfile_information']['relative_file_paths']
    except Exception:  # noqa: BLE001 - unreadable metadata: rosbags says why when it opens it
        return None
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        return None
    return [Path(folder) / PurePath(n).name for n in names]


def bag_storage_files(folder: Path) -> tuple[list[Path], list[Path]]:
    """(the storage files of the bag folder, stray ones left out). With a readable metadata.yaml
    the files it lists, BagError naming a listed file that is not there, and any other .mcap /
    .db3 in the folder (a copy of another bag's file, say) left out; without one (a crashed
    recording) every storage file in the folder."""
    found = storage_files(folder)
    listed = listed_storage_files(folder)
    if listed is None:
        return found, []
    missing = [p for p in listed if not p.is_file()]
    if missing:
        more = f' (and {len(missing) - 1} more)' if len(missing) > 1 else ''
        raise BagError(f'{folder}: storage file {missing[0].name}, listed in its metadata.yaml '
                       f'(relative_file_paths), is missing{more}')
    keep = set(listed)
    return listed, [p for p in found if p not in keep]
