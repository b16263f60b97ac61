# Copyright 2026 cglp developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
Fast mcap storage reader: one pass over the records, no summary needed.

The file is scanned record by record, so a file without summary and footer
(the writer was killed) is read up to where it ends.  Each chunk's message
index gives the message offsets, so the wanted topics' messages are located
with a few numpy operations per chunk instead of a Python loop per message.
The index is only trusted where the CRC-protected chunk data agrees with it
(opcode, channel id and length at every indexed offset); otherwise the chunk
is walked record by record.

A damaged chunk (CRC mismatch, bad compression, bad size) is skipped and
reported with its byte offset and the number of messages its message index
lists; the records after it are read when the chunk record's length is
intact (a record header follows it).  A damaged record header (an opcode
mcap does not define, a length beyond the file, a chunk whose length leads
nowhere) is not the end of the data: the scan searches on for the next
chunk record whose length, size and CRC check out, resumes there and
reports the bytes it skipped.  Where the file still has its summary, the
statistics record's message count says how many messages the damage cost.
A record cut by the end of the file ends the scan.
"""
from __future__ import annotations

import mmap
from pathlib import Path
import struct
from typing import TYPE_CHECKING
import zlib

from cglp_ros.bag.errors import BagError, NotABagError
from cglp_ros.bag.storage import (
    decompress_messages,
    MCAP_MAGIC,
    MessageBatch,
    PartReport,
    ReadOnceReader,
)
from cglp_ros.wire.codec import AR8, gather
import numpy as np

if TYPE_CHECKING:
    from collections.abc import Collection, Iterator

__all__ = ['McapReader']

OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE = 0x02, 0x03, 0x04, 0x05
OP_CHUNK, OP_MESSAGE_INDEX, OP_STATISTICS, OP_DATA_END = 0x06, 0x07, 0x0B, 0x0F
KNOWN_OPS = frozenset(range(0x01, 0x10))     # mcap's record opcodes (0x80+: private, not ours)
MESSAGE_HEADER = 22                 # channel id u16, sequence u32, log and publish time u64
RECORD_HEADER = 9                   # opcode u8, length u64
_U64 = struct.Struct('<Q').unpack_from
_U32 = struct.Struct('<I').unpack_from
_U16 = struct.Struct('<H').unpack_from
_MESSAGE = struct.Struct('<HIQQ').unpack_from


def _string(v, pos: int) -> tuple[str, int]:
    (n,) = _U32(v, pos)
    return bytes(v[pos + 4:pos + 4 + n]).decode(), pos + 4 + n


def decompress_chunk(data: bytes, compression: str) -> bytes:
    """Decompress the records of a chunk (mcap chunk compression '', 'zstd' or 'lz4')."""
    if compression == '':
        return data
    if compression == 'zstd':
        from cglp_ros.bag.storage import zstd_decompress
        return zstd_decompress(data)
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(data)
    raise BagError(f'unsupported chunk compression {compression!r}')


def chunk_records(rec: bytes) -> np.ndarray:
    """
    Return the uncompressed, CRC-checked records of one chunk record body.

    Raises
    ------
    BagError
        The chunk is damaged: cut, undecompressable, of the wrong size or
        failing its CRC (a CRC of 0 means "not computed" and is not checked).

    """
    if len(rec) < 40:
        raise BagError('chunk record too short')
    _, _, size, crc = struct.unpack_from('<QQQI', rec, 0)
    (clen,) = _U32(rec, 28)
    if 40 + clen > len(rec):
        raise BagError('chunk compression name exceeds its record')
    compression = rec[32:32 + clen].decode(errors='replace')
    (dlen,) = _U64(rec, 32 + clen)
    start = 40 + clen
    if start + dlen > len(rec):
        raise BagError('chunk data exceeds its record')
    try:
        data = decompress_chunk(rec[start:start + dlen], compression)
    except BagError:
        raise
    except Exception as exc:  # noqa: BLE001 - zstd/lz4 errors have no common base
        raise BagError(f'{compression} decompression failed ({exc})') from None
    if len(data) != size:
        raise BagError(f'chunk size {len(data)} != {size}')
    if crc and zlib.crc32(data) != crc:
        raise BagError('chunk CRC mismatch')
    return np.frombuffer(data, np.uint8)


class McapReader(ReadOnceReader):
    """
    :class:`~cglp_ros.bag.storage.StorageReader` of one mcap file.

    Parameters
    ----------
    path : Path
        The file.
    message_zstd : bool
        Messages are zstd-compressed one by one (rosbag2 ``compression_mode:
        message``).

    """

    storage = 'mcap'

    def __init__(self, path, *, message_zstd: bool = False):
        self.path = Path(path)
        self.message_zstd = message_zstd
        self._schemas: dict[int, tuple[str, str, str]] = {}    # id -> (name, encoding, text)
        self._channels: dict[int, tuple[str, int]] = {}        # id -> (topic, schema id)
        self._channel_meta: dict[int, dict[str, str]] = {}     # id -> channel metadata map
        self._counts: dict[int, int] = {}                       # channel id -> messages
        self._report: PartReport | None = None
        self._chunks: list[tuple[str, dict]] = []               # (where, cid -> arrays)
        self._damaged: list[str] = []                           # notes on damaged chunks

    # ------------------------------------------------------------ protocol
    def messages(self, topics: Collection[str]) -> Iterator[MessageBatch]:
        """Yield the messages of ``topics`` in file order (the file is read first)."""
        self._scan(set(topics))
        chunks, self._chunks = self._chunks, []
        for where, found in chunks:
            for cid, (buf, starts, lens, times) in found.items():
                if cid not in self._channels or not len(starts):
                    continue
                topic, sid = self._channels[cid]
                if topic not in topics:
                    continue
                name, encoding, text = self._schemas.get(sid, ('', '', ''))
                batch = MessageBatch(topic, name, buf, starts, lens, times, str(self.path),
                                     where, (encoding, text) if text else None)
                yield decompress_messages(batch) if self.message_zstd else batch

    def topics(self) -> dict[str, str]:
        """Return topic -> message type."""
        self._ensure_read()
        return {topic: self._schemas.get(sid, ('', '', ''))[0]
                for topic, sid in self._channels.values()}

    def counts(self) -> dict[str, int]:
        """Return topic -> messages found."""
        self._ensure_read()
        out: dict[str, int] = {}
        for cid, (topic, _) in self._channels.items():
            out[topic] = out.get(topic, 0) + self._counts.get(cid, 0)
        return out

    def channel_metadata(self) -> dict[str, dict[str, str]]:
        """Return topic -> the channel's metadata map (rosbag2: ``offered_qos_profiles``)."""
        self._ensure_read()
        return {topic: dict(self._channel_meta.get(cid, {}))
                for cid, (topic, _) in self._channels.items()}

    def definitions(self) -> dict[str, tuple[str, str]]:
        """Return message type -> ``(encoding, text)`` from the schema records."""
        self._ensure_read()
        return {name: (encoding, text) for name, encoding, text in self._schemas.values()
                if text}

    # ------------------------------------------------------------ scan
    def _read_all(self) -> None:
        self._scan(set())
        self._chunks = []

    def _scan(self, wanted: set) -> None:
        self._counts, self._chunks, self._damaged = {}, [], []     # a second read starts over
        size = self.path.stat().st_size
        with self.path.open('rb') as f:
            if f.read(8) != MCAP_MAGIC:
                raise NotABagError(f'{self.path}: not an mcap file (bad magic)')
            if size <= 8:
                self._report = PartReport(str(self.path), 'mcap', False, 0, None, 8, size,
                                          'mcap holds only its magic (writer did not close '
                                          'the file)')
                return
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
                pos, complete, note = self._scan_records(data, size, wanted)
        damaged = self._damaged
        found = sum(self._counts.values())
        if damaged:
            lost = _statistics_count(self.path, size)
            if lost is not None and lost > found:
                damaged.append(f'{lost - found} of {lost} message(s) lost (count from the '
                               'mcap statistics record)')
            note = '; '.join(damaged + ([note] if note and not complete else []))
            complete = False
        self._report = PartReport(str(self.path), 'mcap', complete, found, None, pos, size,
                                  '' if complete else note)

    def _scan_records(self, data, size: int, wanted: set) -> tuple[int, bool, str]:
        """Scan the data section record by record; return (end position, complete, note)."""
        note = ''
        complete = False
        damaged = self._damaged
        pos = 8
        pending = None            # (where, chunk records, {cid: index rows})
        skipped = None            # [where, reason, messages its index lists]
        while True:
            if pos >= size:
                note = (f'mcap summary and footer missing (writer did not close the file); '
                        f'all {size} bytes scanned')
                break
            if pos + RECORD_HEADER > size:
                note = f'mcap cut inside a record header at byte {pos} of {size}'
                break
            op = data[pos]
            (ln,) = _U64(data, pos + 1)
            end = pos + RECORD_HEADER + ln
            if op not in KNOWN_OPS or end > size:
                # a damaged header, or the end of a killed file: look for the next chunk
                nxt = _next_chunk(data, pos + 1, size)
                if nxt is None:
                    if op in KNOWN_OPS:
                        note = (f'mcap cut inside a record (op 0x{op:02x}) at byte {pos} of '
                                f'{size}' + (', the last chunk is lost' if op == OP_CHUNK
                                             else ''))
                    else:
                        damaged.append(f'damaged record header at byte {pos} (op 0x{op:02x}); '
                                       'no intact chunk after it, the rest of the file '
                                       f'({size - pos} bytes) skipped')
                    break
                damaged.append(f'damaged record header at byte {pos} (op 0x{op:02x}, length '
                               f'{ln}): {nxt - pos} bytes skipped to the intact chunk at '
                               f'byte {nxt}')
                self._finish(pending, wanted)
                pending = None
                if skipped is not None:
                    damaged.append(_skipped_text(skipped))
                    skipped = None
                pos = nxt
                continue
            if op != OP_MESSAGE_INDEX:
                self._finish(pending, wanted)
                pending = None
                if skipped is not None:
                    damaged.append(_skipped_text(skipped))
                    skipped = None
            if op == OP_CHUNK:
                where = f'chunk at byte {pos}'
                try:
                    pending = (where, chunk_records(data[pos + RECORD_HEADER:end]), {})
                except BagError as exc:
                    if not _header_at(data, end, size):
                        # the length leads nowhere: the header itself is damaged
                        nxt = _next_chunk(data, pos + 1, size)
                        damaged.append(f'{where} damaged ({exc}) and its length leads to no '
                                       'record: ' + (f'{nxt - pos} bytes skipped to the intact '
                                                     f'chunk at byte {nxt}' if nxt is not None
                                                     else 'the rest of the file skipped'))
                        if nxt is None:
                            break
                        pos = nxt
                        continue
                    skipped = [where, str(exc), 0]
            elif op == OP_MESSAGE_INDEX:
                rec = data[pos + RECORD_HEADER:end]
                if len(rec) >= 6:
                    (cid,) = _U16(rec, 0)
                    (nbytes,) = _U32(rec, 2)
                    nbytes = min(nbytes, max(ln - 6, 0))     # a damaged index cannot overrun
                    if pending is not None:
                        rows = np.frombuffer(rec, dtype='<u8', count=nbytes // 16 * 2, offset=6)
                        pending[2][cid] = rows.reshape(-1, 2)
                    elif skipped is not None:
                        skipped[2] += nbytes // 16
            elif op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
                try:
                    self._record(op, memoryview(data[pos + RECORD_HEADER:end]), wanted,
                                 f'record at byte {pos}')
                except (struct.error, UnicodeDecodeError, ValueError) as exc:
                    damaged.append(f'record at byte {pos} (op 0x{op:02x}) damaged ({exc}), '
                                   'skipped')
            elif op in (OP_DATA_END, OP_FOOTER):
                pos = end
                complete = data[size - 8:size] == MCAP_MAGIC and size - pos >= 8
                if not complete:
                    note = ('mcap summary or footer cut (all data records before them are '
                            'intact and read)')
                break
            pos = end
        self._finish(pending, wanted)
        if skipped is not None:
            damaged.append(_skipped_text(skipped))
        return pos, complete, note

    def _record(self, op: int, v: memoryview, wanted, where: str, out: dict | None = None,
                offset: int = 0) -> None:
        """
        Take in a schema, channel or message record (body ``v``).

        A message inside a chunk walk goes to ``out`` as ``(log time, data
        offset, data length)`` (``offset``: where ``v`` starts in the chunk);
        an unchunked message is kept as a batch of its own.
        """
        if op == OP_SCHEMA:
            (sid,) = _U16(v, 0)
            name, p = _string(v, 2)
            encoding, p = _string(v, p)
            (n,) = _U32(v, p)
            text = bytes(v[p + 4:p + 4 + n]).decode(errors='replace')
            self._schemas[sid] = (name, encoding, text)
        elif op == OP_CHANNEL:
            cid, sid = struct.unpack_from('<HH', v, 0)
            topic, p = _string(v, 4)
            self._channels[cid] = (topic, sid)
            try:                            # encoding, then the metadata map (offered QoS)
                _, p = _string(v, p)
                (n,) = _U32(v, p)
                p, end, meta = p + 4, p + 4 + n, {}
                while p < end:
                    key, p = _string(v, p)
                    meta[key], p = _string(v, p)
                self._channel_meta[cid] = meta
            except (struct.error, UnicodeDecodeError):
                self._channel_meta[cid] = {}
        elif op == OP_MESSAGE:
            cid, _, log_time, _ = _MESSAGE(v, 0)
            if out is not None:                     # inside a chunk walk
                out.setdefault(cid, []).append((log_time, offset + MESSAGE_HEADER,
                                                len(v) - MESSAGE_HEADER))
                return
            self._counts[cid] = self._counts.get(cid, 0) + 1
            if self._wanted(cid, wanted):
                data = np.frombuffer(bytes(v), np.uint8)
                self._chunks.append((where, {cid: (
                    data, np.array([MESSAGE_HEADER]), np.array([len(v) - MESSAGE_HEADER]),
                    np.array([log_time], np.int64))}))

    def _wanted(self, cid: int, wanted) -> bool:
        # a channel not seen yet may still turn out to be wanted (its record may follow)
        ch = self._channels.get(cid)
        return ch is None or ch[0] in wanted

    def _walk(self, data: np.ndarray, begin: int, end: int, wanted, where: str,
              out: dict) -> None:
        """Walk the records in ``data[begin:end]`` in Python (messages into ``out``)."""
        view = memoryview(data)
        pos = begin
        while pos < end:
            if pos + RECORD_HEADER > end:
                raise BagError('record header cut')
            op = view[pos]
            (ln,) = _U64(view, pos + 1)
            body = pos + RECORD_HEADER
            if body + ln > end:
                raise BagError('record cut')
            if op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
                self._record(op, view[body:body + ln], wanted, where, out=out, offset=body)
            pos = body + ln

    def _finish(self, pending, wanted) -> None:
        """Locate the messages of one chunk, per channel, and keep the wanted ones."""
        if pending is None:
            return
        where, data, index = pending
        found = self._indexed(data, index, wanted, where)
        if found is None:                      # no usable index: walk the chunk
            scanned: dict[int, list] = {}
            try:
                self._walk(data, 0, len(data), wanted, where, scanned)
            except BagError as exc:           # keep what precedes the damage
                self._damaged.append(f'{where}: damaged records ({exc}); read up to the damage')
            found = {}
            for cid, items in scanned.items():
                self._merge(found, cid, items, data, wanted)
        self._chunks.append((where, found))

    def _indexed(self, data: np.ndarray, index: dict, wanted, where: str) -> dict | None:
        """Locate the messages through the chunk's message index; None if it disagrees."""
        if not index:
            return None
        size = len(data)
        per_channel = [(cid, rows[:, 1].astype(np.int64), rows[:, 0].astype(np.int64))
                       for cid, rows in index.items()]
        offs = np.concatenate([o for _, o, _ in per_channel])
        valid = (offs >= 0) & (offs + RECORD_HEADER + MESSAGE_HEADER <= size)
        if not valid.all() or not (data[offs] == OP_MESSAGE).all():
            return None
        # The index is outside the chunk's CRC: trust it only where the data agrees.  Two
        # 1-byte gathers are much cheaper than one 2-byte-wide one.
        cids = np.concatenate([np.full(len(o), cid, np.int64) for cid, o, _ in per_channel])
        stored = (data[offs + RECORD_HEADER].astype(np.int64)
                  | (data[offs + RECORD_HEADER + 1].astype(np.int64) << 8))
        if not (stored == cids).all():
            return None
        reclen = gather(data, offs + 1, AR8, '<u8').astype(np.int64)
        ends = offs + RECORD_HEADER + reclen
        if (np.diff(offs) > 0).all():           # rosbags and rosbag2 write the index in order
            so, se = offs, ends
        else:
            order = np.argsort(offs, kind='stable')
            so, se = offs[order], ends[order]
        if not ((se <= size).all() and (so[1:] >= se[:-1]).all()):
            return None
        found: dict[int, tuple] = {}
        # records between indexed messages: schemas, channels, messages the index omits
        gap_starts = np.concatenate([[0], se])
        gap_ends = np.concatenate([so, [size]])
        gaps = gap_starts < gap_ends
        extra: dict[int, list] = {}
        try:
            for b, e in zip(gap_starts[gaps].tolist(), gap_ends[gaps].tolist()):
                self._walk(data, b, e, wanted, where, extra)
        except BagError:
            return None
        at = 0
        for cid, o, t in per_channel:
            n = reclen[at:at + len(o)]
            at += len(o)
            self._counts[cid] = self._counts.get(cid, 0) + len(o)
            if self._wanted(cid, wanted):
                if not (np.diff(o) > 0).all():     # file order
                    srt = np.argsort(o, kind='stable')
                    o, t, n = o[srt], t[srt], n[srt]
                found[cid] = (data, o + RECORD_HEADER + MESSAGE_HEADER, n - MESSAGE_HEADER, t)
        for cid, items in extra.items():
            self._merge(found, cid, items, data, wanted)
        return found

    def _merge(self, found: dict, cid: int, items: list, data, wanted) -> None:
        self._counts[cid] = self._counts.get(cid, 0) + len(items)
        if not self._wanted(cid, wanted):
            return
        arr = np.array(items, dtype=np.int64).reshape(-1, 3)
        if cid in found:
            _, s, n, t = found[cid]
            arr = np.concatenate([np.stack([t, s, n], axis=1), arr])
            arr = arr[np.argsort(arr[:, 1], kind='stable')]
        found[cid] = (data, arr[:, 1], arr[:, 2], arr[:, 0])


def _skipped_text(skipped) -> str:
    where, reason, lost = skipped
    return (f'{where} damaged ({reason}), skipped: {lost} message(s) lost '
            '(count from its message index)')


def _header_at(data, pos: int, size: int) -> bool:
    """Tell whether a plausible record header (known opcode, length inside the file) is at pos."""
    if pos == size:
        return True                      # the file ends with the record (killed writer)
    if pos + RECORD_HEADER > size:
        return False
    (ln,) = _U64(data, pos + 1)
    return data[pos] in KNOWN_OPS and pos + RECORD_HEADER + ln <= size


def _next_chunk(data, start: int, size: int) -> int | None:
    """
    Find the next intact chunk record at or after ``start``: its position, or None.

    Intact: the chunk opcode, a length inside the file, a body that decompresses
    to its stated size with a matching CRC (a CRC of 0, "not computed", is
    accepted only if a plausible record header follows the chunk).
    """
    pos = start
    while True:
        pos = data.find(b'\x06', pos, size)
        if pos < 0:
            return None
        if pos + RECORD_HEADER + 40 <= size:
            (ln,) = _U64(data, pos + 1)
            end = pos + RECORD_HEADER + ln
            if 40 <= ln and end <= size:
                body = data[pos + RECORD_HEADER:end]
                try:
                    chunk_records(body)
                    (crc,) = _U32(body, 24)
                    if crc or _header_at(data, end, size):
                        return pos
                except BagError:
                    pass
        pos += 1


def _statistics_count(path: Path, size: int) -> int | None:
    """Return the message count of the file's statistics record, if its summary is intact."""
    footer = RECORD_HEADER + 20
    if size < 8 + footer + 8:
        return None
    try:
        with path.open('rb') as f:
            f.seek(size - 8 - footer)
            tail = f.read(footer + 8)
            if tail[-8:] != MCAP_MAGIC or tail[0] != OP_FOOTER:
                return None
            (summary_start,) = _U64(tail, RECORD_HEADER)
            if not 8 <= summary_start < size - footer:
                return None
            f.seek(summary_start)
            summary = f.read(size - 8 - footer - summary_start)
    except OSError:
        return None
    pos = 0
    while pos + RECORD_HEADER <= len(summary):
        op = summary[pos]
        (ln,) = _U64(summary, pos + 1)
        if op == OP_STATISTICS and ln >= 8 and pos + RECORD_HEADER + ln <= len(summary):
            return _U64(summary, pos + RECORD_HEADER)[0]
        pos += RECORD_HEADER + ln
    return None
