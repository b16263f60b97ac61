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
import json
import os
from pathlib import Path
import re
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


def ros_distro() -> str:
    """Return the ROS distribution a bag names, as rosbag2 does: ``$ROS_DISTRO``, else jazzy."""
    return os.environ.get('ROS_DISTRO') or 'jazzy'


#: The line rosbags' writer puts in every metadata text it renders.
_ROSBAGS_DISTRO = re.compile(r'^(\s*ros_distro:) rosbags$', re.M)


def _with_ros_distro(metadata: str) -> str:
    """
    Return metadata.yaml text (as rosbags' writer renders it) naming :func:`ros_distro`.

    A line replaced, not the YAML parsed and dumped again: the recorder closes a
    file every second, and ruamel takes a few hundred ms to load and dump the
    metadata of a bag of 60 files on this lab's machines, in the writer thread.
    Text that names a distribution already (our own metadata) is returned as it is.
    """
    return _ROSBAGS_DISTRO.sub(lambda m: f'{m.group(1)} {ros_distro()}', metadata)


def _metadata_map(pairs) -> bytes:
    """Serialize an mcap ``Map<string, string>`` body (without its u32 length)."""
    out = io.BytesIO()
    for key, value in pairs:
        for text in (key, value):
            data = text.encode()
            out.write(struct.pack('<I', len(data)))
            out.write(data)
    return out.getvalue()


def _crc_mcap_writer():
    from rosbags.rosbag2 import storage_mcap as m

    class CrcMcapWriter(m.McapWriter):
        """
        rosbags' mcap storage writer, with what rosbag2's own mcap plugin writes.

        - the CRC-32 of every chunk (rosbags writes 0, "not computed");
        - ``topic_type_hash`` (RIHS01) beside ``offered_qos_profiles`` in every
          channel's metadata, as rosbag2 Jazzy's ``create_topic`` does;
        - ``ROS_DISTRO`` in the ``rosbag2`` metadata record, where
          ``ros2 bag info`` reads it: rosbag2 looks at the first such record
          only, and logs an error when it lacks the key.  The record keeps
          rosbags' ``serialized_metadata`` (the metadata.yaml text) too.
        """

        def add_connection(self, connection, offered_qos_profiles: str) -> None:
            metadata = _metadata_map([('offered_qos_profiles', offered_qos_profiles),
                                      ('topic_type_hash', connection.digest or '')])
            self.channels.append(m.Channel(connection.id, connection.msgtype, connection.topic,
                                           connection.ext.serialization_format, metadata))
            self.channel_stats[connection.id] = 0
            m.write_channel(self.chunk.bio, self.channels[-1], self.schemas)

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

        def close(self, version: int, metadata: str) -> None:
            """Write the last chunk, the ``rosbag2`` metadata record, the summary, the footer."""
            _ = version
            if self.chunk.bio.tell():
                self.close_chunk()
            bio = self.bio
            metadata_start = bio.tell()
            record = io.BytesIO()
            m.write_string(record, 'rosbag2')
            body = _metadata_map([('ROS_DISTRO', ros_distro()),
                                  ('serialized_metadata', _with_ros_distro(metadata))])
            m.write_uint32(record, len(body))
            record.write(body)
            m.write_record(bio, 0x0C, record)                       # Metadata
            metadata_end = bio.tell()
            record = io.BytesIO()
            m.write_uint32(record, 0)
            m.write_record(bio, 0x0F, record)                       # DataEnd
            # the summary section: schemas, channels, chunk indexes, metadata index,
            # statistics, then one summary offset per group and the footer
            schema_start = bio.tell()
            for schema in self.schemas:
                m.write_schema(bio, schema)
            channel_start = bio.tell()
            for channel in self.channels:
                m.write_channel(bio, channel, self.schemas)
            chunk_start = bio.tell()
            for chunk in self.chunks:
                m.write_record(bio, 0x08, chunk)                    # ChunkIndex
            metadata_index_start = bio.tell()
            record = io.BytesIO()
            m.write_uint64(record, metadata_start)
            m.write_uint64(record, metadata_end - metadata_start)
            m.write_string(record, 'rosbag2')
            m.write_record(bio, 0x0D, record)                       # MetadataIndex
            statistics_start = bio.tell()
            record = io.BytesIO()
            m.write_uint64(record, sum(self.channel_stats.values()))
            m.write_uint16(record, len(self.schemas))
            m.write_uint32(record, len(self.channels))
            m.write_uint32(record, 0)                               # attachments
            m.write_uint32(record, 1)                               # metadata records
            m.write_uint32(record, len(self.chunks))
            m.write_uint64(record, self.message_start_time)
            m.write_uint64(record, self.message_end_time)
            m.write_uint32(record, len(self.channel_stats) * 10)
            for cid, count in sorted(self.channel_stats.items()):
                m.write_uint16(record, cid)
                m.write_uint64(record, count)
            m.write_record(bio, 0x0B, record)                       # Statistics
            summary_offset_start = bio.tell()
            groups = [(0x03, schema_start, channel_start), (0x04, channel_start, chunk_start),
                      (0x08, chunk_start, metadata_index_start),
                      (0x0D, metadata_index_start, statistics_start),
                      (0x0B, statistics_start, summary_offset_start)]
            for opcode, start, end in groups:
                if end > start:
                    record = io.BytesIO()
                    record.write(bytes([opcode]))
                    m.write_uint64(record, start)
                    m.write_uint64(record, end - start)
                    m.write_record(bio, 0x0E, record)               # SummaryOffset
            record = io.BytesIO()
            m.write_uint64(record, schema_start)
            m.write_uint64(record, summary_offset_start)
            m.write_uint32(record, 0)                               # summary CRC: not computed
            m.write_record(bio, 0x02, record)                       # Footer
            bio.write(b'\x89MCAP\x30\r\n')
            bio.close()

    return CrcMcapWriter


