"""Read cglp signals out of rosbag2 bags and summarise the tracking error.

Accepted inputs (``path``):

* a rosbag2 bag directory (``metadata.yaml`` + ``.mcap`` or ``.db3`` files),
  written by the ``recorder`` node, by ``ros2 bag record`` or by rosbags;
* a recorder output directory whose subdirectories are bags (``split_0000/``,
  ``split_0001/``, ...), read in name order as one recording;
* a bare ``.mcap`` or ``.db3`` file, or a bag directory whose
  ``metadata.yaml`` is missing (recorder killed): these are *truncated* inputs.

A truncated input raises :class:`TruncatedBagError` (saying what is missing
and how many messages could be read) unless ``recover=True``, which analyses
what is readable and records the notes in :attr:`BagAnalysis.notes`.

Reading: for mcap the file is scanned record by record here (no summary
needed, so it also recovers files without footer); each chunk's message index
gives the message offsets, and ``sensor_msgs/JointState`` fields are pulled
out of the raw CDR with vectorised numpy gathers.  The CDR walk follows the
layout rules exactly (alignment relative to the CDR body, no padding before an
empty sequence) and is checked against ``rosbags`` deserialisation in the
tests; rows it cannot decode fall back to ``rosbags`` ``deserialize_cdr``.
sqlite3 storage is read with the stdlib ``sqlite3``.  ``engine='rosbags'``
reads complete bags through ``rosbags.rosbag2.Reader`` instead (slower;
kept for comparison).
"""
from __future__ import annotations

import math
import re
import shutil
import sqlite3
import struct
import tempfile
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from cglp_core.errors import InputError
from cglp_ros.wire import topics as T

JOINT_STATE = T.JOINT_STATE
DIAGNOSTIC_ARRAY = T.DIAGNOSTIC_ARRAY
JOINT_FIELDS = ('position', 'velocity', 'effort')
LEVELS = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}

MCAP_MAGIC = b'\x89MCAP0\r\n'
SQLITE_MAGIC = b'SQLite format 3\x00'
_FIELD_RE = re.compile(r'^([A-Za-z_][A-Za-z0-9_]*(?:\[\d+\])?)(?:\.[A-Za-z_][A-Za-z0-9_]*'
                       r'(?:\[\d+\])?)*$')
_AR4 = np.arange(4, dtype=np.int64)
_AR8 = np.arange(8, dtype=np.int64)
_U64 = struct.Struct('<Q').unpack_from
_U32 = struct.Struct('<I').unpack_from
_U16 = struct.Struct('<H').unpack_from
_HIQQ = struct.Struct('<HIQQ').unpack_from


# --------------------------------------------------------------------------- errors

class BagError(InputError):
    """Unusable bag input; the message is one line and names the path."""


class NotABagError(BagError):
    """The path is not a rosbag2 bag (nor a recorder directory, mcap or db3 file)."""


class TruncatedBagError(BagError):
    """Part of the bag is missing or cut; ``readable`` messages could still be read."""

    def __init__(self, message: str, readable: int = 0):
        super().__init__(message)
        self.readable = readable


class MissingTopicError(BagError):
    """A topic the analysis needs is not in the bag (or has no messages)."""


class EmptyBagError(BagError):
    """The bag holds no messages at all."""


def _one_line(text: str) -> str:
    return ' '.join(str(text).split())


# --------------------------------------------------------------------------- sinks

class RawSink:
    """Collects raw CDR messages of one topic (for low-rate or generic decoding)."""

    def __init__(self):
        self.raws: list[bytes] = []
        self.log_times: list[np.ndarray] = []

    def add(self, buf: np.ndarray, starts: np.ndarray, lens: np.ndarray, log_times, msgtype):
        buf = np.frombuffer(buf, np.uint8) if not isinstance(buf, np.ndarray) else buf
        self.raws.extend(buf[s:s + n].tobytes() for s, n in zip(starts.tolist(), lens.tolist()))
        self.log_times.append(np.asarray(log_times, dtype=np.int64))

    def __len__(self):
        return len(self.raws)


class FieldSink:
    """Extracts (stamp, value) of one field of a topic, chunk by chunk."""

    def __init__(self, field_spec: str = 'position[0]'):
        if not _FIELD_RE.match(field_spec):
            raise BagError(f'field {field_spec!r} is not of the form name[.name][i]')
        self.field = field_spec
        self.stamps: list[np.ndarray] = []
        self.values: list[np.ndarray] = []
        self.log_times: list[np.ndarray] = []
        self.header_stamps = True
        self.count = 0

    def add(self, buf, starts, lens, log_times, msgtype):
        log_times = np.asarray(log_times, dtype=np.int64)
        if msgtype == JOINT_STATE and _joint_field(self.field) is not None:
            which, index = _joint_field(self.field)
            stamps, values = parse_joint_state(buf, starts, lens, which, index, self.field)
        else:
            stamps, values, has_header = _generic_extract(buf, starts, lens, msgtype, self.field)
            if not has_header:
                stamps = log_times.copy()
                self.header_stamps = False
        self.stamps.append(stamps)
        self.values.append(values)
        self.log_times.append(log_times)
        self.count += len(values)

    def arrays(self):
        """(stamps_ns int64, values float64, log_times int64), in bag order."""
        cat = (lambda xs, dt: np.concatenate(xs).astype(dt, copy=False) if xs
               else np.zeros(0, dt))
        return cat(self.stamps, np.int64), cat(self.values, np.float64), \
            cat(self.log_times, np.int64)


def _joint_field(spec: str):
    m = re.match(r'^(position|velocity|effort)\[(\d+)\]$', spec)
    return (JOINT_FIELDS.index(m.group(1)), int(m.group(2))) if m else None


# --------------------------------------------------------------------------- CDR

def _gather(buf: np.ndarray, pos: np.ndarray, ar: np.ndarray, dtype: str) -> np.ndarray:
    return np.ascontiguousarray(buf[pos[:, None] + ar]).view(dtype).ravel()


