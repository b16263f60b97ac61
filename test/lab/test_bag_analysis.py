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

"""Bag analysis: exact statistics on bags written here, corrupt-bag errors via the CLI."""
from __future__ import annotations

import json
import shutil

from cglp_core.errors import ParameterError
from cglp_ros import cli
from cglp_ros.bag import (
    analyze_bag,
    EmptyBagError,
    FieldSink,
    joint_state_cdr,
    MissingTopicError,
    NotABagError,
    read_bag,
    read_signal,
    TruncatedBagError,
    write_signal_bag,
)
from cglp_ros.wire import topics as T
from cglp_ros.wire.codec import parse_joint_field
import numpy as np
import pytest

FS = 10_000
N = 4_000


def _stamps(k):
    return (np.asarray(k, np.int64) * 1_000_000_000) // FS


@pytest.fixture
def known():
    """Give a known error signal e_k (metres) with r_k and y_k = r_k - e_k, k = 0..N-1."""
    rng = np.random.default_rng(7)
    k = np.arange(N)
    e = 3e-9 * rng.standard_normal(N) + 2e-9 * np.sin(2 * np.pi * 50 * k / FS)
    r = 1e-3 * np.sin(2 * np.pi * 2 * k / FS)
    return k, e, r


def _exact(e):
    return float(np.sqrt(np.mean(np.square(e)))) * 1e9, float(np.max(np.abs(e))) * 1e9


# analyze_bag and _exact compute the same formula on the same samples (the bag
# stores the doubles exactly). numpy's pairwise sum of n <= 1e5 squares (>= 0)
# rounds <= 25 times in a block of 128 and once per level of log2(n / 128) <= 10,
# the square, the mean, the sqrt and the nm scaling add 4: <= 21 eps each side
# after the sqrt halves the sum's error, 64 eps for the two (measured 0: the same
# code on the same array). A typical sample lost or doubled moves it by ~1/(2 n).
RMS_REL = 64 * np.finfo(float).eps
# the maximum of |e| is exact; each side rounds it once, by the same nm scaling
MAX_REL = 2 * np.finfo(float).eps


def _write(path, known, storage='mcap', topics=(T.ERROR, T.REFERENCE, T.ENCODER, T.COMMAND),
           keep=None, diagnostics=()):
    k, e, r = known
    if keep is not None:
        k, e, r = k[keep], e[keep], r[keep]
    data = {T.ERROR: (_stamps(k), e), T.REFERENCE: (_stamps(k), r),
            T.ENCODER: (_stamps(k), r - e), T.COMMAND: (_stamps(k), 0.5 * r)}
    return write_signal_bag(path, {t: data[t] for t in topics}, storage=storage,
                            command_topic=T.COMMAND, diagnostics=diagnostics)


