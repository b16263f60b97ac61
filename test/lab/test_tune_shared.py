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


"""cglp tune on an identified FRF (theta_N the stability test); two processes on one study."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time

from cglp_core.errors import ParameterError
from cglp_ros.cli import main
from cglp_ros.lab import tune as T
from cglp_ros.lab.identify import identify
import pytest
from stage_sim.physics import make_stage

optuna = pytest.importorskip('optuna')

pytestmark = [pytest.mark.timeout(600), pytest.mark.slow]

#: The seed's design point of each element (gamma 0.4, wr = wc, wf = 10 wc, the paper's rule).
SEED_POINT = {'gamma': 0.4, 'wr_ratio': 1.0, 'wf_over_wr': 10.0, 'scale_rule': 'paper'}
#: Small budgets: every trial is two 0.5 s experiments.
SMALL = ['--stage', 'nominal', '--duration', '0.5', '--noise-seeds', '1', '--heldout-seeds',
         '1', '--no-ros', '--batch', '2']


@pytest.fixture(scope='module')
def identified_csv(tmp_path_factory):
    """Identify the nominal stage offline (multisine, 4 s, 1 Hz - 4 kHz)."""
    frf = identify(make_stage('nominal', 10e3), 'multisine', amplitude=1.0, duration=4.0)
    path = tmp_path_factory.mktemp('frf') / 'identified.csv'
    frf.to_csv(path)
    return path


def test_theta_n_is_the_stability_constraint_on_frf_data(identified_csv):
    from cglp_core.model.frf_data import FRFData
    frf = FRFData.from_csv(identified_csv)
    gfore = T.Evaluator(T.TuneConfig('cglp-gfore', stage='nominal', duration=0.5, seeds=(0,),
                                     plant=frf, plant_label=str(identified_csv)))
    ev = gfore.evaluate(SEED_POINT)
    assert ev.feasible and ev.stability_test == 'theta_N' and ev.stability == 'certified'
    assert ev.checks['theta_n'] is True
    assert 'robust' not in ev.checks      # certified: the robustness set is not needed
    gsore = T.Evaluator(T.TuneConfig('cglp-gsore', stage='nominal', duration=0.5, seeds=(0,),
                                     plant=frf, plant_label=str(identified_csv)))
    # the paper's rule leaves CgLp-GSORE below the reference's margin: the margin rule
    ev = gsore.evaluate({**SEED_POINT, 'beta': 1.0, 'scale_rule': 'margin'})
    assert ev.stability_test == 'theta_N' and ev.stability == 'not_applicable'
    assert 'robust' in ev.checks          # no test applies: the robustness set decides


def test_cglp_tune_on_an_identified_frf(identified_csv, tmp_path, capsys):
    out = tmp_path / 'tune'
    assert main(['tune', 'cglp-gfore', '--plant-frf', str(identified_csv), '--trials', '4',
                 '--out', str(out), '--json', *SMALL]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary['trials'] == 4 and summary['best'] is not None
    assert summary['best']['stability_test'] == 'theta_N'
    source = json.loads((out / 'best_design.json').read_text())
    assert str(identified_csv) in json.dumps(source)
    assert 'theta_N' in (out / 'trials.md').read_text()


def _study_trials(storage: str, name: str):
    try:
        study = optuna.load_study(study_name=name, storage=T.make_storage(storage))
    except KeyError:          # the first process has not created the study yet
        return []
    return study.get_trials(deepcopy=False)


def test_two_processes_share_one_study(tmp_path):
    storage = f'journal:{tmp_path / "study.log"}'
    name = 'shared'
    # The first process stops when the study holds half the total, the second
    # at the total; both count the trials in the storage, so the second runs at
    # least half of them whatever the timing, and the first at least one (the
    # second starts after its first told trial).  The checks hold for any total; 30 trials
    # of 1 s runs keep both processes evaluating at once for several seconds.
    total = 30
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    procs = []
    for worker in (0, 1):
        cmd = [sys.executable, '-m', 'cglp_ros.cli', 'tune', 'cglp-gfore', '--trials',
               str(total // 2 if worker == 0 else total), '--storage', storage,
               '--study', name, '--worker', str(worker),
               '--out', str(tmp_path / f'out{worker}'), '--json', *SMALL, '--duration', '1']
        procs.append(subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True, env=env))
        if worker == 0:
            # the second joins a study under way: wait (generous deadline) for a told trial
            deadline = time.monotonic() + 300
            while not (tmp_path / 'study.log').exists() or not any(
                    t.state.name == 'COMPLETE' for t in _study_trials(storage, name)):
                assert procs[0].poll() is None, procs[0].communicate()[1][-2000:]
                assert time.monotonic() < deadline, 'no trial told within 300 s'
                time.sleep(0.2)
    summaries = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=540)
        assert p.returncode == 0, stderr[-2000:]
        summaries.append(json.loads(stdout))
    trials = _study_trials(storage, name)
    states = [t.state.name for t in trials]
    # nothing lost: every trial asked was evaluated and told (no FAIL, none left RUNNING)
    assert set(states) <= {'COMPLETE', 'PRUNED'}, states
    # together they stop at the total; two processes asking at once overshoot by <= batch
    assert total <= len(trials) <= total + 2
    numbers = [t.number for t in trials]
    assert len(set(numbers)) == len(numbers)
    # nothing run twice: no two trials evaluated the same point
    points = [tuple(sorted(t.params.items())) for t in trials]
    assert len(set(points)) == len(points)
    by_worker = {w: [t for t in trials if t.user_attrs['worker'] == w] for w in (0, 1)}
    # both processes ran trials of it
    assert by_worker[0] and by_worker[1], {w: len(v) for w, v in by_worker.items()}
    costs = [t.user_attrs['cost'] for t in trials
             if t.user_attrs['verdict'] == 'feasible' and t.user_attrs['cost'] is not None]
    best_of_all = min(costs)
    for worker, summary in enumerate(summaries):
        own = [t.user_attrs['cost'] for t in by_worker[worker]
               if t.user_attrs['verdict'] == 'feasible']
        # each sees the other's trials: its best is at least as good as its own trials'
        assert summary['best']['cost'] <= min(own, default=math.inf)
        assert summary['best']['cost'] >= best_of_all
    # the process that finished last saw every trial and names the best of all
    last = max(summaries, key=lambda s: s['trials'])
    assert last['trials'] == len(trials)
    assert last['best']['cost'] == best_of_all
    config = T.TuneConfig('cglp-gfore', stage='nominal', duration=1.0, seeds=(0,),
                          heldout_seeds=(1000,))
    joined = T.run_study(config, total, storage=storage, study_name=name, batch=2, worker=2)
    assert joined.new_trials == 0 and len(joined.evaluations) == len(trials)
    assert joined.best.cost == best_of_all


def test_stale_trials_are_failed_and_a_live_worker_number_is_refused(tmp_path):
    storage = f'sqlite:///{tmp_path / "study.db"}'
    config = T.TuneConfig('cglp-gfore', stage='nominal', duration=0.5, seeds=(0,),
                          heldout_seeds=(1000,))
    study = T.open_study(storage, 'st', config, seed=0)
    dead = study.ask()
    dead.set_user_attr('worker', 0)
    dead.set_user_attr('token', 'pc1:1:0')
    dead.set_user_attr('heartbeat', time.time() - 10 * T.STALE_AFTER_S)
    live = study.ask()
    live.set_user_attr('worker', 1)
    live.set_user_attr('token', 'pc2:2:0')
    live.set_user_attr('heartbeat', time.time())
    # worker 1 is alive on this study: a second worker 1 refuses (and leaves it alone)
    with pytest.raises(ParameterError, match='worker 1 is already running'):
        T.run_study(config, 1, storage=storage, study_name='st', worker=1)
    states = {t.number: t.state.name for t in study.get_trials(deepcopy=False)}
    assert states[dead.number] == 'FAIL' and states[live.number] == 'RUNNING'
