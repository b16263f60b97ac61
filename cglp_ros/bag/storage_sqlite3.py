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
Fast sqlite3 storage reader: the stdlib ``sqlite3`` and one query per read.

The input is opened read-only.  A hot journal or WAL next to it (the writer
did not close) is replayed or rolled back by sqlite on a temporary copy, never
on the input, and the file is reported incomplete.  A damaged database keeps
what was read before the damage.
"""
from __future__ import annotations

from pathlib import Path
import shutil
import sqlite3
import tempfile
from typing import TYPE_CHECKING

from cglp_ros.bag.errors import one_line
from cglp_ros.bag.storage import (
    concat_messages,
    decompress_messages,
    MessageBatch,
    PartReport,
    ReadOnceReader,
)
import numpy as np

if TYPE_CHECKING:
    from collections.abc import Collection, Iterator

__all__ = ['Sqlite3Reader']


class Sqlite3Reader(ReadOnceReader):
    """
    :class:`~cglp_ros.bag.storage.StorageReader` of one rosbag2 ``.db3`` file.

    Parameters
    ----------
    path : Path
        The file.
    message_zstd : bool
        Messages are zstd-compressed one by one (``compression_mode: message``).

    """

    storage = 'sqlite3'

    def __init__(self, path, *, message_zstd: bool = False):
        self.path = Path(path)
        self.message_zstd = message_zstd
        self._topics: dict[int, tuple[str, str]] = {}        # topic id -> (name, type)
        self._counts: dict[int, int] = {}
        self._definitions: dict[str, tuple[str, str]] = {}
        self._report: PartReport | None = None

    def messages(self, topics: Collection[str]) -> Iterator[MessageBatch]:
        """Yield the messages of ``topics``, one batch per topic, in row order."""
        rows = self._read(set(topics))
        for tid, items in rows.items():
            if not items:
                continue
            name, msgtype = self._topics[tid]
            buf, starts, lens = concat_messages([r[1] for r in items])
            times = np.fromiter((r[0] for r in items), np.int64, len(items))
            batch = MessageBatch(name, msgtype, buf, starts, lens, times, str(self.path),
                                 'messages table', self._definitions.get(msgtype))
            yield decompress_messages(batch) if self.message_zstd else batch

    def topics(self) -> dict[str, str]:
        """Return topic -> message type."""
        self._ensure_read()
        return dict(self._topics.values())

    def counts(self) -> dict[str, int]:
        """Return topic -> messages found."""
        self._ensure_read()
        out = {name: 0 for name, _ in self._topics.values()}
        for tid, n in self._counts.items():
            if tid in self._topics:
                out[self._topics[tid][0]] += n
        return out

    def _read_all(self) -> None:
        self._read(set())

    def _read(self, wanted: set) -> dict[int, list]:
        path = self.path
        size = path.stat().st_size
        sidecars = [Path(f'{path}{s}') for s in ('-journal', '-wal')]
        tmp = None
        note = ''
        complete = True
        batch: dict[int, list] = {}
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
                note = (f'{hot[0].name} present (writer did not close): uncommitted data '
                        'rolled back')
                complete = False
            uri = f'file:{target}?mode=ro' if tmp is None else f'file:{target}'
            try:
                con = sqlite3.connect(uri, uri=True)
                topics = con.execute('SELECT id, name, type FROM topics').fetchall()
            except sqlite3.DatabaseError as exc:
                self._report = PartReport(str(path), 'sqlite3', False, 0, None, 0, size,
                                          f'sqlite3 database unreadable ({one_line(exc)})')
                return {}
            try:
                for typ, enc, text in con.execute(
                        'SELECT topic_type, encoding, encoded_message_definition '
                        'FROM message_definitions'):
                    if text:
                        self._definitions[typ] = (enc, text)
            except sqlite3.DatabaseError:      # bag version < 8: no definitions table
                pass
            self._topics = {i: (name, typ) for i, name, typ in topics}
            ids = [i for i, (name, _) in self._topics.items() if name in wanted]
            batch = {i: [] for i in ids}
            rows_total = 0
            not_blob: list[int] = []
            try:
                counts = dict(con.execute(
                    'SELECT topic_id, count(*) FROM messages GROUP BY topic_id').fetchall())
            except sqlite3.DatabaseError as exc:
                counts = {}
                complete = False
                note = note or f'sqlite3 database damaged ({one_line(exc)})'
            try:
                if ids:
                    q = ('SELECT id, topic_id, timestamp, data FROM messages '
                         'WHERE topic_id IN (%s)' % ','.join('?' * len(ids)))
                    for row, tid, ts, data in con.execute(q, ids):
                        if not isinstance(data, bytes) or not isinstance(ts, int):
                            not_blob.append(row)      # a damaged cell cannot be a message
                            continue
                        batch[tid].append((ts, data))
                        rows_total += 1
            except sqlite3.DatabaseError as exc:
                complete = False
                note = (f'sqlite3 database damaged ({one_line(exc)}); {rows_total} messages of '
                        'the requested topics read before the damage')
                counts = {}
            try:
                # damaged rows of the topics not read too: "a damaged bag is never complete"
                not_blob = sorted(set(not_blob) | {row for (row,) in con.execute(
                    "SELECT id FROM messages WHERE typeof(data) != 'blob' "
                    "OR typeof(timestamp) != 'integer'")})
            except sqlite3.DatabaseError:
                pass                            # the damage is reported above
            con.close()
            if not_blob:
                complete = False
                note = '; '.join(filter(None, [note, (
                    f'{len(not_blob)} row(s) of the messages table are not a message '
                    f'(data not a BLOB or timestamp not an integer), skipped: id '
                    + ', '.join(map(str, not_blob[:5])) + (' ...' if len(not_blob) > 5 else ''))]))
        finally:
            if tmp is not None:
                tmp.cleanup()
        if not counts:
            counts = {tid: len(rows) for tid, rows in batch.items()}
        self._counts = counts
        self._report = PartReport(str(path), 'sqlite3', complete, sum(counts.values()), None,
                                  size, size, note)
        return batch
