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

"""A damaged bag is never called complete: CRCs, counts, splits, duplicates, JSON (issue 13)."""
from __future__ import annotations

import json
import shutil
import sqlite3
import struct
import zlib

from cglp_ros import cli
from cglp_ros.bag import analyze_bag, TruncatedBagError, write_signal_bag
from cglp_ros.wire import topics as T
import numpy as np
import pytest

FS = 10_000
N = 12_000              # 4 topics x 12k messages: five 1 MiB chunks
TOPICS = (T.ERROR, T.REFERENCE, T.ENCODER, T.COMMAND)


def _stamps(k):
    return (np.asarray(k, np.int64) * 1_000_000_000) // FS


def _signal(k):
    k = np.asarray(k)
    return 2e-9 * np.sin(2 * np.pi * 13 * k / FS) + 1e-9 * np.cos(k / 3.0)


def _write(path, k=None, topics=TOPICS, e=None, storage='mcap'):
    k = np.arange(N) if k is None else np.asarray(k)
    e = _signal(k) if e is None else e
    r = 1e-3 * np.sin(k / 1000.0)
    data = {T.ERROR: (_stamps(k), e), T.REFERENCE: (_stamps(k), r),
            T.ENCODER: (_stamps(k), r - e), T.COMMAND: (_stamps(k), 0.1 * r)}
    write_signal_bag(path, {t: data[t] for t in topics}, command_topic=T.COMMAND,
                     storage=storage)
    return e


def _rms_nm(e):
    return float(np.sqrt(np.mean(np.square(e)))) * 1e9


# analyze_bag computes _rms_nm's formula on the samples it kept (the bag stores
# the doubles exactly). numpy's pairwise sum of n <= N squares (>= 0) rounds <= 25
# times in a block of 128 and once per level of log2(N / 128) < 7; the square, the
# mean, the sqrt and the nm scaling add 4: <= 18 eps each side after the sqrt halves
# the sum's error, 64 eps for the two (measured 0: the same code on the same array).
# A typical sample lost or doubled moves it by ~1/(2 N) = 4e-5.
RMS_REL = 64 * np.finfo(float).eps


def _records(data: bytes):
    """(opcode, record start, body length) of every top-level mcap record."""
    pos = 8
    while pos + 9 <= len(data):
        op = data[pos]
        (ln,) = struct.unpack_from('<Q', data, pos + 1)
        yield op, pos, ln
        pos += 9 + ln
        if op == 0x02:
            break


def _chunks(data: bytes):
    return [(pos, ln) for op, pos, ln in _records(data) if op == 0x06]


def _cli(capsys, *argv):
    try:
        code = cli.main(['analyze', *map(str, argv)])
    except SystemExit as exc:           # refused while parsing (argparse exits)
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def _strict_json(text):
    def refuse(name):
        raise ValueError(f'{name} is not JSON')
    return json.loads(text, parse_constant=refuse)


# ------------------------------------------------------------------ chunk CRCs

def test_writer_fills_in_chunk_crcs(tmp_path):
    _write(tmp_path / 'bag')
    data = (tmp_path / 'bag' / 'bag.mcap').read_bytes()
    chunks = _chunks(data)
    assert len(chunks) >= 3
    for pos, ln in chunks:
        body = data[pos + 9:pos + 9 + ln]
        _, _, size, crc = struct.unpack_from('<QQQI', body, 0)
        (clen,) = struct.unpack_from('<I', body, 28)
        records = body[40 + clen:40 + clen + size]
        assert crc != 0 and crc == zlib.crc32(records)


