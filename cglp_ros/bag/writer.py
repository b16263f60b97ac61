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
Writing bags: the rosbags writer with mcap chunk CRCs, split bags, :func:`write_signal_bag`.

rosbags' mcap writer leaves every chunk's CRC at 0 ("not computed"), so a
value changed inside a chunk went unnoticed.  :class:`BagWriter` is
``rosbags.rosbag2.Writer`` with an mcap storage that fills in the CRC-32 of
each chunk's uncompressed records, which the reader checks
(:func:`cglp_ros.bag.storage_mcap.chunk_records`).  The recorder node and the
tests write through it.

:class:`SplitBagWriter` writes one rosbag2 bag as a sequence of storage
files, the way ``ros2 bag record --max-bag-duration/--max-bag-size`` lays a
split bag out: one directory, one ``metadata.yaml`` whose
``relative_file_paths`` and ``files`` list ``<name>_0.mcap``,
``<name>_1.mcap``, ... (``.db3`` for sqlite3).  The metadata is rewritten
(temp file + ``os.replace``) after every closed file, so a writer killed
mid-recording leaves a readable bag of its closed files plus the one open
file, which :mod:`cglp_ros.bag.reindex` can still account for.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import io
import os
from pathlib import Path
import struct
import zlib

from cglp_ros.bag.msgtypes import jazzy_typestore
from cglp_ros.wire import topics as T
from cglp_ros.wire.codec import encode_joint, joint_encoder
from cglp_ros.wire.stamps import split_stamp
import numpy as np

__all__ = ['BagWriter', 'SplitBagWriter', 'dump_metadata', 'joint_state_cdr',
           'qos_yaml', 'write_signal_bag']

# Chunk record body: message_start_time u64, message_end_time u64, uncompressed_size u64,
# then uncompressed_crc u32; the record itself starts with opcode u8 and length u64.
_CHUNK_CRC_AT = 1 + 8 + 3 * 8


def _crc_mcap_writer():
    from rosbags.rosbag2.storage_mcap import McapWriter

    class CrcMcapWriter(McapWriter):
        """rosbags' mcap storage writer, with the CRC of every chunk filled in."""

        def close_chunk(self) -> None:
            with self.chunk.bio.getbuffer() as records:      # no copy; released before close
                crc = zlib.crc32(records)
            at = self.bio.tell()
            super().close_chunk()
            end = self.bio.tell()
            # Patch the CRC field in place: rosbags writes 0 and keeps no other copy.
            self.bio.seek(at + _CHUNK_CRC_AT)
            self.bio.write(struct.pack('<I', crc))
            self.bio.seek(end)

    return CrcMcapWriter


def _bag_writer_class():
    from rosbags.rosbag2 import StoragePlugin, Writer

    class _BagWriter(Writer):
        STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _crc_mcap_writer()}

    _BagWriter.__name__ = _BagWriter.__qualname__ = 'BagWriter'
    _BagWriter.__doc__ = ('``rosbags.rosbag2.Writer`` whose mcap chunks carry their CRC-32 '
                          '(same arguments).')
    return _BagWriter


_WRITER = None


def BagWriter(path, *, version: int = 9, storage_plugin=None):  # noqa: N802 - a class factory
    """
    Create a ``rosbags.rosbag2.Writer`` that writes mcap chunk CRCs.

    Parameters
    ----------
    path : str or Path
        The bag directory to create (must not exist).
    version : int
        rosbag2 metadata version (9 is what Jazzy writes).
    storage_plugin : rosbags.rosbag2.StoragePlugin, optional
        MCAP (default) or SQLITE3.

    Notes
    -----
    A function rather than a class at import time, so that importing this
    module does not import rosbags (the lab tools and the CLI start faster).

    """
    global _WRITER
    from rosbags.rosbag2 import StoragePlugin
    if _WRITER is None:
        _WRITER = _bag_writer_class()
    return _WRITER(path, version=version,
                   storage_plugin=StoragePlugin.MCAP if storage_plugin is None else storage_plugin)


# --------------------------------------------------------------------------- split bags

STORAGE_SUFFIX = {'mcap': '.mcap', 'sqlite3': '.db3'}