def _sqlite3_writer():
    from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

    class RosDistroSqlite3Writer(Sqlite3Writer):
        """rosbags' sqlite3 storage writer naming the ROS distribution, as rosbag2 does."""

        def __init__(self, path, compression):
            super().__init__(path, compression)
            self.cursor.execute('UPDATE schema SET ros_distro = ?', (ros_distro(),))

        def set_offered_qos(self, connection, offered_qos_profiles: str) -> None:
            """Rewrite a topic's ``offered_qos_profiles`` (a publisher seen after it was added)."""
            self.cursor.execute('UPDATE topics SET offered_qos_profiles = ? WHERE id = ?',
                                (offered_qos_profiles, connection.id))

        def close(self, version: int, metadata: str) -> None:
            super().close(version, _with_ros_distro(metadata))

    return RosDistroSqlite3Writer


def _bag_writer_class():
    from rosbags.rosbag2 import StoragePlugin, Writer

    class _BagWriter(Writer):
        STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _crc_mcap_writer(),
                           StoragePlugin.SQLITE3: _sqlite3_writer()}

        def close(self) -> None:
            super().close()
            # rosbags names itself as the distribution in metadata.yaml
            text = self.metapath.read_text('utf8')
            fixed = _with_ros_distro(text) + '\n'
            if fixed != text:
                tmp = self.metapath.with_suffix('.yaml.tmp')
                tmp.write_text(fixed, 'utf8')
                tmp.replace(self.metapath)

    _BagWriter.__name__ = _BagWriter.__qualname__ = 'BagWriter'
    _BagWriter.__doc__ = ('``rosbags.rosbag2.Writer`` that writes what rosbag2 does (mcap chunk '
                          'CRCs, topic type hashes, the ROS distribution; same arguments).')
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


def yaml_block(value) -> str:
    """
    Render plain data (dicts, lists, str, int, float, bool, None) as block YAML.

    The metadata of a bag is rewritten at every file close, and ruamel's
    emitter costs about 1 ms per file listed: a 10-minute recording (600 files)
    took longer to describe than the 1 s between two closes.  The structure is
    fixed and plain, so this writes it directly, about a hundred times faster.
    Strings are JSON-quoted (a JSON string is a YAML double-quoted scalar, the
    same under YAML 1.1 and 1.2), so no value can read back as another type.
    """
    out: list[str] = []
    _emit(value, '', out)
    return '\n'.join(out) + '\n'


_PLAIN_KEY = re.compile(r'[A-Za-z_][A-Za-z0-9_./-]*')


def _scalar(value) -> str:
    if value is None:
        return 'null'
    if value is True or value is False:
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(int(value))
    if isinstance(value, float):
        return repr(value) if value == value and abs(value) != float('inf') else \
            ('.nan' if value != value else ('.inf' if value > 0 else '-.inf'))
    if isinstance(value, dict):
        return '{}'
    if isinstance(value, (list, tuple)):
        return '[]'
    return json.dumps(str(value), ensure_ascii=False)


def _emit(value, pad: str, out: list[str]) -> None:
    if isinstance(value, dict) and value:
        for key, item in value.items():
            key = str(key)
            name = key if _PLAIN_KEY.fullmatch(key) else json.dumps(key, ensure_ascii=False)
            if isinstance(item, dict) and item:
                out.append(f'{pad}{name}:')
                _emit(item, pad + '  ', out)
            elif isinstance(item, (list, tuple)) and item:
                out.append(f'{pad}{name}:')
                _emit(item, pad, out)          # list items at the key's indent, as rosbag2
            else:
                out.append(f'{pad}{name}: {_scalar(item)}')
    elif isinstance(value, (list, tuple)) and value:
        for item in value:
            if isinstance(item, (dict, list, tuple)) and item:
                sub: list[str] = []
                _emit(item, pad + '  ', sub)
                out.append(f'{pad}- {sub[0][len(pad) + 2:]}')
                out.extend(sub[1:])
            else:
                out.append(f'{pad}- {_scalar(item)}')
    else:
        out.append(f'{pad}{_scalar(value)}')