def parse_joint_state(buf, starts, lens, which: int = 0, index: int = 0, spec='position[0]'):
    """Header stamp (ns) and ``<position|velocity|effort>[index]`` of JointState messages.

    ``buf`` holds the raw CDR messages at ``starts`` with ``lens`` bytes each.
    Vectorised over messages; rows that are not little-endian CDR or fail a
    bounds check are decoded with rosbags instead.
    """
    buf = np.frombuffer(buf, dtype=np.uint8) if not isinstance(buf, np.ndarray) else buf
    starts = np.asarray(starts, dtype=np.int64)
    lens = np.asarray(lens, dtype=np.int64)
    n = len(starts)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.float64)
    ends = starts + lens
    ok = lens >= 24
    safe = lambda p, size: np.where(ok & (p + size <= ends), p, 0)  # noqa: E731
    ok &= (buf[np.where(ok, starts, 0)] == 0) & (buf[np.where(ok, starts + 1, 0)] == 1)
    o = starts + 4                                      # CDR body origin (alignment base)
    sec = _gather(buf, safe(o, 8), _AR4, '<i4').astype(np.int64)
    nsec = _gather(buf, safe(o + 4, 4), _AR4, '<u4').astype(np.int64)
    flen = _gather(buf, safe(o + 8, 4), _AR4, '<u4').astype(np.int64)
    p = o + 12 + flen
    p = o + ((p - o + 3) & ~3)
    ok &= p + 4 <= ends
    count = _gather(buf, safe(p, 4), _AR4, '<u4').astype(np.int64)
    p = p + 4
    ok &= count <= 64
    for j in range(int(count[ok].max(initial=0))):
        has = ok & (count > j)
        q = o + ((p - o + 3) & ~3)
        ok &= ~has | (q + 4 <= ends)
        slen = _gather(buf, safe(q, 4), _AR4, '<u4').astype(np.int64)
        p = np.where(has, q + 4 + slen, p)
    value = np.zeros(n, np.float64)
    for f in range(which + 1):
        p = o + ((p - o + 3) & ~3)
        ok &= p + 4 <= ends
        k = _gather(buf, safe(p, 4), _AR4, '<u4').astype(np.int64)
        p = p + 4
        aligned = np.where(k > 0, o + ((p - o + 7) & ~7), p)
        if f == which:
            ok &= k > index
            at = aligned + 8 * index
            ok &= at + 8 <= ends
            value = _gather(buf, safe(at, 8), _AR8, '<f8')
        else:
            p = aligned + 8 * k
            ok &= p <= ends
    stamp = sec * 1_000_000_000 + nsec
    bad = np.flatnonzero(~ok)
    if len(bad):
        slow_stamp, slow_value = _slow_joint_state(buf, starts[bad], lens[bad], which, index,
                                                   spec)
        stamp[bad] = slow_stamp
        value = value.copy()
        value[bad] = slow_value
    return stamp, value


def _slow_joint_state(buf, starts, lens, which, index, spec):
    store = _jazzy_store()
    stamps = np.zeros(len(starts), np.int64)
    values = np.zeros(len(starts), np.float64)
    name = JOINT_FIELDS[which]
    for i, (s, n) in enumerate(zip(starts.tolist(), lens.tolist())):
        raw = buf[s:s + n].tobytes()
        try:
            msg = store.deserialize_cdr(raw, JOINT_STATE)
        except Exception as exc:  # noqa: BLE001 - rosbags SerdeError etc.
            raise BagError(f'cannot decode a {JOINT_STATE} message: {_one_line(exc)}') from None
        seq = getattr(msg, name)
        if len(seq) <= index:
            raise BagError(f'a {JOINT_STATE} message has no {spec} '
                           f'({name} has {len(seq)} element(s))')
        stamps[i] = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        values[i] = float(seq[index])
    return stamps, values


_STORE = None


def _jazzy_store():
    global _STORE
    if _STORE is None:
        from rosbags.typesys import Stores, get_typestore
        _STORE = get_typestore(Stores.ROS2_JAZZY)
    return _STORE


_MSGDEFS: dict[str, tuple[str, str]] = {}   # msgtype -> (format, text) seen in bags


def _store_for(msgtype: str):
    store = _jazzy_store()
    if msgtype not in store.fielddefs and msgtype in _MSGDEFS:
        from rosbags.typesys import get_types_from_msg
        fmt, text = _MSGDEFS[msgtype]
        if fmt == 'ros2msg':
            try:
                store.register(get_types_from_msg(text, msgtype))
            except Exception as exc:  # noqa: BLE001
                raise BagError(f'cannot parse the message definition of {msgtype}: '
                               f'{_one_line(exc)}') from None
    if msgtype not in store.fielddefs:
        raise BagError(f'message type {msgtype} is unknown (not in the Jazzy typestore and '
                       'no definition in the bag)')
    return store


def _walk(msg, spec: str):
    for part in spec.split('.'):
        m = re.match(r'^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$', part)
        msg = getattr(msg, m.group(1))
        if m.group(2) is not None:
            msg = msg[int(m.group(2))]
    return msg


def _generic_extract(buf, starts, lens, msgtype, spec):
    store = _store_for(msgtype)
    buf = np.frombuffer(buf, np.uint8) if not isinstance(buf, np.ndarray) else buf
    stamps = np.zeros(len(starts), np.int64)
    values = np.zeros(len(starts), np.float64)
    has_header = True
    for i, (s, n) in enumerate(zip(np.asarray(starts).tolist(), np.asarray(lens).tolist())):
        try:
            msg = store.deserialize_cdr(buf[s:s + n].tobytes(), msgtype)
        except Exception as exc:  # noqa: BLE001
            raise BagError(f'cannot decode a {msgtype} message: {_one_line(exc)}') from None
        try:
            values[i] = float(_walk(msg, spec))
        except (AttributeError, IndexError, TypeError, ValueError):
            raise BagError(f'{msgtype} has no numeric field {spec}') from None
        header = getattr(msg, 'header', None)
        if header is None:
            has_header = False
        else:
            stamps[i] = header.stamp.sec * 1_000_000_000 + header.stamp.nanosec
    return stamps, values, has_header


# --------------------------------------------------------------------------- reading

@dataclass
class PartReport:
    """What was read from one storage file."""

    path: str
    storage: str
    complete: bool
    messages: int            # messages found (all topics)
    expected: int | None     # from metadata.yaml, if any
    bytes_read: int
    bytes_total: int
    note: str = ''


@dataclass
class BagContents:
    """Result of :func:`read_bag`: per-topic counts, types and filled sinks."""

    path: str
    storage: str = ''
    parts: list[PartReport] = field(default_factory=list)
    topic_types: dict[str, str] = field(default_factory=dict)
    topic_counts: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)     # what is missing or cut
    info: list[str] = field(default_factory=list)      # remarks that lose no data
    metadata_found: bool = False

    @property
    def truncated(self) -> bool:
        return bool(self.notes)

    @property
    def message_count(self) -> int:
        return sum(self.topic_counts.values())


def _natural_key(p: Path):
    return [int(t) if t.isdigit() else t for t in re.split(r'(\d+)', p.name)]


def _load_metadata(path: Path) -> dict:
    from ruamel.yaml import YAML
    try:
        data = YAML(typ='safe').load(path.read_text())
        info = data['rosbag2_bagfile_information']
        _ = info['storage_identifier']
        return info
    except Exception as exc:  # noqa: BLE001 - yaml errors, KeyError, TypeError
        raise NotABagError(f'{path}: unreadable rosbag2 metadata ({_one_line(exc)})') from None


def _storage_of_file(path: Path) -> str | None:
    try:
        with path.open('rb') as f:
            head = f.read(16)
    except OSError:
        return None
    if head.startswith(MCAP_MAGIC):
        return 'mcap'
    if head.startswith(SQLITE_MAGIC):
        return 'sqlite3'
    return None


