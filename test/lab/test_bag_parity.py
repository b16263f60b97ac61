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
Bags as rosbag2 Jazzy writes them: metadata.yaml, the mcap records, the sqlite3 tables.

The reference is written out here from rosbag2's own sources (Jazzy, metadata
version 9), not from our writer:

- ``rosbag2_storage/yaml.hpp``: the keys of ``rosbag2_bagfile_information`` and
  of its topics and files, with the types its decoder asks for;
- ``rosbag2_storage_mcap/src/mcap_storage.cpp``: the ``ros2`` profile, channel
  metadata ``offered_qos_profiles`` and ``topic_type_hash`` (``create_topic``),
  and the ``rosbag2`` metadata record holding ``ROS_DISTRO``
  (``update_metadata``; ``get_metadata`` reads the first such record only);
- ``rosbag2_storage_sqlite3``'s schema version 4: five tables and the timestamp
  index, ``schema.ros_distro`` the distribution.

The mcap file is walked record by record here (opcode, length, body, as the
MCAP specification lays them out), independently of ``cglp_ros.bag``'s reader.
"""
from __future__ import annotations

import io
import sqlite3
import struct

from cglp_ros.bag import joint_state_cdr, write_signal_bag
from cglp_ros.bag.writer import ros_distro, SplitBagWriter
from cglp_ros.nodes.recorder import topic_spec
from cglp_ros.wire import topics as T
import pytest
import yaml

#: metadata.yaml, version 9: key -> type, as rosbag2_storage's YAML decoder reads it.
BAG_KEYS = {'version': int, 'storage_identifier': str, 'duration': dict,
            'starting_time': dict, 'message_count': int, 'topics_with_message_count': list,
            'compression_format': str, 'compression_mode': str,
            'relative_file_paths': list, 'files': list, 'custom_data': (dict, type(None)),
            'ros_distro': str}
TOPIC_KEYS = {'name': str, 'type': str, 'serialization_format': str,
              # version 9 stores the profiles as a YAML list (8 and older: one string)
              'offered_qos_profiles': list, 'type_description_hash': str}
FILE_KEYS = {'path': str, 'starting_time': dict, 'duration': dict, 'message_count': int}
#: The QoS policy keys of one version-9 offered profile.
QOS_KEYS = {'history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
            'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions'}
#: rosbag2_storage_sqlite3, schema version 4: table -> column names in order.
SQLITE_TABLES = {
    'schema': ['schema_version', 'ros_distro'],
    'metadata': ['id', 'metadata_version', 'metadata'],
    'topics': ['id', 'name', 'type', 'serialization_format', 'offered_qos_profiles',
               'type_description_hash'],
    'message_definitions': ['id', 'topic_type', 'encoding', 'encoded_message_definition',
                            'type_description_hash'],
    'messages': ['id', 'topic_id', 'timestamp', 'data'],
}
TOPICS = (T.ERROR, T.REFERENCE)
N = 50


def _qos():
    from rosbags.rosbag2.metadata import Qos
    from rosbags.rosbag2.metadata import QosDurability as D, QosHistory as H
    from rosbags.rosbag2.metadata import QosLiveliness as L, QosReliability as R
    from rosbags.rosbag2.metadata import QosTime as Tm
    never = Tm(sec=9223372036, nsec=854775807)
    return Qos(H.KEEP_LAST, 1000, R.RELIABLE, D.VOLATILE, never, never, L.AUTOMATIC, never,
               False)


def _recording(bag, storage):
    """Write a bag as the recorder does: /cglp/reference's publisher appears after the open."""
    late = {'seen': False}
    writer = None

    def refresh(index):                  # the recorder looks at the graph again here
        if index == 1 and late['seen']:
            writer.set_offered_qos(1, [_qos()])

    writer = SplitBagWriter(bag, storage=storage, custom_data={'cglp.test': 'a value'},
                            refresh_qos=refresh)
    for t in TOPICS:
        s = topic_spec(t, T.JOINT_STATE)
        writer.add_topic(t, s.msgtype, msgdef=s.msgdef, rihs01=s.rihs01)
    writer.set_offered_qos(0, [_qos()])
    for k in range(N):
        st = 1_000_000 + 100_000 * k
        writer.write(0, st, joint_state_cdr(st, (1e-9 * k,)))
        if k == N // 2:
            late['seen'] = True          # the publisher of the reference is discovered
        if k >= N // 2:
            writer.write(1, st, joint_state_cdr(st, (0.0,)))
    writer.close()


