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

"""The reset-variant study: its figures are the simulator's, combined as documented."""
from __future__ import annotations

import math
import sys

from cglp_core.design import design_from_params
from cglp_core.sim.experiment import ExperimentConfig
from cglp_ros.lab.experiments import run_experiment
from cglp_ros.lab.reset_study import recommendation, run_reset_study, write_study
import pytest

VARIANTS = (('zero crossing', {}), ('rho 0.5 ms', {'reset_min_interval': 5e-4}),
            ('band 1 count', {'reset_band': 1e-7}))


@pytest.fixture(scope='module')
def rows():
    return run_reset_study(elements=('cglp-gfore',), gammas=(0.4,), variants=VARIANTS,
                           saturations=(None,), duration=0.3, seeds=(0, 1))


def test_rows_are_the_simulators_runs_combined_over_seeds(rows):
    assert [r['variant'] for r in rows] == [v[0] for v in VARIANTS]
    design = design_from_params('cglp-gfore', 0.4)
    for row, (_, opts) in zip(rows, VARIANTS):
        tracking = run_experiment(design, ExperimentConfig(test='tracking', duration=0.3,
                                                           stage='spyder', **opts))
        assert row['tracking']['e_rms_nm'] == tracking.e_rms_nm
        assert row['tracking']['resets'] == tracking.reset_count
        runs = [run_experiment(design, ExperimentConfig(test='precision', duration=0.3,
                                                        stage='spyder', seed=s, **opts))
                for s in (0, 1)]
        # the study pools the seeds' RMS as this does (two squares, a sum, a halving
        # and a sqrt): <= 3 eps a side in any order, 8 eps (measured 0: the same order)
        assert row['precision']['e_rms_nm'] == pytest.approx(
            math.sqrt((runs[0].e_rms_nm ** 2 + runs[1].e_rms_nm ** 2) / 2),
            rel=8 * sys.float_info.epsilon)
        assert row['precision']['e_max_nm'] == max(r.e_max_nm for r in runs)
        assert row['precision']['resets'] == (runs[0].reset_count + runs[1].reset_count) / 2
    # the regularisation thins the resets; the study reports it, the kernel tests explain it
    assert rows[1]['precision']['resets'] < rows[0]['precision']['resets'] / 2


def test_study_files_and_recommendation(rows, tmp_path):
    paths = write_study(tmp_path, rows, 'cglp study-reset --duration 0.3')
    text = paths['markdown'].read_text()
    assert paths['plot'].stat().st_size > 0 and paths['json'].exists()
    assert 'cglp study-reset --duration 0.3' in text and '| rho 0.5 ms |' in text
    base, rho = rows[0]['tracking']['e_rms_nm'], rows[1]['tracking']['e_rms_nm']
    assert f'{rho:.0f} ({100 * (rho / base - 1):+.0f} %)' in text
    advice = recommendation(rows)
    assert '`reset_band` at 0' in advice and '`reset_min_interval` = 0.5 ms' in advice


def test_study_command_bad_input_is_one_line(capsys):
    from cglp_ros.cli import main
    assert main(['study-reset', '--duration', '-1']) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and '--duration' in err


def test_experiment_plan_carries_the_variant_to_the_runs_and_the_report(tmp_path):
    """run_plan hands the variant to every run as controller parameters; the report says it."""
    import json

    from cglp_ros.lab.experiment import ExperimentInterrupted, ExperimentPlan, run_plan
    from cglp_ros.lab.report import reset_rule_text
    plan = ExperimentPlan(controllers=[('cglp-gfore', 0.4)], tests=('precision',),
                          duration=0.3, reset_band=2e-7, reset_min_interval=5e-4)
    seen = []

    def runner(element, gamma, test, duration, stage, params=None, **kwargs):
        seen.append(params)
        raise KeyboardInterrupt        # the parameters are all this test needs

    with open(tmp_path / 'log', 'w') as log, pytest.raises(ExperimentInterrupted):
        run_plan(plan, tmp_path, runner, progress_stream=log)
    config = json.loads((tmp_path / 'results.json').read_text())['config']
    assert config['reset_band'] == 2e-7 and config['reset_filter_hz'] == 0.0
    assert seen and seen[0]['controller.reset_band'] == 2e-7
    assert seen[0]['controller.reset_min_interval'] == 5e-4
    assert 'controller.reset_filter_hz' not in seen[0]          # 0: left at the default
    text = reset_rule_text(plan.config())
    assert 'reset band 200 nm' in text and '0.5 ms' in text
    assert reset_rule_text(ExperimentPlan().config()).startswith('zero crossings')