def _storage_files(d: Path) -> list[Path]:
    return sorted([p for p in d.iterdir() if p.is_file() and p.suffix in ('.mcap', '.db3')],
                  key=_natural_key)


def _bag_units(path: Path) -> list[tuple[Path, Path | None, list[Path]]]:
    """(bag dir, metadata.yaml or None, storage files) for each unit of the input."""
    if not path.exists():
        raise NotABagError(f'{path}: no such file or directory')
    if path.is_file():
        if path.name == 'metadata.yaml':
            return _bag_units(path.parent)
        if _storage_of_file(path) is None:
            raise NotABagError(f'{path}: not a rosbag2 bag (not an mcap or sqlite3 file, '
                               'not a bag directory)')
        return [(path.parent, None, [path])]
    meta = path / 'metadata.yaml'
    if meta.is_file():
        return [(path, meta, [])]
    files = _storage_files(path)
    if files:
        return [(path, None, files)]
    subdirs = sorted([p for p in path.iterdir() if p.is_dir() and
                      ((p / 'metadata.yaml').is_file() or _storage_files(p))], key=_natural_key)
    if subdirs:
        units = []
        for sub in subdirs:
            units.extend(_bag_units(sub))
        return units
    raise NotABagError(f'{path}: not a rosbag2 bag (no metadata.yaml, no .mcap/.db3 file, '
                       'no bag subdirectories)')


def read_bag(path, sinks: dict, *, engine: str = 'fast') -> BagContents:
    """Read the topics in ``sinks`` (topic -> :class:`FieldSink`/:class:`RawSink`) from ``path``.

    Raises :class:`NotABagError` only; truncation is reported, not raised: the
    returned :class:`BagContents` lists what is missing in ``notes``.
    """
    path = Path(path)
    contents = BagContents(str(path))
    storages = set()
    for bagdir, meta, files in _bag_units(path):
        if meta is not None:
            contents.metadata_found = True
            info = _load_metadata(meta)
            storage = str(info.get('storage_identifier', ''))
            if storage not in ('mcap', 'sqlite3'):
                raise NotABagError(f'{meta}: storage {storage!r} not supported (mcap, sqlite3)')
            storages.add(storage)
            if engine == 'rosbags':
                _read_with_rosbags(bagdir, sinks, contents)
                continue
            expected = {}
            for t in info.get('topics_with_message_count') or []:
                tm = t['topic_metadata']
                expected[tm['name']] = int(t.get('message_count', 0))
                contents.topic_types.setdefault(tm['name'], tm['type'])
                contents.topic_counts.setdefault(tm['name'], 0)
            rel = [bagdir / Path(x).name for x in info.get('relative_file_paths') or []]
            mode = (info.get('compression_mode') or '').lower()
            fmt = (info.get('compression_format') or '').lower()
            missing = [p for p in rel if not p.exists()]
            for p in missing:
                contents.notes.append(f'{p.name} listed in {meta} is missing')
            per_file = {f.get('path'): f.get('message_count') for f in info.get('files') or []}
            for p in rel:
                if not p.exists():
                    continue
                _read_storage(p, storage, sinks, contents, mode, fmt,
                              expected=per_file.get(p.name))
            total_expected = int(info.get('message_count', 0) or 0)
            read = sum(pr.messages for pr in contents.parts if Path(pr.path).parent == bagdir)
            if read < total_expected and not missing and not any(
                    not pr.complete for pr in contents.parts if Path(pr.path).parent == bagdir):
                contents.notes.append(f'{bagdir.name}: {read} of {total_expected} messages '
                                      'listed in metadata.yaml found')
        else:
            for p in files:
                storage = _storage_of_file(p)
                where = ('no metadata.yaml (bare storage file)' if path.is_file()
                         else 'metadata.yaml missing')
                if storage is None:
                    size = p.stat().st_size
                    prefix = MCAP_MAGIC if p.suffix == '.mcap' else SQLITE_MAGIC
                    if size < len(prefix) and prefix.startswith(p.read_bytes()):
                        what = (f'{size}-byte file, nothing reached the disk before the '
                                'writer stopped')
                    else:
                        what = 'not an mcap/sqlite3 file, skipped'
                    contents.notes.append(f'{bagdir.name}/{p.name} ({where}): {what}')
                    contents.parts.append(PartReport(str(p), p.suffix[1:], False, 0, None, 0,
                                                     size, what))
                    continue
                storages.add(storage)
                _read_storage(p, storage, sinks, contents, '', '', expected=None, context=where)
                contents.info.append(f'{bagdir.name}: {where}; read {p.name} directly '
                                     f'({contents.parts[-1].messages} messages)')
    contents.storage = '+'.join(sorted(storages))
    return contents


def _read_storage(p: Path, storage: str, sinks, contents: BagContents, mode: str, fmt: str,
                  expected, context: str = ''):
    tmp = None
    try:
        if mode == 'file':
            tmp = tempfile.TemporaryDirectory(prefix='cglp-bag-')
            target = Path(tmp.name) / p.stem
            _decompress_file(p, target, fmt)
            read_path = target
        else:
            read_path = p
        if storage == 'mcap':
            report = _read_mcap(read_path, sinks, contents, message_zstd=(mode == 'message'))
        else:
            report = _read_sqlite(read_path, sinks, contents, message_zstd=(mode == 'message'))
    finally:
        if tmp is not None:
            tmp.cleanup()
    report.path = str(p)
    report.expected = expected
    if expected is not None and report.messages < expected and report.complete:
        report.complete = False
        report.note = f'{report.messages} of {expected} messages found'
    if not report.complete:
        where = f'{p.parent.name}/{p.name}' + (f' ({context})' if context else '')
        contents.notes.append(f'{where}: {report.note}')
    contents.parts.append(report)


def _decompress_file(src: Path, dst: Path, fmt: str) -> None:
    if fmt != 'zstd':
        raise NotABagError(f'{src}: file compression {fmt!r} not supported (zstd)')
    try:
        from compression import zstd  # Python >= 3.14
    except ImportError:
        from backports import zstd
    with src.open('rb') as fin, zstd.open(fin, 'rb') as zin, dst.open('wb') as fout:
        shutil.copyfileobj(zin, fout)


def _zstd_decompress(data: bytes) -> bytes:
    try:
        from compression import zstd
    except ImportError:
        from backports import zstd
    return zstd.decompress(data)


def _decompress_chunk(data: bytes, compression: str, size: int) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        return _zstd_decompress(data)
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(data)
    raise BagError(f'unsupported mcap chunk compression {compression!r}')


