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

"""``cglp predict --plant-frf``: the closed-loop harmonics on FRF data are the model's."""
from __future__ import annotations

import json

from cglp_core.model.frf_data import FRFData
from cglp_core.model.plant import stage_model
from cglp_ros.cli import main
import numpy as np
import pytest

FREQS = ['3.7', '20', '100', '300']


@pytest.fixture(scope='module')
def model_csv(tmp_path_factory):
    """Sample the stage model densely (0.01 Hz - 1 MHz): every harmonic lies in the data."""
    path = tmp_path_factory.mktemp('frf') / 'model.csv'
    w = 2 * np.pi * np.geomspace(0.01, 1e6, 8001)
    FRFData.from_model(stage_model(), w, source='stage model').to_csv(path)
    return path


def _predict(capsys, *extra):
    assert main(['predict', 'cglp-gfore', '--gamma', '0.5', '--freq-hz', *FREQS, '--json',
                 *extra]) == 0
    return json.loads(capsys.readouterr().out)


def test_predict_on_the_model_as_frf_equals_predict_on_the_model(model_csv, capsys):
    on_model = _predict(capsys)
    on_frf = _predict(capsys, '--plant-frf', str(model_csv))
    assert len(on_model) == len(on_frf) == len(FREQS)
    for m, f in zip(on_model, on_frf):
        assert f['n_harmonics'] == m['n_harmonics']
        for key in ('s1_abs', 's_inf', 's_linear_abs'):
            assert f[key] == pytest.approx(m[key], rel=1e-4), key
        assert f['s1_phase_deg'] == pytest.approx(m['s1_phase_deg'], abs=1e-2)
        assert f['sigma2'] == pytest.approx(m['sigma2'], rel=1e-3, abs=1e-7)


def test_predict_on_frf_refuses_validate_and_bad_files(model_csv, tmp_path, capsys):
    assert main(['predict', 'ri', '--gamma', '0.5', '--freq-hz', '10', '--validate',
                 '--plant-frf', str(model_csv)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and '--validate' in err and '--plant-frf' in err
    bad = tmp_path / 'bad.csv'
    bad.write_text('freq_hz,re,im\n1,1,0\n')
    assert main(['predict', 'ri', '--gamma', '0.5', '--freq-hz', '10',
                 '--plant-frf', str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(bad) in err


def test_predict_notes_harmonics_above_the_data(capsys, tmp_path):
    path = tmp_path / 'short.csv'
    w = 2 * np.pi * np.geomspace(0.1, 1000.0, 400)
    FRFData.from_model(stage_model(), w).to_csv(path)
    assert main(['predict', 'cglp-gfore', '--gamma', '0.5', '--freq-hz', '100',
                 '--plant-frf', str(path)]) == 0
    out = capsys.readouterr().out
    assert 'the highest harmonic used' in out and 'extrapolated' in out
