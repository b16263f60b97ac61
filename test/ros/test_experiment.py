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

"""``cglp experiment`` end to end: ROS lockstep runs, bags, results.json, report, --from."""
from __future__ import annotations

import json
import math

from cglp_ros.cli import main
import pytest

pytestmark = pytest.mark.slow

DURATION = 0.5


@pytest.fixture(scope='module')
def experiment_dir(tmp_path_factory):
    import os

    from conftest import next_domain_id
    os.environ['ROS_DOMAIN_ID'] = str(next_domain_id())
    out = tmp_path_factory.mktemp('experiment')
    assert main(['experiment', '--quick', '--stage', 'nominal', '--elements', 'cglp-gfore',
                 'cglp-gsore', '--duration', str(DURATION), '--out', str(out)]) == 0
    return out


def test_results_match_the_offline_simulator(experiment_dir):
    from cglp_core.design import design_same_bandwidth, reference_design
    from cglp_core.sim.experiment import ExperimentConfig
    from cglp_ros.lab.experiments import run_experiment
    results = json.loads((experiment_dir / 'results.json').read_text())
    assert len(results['designs']) == 1 + 2 * 3
    assert len(results['runs']) == 2 * len(results['designs'])
    ref = reference_design()
    for run in results['runs']:
        design = ref if run['element'] == 'linear' else design_same_bandwidth(
            run['element'], run['gamma'], ref)
        offline = run_experiment(design, ExperimentConfig(run['test'], duration=DURATION,
                                                          stage='nominal', seed=0))
        assert run['diverged'] == offline.diverged
        assert run['samples'] == offline.samples
        if not offline.diverged:
            assert run['e_rms_nm'] == pytest.approx(offline.e_rms_nm, rel=1e-9, abs=1e-9)
            assert run['e_max_nm'] == pytest.approx(offline.e_max_nm, rel=1e-9, abs=1e-9)
        assert (experiment_dir / run['bag']).is_dir()


def test_report_has_the_tables_and_plots(experiment_dir):
    report = (experiment_dir / 'report.md').read_text()
    for heading in ('## Designs', '## Performance', '## DF predictions'):
        assert heading in report
    results = json.loads((experiment_dir / 'results.json').read_text())
    for d in results['designs']:
        assert d['verdict'] in ('certified', 'not_certified', 'base_unstable')
        assert math.isfinite(d['predictions']['g_pre_db'])
    for png in ('tracking_error.png', 'error_spectra.png', 'performance_vs_gamma.png',
                'open_loops_bode.png'):
        assert (experiment_dir / png).read_bytes()[:4] == b'\x89PNG'
        assert f']({png})' in report


def test_from_reanalyses_the_bags_without_running(experiment_dir, capsys):
    before = json.loads((experiment_dir / 'results.json').read_text())
    (experiment_dir / 'report.md').unlink()
    assert main(['experiment', '--from', str(experiment_dir)]) == 0
    after = json.loads((experiment_dir / 'results.json').read_text())
    assert [r['e_rms_nm'] for r in after['runs']] == [r['e_rms_nm'] for r in before['runs']]
    assert (experiment_dir / 'report.md').is_file()
    assert 'CgLp-GSORE' in capsys.readouterr().out


def test_from_a_directory_that_is_not_an_experiment(tmp_path, capsys):
    assert main(['experiment', '--from', str(tmp_path)]) == 2
    assert 'no results.json' in capsys.readouterr().err


