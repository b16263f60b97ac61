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

"""The bag package's seams: storage protocol, per-reader definitions, shared codec, plots."""
from __future__ import annotations

from cglp_ros.bag import (
    analyze_bag,
    BagAnalysis,
    joint_state_cdr,
    open_bag,
    read_signal,
    write_signal_bag,
)
from cglp_ros.bag.storage_mcap import McapReader
from cglp_ros.bag.storage_sqlite3 import Sqlite3Reader
from cglp_ros.wire import topics as T
from cglp_ros.wire.codec import decode_joint, parse_joint_field
import numpy as np
import pytest

FS = 10_000
N = 3_000


def _stamps(k):
    return (np.asarray(k, np.int64) * 1_000_000_000) // FS


def _custom_bag(path, definition: str, fields: dict, n: int = 50):
    """Write a bag of ``cglp_test/msg/Sample`` messages whose definition is ``definition``."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_types_from_msg, get_typestore, Stores
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(definition, 'cglp_test/msg/Sample'))
    cls = store.types['cglp_test/msg/Sample']
    w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()
    conn = w.add_connection('/sample', 'cglp_test/msg/Sample', msgdef=definition,
                            rihs01='RIHS01_' + '0' * 64)
    for i in range(n):
        msg = cls(**{name: value(i) for name, value in fields.items()})
        w.write(conn, int(_stamps(i)), bytes(store.serialize_cdr(msg, 'cglp_test/msg/Sample')))
    w.close()


def test_two_bags_with_different_definitions_of_one_type(tmp_path):
    """The definitions cache is per reader: the second bag is not decoded with the first's."""
    _custom_bag(tmp_path / 'a', 'float64 x\n', {'x': lambda i: float(i)})
    _custom_bag(tmp_path / 'b', 'float64 y\nfloat64 x\n',
                {'y': lambda i: -1.0, 'x': lambda i: 10.0 * i})
    _, xa = read_signal(tmp_path / 'a', '/sample', 'x')
    _, xb = read_signal(tmp_path / 'b', '/sample', 'x')
    _, yb = read_signal(tmp_path / 'b', '/sample', 'y')
    assert np.array_equal(xa, np.arange(50.0))
    assert np.array_equal(xb, 10.0 * np.arange(50))
    assert np.all(yb == -1.0)
    # and in the other order, in one process
    _, xa_again = read_signal(tmp_path / 'a', '/sample', 'x')
    assert np.array_equal(xa_again, xa)


def test_storage_readers_share_one_protocol(tmp_path):
    k = np.arange(N)
    e = 1e-9 * np.sin(k / 7.0)
    for storage, reader_cls, suffix in (('mcap', McapReader, 'mcap'),
                                        ('sqlite3', Sqlite3Reader, 'db3')):
        bag = tmp_path / storage
        write_signal_bag(bag, {T.ERROR: (_stamps(k), e), T.COMMAND: (_stamps(k), -e)},
                         storage=storage, command_topic=T.COMMAND)
        reader = reader_cls(bag / f'{storage}.{suffix}')
        error, command = '/' + T.ERROR, '/' + T.COMMAND          # as the bag names them
        assert reader.topics() == {error: T.JOINT_STATE, command: T.JOINT_STATE}
        assert reader.counts() == {error: N, command: N}
        assert reader.definitions()[T.JOINT_STATE][0] == 'ros2msg'
        batches = list(reader.messages([error]))
        assert {b.topic for b in batches} == {error} and sum(map(len, batches)) == N
        assert reader.report().complete
        _, values = parse_joint_field(batches[0].buf, batches[0].starts, batches[0].lens)
        assert np.array_equal(values, e[:len(values)])


def test_open_bag_signal_and_sample_indices(tmp_path):
    k = np.arange(N)
    write_signal_bag(tmp_path / 'bag', {T.COMMAND: (_stamps(k), 0.25 * k)},
                     command_topic=T.COMMAND)
    reader = open_bag(tmp_path / 'bag')
    command = '/' + T.COMMAND                                    # as the bag names it
    assert reader.metadata_counts() == reader.counts() == {command: N}
    assert reader.topics() == {command: T.JOINT_STATE}
    sig = reader.signal(T.COMMAND, 'effort[0]')
    assert np.array_equal(sig.samples(FS), k) and np.array_equal(sig.values, 0.25 * k)
    assert sig.header_stamps and sig.t[1] == 1 / FS