def _deliver(sinks, topic, msgtype, buf, starts, lens, log_times, message_zstd: bool):
    if message_zstd:
        b = buf.tobytes() if isinstance(buf, np.ndarray) else bytes(buf)
        raws = [_zstd_decompress(b[s:s + n]) for s, n in zip(starts.tolist(), lens.tolist())]
        lens = np.array([len(r) for r in raws], np.int64)
        starts = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.int64)
        buf = np.frombuffer(b''.join(raws), np.uint8)
    sinks[topic].add(buf, starts, lens, log_times, msgtype)


class _McapState:
    def __init__(self):
        self.schemas: dict[int, tuple[str, str, str]] = {}
        self.channels: dict[int, tuple[str, int]] = {}   # id -> (topic, schema id)
        self.counts: dict[int, int] = {}
        self.errors: list[str] = []


def _scan_records(view: memoryview, begin: int, end: int, state: _McapState, msgs: dict):
    """Python walk over records in view[begin:end]; messages appended to msgs[cid]."""
    pos = begin
    while pos < end:
        if pos + 9 > end:
            raise BagError('record header cut')
        op = view[pos]
        (ln,) = _U64(view, pos + 1)
        body = pos + 9
        if body + ln > end:
            raise BagError('record cut')
        if op == 0x05:
            cid, _, log_time, _ = _HIQQ(view, body)
            msgs.setdefault(cid, []).append((log_time, body + 22, ln - 22))
        elif op == 0x03:
            _schema_record(view[body:body + ln], state)
        elif op == 0x04:
            _channel_record(view[body:body + ln], state)
        pos = body + ln
    return pos


def _string(v: memoryview, pos: int):
    (n,) = _U32(v, pos)
    return bytes(v[pos + 4:pos + 4 + n]).decode(), pos + 4 + n


def _schema_record(v: memoryview, state: _McapState):
    (sid,) = _U16(v, 0)
    name, pos = _string(v, 2)
    encoding, pos = _string(v, pos)
    (n,) = _U32(v, pos)
    data = bytes(v[pos + 4:pos + 4 + n]).decode(errors='replace')
    state.schemas[sid] = (name, encoding, data)
    if encoding in ('ros2msg', 'ros2idl') and data:
        _MSGDEFS.setdefault(name, (encoding, data))


def _channel_record(v: memoryview, state: _McapState):
    cid, sid = struct.unpack_from('<HH', v, 0)
    topic, _ = _string(v, 4)
    state.channels[cid] = (topic, sid)


