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

"""FRF data as a design plant: interpolation, extrapolation, CSV, and the design on it."""
from __future__ import annotations

import json

from cglp_core import design as dz
from cglp_core.analysis.loop import plant_response
from cglp_core.model.frf_data import CSV_COLUMNS, FRFData, h1_estimate
from cglp_core.model.plant import stage_model
from cglp_ros.cli import main
import control
import numpy as np
import pytest
import scipy.signal

MODEL = stage_model()
NUM, DEN = [1.429e2], [175.9, 7738.0, 1.361e6]           # SPEC section 4, m/V
DENSE = 2 * np.pi * np.geomspace(0.1, 5e3, 2000)           # rad/s; ends below w_high
MODEL_FRF = FRFData.from_model(MODEL, DENSE)


def close(a, b, rel=0.005):
    return abs(a / b - 1.0) < rel


def test_reference_design_on_model_frf_reproduces_the_model_design():
    on_model = dz.reference_design(plant=MODEL)
    on_frf = dz.reference_design(plant=MODEL_FRF)
    assert close(on_frf.kp, on_model.kp) and on_frf.scale_a == on_model.scale_a
    assert on_frf.pm_deg == pytest.approx(on_model.pm_deg, abs=0.01)
    # G_pre at 10 kHz comes from the extrapolation (the data end at 5 kHz)
    assert on_frf.g_pre_db == pytest.approx(on_model.g_pre_db, abs=0.01)
    assert on_model.pm_deg == pytest.approx(44.61, abs=0.01)
    assert on_model.g_pre_db == pytest.approx(-90.95, abs=0.01)


@pytest.mark.parametrize('element,gamma', [('ri', 0.0), ('ri', 0.6), ('cglp-gfore', 0.0),
                                           ('cglp-gfore', 0.4), ('cglp-gsore', 0.2)])
def test_designs_on_model_frf_match_the_model_designs_to_half_a_percent(element, gamma):
    ref_m, ref_f = dz.reference_design(plant=MODEL), dz.reference_design(plant=MODEL_FRF)
    for procedure in (dz.design_same_bandwidth, dz.design_more_bandwidth):
        m = procedure(element, gamma, ref_m, MODEL)
        f = procedure(element, gamma, ref_f, MODEL_FRF)
        assert close(f.scale_a, m.scale_a), (procedure.__name__, f.scale_a, m.scale_a)
        assert close(f.kp, m.kp), (procedure.__name__, f.kp, m.kp)
        assert close(f.wc, m.wc), (procedure.__name__, f.wc, m.wc)


def test_python_control_frd_is_accepted_as_a_plant():
    frd = control.frd(MODEL, DENSE)
    assert close(dz.reference_design(plant=frd).kp, dz.reference_design(plant=MODEL).kp)


def test_log_log_interpolation_and_asymptote_are_exact_for_a_power_law():
    w = 2 * np.pi * np.geomspace(1.0, 1e3, 7)               # sparse: half a decade apart
    mass_line = 3e-3 / (1j * w) ** 2
    frf = FRFData(w, mass_line)
    between = 2 * np.pi * np.array([1.7, 55.0, 800.0, 5e3, 1e4])
    truth = 3e-3 / (1j * between) ** 2
    # exp of a straight line through logs up to |ln |H|| ~ 28: a few roundings of
    # those logs (measured 11 eps); linear instead of log-log interpolation is %-off
    log_size = np.max(np.abs(np.log(np.abs(truth))))
    np.testing.assert_allclose(frf.response_at(between), truth,
                               rtol=4 * np.finfo(float).eps * log_size)
    assert frf.high_asymptote.integrators == 2
    assert frf.extrapolated(between).tolist() == [False, False, False, True, True]
    note = frf.extrapolation_note({'G_pre': 2 * np.pi * 1e4, 'wc': 2 * np.pi * 100})
    assert 'G_pre at 10000 Hz' in note and '-40 dB/decade' in note and 'wc' not in note
    assert frf.extrapolation_note({'wc': 2 * np.pi * 100}) is None


def test_asymptote_keeps_the_mass_line_through_a_resonance_in_the_last_decade():
    # a lightly damped collocated mode at 2.5 kHz bends the last decade's slope
    s = control.tf('s')
    wm = 2 * np.pi * 2500
    mode = (s ** 2 / (0.8 * wm) ** 2 + 0.02 * s / wm + 1) / (s ** 2 / wm ** 2 + 0.04 * s / wm + 1)
    frf = FRFData.from_model(MODEL * mode, 2 * np.pi * np.geomspace(1, 4e3, 300))
    assert frf.high_asymptote.integrators == 2
    assert abs(frf.high_asymptote.fitted_slope_db_per_decade + 40) > 1   # bent, but rounded


def test_discrete_lti_plant_is_evaluated_on_the_unit_circle():
    fs = 10e3
    num, den, _ = scipy.signal.cont2discrete((NUM, DEN), 1 / fs, 'zoh')
    f = np.array([10.0, 300.0, 4000.0])
    _, truth = scipy.signal.freqz(num.ravel(), den, worN=f, fs=fs)
    np.testing.assert_allclose(plant_response(control.c2d(MODEL, 1 / fs), 2 * np.pi * f),
                               truth, rtol=1e-9)
    # above Nyquist a sampled response aliases (at fs it is the DC gain): refused, so a
    # design cannot read spurious crossovers or a G_pre of +23 dB from it
    with pytest.raises(ValueError, match='below its Nyquist frequency 5000 Hz'):
        plant_response(control.c2d(MODEL, 1 / fs), [dz.W_HIGH])
    # sampled below Nyquist it designs like the identified data: 1.8 deg of ZOH lag at wc
    zoh = FRFData.from_model(control.c2d(MODEL, 1 / fs), 2 * np.pi * np.geomspace(1, 4e3, 400))
    lag = dz.reference_design(plant=MODEL).pm_deg - dz.reference_design(plant=zoh).pm_deg
    assert lag == pytest.approx(np.degrees(np.pi * 100 / fs), abs=0.05)