def test_vectorised_parse_and_struct_codec_read_one_layout():
    """Big-endian and XCDR2 messages leave the vectorised path for decode_joint, same values."""
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    raws = []
    for i in range(20):
        msg = types[T.JOINT_STATE](
            header=types['std_msgs/msg/Header'](
                stamp=types['builtin_interfaces/msg/Time'](sec=i, nanosec=7 * i), frame_id='f'),
            name=['a', 'bb'], position=np.array([1.5 * i, 2.0]),
            velocity=np.array([3.0]), effort=np.array([-i, 0.5]))
        little = i % 2 == 0
        raws.append(bytes(store.serialize_cdr(msg, T.JOINT_STATE, little_endian=little)))
    raws.append(joint_state_cdr(5_000_000_123, (), (), (2.5,)))
    lens = np.array([len(r) for r in raws])
    starts = np.concatenate([[0], np.cumsum(lens)[:-1]])
    buf = b''.join(raws)
    for which in range(3):
        idx = list(range(20)) + ([20] if which == 2 else [])
        stamps, values = parse_joint_field(buf, starts[idx], lens[idx], which, 0)
        for j, i in enumerate(idx):
            sec, nsec, *fields = decode_joint(raws[i])
            assert stamps[j] == sec * 10**9 + nsec and values[j] == fields[which][0]


def test_analysis_plots_itself(tmp_path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    k = np.arange(N)
    write_signal_bag(tmp_path / 'bag', {T.ERROR: (_stamps(k), 1e-9 * np.sin(k / 5.0))})
    a = analyze_bag(tmp_path / 'bag')
    assert isinstance(a, BagAnalysis)
    assert a.plot(tmp_path / 'e.png') == tmp_path / 'e.png'
    assert (tmp_path / 'e.png').stat().st_size > 10_000
    assert a.plot(tmp_path / 'plain') == tmp_path / 'plain.png'
    fig, ax = plt.subplots()
    assert a.plot(ax) is fig and len(ax.lines) == 1
    fig2, (ax_t, ax_f) = plt.subplots(2, 1)
    assert a.plot((ax_t, ax_f)) is fig2 and len(ax_f.lines) == 1
    plt.close('all')


def test_errors_name_the_file_and_message(tmp_path):
    from cglp_ros.bag import BagError
    k = np.arange(10)
    write_signal_bag(tmp_path / 'bag', {T.ERROR: (_stamps(k), np.zeros(10))})
    with pytest.raises(BagError, match=r'bag\.mcap \(chunk at byte \d+\): message 0 on '
                                       r'/cglp/error: JointState has no position\[3\]'):
        read_signal(tmp_path / 'bag', T.ERROR, 'position[3]')
    with pytest.raises(BagError, match='not of the form'):
        read_signal(tmp_path / 'bag', T.ERROR, 'position[99999999999999999999]')


def test_one_bag_of_several_files_reads_as_one_recording(tmp_path):
    """Issue 12's layout: one metadata.yaml listing <name>_0.mcap, <name>_1.mcap, ..."""
    from ruamel.yaml import YAML
    k = np.arange(N)
    e = 1e-9 * np.cos(k / 9.0)
    half = k < N // 2
    write_signal_bag(tmp_path / 'a', {T.ERROR: (_stamps(k[half]), e[half])})
    write_signal_bag(tmp_path / 'b', {T.ERROR: (_stamps(k[~half]), e[~half])})
    bag = tmp_path / 'a'
    (bag / 'a.mcap').rename(bag / 'rec_0.mcap')
    (tmp_path / 'b' / 'b.mcap').rename(bag / 'rec_1.mcap')
    yaml = YAML()
    info = yaml.load((bag / 'metadata.yaml').read_text())
    meta = info['rosbag2_bagfile_information']
    meta['relative_file_paths'] = ['rec_0.mcap', 'rec_1.mcap']
    meta['files'] = [{'path': 'rec_0.mcap', 'message_count': N // 2},
                     {'path': 'rec_1.mcap', 'message_count': N - N // 2}]
    meta['message_count'] = N
    meta['topics_with_message_count'][0]['message_count'] = N
    with (bag / 'metadata.yaml').open('w') as f:
        yaml.dump(info, f)
    a = analyze_bag(bag)
    assert a.complete and a.parts == 2 and a.samples == N and a.gaps == 0
    (bag / 'rec_1.mcap').unlink()
    a = analyze_bag(bag, recover=True)
    assert not a.complete and a.samples == N // 2
    assert any('rec_1.mcap listed in' in n for n in a.notes)
    assert any(f'{T.ERROR}: {N // 2} of {N} messages listed found' in n for n in a.notes)