def _read_mcap(path: Path, sinks, contents: BagContents, message_zstd=False) -> PartReport:
    size = path.stat().st_size
    state = _McapState()
    per_chunk: list[dict] = []          # cid -> (buf, starts, lens, log_times) for wanted
    note = ''
    complete = False
    pos = 0
    with path.open('rb') as f:
        if f.read(8) != MCAP_MAGIC:
            raise NotABagError(f'{path}: not an mcap file (bad magic)')
        pos = 8
        pending = None                   # (chunk bytes, {cid: (times, offsets)})

        def finish(pending):
            if pending is not None:
                per_chunk.append(_finish_chunk(pending[0], pending[1], state, sinks))

        while True:
            head = f.read(9)
            if not head:
                note = (f'mcap summary and footer missing (writer did not close the file); '
                        f'all {size} bytes scanned')
                break
            if len(head) < 9:
                note = f'mcap cut inside a record header at byte {pos} of {size}'
                break
            op = head[0]
            (ln,) = _U64(head, 1)
            if pos + 9 + ln > size:
                note = (f'mcap cut inside a record (op 0x{op:02x}) at byte {pos} of {size}'
                        + (', the last chunk is lost' if op == 0x06 else ''))
                break
            if op == 0x06:
                finish(pending)
                pending = None
                rec = f.read(ln)
                try:
                    pending = (_chunk_data(rec), {})
                except BagError as exc:
                    note = f'bad mcap chunk at byte {pos}: {exc}'
                    break
            elif op == 0x07:
                rec = f.read(ln)
                if pending is not None:
                    (cid,) = _U16(rec, 0)
                    (nbytes,) = _U32(rec, 2)
                    arr = np.frombuffer(rec, dtype='<u8', count=nbytes // 8, offset=6)
                    pending[1][cid] = arr.reshape(-1, 2)
            elif op in (0x03, 0x04, 0x05):
                finish(pending)
                pending = None
                rec = f.read(ln)
                v = memoryview(rec)
                if op == 0x03:
                    _schema_record(v, state)
                elif op == 0x04:
                    _channel_record(v, state)
                else:
                    cid, _, log_time, _ = _HIQQ(v, 0)
                    data = np.frombuffer(rec, np.uint8)
                    per_chunk.append({cid: (data, np.array([22]), np.array([ln - 22]),
                                            np.array([log_time]))})
                    state.counts[cid] = state.counts.get(cid, 0) + 1
            elif op in (0x0F, 0x02):
                pos += 9 + ln
                f.seek(max(size - 8, 0))
                complete = f.read(8) == MCAP_MAGIC and size - pos >= 8
                if not complete:
                    note = ('mcap summary or footer cut (all data records before them are '
                            'intact and read)')
                break
            else:
                f.seek(ln, 1)
            pos += 9 + ln
        finish(pending)
    # deliver in file order; map channels to topics now that all channel records are known
    for cid, (topic, sid) in state.channels.items():
        name = state.schemas.get(sid, ('', '', ''))[0]
        contents.topic_types.setdefault(topic, name)
        contents.topic_counts[topic] = contents.topic_counts.get(topic, 0) + \
            state.counts.get(cid, 0)
    for chunk in per_chunk:
        for cid, (buf, starts, lens, times) in chunk.items():
            if cid not in state.channels:
                continue
            topic, sid = state.channels[cid]
            if topic in sinks and len(starts):
                msgtype = state.schemas.get(sid, ('', '', ''))[0]
                _deliver(sinks, topic, msgtype, buf, starts, lens, times, message_zstd)
    messages = sum(state.counts.values())
    if state.errors:
        note = '; '.join(([note] if note and not complete else []) + state.errors)
        complete = False
    return PartReport(str(path), 'mcap', complete, messages, None, pos, size,
                      '' if complete else note)


def _chunk_data(rec: bytes) -> np.ndarray:
    if len(rec) < 40:
        raise BagError('chunk record too short')
    _, _, usize, crc = struct.unpack_from('<QQQI', rec, 0)
    (clen,) = _U32(rec, 28)
    compression = rec[32:32 + clen].decode()
    (dlen,) = _U64(rec, 32 + clen)
    start = 40 + clen
    if start + dlen > len(rec):
        raise BagError('chunk data exceeds its record')
    data = _decompress_chunk(rec[start:start + dlen], compression, usize)
    if len(data) != usize:
        raise BagError(f'chunk size {len(data)} != {usize}')
    if crc and zlib.crc32(data) != crc:
        raise BagError('chunk CRC mismatch')
    return np.frombuffer(data, np.uint8)


def _finish_chunk(data: np.ndarray, index: dict, state: _McapState, sinks) -> dict:
    """Messages of one chunk per channel: (buf, data starts, data lens, log times)."""
    size = len(data)
    view = memoryview(data)
    found: dict[int, tuple] = {}
    if index:
        cids = np.concatenate([np.full(len(v), c, np.int64) for c, v in index.items()])
        offs = np.concatenate([v[:, 1] for v in index.values()]).astype(np.int64)
        times = np.concatenate([v[:, 0] for v in index.values()]).astype(np.int64)
        valid = (offs >= 0) & (offs + 31 <= size)
        if valid.all() and (data[offs] == 0x05).all():
            reclen = _gather(data, offs + 1, _AR8, '<u8').astype(np.int64)
            order = np.argsort(offs, kind='stable')
            so, se = offs[order], (offs + 9 + reclen)[order]
            if (se <= size).all() and (so[1:] >= se[:-1]).all():
                # records between indexed messages (schemas, channels, unindexed messages)
                gap_starts = np.concatenate([[0], se])
                gap_ends = np.concatenate([so, [size]])
                extra: dict[int, list] = {}
                for b, e in zip(gap_starts[gap_starts < gap_ends].tolist(),
                                gap_ends[gap_starts < gap_ends].tolist()):
                    _scan_records(view, b, e, state, extra)
                for cid in np.unique(cids).tolist():
                    sel = cids == cid
                    state.counts[cid] = state.counts.get(cid, 0) + int(sel.sum())
                    if _wanted(cid, state, sinks):
                        o = offs[sel]
                        t = times[sel]
                        srt = np.argsort(o, kind='stable')    # file order
                        o, t = o[srt], t[srt]
                        found[cid] = (data, o + 31, reclen[sel][srt] - 22, t)
                for cid, items in extra.items():
                    _merge_scanned(found, cid, items, data, state, sinks)
                return found
    # no (usable) index: walk the chunk
    scanned: dict[int, list] = {}
    try:
        _scan_records(view, 0, size, state, scanned)
    except BagError as exc:
        state.errors.append(f'damaged chunk ({exc}); read up to the damage')
    for cid, items in scanned.items():
        _merge_scanned(found, cid, items, data, state, sinks)
    return found


def _wanted(cid: int, state: _McapState, sinks) -> bool:
    ch = state.channels.get(cid)
    return ch is None or ch[0] in sinks


def _merge_scanned(found, cid, items, data, state, sinks):
    state.counts[cid] = state.counts.get(cid, 0) + len(items)
    if not _wanted(cid, state, sinks):
        return
    arr = np.array(items, dtype=np.int64).reshape(-1, 3)
    if cid in found:
        _, s, n, t = found[cid]
        arr = np.concatenate([np.stack([t, s, n], axis=1), arr])
        arr = arr[np.argsort(arr[:, 1], kind='stable')]
    found[cid] = (data, arr[:, 1], arr[:, 2], arr[:, 0])


def _read_sqlite(path: Path, sinks, contents: BagContents, message_zstd=False) -> PartReport:
    size = path.stat().st_size
    sidecars = [Path(f'{path}{s}') for s in ('-journal', '-wal')]
    tmp = None
    note = ''
    complete = True
    try:
        target = path
        hot = [s for s in sidecars if s.exists() and s.stat().st_size > 0]
        if hot:
            # a hot journal/WAL: let sqlite roll back/replay on a copy, never on the input
            tmp = tempfile.TemporaryDirectory(prefix='cglp-bag-')
            target = Path(tmp.name) / path.name
            shutil.copy2(path, target)
            for s in hot:
                shutil.copy2(s, Path(tmp.name) / s.name)
            note = f'{hot[0].name} present (writer did not close): uncommitted data rolled back'
            complete = False
        uri = f'file:{target}?mode=ro' if tmp is None else f'file:{target}'
        try:
            con = sqlite3.connect(uri, uri=True)
            topics = con.execute('SELECT id, name, type FROM topics').fetchall()
        except sqlite3.DatabaseError as exc:
            return PartReport(str(path), 'sqlite3', False, 0, None, 0, size,
                              f'sqlite3 database unreadable ({_one_line(exc)})')
        try:
            for typ, enc, text in con.execute(
                    'SELECT topic_type, encoding, encoded_message_definition '
                    'FROM message_definitions'):
                if text:
                    _MSGDEFS.setdefault(typ, (enc, text))
        except sqlite3.DatabaseError:
            pass
        by_id = {i: (name, typ) for i, name, typ in topics}
        for _, (name, typ) in by_id.items():
            contents.topic_types.setdefault(name, typ)
            contents.topic_counts.setdefault(name, 0)
        wanted = [i for i, (name, _) in by_id.items() if name in sinks]
        rows_total = 0
        batch: dict[int, list] = {i: [] for i in wanted}
        try:
            counts = dict(con.execute('SELECT topic_id, count(*) FROM messages GROUP BY topic_id')
                          .fetchall())
        except sqlite3.DatabaseError as exc:
            counts = {}
            complete = False
            note = note or f'sqlite3 database damaged ({_one_line(exc)})'
        try:
            if wanted:
                q = ('SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN (%s)'
                     % ','.join('?' * len(wanted)))
                for tid, ts, data in con.execute(q, wanted):
                    batch[tid].append((ts, data))
                    rows_total += 1
        except sqlite3.DatabaseError as exc:
            complete = False
            note = (f'sqlite3 database damaged ({_one_line(exc)}); {rows_total} messages of the '
                    'requested topics read before the damage')
            counts = {}
        con.close()
    finally:
        if tmp is not None:
            tmp.cleanup()
    if not counts:
        counts = {tid: len(rows) for tid, rows in batch.items()}
    for tid, n in counts.items():
        if tid in by_id:
            contents.topic_counts[by_id[tid][0]] = contents.topic_counts.get(by_id[tid][0], 0) + n
    for tid, rows in batch.items():
        if not rows:
            continue
        raws = [r[1] for r in rows]
        lens = np.fromiter((len(r) for r in raws), np.int64, len(raws))
        starts = np.zeros(len(raws), np.int64)
        np.cumsum(lens[:-1], out=starts[1:])
        times = np.fromiter((r[0] for r in rows), np.int64, len(rows))
        name, typ = by_id[tid]
        _deliver(sinks, name, typ, np.frombuffer(b''.join(raws), np.uint8), starts, lens, times,
                 message_zstd)
    return PartReport(str(path), 'sqlite3', complete, sum(counts.values()), None, size, size,
                      note)


def _read_with_rosbags(bagdir: Path, sinks, contents: BagContents):
    from rosbags.rosbag2 import Reader
    try:
        reader = Reader(bagdir)
        reader.open()
    except Exception as exc:  # noqa: BLE001 - ReaderError, FileNotFoundError
        raise TruncatedBagError(f'{bagdir}: rosbags cannot open it ({_one_line(exc)})') from None
    try:
        for c in reader.connections:
            contents.topic_types.setdefault(c.topic, c.msgtype)
            contents.topic_counts[c.topic] = contents.topic_counts.get(c.topic, 0) + c.msgcount
            if c.msgdef.data:
                _MSGDEFS.setdefault(c.msgtype, ('ros2msg' if c.msgdef.format.name == 'MSG'
                                                else 'ros2idl', c.msgdef.data))
        conns = [c for c in reader.connections if c.topic in sinks]
        raws: dict[str, list] = {c.topic: [] for c in conns}
        times: dict[str, list] = {c.topic: [] for c in conns}
        types = {c.topic: c.msgtype for c in conns}
        for conn, ts, data in reader.messages(conns):
            raws[conn.topic].append(data)
            times[conn.topic].append(ts)
        for topic, rs in raws.items():
            if not rs:
                continue
            lens = np.fromiter((len(r) for r in rs), np.int64, len(rs))
            starts = np.zeros(len(rs), np.int64)
            np.cumsum(lens[:-1], out=starts[1:])
            sinks[topic].add(np.frombuffer(b''.join(rs), np.uint8), starts, lens,
                             np.array(times[topic], np.int64), types[topic])
        contents.parts.append(PartReport(str(bagdir), 'rosbags', True, reader.message_count,
                                         reader.message_count, 0, 0))
    finally:
        reader.close()


# --------------------------------------------------------------------------- signals

def read_signal(path, topic: str, field: str = 'position[0]', *, recover: bool = False,
                engine: str = 'fast'):
    """``(stamps_s, values)`` numpy arrays of one field of ``topic``, sorted by stamp.

    Stamps are header stamps (bag receive times for types without header).
    Raises :class:`MissingTopicError`, :class:`EmptyBagError`,
    :class:`TruncatedBagError` (unless ``recover``), :class:`NotABagError`.
    """
    sink = FieldSink(field)
    contents = read_bag(path, {topic: sink}, engine=engine)
    _check_contents(contents, recover)
    if sink.count == 0:
        raise MissingTopicError(f'{path}: no messages on {topic}; {_topic_list(contents)}')
    stamps, values, _ = sink.arrays()
    order = np.argsort(stamps, kind='stable')
    return stamps[order] / 1e9, values[order]


def _topic_list(contents: BagContents) -> str:
    if not contents.topic_counts:
        return 'the bag has no topics'
    items = ', '.join(f'{t} ({n})' for t, n in sorted(contents.topic_counts.items()))
    return f'topics in the bag: {items}'


def _check_contents(contents: BagContents, recover: bool) -> None:
    total = contents.message_count
    if contents.truncated:
        what = '; '.join(contents.notes)
        if not recover:
            raise TruncatedBagError(
                f'{contents.path}: truncated bag: {what}; {total} messages readable '
                f'(use --recover / recover=True to analyse them)', readable=total)
        if total == 0:
            raise TruncatedBagError(f'{contents.path}: truncated bag: {what}; '
                                    'no messages readable', readable=0)
    elif total == 0:
        raise EmptyBagError(f'{contents.path}: empty bag: 0 messages '
                            f'({_topic_list(contents)})')


# --------------------------------------------------------------------------- analysis

@dataclass
class BagAnalysis:
    """Tracking-error summary of one bag (``to_dict()`` for JSON)."""

    path: str
    source: str                     # 'error' or 'reference-position'
    topics_used: list[str]
    field: str
    storage: str
    samples: int
    e_rms_nm: float
    e_max_nm: float
    skip_s: float                   # leading seconds left out of e_rms_nm / e_max_nm
    e_mean_nm: float
    t_start_s: float
    t_end_s: float
    span_s: float
    fs_hz: float | None
    fs_inferred: bool
    expected_samples: int | None
    gaps: int
    missing_samples: int
    largest_gap_samples: int
    duplicates: int
    out_of_order: int
    unmatched: dict[str, int]
    diagnostics: dict
    bag_messages: int               # messages in the bag (all topics) as read
    topic_counts: dict[str, int]
    parts: int
    complete: bool
    notes: list[str]
    stamp_source: str               # 'header' or 'bag'
    t: np.ndarray = field(repr=False, default=None)    # sample times [s]
    e: np.ndarray = field(repr=False, default=None)    # error [m]

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop('t')
        d.pop('e')
        return d


def infer_fs(stamps_ns: np.ndarray) -> float | None:
    """Sample rate from stamps: 1 / mean of the regular steps (steps < 1.5 x median)."""
    s = np.unique(stamps_ns)
    if len(s) < 2:
        return None
    d = np.diff(s).astype(np.float64)
    med = float(np.median(d))
    regular = d[d < 1.5 * med]
    fs = 1e9 / float(regular.mean())
    nearest = round(fs)
    if nearest and abs(fs - nearest) <= 1e-6 * fs:
        fs = float(nearest)
    return fs


def _gap_stats(stamps_ns: np.ndarray, fs: float | None):
    if fs is None or len(stamps_ns) < 2:
        return 0, 0, 0
    steps = np.rint(np.diff(stamps_ns).astype(np.float64) * fs / 1e9).astype(np.int64)
    big = steps > 1
    return int(big.sum()), int((steps[big] - 1).sum()), int(steps.max(initial=0) - 1) \
        if big.any() else 0


def summarize_diagnostics(sink: RawSink | None) -> dict:
    """Counts of /diagnostics statuses by level and by (level, name, message)."""
    out = {'messages': 0, 'statuses': 0, 'levels': {}, 'entries': []}
    if sink is None or not len(sink):
        return out
    store = _jazzy_store()
    entries: dict[tuple, int] = {}
    levels: dict[str, int] = {}
    for raw in sink.raws:
        try:
            msg = store.deserialize_cdr(raw, DIAGNOSTIC_ARRAY)
        except Exception as exc:  # noqa: BLE001
            raise BagError(f'cannot decode a {DIAGNOSTIC_ARRAY} message: {_one_line(exc)}') \
                from None
        out['messages'] += 1
        for st in msg.status:
            lvl = st.level if isinstance(st.level, int) else int.from_bytes(st.level, 'little')
            name = LEVELS.get(lvl, str(lvl))
            levels[name] = levels.get(name, 0) + 1
            key = (name, st.name, st.message)
            entries[key] = entries.get(key, 0) + 1
            out['statuses'] += 1
    out['levels'] = levels
    out['entries'] = [{'level': k[0], 'name': k[1], 'message': k[2], 'count': n}
                      for k, n in sorted(entries.items(), key=lambda kv: (-kv[1], kv[0]))]
    return out


def _present(contents: BagContents, topic: str | None) -> bool:
    return bool(topic) and contents.topic_counts.get(topic, 0) > 0


def _metadata_counts(path: Path) -> dict[str, int] | None:
    """Topic counts from metadata.yaml files, if every unit has one (to pick what to read)."""
    try:
        units = _bag_units(path)
    except BagError:
        return None
    counts: dict[str, int] = {}
    for _, meta, _ in units:
        if meta is None:
            return None
        try:
            info = _load_metadata(meta)
        except BagError:
            return None
        for t in info.get('topics_with_message_count') or []:
            name = t['topic_metadata']['name']
            counts[name] = counts.get(name, 0) + int(t.get('message_count', 0))
    return counts


def analyze_bag(path, error_topic: str | None = T.ERROR, reference_topic: str | None = T.REFERENCE,
                position_topic: str | None = T.ENCODER, fs: float | None = None, *,
                diagnostics_topic: str | None = T.DIAGNOSTICS, field: str = 'position[0]',
                source: str = 'auto', recover: bool = False,
                engine: str = 'fast', skip_s: float = 0.0) -> BagAnalysis:
    """Tracking error of one bag: from ``error_topic``, or ``reference - position`` by stamp.

    ``source``: 'auto' (error topic if it has messages, else r - y), 'error'
    or 'reference-position'.  ``fs`` [Hz] overrides the rate inferred from
    the stamps.  ``skip_s`` leaves the first seconds out of e_RMS and max|e|
    with :func:`cglp_core.sim.metrics.metrics`, the simulator's own rule (its
    default, 0.1 s, makes a bag comparable with ``cglp simulate``).  Raises a
    :class:`BagError` subclass for unusable input.
    """
    if source not in ('auto', 'error', 'reference-position'):
        raise ValueError(f'source: {source!r} is not auto, error or reference-position')
    if fs is not None and not (math.isfinite(fs) and fs > 0):
        raise ValueError(f'fs: {fs!r} must be a positive number of Hz')
    if engine not in ('fast', 'rosbags'):
        raise ValueError(f'engine: {engine!r} is not fast or rosbags')
    if not (math.isfinite(skip_s) and skip_s >= 0):
        raise ValueError(f'skip_s: {skip_s!r} must be a number of seconds >= 0')
    path = Path(path)
    meta_counts = _metadata_counts(path)
    sinks: dict = {}
    want_error = source in ('auto', 'error') and error_topic
    want_ry = source == 'reference-position' or (
        source == 'auto' and (meta_counts is None or not meta_counts.get(error_topic)))
    if want_error:
        sinks[error_topic] = FieldSink(field)
    if want_ry:
        for t in (reference_topic, position_topic):
            if not t:
                raise ValueError('reference and position topics are needed for r - y')
            sinks.setdefault(t, FieldSink(field))
    diag = None
    if diagnostics_topic:
        diag = sinks.setdefault(diagnostics_topic, RawSink())
    contents = read_bag(path, sinks, engine=engine)
    _check_contents(contents, recover)

    unmatched: dict[str, int] = {}
    if want_error and sinks[error_topic].count:
        used, src = [error_topic], 'error'
        stamps, e, _ = sinks[error_topic].arrays()
        header = sinks[error_topic].header_stamps
    elif want_ry and sinks[reference_topic].count and sinks[position_topic].count:
        used, src = [reference_topic, position_topic], 'reference-position'
        rs, rv, _ = sinks[reference_topic].arrays()
        ys, yv, _ = sinks[position_topic].arrays()
        header = sinks[reference_topic].header_stamps and sinks[position_topic].header_stamps
        ru, ri = np.unique(rs, return_index=True)
        yu, yi = np.unique(ys, return_index=True)
        stamps, ia, ib = np.intersect1d(ru, yu, assume_unique=True, return_indices=True)
        e = rv[ri[ia]] - yv[yi[ib]]
        unmatched = {reference_topic: int(len(rs) - len(stamps)),
                     position_topic: int(len(ys) - len(stamps))}
        if len(stamps) == 0:
            raise MissingTopicError(f'{path}: {reference_topic} and {position_topic} share no '
                                    'stamp; cannot form e = r - y')
    else:
        if source == 'error':
            what = f'no messages on {error_topic}'
        elif source == 'reference-position':
            what = f'no messages on both {reference_topic} and {position_topic}'
        else:
            what = (f'no messages on {error_topic}, nor on both {reference_topic} and '
                    f'{position_topic}')
        raise MissingTopicError(f'{path}: {what}; {_topic_list(contents)} (choose topics with '
                                '--error-topic or --reference-topic/--position-topic)')

    out_of_order = int((np.diff(stamps) < 0).sum()) if len(stamps) > 1 else 0
    order = np.argsort(stamps, kind='stable')
    stamps, e = stamps[order], e[order]
    duplicates = int((np.diff(stamps) == 0).sum()) if len(stamps) > 1 else 0
    fs_used = float(fs) if fs is not None else infer_fs(stamps)
    gaps, missing, largest = _gap_stats(stamps, fs_used)
    t = stamps / 1e9
    span = float(t[-1] - t[0])
    expected = int(round(span * fs_used)) + 1 if fs_used else None
    if skip_s:
        from cglp_core.sim.metrics import metrics
        m = metrics(e, fs_used or 1.0, skip_s)
        rms, e_max = m['e_rms'], m['e_max']
    else:
        rms, e_max = float(np.sqrt(np.mean(np.square(e)))), float(np.max(np.abs(e)))
    return BagAnalysis(
        path=str(path), source=src, topics_used=used, field=field, storage=contents.storage,
        samples=int(len(e)), e_rms_nm=rms * 1e9, e_max_nm=e_max * 1e9, skip_s=float(skip_s),
        e_mean_nm=float(np.mean(e)) * 1e9, t_start_s=float(t[0]), t_end_s=float(t[-1]),
        span_s=span, fs_hz=fs_used, fs_inferred=fs is None, expected_samples=expected,
        gaps=gaps, missing_samples=missing, largest_gap_samples=largest,
        duplicates=duplicates, out_of_order=out_of_order, unmatched=unmatched,
        diagnostics=summarize_diagnostics(diag), bag_messages=contents.message_count,
        topic_counts=dict(sorted(contents.topic_counts.items())), parts=len(contents.parts),
        complete=not contents.truncated, notes=list(contents.notes),
        stamp_source='header' if header else 'bag', t=t, e=e)


# --------------------------------------------------------------------------- plot

def amplitude_spectrum(e: np.ndarray, fs: float):
    """(f [Hz], single-sided amplitude [same unit as e]) with a Hann window, mean removed."""
    n = len(e)
    w = np.hanning(n) if n > 1 else np.ones(1)
    spec = np.fft.rfft((e - e.mean()) * w)
    amp = 2.0 * np.abs(spec) / w.sum()
    return np.fft.rfftfreq(n, 1.0 / fs), amp


def plot_analyses(analyses: list[BagAnalysis], path) -> None:
    """Error vs time and its amplitude spectrum, one line per bag, into ``path`` (png)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 7))
    for a in analyses:
        label = f'{Path(a.path).name}: RMS {a.e_rms_nm:.4g} nm'
        ax1.plot(a.t - a.t[0], a.e * 1e9, lw=0.6, label=label)
        if a.fs_hz and a.samples > 1:
            f, amp = amplitude_spectrum(a.e, a.fs_hz)
            ax2.loglog(f[1:], amp[1:] * 1e9, lw=0.6, label=label)
    ax1.set_xlabel('time since first sample [s]')
    ax1.set_ylabel('error e [nm]')
    ax1.grid(True, alpha=0.3)
    ax1.legend(fontsize=8)
    ax2.set_xlabel('frequency [Hz]')
    ax2.set_ylabel('|E(f)| amplitude [nm]')
    ax2.grid(True, which='both', alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def format_analysis(a: BagAnalysis) -> str:
    """Human-readable summary of one analysis (several lines)."""
    src = a.topics_used[0] if a.source == 'error' else f'{a.topics_used[0]} - {a.topics_used[1]}'
    fs = f'{a.fs_hz:.6g} Hz ({"inferred" if a.fs_inferred else "given"})' if a.fs_hz else 'n/a'
    lines = [
        f'{a.path}  [{a.storage}, {a.parts} file(s), {a.bag_messages} messages'
        f'{"" if a.complete else ", TRUNCATED"}]',
        f'  signal       {src} {a.field} (stamps: {a.stamp_source})',
        f'  e_RMS        {a.e_rms_nm:.6g} nm',
        f'  max|e|       {a.e_max_nm:.6g} nm   (mean {a.e_mean_nm:.4g} nm)',
        f'  samples      {a.samples}' + (f' of {a.expected_samples} expected'
                                         if a.expected_samples else ''),
        f'  time span    {a.t_start_s:.6f} .. {a.t_end_s:.6f} s ({a.span_s:.6g} s), fs {fs}',
        f'  gaps         {a.gaps} ({a.missing_samples} missing samples, largest '
        f'{a.largest_gap_samples}), {a.duplicates} duplicate(s), '
        f'{a.out_of_order} out of order',
    ]
    if a.unmatched and any(a.unmatched.values()):
        lines.append('  unmatched    ' + ', '.join(f'{t}: {n}' for t, n in a.unmatched.items()))
    d = a.diagnostics
    if d['messages']:
        levels = ', '.join(f'{k} {v}' for k, v in sorted(d['levels'].items()))
        lines.append(f'  diagnostics  {d["messages"]} messages, {d["statuses"]} statuses '
                     f'({levels})')
        for ent in d['entries'][:10]:
            lines.append(f'    {ent["count"]:>6} x {ent["level"]:<5} {ent["name"]}: '
                         f'{ent["message"]}')
    else:
        lines.append('  diagnostics  none')
    for note in a.notes:
        lines.append(f'  note         {note}')
    return '\n'.join(lines)


# --------------------------------------------------------------------------- writing

def joint_state_cdr(stamp_ns: int, position=(), velocity=(), effort=(), names=(T.AXIS,),
                    frame_id: str = '') -> bytes:
    """Little-endian CDR of a ``sensor_msgs/JointState`` (what rclpy puts on the wire)."""
    out = bytearray(b'\x00\x01\x00\x00')

    def align(n):
        pad = (-(len(out) - 4)) % n
        out.extend(b'\x00' * pad)

    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    out += struct.pack('<iI', sec, nsec)
    fid = frame_id.encode() + b'\x00'
    out += struct.pack('<I', len(fid)) + fid
    align(4)
    out += struct.pack('<I', len(names))
    for name in names:
        align(4)
        b = name.encode() + b'\x00'
        out += struct.pack('<I', len(b)) + b
    for seq in (position, velocity, effort):
        align(4)
        out += struct.pack('<I', len(seq))
        if len(seq):
            align(8)
            out += struct.pack(f'<{len(seq)}d', *seq)
    return bytes(out)


def write_signal_bag(path, signals: dict, *, storage: str = 'mcap', diagnostics=(),
                     diagnostics_topic: str = T.DIAGNOSTICS, command_topic: str | None = None):
    """Write a rosbag2 bag of one-joint JointState signals with rosbags (tests, benchmarks).

    ``signals``: topic -> (stamps_ns, values) written as position[0] (or
    effort[0] for ``command_topic``), bag time = stamp, topics interleaved by
    sample.  ``diagnostics``: iterable of (stamp_ns, [(level, name, message)]).
    Returns the number of messages written.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    store = _jazzy_store()
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    writer = Writer(path, version=9, storage_plugin=plugin)
    writer.open()
    count = 0
    try:
        conns = {t: writer.add_connection(t, JOINT_STATE, typestore=store) for t in signals}
        templates, value_at = [], []
        marker = struct.unpack('<d', b'cglp\xfe\xed\xfa\xce')[0]
        for t in signals:
            eff = t == command_topic
            sample = joint_state_cdr(0, () if eff else (marker,), (), (marker,) if eff else ())
            templates.append(sample)
            value_at.append(sample.index(struct.pack('<d', marker)))
        merged = []
        for t, (stamps, values) in signals.items():
            stamps = np.asarray(stamps, np.int64)
            values = np.asarray(values, np.float64)
            merged.append((stamps, np.full(len(stamps), list(signals).index(t)), values))
        stamps = np.concatenate([m[0] for m in merged])
        which = np.concatenate([m[1] for m in merged])
        values = np.concatenate([m[2] for m in merged])
        order = np.lexsort((which, stamps))
        topics = list(signals)
        conn_list = [conns[t] for t in topics]
        write = writer.write
        pack_stamp = struct.Struct('<iI').pack_into
        pack_value = struct.Struct('<d').pack_into
        for st, w, v in zip(stamps[order].tolist(), which[order].tolist(),
                            values[order].tolist()):
            raw = bytearray(templates[w])
            pack_stamp(raw, 4, *divmod(st, 1_000_000_000))
            pack_value(raw, value_at[w], v)
            write(conn_list[w], st, bytes(raw))
            count += 1
        diagnostics = list(diagnostics)
        if diagnostics:
            conn = writer.add_connection(diagnostics_topic, DIAGNOSTIC_ARRAY, typestore=store)
            types = store.types
            for st, statuses in diagnostics:
                sec, nsec = divmod(int(st), 1_000_000_000)
                msg = types[DIAGNOSTIC_ARRAY](
                    header=types['std_msgs/msg/Header'](
                        stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec),
                        frame_id=''),
                    status=[types['diagnostic_msgs/msg/DiagnosticStatus'](
                        level=lvl, name=name, message=message, hardware_id='', values=[])
                        for lvl, name, message in statuses])
                writer.write(conn, int(st), bytes(store.serialize_cdr(msg, DIAGNOSTIC_ARRAY)))
                count += 1
    except BaseException:
        writer.abort()
        raise
    writer.close()
    return count
