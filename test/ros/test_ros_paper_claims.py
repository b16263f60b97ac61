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
The paper's claims over ROS: a quick lockstep experiment on the spyder preset.

The same checks as ``test_paper_claims.py``, but through the nodes, the bags and
the analysis that ``bash scripts/main.sh`` runs; and the saturation study that
reproduces the +/-10 V limit cycles of CgLp-GSORE.
"""
from __future__ import annotations

import json

from cglp_ros.cli import main
import pytest

pytestmark = pytest.mark.slow

DURATION = 0.6


def _experiment(tmp_path_factory, name, *flags):
    import os

    from conftest import next_domain_id
    os.environ['ROS_DOMAIN_ID'] = str(next_domain_id())
    out = tmp_path_factory.mktemp(name)
    assert main(['experiment', '--stage', 'spyder', '--duration', str(DURATION), '--out',
                 str(out), *flags]) == 0
    return out, json.loads((out / 'results.json').read_text())


@pytest.fixture(scope='module')
def quick(tmp_path_factory):
    return _experiment(tmp_path_factory, 'quick', '--quick')


def _ratios(results, test):
    runs = {(r['element'], r['gamma']): r for r in results['runs'] if r['test'] == test}
    base = runs[('linear', 1.0)]['e_rms_nm']
    return {k: r['e_rms_nm'] / base for k, r in runs.items() if not r['diverged']}


def test_quick_lockstep_run_shows_the_paper_claims(quick):
    _, results = quick
    assert results['config']['amplifier_limit_v'] == 60.0
    assert results['config']['scale_rule'] == 'paper'
    tracking, precision = _ratios(results, 'tracking'), _ratios(results, 'precision')
    assert len(tracking) == len(precision) == 1 + 3 * 3   # nothing diverged
    for (element, gamma), ratio in tracking.items():
        if element.startswith('cglp'):
            assert ratio < 1.0 and precision[(element, gamma)] < 1.0, (element, gamma)
        if element == 'ri' and gamma <= 0.4:
            assert ratio > 1.0, (element, gamma)
    for run in results['runs']:
        assert run['saturated_pct'] == 0.0 and run['peak_u_v'] < 60.0, run
        assert not run['limit_cycle']


def test_quick_lockstep_run_equals_the_offline_simulator_on_spyder(quick):
    from cglp_core.design import design_same_bandwidth, reference_design
    from cglp_core.sim.experiment import ExperimentConfig
    from cglp_ros.lab.experiments import run_experiment
    _, results = quick
    ref = reference_design()
    for run in results['runs']:
        design = ref if run['element'] == 'linear' else design_same_bandwidth(
            run['element'], run['gamma'], ref)
        offline = run_experiment(design, ExperimentConfig(run['test'], duration=DURATION,
                                                          stage='spyder'))
        # lockstep: the nodes step the offline kernels on the same samples, and the bag
        # keeps exact doubles, so the metrics of this run equal offline's bit for bit
        assert run['e_rms_nm'] == offline.e_rms_nm
        assert run['peak_u_v'] == offline.peak_u


def test_report_states_the_rule_and_the_limit(quick):
    out, _ = quick
    report = (out / 'report.md').read_text()
    assert 'Amplifier limit: +/-60 V' in report
    assert "the paper's rule" in report
    assert 'peak \\|u\\| [V]' in report
    assert 'Saturation study' not in report


def test_saturation_study_reproduces_the_10_volt_limit_cycles(tmp_path_factory):
    out, results = _experiment(tmp_path_factory, 'saturation', '--saturation', '10',
                               '--elements', 'cglp-gsore', 'cglp-gfore', '--gammas', '0.4',
                               '--tests', 'precision')
    assert results['config']['amplifier_limit_v'] == 10.0
    runs = {(r['element'], r['gamma']): r for r in results['runs']}
    gsore, gfore = runs[('cglp-gsore', 0.4)], runs[('cglp-gfore', 0.4)]
    assert gsore['limit_cycle'] and gsore['saturated_after_settling_pct'] > 10.0
    assert gsore['e_rms_nm'] > 20 * gsore['unlimited_e_rms_nm']
    assert not gfore['limit_cycle'] and not runs[('linear', 1.0)]['limit_cycle']
    report = (out / 'report.md').read_text()
    assert '## Saturation study: amplifier limit +/-10 V' in report
    assert '| CgLp-GSORE | 0.4 | precision | limit cycle |' in report
    assert (out / 'saturation_worst.png').read_bytes()[:4] == b'\x89PNG'