def test_value_changed_inside_a_chunk_is_caught(tmp_path, capsys):
    _write(tmp_path / 'bag')
    mcap = tmp_path / 'bag' / 'bag.mcap'
    data = bytearray(mcap.read_bytes())
    pos, ln = _chunks(data)[1]
    data[pos + 9 + ln // 2] ^= 0x40                      # one bit, mid-chunk
    mcap.write_bytes(bytes(data))
    code, out, err = _cli(capsys, tmp_path / 'bag')
    assert code == 2 and err.count('\n') == 1
    assert f'chunk at byte {pos} damaged (chunk CRC mismatch)' in err and 'bag.mcap' in err
    with pytest.raises(TruncatedBagError):
        analyze_bag(tmp_path / 'bag')
    a = analyze_bag(tmp_path / 'bag', recover=True)
    assert not a.complete and a.samples < N


def test_recover_skips_a_bad_chunk_and_reads_the_rest(tmp_path):
    e = _write(tmp_path / 'bag')
    mcap = tmp_path / 'bag' / 'bag.mcap'
    data = bytearray(mcap.read_bytes())
    pos, _ = _chunks(data)[1]
    struct.pack_into('<Q', data, pos + 9 + 16, 12345)    # uncompressed_size: wrong
    mcap.write_bytes(bytes(data))
    a = analyze_bag(tmp_path / 'bag', recover=True)
    assert not a.complete
    assert a.t_end_s == pytest.approx((N - 1) / FS)      # the chunks after it are read
    assert a.gaps == 1 and 0 < a.missing_samples < N // 2
    lost = int(a.notes[0].split('skipped: ')[1].split()[0])
    assert a.bag_messages == 4 * N - lost
    kept = np.rint(a.t * FS).astype(int)
    assert a.e_rms_nm == pytest.approx(_rms_nm(e[kept]), rel=RMS_REL)


def _rosbags_error_samples(bag):
    """(log time, position[0]) of every /cglp/error message, read by rosbags."""
    from rosbags.highlevel import AnyReader
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic.lstrip('/') == T.ERROR.lstrip('/')]
        return [(t, reader.deserialize(raw, c.msgtype).position[0])
                for c, t, raw in reader.messages(connections=conns)]


