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
The one way cglp reads bags: :func:`open_bag`, :func:`read_signal`, :func:`read_bag`.

Accepted inputs (``path``):

* a rosbag2 bag directory (``metadata.yaml`` + ``.mcap`` or ``.db3`` files),
  written by the ``recorder`` node (``<name>_0.mcap``, ``<name>_1.mcap``,
  ...), by ``ros2 bag record`` or by rosbags;
* an older recorder output directory whose subdirectories are bags
  (``split_0000/``, ``split_0001/``, ...), read in name order as one recording;
* a bare ``.mcap`` or ``.db3`` file, or a bag directory whose
  ``metadata.yaml`` is missing (recorder killed): these are *truncated* inputs.

A bag directory is checked against its metadata.yaml: every listed file
present, listed once and holding the messages its ``files:`` entry and the
per-topic counts say; a storage file in the directory that metadata.yaml
does not list (the file open when the recorder was killed, or one copied in)
is read too and noted.  A split bag whose metadata.yaml is missing or
unreadable is read against the metadata :func:`cglp_ros.bag.reindex.reindex`
rebuilds from its files (in memory; the bag is then truncated: lost files
cannot be told).

Reading never raises for missing or damaged data: :class:`BagContents` lists
what is missing in ``notes`` (naming the file, chunk or row), and
:func:`check_contents` turns that into a :class:`TruncatedBagError` unless the
caller asked to recover.  Each file is read by its storage module
(:mod:`~cglp_ros.bag.storage_mcap`, :mod:`~cglp_ros.bag.storage_sqlite3`), or
a whole bag by :mod:`~cglp_ros.bag.storage_rosbags` with ``engine='rosbags'``.
Message definitions found in the files are kept per reader
(:class:`~cglp_ros.bag.msgtypes.MessageTypes`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
import re
import tempfile

from cglp_core.errors import ParameterError
from cglp_ros.bag.errors import (
    BagError,
    EmptyBagError,
    MissingTopicError,
    NotABagError,
    one_line,
    TruncatedBagError,
)
from cglp_ros.bag.layout import (
    checked_metadata,
    load_metadata,
    natural_key,
    numbered,
    numbering_gaps,
    storage_files,
)
from cglp_ros.bag.msgtypes import MessageTypes
from cglp_ros.bag.sinks import FieldSink
from cglp_ros.bag.storage import (
    decompress_file,
    MCAP_MAGIC,
    PartReport,
    SQLITE_MAGIC,
    storage_of_file,
)
from cglp_ros.bag.storage_mcap import McapReader
from cglp_ros.bag.storage_rosbags import RosbagsReader
from cglp_ros.bag.storage_sqlite3 import Sqlite3Reader
import numpy as np

__all__ = ['BagContents', 'BagReader', 'BagUnit', 'Signal', 'open_bag', 'read_bag',
           'read_signal', 'check_contents', 'topic_list', 'ENGINES']

ENGINES = ('fast', 'rosbags')
STORAGE_READERS = {'mcap': McapReader, 'sqlite3': Sqlite3Reader}
SPLIT_RE = re.compile(r'^split_(\d{4,})$')         # the recorder's split directories


@dataclass
class BagContents:
    """
    What one read found: per-topic counts and types, the parts, what is missing.

    ``notes`` lists data that is missing, cut or damaged (the bag is then
    *truncated*); ``info`` lists remarks that lose no data.
    """

    path: str
    storage: str = ''
    parts: list[PartReport] = field(default_factory=list)
    topic_types: dict[str, str] = field(default_factory=dict)
    topic_counts: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    info: list[str] = field(default_factory=list)
    metadata_found: bool = False

    @property
    def truncated(self) -> bool:
        """Return True if anything is missing, cut or damaged."""
        return bool(self.notes)

    @property
    def message_count(self) -> int:
        """Count the messages found, all topics."""
        return sum(self.topic_counts.values())


@dataclass(frozen=True)
class BagUnit:
    """One rosbag2 bag of the input: its directory, metadata.yaml (or None) and files."""

    directory: Path
    metadata: Path | None
    files: tuple[Path, ...] = ()


@dataclass
class Signal:
    """
    One field of one topic, sorted by stamp (stable: bag order among equal stamps).

    Attributes
    ----------
    stamps_ns : numpy.ndarray of int64
        Header stamps (bag times for types without header) [ns].
    values : numpy.ndarray of float64
        The field.
    log_times_ns : numpy.ndarray of int64
        Bag (receive) times [ns].
    header_stamps : bool
        Whether ``stamps_ns`` are header stamps.

    """

    stamps_ns: np.ndarray
    values: np.ndarray
    log_times_ns: np.ndarray
    header_stamps: bool = True

    @property
    def t(self) -> np.ndarray:
        """Return the stamps in seconds."""
        return self.stamps_ns / 1e9

    def samples(self, fs: float) -> np.ndarray:
        """Return the sample index ``round(stamp fs)`` of every value (``sample_of``)."""
        return np.rint(self.stamps_ns * fs * 1e-9).astype(np.int64)


def split_gaps(path: Path) -> list[str]:
    """
    List the recorder splits under ``path`` that are missing or empty, as notes.

    The recorder numbers its splits ``split_0000``, ``split_0001``, ... without
    holes, so a missing index means a deleted split; a split directory with no
    storage file means the writer stopped before anything reached the disk.
    (Splits missing at the end leave no trace here.)
    """
    if not path.is_dir() or (path / 'metadata.yaml').is_file():
        return []
    splits = {int(m.group(1)): d for d in path.iterdir()
              if d.is_dir() and (m := SPLIT_RE.match(d.name))}
    if not splits:
        return []
    notes = []
    width = len(next(iter(splits.values())).name) - len('split_')
    missing = [i for i in range(max(splits) + 1) if i not in splits]
    if missing:
        names = ', '.join(f'split_{i:0{width}d}' for i in missing[:5])
        notes.append(f'{path}: {len(missing)} split(s) missing ({names}'
                     f'{" ..." if len(missing) > 5 else ""}; the recorder numbers them '
                     f'0..{max(splits)} without holes)')
    for i, d in sorted(splits.items()):
        if not (d / 'metadata.yaml').is_file() and not storage_files(d):
            notes.append(f'{d}: empty split directory (the writer stopped before anything '
                         'reached the disk)')
    return notes


def bag_units(path: Path) -> list[BagUnit]:
    """List the bags an input path stands for (see the module docstring)."""
    if not path.exists():
        raise NotABagError(f'{path}: no such file or directory')
    if path.is_file():
        if path.name == 'metadata.yaml':
            return bag_units(path.parent)
        if storage_of_file(path) is None:
            raise NotABagError(f'{path}: not a rosbag2 bag (not an mcap or sqlite3 file, '
                               'not a bag directory)')
        return [BagUnit(path.parent, None, (path,))]
    if not path.is_dir():
        raise NotABagError(f'{path}: not a rosbag2 bag (not a regular file or directory)')
    meta = path / 'metadata.yaml'
    if meta.is_file():
        return [BagUnit(path, meta)]
    files = storage_files(path)
    if files:
        return [BagUnit(path, None, tuple(files))]
    subdirs = sorted([p for p in path.iterdir() if p.is_dir() and
                      ((p / 'metadata.yaml').is_file() or storage_files(p))], key=natural_key)
    if subdirs:
        return [unit for sub in subdirs for unit in bag_units(sub)]
    raise NotABagError(f'{path}: not a rosbag2 bag (no metadata.yaml, no .mcap/.db3 file, '
                       'no bag subdirectories)')


class BagReader:
    """
    A bag (or recorder directory, or storage file) opened for reading.

    Parameters
    ----------
    path : str or Path
        See the module docstring.
    engine : {'fast', 'rosbags'}
        ``'fast'``: own mcap scan and sqlite3 queries with vectorised CDR;
        ``'rosbags'``: ``rosbags.rosbag2.Reader`` (complete bags only).

    Raises
    ------
    NotABagError
        The path is not a bag.

    """

    def __init__(self, path, *, engine: str = 'fast'):
        if engine not in ENGINES:
            raise ParameterError(f'engine: {engine!r} is not fast or rosbags')
        self.path = Path(path)
        self.engine = engine
        self.units = bag_units(self.path)
        self.types = MessageTypes()                # this reader's message definitions
        self._metadata: dict[Path, dict] = {}
        self._survey: BagContents | None = None

    def metadata(self, unit: BagUnit) -> dict:
        """Return the parsed metadata.yaml of ``unit`` (cached)."""
        if unit.metadata not in self._metadata:
            self._metadata[unit.metadata] = load_metadata(unit.metadata)
        return self._metadata[unit.metadata]

    def metadata_counts(self) -> dict[str, int] | None:
        """Return topic -> messages listed in metadata.yaml, if every unit has a readable one."""
        counts: dict[str, int] = {}
        for unit in self.units:
            if unit.metadata is None:
                return None
            try:
                info = self.metadata(unit)
            except BagError:
                return None
            for name, (_, n) in info['_topics'].items():
                counts[name] = counts.get(name, 0) + n
        return counts

    def survey(self) -> BagContents:
        """Read every file without keeping a message: types, counts and notes (cached)."""
        if self._survey is None:
            self._survey = self.read({})
        return self._survey

    def topics(self) -> dict[str, str]:
        """Return topic -> message type, for every topic in the bag."""
        return dict(self.survey().topic_types)

    def counts(self) -> dict[str, int]:
        """Return topic -> messages found in the files (not what metadata.yaml claims)."""
        return dict(self.survey().topic_counts)

    def signal(self, topic: str, field: str = 'position[0]', *, recover: bool = False) -> Signal:
        """
        Read one field of ``topic``, sorted by stamp.

        Raises
        ------
        MissingTopicError, EmptyBagError, TruncatedBagError
            No messages on ``topic``; none at all; part of the bag is missing
            (unless ``recover``).
        BagError
            ``topic`` is relative (``cglp/error``) and in more than one
            namespace of the bag (:func:`cglp_ros.bag.names.resolve_topic`).

        """
        if topic and not topic.startswith('/'):
            from cglp_ros.bag.names import resolve_topic
            counts = self.metadata_counts()
            topic = resolve_topic(counts if counts is not None else self.topics(), topic,
                                  'the topic argument')
        sink = FieldSink(field)
        contents = self.read({topic: sink})
        check_contents(contents, recover)
        if sink.count == 0:
            raise MissingTopicError(f'{self.path}: no messages on {topic}; '
                                    f'{topic_list(contents)}')
        stamps, values, log_times = sink.arrays()
        order = np.argsort(stamps, kind='stable')
        return Signal(stamps[order], values[order], log_times[order], sink.header_stamps)

    def read(self, sinks: dict) -> BagContents:
        """
        Feed the messages of the topics in ``sinks`` (topic -> sink) to their sinks.

        Raises :class:`NotABagError` only; what is missing or damaged is in the
        returned contents' ``notes``.
        """
        contents = BagContents(str(self.path))
        contents.notes.extend(split_gaps(self.path))
        storages = set()
        for unit in self.units:
            if unit.metadata is None and self._rebuildable(unit):
                rebuilt = self._rebuilt_metadata(unit, contents)
                if rebuilt is not None:
                    storages.add(self._read_unit(unit, sinks, contents, rebuilt))
                    continue
            if unit.metadata is not None:
                try:
                    self.metadata(unit)
                except NotABagError as exc:
                    files = storage_files(unit.directory)
                    if not files:
                        raise
                    # as good as missing: the files are read without it (and the bag is
                    # truncated: what it should hold cannot be checked)
                    bare = BagUnit(unit.directory, None, tuple(files))
                    rebuilt = self._rebuilt_metadata(bare, contents, str(exc))
                    if rebuilt is not None:
                        storages.add(self._read_unit(bare, sinks, contents, rebuilt))
                        continue
                    contents.notes.append(f'{exc}; its {len(files)} storage file(s) are read '
                                          'without it (cglp bag reindex rebuilds it)')
                    storages |= self._read_bare(bare, sinks, contents,
                                                where='metadata.yaml unreadable')
                    continue
                contents.metadata_found = True
                storages.add(self._read_unit(unit, sinks, contents))
            else:
                storages |= self._read_bare(unit, sinks, contents)
        contents.storage = '+'.join(sorted(storages))
        return contents

    # ------------------------------------------------------------ units
    def _rebuildable(self, unit: BagUnit) -> bool:
        """Tell whether a bag directory without metadata.yaml is a split bag to reindex."""
        if self.path.is_file():
            return False
        return len(unit.files) > 1 or bool(numbered(unit.directory, unit.files))

    def _rebuilt_metadata(self, unit: BagUnit, contents: BagContents,
                          unreadable: str = '') -> dict | None:
        """
        Rebuild the missing metadata.yaml in memory, as ``cglp bag reindex`` would write it.

        The bag is then read against it like a bag whose metadata is stale: the
        files reindex leaves out (cut, damaged) are named and still read.
        """
        from cglp_ros.bag.reindex import reindex
        try:
            result = reindex(unit.directory, write=False)
        except BagError:
            return None
        if not result.files:
            return None
        contents.notes.extend(numbering_gaps(unit.directory, unit.files))
        what = unreadable if unreadable else f'{unit.directory}: metadata.yaml missing'
        contents.notes.append(
            f'{what}; rebuilt from the {len(result.files)} complete storage file(s) as cglp '
            'bag reindex would, but whether any files are lost cannot be told (cglp bag '
            'reindex writes it)')
        return checked_metadata(result.metadata, unit.directory / 'metadata.yaml (rebuilt)')

    def _read_unit(self, unit: BagUnit, sinks: dict, contents: BagContents,
                   info: dict | None = None) -> str:
        bagdir = unit.directory
        if info is None:
            meta, info = unit.metadata, self.metadata(unit)
        else:
            meta = bagdir / 'metadata.yaml (rebuilt)'

        storage = str(info.get('storage_identifier', ''))
        if storage not in STORAGE_READERS:
            raise NotABagError(f'{meta}: storage {storage!r} not supported (mcap, sqlite3)')
        expected = info['_topics']
        for name, (msgtype, _) in expected.items():
            contents.topic_types.setdefault(name, msgtype)
            contents.topic_counts.setdefault(name, 0)
        if self.engine == 'rosbags' and unit.metadata is not None:   # (rosbags needs the file)
            self._read_part(RosbagsReader(bagdir), sinks, contents)
            return storage
        listed = [bagdir / Path(str(x)).name for x in info.get('relative_file_paths') or []]
        rel = list(dict.fromkeys(listed))          # a file listed twice is read once
        for p in rel:
            if listed.count(p) > 1:
                contents.notes.append(f'{p.name} is listed {listed.count(p)} times in {meta} '
                                      '(read once)')
        mode = str(info.get('compression_mode') or '').lower()
        fmt = str(info.get('compression_format') or '').lower()
        per_file = {}
        for i, f in enumerate(info.get('files') or []):
            n = f.get('message_count') if isinstance(f, dict) else None
            if isinstance(n, bool) or not isinstance(n, int) or n < 0:
                # the bag's account of that file is broken: it cannot be checked
                contents.notes.append(f'{meta}: files: entry {i} has no usable message_count '
                                      f'({one_line(repr(n))[:60]}); that file cannot be checked')
                continue
            per_file[f.get('path')] = n
        missing = [p for p in rel if not p.exists()]
        for p in missing:
            n = per_file.get(p.name)
            lost = f' ({n} messages lost, as its files: entry says)' if isinstance(n, int) \
                else ''
            contents.notes.append(f'{p.name} listed in {meta} is missing{lost}')
        found: dict[str, int] = {}
        first_part = len(contents.parts)
        for p in rel:
            if p.exists():
                counts = self._read_file(p, storage, sinks, contents, mode, fmt,
                                         expected=per_file.get(p.name))
                for t, n in counts.items():
                    found[t] = found.get(t, 0) + n
        # Storage files metadata.yaml does not list: the file open when the writer was
        # killed (metadata is written after each closed file), or one copied in.  Read
        # them (the bag is incomplete or not what its metadata says either way).
        listed_names = {p.name for p in rel}
        unlisted = [p for p in storage_files(bagdir) if p.name not in listed_names]
        contents.notes.extend(numbering_gaps(bagdir, [*rel, *unlisted]))
        unlisted_found: dict[str, int] = {}
        for p in unlisted:
            before = len(contents.notes)
            contents.notes.append(f'{p.name} is in {bagdir} but not listed in {meta} (the file '
                                  'open when the recorder stopped, or a foreign file); read too')
            if storage_of_file(p) != storage:
                contents.notes[before] = (f'{p.name} is in {bagdir} but not listed in {meta}, '
                                          f'and is not an {storage} file: skipped')
                continue
            counts = self._read_file(p, storage, sinks, contents, '', '', expected=None,
                                     context='not in metadata.yaml')
            for t, n in counts.items():
                unlisted_found[t] = unlisted_found.get(t, 0) + n
        # Per topic, so that a message index pointing one topic's messages at another
        # (same total) is still caught.
        short = {name: (found.get(name, 0), n) for name, (_, n) in expected.items()
                 if found.get(name, 0) != n}
        for name, (got, n) in short.items():
            what = f'{n - got} lost' if got < n else f'{got - n} more than listed'
            contents.notes.append(f'{meta}: {name}: {got} of {n} messages listed found '
                                  f'({what})')
        for name in found:
            if name not in expected and found[name]:
                contents.notes.append(f'{meta}: {name}: {found[name]} messages in the listed '
                                      'files on a topic metadata.yaml does not list')
        total_expected = info.get('message_count', 0)
        read = sum(pr.messages for pr in contents.parts[first_part:]) - \
            sum(unlisted_found.values())
        if isinstance(total_expected, int) and read < total_expected and not (short or missing):
            contents.notes.append(f'{bagdir.name}: {read} of {total_expected} messages '
                                  'listed in metadata.yaml found')
        return storage

    def _read_bare(self, unit: BagUnit, sinks: dict, contents: BagContents,
                   where: str = '') -> set:
        storages = set()
        unreadable = bool(where)
        where = where or ('no metadata.yaml (bare storage file)' if self.path.is_file()
                          else 'metadata.yaml missing')
        if not self.path.is_file() and not unreadable:
            contents.notes.extend(numbering_gaps(unit.directory, unit.files))
            if self._rebuildable(unit):
                # the bag's own account of its files is gone: whether files were lost
                # (the last ones leave no hole in the numbering) cannot be told
                contents.notes.append(
                    f'{unit.directory}: metadata.yaml missing; the {len(unit.files)} storage '
                    'file(s) present are read, but whether any are lost cannot be told '
                    '(cglp bag reindex rebuilds it from them)')
        for p in unit.files:
            storage = storage_of_file(p)
            if storage is None:
                size = p.stat().st_size
                prefix = MCAP_MAGIC if p.suffix == '.mcap' else SQLITE_MAGIC
                if size < len(prefix) and prefix.startswith(p.read_bytes()):
                    what = f'{size}-byte file, nothing reached the disk before the writer stopped'
                else:
                    what = 'not an mcap/sqlite3 file, skipped'
                contents.notes.append(f'{unit.directory.name}/{p.name} ({where}): {what}')
                contents.parts.append(PartReport(str(p), p.suffix[1:], False, 0, None, 0, size,
                                                 what))
                continue
            storages.add(storage)
            self._read_file(p, storage, sinks, contents, '', '', expected=None, context=where)
            contents.info.append(f'{unit.directory.name}: {where}; read {p.name} directly '
                                 f'({contents.parts[-1].messages} messages)')
        return storages

    def _read_file(self, p: Path, storage: str, sinks: dict, contents: BagContents, mode: str,
                   fmt: str, expected, context: str = '') -> dict[str, int]:
        """Read one storage file into the sinks; its per-topic counts."""
        tmp = None
        try:
            read_path = p
            if mode == 'file':
                tmp = tempfile.TemporaryDirectory(prefix='cglp-bag-')
                read_path = Path(tmp.name) / p.stem
                decompress_file(p, read_path, fmt)
            if storage_of_file(read_path) != storage:
                # a file listed in metadata.yaml that is not what it claims: skip it
                size = p.stat().st_size
                note = f'not an {storage} file ({size} bytes), skipped'
                contents.notes.append(f'{p.parent.name}/{p.name}: {note}')
                contents.parts.append(PartReport(str(p), storage, False, 0, expected, 0, size,
                                                 note))
                return {}
            reader = STORAGE_READERS[storage](read_path, message_zstd=(mode == 'message'))
            counts = self._read_part(reader, sinks, contents, source=p)
        finally:
            if tmp is not None:
                tmp.cleanup()
        report = contents.parts[-1]
        report.expected = expected
        if isinstance(expected, int) and not isinstance(expected, bool) \
                and report.messages != expected and report.complete:
            report.complete = False
            report.note = (f'{report.messages} of {expected} messages found '
                           f'({expected - report.messages} lost)' if report.messages < expected
                           else f'{report.messages} messages, its files: entry in '
                           f'metadata.yaml says {expected} (not the file that was recorded?)')
        if not report.complete:
            where = f'{p.parent.name}/{p.name}' + (f' ({context})' if context else '')
            contents.notes.append(f'{where}: {report.note}')
        return counts

    def _read_part(self, reader, sinks: dict, contents: BagContents,
                   source: Path | None = None) -> dict[str, int]:
        """Run one storage reader: batches to sinks, counts and types to ``contents``."""
        for batch in reader.messages(sinks.keys()):
            if source is not None:
                batch.source = str(source)        # the input file, not a decompressed copy
            sinks[batch.topic].add(batch, self.types)
        counts = reader.counts()
        for topic, msgtype in reader.topics().items():
            contents.topic_types.setdefault(topic, msgtype)
        for topic, n in counts.items():
            contents.topic_counts[topic] = contents.topic_counts.get(topic, 0) + n
        report = reader.report()
        if source is not None:
            report.path = str(source)
        contents.parts.append(report)
        return counts


def open_bag(path, *, engine: str = 'fast') -> BagReader:
    """Open ``path`` (bag directory, older split recorder directory or storage file)."""
    return BagReader(path, engine=engine)


def read_bag(path, sinks: dict, *, engine: str = 'fast') -> BagContents:
    """Read the topics in ``sinks`` (topic -> sink) from ``path``; see :meth:`BagReader.read`."""
    return BagReader(path, engine=engine).read(sinks)


def read_signal(path, topic: str, field: str = 'position[0]', *, recover: bool = False,
                engine: str = 'fast'):
    """
    Read ``(stamps_s, values)`` of one field of ``topic``, sorted by stamp.

    Stamps are header stamps (bag receive times for types without header).

    Raises
    ------
    MissingTopicError, EmptyBagError, TruncatedBagError, NotABagError
        See :meth:`BagReader.signal`.

    """
    signal = BagReader(path, engine=engine).signal(topic, field, recover=recover)
    return signal.t, signal.values


def topic_list(contents: BagContents) -> str:
    """Describe the topics as ``'topics in the bag: /a (3), /b (0)'`` for error messages."""
    if not contents.topic_counts:
        return 'the bag has no topics'
    items = ', '.join(f'{t} ({n})' for t, n in sorted(contents.topic_counts.items()))
    return f'topics in the bag: {items}'


def check_contents(contents: BagContents, recover: bool) -> None:
    """Raise if the bag is truncated (unless ``recover`` and something is readable) or empty."""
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
                            f'({topic_list(contents)})')
