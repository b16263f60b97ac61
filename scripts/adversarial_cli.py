#!/usr/bin/env python3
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
Adversarial pass over the ``cglp`` command line (issue 13): bad inputs, each one classified.

Run from the repository root with the venv python (it sets ``PYTHONPATH`` to
the repository, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a free
``ROS_DOMAIN_ID`` per worker for every subprocess)::

    python scripts/adversarial_cli.py --out adversarial_cli.json
    python scripts/adversarial_cli.py --only 'design|df' --jobs 2 --timeout 60

Every input runs as ``python -m cglp_ros.cli ...`` in its own subprocess with
a timeout, and is classified:

CLEAN      exit 2 with exactly one stderr line naming the flag or file; exit
           0 where the input is valid (a ``--json`` output must be strict
           JSON); exit 130 with a usable results.json for the Ctrl-C case
TRACEBACK  a Python traceback or any other exit status (a crash)
HANG       no exit within the timeout (the process group is killed)
UNCLEAR    exit 2, but the message is not one line naming the flag or file
WRONG      exit 0 on an invalid input, a valid input refused, or a
           ``--json`` output that is not strict JSON (NaN, Infinity)

The inputs: the ones issue 13 lists, then for every numeric flag of every
command NaN, inf, -inf, 0, a negative number, 1e308, 1e-308, a huge integer
and a word, then unknown elements, flags that do not apply, conflicting
flags, bad ``--design-file`` and ``--plant-frf`` files, damaged bags, and
``cglp experiment`` stopped by SIGINT.  Each command runs on a cheap base
(tiny ``--duration``, few points) so a valid input finishes in seconds.
"""
from __future__ import annotations

import argparse
from collections import Counter
import concurrent.futures as cf
from dataclasses import asdict, dataclass, field
import errno
import fcntl
import json
import math
import os
from pathlib import Path
import queue
import re
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import time

REPO = Path(__file__).resolve().parents[1]
CLASSES = ('CLEAN', 'TRACEBACK', 'HANG', 'UNCLEAR', 'WRONG')


@dataclass
class Case:
    """One input: the argv after ``cglp``, what is expected, and the words the error must name."""

    id: str
    argv: list
    # 'error' | 'ok' | 'either' | 'sigint' | 'damaged' (exit 2, or 0 with complete false)
    expect: str = 'error'
    names: tuple = ()               # any of these in the one stderr line makes it CLEAN
    group: str = ''
    result: dict = field(default_factory=dict)


# --------------------------------------------------------------------------- fixtures
def _write_frf_csv(path: Path, freqs_hz, rows=None, header='freq_hz,re,im,coherence') -> None:
    from cglp_core.analysis.loop import plant_response
    from cglp_core.model.plant import stage_model
    import numpy as np
    h = plant_response(stage_model(), 2 * np.pi * np.asarray(freqs_hz, float))
    lines = [header]
    if rows is None:
        rows = [(repr(float(f)), repr(float(z.real)), repr(float(z.imag)), '0.99')
                for f, z in zip(freqs_hz, h)]
    lines += [','.join(r) for r in rows]
    path.write_text('\n'.join(lines) + '\n')


def _frf_fixtures(w: Path) -> None:
    import numpy as np
    freqs = list(np.geomspace(1.0, 4000.0, 200))
    _write_frf_csv(w / 'frf_good.csv', freqs)
    good = (w / 'frf_good.csv').read_text().splitlines()
    (w / 'frf_missing_col.csv').write_text('\n'.join(
        ['freq_hz,re,im'] + [','.join(r.split(',')[:3]) for r in good[1:]]) + '\n')
    swapped = good[:1] + good[1:][::-1]
    (w / 'frf_nonmonotonic.csv').write_text('\n'.join(swapped) + '\n')
    dup = good[:51] + [good[50]] + good[51:]
    (w / 'frf_duplicate.csv').write_text('\n'.join(dup) + '\n')
    nan = list(good)
    nan[10] = nan[10].replace(nan[10].split(',')[1], 'nan', 1)
    (w / 'frf_nan.csv').write_text('\n'.join(nan) + '\n')
    inf = list(good)
    inf[12] = ','.join([inf[12].split(',')[0], 'inf'] + inf[12].split(',')[2:])
    (w / 'frf_inf.csv').write_text('\n'.join(inf) + '\n')
    coh = list(good)
    coh[20] = ','.join(coh[20].split(',')[:3] + ['2.5'])
    (w / 'frf_coherence.csv').write_text('\n'.join(coh) + '\n')
    _write_frf_csv(w / 'frf_few_below_wc.csv', list(np.geomspace(50.0, 4000.0, 60)))
    (w / 'frf_empty.csv').write_text('')
    (w / 'frf_header_only.csv').write_text(good[0] + '\n')
    (w / 'frf_binary.csv').write_bytes(bytes(range(256)) * 8)
    text = list(good)
    text[5] = ','.join([text[5].split(',')[0], 'abc'] + text[5].split(',')[2:])
    (w / 'frf_text_cell.csv').write_text('\n'.join(text) + '\n')
    (w / 'frf_negative_freq.csv').write_text('\n'.join(
        [good[0], '-1,1,0,1'] + good[1:]) + '\n')
    (w / 'frf_short_row.csv').write_text('\n'.join(good[:30] + ['5,1'] + good[30:]) + '\n')


def _design_fixtures(w: Path) -> None:
    from cglp_core.design import design_same_bandwidth
    from cglp_core.design_file import design_to_json
    good = design_to_json(design_same_bandwidth('cglp-gsore', 0.4))
    (w / 'design_good.json').write_text(json.dumps(good))

    def variant(name, change):
        obj = json.loads(json.dumps(good))
        change(obj)
        (w / f'design_{name}.json').write_text(json.dumps(obj))
    (w / 'design_not_json.json').write_text('{"schema": "cglp-design", ')
    (w / 'design_list.json').write_text('[1, 2, 3]')
    (w / 'design_empty.json').write_text('')
    (w / 'design_binary.json').write_bytes(bytes(range(256)))
    variant('wrong_schema', lambda o: o.update(schema='something-else'))
    variant('future_version', lambda o: o.update(schema_version=99))
    variant('no_design', lambda o: o.pop('design'))
    variant('missing_kp', lambda o: o['design'].pop('kp'))
    variant('string_gamma', lambda o: o['design'].update(gamma='half'))
    variant('negative_kp', lambda o: o['design'].update(kp=-5.0))
    variant('gamma_out_of_range', lambda o: o['design'].update(gamma=7.0))
    variant('unknown_element', lambda o: o.update(element='bogus'))
    variant('bad_scale_rule', lambda o: o['design'].update(scale_rule='nope'))
    variant('design_is_list', lambda o: o.update(design=[1, 2]))
    variant('huge_wc', lambda o: o['design'].update(wc=1e300))
    # non-finite numbers: Python's json writes NaN / Infinity, which is not JSON
    nan = json.loads(json.dumps(good))
    nan['design']['kp'] = float('nan')
    (w / 'design_nan.json').write_text(json.dumps(nan))
    inf = json.loads(json.dumps(good))
    inf['design']['wc'] = float('inf')
    (w / 'design_inf.json').write_text(json.dumps(inf))
    (w / 'design_1e999.json').write_text(json.dumps(good).replace(
        f'"gamma": {good["design"]["gamma"]!r}', '"gamma": 1e999'))


def _bag_fixtures(w: Path) -> None:
    from cglp_ros.bag import write_signal_bag
    from cglp_ros.wire import topics as T
    import numpy as np
    k = np.arange(3000)
    stamps = (k * 1_000_000_000) // 10_000
    e = 2e-9 * np.sin(2 * np.pi * 13 * k / 10_000)
    r = 1e-3 * np.sin(k / 1000.0)
    signals = {T.ERROR: (stamps, e), T.REFERENCE: (stamps, r), T.ENCODER: (stamps, r - e),
               T.COMMAND: (stamps, 0.1 * r)}
    write_signal_bag(w / 'bag_mcap', signals, command_topic=T.COMMAND, storage='mcap')
    write_signal_bag(w / 'bag_sqlite', signals, command_topic=T.COMMAND, storage='sqlite3')
    meta = (w / 'bag_mcap' / 'metadata.yaml').read_text()
    for name, text in (
            ('bag_no_topic_metadata', re.sub(r'\n    topic_metadata:\n(      .*\n)+', '\n',
                                             meta)),
            ('bag_text_count', re.sub(r'message_count: \d+', 'message_count: many', meta,
                                      count=1)),
            ('bag_topic_text_count', meta.replace('  - message_count: 3000',
                                                  '  - message_count: lots', 1)),
            ('bag_metadata_garbage', ': : : [\n\x00'),
            ('bag_metadata_list', '- 1\n- 2\n'),
            ('bag_no_files', re.sub(r'relative_file_paths:\n(  - .*\n)+',
                                    'relative_file_paths: []\n', meta))):
        shutil.copytree(w / 'bag_mcap', w / name)
        (w / name / 'metadata.yaml').write_text(text)
    db3 = next((w / 'bag_sqlite').glob('*.db3'))
    for name, sql in (('bag_sqlite_text_data', "UPDATE messages SET data = 'garbage' "
                                               'WHERE id = 5'),
                      ('bag_sqlite_text_stamp', "UPDATE messages SET timestamp = 'abc' "
                                                'WHERE id = 7'),
                      ('bag_sqlite_short_blob', "UPDATE messages SET data = x'0001' WHERE id = 9"),
                      ('bag_sqlite_bad_topic_id', 'UPDATE messages SET topic_id = 999 '
                                                  'WHERE id = 11')):
        shutil.copytree(w / 'bag_sqlite', w / name)
        con = sqlite3.connect(w / name / db3.name)
        con.execute(sql)
        con.commit()
        con.close()
    (w / 'bag_empty_dir').mkdir()
    (w / 'zero.mcap').write_bytes(b'')
    (w / 'random.mcap').write_bytes(os.urandom(4096))
    (w / 'random.db3').write_bytes(os.urandom(4096))
    mcap = next((w / 'bag_mcap').rglob('*.mcap')).read_bytes()
    (w / 'truncated.mcap').write_bytes(mcap[:len(mcap) // 2])


def make_fixtures(w: Path) -> None:
    """Write every file the inputs refer to into the work directory ``w``."""
    sys.path.insert(0, str(REPO))
    (w / 'afile').write_text('a regular file, not a directory\n')
    (w / 'ro').mkdir()
    os.mkfifo(w / 'fifo')
    os.mkfifo(w / 'fifo.mcap')
    _make_read_only(w / 'ro')
    _frf_fixtures(w)
    _design_fixtures(w)
    _bag_fixtures(w)


def _make_read_only(path: Path) -> None:
    os.chmod(path, 0o555)
    if os.geteuid() == 0:               # root ignores the mode bits; the immutable flag holds
        subprocess.run(['chattr', '+i', str(path)], check=False, capture_output=True)


def _undo_read_only(path: Path) -> None:
    if path.exists():
        if os.geteuid() == 0:
            subprocess.run(['chattr', '-i', str(path)], check=False, capture_output=True)
        os.chmod(path, 0o755)


# --------------------------------------------------------------------------- inputs
#: A cheap valid invocation of each command; the systematic inputs add one flag to it.
BASE = {
    'df': ['df', 'cglp-gsore', '--freq-hz', '10', '--json'],
    'design': ['design', 'cglp-gsore', '--gamma', '0.4', '--json'],
    'stability': ['stability', 'cglp-gsore', '--gamma', '0.4', '--json'],
    'simulate': ['simulate', 'cglp-gsore', '--gamma', '0.4', '--test', 'tracking',
                 '--duration', '0.3', '--json'],
    'frf': ['frf', 'cglp-gsore', '--points', '2', '--f-min-hz', '50', '--f-max-hz', '100'],
    'trajectory': ['trajectory', '--triangle', '--json'],
    'experiment': ['experiment', '--duration', '0.3', '--gammas', '0.5', '--elements', 'ri',
                   '--tests', 'tracking', '--out', '{out}'],
    'analyze': ['analyze', '{w}/bag_mcap', '--json'],
    'identify': ['identify', '--f-min-hz', '10', '--duration', '1', '--points', '20',
                 '--json'],
    'predict': ['predict', 'cglp-gsore', '--gamma', '0.4', '--freq-hz', '10', '--json'],
    'tune': ['tune', 'cglp-gsore', '--trials', '1', '--no-ros', '--duration', '0.3',
             '--noise-seeds', '1', '--heldout-seeds', '1', '--out', '{out}', '--json'],
    'study-reset': ['study-reset', '--duration', '0.3', '--seeds', '1', '--json'],
}

# (flag, kind, range): range (lo, hi, lo_open, hi_open) documented for the flag, or None
# (then only NaN, infinities and words are surely invalid).  'pair' flags take two numbers:
# the value under test, then the partner.
_DESIGN = [('--gamma', 'float', (-1, 1, True, False)), ('--beta', 'float', (1e-3, 10, 0, 0)),
           ('--wc-hz', 'float', (0, 5000, True, False)),
           ('--ref-scale', 'float', (1, 100, True, False)),
           ('--pm-deg', 'float', (0, 89, True, False)),
           ('--wr-ratio', 'float', (1e-3, 10, 0, True)),        # below the default wf 10
           ('--wf-ratio', 'float', (1, 1000, True, False))]    # above the default wr 1
_RESET = [('--reset-band', 'float', (0, 1e-3, 0, 0)),
          ('--reset-min-interval', 'float', (0, 1, 0, 0)),
          ('--reset-filter-hz', 'float', (0, 5000, 0, True))]
_FREQ = (1e-6, 1e9, 0, 0)
FLAGS = {
    'df': [('--gamma', 'float', (-1, 1, True, False)), ('--beta', 'float', (1e-3, 10, 0, 0)),
           ('--wr-hz', 'float', (1e-6, 1e8, 0, True)), ('--wf-hz', 'float', (100, 1e9, 1, 0)),
           ('--freq-hz', 'float', _FREQ), ('--harmonics', 'int', None)],
    'design': _DESIGN + [('--min-coherence', 'float', None)],
    # the other design commands share design's parser: two of its flags are enough there
    'stability': _DESIGN[:1] + _DESIGN[2:3] + [('--min-coherence', 'float', None)],
    'simulate': _DESIGN[:1] + _DESIGN[2:3] + _RESET + [
        ('--duration', 'float', None), ('--seed', 'int', (0, math.inf, 0, 0)),
        ('--noise-um', 'float', None), ('--saturation', 'float', (0, 1e6, True, False))],
    'frf': [('--gamma', 'float', (-1, 1, True, False)), ('--beta', 'float', (1e-3, 10, 0, 0)),
            ('--wr-hz', 'float', _FREQ), ('--wf-hz', 'float', (100, 1e9, 1, 0)),
            ('--fs-hz', 'float', None), ('--f-min-hz', 'float', (0, 100, 1, 1)),
            ('--f-max-hz', 'float', (50, 5000, 1, 1)), ('--points', 'int', (1, 1000, 0, 0)),
            ('--amplitude', 'float', None), ('--duration', 'float', None),
            ('--seed', 'int', (0, 2 ** 32 - 1, 0, 0))],
    'trajectory': [('--distance', 'float', None), ('--v', 'float', None),
                   ('--a', 'float', None), ('--j', 'float', None), ('--d', 'float', None),
                   ('--ts', 'float', None), ('--period', 'float', None),
                   ('--dwell', 'float', None), ('--periods', 'int', (1, 1000, 0, 0))],
    'experiment': _RESET + [('--duration', 'float', (0.2, 600, 1, 0)),
                            ('--seed', 'int', (0, 2 ** 31 - 1, 0, 0)),
                            ('--gammas', 'float', (-1, 1, True, False)),
                            ('--saturation', 'float', (0, 1e6, True, False))],
    'analyze': [('--fs-hz', 'float', (0, 1e9, True, False)), ('--skip-s', 'float', None)],
    'identify': [('--amplitude', 'float', (0, 100, True, False)),
                 ('--f-min-hz', 'float', None), ('--f-max-hz', 'float', None),
                 ('--duration', 'float', None), ('--points', 'int', None),
                 ('--seed', 'int', (0, math.inf, 0, 0))],
    'predict': _DESIGN[:1] + _DESIGN[2:3] + _RESET + [('--freq-hz', 'float', None)],
    'tune': [('--weights', 'pair:1', None), ('--trials', 'int', None),
             ('--workers', 'int', None), ('--batch', 'int', None), ('--seed', 'int', None),
             ('--saturation', 'float', (0, 1e6, True, False)), ('--duration', 'float', None),
             ('--noise-seeds', 'int', None), ('--heldout-seeds', 'int', None),
             ('--gamma-range', 'pair:1', (0, 1, 0, True)),
             ('--wr-range', 'pair:3', (0, 3, 1, 1)), ('--wf-range', 'pair:30', (1, 30, 1, 1)),
             ('--beta-range', 'pair:2', (0, 2, 1, 1)), ('--prescreen', 'float', None),
             ('--min-coherence', 'float', None)],
    'study-reset': [('--duration', 'float', (0.2, 600, 1, 0)), ('--seeds', 'int', (1, 100, 0, 0)),
                    ('--saturation', 'float', (0, 1e6, 1, 0))],
}

HUGE_INT = '99999999999999999999'
VALUES = (('nan', 'nan'), ('inf', 'inf'), ('-inf', '-inf'), ('zero', '0'), ('neg', '-1'),
          ('1e308', '1e308'), ('1e-308', '1e-308'), ('hugeint', HUGE_INT), ('word', 'abc'))


def _in_range(value: float, spec) -> bool:
    lo, hi, lo_open, hi_open = spec
    return (value > lo if lo_open else value >= lo) and (value < hi if hi_open else value <= hi)


def _expectation(kind: str, spec, text: str) -> str:
    try:
        value = float(text)
    except ValueError:
        return 'error'
    if not math.isfinite(value):
        return 'error'
    if kind == 'int' and not re.fullmatch(r'-?\d+', text):
        return 'error'
    if spec is None:
        return 'either'
    return 'either' if _in_range(value, spec) else 'error'


# Commands whose flags never need a run: an in-range value there is cheap to run.
_SLOW_VALID = {'tune': ('--trials', '--workers', '--batch', '--noise-seeds', '--heldout-seeds')}


def systematic_cases() -> list[Case]:
    cases = []
    for command, flags in FLAGS.items():
        for flag, kind, spec in flags:
            for label, text in VALUES:
                argv = list(BASE[command])
                if kind.startswith('pair'):
                    addition = [flag, text, kind.split(':')[1]]
                    kind_ = 'float'
                else:
                    addition = [f'{flag}={text}']
                    kind_ = kind
                # a flag the base already has is replaced, not repeated
                if flag in argv:
                    i = argv.index(flag)
                    del argv[i:i + 2]
                argv += addition
                cases.append(Case(f'{command} {flag} {label}', argv,
                                  _expectation(kind_, spec, text), (flag,), 'numeric'))
    return cases


def _path_cases() -> list[Case]:
    where = {'missing': '{w}/missing/x.png', 'readonly': '{w}/ro/x.png',
             'notadir': '{w}/afile/x.png', 'sysfs': '/sys/x.png', 'isdir': '{w}'}
    cases = []
    plots = ['df', 'simulate', 'frf', 'analyze', 'trajectory', 'predict', 'identify']
    for command in plots:
        for label, path in where.items():
            cases.append(Case(f'{command} --plot {label}', [*BASE[command], '--plot', path],
                              'error', ('--plot', path), 'path'))
    outs = {'experiment': '--out', 'tune': '--out', 'study-reset': '--out',
            'identify': '--out'}
    for command, flag in outs.items():
        for label, path in where.items():
            if command == 'identify':
                target = path.replace('.png', '.csv')
            elif label == 'missing':    # created by the command: not under missing/ itself
                target = f'{{w}}/created/{command}/outdir'
            else:
                target = path.replace('/x.png', '/outdir') if label != 'isdir' else '{w}/afile'
            argv = list(BASE[command])
            if flag in argv:
                i = argv.index(flag)
                del argv[i:i + 2]
            # a missing output directory is created (with its parents): valid
            expect = 'either' if label == 'missing' and command != 'identify' else 'error'
            cases.append(Case(f'{command} {flag} {label}', [*argv, flag, target], expect,
                              (flag, target), 'path'))
    return cases


def listed_cases() -> list[Case]:
    """Return the inputs issue 13 lists (besides the paths) and their relatives."""
    c = [
        Case('frf chirp --duration 1e12', ['frf', 'ci', '--excitation', 'chirp', '--duration',
                                           '1e12'], 'error', ('--duration',)),
        Case('frf noise --duration 1e12', ['frf', 'ci', '--excitation', 'noise', '--duration',
                                           '1e12'], 'error', ('--duration',)),
        Case('frf --points 1e8', ['frf', 'ci', '--points', '100000000'], 'error', ('--points',)),
        Case('frf --fs-hz 1e12', ['frf', 'ci', '--fs-hz', '1e12'], 'error', ('--fs-hz',)),
        Case('frf --f-min-hz 1e-9', ['frf', 'ci', '--f-min-hz', '1e-9'], 'error',
             ('--f-min-hz', '--points')),
        Case('trajectory --period 1e9', ['trajectory', '--triangle', '--period', '1e9'],
             'error', ('--period',)),
        Case('trajectory --periods 1e8', ['trajectory', '--triangle', '--periods', '100000000'],
             'error', ('--periods',)),
        Case('trajectory --dwell 1e9', ['trajectory', '--triangle', '--dwell', '1e9'], 'error',
             ('--dwell',)),
        Case('trajectory --ts 1e-9', ['trajectory', '--triangle', '--ts', '1e-9'], 'error',
             ('--ts',)),
        Case('trajectory --ts 1e300', ['trajectory', '--ts', '1e300'], 'error', ('--ts',)),
        Case('trajectory move --distance 1e12 --plot', ['trajectory', '--distance', '1e12',
                                                        '--plot', '{w}/t.png'], 'error',
             ('--distance', '--plot')),
        Case('trajectory -p sample_rate_hz', ['trajectory', '-p', 'sample_rate_hz:=2000'],
             'error', ('-p',)),
        Case('analyze /dev/null', ['analyze', '/dev/null'], 'error', ('/dev/null',)),
        Case('analyze FIFO', ['analyze', '{w}/fifo'], 'error', ('fifo',)),
        Case('analyze FIFO.mcap', ['analyze', '{w}/fifo.mcap'], 'error', ('fifo.mcap',)),
        Case('analyze missing', ['analyze', '{w}/nope'], 'error', ('nope',)),
        Case('analyze empty dir', ['analyze', '{w}/bag_empty_dir'], 'error', ('bag_empty_dir',)),
        Case('analyze zero-byte mcap', ['analyze', '{w}/zero.mcap'], 'error', ('zero.mcap',)),
        Case('analyze random mcap', ['analyze', '{w}/random.mcap'], 'error', ('random.mcap',)),
        Case('analyze random db3', ['analyze', '{w}/random.db3'], 'error', ('random.db3',)),
        Case('analyze truncated mcap', ['analyze', '{w}/truncated.mcap'], 'error',
             ('truncated.mcap',)),
        Case('analyze --recover truncated', ['analyze', '--recover', '{w}/truncated.mcap',
                                              '--json'], 'either', ('truncated.mcap',)),
        Case('analyze a regular file', ['analyze', '{w}/afile'], 'error', ('afile',)),
        Case('analyze --diagnostics-topic /cglp/error',
             ['analyze', '{w}/bag_mcap', '--diagnostics-topic', '/cglp/error'], 'error',
             ('--diagnostics-topic',)),
        Case('analyze --telemetry-topic /cglp/error --from telemetry',
             ['analyze', '{w}/bag_mcap', '--telemetry-topic', '/cglp/error', '--from',
              'telemetry'], 'error', ('--telemetry-topic', 'bag_mcap')),
        Case('analyze --error-topic missing --from error',
             ['analyze', '{w}/bag_mcap', '--error-topic', '/nope', '--from', 'error'], 'error',
             ('/nope', '--error-topic')),
        Case('analyze --field huge index', ['analyze', '{w}/bag_mcap', '--field',
                                            'position[99999999999999999999]'], 'error',
             ('--field',)),
        Case('analyze --field index 5', ['analyze', '{w}/bag_mcap', '--field', 'position[5]'],
             'error', ('--field', 'bag_mcap')),
        Case('analyze --field negative index', ['analyze', '{w}/bag_mcap', '--field',
                                                'position[-1]'], 'error', ('--field',)),
        Case('analyze --field garbage', ['analyze', '{w}/bag_mcap', '--field', ']]x[['],
             'error', ('--field',)),
        Case('analyze --field unknown', ['analyze', '{w}/bag_mcap', '--field', 'nosuch'],
             'error', ('--field', 'bag_mcap')),
        Case('analyze --field name (a string)', ['analyze', '{w}/bag_mcap', '--field',
                                                 'name[0]'], 'error', ('--field', 'bag_mcap')),
        Case('analyze --skip-s beyond the run', ['analyze', '{w}/bag_mcap', '--skip-s', '100'],
             'error', ('--skip-s',)),
        Case('analyze sqlite --json', ['analyze', '{w}/bag_sqlite', '--json'], 'ok'),
        Case('df --harmonics 2 --json', ['df', 'ci', '--freq-hz', '10', '--harmonics', '2',
                                         '--json'], 'ok'),
        Case('df --harmonics 0', ['df', 'ci', '--freq-hz', '10', '--harmonics', '0'], 'error',
             ('--harmonics',)),
        Case('df --harmonics 1e6', ['df', 'ci', '--freq-hz', '10', '--harmonics', '1000000'],
             'either', ('--harmonics',)),
        Case('df many frequencies', ['df', 'ci', '--freq-hz', *(['10'] * 2000), '--json'],
             'ok'),
        Case('design ri --gamma=-1', ['design', 'ri', '--gamma=-1'], 'error', ('--gamma',)),
        Case('design --wc-hz 1e-300', ['design', 'cglp-gfore', '--gamma', '0.5', '--wc-hz',
                                       '1e-300'], 'error', ('--wc-hz',)),
        Case('design --beta 1e308 (listed)', ['design', 'cglp-gsore', '--gamma', '0.5', '--beta',
                                     '1e308'], 'error', ('--beta',)),
        Case('predict --freq-hz 1e300', ['predict', 'ri', '--gamma', '0.5', '--freq-hz',
                                         '1e300', '--json'], 'either', ('--freq-hz',)),
        Case('predict --validate 6000 Hz', ['predict', 'ri', '--gamma', '0.5', '--freq-hz',
                                            '6000', '--validate'], 'error', ('--freq-hz',)),
        Case('predict --validate 1e-6 Hz', ['predict', 'ri', '--gamma', '0.5', '--freq-hz',
                                            '1e-6', '--validate'], 'error', ('--freq-hz',)),
        Case('simulate --duration 1e9', ['simulate', 'ri', '--gamma', '0.5', '--test',
                                         'tracking', '--duration', '1e9'], 'error',
             ('--duration',)),
        Case('simulate --duration 1e-3', ['simulate', 'ri', '--gamma', '0.5', '--test',
                                          'tracking', '--duration', '1e-3'], 'error',
             ('--duration',)),
        Case('simulate precision --noise-um 1e308', ['simulate', 'ri', '--gamma', '0.5', '--test',
                                           'precision', '--duration', '0.3', '--noise-um',
                                           '1e308', '--json'], 'either', ('--noise-um',)),
        Case('identify --duration 1e9', ['identify', '--duration', '1e9'], 'error',
             ('--duration',)),
        Case('identify --points 1e8', ['identify', '--points', '100000000'], 'error',
             ('--points',)),
        Case('identify --f-max-hz 6000', ['identify', '--f-max-hz', '6000'], 'error',
             ('--f-max-hz',)),
        Case('identify --f-min-hz 1e-9', ['identify', '--f-min-hz', '1e-9'], 'error',
             ('--f-min-hz', '--duration')),
        Case('tune --trials huge', [*BASE['tune'][:2], '--trials', HUGE_INT, '--no-ros',
                                    '--out', '{out}'], 'error', ('--trials',)),
        Case('tune --workers huge', [*BASE['tune'], '--workers', '100000'], 'error',
             ('--workers',)),
        Case('tune --batch huge', [*BASE['tune'], '--batch', '100000000'], 'error',
             ('--batch',)),
        Case('tune --storage not a URL', [*BASE['tune'], '--storage', 'nothing'], 'error',
             ('--storage',)),
        Case('tune --storage unknown dialect', [*BASE['tune'], '--storage', 'nosuchdb://x/y'],
             'error', ('--storage',)),
        Case('tune --storage sqlite in a missing dir',
             [*BASE['tune'], '--storage', 'sqlite:///{w}/missing/deep/study.db'], 'error',
             ('--storage',)),
        Case('study-reset --seeds 1e6', ['study-reset', '--seeds', '1000000'], 'error',
             ('--seeds',)),
        Case('experiment --gammas huge list', [*BASE['experiment'][:3], '--gammas',
                                               *(['0.5'] * 5000), '--out', '{out}'], 'error',
             ('--gammas',)),
        Case('experiment --from missing', ['experiment', '--from', '{w}/nope'], 'error',
             ('--from', 'nope')),
        Case('experiment --from a file', ['experiment', '--from', '{w}/afile'], 'error',
             ('--from', 'afile')),
        Case('experiment --from empty dir', ['experiment', '--from', '{w}/bag_empty_dir'],
             'error', ('--from', 'bag_empty_dir')),
        Case('experiment --from FIFO', ['experiment', '--from', '{w}/fifo'], 'error',
             ('--from', 'fifo')),
    ]
    for name in ('bag_no_topic_metadata', 'bag_text_count', 'bag_topic_text_count',
                 'bag_metadata_garbage', 'bag_metadata_list', 'bag_no_files',
                 'bag_sqlite_text_data', 'bag_sqlite_text_stamp', 'bag_sqlite_short_blob',
                 'bag_sqlite_bad_topic_id'):
        c.append(Case(f'analyze {name}', ['analyze', f'{{w}}/{name}', '--json'], 'damaged',
                      (name,), 'bag'))
        if name.startswith('bag_sqlite'):
            c.append(Case(f'analyze --recover {name}', ['analyze', '--recover', f'{{w}}/{name}',
                                                        '--json'], 'either', (name,), 'bag'))
    for case in c:
        case.group = case.group or 'listed'
    return c


def element_cases() -> list[Case]:
    cases = []
    with_element = {'df': ['--freq-hz', '10'], 'design': [], 'stability': [],
                    'simulate': ['--test', 'tracking', '--duration', '0.3'], 'frf': [],
                    'predict': ['--freq-hz', '10'], 'tune': ['--trials', '1', '--no-ros']}
    for command, rest in with_element.items():
        for label, element in (('bogus', 'bogus'), ('empty', ''), ('upper', 'CI'),
                               ('gci-for-df', 'gci')):
            if label == 'gci-for-df' and command not in ('df', 'design'):
                continue
            cases.append(Case(f'{command} ELEMENT {label}', [command, element, '--gamma', '0.5',
                                                            *rest], 'error',
                              ('ELEMENT', 'element'), 'element'))
    cases += [
        Case('experiment --elements bogus', ['experiment', '--elements', 'bogus'], 'error',
             ('--elements',), 'element'),
        Case('experiment --elements linear', ['experiment', '--elements', 'linear'], 'error',
             ('--elements',), 'element'),
        Case('experiment --tests bogus', ['experiment', '--tests', 'bogus'], 'error',
             ('--tests',), 'element'),
        Case('simulate --test bogus', ['simulate', 'ri', '--gamma', '0.5', '--test', 'bogus'],
             'error', ('--test',), 'element'),
        Case('simulate --stage bogus', ['simulate', 'ri', '--gamma', '0.5', '--test',
                                        'tracking', '--stage', 'bogus'], 'error', ('--stage',),
             'element'),
        Case('bench --only bogus', ['bench', '--only', 'bogus'], 'error', ('--only',),
             'element'),
        Case('no command', [], 'error', ('COMMAND', 'command'), 'element'),
        Case('unknown command', ['bogus'], 'error', ('COMMAND', 'bogus'), 'element'),
        Case('unknown flag', ['design', 'ri', '--gamma', '0.5', '--bogus'], 'error',
             ('--bogus',), 'element'),
        Case('df without --freq-hz', ['df', 'ci'], 'error', ('--freq-hz',), 'element'),
        Case('simulate without --test', ['simulate', 'ri', '--gamma', '0.5'], 'error',
             ('--test',), 'element'),
        Case('design ri without --gamma', ['design', 'ri'], 'error', ('--gamma',), 'element'),
        Case('simulate ri without --gamma', ['simulate', 'ri', '--test', 'tracking'], 'error',
             ('--gamma',), 'element'),
    ]
    return cases


def applies_cases() -> list[Case]:
    """Return flags that do not apply to what was asked for, and flags that conflict."""
    a = [
        ('design linear --gamma', ['design', 'linear', '--gamma', '0.5'], ('--gamma',)),
        ('design linear --beta', ['design', 'linear', '--beta', '2'], ('--beta',)),
        ('design ri --beta', ['design', 'ri', '--gamma', '0.5', '--beta', '2'], ('--beta',)),
        ('design cglp-gfore --beta', ['design', 'cglp-gfore', '--gamma', '0.5', '--beta', '2'],
         ('--beta',)),
        ('design ri --wr-ratio', ['design', 'ri', '--gamma', '0.5', '--wr-ratio', '2'],
         ('--wr-ratio',)),
        ('design ri --wf-ratio', ['design', 'ri', '--gamma', '0.5', '--wf-ratio', '20'],
         ('--wf-ratio',)),
        ('design linear --wf-ratio', ['design', 'linear', '--wf-ratio', '20'], ('--wf-ratio',)),
        ('design --min-coherence without --plant-frf',
         ['design', 'ri', '--gamma', '0.5', '--min-coherence', '0.5'], ('--min-coherence',)),
        ('stability --min-coherence without --plant-frf',
         ['stability', 'ri', '--gamma', '0.5', '--min-coherence', '0.5'],
         ('--min-coherence',)),
        ('tune --min-coherence without --plant-frf',
         [*BASE['tune'], '--min-coherence', '0.5'], ('--min-coherence',)),
        ('design --rank-by without --sweep', ['design', 'ri', '--gamma', '0.5', '--rank-by',
                                              'prediction'], ('--rank-by',)),
        ('simulate linear --gamma', ['simulate', 'linear', '--gamma', '0.5', '--test',
                                     'tracking'], ('--gamma',)),
        ('simulate linear --reset-band', ['simulate', 'linear', '--test', 'tracking',
                                          '--reset-band', '1e-6'], ('--reset-band',)),
        ('simulate --noise-um with tracking', ['simulate', 'ri', '--gamma', '0.5', '--test',
                                               'tracking', '--noise-um', '3'],
         ('--noise-um',)),
        ('simulate --seed with tracking', ['simulate', 'ri', '--gamma', '0.5', '--test',
                                           'tracking', '--seed', '3'], ('--seed',)),
        ('predict --reset-band without --validate',
         ['predict', 'ri', '--gamma', '0.5', '--freq-hz', '10', '--reset-band', '1e-6'],
         ('--reset-band',)),
        ('predict linear --gamma', ['predict', 'linear', '--gamma', '0.5', '--freq-hz', '10'],
         ('--gamma',)),
        ('df ci --beta', ['df', 'ci', '--freq-hz', '10', '--beta', '2'], ('--beta',)),
        ('df gfore --wf-hz', ['df', 'gfore', '--freq-hz', '10', '--wf-hz', '500'],
         ('--wf-hz',)),
        ('df fore --gamma', ['df', 'fore', '--freq-hz', '10', '--gamma', '0.5'], ('--gamma',)),
        ('frf stepped-sine --duration', ['frf', 'ci', '--duration', '5'], ('--duration',)),
        ('frf stepped-sine --seed', ['frf', 'ci', '--seed', '5'], ('--seed',)),
        ('frf ci --beta', ['frf', 'ci', '--beta', '2'], ('--beta',)),
        ('trajectory move --dwell', ['trajectory', '--dwell', '0.1'], ('--dwell',)),
        ('trajectory --period with --v', ['trajectory', '--triangle', '--period', '1',
                                          '--v', '0.01'], ('--period', '--v')),
        ('identify multisine --seed', ['identify', '--seed', '3'], ('--seed',)),
        ('tune ri --beta-range', [*BASE['tune'][:1], 'ri', *BASE['tune'][2:], '--beta-range',
                                  '0.5', '1'], ('--beta-range',)),
        ('tune cglp-gfore --beta-range', [*BASE['tune'][:1], 'cglp-gfore', *BASE['tune'][2:],
                                          '--beta-range', '0.5', '1'], ('--beta-range',)),
        ('tune ri --wr-range', [*BASE['tune'][:1], 'ri', *BASE['tune'][2:], '--wr-range',
                                '0.5', '1'], ('--wr-range',)),
        ('experiment --from with --duration', ['experiment', '--from', '{w}', '--duration',
                                               '5'], ('--duration', '--from')),
        ('experiment --from with --gammas', ['experiment', '--from', '{w}', '--gammas', '0.5'],
         ('--gammas', '--from')),
        ('experiment --quick --full', ['experiment', '--quick', '--full'], ('--full', '--quick')),
        ('experiment --design-file with --gammas',
         ['experiment', '--design-file', '{w}/design_good.json', '--gammas', '0.5'],
         ('--design-file',)),
        ('design --ref-scale with --pm-deg', ['design', 'linear', '--ref-scale', '3',
                                              '--pm-deg', '40'], ('--ref-scale', '--pm-deg')),
        ('design --sweep ELEMENT', ['design', 'ri', '--sweep'], ('ELEMENT', '--sweep')),
        ('design --sweep --gamma', ['design', '--sweep', '--gamma', '0.2'], ('--gamma',)),
        ('design --design-file with --sweep', ['design', '--sweep', '--design-file',
                                               '{w}/design_good.json'],
         ('--design-file', '--sweep')),
        ('design --design-file with --gamma', ['design', 'cglp-gsore', '--gamma', '0.5',
                                               '--design-file', '{w}/design_good.json'],
         ('--gamma', '--design-file')),
        ('design --design-file with --wc-hz', ['design', '--design-file',
                                               '{w}/design_good.json', '--wc-hz', '200'],
         ('--wc-hz', '--design-file')),
        ('simulate --design-file with --beta', ['simulate', 'cglp-gsore', '--test', 'tracking',
                                                '--design-file', '{w}/design_good.json',
                                                '--beta', '2'],
         ('--beta', '--design-file')),
        ('design --design-file other ELEMENT', ['design', 'ri', '--design-file',
                                                '{w}/design_good.json'],
         ('ELEMENT', 'design_good.json', 'element')),
        ('frf --f-min-hz above --f-max-hz', ['frf', 'ci', '--f-min-hz', '500', '--f-max-hz',
                                             '100'], ('--f-min-hz', '--f-max-hz')),
        ('identify --f-min-hz above --f-max-hz', ['identify', '--f-min-hz', '500',
                                                  '--f-max-hz', '100'],
         ('--f-min-hz', '--f-max-hz')),
        ('tune --gamma-range inverted', [*BASE['tune'], '--gamma-range', '1', '0'],
         ('--gamma-range',)),
        ('df --wf-hz below --wr-hz', ['df', 'cglp-gfore', '--freq-hz', '10', '--wf-hz', '50'],
         ('--wf-hz',)),
        ('design --wf-ratio below --wr-ratio', ['design', 'cglp-gfore', '--gamma', '0.5',
                                                '--wr-ratio', '5', '--wf-ratio', '2'],
         ('--wf-ratio',)),
    ]
    cases = [Case(name, argv, 'error', names, 'applies') for name, argv, names in a]
    # the sweep designs a CgLp-GSORE too: --beta is its damping
    cases.append(Case('design --sweep --beta', ['design', '--sweep', '--beta', '2', '--json'],
                      'ok', (), 'applies'))
    return cases


def file_cases() -> list[Case]:
    """Bad ``--design-file`` and ``--plant-frf`` files, on every command that takes them."""
    cases = []
    design_files = ['missing', 'not_json', 'list', 'empty', 'binary', 'wrong_schema',
                    'future_version', 'no_design', 'missing_kp', 'string_gamma', 'negative_kp',
                    'gamma_out_of_range', 'unknown_element', 'bad_scale_rule', 'design_is_list',
                    'huge_wc', 'nan', 'inf', '1e999']
    runs = {'design': ['design', '--json'],
            'simulate': ['simulate', 'cglp-gsore', '--test', 'tracking', '--duration', '0.3'],
            'experiment': [*BASE['experiment'][:3], '--tests', 'tracking', '--out', '{out}']}
    for command, argv in runs.items():
        for name in design_files:
            path = '{w}/nope/design.json' if name == 'missing' else f'{{w}}/design_{name}.json'
            if command != 'design' and name not in ('missing', 'not_json', 'nan',
                                                    'wrong_schema', 'negative_kp', 'huge_wc'):
                continue            # the same loader: a few per command are enough
            cases.append(Case(f'{command} --design-file {name}',
                              [*argv, '--design-file', path], 'error',
                              ('--design-file', path.rsplit('/', 1)[-1]), 'design-file'))
        cases.append(Case(f'{command} --design-file FIFO', [*argv, '--design-file', '{w}/fifo'],
                          'error', ('--design-file', 'fifo'), 'design-file'))
        cases.append(Case(f'{command} --design-file a directory', [*argv, '--design-file', '{w}'],
                          'error', ('--design-file', '{w}'), 'design-file'))
    cases.append(Case('design --design-file good', ['design', '--design-file',
                                                    '{w}/design_good.json', '--json'], 'ok',
                      (), 'design-file'))
    frf_files = ['missing_col', 'nonmonotonic', 'duplicate', 'nan', 'inf', 'coherence',
                 'few_below_wc', 'empty', 'header_only', 'binary', 'text_cell',
                 'negative_freq', 'short_row']
    users = {'design': ['design', 'cglp-gsore', '--gamma', '0.4', '--json'],
             'stability': ['stability', 'cglp-gsore', '--gamma', '0.4', '--json'],
             'tune': list(BASE['tune'])}
    for command, argv in users.items():
        names = frf_files if command == 'design' else ['missing_col', 'nonmonotonic',
                                                       'duplicate', 'nan', 'few_below_wc']
        for name in ['missing'] + names:
            path = '{w}/nope.csv' if name == 'missing' else f'{{w}}/frf_{name}.csv'
            cases.append(Case(f'{command} --plant-frf {name}', [*argv, '--plant-frf', path],
                              'error', ('--plant-frf', path.rsplit('/', 1)[-1]), 'plant-frf'))
        cases.append(Case(f'{command} --plant-frf FIFO', [*argv, '--plant-frf', '{w}/fifo'],
                          'error', ('--plant-frf', 'fifo'), 'plant-frf'))
        cases.append(Case(f'{command} --plant-frf /dev/null', [*argv, '--plant-frf',
                                                                '/dev/null'],
                          'error', ('--plant-frf', '/dev/null'), 'plant-frf'))
    cases.append(Case('design --plant-frf good', ['design', 'cglp-gsore', '--gamma', '0.4',
                                                  '--plant-frf', '{w}/frf_good.csv', '--json'],
                      'ok', (), 'plant-frf'))
    cases.append(Case('design --plant-frf good --wc-hz 3000',
                      ['design', 'cglp-gsore', '--gamma', '0.4', '--plant-frf',
                       '{w}/frf_good.csv', '--wc-hz', '5000', '--json'], 'either',
                      ('--plant-frf', '--wc-hz', 'frf_good.csv'), 'plant-frf'))
    return cases


def all_cases() -> list[Case]:
    cases = (listed_cases() + _path_cases() + systematic_cases() + element_cases()
             + applies_cases() + file_cases())
    cases.append(Case('experiment SIGINT after a few seconds', [], 'sigint', (), 'sigint'))
    seen = Counter(c.id for c in cases)
    assert max(seen.values()) == 1, [k for k, v in seen.items() if v > 1]
    return cases


# --------------------------------------------------------------------------- running
DOMAINS = range(1, 102)
LOCK_DIR = Path(tempfile.gettempdir()) / 'cglp-ros-domains'


def take_domain() -> tuple[int, int]:
    """Hold a free ROS domain (the flock scheme of test/ros_domains.py); (domain, fd)."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    start = os.getpid() % len(DOMAINS)
    order = list(DOMAINS)[start:] + list(DOMAINS)[:start]
    for domain in order:
        fd = os.open(LOCK_DIR / f'{domain}.lock', os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            try:
                sock.bind(('0.0.0.0', 7400 + 250 * domain + 10))
            except OSError as exc:
                if exc.errno == errno.EADDRINUSE:
                    os.close(fd)
                    continue
                raise
        return domain, fd
    raise RuntimeError('no free ROS domain')


def _env(domain: int) -> dict:
    env = dict(os.environ)
    env['PYTHONPATH'] = str(REPO) + (os.pathsep + env['PYTHONPATH']
                                     if env.get('PYTHONPATH') else '')
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain)
    env['MPLBACKEND'] = 'Agg'
    env['PYTHONUNBUFFERED'] = '1'
    return env


