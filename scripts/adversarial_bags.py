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
Damage a recorded bag in many ways and check that ``cglp analyze`` never misreports.

Usage (from the repository, with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and
PYTHONPATH=$PWD set)::

    python scripts/adversarial_bags.py [--out DIR] [--samples N] [--seed S] [--only TEXT]

A recording is made with the recorder's own code path (``BagRecorder`` fed
through its subscription callbacks, mcap and sqlite3, several storage files
per bag) plus an older split-layout recording (``split_NNNN/`` bags).  Each
variant (truncations, zero-byte / random / deleted / duplicated / foreign
files, byte flips in chunk data, chunk headers, message indexes, record
headers and the summary, broken metadata, old layouts with deleted or
duplicated splits) is analysed with ``cglp analyze --json``, without and with
``--recover``.  The truth is the intact recording read by rosbags.

A run is MISREPORTED when it ends in a traceback (exit status other than 0
or 2), or says ``complete: true`` while the samples or e_RMS differ from the
truth.  Exit status: 1 if any run was misreported.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
from pathlib import Path
import shutil
import struct
import sys
import tempfile
import traceback

import numpy as np

FS = 10_000


# --------------------------------------------------------------------------- recordings

def _record(bag: Path, n: int, storage: str, max_bytes: int, offset: float = 0.0) -> None:
    """Record ``n`` samples of four topics with BagRecorder (its callbacks, no DDS)."""
    from cglp_ros.bag import joint_state_cdr
    from cglp_ros.nodes.recorder import BagRecorder
    from cglp_ros.wire import topics as T
    import rclpy
    from rclpy.context import Context
    context = Context()
    # The recorder's subscriptions are live: keep them off the domains other runs use
    # (the message count below says whether anything else got in).
    domain = int(os.environ.get('ROS_DOMAIN_ID') or 150 + os.getpid() % 80)
    rclpy.init(context=context, domain_id=domain)
    try:
        node = rclpy.create_node('adversarial_recorder', context=context)
        topics = [T.ERROR, T.REFERENCE, T.ENCODER, T.COMMAND]
        rec = BagRecorder(node, bag, topics, storage=storage, max_bag_duration=0,
                          max_bag_size=max_bytes, stamp_source='header')
        callbacks = [rec._make_callback(i) for i in range(len(topics))]
        k = np.arange(n)
        e = 2e-9 * np.sin(2 * np.pi * 13 * k / FS) + 1e-9 * np.cos(k / 3.0) + offset
        r = 1e-3 * np.sin(k / 1000.0)
        for i in range(n):
            st = i * 1_000_000_000 // FS
            callbacks[0](joint_state_cdr(st, (float(e[i]),)))
            callbacks[1](joint_state_cdr(st, (float(r[i]),)))
            callbacks[2](joint_state_cdr(st, (float(r[i] - e[i]),)))
            callbacks[3](joint_state_cdr(st, (), (), (0.1 * float(r[i]),)))
        rec.destroy()
        node.destroy_node()
        if rec.message_count != len(topics) * n:
            raise SystemExit(f'{bag}: {rec.message_count} messages recorded, not '
                             f'{len(topics) * n}: another process publishes on ROS domain '
                             f'{domain}; set ROS_DOMAIN_ID to a free one')
    finally:
        rclpy.shutdown(context=context)


def _record_splits(root: Path, n: int, splits: int = 3) -> None:
    """Write an older recorder layout: ``root/split_NNNN/`` bags of consecutive samples."""
    from cglp_ros.bag import write_signal_bag
    from cglp_ros.wire import topics as T
    k = np.arange(n)
    e = 2e-9 * np.sin(2 * np.pi * 13 * k / FS) + 1e-9 * np.cos(k / 3.0)
    for i, part in enumerate(np.array_split(k, splits)):
        stamps = part * 1_000_000_000 // FS
        write_signal_bag(root / f'split_{i:04d}', {T.ERROR: (stamps, e[part])})