def qos_yaml(profiles) -> str:
    """
    Serialize offered QoS profiles as the YAML string rosbag2 stores per topic.

    ``profiles`` are rosbags ``Qos`` objects; the text is the version 9 form
    (policy names, ``{sec, nsec}`` durations) that Jazzy's storage plugins
    write into the mcap channel metadata and the sqlite3 ``topics`` table.
    """
    from rosbags.rosbag2.metadata import dump_qos_v9
    from ruamel.yaml import YAML
    dumped = dump_qos_v9(list(profiles))
    if not dumped:
        return ''
    yaml = YAML(typ='safe')
    yaml.default_flow_style = False
    stream = io.StringIO()
    yaml.dump(dumped, stream)
    return stream.getvalue().strip()


def dump_metadata(info: dict) -> str:
    """Render a ``rosbag2_bagfile_information`` dict as metadata.yaml text."""
    from ruamel.yaml import YAML
    yaml = YAML(typ='safe')
    yaml.default_flow_style = False
    stream = io.StringIO()
    yaml.dump({'rosbag2_bagfile_information': info}, stream)
    return stream.getvalue()


def write_metadata(directory, info: dict) -> Path:
    """
    Write ``directory/metadata.yaml`` atomically (temp file, fsync, ``os.replace``).

    A reader (or a crash) sees the old metadata or the new one, never half of it.
    """
    path = Path(directory) / 'metadata.yaml'
    tmp = path.with_name('.metadata.yaml.tmp')
    with tmp.open('w', encoding='utf8') as f:
        f.write(dump_metadata(info))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


class _FileIn:
    """
    Stand in for a bag directory so that a rosbags storage writer creates ``stem.ext`` in it.

    rosbags' storage writers name their file ``<directory>/<directory name>.<ext>``;
    a split bag needs ``<name>_<i>.<ext>``.
    """

    def __init__(self, directory: Path, stem: str):
        self.directory, self.name = directory, stem

    def __truediv__(self, filename: str) -> Path:
        return self.directory / filename


@dataclass
class _Topic:
    topic: str
    msgtype: str
    msgdef: str
    rihs01: str
    serialization_format: str = 'cdr'
    qos: list = field(default_factory=list)          # rosbags Qos, one per publisher seen


@dataclass
class BagFileInfo:
    """One storage file of a :class:`SplitBagWriter` bag, as its ``files:`` entry says."""

    path: Path
    counts: list[int]
    start_ns: int = 2**63 - 1
    end_ns: int = 0
    payload_bytes: int = 0

    @property
    def message_count(self) -> int:
        """Count the messages in the file, all topics."""
        return sum(self.counts)

    def entry(self) -> dict:
        """Return the ``files:`` entry of metadata.yaml."""
        n = self.message_count
        return {'path': self.path.name,
                'starting_time': {'nanoseconds_since_epoch': self.start_ns if n else 0},
                'duration': {'nanoseconds': max(0, self.end_ns - self.start_ns) if n else 0},
                'message_count': n}