def _cli(capsys, *argv):
    code = cli.main(['analyze', *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_exact_rms_and_max_from_error_topic(tmp_path, known, storage):
    _write(tmp_path / 'bag', known, storage=storage,
           diagnostics=[(0, [(0, 'controller', 'running')]),
                        (10**8, [(1, 'controller', 'saturated'), (0, 'stage', 'ok')]),
                        (2 * 10**8, [(1, 'controller', 'saturated')])])
    a = analyze_bag(tmp_path / 'bag')
    rms, emax = _exact(known[1])
    assert a.source == 'error' and a.storage == storage
    assert a.e_rms_nm == pytest.approx(rms, rel=RMS_REL)
    assert a.e_max_nm == pytest.approx(emax, rel=MAX_REL)
    assert a.samples == N and a.expected_samples == N
    assert a.fs_hz == FS and a.fs_inferred
    assert a.gaps == 0 and a.missing_samples == 0 and a.duplicates == 0
    # integer ns stamps: one rounding each side
    assert a.t_start_s == 0.0
    assert a.span_s == pytest.approx((N - 1) / FS, rel=4 * np.finfo(float).eps)
    assert a.bag_messages == 4 * N + 3 and a.complete
    d = a.diagnostics
    assert d['messages'] == 3 and d['levels'] == {'OK': 2, 'WARN': 2}
    assert d['entries'][0] == {'level': 'WARN', 'name': 'controller', 'message': 'saturated',
                               'count': 2}
    json.dumps(a.to_dict())


def test_reference_minus_position_aligned_by_stamp(tmp_path, known):
    k, e, r = known
    # reference has 10 extra leading samples, encoder misses one sample in the middle
    write_signal_bag(tmp_path / 'bag', {
        T.REFERENCE: (_stamps(np.arange(N + 10)), np.concatenate([np.zeros(10), r])),
        T.ENCODER: (_stamps(np.delete(k, 1234) + 10), np.delete(r - e, 1234))})
    a = analyze_bag(tmp_path / 'bag')
    expect = np.delete(r - (r - e), 1234)
    assert a.source == 'reference-position'
    assert a.samples == N - 1
    assert a.unmatched == {'/' + T.REFERENCE: 11, '/' + T.ENCODER: 0}   # as the bag names them
    assert a.e_rms_nm == pytest.approx(_exact(expect)[0], rel=RMS_REL)
    assert a.e_max_nm == pytest.approx(_exact(expect)[1], rel=MAX_REL)
    assert a.gaps == 1 and a.missing_samples == 1


def test_gaps_counted_with_inferred_and_given_fs(tmp_path, known):
    keep = np.ones(N, bool)
    keep[100:105] = False
    keep[2000] = False
    _write(tmp_path / 'bag', known, keep=keep, topics=(T.ERROR,))
    a = analyze_bag(tmp_path / 'bag')
    assert (a.gaps, a.missing_samples, a.largest_gap_samples) == (2, 6, 5)
    assert a.samples == N - 6 and a.expected_samples == N
    assert a.e_rms_nm == pytest.approx(_exact(known[1][keep])[0], rel=RMS_REL)
    b = analyze_bag(tmp_path / 'bag', fs=FS)
    assert not b.fs_inferred and (b.gaps, b.missing_samples) == (2, 6)
    # the holes make the bag incomplete, and a note says how many samples are missing
    assert not a.complete and not b.complete
    assert '6 sample(s) missing in 2 gap(s) of the sample index of /cglp/error' in a.notes[0]
    # a rate the stamps do not step at is refused (it made every step a gap), naming both
    for wrong in (2 * FS, FS / 10):
        with pytest.raises(ParameterError, match=f'fs: {wrong:g} Hz does not match .* step '
                                                 f'at {FS:g} Hz'):
            analyze_bag(tmp_path / 'bag', fs=wrong)
    # within the tolerance (1 %: the stamps are k/fs to the nanosecond) it is taken as given
    assert analyze_bag(tmp_path / 'bag', fs=FS * 1.005).fs_hz == FS * 1.005


def test_engines_and_rosbags_deserialisation_agree(tmp_path, known):
    _write(tmp_path / 'bag', known)
    fast = analyze_bag(tmp_path / 'bag')
    slow = analyze_bag(tmp_path / 'bag', engine='rosbags')
    assert np.array_equal(fast.e, slow.e) and np.array_equal(fast.t, slow.t)
    t, v = read_signal(tmp_path / 'bag', T.ENCODER)
    assert np.array_equal(v, known[2] - known[1]) and t[1] == 1 / FS


def test_vectorised_cdr_matches_rosbags_on_irregular_messages():
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    rng = np.random.default_rng(3)
    raws = []
    for i in range(300):
        names = [('j' * int(rng.integers(1, 9))) for _ in range(int(rng.integers(0, 4)))]
        seqs = [rng.standard_normal(int(rng.integers(1, 4))) for _ in range(3)]
        msg = types[T.JOINT_STATE](
            header=types['std_msgs/msg/Header'](
                stamp=types['builtin_interfaces/msg/Time'](sec=i, nanosec=int(rng.integers(1e9))),
                frame_id='f' * int(rng.integers(0, 7))),
            name=names, position=seqs[0], velocity=seqs[1], effort=seqs[2])
        raws.append(bytes(store.serialize_cdr(msg, T.JOINT_STATE)))
    raws.append(joint_state_cdr(5, (), (), (2.5,)))      # empty position and velocity
    lens = np.array([len(r) for r in raws])
    starts = np.concatenate([[0], np.cumsum(lens)[:-1]])
    buf = np.frombuffer(b''.join(raws), np.uint8)
    for which, name in enumerate(('position', 'velocity', 'effort')):
        idx = list(range(300)) + ([300] if name == 'effort' else [])
        stamps, values = parse_joint_field(buf, starts[idx], lens[idx], which, 0)
        for j, i in enumerate(idx):
            msg = store.deserialize_cdr(raws[i], T.JOINT_STATE)
            assert values[j] == getattr(msg, name)[0]
            assert stamps[j] == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def test_cli_json_plot_and_topic_names(tmp_path, known, capsys):
    k, e, r = known
    write_signal_bag(tmp_path / 'lab', {'/lab/err': (_stamps(k), e),
                                        '/lab/ref': (_stamps(k), r),
                                        '/lab/pos': (_stamps(k), r - e)})
    png = tmp_path / 'e.png'
    code, out, err = _cli(capsys, tmp_path / 'lab', '--error-topic', '/lab/err', '--json',
                          '--plot', png)
    assert code == 0, err
    d = json.loads(out)['bags'][0]
    assert d['e_rms_nm'] == pytest.approx(_exact(e)[0], rel=RMS_REL)
    assert d['topics_used'] == ['/lab/err'] and d['samples'] == N
    assert png.stat().st_size > 10_000
    code, out, err = _cli(capsys, tmp_path / 'lab', '--reference-topic', '/lab/ref',
                          '--position-topic', '/lab/pos', '--from', 'reference-position')
    assert code == 0, err
    assert '/lab/ref - /lab/pos' in out and 'e_RMS' in out


def test_recorder_layout_parent_dir_with_splits(tmp_path, known):
    keep_a = np.arange(N) < 1500
    _write(tmp_path / 'rec' / 'split_0000', known, keep=keep_a)
    _write(tmp_path / 'rec' / 'split_0001', known, keep=~keep_a)
    a = analyze_bag(tmp_path / 'rec')
    assert a.parts == 2 and a.samples == N and a.gaps == 0 and a.complete
    assert a.e_rms_nm == pytest.approx(_exact(known[1])[0], rel=RMS_REL)


# ------------------------------------------------------------------ bad input

def test_not_a_bag(tmp_path, capsys):
    (tmp_path / 'empty').mkdir()
    (tmp_path / 'notes.txt').write_text('hello\n')
    for target, what in [(tmp_path / 'empty', 'not a rosbag2 bag'),
                         (tmp_path / 'notes.txt', 'not a rosbag2 bag'),
                         (tmp_path / 'nope', 'no such file')]:
        code, out, err = _cli(capsys, target)
        assert code == 2 and what in err and err.count('\n') == 1, err
    with pytest.raises(NotABagError):
        analyze_bag(tmp_path / 'empty')


def test_truncated_mcap_with_metadata(tmp_path, known, capsys):
    _write(tmp_path / 'bag', known)
    mcap = tmp_path / 'bag' / 'bag.mcap'
    size = mcap.stat().st_size
    with mcap.open('r+b') as f:
        f.truncate(size * 2 // 3)
    code, out, err = _cli(capsys, tmp_path / 'bag')
    assert code == 2 and err.count('\n') == 1
    assert 'truncated bag' in err and 'cut inside a record' in err and 'readable' in err
    code, out, err = _cli(capsys, tmp_path / 'bag', '--recover', '--json')
    assert code == 0, err
    d = json.loads(out)['bags'][0]
    assert not d['complete'] and 0 < d['samples'] < N and d['gaps'] == 0
    assert d['notes'] and 'cut inside a record' in d['notes'][0]


def test_killed_writer_metadata_missing(tmp_path, known, capsys):
    """What SIGKILL leaves: no metadata.yaml, mcap without summary/footer (cut after a chunk)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    w = Writer(tmp_path / 'rec' / 'split_0000', version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()
    conn = w.add_connection(T.ERROR, T.JOINT_STATE, typestore=store)
    e = np.resize(known[1], 30_000)            # > 1 MiB: rosbags flushes one chunk
    in_file, chunks = 0, 0
    for i in range(len(e)):
        w.write(conn, int(_stamps(i)), joint_state_cdr(int(_stamps(i)), (float(e[i]),)))
        if len(w.storage.chunks) > chunks:       # a chunk went to the file
            chunks, in_file = len(w.storage.chunks), i + 1
    assert 0 < in_file < len(e)
    w.storage.bio.flush()          # the process dies here: no close(), no metadata.yaml
    killed = tmp_path / 'rec' / 'split_0000'
    assert not (killed / 'metadata.yaml').exists()
    code, out, err = _cli(capsys, tmp_path / 'rec')
    assert code == 2 and err.count('\n') == 1
    assert 'metadata.yaml missing' in err and 'summary and footer missing' in err
    readable = int(err.split(' messages readable')[0].split()[-1])
    assert readable == in_file
    a = analyze_bag(tmp_path / 'rec', recover=True)
    assert a.samples == readable and not a.complete
    assert a.e_rms_nm == pytest.approx(_exact(e[:readable])[0], rel=RMS_REL)
    w.storage.bio.close()


def test_truncated_sqlite3(tmp_path, known, capsys):
    _write(tmp_path / 'bag', known, storage='sqlite3')
    db = tmp_path / 'bag' / 'bag.db3'
    with db.open('r+b') as f:
        f.truncate(db.stat().st_size // 2)
    code, out, err = _cli(capsys, tmp_path / 'bag')
    assert code == 2 and err.count('\n') == 1
    assert 'truncated bag' in err and 'bag.db3' in err


def test_missing_storage_file_and_bad_metadata(tmp_path, known, capsys):
    _write(tmp_path / 'bag', known)
    shutil.copytree(tmp_path / 'bag', tmp_path / 'bag2')
    (tmp_path / 'bag' / 'bag.mcap').unlink()
    code, out, err = _cli(capsys, tmp_path / 'bag')
    assert code == 2 and 'bag.mcap listed in' in err and 'missing' in err
    (tmp_path / 'bag2' / 'metadata.yaml').write_text('rosbag2_bagfile_information: [\n')
    code, out, err = _cli(capsys, tmp_path / 'bag2')
    assert code == 2 and 'unreadable rosbag2 metadata' in err and err.count('\n') == 1


def test_missing_topic(tmp_path, known, capsys):
    _write(tmp_path / 'bag', known, topics=(T.REFERENCE, T.COMMAND))
    code, out, err = _cli(capsys, tmp_path / 'bag')
    assert code == 2 and err.count('\n') == 1
    # the names found are the bag's (/cglp/reference), the others as asked for
    assert f'no messages on {T.ERROR}, nor on both /{T.REFERENCE} and {T.ENCODER}' in err
    assert f'/{T.COMMAND} ({N})' in err
    with pytest.raises(MissingTopicError):
        analyze_bag(tmp_path / 'bag', source='error')
    with pytest.raises(MissingTopicError):
        read_signal(tmp_path / 'bag', '/nope')


def test_empty_bag(tmp_path, capsys):
    write_signal_bag(tmp_path / 'bag', {T.ERROR: ([], [])})
    code, out, err = _cli(capsys, tmp_path / 'bag')
    assert code == 2 and 'empty bag: 0 messages' in err and err.count('\n') == 1
    with pytest.raises(EmptyBagError):
        analyze_bag(tmp_path / 'bag')


def test_truncated_error_carries_readable_count(tmp_path, known):
    _write(tmp_path / 'bag', known, topics=(T.ERROR,))
    (tmp_path / 'bag' / 'metadata.yaml').unlink()
    mcap = tmp_path / 'bag' / 'bag.mcap'
    data = mcap.read_bytes()
    mcap.write_bytes(data[:-100])                      # footer and part of the summary gone
    with pytest.raises(TruncatedBagError) as info:
        analyze_bag(tmp_path / 'bag')
    assert info.value.readable == N                    # all chunks precede the summary
    contents = read_bag(tmp_path / 'bag', {T.ERROR: FieldSink()})
    assert contents.truncated and contents.message_count == N


def test_split_killed_before_anything_reached_disk(tmp_path, known, capsys):
    _write(tmp_path / 'rec' / 'split_0000', known, topics=(T.ERROR,))
    (tmp_path / 'rec' / 'split_0001').mkdir()
    (tmp_path / 'rec' / 'split_0001' / 'split_0001.mcap').write_bytes(b'')
    code, out, err = _cli(capsys, tmp_path / 'rec')
    assert code == 2 and err.count('\n') == 1
    assert 'split_0001/split_0001.mcap (metadata.yaml missing): 0-byte file' in err
    assert f'{N} messages readable' in err
    code, out, err = _cli(capsys, tmp_path / 'rec', '--recover')
    assert code == 0 and 'TRUNCATED' in out and f'samples      {N} of {N}' in out


@pytest.mark.parametrize('mode, storage', [('STORAGE', 'MCAP'), ('MESSAGE', 'MCAP'),
                                           ('FILE', 'MCAP'), ('MESSAGE', 'SQLITE3'),
                                           ('FILE', 'SQLITE3')])
def test_compressed_bags(tmp_path, known, mode, storage):
    """Zstd chunks (as ros2 bag record presets write), per-message and whole-file modes."""
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    w = Writer(tmp_path / 'bag', version=9, storage_plugin=StoragePlugin[storage])
    w.set_compression(CompressionMode[mode], CompressionFormat.ZSTD)
    w.open()
    conn = w.add_connection(T.ERROR, T.JOINT_STATE, typestore=store)
    e = known[1]
    for i in range(N):
        w.write(conn, int(_stamps(i)), joint_state_cdr(int(_stamps(i)), (float(e[i]),)))
    w.close()
    a = analyze_bag(tmp_path / 'bag')
    assert a.complete and a.samples == N
    assert a.e_rms_nm == pytest.approx(_exact(e)[0], rel=RMS_REL)


def test_skip_s_uses_the_simulator_metric_rule(tmp_path):
    from cglp_core.sim.metrics import metrics
    fs = 10e3
    e = np.concatenate([np.full(1000, 5e-6), np.random.default_rng(1).normal(0, 1e-7, 4000)])
    bag = tmp_path / 'skip'
    stamps = (np.arange(e.size) * 1e9 / fs).astype(np.int64)
    write_signal_bag(bag, {'/cglp/error': (stamps, e)})
    a = analyze_bag(bag, skip_s=0.1)
    m = metrics(e, fs, 0.1)
    assert a.skip_s == 0.1
    assert a.e_rms_nm == pytest.approx(m['e_rms_nm'], rel=RMS_REL)
    assert a.e_max_nm == pytest.approx(m['e_max_nm'], rel=MAX_REL)
    whole = analyze_bag(bag)
    # 5e-6 m times 1e9: one rounding
    assert whole.e_max_nm == pytest.approx(5000.0, rel=4 * np.finfo(float).eps)
    assert a.e_max_nm < 1000.0