def _check_types(obj: dict, keys: dict, where: str):
    assert set(obj) == set(keys), f'{where}: {sorted(set(obj) ^ set(keys))}'
    for key, kind in keys.items():
        assert isinstance(obj[key], kind), f'{where}.{key}: {type(obj[key]).__name__}'


def _check_metadata(info: dict):
    _check_types(info, BAG_KEYS, 'rosbag2_bagfile_information')
    assert info['version'] == 9
    assert info['ros_distro'] == ros_distro() != 'rosbags'
    assert set(info['duration']) == {'nanoseconds'}
    assert set(info['starting_time']) == {'nanoseconds_since_epoch'}
    for entry in info['topics_with_message_count']:
        assert set(entry) == {'topic_metadata', 'message_count'}
        _check_types(entry['topic_metadata'], TOPIC_KEYS, entry['topic_metadata']['name'])
        assert entry['topic_metadata']['type_description_hash'].startswith('RIHS01_')
        for profile in entry['topic_metadata']['offered_qos_profiles']:
            assert set(profile) == QOS_KEYS
    for entry in info['files']:
        _check_types(entry, FILE_KEYS, entry['path'])
    if info['custom_data'] is not None:
        assert all(isinstance(k, str) and isinstance(v, str)
                   for k, v in info['custom_data'].items())


def _string(b: io.BytesIO) -> str:
    (n,) = struct.unpack('<I', b.read(4))
    return b.read(n).decode()


def _map(b: io.BytesIO) -> dict:
    (n,) = struct.unpack('<I', b.read(4))
    body, out = io.BytesIO(b.read(n)), {}
    while body.tell() < n:
        key = _string(body)
        out[key] = _string(body)
    return out


def _mcap_records(data: bytes):
    """Yield ``(opcode, body)`` of every record, the records inside chunks included."""
    assert data[:8] == b'\x89MCAP0\r\n' and data[-8:] == b'\x89MCAP0\r\n'
    at = 8
    while at < len(data) - 8:
        op, length = data[at], struct.unpack_from('<Q', data, at + 1)[0]
        body = data[at + 9:at + 9 + length]
        at += 9 + length
        if op == 0x06:                                  # Chunk: walk its records
            b = io.BytesIO(body)
            b.read(8 + 8 + 8 + 4)
            assert _string(b) == ''                      # uncompressed, as rosbag2's default
            (size,) = struct.unpack('<Q', b.read(8))
            inner, pos = b.read(size), 0
            while pos < len(inner):
                iop, ilen = inner[pos], struct.unpack_from('<Q', inner, pos + 1)[0]
                yield iop, inner[pos + 9:pos + 9 + ilen]
                pos += 9 + ilen
        else:
            yield op, body


