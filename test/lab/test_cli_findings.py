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
Regression tests of CLI inputs that once misreported or ended in a traceback.

``analyze --fs-hz`` against the bag's own stamps, a topic flag naming no
topic of the bag, a storage file given instead of its bag, a write error on
stdout, and a second Ctrl-C during ``cglp tune``.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

from cglp_ros import cli
from cglp_ros.bag import joint_state_cdr, write_signal_bag
from cglp_ros.wire import topics as T
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
FS = 10_000
N = 3_000


def _stamps(k):
    return (np.asarray(k, np.int64) * 1_000_000_000) // FS


def _bag(path):
    k = np.arange(N)
    e = 1e-9 * np.sin(0.1 * k)
    write_signal_bag(path, {T.ERROR: (_stamps(k), e), T.REFERENCE: (_stamps(k), 0 * e),
                            T.ENCODER: (_stamps(k), -e)})
    return path


def _cli(capsys, *argv):
    code = cli.main([*map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def test_fs_hz_that_the_stamps_do_not_step_at_is_refused(tmp_path, capsys):
    bag = _bag(tmp_path / 'bag')
    code, out, err = _cli(capsys, 'analyze', bag, '--fs-hz', 1000)
    assert code == 2 and out == '' and len(err.splitlines()) == 1
    assert err.startswith('cglp analyze: error: --fs-hz: 1000 Hz does not match')
    assert 'step at 10000 Hz' in err
    code, out, _ = _cli(capsys, 'analyze', bag, '--fs-hz', FS, '--json')
    a = json.loads(out)['bags'][0]
    assert code == 0 and a['samples'] == a['expected_samples'] == N and a['complete']


@pytest.mark.parametrize('flag', ['--error-topic', '--reference-topic', '--position-topic',
                                  '--telemetry-topic'])
def test_a_topic_flag_naming_no_topic_of_the_bag_is_refused(tmp_path, capsys, flag):
    bag = _bag(tmp_path / 'bag')
    code, out, err = _cli(capsys, 'analyze', bag, flag, '/cglp/eror')
    assert code == 2 and out == '' and len(err.splitlines()) == 1
    assert f'{flag}: /cglp/eror is not a topic of {bag}' in err
    for topic in ('/cglp/error (3000)', '/cglp/reference (3000)', '/cglp/encoder (3000)'):
        assert topic in err
    # the bag's own name, given by flag, is analysed as before
    code, out, _ = _cli(capsys, 'analyze', bag, '--error-topic', '/cglp/error', '--json')
    assert code == 0 and json.loads(out)['bags'][0]['samples'] == N


def test_a_storage_file_of_a_split_bag_says_it_is_one_part(tmp_path, capsys):
    from cglp_ros.bag.writer import SplitBagWriter
    from cglp_ros.nodes.recorder import topic_spec
    bag = tmp_path / 'bag'
    writer = SplitBagWriter(bag)
    spec = topic_spec('/' + T.ERROR, T.JOINT_STATE)
    writer.add_topic(spec.topic, spec.msgtype, msgdef=spec.msgdef, rihs01=spec.rihs01)
    for k in range(N):
        writer.write(0, int(_stamps(k)), joint_state_cdr(int(_stamps(k)), (1e-9,)))
        if k % 1000 == 999:
            writer.split()
    writer.close()
    code, out, _ = _cli(capsys, 'analyze', bag / 'bag_1.mcap', '--json')
    a = json.loads(out)['bags'][0]
    assert code == 0 and a['samples'] == 1000 and not a['complete']
    assert f'{bag / "bag_1.mcap"} is 1 of the 3 storage files of the bag {bag}' in a['notes'][-1]
    code, out, _ = _cli(capsys, 'analyze', bag, '--json')
    whole = json.loads(out)['bags'][0]
    assert whole['samples'] == N and whole['complete'], whole['notes']


def _env():
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT),
                                                       os.environ.get('PYTHONPATH', '')]),
                ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', MPLBACKEND='Agg')


@pytest.mark.skipif(not Path('/dev/full').exists(), reason='no /dev/full')
@pytest.mark.parametrize('flags', [['--json'], []])
def test_a_write_error_on_stdout_is_one_line(tmp_path, flags):
    bag = _bag(tmp_path / 'bag')
    with open('/dev/full', 'w') as full:
        res = subprocess.run([sys.executable, '-m', 'cglp_ros.cli', 'analyze', str(bag),
                              *flags], stdout=full, stderr=subprocess.PIPE, text=True,
                             env=_env(), timeout=120)
    assert res.returncode == 1, res.stderr
    assert res.stderr.splitlines() == [
        'cglp analyze: error: cannot write to standard output: No space left on device']


def test_a_second_ctrl_c_during_tune_exits_130_with_the_study_saved(tmp_path):
    """First Ctrl-C after the first trial, the second while the checks after it run."""
    out = tmp_path / 'tune'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'cglp_ros.cli', 'tune', 'cglp-gfore', '--stage', 'nominal',
         '--trials', '200', '--batch', '1', '--workers', '1', '--duration', '0.5',
         '--noise-seeds', '1', '--heldout-seeds', '1', '--out', str(out), '--no-ros'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(), cwd=tmp_path)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
    reader.start()

    def wait_for(text, timeout=240):
        deadline = time.monotonic() + timeout
        while not any(text in ln for ln in lines):
            assert proc.poll() is None and time.monotonic() < deadline, ''.join(lines)
            time.sleep(0.05)
    try:
        wait_for('[1/200]')
        proc.send_signal(signal.SIGINT)
        # almost always the first Ctrl-C lands in a trial (the line below, then the checks
        # run); between two trials it ends the run itself, through the same handler
        deadline = time.monotonic() + 240
        while not any('cglp tune: interrupted' in ln for ln in lines):
            assert time.monotonic() < deadline, ''.join(lines)
            time.sleep(0.05)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        code = proc.wait(120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    reader.join(10)
    log = ''.join(lines)
    assert code == 130 and 'Traceback' not in log, log
    assert 'the trials told so far are stored in' in log
    assert 'interrupted again' in log or not any('tune: interrupted; ' in ln for ln in lines)
    told = sum(ln.startswith('[') and '/200] #' in ln for ln in lines)
    import optuna
    study = optuna.load_study(study_name='tune-cglp-gfore-tracking-nominal',
                              storage=f'sqlite:///{out / "study.db"}')
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert told >= 1 and len(complete) == told