class SplitBagWriter:
    """
    Write one rosbag2 bag as consecutive storage files ``<name>_0``, ``<name>_1``, ...

    Parameters
    ----------
    path : str or Path
        The bag directory (absent or empty); ``<name>`` is its name.
    storage : {'mcap', 'sqlite3'}
        The storage plugin.
    version : int
        rosbag2 metadata version (9: what Jazzy writes and reads).
    max_bytes : int
        Close the open file once it holds this many bytes (0: no limit), as
        ``ros2 bag record --max-bag-size``.  mcap counts the bytes written
        plus the open chunk; sqlite3 (whose pages reach the disk at commit)
        counts the message payloads.
    custom_data : dict, optional
        ``custom_data`` of the metadata (str -> str).
    ignore : iterable of str
        Names in the directory that do not make it "not empty" (the
        recorder's lock file).

    Notes
    -----
    A file is opened by the first message after :meth:`split` (no empty
    files); :meth:`split` closes it (summary / commit) and rewrites
    metadata.yaml listing every closed file.  Not thread-safe: the caller
    serialises the calls (the recorder holds its lock).

    """

    def __init__(self, path, *, storage: str = 'mcap', version: int = 9, max_bytes: int = 0,
                 custom_data: dict | None = None, ignore=()):
        from rosbags.rosbag2 import Writer
        if storage not in STORAGE_SUFFIX:
            raise ValueError(f'storage: {storage!r} is not mcap or sqlite3')
        if version not in (8, 9):
            raise ValueError(f'version: {version!r} is not 8 or 9')
        self.path = Path(path)
        if self.path.exists() and (not self.path.is_dir() or any(
                p.name not in ignore for p in self.path.iterdir())):
            raise FileExistsError(f'{self.path} exists and is not an empty directory')
        self.path.mkdir(parents=True, exist_ok=True)
        self.storage_id = storage
        self.version = version
        self.max_bytes = int(max_bytes)
        self.custom_data = dict(custom_data or {})
        self._plugin_class = (_crc_mcap_writer() if storage == 'mcap'
                              else Writer.STORAGE_PLUGINS[_plugin(storage)])
        self.topics: list[_Topic] = []
        self.files: list[BagFileInfo] = []           # closed files
        self._open: BagFileInfo | None = None
        self._storage = None
        self._conns: list = []
        self._closed = False

    # ---------------------------------------------------------------- set-up
    def add_topic(self, topic: str, msgtype: str, *, msgdef: str, rihs01: str,
                  serialization_format: str = 'cdr', offered_qos=()) -> int:
        """Add a topic (before or between files); return its index for :meth:`write`."""
        if any(t.topic == topic for t in self.topics):
            raise ValueError(f'topic {topic} added twice')
        self.topics.append(_Topic(topic, msgtype, msgdef, rihs01, serialization_format,
                                  list(offered_qos)))
        if self._storage is not None:
            self._add_connection(len(self.topics) - 1)
        return len(self.topics) - 1

    def set_offered_qos(self, index: int, profiles) -> None:
        """Set the offered QoS of a topic (rosbags ``Qos`` list); the next file carries it."""
        self.topics[index].qos = list(profiles)

    # ---------------------------------------------------------------- writing
    @property
    def open_file(self) -> Path | None:
        """Return the storage file being written, if one is open."""
        return None if self._open is None else self._open.path

    @property
    def message_count(self) -> int:
        """Count the messages written, all files."""
        return sum(f.message_count for f in self.files) + \
            (self._open.message_count if self._open is not None else 0)

    def write(self, index: int, timestamp: int, data) -> None:
        """Write one serialized message of topic ``index`` (opens a file if none is open)."""
        storage = self._storage
        if storage is None:
            if self._closed:
                raise ValueError(f'{self.path}: bag closed')
            self._open_file()
            storage = self._storage
        storage.write(self._conns[index], timestamp, data)
        info = self._open
        info.counts[index] += 1
        if timestamp < info.start_ns:
            info.start_ns = timestamp
        if timestamp > info.end_ns:
            info.end_ns = timestamp
        if self.max_bytes:
            info.payload_bytes += len(data)
            if self._open_bytes() >= self.max_bytes:
                self.split()

    def _open_bytes(self) -> int:
        bio = getattr(self._storage, 'bio', None)
        if bio is not None:                       # mcap: on disk + the chunk in memory
            return bio.tell() + self._storage.chunk.bio.tell()
        return self._open.payload_bytes

    def _open_file(self) -> None:
        from rosbags.rosbag2 import CompressionMode
        index = len(self.files)
        stem = f'{self.path.name}_{index}'
        self._storage = self._plugin_class(_FileIn(self.path, stem), CompressionMode.NONE)
        self._open = BagFileInfo(Path(self._storage.path), [0] * len(self.topics))
        self._conns = []
        self._types: set[str] = set()
        for i in range(len(self.topics)):
            self._add_connection(i)
        bio = getattr(self._storage, 'bio', None)   # mcap: header on disk now, so a killed
        if bio is not None:                          # file is a readable mcap prefix
            bio.flush()

    def _add_connection(self, i: int) -> None:
        from rosbags.interfaces import (
            Connection,
            ConnectionExtRosbag2,
            MessageDefinition,
            MessageDefinitionFormat,
        )
        t = self.topics[i]
        fmt = (MessageDefinitionFormat.IDL if t.msgdef.startswith('=' * 80 + '\nIDL: ')
               else MessageDefinitionFormat.MSG)
        conn = Connection(id=i + 1, topic=t.topic, msgtype=t.msgtype,
                          msgdef=MessageDefinition(fmt, t.msgdef), digest=t.rihs01, msgcount=0,
                          ext=ConnectionExtRosbag2(serialization_format=t.serialization_format,
                                                   offered_qos_profiles=list(t.qos)),
                          owner=self)
        if t.msgtype not in self._types:
            self._storage.add_msgtype(conn)
            self._types.add(t.msgtype)
        self._storage.add_connection(conn, qos_yaml(t.qos))
        self._conns.append(conn)
        if len(self._open.counts) < len(self.topics):
            self._open.counts.append(0)

    def split(self) -> Path | None:
        """Close the open file and rewrite metadata.yaml; return the closed file (or None)."""
        if self._storage is None:
            return None
        storage, info = self._storage, self._open
        self._storage = self._open = None
        self.files.append(info)
        meta = self.metadata()
        from ruamel.yaml import YAML
        yaml = YAML(typ='safe')
        yaml.default_flow_style = False
        stream = io.StringIO()
        yaml.dump(meta, stream)
        storage.close(self.version, stream.getvalue().strip())   # the copy inside the file
        write_metadata(self.path, meta)
        return info.path

    def close(self) -> None:
        """Close the open file; metadata.yaml then lists every file (idempotent)."""
        if not self._closed:
            self.split()
            self._closed = True

    def abort(self) -> None:
        """Drop the open file's pending data (no summary, metadata left as it was)."""
        storage, self._storage, self._open = self._storage, None, None
        self._closed = True
        if storage is not None:
            storage.abort()

    # ---------------------------------------------------------------- metadata
    def metadata(self) -> dict:
        """Return the ``rosbag2_bagfile_information`` of the closed files."""
        return bag_metadata(self.storage_id, self.version, self.files,
                            [(t.topic, t.msgtype, t.serialization_format, t.qos, t.rihs01)
                             for t in self.topics], self.custom_data)