def _mcap_summary(path):
    header, channels, metadata, schemas = None, {}, [], set()
    for op, body in _mcap_records(path.read_bytes()):
        b = io.BytesIO(body)
        if op == 0x01:
            header = (_string(b), _string(b))
        elif op == 0x03:
            b.read(2)
            schemas.add((_string(b), _string(b)))
        elif op == 0x04:
            (cid,) = struct.unpack('<H', b.read(2))
            b.read(2)
            topic, encoding = _string(b), _string(b)
            record = (topic, encoding, tuple(sorted(_map(b).items())))
            # a channel written twice (in a chunk and in the summary) is the same record
            assert channels.setdefault(cid, record) == record
        elif op == 0x0C:
            metadata.append((_string(b), _map(b)))
    return header, channels, metadata, schemas


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_a_recorded_bag_has_what_rosbag2_writes(tmp_path, storage):
    bag = tmp_path / 'rec'
    _recording(bag, storage)
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    _check_metadata(info)
    by_topic = {e['topic_metadata']['name']: e for e in info['topics_with_message_count']}
    assert {t: e['message_count'] for t, e in by_topic.items()} == \
        {T.ERROR: N, T.REFERENCE: N - N // 2}
    # the reference's publisher came late: its QoS is in the metadata all the same
    assert all(len(e['topic_metadata']['offered_qos_profiles']) == 1 for e in by_topic.values())
    path = bag / info['relative_file_paths'][0]
    if storage == 'mcap':
        header, channels, metadata, schemas = _mcap_summary(path)
        assert header[0] == 'ros2'
        assert {s[1] for s in schemas} == {'ros2msg'}
        for topic, encoding, meta in channels.values():
            meta = dict(meta)
            assert encoding == 'cdr'
            assert set(meta) == {'offered_qos_profiles', 'topic_type_hash'}, topic
            assert meta['topic_type_hash'] == by_topic[topic]['topic_metadata'][
                'type_description_hash']
            # the QoS known at the channel's creation: the late one's first message
            assert yaml.safe_load(meta['offered_qos_profiles'])[0]['depth'] == 1000, topic
        assert sorted(c[0] for c in channels.values()) == sorted(TOPICS)
        # the first 'rosbag2' record is the one ros2 bag info reads ROS_DISTRO from.
        # Different on purpose: it also holds rosbags' serialized_metadata (the bag's
        # metadata.yaml inside the file, so that one file describes itself); rosbag2
        # ignores a key it does not ask for.
        name, first = metadata[0]
        assert name == 'rosbag2' and first['ROS_DISTRO'] == ros_distro()
        assert set(first) == {'ROS_DISTRO', 'serialized_metadata'}
        assert yaml.safe_load(first['serialized_metadata'])['ros_distro'] == ros_distro()
    else:
        with sqlite3.connect(path) as db:
            tables = {r[0] for r in db.execute(
                'SELECT name FROM sqlite_master WHERE type = ?', ('table',))}
            assert tables == set(SQLITE_TABLES)
            for table, columns in SQLITE_TABLES.items():
                assert [r[1] for r in db.execute(f'PRAGMA table_info({table})')] == columns
            assert db.execute('SELECT name FROM sqlite_master WHERE type = ?',
                              ('index',)).fetchall() == [('timestamp_idx',)]
            assert db.execute('SELECT schema_version, ros_distro FROM schema').fetchall() == \
                [(4, ros_distro())]
            qos = dict(db.execute('SELECT name, offered_qos_profiles FROM topics'))
            assert set(qos) == set(TOPICS)
            assert all(yaml.safe_load(q)[0]['depth'] == 1000 for q in qos.values()), qos
            (stored,) = db.execute('SELECT metadata FROM metadata').fetchone()
            assert yaml.safe_load(stored)['ros_distro'] == ros_distro()


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_a_written_signal_bag_names_the_distribution(tmp_path, storage):
    bag = tmp_path / 'sig'
    write_signal_bag(bag, {T.ERROR: ([1, 2, 3], [0.0, 1.0, 2.0])}, storage=storage)
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['ros_distro'] == ros_distro()
    # the rosbags writer names no publisher: its topics carry no QoS
    _check_metadata(info)


def test_the_distribution_is_the_environments(monkeypatch):
    monkeypatch.setenv('ROS_DISTRO', 'rolling')
    assert ros_distro() == 'rolling'
    monkeypatch.delenv('ROS_DISTRO')
    assert ros_distro() == 'jazzy'


@pytest.mark.parametrize('value', [
    'yes', 'no', 'on', '0', '1e3', '', 'null', '~', '- a', 'a: b', '{"json": 1}', '#x',
    "it's", 'ü', 'line\nbreak', ' lead', 'tab\t', 0, -7, 2**63 - 1, 1.5, -0.0, True, None,
    [], {}, [1, 'x', [2]], {'k': {'n': []}}])
def test_the_metadata_writer_round_trips_every_value(value):
    from cglp_ros.bag.writer import yaml_block
    from ruamel.yaml import YAML
    data = {'rosbag2_bagfile_information': {'custom_data': {'key': value},
                                            'a key: quoted': [value, {'x': value}]}}
    text = yaml_block(data)
    # both YAML readers a lab's scripts use get back exactly what was written
    assert yaml.safe_load(text) == data
    assert YAML(typ='safe').load(text) == data


def test_a_recorded_bags_metadata_reads_back_as_written(tmp_path):
    bag = tmp_path / 'rec'
    _recording(bag, 'mcap')
    text = (bag / 'metadata.yaml').read_text()
    info = yaml.safe_load(text)['rosbag2_bagfile_information']
    from ruamel.yaml import YAML
    assert YAML(typ='safe').load(text)['rosbag2_bagfile_information'] == info
    assert info['topics_with_message_count'][0]['topic_metadata']['offered_qos_profiles'][0][
        'deadline'] == {'sec': 9223372036, 'nsec': 854775807}