@pytest.mark.parametrize('damage', ['opcode', 'length', 'both'])
def test_recover_scans_past_a_damaged_record_header(tmp_path, capsys, damage):
    _write(tmp_path / 'bag')
    truth = _rosbags_error_samples(tmp_path / 'bag')     # the undamaged bag, read by rosbags
    mcap = tmp_path / 'bag' / 'bag.mcap'
    data = bytearray(mcap.read_bytes())
    chunks = _chunks(data)
    assert len(chunks) >= 4
    pos, ln = chunks[2]                                  # a chunk in the middle of the data
    # what the chunk holds, from its message index records (channel 1 is /cglp/error)
    lost_times = {1: set(), 'all': 0}
    for op, p, n in _records(data):
        if op == 0x07 and chunks[2][0] < p < chunks[3][0]:
            (cid,) = struct.unpack_from('<H', data, p + 9)
            rows = np.frombuffer(data, '<u8', (n - 6) // 8, p + 9 + 6).reshape(-1, 2)
            lost_times['all'] += len(rows)
            if cid == 1:
                lost_times[1] |= set(rows[:, 0].tolist())
    total_in_chunk = lost_times['all']
    in_chunk = sum(1 for t, _ in truth if t in lost_times[1])
    assert 0 < in_chunk < total_in_chunk
    if damage in ('opcode', 'both'):
        data[pos] = 0xA7                                 # not an mcap opcode
    if damage in ('length', 'both'):
        struct.pack_into('<Q', data, pos + 1, 0x4141414141414141)   # beyond the file
    mcap.write_bytes(bytes(data))

    code, out, err = _cli(capsys, tmp_path / 'bag')      # without --recover: an error
    assert code == 2 and err.count('\n') == 1 and 'truncated bag' in err
    assert f'damaged record header at byte {pos}' in err and 'bag.mcap' in err
    assert '"complete": true' not in out
    a = analyze_bag(tmp_path / 'bag', recover=True)
    assert not a.complete
    kept = [(t, v) for t, v in truth if t not in lost_times[1]]
    assert a.samples == len(truth) - in_chunk == len(kept)
    assert a.bag_messages == 4 * N - total_in_chunk      # every other chunk is read
    assert a.t_end_s == pytest.approx((N - 1) / FS)
    assert a.e_rms_nm == pytest.approx(_rms_nm([v for _, v in kept]), rel=RMS_REL)
    note = ' '.join(a.notes)
    assert 'bag.mcap' in note and f'damaged record header at byte {pos}' in note
    # the samples lost: the metadata's count and the file's own statistics both say so
    assert f'{T.ERROR}: {N - in_chunk} of {N} messages listed found ({in_chunk} lost)' in note
    assert f'{total_in_chunk} of {4 * N} message(s) lost' in note


def test_recover_scans_past_a_damaged_message_index_header(tmp_path):
    e = _write(tmp_path / 'bag')
    mcap = tmp_path / 'bag' / 'bag.mcap'
    data = bytearray(mcap.read_bytes())
    chunks = _chunks(data)
    index = [p for op, p, _ in _records(data) if op == 0x07 and chunks[1][0] < p < chunks[2][0]]
    data[index[1]] = 0x00                                # the 2nd index record of chunk 1
    mcap.write_bytes(bytes(data))
    with pytest.raises(TruncatedBagError, match=f'damaged record header at byte {index[1]}'):
        analyze_bag(tmp_path / 'bag')
    a = analyze_bag(tmp_path / 'bag', recover=True)
    # the chunk's own records are intact (CRC): nothing is lost, but the file is damaged
    assert not a.complete and a.samples == N and a.bag_messages == 4 * N
    assert a.e_rms_nm == pytest.approx(_rms_nm(e), rel=RMS_REL)


# ------------------------------------------------------------------ counts

def test_message_index_pointing_at_another_channel_is_not_trusted(tmp_path):
    """The chunk's CRC-protected records win over its (unprotected) message index."""
    e = _write(tmp_path / 'bag')
    mcap = tmp_path / 'bag' / 'bag.mcap'
    data = bytearray(mcap.read_bytes())
    index = [pos for op, pos, _ in _records(data) if op == 0x07]
    (first_cid,) = struct.unpack_from('<H', data, index[0] + 9)
    struct.pack_into('<H', data, index[1] + 9, first_cid)   # two bytes: reference -> error
    mcap.write_bytes(bytes(data))
    a = analyze_bag(tmp_path / 'bag')
    assert a.complete and a.samples == N and a.duplicates == 0
    assert a.e_rms_nm == pytest.approx(_rms_nm(e), rel=RMS_REL)


def test_per_topic_counts_checked_against_metadata(tmp_path, capsys):
    _write(tmp_path / 'bag')
    meta = tmp_path / 'bag' / 'metadata.yaml'
    text = meta.read_text()
    from ruamel.yaml import YAML
    yaml = YAML()
    info = yaml.load(text)
    for t in info['rosbag2_bagfile_information']['topics_with_message_count']:
        name = t['topic_metadata']['name']
        t['message_count'] += {'/' + T.ERROR: 2901, '/' + T.REFERENCE: -2901}.get(name, 0)
    with meta.open('w') as f:
        yaml.dump(info, f)
    code, out, err = _cli(capsys, tmp_path / 'bag')
    assert code == 2 and err.count('\n') == 1
    assert f'/{T.ERROR}: {N} of {N + 2901} messages listed found (2901 lost)' in err
    assert 'metadata.yaml' in err


def test_metadata_with_bad_counts_is_one_line(tmp_path, capsys):
    _write(tmp_path / 'bag', topics=(T.ERROR,))
    meta = tmp_path / 'bag' / 'metadata.yaml'
    meta.write_text(meta.read_text().replace(f'message_count: {N}', 'message_count: many'))
    code, out, err = _cli(capsys, tmp_path / 'bag')
    assert code == 2 and err.count('\n') == 1 and 'metadata.yaml' in err


# ------------------------------------------------------------------ splits

def _splits(root, parts):
    k = np.arange(N)
    e = _signal(k)
    for i, sel in enumerate(parts):
        _write(root / f'split_{i:04d}', k[sel], topics=(T.ERROR,), e=e[sel])
    return e


def test_garbage_or_empty_split_is_skipped_with_recover(tmp_path, capsys):
    k = np.arange(N)
    e = _splits(tmp_path / 'rec', [k < 4000, (k >= 4000) & (k < 8000), k >= 8000])
    bad = tmp_path / 'rec' / 'split_0001' / 'split_0001.mcap'
    bad.write_bytes(np.random.default_rng(1).bytes(bad.stat().st_size))
    code, out, err = _cli(capsys, tmp_path / 'rec')
    assert code == 2 and err.count('\n') == 1
    assert 'split_0001/split_0001.mcap: not an mcap file' in err
    a = analyze_bag(tmp_path / 'rec', recover=True)
    assert not a.complete and a.samples == N - 4000 and a.missing_samples == 4000
    assert a.e_rms_nm == pytest.approx(_rms_nm(np.delete(e, slice(4000, 8000))), rel=RMS_REL)
    bad.write_bytes(b'')
    a = analyze_bag(tmp_path / 'rec', recover=True)
    assert not a.complete and a.samples == N - 4000


@pytest.mark.parametrize('gone', [0, 1])
def test_deleted_split_is_noted(tmp_path, capsys, gone):
    k = np.arange(N)
    _splits(tmp_path / 'rec', [k < 4000, (k >= 4000) & (k < 8000), k >= 8000])
    shutil.rmtree(tmp_path / 'rec' / f'split_{gone:04d}')
    code, out, err = _cli(capsys, tmp_path / 'rec')
    assert code == 2 and err.count('\n') == 1
    assert f'1 split(s) missing (split_{gone:04d}' in err


def test_empty_split_directory_is_noted(tmp_path):
    k = np.arange(N)
    _splits(tmp_path / 'rec', [k < 6000, k >= 6000])
    (tmp_path / 'rec' / 'split_0002').mkdir()            # killed between mkdir and open
    with pytest.raises(TruncatedBagError, match='split_0002: empty split directory'):
        analyze_bag(tmp_path / 'rec')


# ------------------------------------------------------------------ duplicates

def test_split_copied_in_twice_counts_once(tmp_path):
    k = np.arange(N)
    e = _splits(tmp_path / 'rec', [k < 3000, k >= 3000])
    shutil.copytree(tmp_path / 'rec' / 'split_0000', tmp_path / 'rec' / 'split_0002')
    a = analyze_bag(tmp_path / 'rec')
    assert a.samples == N and a.duplicates == 3000 and a.complete
    assert a.e_rms_nm == pytest.approx(_rms_nm(e), rel=RMS_REL)
    assert not any('another value' in n for n in a.notes)


def test_duplicates_from_another_run_are_noted(tmp_path):
    k = np.arange(N)
    e = _splits(tmp_path / 'rec', [k < 3000, k >= 3000])
    _write(tmp_path / 'rec' / 'split_0002', k[:100], topics=(T.ERROR,), e=np.full(100, 1e-6))
    a = analyze_bag(tmp_path / 'rec')
    assert a.samples == N and a.duplicates == 100
    assert a.e_rms_nm == pytest.approx(_rms_nm(e), rel=RMS_REL)     # first in bag order kept
    assert any('100 of 100 duplicate stamp(s) carry another value' in n for n in a.notes)


# ------------------------------------------------------------------ one bag, several files

FILES = 4                 # storage files of the one-bag recordings below


def _recording(bag, storage='mcap', files=FILES):
    """
    Write ``files`` storage files of one bag as the recorder does (SplitBagWriter).

    Returns the error signal; file i holds samples ``i*N/files .. (i+1)*N/files - 1`` of
    /cglp/error and /cglp/reference.
    """
    from cglp_ros.bag import joint_state_cdr
    from cglp_ros.bag.writer import SplitBagWriter
    from cglp_ros.nodes.recorder import topic_spec
    w = SplitBagWriter(bag, storage=storage)
    for t in (T.ERROR, T.REFERENCE):
        s = topic_spec(t, T.JOINT_STATE)
        w.add_topic(t, s.msgtype, msgdef=s.msgdef, rihs01=s.rihs01)
    k = np.arange(N)
    e = _signal(k)
    for part in np.array_split(k, files):
        for i in part.tolist():
            st = int(_stamps(i))
            w.write(0, st, joint_state_cdr(st, (float(e[i]),)))
            w.write(1, st, joint_state_cdr(st, (1e-3,)))
        w.split()
    w.close()
    return e


def _meta(bag):
    import yaml
    return yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_one_bag_of_several_files_reads_everywhere(tmp_path, storage):
    from rosbags.rosbag2 import Reader
    bag = tmp_path / 'rec'
    e = _recording(bag, storage)
    suffix = 'mcap' if storage == 'mcap' else 'db3'
    names = [f'rec_{i}.{suffix}' for i in range(FILES)]
    assert sorted(p.name for p in bag.iterdir()) == sorted([*names, 'metadata.yaml'])
    info = _meta(bag)
    assert info['version'] == 9 and info['relative_file_paths'] == names
    assert [f['path'] for f in info['files']] == names
    assert [f['message_count'] for f in info['files']] == \
        [2 * len(p) for p in np.array_split(np.arange(N), FILES)]
    assert [f['starting_time']['nanoseconds_since_epoch'] for f in info['files']] == \
        [int(_stamps(p[0])) for p in np.array_split(np.arange(N), FILES)]
    with Reader(bag) as reader:             # rosbags: one bag, all files, all messages
        assert reader.message_count == 2 * N
        assert {c.topic: c.msgcount for c in reader.connections} == {T.ERROR: N, T.REFERENCE: N}
    assert [v for _, v in _rosbags_error_samples(bag)] == e.tolist()
    a = analyze_bag(bag, fs=FS)
    assert a.complete and a.samples == N and a.parts == FILES and a.gaps == 0
    assert a.e_rms_nm == pytest.approx(_rms_nm(e), rel=RMS_REL)


def test_size_limit_splits_the_recording(tmp_path, ros_context):
    """``max_bag_size``: each closed mcap file reaches the limit; nothing is lost."""
    from cglp_ros.bag import joint_state_cdr
    from cglp_ros.nodes.recorder import BagRecorder
    import rclpy
    node = rclpy.create_node('size_recorder', context=ros_context)
    limit = 64 * 1024
    rec = BagRecorder(node, tmp_path / 'rec', [T.ERROR], max_bag_duration=0,
                      max_bag_size=limit)
    callback = rec._make_callback(0)
    e = _signal(np.arange(N))
    for k in range(N):
        callback(joint_state_cdr(int(_stamps(k)), (float(e[k]),)))
    rec.destroy()
    node.destroy_node()
    files = [tmp_path / 'rec' / f for f in _meta(tmp_path / 'rec')['relative_file_paths']]
    assert len(files) > 3
    assert all(f.stat().st_size >= limit for f in files[:-1])
    assert all(f.stat().st_size < 2 * limit for f in files)    # one 1 MiB chunk would be more
    assert [v for _, v in _rosbags_error_samples(tmp_path / 'rec')] == e.tolist()


def test_missing_duplicated_and_foreign_files_are_named(tmp_path, capsys):
    from ruamel.yaml import YAML
    bag = tmp_path / 'rec'
    _recording(bag)
    per_file = [f['message_count'] for f in _meta(bag)['files']]
    # missing: the samples it held are named
    shutil.copytree(bag, tmp_path / 'missing')
    (tmp_path / 'missing' / 'rec_1.mcap').unlink()
    code, out, err = _cli(capsys, tmp_path / 'missing')
    assert code == 2 and err.count('\n') == 1
    assert 'rec_1.mcap listed in' in err and f'is missing ({per_file[1]} messages lost' in err
    a = analyze_bag(tmp_path / 'missing', recover=True)
    assert not a.complete and a.samples == N - per_file[1] // 2 and a.gaps == 1
    # an extra copy of a file: not listed, read too (duplicates counted once)
    shutil.copytree(bag, tmp_path / 'copied')
    shutil.copy(bag / 'rec_2.mcap', tmp_path / 'copied' / 'rec_4.mcap')
    code, out, err = _cli(capsys, tmp_path / 'copied')
    assert code == 2 and 'rec_4.mcap is in' in err and 'not listed in' in err
    a = analyze_bag(tmp_path / 'copied', recover=True)
    assert not a.complete and a.samples == N and a.duplicates == per_file[2] // 2
    # listed twice in metadata.yaml
    shutil.copytree(bag, tmp_path / 'twice')
    yaml = YAML()
    meta = tmp_path / 'twice' / 'metadata.yaml'
    info = yaml.load(meta.read_text())
    info['rosbag2_bagfile_information']['relative_file_paths'].append('rec_0.mcap')
    with meta.open('w') as f:
        yaml.dump(info, f)
    code, out, err = _cli(capsys, tmp_path / 'twice')
    assert code == 2 and 'rec_0.mcap is listed 2 times' in err
    # a file gone from the listing and the directory: the hole in the numbering shows it
    shutil.copytree(bag, tmp_path / 'hole')
    (tmp_path / 'hole' / 'rec_2.mcap').unlink()
    meta = tmp_path / 'hole' / 'metadata.yaml'
    info = yaml.load(meta.read_text())
    info['rosbag2_bagfile_information']['relative_file_paths'].remove('rec_2.mcap')
    with meta.open('w') as f:
        yaml.dump(info, f)
    code, out, err = _cli(capsys, tmp_path / 'hole')
    assert code == 2 and '1 storage file(s) missing (rec_2.mcap' in err
    # a foreign file under a listed name: its count disagrees with its files: entry
    shutil.copytree(bag, tmp_path / 'foreign')
    _write(tmp_path / 'other', np.arange(100), topics=(T.ERROR,))
    shutil.copy(tmp_path / 'other' / 'other.mcap', tmp_path / 'foreign' / 'rec_3.mcap')
    code, out, err = _cli(capsys, tmp_path / 'foreign')
    assert code == 2 and 'rec_3.mcap: 100 of' in err and f'({per_file[3] - 100} lost)' in err


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_reindex_rebuilds_the_metadata(tmp_path, capsys, storage):
    bag = tmp_path / 'rec'
    e = _recording(bag, storage)
    original = (bag / 'metadata.yaml').read_text()
    (bag / 'metadata.yaml').unlink()
    a = analyze_bag(bag, recover=True)                   # no metadata: read the files
    assert a.samples == N and not a.complete and 'metadata.yaml missing' in ' '.join(a.notes)
    assert cli.main(['bag', 'reindex', str(bag)]) == 0
    assert (bag / 'metadata.yaml').read_text() == original   # what the writer wrote
    a = analyze_bag(bag)
    assert a.complete and a.samples == N
    # a cut file is left out of the metadata and reported; --recover still reads its start
    suffix = 'mcap' if storage == 'mcap' else 'db3'
    last = bag / f'rec_{FILES - 1}.{suffix}'
    last.write_bytes(last.read_bytes()[:last.stat().st_size // 2])
    capsys.readouterr()
    assert cli.main(['bag', 'reindex', str(bag), '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    assert [f['path'] for f in out['skipped']] == [last.name]
    assert out['messages'] == 2 * sum(len(p) for p in np.array_split(np.arange(N), FILES)[:-1])
    assert _meta(bag)['relative_file_paths'] == [f'rec_{i}.{suffix}' for i in range(FILES - 1)]
    from rosbags.rosbag2 import Reader
    with Reader(bag) as reader:
        assert reader.message_count == out['messages']
    with pytest.raises(TruncatedBagError, match=f'{last.name} is in .* but not listed in'):
        analyze_bag(bag)
    a = analyze_bag(bag, recover=True)
    assert not a.complete and a.samples >= out['messages'] // 2
    assert a.e_rms_nm == pytest.approx(_rms_nm(e[:a.samples]), rel=RMS_REL)
    # metadata gone as well: rebuilt in memory the same way, the cut file still named and read
    (bag / 'metadata.yaml').unlink()
    b = analyze_bag(bag, recover=True)
    assert b.samples == a.samples and b.e_rms_nm == a.e_rms_nm and not b.complete
    notes = ' '.join(b.notes)
    assert 'metadata.yaml missing; rebuilt from the 3 complete storage file(s)' in notes
    assert f'{last.name} is in' in notes and 'not listed in' in notes


def test_reindex_errors_are_one_line(tmp_path, capsys):
    (tmp_path / 'empty').mkdir()
    for path, what in [(tmp_path / 'nope', 'not a bag directory'),
                       (tmp_path / 'empty', 'no .mcap or .db3 file')]:
        assert cli.main(['bag', 'reindex', str(path)]) == 2
        err = capsys.readouterr().err
        assert err.count('\n') == 1 and what in err
    (tmp_path / 'junk').mkdir()
    (tmp_path / 'junk' / 'junk_0.mcap').write_bytes(b'\x89MCAP0\r\n' + b'\x00' * 5)
    assert cli.main(['bag', 'reindex', str(tmp_path / 'junk')]) == 2
    out, err = capsys.readouterr()
    assert 'junk_0.mcap: skipped' in out and 'no complete storage file' in err
    assert not (tmp_path / 'junk' / 'metadata.yaml').exists()


# ------------------------------------------------------------------ non-finite, sqlite

def test_non_finite_values_are_null_in_json(tmp_path, capsys):
    e = _signal(np.arange(N))
    e[500] = np.inf
    _write(tmp_path / 'bag', topics=(T.ERROR,), e=e)
    code, out, err = _cli(capsys, tmp_path / 'bag', '--json')
    assert code == 0, err
    d = _strict_json(out)['bags'][0]
    assert d['e_rms_nm'] is None and d['e_max_nm'] is None and d['e_mean_nm'] is None
    assert any('e_rms_nm is inf (1 non-finite error sample(s))' in n for n in d['notes'])


def test_sqlite_text_cell_is_a_damaged_row(tmp_path, capsys):
    _write(tmp_path / 'bag', topics=(T.ERROR,), storage='sqlite3')
    db = tmp_path / 'bag' / 'bag.db3'
    con = sqlite3.connect(db)
    con.execute("UPDATE messages SET data = 'garbage' WHERE id = 7")
    con.commit()
    con.close()
    code, out, err = _cli(capsys, tmp_path / 'bag')
    assert code == 2 and err.count('\n') == 1
    assert 'bag.db3' in err and 'not a message' in err and 'id 7' in err
    a = analyze_bag(tmp_path / 'bag', recover=True)
    assert a.samples == N - 1 and not a.complete


def test_damaged_row_of_a_topic_not_analysed_still_marks_the_bag(tmp_path, capsys):
    # the adversarial pass: a TEXT timestamp in an encoder row analysed as complete
    _write(tmp_path / 'bag', storage='sqlite3')
    db = tmp_path / 'bag' / 'bag.db3'
    con = sqlite3.connect(db)
    (row,) = con.execute('SELECT m.id FROM messages m JOIN topics t ON t.id = m.topic_id '
                         'WHERE t.name = ? LIMIT 1', ('/' + T.ENCODER,)).fetchone()
    con.execute("UPDATE messages SET timestamp = 'abc' WHERE id = ?", (row,))
    con.commit()
    con.close()
    code, out, err = _cli(capsys, tmp_path / 'bag')
    assert code == 2 and err.count('\n') == 1, err
    assert 'timestamp not an integer' in err and f'id {row}' in err
    a = analyze_bag(tmp_path / 'bag', recover=True)
    assert a.samples == N and not a.complete    # every error sample is there; the bag is not


# ------------------------------------------------------------------ recorder

def test_recorder_writes_chunk_crcs(tmp_path):
    """The recorder writes through the same CRC-filling writer (in-process, no DDS traffic)."""
    pytest.importorskip('rclpy')
    import os

    from cglp_ros.bag import joint_state_cdr
    from cglp_ros.nodes.recorder import BagRecorder
    import rclpy
    from rclpy.context import Context
    context = Context()
    rclpy.init(context=context, domain_id=int(os.environ.get('ROS_DOMAIN_ID', '0') or 0))
    try:
        node = rclpy.create_node('crc_recorder', context=context)
        rec = BagRecorder(node, tmp_path / 'rec', [T.ERROR], max_bag_duration=0)
        callback = rec._make_callback(0)
        for k in range(N):
            callback(joint_state_cdr(int(_stamps(k)), (float(k),)))
        rec.destroy()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    data = (tmp_path / 'rec' / 'rec_0.mcap').read_bytes()
    crcs = [struct.unpack_from('<I', data, pos + 9 + 24)[0] for pos, _ in _chunks(data)]
    assert crcs and all(crcs)
    a = analyze_bag(tmp_path / 'rec', fs=FS)
    assert a.complete and a.samples == N


# ------------------------------------------------------------------ one line, not a traceback

def test_bad_inputs_are_one_line(tmp_path, capsys):
    import os
    _write(tmp_path / 'bag', topics=(T.ERROR, T.COMMAND))
    os.mkfifo(tmp_path / 'fifo')
    meta = tmp_path / 'nometa' / 'metadata.yaml'
    shutil.copytree(tmp_path / 'bag', tmp_path / 'nometa')
    meta.write_text(meta.read_text().replace('topic_metadata:', 'topic_metadata_gone:'))
    for argv, what in [
            (['/dev/null'], 'not a regular file or directory'),
            ([tmp_path / 'fifo'], 'not a regular file or directory'),
            ([tmp_path / 'nometa'], 'topics_with_message_count entry 0'),
            ([tmp_path / 'bag', '--diagnostics-topic', T.ERROR], 'is also a signal topic'),
            ([tmp_path / 'bag', '--diagnostics-topic', T.COMMAND],
             f'{T.COMMAND} is a {T.JOINT_STATE}, not a'),
            ([tmp_path / 'bag', '--field', 'position[99999999999999999999]'], 'not of the form'),
            ([tmp_path / 'bag', '--plot', tmp_path / 'no' / 'such' / 'dir' / 'e.png'],
             'does not exist')]:
        code, out, err = _cli(capsys, *argv)
        assert code == 2 and err.count('\n') == 1 and what in err, (argv, err)
