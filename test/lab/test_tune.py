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
cglp tune (issue 16): the tuner beats the gamma sweep, design files round-trip, bad input.

Budgets are small (0.5 s experiments, two noise seeds, 40 trials) so the file
stays well under a minute; every assertion is deterministic by seed.
"""
from __future__ import annotations

import json
import math

from cglp_core.design import design_same_bandwidth
from cglp_core.design_file import (
    design_to_json,
    load_design_file,
    save_design_file,
    SCHEMA_VERSION,
)
from cglp_core.errors import InputError, ParameterError
from cglp_core.sim.experiment import ExperimentConfig
from cglp_ros.cli import main
from cglp_ros.lab import tune as T
from cglp_ros.lab.experiments import run_experiment
import numpy as np
import pytest

pytest.importorskip('optuna')   # cglp_ros.lab.tune imports it only when it tunes

pytestmark = [pytest.mark.timeout(300), pytest.mark.slow]

CONFIG = T.TuneConfig('cglp-gfore', stage='nominal', duration=0.5, seeds=(0, 1),
                      heldout_seeds=(1000, 1001, 1002))
TRIALS = 40


@pytest.fixture(scope='module')
def study():
    """40 trials on the nominal stage, seed 0, two workers."""
    return T.run_study(CONFIG, TRIALS, seed=0, workers=2)


@pytest.fixture(scope='module')
def sweep():
    return T.sweep_evaluations(T.Evaluator(CONFIG))


def test_the_tuned_design_beats_the_sweep_on_held_out_seeds(study, sweep):
    best, best_sweep = study.best, T.sweep_best(sweep)
    assert len(study.evaluations) == TRIALS and best is not None and best_sweep is not None
    tuned = T.reevaluate(CONFIG, best.params, CONFIG.stage, CONFIG.heldout_seeds)
    seed_best = T.reevaluate(CONFIG, best_sweep.params, CONFIG.stage, CONFIG.heldout_seeds)
    assert tuned.feasible and seed_best.feasible
    assert tuned.cost <= seed_best.cost, (tuned.params, tuned.cost, seed_best.cost)
    # the seed's design is one of the sweep's points: gamma on the grid, wr = wc, wf = 10 wc
    assert best_sweep.params['wr_ratio'] == 1.0 and best_sweep.params['wf_over_wr'] == 10.0


def test_a_study_is_reproducible_by_seed_whatever_the_workers(study):
    again = T.run_study(CONFIG, 8, seed=0, workers=1)
    first = [(e.params, e.verdict, e.cost) for e in study.evaluations[:8]]
    assert [(e.params, e.verdict, e.cost) for e in again.evaluations] == first
    other = T.run_study(CONFIG, 4, seed=1, workers=1)
    assert [e.params for e in other.evaluations] != [p for p, _, _ in first[:4]]


def test_constraint_violations_are_never_reported_as_best(study):
    best = study.best
    assert best.feasible and best.stability in ('certified', 'not_certified')
    verdicts = {e.verdict for e in study.evaluations}
    assert 'pm_below_reference' in verdicts            # the search does hit the constraints
    for e in study.evaluations:
        assert e.verdict in T.VERDICTS
        if math.isfinite(e.cost) and e.cost < best.cost:
            assert not e.feasible, e
    # a violating trial with the lowest cost of all is still not the best
    cheat = T.Evaluation(params={'gamma': 0.0}, verdict='not_robust', cost=best.cost / 2,
                         number=999)
    assert T.best_feasible(study.evaluations + [cheat]) is best
    assert T.best_feasible([cheat]) is None
    assert all(e.feasible for e in T.pareto_front(study.evaluations + [cheat]))


def test_the_prescreen_skips_simulations_and_says_what_it_saved():
    config = T.TuneConfig('cglp-gfore', stage='nominal', duration=0.5, seeds=(0,),
                          heldout_seeds=(1000,), prescreen=1.05)
    result = T.run_study(config, 16, seed=0)
    skipped = [e for e in result.evaluations if e.verdict == 'prescreened']
    assert skipped and all(e.runs == 0 and 'simulate' not in e.seconds for e in skipped)
    best = result.best
    for e in skipped:     # skipped because the prediction was worse than the best's then
        assert e.predicted_cost > 1.05 * min(
            o.predicted_cost for o in result.evaluations
            if o.feasible and o.number < e.number)
    savings = T.prescreen_savings(result.evaluations)
    assert savings['skipped'] == len(skipped)
    # at least the tracking and the precision run of each (more where H_beta cannot certify)
    assert savings['runs_avoided'] >= 2 * len(skipped)
    assert best.feasible


def test_a_not_certified_design_must_survive_the_robustness_set():
    labels = [label for label, _ in T.robustness_set('spyder')]
    assert labels == ['gain -10 %', 'gain +10 %', 'mode -20 %', 'mode +20 %',
                      'delay +1 sample']
    assert [label for label, _ in T.robustness_set('nominal')] == [
        'gain -10 %', 'gain +10 %', 'delay +1 sample']       # no second mode to move
    base = T.stage_variant('nominal', 10e3)
    stiffer = T.stage_variant('nominal', 10e3, gain=1.1)
    assert stiffer.holding_command(1e-4) == pytest.approx(base.holding_command(1e-4) / 1.1)
    u = np.full(50, 0.1)
    # 50 ZOH steps with the input gain scaled: 4 eps a step (measured 3 eps in all)
    assert np.allclose(stiffer.run(u), 1.1 * base.run(u), rtol=200 * np.finfo(float).eps, atol=0)
    # CgLp-GSORE at gamma 0.3 is not certified: it must also survive the robustness set
    ev = T.Evaluator(T.TuneConfig('cglp-gsore', stage='nominal', duration=0.5, seeds=(0,),
                                  heldout_seeds=(1000,), prescreen=0)).evaluate(
        {'gamma': 0.3, 'wr_ratio': 1.0, 'wf_over_wr': 10.0, 'beta': 1.0, 'scale_rule': 'margin'})
    assert ev.stability == 'not_certified'
    assert 'robust' in ev.checks and ev.runs == 2 + 2 * 3


def test_a_study_resumes_from_its_storage(tmp_path):
    url = f'sqlite:///{tmp_path / "study.db"}'
    first = T.run_study(CONFIG, 4, seed=3, storage=url)
    resumed = T.run_study(CONFIG, 8, seed=3, storage=url)
    assert first.new_trials == 4 and resumed.new_trials == 4
    assert [e.number for e in resumed.evaluations] == list(range(8))
    assert [e.params for e in resumed.evaluations[:4]] == [e.params for e in first.evaluations]
    with pytest.raises(ParameterError, match='other settings'):
        T.run_study(T.TuneConfig('cglp-gfore', stage='nominal', duration=0.5, seeds=(0, 1),
                                 heldout_seeds=(1000,), weights=(2.0, 1.0)), 9, seed=3,
                    storage=url, study_name=first.study_name)


def test_outputs_and_the_design_file_round_trip_through_the_controller_node(
        study, sweep, tmp_path, ros_domain_id):
    pytest.importorskip('rclpy')
    from cglp_ros.bringup import run_lockstep
    summary = T.write_outputs(tmp_path, CONFIG, study, sweep, {})
    for name in ('best_design.json', 'pareto.png', 'pareto.md', 'convergence.png',
                 'trials.md', 'comparison.md', 'summary.json'):
        assert (tmp_path / name).is_file(), name
    assert summary['best']['number'] == study.best.number
    path = tmp_path / 'best_design.json'
    design = load_design_file(path, 'cglp-gfore')
    assert design.wr_ratio == study.best.design['wr_ratio']
    offline = run_experiment(design, ExperimentConfig('precision', duration=0.5,
                                                      stage='nominal'))
    ros = run_lockstep('cglp-gfore', design.gamma, 'precision', 0.5, stage='nominal',
                       params={'controller.design_file': str(path)}, domain_id=ros_domain_id)
    assert ros.samples == offline.samples == 5000
    np.testing.assert_array_equal(ros.u, offline.u)        # the same command sequence
    # ... which the node's own design from gamma (wr = wc, wf = 10 wc) would not give
    plain = run_experiment(design_same_bandwidth('cglp-gfore', design.gamma),
                           ExperimentConfig('precision', duration=0.5, stage='nominal'))
    assert not np.array_equal(plain.u, offline.u)


def test_design_files_of_another_element_or_schema_version_are_refused(tmp_path):
    design = design_same_bandwidth('cglp-gsore', 0.3, beta=0.7, wr_ratio=0.5, wf_ratio=6.0,
                                   scale_rule='margin')
    path = save_design_file(design, tmp_path / 'd.json')
    loaded = load_design_file(path, 'cglp-gsore')
    assert loaded == design and loaded.controller is not None
    with pytest.raises(InputError, match='a design of cglp-gsore, not of cglp-gfore'):
        load_design_file(path, 'cglp-gfore')
    newer = design_to_json(design) | {'schema_version': SCHEMA_VERSION + 1}
    (tmp_path / 'v2.json').write_text(json.dumps(newer))
    with pytest.raises(InputError, match='schema_version 2 is not supported'):
        load_design_file(tmp_path / 'v2.json')
    (tmp_path / 'other.json').write_text(json.dumps({'schema': 'something else'}))
    with pytest.raises(InputError, match='not a cglp design file'):
        load_design_file(tmp_path / 'other.json')


def _one_line_error(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


@pytest.mark.parametrize('argv, flag', [
    (['--gamma-range', '0.5', '0.5'], '--gamma-range'),
    (['--wr-range', '2', '1'], '--wr-range'),
    (['--wf-range', '5', '5'], '--wf-range'),
    (['--beta-range', '2', '0.5'], '--beta-range'),
    (['--gamma-range', '-0.5', '0.5'], '--gamma-range'),
    (['--weights', '0', '1'], '--weights'),
    (['--weights', '1', '-1'], '--weights'),
    (['--trials', '0'], '--trials'),
    (['--storage', 'postgresql://cglp@nohost.invalid/db'], '--storage'),
    (['--storage', 'sqlite:////no/such/dir/study.db'], '--storage'),
    (['--storage', 'study.db'], '--storage'),
])
def test_bad_tune_input_is_one_line_naming_the_flag(capsys, tmp_path, argv, flag):
    err = _one_line_error(capsys, ['tune', 'cglp-gfore', '--out', str(tmp_path)] + argv)
    assert flag in err


def test_the_cli_reads_design_files_and_refuses_other_elements(capsys, tmp_path):
    design = design_same_bandwidth('cglp-gfore', 0.25, wr_ratio=0.6, wf_ratio=9.0)
    path = str(save_design_file(design, tmp_path / 'd.json'))
    assert main(['simulate', 'cglp-gfore', '--design-file', path, '--test', 'precision',
                 '--duration', '0.5', '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    res = run_experiment(design, ExperimentConfig('precision', duration=0.5))
    assert out['e_rms_nm'] == res.e_rms_nm
    assert main(['design', '--design-file', path, '--json']) == 0
    assert json.loads(capsys.readouterr().out) == design.to_dict()
    err = _one_line_error(capsys, ['simulate', 'cglp-gsore', '--design-file', path, '--test',
                                   'tracking'])
    assert 'not of cglp-gsore' in err and path in err


def test_cglp_tune_writes_its_outputs(capsys, tmp_path):
    argv = ['tune', 'cglp-gfore', '--stage', 'nominal', '--trials', '4', '--duration', '0.5',
            '--noise-seeds', '1', '--heldout-seeds', '1', '--out', str(tmp_path), '--no-ros',
            '--json']
    assert main(argv) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary['trials'] == 4 and '[4/4]' in captured.err          # progress per trial
    assert set(summary['checks']) == {'tuning seeds', 'held-out seeds',
                                      'spyder stage, held-out seeds'}
    assert load_design_file(summary['files']['design'], 'cglp-gfore')
    assert (tmp_path / 'study.db').is_file()
    assert main(argv) == 0                                              # resumes: nothing left
    assert '/4] #' not in capsys.readouterr().err


def test_an_experiment_plan_runs_the_design_file_beside_the_linear_pid(tmp_path):
    from cglp_ros.lab.experiment import design_all, ExperimentPlan
    design = design_same_bandwidth('cglp-gfore', 0.25, wr_ratio=0.6, wf_ratio=9.0)
    path = str(save_design_file(design, tmp_path / 'd.json'))
    plan = ExperimentPlan(design_file=path, stage='nominal')
    assert plan.controllers == [('linear', 1.0), ('cglp-gfore', 0.25)]
    assert plan.config()['design_file'] == path
    designs, rows, _, _ = design_all(plan)
    assert designs[1] == design and rows[1]['verdict'] in ('certified', 'not_certified')


def test_ctrl_c_inside_a_storage_call_is_held_until_the_call_ends(tmp_path, monkeypatch):
    """
    SIGINT while the study's sqlite storage is being written: the call ends, then the run.

    Raised inside the database call, it surfaced as sqlite's "database is locked"
    (a traceback, seen in CI) instead of an interrupted, stored study.
    """
    import os
    import signal
    real = T._fail_stale
    calls = {'n': 0}

    def interrupting(study, *args):
        calls['n'] += 1
        if calls['n'] == 3:                       # the second trial's stale check
            os.kill(os.getpid(), signal.SIGINT)   # delivered in the middle of the call
            real(study, *args)
            calls['ended'] = True                 # the call still ran to its end
            return None
        return real(study, *args)
    monkeypatch.setattr(T, '_fail_stale', interrupting)
    config = T.TuneConfig('cglp-gfore', stage='nominal', duration=0.5, seeds=(0,),
                          heldout_seeds=(1,))
    url = f'sqlite:///{tmp_path / "study.db"}'
    result = T.run_study(config, 10, seed=0, storage=url, batch=1, workers=1)
    assert calls.get('ended') and result.interrupted and not result.interrupted_again
    assert result.new_trials == 1 and len(result.evaluations) == 1    # the first, stored
    import optuna
    study = optuna.load_study(study_name=result.study_name, storage=url)
    states = [t.state.name for t in study.get_trials()]
    assert states == ['COMPLETE', 'FAIL'], states                        # the asked one failed
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