def _truth(bag: Path) -> tuple[int, float]:
    """Return the /cglp/error samples and their e_RMS [nm], read by rosbags."""
    from cglp_ros.wire import topics as T
    from rosbags.highlevel import AnyReader
    units = sorted(p for p in bag.iterdir() if p.is_dir()) if not (
        bag / 'metadata.yaml').exists() else [bag]
    with AnyReader(units) as reader:
        conns = [c for c in reader.connections if c.topic.lstrip('/') == T.ERROR.lstrip('/')]
        values = np.array([reader.deserialize(raw, c.msgtype).position[0]
                           for c, _, raw in reader.messages(connections=conns)])
    return len(values), float(np.sqrt(np.mean(values ** 2))) * 1e9


# --------------------------------------------------------------------------- mcap structure

def _records(data: bytes):
    """Yield (opcode, position, length) of the top-level mcap records."""
    pos = 8
    while pos + 9 <= len(data):
        op = data[pos]
        (ln,) = struct.unpack_from('<Q', data, pos + 1)
        yield op, pos, ln
        pos += 9 + ln
        if op == 0x02:
            break


def _first(data, op, nth=0):
    found = [(p, ln) for o, p, ln in _records(data) if o == op]
    return found[min(nth, len(found) - 1)]


def _flip(path: Path, at: int, xor: int = 0x40) -> None:
    data = bytearray(path.read_bytes())
    data[at] ^= xor
    path.write_bytes(bytes(data))


def _poke(path: Path, at: int, fmt: str, value) -> None:
    data = bytearray(path.read_bytes())
    struct.pack_into(fmt, data, at, value)
    path.write_bytes(bytes(data))


def _plus(where: tuple[Path, int], offset: int) -> tuple[Path, int]:
    return where[0], where[1] + offset


def _truncate(path: Path, fraction: float) -> None:
    data = path.read_bytes()
    path.write_bytes(data[:max(1, int(len(data) * fraction))])


def _edit_metadata(bag: Path, edit) -> None:
    from ruamel.yaml import YAML
    yaml = YAML()
    meta = bag / 'metadata.yaml'
    info = yaml.load(meta.read_text())
    edit(info['rosbag2_bagfile_information'])
    with meta.open('w') as f:
        yaml.dump(info, f)


# --------------------------------------------------------------------------- variants