def test_csv_round_trip_is_exact(tmp_path):
    path = tmp_path / 'frf.csv'
    coh = np.linspace(0.5, 1.0, len(MODEL_FRF))
    frf = FRFData(MODEL_FRF.omega, MODEL_FRF.response, coh)
    frf.to_csv(path)
    assert path.read_text().splitlines()[0] == ','.join(CSV_COLUMNS)
    back = FRFData.from_csv(path)
    np.testing.assert_array_equal(back.omega, frf.omega)
    np.testing.assert_array_equal(back.response, frf.response)
    np.testing.assert_array_equal(back.coherence, frf.coherence)


def _write(path, rows, header='freq_hz,re,im,coherence'):
    path.write_text(header + '\n' + '\n'.join(','.join(map(str, r)) for r in rows) + '\n')
    return path


GOOD = [(f, 1e-4 / (1 + f), -1e-6, 0.99) for f in np.geomspace(1, 4000, 60)]


@pytest.mark.parametrize('header,rows,problem', [
    ('freq_hz,re,coherence', GOOD, 'missing column(s) im'),
    (None, GOOD[:5] + [GOOD[3]] + GOOD[6:], 'non-monotonic'),
    (None, GOOD[:5] + [GOOD[4]] + GOOD[6:], 'duplicate frequency'),
    (None, GOOD[:7] + [(GOOD[7][0], 'nan', 0.0, 0.9)] + GOOD[8:], 'non-finite re'),
    (None, GOOD[:7] + [(GOOD[7][0], 1e-5, 'inf', 0.9)] + GOOD[8:], 'non-finite im'),
    (None, GOOD[:7] + [(GOOD[7][0], 'abc', 0.0, 0.9)] + GOOD[8:], 'is not a number'),
    (None, GOOD[:7] + [(GOOD[7][0], 1e-5, 0.0, 1.5)] + GOOD[8:], 'coherence must lie'),
])
def test_bad_csv_is_one_line_naming_the_file_and_the_problem(tmp_path, capsys, header, rows,
                                                             problem):
    path = _write(tmp_path / 'bad.csv', rows, header or 'freq_hz,re,im,coherence')
    with pytest.raises(ValueError, match=problem.replace('(', r'\(').replace(')', r'\)')):
        FRFData.from_csv(path)
    assert main(['design', 'linear', '--plant-frf', str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and problem in err, err


def test_bad_csv_rows_are_named_as_the_file_numbers_them(tmp_path):
    path = _write(tmp_path / 'bad.csv', GOOD[:5] + [GOOD[4]] + GOOD[6:])
    with pytest.raises(ValueError, match=r'at row 6 and row 7'):
        FRFData.from_csv(path)


def test_fewer_than_20_points_below_wc_is_refused(tmp_path, capsys):
    rows = [(f, 1e-4 / (1 + f), -1e-6, 0.99) for f in np.geomspace(50, 4000, 60)]
    path = _write(tmp_path / 'sparse.csv', rows)
    assert main(['design', 'linear', '--plant-frf', str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and 'below the crossover' in err


def test_low_coherence_at_wc_is_warned_about_naming_the_frequency(tmp_path, capsys):
    coh = np.where(np.abs(MODEL_FRF.freq_hz - 100) < 20, 0.5, 1.0)
    path = tmp_path / 'noisy.csv'
    FRFData(MODEL_FRF.omega, MODEL_FRF.response, coh).to_csv(path)
    assert main(['design', 'linear', '--plant-frf', str(path), '--json']) == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert 'warning' in cap.err and '100 Hz' in cap.err and '< 0.8' in cap.err
    assert out['plant']['extrapolated'] and 'G_pre' in out['plant']['note']
    assert out['scale_a'] == 2.9
    assert main(['design', 'linear', '--plant-frf', str(path), '--min-coherence', '0.4']) == 0
    assert 'warning' not in capsys.readouterr().err


def test_stability_on_frf_data_says_h_beta_needs_a_state_space_plant(tmp_path, capsys):
    path = tmp_path / 'model.csv'
    MODEL_FRF.to_csv(path)
    assert main(['stability', 'cglp-gfore', '--gamma', '0.4', '--plant-frf', str(path),
                 '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['verdict'] == 'not_tested' and 'state-space' in out['message']
    ref = dz.design_same_bandwidth('cglp-gfore', 0.4, plant=MODEL)
    assert close(out['design']['kp'], ref.kp)


def test_h1_estimate_of_a_known_filter_from_white_noise():
    # y_k = 0.5 u_{k-1}: H = 0.5 exp(-jwT), coherence 1
    rng = np.random.default_rng(1)
    u = rng.standard_normal(2 ** 14)
    y = np.concatenate([[0.0], 0.5 * u[:-1]])
    frf = h1_estimate(u, y, fs=1000.0, nperseg=1024)
    w = frf.omega
    np.testing.assert_allclose(frf.response, 0.5 * np.exp(-1j * w / 1000.0), rtol=1e-2,
                               atol=1e-3)
    assert np.median(frf.coherence) > 0.99
    with pytest.raises(ValueError, match='two segments'):
        h1_estimate(u[:1500], y[:1500], fs=1000.0, nperseg=1024)
