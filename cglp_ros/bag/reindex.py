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
Rebuild a bag's metadata.yaml from the storage files present, as ``ros2 bag reindex``.

:func:`reindex` reads every ``.mcap`` / ``.db3`` file of a bag directory (in
natural order: ``bag_2`` before ``bag_10``) with the storage readers the bag
reader uses, and writes a version 9 ``metadata.yaml`` listing the files that
are complete: per file its message count and time range (the ``files:``
entries), per topic its type, count, type hash and offered QoS (from the
files themselves: the mcap channel metadata or the sqlite3 ``topics`` table;
from the old metadata.yaml where a file lacks them).  A file that is cut,
damaged or not a storage file of the bag is left out and reported: it is
what ``cglp analyze --recover`` can still partly read.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
import sqlite3

from cglp_ros.bag.errors import BagError, NotABagError, one_line
from cglp_ros.bag.layout import load_metadata, storage_files
from cglp_ros.bag.msgtypes import MessageTypes
from cglp_ros.bag.storage import storage_of_file
from cglp_ros.bag.storage_mcap import McapReader
from cglp_ros.bag.storage_sqlite3 import Sqlite3Reader
from cglp_ros.bag.writer import bag_metadata, BagFileInfo, write_metadata

__all__ = ['FileSurvey', 'ReindexResult', 'reindex', 'survey_file']

_READERS = {'mcap': McapReader, 'sqlite3': Sqlite3Reader}


@dataclass
class FileSurvey:
    """What one storage file holds: per-topic counts, time range, topic metadata."""

    path: Path
    storage: str | None
    complete: bool
    note: str = ''
    counts: dict[str, int] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)
    qos: dict[str, list] = field(default_factory=dict)          # topic -> dumped QoS dicts
    hashes: dict[str, str] = field(default_factory=dict)
    formats: dict[str, str] = field(default_factory=dict)        # serialization format
    start_ns: int = 2**63 - 1
    end_ns: int = 0

    @property
    def message_count(self) -> int:
        """Count the messages in the file, all topics."""
        return sum(self.counts.values())


@dataclass
class ReindexResult:
    """What :func:`reindex` found and wrote."""

    path: Path
    files: list[FileSurvey]          # the files listed in the new metadata.yaml
    skipped: list[FileSurvey]        # left out, with the reason in ``note``
    metadata: dict                   # the new rosbag2_bagfile_information
    written: bool

    @property
    def message_count(self) -> int:
        """Count the messages in the listed files."""
        return sum(f.message_count for f in self.files)

    def summary(self) -> str:
        """Describe the result in a few lines (what ``cglp bag reindex`` prints)."""
        verb = 'wrote' if self.written else 'would write'
        lines = [f'{self.path}: {verb} metadata.yaml: {len(self.files)} file(s), '
                 f'{self.message_count} messages, '
                 f'{len(self.metadata["topics_with_message_count"])} topic(s)']
        for f in self.files:
            lines.append(f'  {f.path.name}: {f.message_count} messages')
        for f in self.skipped:
            lines.append(f'  {f.path.name}: skipped ({f.note})')
        return '\n'.join(lines)


def _parse_qos(text) -> list:
    """Offered QoS as stored in a file (a YAML string) -> the metadata v9 list."""
    if not text:
        return []
    from ruamel.yaml import YAML
    try:
        value = YAML(typ='safe').load(text)
    except Exception:  # noqa: BLE001 - a damaged string: no QoS rather than no bag
        return []
    return list(value) if isinstance(value, list) else []


def survey_file(path: Path, storage: str | None = None) -> FileSurvey:
    """
    Read one storage file fully: its counts, time range and topic metadata.

    ``storage`` is the bag's storage; a file of another kind is reported
    incomplete.  Never raises for a damaged file: ``complete`` and ``note``
    say what is wrong.
    """
    path = Path(path)
    kind = storage_of_file(path)
    if kind is None or (storage is not None and kind != storage):
        size = path.stat().st_size if path.exists() else 0
        what = f'an {kind} file in a {storage} bag' if kind else \
            f'not an mcap or sqlite3 file ({size} bytes)'
        return FileSurvey(path, kind, False, what)
    out = FileSurvey(path, kind, False)
    try:
        reader = _READERS[kind](path)
        report = reader.report()
        out.types = reader.topics()
        for batch in reader.messages(list(out.types)):
            if len(batch.log_times):
                out.start_ns = min(out.start_ns, int(batch.log_times.min()))
                out.end_ns = max(out.end_ns, int(batch.log_times.max()))
        out.counts = reader.counts()
        out.complete, out.note = report.complete, report.note
        if kind == 'mcap':
            for topic, meta in reader.channel_metadata().items():
                out.qos[topic] = _parse_qos(meta.get('offered_qos_profiles', ''))
            types = MessageTypes()
            for topic, msgtype in out.types.items():
                try:
                    store = types.store_for(msgtype, reader.definitions().get(msgtype))
                    out.hashes[topic] = store.hash_rihs01(msgtype)
                except Exception:  # noqa: BLE001 - unknown type: the old metadata may know
                    pass
        else:
            _sqlite_topics(path, out)
    except (BagError, OSError, ValueError) as exc:
        out.complete, out.note = False, f'unreadable ({one_line(exc)})'
    if out.complete and out.start_ns > out.end_ns:          # no messages at all
        out.start_ns = out.end_ns = 0
    return out