def _variants(rng):
    """Return (name, base, damage(bag_dir)) for every variant; base: mcap, sqlite3 or splits."""
    def files(bag, suffix='.mcap'):
        return sorted((p for p in bag.iterdir() if p.suffix == suffix),
                      key=lambda p: int(p.stem.rsplit('_', 1)[1]))

    def mid(bag, suffix='.mcap'):
        f = files(bag, suffix)
        return f[len(f) // 2]

    def last(bag, suffix='.mcap'):
        return files(bag, suffix)[-1]

    def chunk_flip(bag, where):
        p = mid(bag)
        pos, ln = _first(p.read_bytes(), 0x06, 1)
        _flip(p, pos + where(ln))

    def random_flips(bag, count):
        p = mid(bag)
        size = p.stat().st_size
        for at in rng.integers(8, size - 8, count).tolist():
            _flip(p, int(at), int(rng.integers(1, 256)))

    def foreign_listed(bag):
        other = bag.parent / (bag.name + '_other')
        _record(other, 3000, 'mcap', 0, offset=1e-7)
        shutil.copy(files(other)[0], mid(bag))
        shutil.rmtree(other)

    def foreign_unlisted(bag):
        other = bag.parent / (bag.name + '_other')
        _record(other, 3000, 'mcap', 0, offset=1e-7)
        n = len(files(bag))
        shutil.copy(files(other)[0], bag / f'{bag.name}_{n}.mcap')
        shutil.rmtree(other)

    def index_flip(bag, offset):
        p = mid(bag)
        pos, _ = _first(p.read_bytes(), 0x07, 3)
        _flip(p, pos + offset)

    def splits(root):
        return sorted(p for p in root.iterdir() if p.is_dir())

    def first_message(bag):
        """Make the first message of the middle file's second chunk unreadable (its CDR)."""
        p = mid(bag)
        data = p.read_bytes()
        pos, _ = _first(data, 0x06, 1)
        (clen,) = struct.unpack_from('<I', data, pos + 9 + 28)
        body = pos + 9 + 40 + clen                # the chunk's records start here
        return p, body

    def killed(bag, reindexed=False):
        """Leave the bag as a SIGKILL does: the open file unlisted and cut."""
        _edit_metadata(bag, lambda i: (i['relative_file_paths'].pop(), i['files'].pop()))
        _truncate(last(bag), 0.5)
        if reindexed:
            from cglp_ros.bag.reindex import reindex
            reindex(bag)

    def empty_split(root):
        """Leave the middle split an empty directory (writer killed after its mkdir)."""
        middle = splits(root)[1]
        shutil.rmtree(middle)
        middle.mkdir()

    v = [
        ('intact', 'mcap', lambda b: None),
        ('intact sqlite3', 'sqlite3', lambda b: None),
        ('intact old split layout', 'splits', lambda b: None),
        ('last file cut at 50%', 'mcap', lambda b: _truncate(last(b), 0.5)),
        ('last file cut at 10%', 'mcap', lambda b: _truncate(last(b), 0.1)),
        ('last file cut to its magic', 'mcap', lambda b: _truncate(last(b), 8 / 1e9)),
        ('middle file cut at 50%', 'mcap', lambda b: _truncate(mid(b), 0.5)),
        ('middle file cut 1 byte short', 'mcap',
         lambda b: mid(b).write_bytes(mid(b).read_bytes()[:-1])),
        ('middle file zero bytes', 'mcap', lambda b: mid(b).write_bytes(b'')),
        ('middle file random bytes', 'mcap',
         lambda b: mid(b).write_bytes(rng.bytes(mid(b).stat().st_size))),
        ('middle file deleted', 'mcap', lambda b: mid(b).unlink()),
        ('last file deleted', 'mcap', lambda b: last(b).unlink()),
        ('first file copied in as an extra file', 'mcap',
         lambda b: shutil.copy(files(b)[0], b / f'{b.name}_{len(files(b))}.mcap')),
        ('foreign file under a listed name', 'mcap', foreign_listed),
        ('foreign file added unlisted', 'mcap', foreign_unlisted),
        ('stray non-bag .mcap added', 'mcap',
         lambda b: (b / 'notes.mcap').write_bytes(b'hello')),
        ('byte flip mid-chunk', 'mcap', lambda b: chunk_flip(b, lambda ln: 9 + ln // 2)),
        ('byte flip in chunk uncompressed_size', 'mcap',
         lambda b: chunk_flip(b, lambda ln: 9 + 16)),
        ('byte flip in chunk CRC', 'mcap', lambda b: chunk_flip(b, lambda ln: 9 + 24)),
        ('byte flip in chunk compression length', 'mcap',
         lambda b: chunk_flip(b, lambda ln: 9 + 28 + 2)),
        ('byte flip in chunk record length', 'mcap', lambda b: chunk_flip(b, lambda ln: 3)),
        ('chunk opcode garbage', 'mcap', lambda b: chunk_flip(b, lambda ln: 0)),
        ('chunk length garbage', 'mcap',
         lambda b: _poke(mid(b), _first(mid(b).read_bytes(), 0x06, 1)[0] + 1, '<Q',
                         0x4141414141414141)),
        ('first message length garbage (inside CRC)', 'mcap',
         lambda b: _flip(*_plus(first_message(b), 3))),
        ('message index channel id flipped', 'mcap', lambda b: index_flip(b, 9)),
        ('message index offset flipped', 'mcap', lambda b: index_flip(b, 9 + 6 + 8 + 2)),
        ('message index opcode garbage', 'mcap', lambda b: index_flip(b, 0)),
        ('message index length garbage', 'mcap', lambda b: index_flip(b, 5)),
        ('summary byte flip (statistics)', 'mcap',
         lambda b: _flip(mid(b), _first(mid(b).read_bytes(), 0x0F)[0] + 9 + 4 + 20)),
        ('footer magic damaged', 'mcap', lambda b: _flip(mid(b), mid(b).stat().st_size - 3)),
        ('data end record damaged', 'mcap',
         lambda b: _flip(mid(b), _first(mid(b).read_bytes(), 0x0F)[0])),
        ('20 random byte flips in a file', 'mcap', lambda b: random_flips(b, 20)),
        ('200 random byte flips in a file', 'mcap', lambda b: random_flips(b, 200)),
        ('killed recorder: open file unlisted and cut', 'mcap', killed),
        ('killed recorder, then cglp bag reindex', 'mcap', lambda b: killed(b, True)),
        ('metadata missing', 'mcap', lambda b: (b / 'metadata.yaml').unlink()),
        ('metadata without topic_metadata', 'mcap',
         lambda b: (b / 'metadata.yaml').write_text(
             (b / 'metadata.yaml').read_text().replace('topic_metadata:', 'topic_gone:'))),
        ('metadata message_count not an integer', 'mcap',
         lambda b: _edit_metadata(b, lambda i: i['topics_with_message_count'][0].__setitem__(
             'message_count', 'many'))),
        ('metadata message_count a float', 'mcap',
         lambda b: _edit_metadata(b, lambda i: i['topics_with_message_count'][0].__setitem__(
             'message_count', 1.5))),
        ('metadata files: count a string', 'mcap',
         lambda b: _edit_metadata(b, lambda i: i['files'][0].__setitem__(
             'message_count', 'x'))),
        ('metadata lists a file twice', 'mcap',
         lambda b: _edit_metadata(b, lambda i: i['relative_file_paths'].append(
             i['relative_file_paths'][0]))),
        ('metadata lists a nonexistent file', 'mcap',
         lambda b: _edit_metadata(b, lambda i: i['relative_file_paths'].append('ghost_9.mcap'))),
        ('metadata drops a listed file (file kept)', 'mcap',
         lambda b: _edit_metadata(b, lambda i: i['relative_file_paths'].pop(1))),
        ('metadata drops a file and the file is gone', 'mcap',
         lambda b: (files(b)[1].unlink(),
                    _edit_metadata(b, lambda i: i['relative_file_paths'].pop(1)))),
        ('metadata is garbage', 'mcap',
         lambda b: (b / 'metadata.yaml').write_bytes(rng.bytes(300))),
        ('metadata empty', 'mcap', lambda b: (b / 'metadata.yaml').write_text('')),
        ('sqlite3 last file cut at 50%', 'sqlite3', lambda b: _truncate(last(b, '.db3'), 0.5)),
        ('sqlite3 middle file deleted', 'sqlite3', lambda b: mid(b, '.db3').unlink()),
        ('sqlite3 byte flips in a file', 'sqlite3',
         lambda b: [_flip(mid(b, '.db3'), int(a)) for a in
                    rng.integers(100, mid(b, '.db3').stat().st_size, 50).tolist()]),
        ('sqlite3 zero-byte file', 'sqlite3', lambda b: mid(b, '.db3').write_bytes(b'')),
        ('old layout: middle split deleted', 'splits', lambda b: shutil.rmtree(splits(b)[1])),
        ('old layout: last split deleted', 'splits', lambda b: shutil.rmtree(splits(b)[-1])),
        ('old layout: split copied in twice', 'splits',
         lambda b: shutil.copytree(splits(b)[1], b / 'split_0003')),
        ('old layout: split metadata deleted', 'splits',
         lambda b: (splits(b)[1] / 'metadata.yaml').unlink()),
        ('old layout: split file cut', 'splits',
         lambda b: _truncate(next(splits(b)[1].glob('*.mcap')), 0.5)),
        ('old layout: empty split directory', 'splits', empty_split),
    ]
    return v


# --------------------------------------------------------------------------- runs

def _analyze(bag: Path, recover: bool) -> tuple[int, dict | None, str]:
    """Run ``cglp analyze --json`` in-process; (exit status, first bag, stderr or traceback)."""
    from cglp_ros import cli
    out, err = io.StringIO(), io.StringIO()
    argv = ['analyze', str(bag), '--json', '--fs-hz', str(FS)] + (['--recover'] * recover)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = cli.main(argv)
    except SystemExit as exc:
        code = int(exc.code or 0)
    except Exception:  # noqa: BLE001 - a traceback is exactly what is being looked for
        return 1, None, traceback.format_exc()
    result = None
    if code == 0:
        try:
            result = json.loads(out.getvalue())['bags'][0]
        except (ValueError, KeyError, IndexError):
            return 1, None, 'stdout is not the --json document: ' + out.getvalue()[:200]
    return code, result, err.getvalue()


def _verdict(code, result, err, truth) -> str:
    n, rms = truth
    if code not in (0, 2):
        return 'MISREPORTED (traceback)'
    if code == 2:
        return 'error' if err.count('\n') == 1 else 'MISREPORTED (not one line)'
    same = result['samples'] == n and result['e_rms_nm'] is not None and \
        abs(result['e_rms_nm'] - rms) <= 1e-9 * abs(rms)
    if result['complete']:
        return 'complete' if same else 'MISREPORTED (complete, but data lost/changed)'
    return 'recovered' if not same else 'flagged (nothing lost)'


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', type=Path, help='keep the variants here (default: a temp dir)')
    parser.add_argument('--samples', type=int, default=20_000,
                        help='samples per topic in the recording (default 20000)')
    parser.add_argument('--seed', type=int, default=1, help='seed of the random damage')
    parser.add_argument('--only', help='run only the variants whose name contains this')
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    work = args.out or Path(tempfile.mkdtemp(prefix='cglp-adversarial-'))
    work.mkdir(parents=True, exist_ok=True)
    base = {'mcap': work / 'base_mcap' / 'rec', 'sqlite3': work / 'base_sqlite3' / 'rec',
            'splits': work / 'base_splits' / 'rec'}
    for kind, bag in base.items():
        if bag.exists():
            shutil.rmtree(bag.parent)
        if kind == 'splits':
            _record_splits(bag, args.samples)
        else:   # about 2.4 MB per file: several files, each of several 1 MiB chunks
            _record(bag, args.samples, kind, 2_400_000 if kind == 'mcap' else 1_000_000)
    truths = {kind: _truth(bag) for kind, bag in base.items()}
    rows = []
    for i, (name, kind, damage) in enumerate(_variants(rng)):
        if args.only and args.only not in name:
            continue
        bag = work / f'v{i:02d}' / 'rec'
        if bag.parent.exists():
            shutil.rmtree(bag.parent)
        shutil.copytree(base[kind], bag)
        damage(bag)
        for recover in (False, True):
            code, result, err = _analyze(bag, recover)
            verdict = _verdict(code, result, err, truths[kind])
            rows.append((name, recover, code, result, truths[kind][0], verdict, err))
    width = max(len(r[0]) for r in rows)
    print(f'{"variant":<{width}}  recover  exit  complete  samples/truth  verdict')
    for name, recover, code, result, n, verdict, err in rows:
        complete = '-' if result is None else str(result['complete']).lower()
        samples = '-' if result is None else str(result['samples'])
        print(f'{name:<{width}}  {"yes" if recover else "no":<7}  {code:<4}  {complete:<8}  '
              f'{samples + "/" + str(n):<13}  {verdict}')
        if verdict.startswith('MISREPORTED'):
            print('    ' + err.strip().replace('\n', '\n    ')[:2000])
    variants = len({r[0] for r in rows})
    bad = [r for r in rows if r[5].startswith('MISREPORTED')]
    print(f'\n{variants} variants, {len(rows)} runs, {len(rows) - len(bad)} handled cleanly, '
          f'{len(bad)} misreported  (work dir: {work})')
    if args.out is None:
        shutil.rmtree(work, ignore_errors=True)
    return 1 if bad else 0


if __name__ == '__main__':
    sys.exit(main())