def test_a_run_that_stopped_early_is_reported_diverged(tmp_path):
    """
    A diverged run can end inside the settling window; it must not break the analysis.

    Divergence is what the controller reports on /diagnostics, not a short record.
    """
    from cglp_ros.bag import write_signal_bag
    from cglp_ros.lab.experiment import analyze_run_dir, ExperimentPlan
    import numpy as np
    fs, n_full, n_short = 10e3, 5000, 600
    plan = ExperimentPlan(gammas=(0.4,), elements=('cglp-gfore',), tests=('precision',),
                          duration=n_full / fs)
    results = {'config': plan.config() | {'f_low_hz': 3.7},
               'designs': [], 'runs': []}
    from cglp_ros.lab.experiment import design_all
    _, results['designs'], _, _ = design_all(plan)
    for (element, gamma), n in zip(plan.controllers, (n_full, n_short)):
        name = f'{element}_{gamma}'
        stamps = (np.arange(n) * 1e9 / fs).astype(np.int64)
        e = np.random.default_rng(3).normal(0, 1e-7, n)
        diverged = n < n_full
        name_c = '/controller: control loop'
        diagnostics = [(stamps[-1], [(2, name_c, 'diverged at t = 0.06 s')])] \
            if diverged else [(stamps[-1], [(0, name_c, 'running')])]
        write_signal_bag(tmp_path / 'bags' / name,
                         {'/cglp/error': (stamps, e), '/cglp/command': (stamps, 0 * e)},
                         command_topic='/cglp/command', diagnostics=diagnostics)
        results['runs'].append({'element': element, 'gamma': gamma, 'test': 'precision',
                                'bag': f'bags/{name}'})
    out = analyze_run_dir(tmp_path, results)
    full, short = out['runs']
    assert not full['diverged'] and full['e_rms_nm'] > 0
    assert short['diverged'] and short['e_rms_nm'] is None and short['samples'] == n_short
    assert short['missing_samples'] == n_full - n_short and full['missing_samples'] == 0
    assert 'diverged' in (tmp_path / 'report.md').read_text()


def _runner_interrupted_at(stop_at: int, calls: list):
    """Make a stand-in for run_lockstep that is stopped by Ctrl-C in its ``stop_at``-th run."""
    from types import SimpleNamespace

    def runner(element, gamma, test, duration, stage, bag_path, **kw):
        if len(calls) == stop_at:
            bag_path.mkdir(parents=True)         # the recorder had started this bag
            raise KeyboardInterrupt
        calls.append((element, gamma, test))
        return SimpleNamespace(samples=10, wall_s=1.0, controller_state='active')
    return runner


def test_ctrl_c_keeps_the_finished_runs_and_names_the_partial_one(tmp_path):
    from cglp_ros.lab.experiment import (
        ExperimentInterrupted,
        ExperimentPlan,
        interrupted_note,
        run_plan,
    )
    calls = []
    plan = ExperimentPlan(gammas=(0.8,), elements=('ri',), stage='nominal', duration=0.5)
    with pytest.raises(ExperimentInterrupted) as exc:
        run_plan(plan, tmp_path, _runner_interrupted_at(2, calls))
    assert (exc.value.finished, exc.value.planned) == (2, 4)
    results = json.loads((tmp_path / 'results.json').read_text())
    assert [(r['element'], r['test']) for r in results['runs']] == \
        [(e, t) for e, _, t in calls] == [('linear', 'tracking'), ('linear', 'precision')]
    assert results['interrupted'] == {'run': 'ri_g0.8_tracking', 'partial': True,
                                      'bag': 'bags/ri_g0.8_tracking', 'finished_runs': 2,
                                      'planned_runs': 4}
    # the cut bag is well formed; the marker is what makes `cglp analyze` call it partial
    note = interrupted_note(tmp_path / 'bags' / 'ri_g0.8_tracking')
    assert note and 'SIGINT after 2 of 4 runs' in note
    assert interrupted_note(tmp_path / 'bags' / 'linear_g1.0_tracking') is None


def test_ctrl_c_during_cglp_experiment_exits_130_with_one_line(tmp_path, monkeypatch, capsys):
    import cglp_ros.bringup as bringup
    monkeypatch.setattr(bringup, 'run_lockstep', _runner_interrupted_at(1, []))
    monkeypatch.setattr(bringup, 'quiet_node_logs', lambda: None)
    status = main(['experiment', '--elements', 'ri', '--gammas', '0.8', '--stage', 'nominal',
                   '--duration', '0.5', '--out', str(tmp_path)])
    assert status == 130
    last = capsys.readouterr().err.strip().splitlines()[-1]     # after the progress lines
    assert last.startswith('cglp experiment: interrupted during linear_g1.0_precision: 1 of 4 '
                           'runs finished') and 'Traceback' not in last
    assert json.loads((tmp_path / 'results.json').read_text())['interrupted']['finished_runs'] == 1