def _sqlite_topics(path: Path, out: FileSurvey) -> None:
    try:
        con = sqlite3.connect(f'file:{path}?mode=ro', uri=True)
        try:
            rows = con.execute('SELECT name, serialization_format, offered_qos_profiles, '
                               'type_description_hash FROM topics').fetchall()
        except sqlite3.DatabaseError:           # bag version < 8: no type hash column
            rows = [(*r, '') for r in con.execute(
                'SELECT name, serialization_format, offered_qos_profiles FROM topics')]
        con.close()
    except sqlite3.DatabaseError:
        return
    for name, fmt, qos, rihs01 in rows:
        out.formats[name] = fmt
        out.qos[name] = _parse_qos(qos)
        if rihs01:
            out.hashes[name] = rihs01


def reindex(path, *, write: bool = True) -> ReindexResult:
    """
    Rebuild ``path/metadata.yaml`` from the storage files present.

    Parameters
    ----------
    path : str or Path
        A bag directory.
    write : bool
        Write the new metadata.yaml (atomically); False only computes it.

    Raises
    ------
    NotABagError
        Not a directory, or no storage file in it.

    """
    bag = Path(path)
    if bag.is_file() and bag.name == 'metadata.yaml':
        bag = bag.parent
    if not bag.is_dir():
        raise NotABagError(f'{bag}: not a bag directory')
    files = storage_files(bag)
    if not files:
        raise NotABagError(f'{bag}: no .mcap or .db3 file to index')
    old: dict = {}
    meta = bag / 'metadata.yaml'
    if meta.is_file():
        try:
            old = load_metadata(meta)
        except BagError:
            old = {}
    kinds = [storage_of_file(p) for p in files]
    storage = str(old.get('storage_identifier') or '') or next((k for k in kinds if k), None)
    if storage not in _READERS:
        raise NotABagError(f'{bag}: no mcap or sqlite3 file to index')
    surveys = [survey_file(p, storage) for p in files]
    kept = [s for s in surveys if s.complete]
    skipped = [s for s in surveys if not s.complete]

    old_topics = {}
    for t in old.get('topics_with_message_count') or []:
        tm = t.get('topic_metadata') if isinstance(t, dict) else None
        if isinstance(tm, dict) and 'name' in tm:
            old_topics[str(tm['name'])] = tm
    order = list(dict.fromkeys([*old_topics, *(t for s in kept for t in s.types)]))
    present = {t for s in kept for t in s.types}
    order = [t for t in order if t in present]
    topics = []
    for name in order:
        first = next(s for s in kept if name in s.types)
        prev = old_topics.get(name, {})
        qos = next((s.qos[name] for s in kept if s.qos.get(name)), None)
        if qos is None:
            qos = prev.get('offered_qos_profiles') or []
            if isinstance(qos, str):
                qos = _parse_qos(qos)
        rihs01 = next((s.hashes[name] for s in kept if s.hashes.get(name)),
                      str(prev.get('type_description_hash') or ''))
        fmt = first.formats.get(name) or str(prev.get('serialization_format') or 'cdr')
        topics.append((name, first.types[name], fmt, list(qos), rihs01))
    infos = [BagFileInfo(s.path, [s.counts.get(name, 0) for name in order], s.start_ns,
                         s.end_ns) for s in kept]
    custom = old.get('custom_data') if isinstance(old.get('custom_data'), dict) else None
    info = bag_metadata(storage, 9, infos, topics, custom)
    if write and kept:
        write_metadata(bag, info)
    return ReindexResult(bag, kept, skipped, info, write and bool(kept))