def _spawn(argv, env, cwd):
    return subprocess.Popen([sys.executable, '-m', 'cglp_ros.cli', *argv], env=env, cwd=cwd,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, errors='replace',
                            start_new_session=True)


def _kill_group(proc) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def run_argv(argv, env, cwd, timeout: float) -> dict:
    start = time.monotonic()
    proc = _spawn(argv, env, cwd)
    try:
        out, err = proc.communicate(timeout=timeout)
        timed_out = False
    except subprocess.TimeoutExpired:
        _kill_group(proc)
        out, err = proc.communicate()
        timed_out = True
    _kill_group(proc)                   # whatever it left behind (node processes)
    return {'rc': proc.returncode, 'stdout': out, 'stderr': err, 'timed_out': timed_out,
            'seconds': round(time.monotonic() - start, 2)}


def _strict_json(text: str) -> bool:
    def refuse(constant):
        raise ValueError(constant)
    try:
        json.loads(text, parse_constant=refuse)
    except ValueError:
        return False
    return True


def classify(case: Case, r: dict) -> tuple[str, str]:
    """(class, reason) of one finished input."""
    err = r['stderr']
    lines = [line for line in err.splitlines() if line.strip()]
    if r['timed_out']:
        return 'HANG', f'no exit within {r["timeout"]:g} s'
    if 'Traceback (most recent call last)' in err:
        last = lines[-1] if lines else ''
        return 'TRACEBACK', last[:300]
    rc = r['rc']
    if rc == 2:
        if case.expect == 'ok':
            return 'WRONG', 'a valid input was refused: ' + ' | '.join(lines)[:300]
        if len(lines) == 1 and (not case.names or any(n in lines[0] for n in case.names)):
            return 'CLEAN', ''
        if len(lines) != 1:
            return 'UNCLEAR', f'{len(lines)} stderr lines: ' + ' | '.join(lines)[:300]
        return 'UNCLEAR', f'names none of {list(case.names)}: {lines[0][:300]}'
    if rc == 0:
        if case.expect == 'error':
            return 'WRONG', 'exit 0 on an invalid input'
        if '--json' in case.argv and not _strict_json(r['stdout']):
            return 'WRONG', '--json output is not strict JSON'
        if case.expect == 'damaged':
            incomplete = [b for b in json.loads(r['stdout'])['bags'] if not b['complete']]
            if not incomplete:
                return 'WRONG', 'a damaged bag analyses as complete'
        return 'CLEAN', ''
    return 'TRACEBACK', f'exit status {rc}: ' + ' | '.join(lines[-3:])[:300]