def bag_metadata(storage: str, version: int, files, topics, custom_data=None) -> dict:
    """
    Build a ``rosbag2_bagfile_information`` dict for a bag of several files.

    Parameters
    ----------
    storage : str
        ``storage_identifier``.
    version : int
        Metadata version.
    files : list of BagFileInfo
        The files in order; their ``counts`` follow ``topics``.
    topics : list of tuple
        ``(name, type, serialization_format, offered_qos, type_description_hash)``;
        ``offered_qos`` is a list of rosbags ``Qos`` or of already dumped dicts.
    custom_data : dict, optional
        ``custom_data``.

    """
    from rosbags.rosbag2.metadata import dump_qos_v8, dump_qos_v9
    nonempty = [f for f in files if f.message_count]
    start = min((f.start_ns for f in nonempty), default=0)
    end = max((f.end_ns for f in nonempty), default=0)
    dump = dump_qos_v9 if version >= 9 else dump_qos_v8

    def qos(profiles):
        if profiles and isinstance(profiles[0], dict):
            return list(profiles) if version >= 9 else qos_text(profiles)
        return dump(list(profiles))
    return {
        'version': version,
        'storage_identifier': storage,
        'relative_file_paths': [f.path.name for f in files],
        'duration': {'nanoseconds': max(0, end - start)},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(f.message_count for f in files),
        'topics_with_message_count': [
            {'topic_metadata': {'name': name, 'type': msgtype,
                                'serialization_format': fmt,
                                'offered_qos_profiles': qos(profiles),
                                'type_description_hash': rihs01},
             'message_count': sum(f.counts[i] if i < len(f.counts) else 0 for f in files)}
            for i, (name, msgtype, fmt, profiles, rihs01) in enumerate(topics)],
        'compression_format': '',
        'compression_mode': '',
        'files': [f.entry() for f in files],
        'custom_data': dict(custom_data) if custom_data else None,
        'ros_distro': 'rosbags',
    }


