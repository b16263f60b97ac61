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
The rosbags fallback: a whole bag directory through ``rosbags.rosbag2.Reader``.

About five times slower than the fast readers (a Python object per message);
kept as a reference implementation (``engine='rosbags'``), which the tests
compare the fast path against.  It needs a complete bag with metadata.yaml.
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from cglp_ros.bag.errors import one_line, TruncatedBagError
from cglp_ros.bag.storage import concat_messages, MessageBatch, PartReport, ReadOnceReader
import numpy as np

if TYPE_CHECKING:
    from collections.abc import Collection, Iterator

__all__ = ['RosbagsReader']


class RosbagsReader(ReadOnceReader):
    """
    :class:`~cglp_ros.bag.storage.StorageReader` of one bag directory, through rosbags.

    Parameters
    ----------
    bagdir : Path
        A rosbag2 bag directory (with metadata.yaml).

    """

    storage = 'rosbags'

    def __init__(self, bagdir):
        self.path = Path(bagdir)
        self._topics: dict[str, str] = {}
        self._counts: dict[str, int] = {}
        self._definitions: dict[str, tuple[str, str]] = {}
        self._report: PartReport | None = None

    def messages(self, topics: Collection[str]) -> Iterator[MessageBatch]:
        """Yield the messages of ``topics``, one batch per topic."""
        from rosbags.rosbag2 import Reader
        try:
            reader = Reader(self.path)
            reader.open()
        except Exception as exc:  # noqa: BLE001 - ReaderError, FileNotFoundError
            raise TruncatedBagError(f'{self.path}: rosbags cannot open it ({one_line(exc)})') \
                from None
        try:
            for c in reader.connections:
                self._topics.setdefault(c.topic, c.msgtype)
                self._counts[c.topic] = self._counts.get(c.topic, 0) + c.msgcount
                if c.msgdef.data:
                    fmt = 'ros2msg' if c.msgdef.format.name == 'MSG' else 'ros2idl'
                    self._definitions.setdefault(c.msgtype, (fmt, c.msgdef.data))
            conns = [c for c in reader.connections if c.topic in topics]
            raws: dict[str, list] = {c.topic: [] for c in conns}
            times: dict[str, list] = {c.topic: [] for c in conns}
            for conn, ts, data in reader.messages(conns):
                raws[conn.topic].append(data)
                times[conn.topic].append(ts)
            self._report = PartReport(str(self.path), 'rosbags', True, reader.message_count,
                                      reader.message_count, 0, 0)
        finally:
            reader.close()
        for topic, rs in raws.items():
            if rs:
                buf, starts, lens = concat_messages(rs)
                yield MessageBatch(topic, self._topics[topic], buf, starts, lens,
                                   np.array(times[topic], np.int64), str(self.path),
                                   'rosbags Reader', self._definitions.get(self._topics[topic]))

    def topics(self) -> dict[str, str]:
        """Return topic -> message type."""
        self._ensure_read()
        return dict(self._topics)

    def counts(self) -> dict[str, int]:
        """Return topic -> messages (from the bag's metadata)."""
        self._ensure_read()
        return dict(self._counts)

    def _read_all(self) -> None:
        # the report is always complete: rosbags raises on what it cannot read
        for _ in self.messages(()):
            pass