def run_case(case: Case, work: Path, domains: queue.Queue, timeout: float) -> Case:
    domain = domains.get()
    try:
        out = work / 'outs' / re.sub(r'[^A-Za-z0-9]+', '_', case.id)
        argv = [a.replace('{w}', str(work)).replace('{out}', str(out)) for a in case.argv]
        case.names = tuple(n.replace('{w}', str(work)) for n in case.names)
        case.argv = argv
        env = _env(domain)
        if case.expect == 'sigint':
            r = run_sigint(work, env, timeout)
        else:
            r = run_argv(argv, env, work, timeout)
        r['timeout'] = timeout
        cls, why = (r.pop('class'), r.pop('why')) if 'class' in r else classify(case, r)
        case.result = {'class': cls, 'why': why, 'rc': r['rc'], 'seconds': r['seconds'],
                       'stderr_tail': r['stderr'][-1500:], 'stdout_head': r['stdout'][:500]}
    finally:
        domains.put(domain)
    return case


def run_sigint(work: Path, env: dict, timeout: float) -> dict:
    """``cglp experiment`` stopped by SIGINT during its second run; then its cut bag analysed."""
    out = work / 'outs' / 'sigint'
    argv = ['experiment', '--duration', '4', '--gammas', '0.5', '--elements', 'ri', '--tests',
            'tracking', '--out', str(out)]
    start = time.monotonic()
    proc = _spawn(argv, env, work)
    # Ctrl-C a few seconds into the second run: the first one has finished by then
    deadline = start + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if (out / 'bags' / 'ri_g0.5_tracking').exists():
            time.sleep(2.0)
            break
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGINT)     # as a terminal's Ctrl-C: the whole group
    try:
        stdout, stderr = proc.communicate(timeout=timeout)
        timed_out = False
    except subprocess.TimeoutExpired:
        _kill_group(proc)
        stdout, stderr = proc.communicate()
        timed_out = True
    _kill_group(proc)
    r = {'rc': proc.returncode, 'stdout': stdout, 'stderr': stderr, 'timed_out': timed_out,
         'seconds': round(time.monotonic() - start, 2)}
    problems = []
    if timed_out:
        r.update({'class': 'HANG', 'why': 'no exit within the timeout after SIGINT'})
        return r
    if 'Traceback (most recent call last)' in stderr:
        r.update({'class': 'TRACEBACK', 'why': stderr.strip().splitlines()[-1][:300]})
        return r
    if proc.returncode != 130:
        problems.append(f'exit status {proc.returncode}, not 130')
    try:
        results = json.loads((out / 'results.json').read_text())
        interrupted = results.get('interrupted') or {}
        finished = [f'{run["element"]}_g{run["gamma"]:.1f}_{run["test"]}'
                    for run in results.get('runs', [])]
        if interrupted.get('finished_runs') != len(finished) or not interrupted.get('run'):
            problems.append(f'results.json does not say which runs finished: {interrupted}')
        cut = out / interrupted.get('bag', 'bags/ri_g0.5_tracking')
        a = run_argv(['analyze', str(cut), '--json', '--recover'], env, work, timeout)
        if a['rc'] != 0:
            problems.append(f'the cut bag does not analyse with --recover: {a["stderr"][-300:]}')
        else:
            bag = json.loads(a['stdout'])['bags'][0]
            if bag.get('complete'):
                problems.append('the cut bag analyses as complete')
        plain = run_argv(['analyze', str(cut), '--json'], env, work, timeout)
        if plain['rc'] == 0 and json.loads(plain['stdout'])['bags'][0].get('complete'):
            problems.append('the cut bag analyses as complete without --recover')
        r['finished_runs'] = finished
    except (OSError, ValueError, KeyError, IndexError) as exc:
        problems.append(f'results.json unusable: {exc!r}')
    if problems:
        r.update({'class': 'WRONG', 'why': '; '.join(problems)})
    else:
        r.update({'class': 'CLEAN', 'why': ''})
    return r