def qos_text(profiles: list) -> str:
    """Render already dumped QoS dicts as a YAML string (metadata version 8)."""
    from ruamel.yaml import YAML
    yaml = YAML(typ='safe')
    yaml.default_flow_style = False
    stream = io.StringIO()
    yaml.dump(list(profiles), stream)
    return stream.getvalue().strip()


def _plugin(storage: str):
    from rosbags.rosbag2 import StoragePlugin
    return StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3


def joint_state_cdr(stamp_ns: int, position=(), velocity=(), effort=(),
                    name: str = T.AXIS) -> bytes:
    """Serialize a one-joint ``sensor_msgs/JointState`` stamped ``stamp_ns``, as rclpy does."""
    return encode_joint(*split_stamp(stamp_ns), position, velocity, effort, name=name)


def _resolved(topic: str) -> str:
    """Return ``topic`` as a node in the root namespace resolves it."""
    return topic if topic.startswith('/') else '/' + topic


def write_signal_bag(path, signals: dict, *, storage: str = 'mcap', diagnostics=(),
                     diagnostics_topic: str = T.DIAGNOSTICS, command_topic: str | None = None):
    """
    Write a rosbag2 bag of one-joint JointState signals (tests, benchmarks).

    Parameters
    ----------
    path : str or Path
        The bag directory to create.
    signals : dict
        Topic -> ``(stamps_ns, values)``, written as ``position[0]`` (or
        ``effort[0]`` for ``command_topic``); bag time = stamp; topics
        interleaved by sample.  A relative name (``cglp/error``) is written
        as the root namespace resolves it (``/cglp/error``), as in every bag
        the recorder or ``ros2 bag record`` writes.
    storage : {'mcap', 'sqlite3'}
        The storage plugin of the bag.
    diagnostics : iterable
        ``(stamp_ns, [(level, name, message), ...])`` written as
        ``diagnostic_msgs/DiagnosticArray`` on ``diagnostics_topic``.
    diagnostics_topic : str
        The topic of the ``diagnostics`` messages.
    command_topic : str, optional
        The topic whose value goes into ``effort[0]``.

    Returns
    -------
    int
        Messages written.

    """
    from rosbags.rosbag2 import StoragePlugin
    store = jazzy_typestore()
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    writer = BagWriter(path, version=9, storage_plugin=plugin)
    writer.open()
    count = 0
    try:
        topics = list(signals)
        conn_list = [writer.add_connection(_resolved(t), T.JOINT_STATE, typestore=store)
                     for t in topics]
        # the nodes' own fast encoders: what the recorder receives from them, byte for byte
        encoders = [joint_encoder((0, 0, 1) if t == command_topic else (1, 0, 0))
                    for t in topics]
        parts = [(np.asarray(s, np.int64), np.full(len(s), i), np.asarray(v, np.float64))
                 for i, (s, v) in enumerate(signals[t] for t in topics)]
        stamps = np.concatenate([p[0] for p in parts]) if parts else np.zeros(0, np.int64)
        which = np.concatenate([p[1] for p in parts]) if parts else np.zeros(0, np.int64)
        values = np.concatenate([p[2] for p in parts]) if parts else np.zeros(0)
        order = np.lexsort((which, stamps))
        write = writer.write
        for st, w, v in zip(stamps[order].tolist(), which[order].tolist(),
                            values[order].tolist()):
            write(conn_list[w], st, encoders[w](*split_stamp(st), v))
            count += 1
        diagnostics = list(diagnostics)
        if diagnostics:
            conn = writer.add_connection(_resolved(diagnostics_topic), T.DIAGNOSTIC_ARRAY,
                                         typestore=store)
            types = store.types
            for st, statuses in diagnostics:
                sec, nsec = split_stamp(st)
                msg = types[T.DIAGNOSTIC_ARRAY](
                    header=types['std_msgs/msg/Header'](
                        stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec),
                        frame_id=''),
                    status=[types['diagnostic_msgs/msg/DiagnosticStatus'](
                        level=lvl, name=name, message=message, hardware_id='', values=[])
                        for lvl, name, message in statuses])
                writer.write(conn, int(st), bytes(store.serialize_cdr(msg, T.DIAGNOSTIC_ARRAY)))
                count += 1
    except BaseException:
        writer.abort()
        raise
    writer.close()
    return count
