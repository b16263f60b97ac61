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


"""``cglp stability`` prints theta_N beside H_beta, on the model and on FRF data."""
from __future__ import annotations

import json

from cglp_core.model.frf_data import FRFData
from cglp_core.model.plant import stage_model
from cglp_ros.cli import main
from cglp_ros.lab.identify import identify
import numpy as np
import pytest
from stage_sim.physics import make_stage

pytestmark = pytest.mark.timeout(300)


def _json(capsys, *argv):
    assert main(['stability', *argv, '--json']) == 0
    return json.loads(capsys.readouterr().out)


def test_on_the_model_the_default_design_gives_spec_checked_figure(capsys):
    out = _json(capsys, 'cglp-gfore', '--gamma', '0.4')
    assert out['verdict'] == 'certified'                      # H_beta, as before
    theta = out['theta_n']
    assert theta['applicable'] and theta['certified']
    # the grid the refinement keeps is SPEC's 0.1 Hz one: SPEC's two decimals
    assert theta['min_deg'] == pytest.approx(-6.82, abs=0.005)
    assert theta['max_deg'] == pytest.approx(157.37, abs=0.005)
    assert theta['spread_deg'] == pytest.approx(theta['max_deg'] - theta['min_deg'])
    assert theta['band'] == {'f_min_hz': pytest.approx(0.1), 'f_max_hz': 5000.0,
                             'source': 'model'}
    assert '0.1 Hz steps' in theta['grid'] and theta['grid_check']['converged']
    curve = theta['curve']
    assert 100 < len(curve) < 1000 and set(curve[0]) == {'freq_hz', 'theta_deg'}
    assert min(p['theta_deg'] for p in curve) == theta['min_deg']   # extremes kept
    assert max(p['theta_deg'] for p in curve) == theta['max_deg']


def test_second_order_element_is_not_applicable(capsys):
    theta = _json(capsys, 'cglp-gsore', '--gamma', '0.4')['theta_n']
    assert theta['applicable'] is False and theta['verdict'] == 'not_applicable'
    assert theta['certified'] is None and 'first-order' in theta['reason']
    assert main(['stability', 'cglp-gsore', '--gamma', '0.4']) == 0
    assert 'theta_N: not applicable' in capsys.readouterr().out


def test_on_an_identified_frf_the_measured_band_only(tmp_path, capsys):
    frf = identify(make_stage('nominal', 10e3), 'multisine', amplitude=1.0, duration=4.0)
    path = tmp_path / 'identified.csv'
    frf.to_csv(path)
    out = _json(capsys, 'cglp-gfore', '--gamma', '0.4', '--plant-frf', str(path))
    assert out['verdict'] == 'not_tested'                     # H_beta needs a state space
    theta = out['theta_n']
    assert theta['band']['source'] == 'frf' and theta['certified']
    assert theta['band']['f_min_hz'] == pytest.approx(frf.freq_hz[0])
    assert theta['band']['f_max_hz'] == pytest.approx(frf.freq_hz[-1])
    assert any('measured band' in n for n in theta['notes'])
    # a 1 Hz resolution is fewer than 20 points per decade below 9 Hz: named
    assert any('too coarse' in n and '1-9 Hz' in n for n in theta['notes']), theta['notes']
    # on the measured frequencies, close to the model's: the identified FRF is the ZOH plant
    model = _json(capsys, 'cglp-gfore', '--gamma', '0.4')['theta_n']
    assert abs(theta['min_deg'] - model['min_deg']) < 1.0
    assert abs(theta['max_deg'] - model['max_deg']) < 2.0
    assert main(['stability', 'cglp-gfore', '--gamma', '0.4', '--plant-frf', str(path)]) == 0
    text = capsys.readouterr().out
    assert 'theta_N: certified' in text and 'note: the FRF data are too coarse' in text


def test_a_coarse_frf_is_a_note_naming_the_band_not_a_silent_pass(tmp_path, capsys):
    f = np.concatenate([np.geomspace(1.0, 300.0, 300), np.geomspace(300.0, 4000.0, 5)[1:]])
    path = tmp_path / 'coarse.csv'
    FRFData.from_model(stage_model(), 2 * np.pi * f).to_csv(path)
    theta = _json(capsys, 'cglp-gfore', '--gamma', '0.4', '--plant-frf', str(path))['theta_n']
    assert any('too coarse' in n and '300-4000 Hz' in n for n in theta['notes']), theta['notes']