def summarise(cases) -> str:
    groups = sorted({c.group for c in cases})
    width = max(len(g) for g in groups + ['total'])
    head = f'{"group":<{width}} {"inputs":>6} ' + ' '.join(f'{k:>9}' for k in CLASSES)
    lines = [head, '-' * len(head)]
    for g in groups + ['total']:
        sel = [c for c in cases if g in ('total', c.group)]
        count = Counter(c.result['class'] for c in sel)
        lines.append(f'{g:<{width}} {len(sel):>6} '
                     + ' '.join(f'{count.get(k, 0):>9}' for k in CLASSES))
    return '\n'.join(lines)


def compare(before: Path, after: Path) -> str:
    """Before/after figures of two ``--out`` files: totals, then each input that changed."""
    old, new = (json.loads(Path(p).read_text()) for p in (before, after))
    old_cls = {c['id']: c['result']['class'] for c in old['cases']}
    new_cls = {c['id']: c['result']['class'] for c in new['cases']}
    lines = [f'{"":10} {"inputs":>6} ' + ' '.join(f'{k:>9}' for k in CLASSES)]
    for label, d in (('before', old), ('after', new)):
        lines.append(f'{label:10} {d["inputs"]:>6} '
                     + ' '.join(f'{d["totals"].get(k, 0):>9}' for k in CLASSES))
    changed = [(i, old_cls[i], new_cls[i]) for i in new_cls
               if i in old_cls and old_cls[i] != new_cls[i]]
    lines.append(f'\n{len(changed)} inputs changed class:')
    lines += [f'  {a:9} -> {b:9} {i}' for i, a, b in sorted(changed, key=lambda x: x[1:])]
    still = sorted(i for i, c in new_cls.items() if c != 'CLEAN')
    lines.append(f'\n{len(still)} inputs not CLEAN after:')
    lines += [f'  {new_cls[i]:9} {i}' for i in still]
    return '\n'.join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', type=Path, default=Path('adversarial_cli.json'),
                        help='write every input and its result here (JSON)')
    parser.add_argument('--jobs', type=int, default=2, help='inputs run in parallel (default 2)')
    parser.add_argument('--timeout', type=float, default=60.0,
                        help='seconds before an input counts as a hang (default 60)')
    parser.add_argument('--only', default=None, metavar='REGEX',
                        help='run only the inputs whose id matches REGEX')
    parser.add_argument('--list', action='store_true', help='list the inputs and exit')
    parser.add_argument('--keep', action='store_true', help='keep the work directory')
    parser.add_argument('--compare', nargs=2, type=Path, metavar=('BEFORE.json', 'AFTER.json'),
                        help='compare two result files (per class, and the inputs whose '
                             'class changed) and exit')
    parser.add_argument('--rerun', type=Path, metavar='RESULTS.json', default=None,
                        help='run again only the inputs not CLEAN in RESULTS.json and write '
                             'it, with those results replaced, to --out')
    parser.add_argument('--also', default=None, metavar='REGEX',
                        help='with --rerun: run again the inputs whose id matches REGEX too')
    args = parser.parse_args(argv)
    if args.compare:
        print(compare(*args.compare))
        return 0
    cases = all_cases()
    kept = []
    if args.rerun:
        previous = [Case(**c) for c in json.loads(args.rerun.read_text())['cases']]
        again = {c.id for c in previous if c.result['class'] != 'CLEAN'
                 or (args.also and re.search(args.also, c.id))}
        kept = [c for c in previous if c.id not in again]
        cases = [c for c in cases if c.id in again]
    if args.only:
        cases = [c for c in cases if re.search(args.only, c.id)]
    if args.rerun:                      # what is not run again keeps its previous result
        now = {c.id for c in cases}
        kept += [c for c in previous if c.id in again and c.id not in now]
    if args.list:
        for c in cases:
            print(f'{c.group:12} {c.expect:7} {c.id}')
        print(f'{len(cases)} inputs')
        return 0
    work = Path(tempfile.mkdtemp(prefix='cglp-adversarial-'))
    held = []
    try:
        make_fixtures(work)
        domains = queue.Queue()
        for _ in range(max(1, args.jobs)):
            domain, fd = take_domain()
            held.append(fd)
            domains.put(domain)
        start = time.monotonic()
        done = 0
        with cf.ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            futures = [pool.submit(run_case, c, work, domains, args.timeout) for c in cases]
            for future in cf.as_completed(futures):
                c = future.result()
                done += 1
                if c.result['class'] != 'CLEAN':
                    print(f'[{done}/{len(cases)}] {c.result["class"]:9} {c.id}: '
                          f'{c.result["why"][:160]}', flush=True)
                elif done % 25 == 0:
                    print(f'[{done}/{len(cases)}] ...', flush=True)
        elapsed = time.monotonic() - start
    finally:
        for fd in held:
            os.close(fd)
        _undo_read_only(work / 'ro')
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
        # '--plot DIR' on a command that adds '.png' to a directory's name writes beside it
        Path(f'{work}.png').unlink(missing_ok=True)
    ran = len(cases)
    cases = kept + cases
    table = summarise(cases)
    print()
    print(table)
    total = Counter(c.result['class'] for c in cases)
    print(f'\n{len(cases)} inputs ({ran} run now) in {elapsed:.0f} s: '
          + ', '.join(f'{k} {total.get(k, 0)}' for k in CLASSES))
    args.out.write_text(json.dumps({
        'command': ' '.join([Path(sys.executable).name, *sys.argv]),
        'inputs': len(cases), 'seconds': round(elapsed, 1),
        'totals': {k: total.get(k, 0) for k in CLASSES}, 'table': table,
        'cases': [asdict(c) for c in cases]}, indent=1) + '\n')
    print(f'results: {args.out}')
    return 0 if total.get('CLEAN', 0) == len(cases) else 1


if __name__ == '__main__':
    sys.exit(main())