def dump_metadata(info: dict) -> str:
    """Render a ``rosbag2_bagfile_information`` dict as metadata.yaml text."""
    return yaml_block({'rosbag2_bagfile_information': info})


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
    refresh_qos : callable, optional
        ``refresh_qos(index)`` is called before a topic's record is created in
        a file whose topic has no offered QoS yet, so that the caller can
        :meth:`set_offered_qos` from the publishers it sees now.

    Notes
    -----
    A file is opened by the first message after :meth:`split` (no empty
    files); :meth:`split` closes it (summary / commit) and rewrites
    metadata.yaml listing every closed file.  Not thread-safe: the caller
    serialises the calls (the recorder holds its lock).

    Offered QoS, as rosbag2 stores it: rosbag2's recorder creates a topic when
    it discovers its publisher, so its QoS is known.  Here the topics are
    given first, so a topic without QoS yet gets its record in a file at its
    first message there (the publisher of a message received is on the graph
    by then), or when the file closes.  metadata.yaml and the sqlite3
    ``topics`` table take the QoS known when the file closes; an mcap channel
    record cannot change once written, so it keeps the QoS known at its
    topic's first message (a second publisher that appears later is in
    metadata.yaml only).

    """

    def __init__(self, path, *, storage: str = 'mcap', version: int = 9, max_bytes: int = 0,
                 custom_data: dict | None = None, ignore=(), refresh_qos=None):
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
        self._plugin_class = _crc_mcap_writer() if storage == 'mcap' else _sqlite3_writer()
        self.topics: list[_Topic] = []
        self.files: list[BagFileInfo] = []           # closed files
        self._open: BagFileInfo | None = None
        self._storage = None
        self._conns: list = []                 # the open file's connections; None: not yet
        self._conn_qos: list = []              # the QoS each connection was created with
        self._refresh_qos = refresh_qos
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
            self._conns.append(None)
            self._conn_qos.append(None)
            self._open.counts.append(0)
            if self.topics[-1].qos:
                self._add_connection(len(self.topics) - 1)
        return len(self.topics) - 1

    def set_offered_qos(self, index: int, profiles) -> None:
        """Set the offered QoS of a topic (rosbags ``Qos`` list); see the class notes."""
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
        conn = self._conns[index]
        if conn is None:
            conn = self._deferred_connection(index)
        storage.write(conn, timestamp, data)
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
        self._conns = [None] * len(self.topics)
        self._conn_qos = [None] * len(self.topics)
        self._types: set[str] = set()
        for i, t in enumerate(self.topics):
            if t.qos:                    # the rest at their first message (class notes)
                self._add_connection(i)
        bio = getattr(self._storage, 'bio', None)   # mcap: header on disk now, so a killed
        if bio is not None:                          # file is a readable mcap prefix
            bio.flush()

    def _deferred_connection(self, i: int):
        if not self.topics[i].qos and self._refresh_qos is not None:
            self._refresh_qos(i)
        return self._add_connection(i)

    def _add_connection(self, i: int):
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
        self._conns[i] = conn
        self._conn_qos[i] = list(t.qos)
        return conn

    def split(self) -> Path | None:
        """Close the open file and rewrite metadata.yaml; return the closed file (or None)."""
        if self._storage is None:
            return None
        # every topic has its record in every file, with the QoS known now where it can
        for i, conn in enumerate(self._conns):
            if conn is None:
                self._deferred_connection(i)
            elif self._conn_qos[i] != self.topics[i].qos and \
                    hasattr(self._storage, 'set_offered_qos'):
                self._storage.set_offered_qos(conn, qos_yaml(self.topics[i].qos))
        storage, info = self._storage, self._open
        self._storage = self._open = None
        self.files.append(info)
        meta = self.metadata()
        storage.close(self.version, yaml_block(meta).strip())   # the copy inside the file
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
        'ros_distro': ros_distro(),
    }


def qos_text(profiles: list) -> str:
    """Render already dumped QoS dicts as a YAML string (metadata version 8)."""
    from ruamel.yaml import YAML
    yaml = YAML(typ='safe')
    yaml.default_flow_style = False
    stream = io.StringIO()
    yaml.dump(list(profiles), stream)
    return stream.getvalue().strip()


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
