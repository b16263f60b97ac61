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
What every storage reader gives the bag reader: batches of raw messages and a report.

A storage reader reads one storage file (or, for the rosbags fallback, one
bag directory) and implements :class:`StorageReader`.  Messages come out in
:class:`MessageBatch` es -- many raw CDR messages of one topic in one buffer
with their offsets -- so that the field extraction can be vectorised over a
whole mcap chunk or sqlite3 query.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import shutil
from typing import Protocol, TYPE_CHECKING

from cglp_ros.bag.errors import NotABagError
import numpy as np

if TYPE_CHECKING:
    from collections.abc import Collection, Iterator

__all__ = ['MCAP_MAGIC', 'SQLITE_MAGIC', 'MessageBatch', 'PartReport', 'StorageReader',
           'storage_of_file', 'concat_messages', 'decompress_file', 'decompress_messages',
           'zstd_decompress']

MCAP_MAGIC = b'\x89MCAP0\r\n'
SQLITE_MAGIC = b'SQLite format 3\x00'


@dataclass
class MessageBatch:
    """
    Raw messages of one topic, read from one place in one file.

    Attributes
    ----------
    topic, msgtype : str
        The topic and its ``pkg/msg/Type``.
    buf : numpy.ndarray of uint8
        Holds the serialized messages.
    starts, lens : numpy.ndarray of int64
        Offset of each message in ``buf`` and its length.
    log_times : numpy.ndarray of int64
        Bag (log) time of each message [ns].
    source : str
        The storage file, for error messages.
    where : str
        Where in ``source`` (``'chunk at byte 4242'``, ``'messages table'``).
    definition : tuple of str or None
        ``(encoding, text)`` of the message definition the file carries.

    """

    topic: str
    msgtype: str
    buf: np.ndarray
    starts: np.ndarray
    lens: np.ndarray
    log_times: np.ndarray
    source: str
    where: str = ''
    definition: tuple[str, str] | None = None

    def __len__(self) -> int:
        """Count the messages in the batch."""
        return len(self.starts)

    def raw(self, i: int) -> bytes:
        """Return message ``i`` as bytes."""
        s = int(self.starts[i])
        return self.buf[s:s + int(self.lens[i])].tobytes()

    def locate(self, i: int) -> str:
        """Name message ``i`` as ``'FILE (WHERE): message i on TOPIC'`` for errors."""
        where = f' ({self.where})' if self.where else ''
        return f'{self.source}{where}: message {i} on {self.topic}'


@dataclass
class PartReport:
    """
    What was read from one storage file.

    ``complete`` is False when part of the file is cut or damaged; ``note``
    then says what (naming the byte offset or row where known).
    """

    path: str
    storage: str
    complete: bool
    messages: int            # messages found (all topics)
    expected: int | None     # from metadata.yaml, if any
    bytes_read: int
    bytes_total: int
    note: str = ''


class StorageReader(Protocol):
    """
    One storage file read once, in file order.

    :meth:`messages` reads the file; :meth:`topics`, :meth:`counts`,
    :meth:`definitions` and :meth:`report` describe what that read found (an
    mcap file without summary only reveals its channels while it is read, so
    calling them first reads the file without keeping any message).
    """

    path: Path
    storage: str

    def messages(self, topics: Collection[str]) -> Iterator[MessageBatch]:
        """Yield the messages of ``topics`` in file order, batch by batch."""
        ...

    def topics(self) -> dict[str, str]:
        """Return topic -> message type, every topic in the file."""
        ...

    def counts(self) -> dict[str, int]:
        """Return topic -> messages found (all topics, read or not)."""
        ...

    def definitions(self) -> dict[str, tuple[str, str]]:
        """Return message type -> ``(encoding, text)`` of the definitions the file carries."""
        ...

    def report(self) -> PartReport:
        """Say whether the file was complete, and if not why."""
        ...


class ReadOnceReader:
    """
    The read-once bookkeeping the storage readers share.

    A subclass sets ``self._report = None`` and ``self._definitions`` in its
    constructor and implements :meth:`_read_all`, a read that keeps no message;
    the first question about the file (:meth:`report`, :meth:`definitions`, or
    the subclass's own ``topics``/``counts``) runs it once.
    """

    def definitions(self) -> dict[str, tuple[str, str]]:
        """Return message type -> ``(encoding, text)`` of the definitions the file carries."""
        self._ensure_read()
        return dict(self._definitions)

    def report(self) -> PartReport:
        """Say whether the file was complete, and if not why."""
        self._ensure_read()
        return self._report

    def _ensure_read(self) -> None:
        if self._report is None:
            self._read_all()

    def _read_all(self) -> None:
        raise NotImplementedError


def storage_of_file(path: Path) -> str | None:
    """Tell ``'mcap'``, ``'sqlite3'`` or None from the file's magic bytes."""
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


def concat_messages(raws: list[bytes]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lay messages end to end in one buffer: ``(buf, starts, lens)``."""
    lens = np.fromiter((len(r) for r in raws), np.int64, len(raws))
    starts = np.zeros(len(raws), np.int64)
    if len(raws) > 1:
        np.cumsum(lens[:-1], out=starts[1:])
    return np.frombuffer(b''.join(raws), np.uint8), starts, lens


def _zstd():
    try:
        from compression import zstd  # Python >= 3.14
    except ImportError:
        from backports import zstd
    return zstd


def zstd_decompress(data: bytes) -> bytes:
    """Decompress one zstd frame."""
    return _zstd().decompress(data)


def decompress_file(src: Path, dst: Path, fmt: str) -> None:
    """Decompress a file-compressed storage file (``compression_mode: file``) into ``dst``."""
    if fmt != 'zstd':
        raise NotABagError(f'{src}: file compression {fmt!r} not supported (zstd)')
    with src.open('rb') as fin, _zstd().open(fin, 'rb') as zin, dst.open('wb') as fout:
        shutil.copyfileobj(zin, fout)


def decompress_messages(batch: MessageBatch) -> MessageBatch:
    """Decompress a batch whose messages were zstd-compressed one by one (mode ``message``)."""
    raws = [zstd_decompress(batch.raw(i)) for i in range(len(batch))]
    batch.buf, batch.starts, batch.lens = concat_messages(raws)
    return batch
