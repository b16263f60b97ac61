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

"""Identification of the emulated stage against the ZOH-sampled model (SPEC section 7)."""
from __future__ import annotations

import json
import math

from cglp_core.model.frf_data import CSV_COLUMNS, FRFData
from cglp_core.model.plant import MODEL_DEN, MODEL_NUM_UM_PER_V, UM
from cglp_ros.cli import main
from cglp_ros.lab.identify import identify, MAX_SAMPLES, plan_excitation
import numpy as np
import pytest
import scipy.signal
from stage_sim.physics import make_stage

FS = 10e3
TWO_PI = 2 * math.pi


def zoh_model_response(freq_hz, fs=FS):
    """Independent truth: scipy's ZOH discretization of SPEC's model, in m/V."""
    num, den, _ = scipy.signal.cont2discrete(([MODEL_NUM_UM_PER_V * UM], list(MODEL_DEN)),
                                             1 / fs, method='zoh')
    return scipy.signal.freqz(num.ravel(), den, worN=freq_hz, fs=fs)[1]


def band_errors(frf, lo=10.0, hi=1000.0):
    f = frf.freq_hz
    band = (f >= lo) & (f <= hi)
    rel = np.abs(frf.response[band] / zoh_model_response(f[band]) - 1.0)
    return rel, frf.coherence[band]


def test_model_units_are_metres_per_volt():
    # 1.429e8 um/V / 1.361e6 = 105 um/V static gain
    assert abs(zoh_model_response([1e-3])[0]) == pytest.approx(105.0e-6, rel=1e-3)


@pytest.mark.parametrize('excitation', ['multisine', 'chirp', 'noise'])
@pytest.mark.parametrize('closed_loop', [False, True], ids=['open-loop', 'closed-loop'])
def test_nominal_identification_matches_the_zoh_model(excitation, closed_loop):
    frf = identify(make_stage('nominal', FS), excitation, amplitude=1.0, duration=4.0,
                   closed_loop=closed_loop)
    rel, coh = band_errors(frf)
    assert rel.size > 50
    assert np.median(rel) < 0.05, np.median(rel)
    if excitation == 'noise':
        # not periodic: Hann-window leakage at the 14 Hz resonance costs coherence there
        assert np.median(coh) > 0.99 and np.min(coh) > 0.9
    else:
        assert np.min(coh) > 0.95
        # periodic steady state of a noise-free linear stage: exact at the lines, which
        # also proves the discarded periods hold the whole transient
        assert np.max(rel) < 1e-6, np.max(rel)
    # the 0.5-sample ZOH lag is in the data: at 1 kHz the continuous model is 18 deg ahead
    f = frf.freq_hz
    i = int(np.argmin(np.abs(f - 1000.0)))
    lag = np.degrees(np.angle(zoh_model_response([f[i]])[0] / frf.response[i]))
    assert abs(lag) < 2.0
    assert frf.info['closed_loop'] is closed_loop


def test_multisine_is_periodic_on_the_lines_with_a_limited_crest_factor():
    plan = plan_excitation(FS, 'multisine', amplitude=2.0, duration=5.0)
    n = plan.period_samples
    steady = plan.signal[plan.settle_periods * n:]
    np.testing.assert_array_equal(steady[:n], steady[-n:])
    assert plan.signal.size % n == 0 and np.max(np.abs(plan.signal)) == pytest.approx(2.0)
    spectrum = np.abs(np.fft.rfft(steady[:n]))
    bins = np.round(plan.lines_hz * n / FS).astype(int)
    off = np.delete(spectrum, bins)
    assert np.max(off) < 1e-9 * np.max(spectrum)          # no power off the lines
    np.testing.assert_allclose(spectrum[bins], spectrum[bins][0], rtol=1e-9)   # flat
    assert plan.crest_factor < 3.0


def test_spyder_identification_shows_the_2500_hz_mode():
    frf = identify(make_stage('spyder', FS), 'multisine', amplitude=5.0, duration=4.0)
    f = frf.freq_hz
    # |H| f^2 removes the mass line above the 14 Hz resonance: the mode is a peak on it
    flat = np.abs(frf.response) * f ** 2
    mass_line = np.median(flat[(f > 200) & (f < 1000)])
    high = (f > 1500) & (f < 3500)
    peak = f[high][np.argmax(flat[high])]
    assert 2400 < peak < 2600, peak
    assert np.max(flat[high]) > 3 * mass_line
    assert frf.info['end_stop_hits'] == 0 and frf.info['warnings'] == []


def test_spyder_coherence_shows_the_quantization_a_periodic_excitation_repeats():
    # 100 nm steps against nm of motion per line above 1 kHz: the error repeats every
    # period, so Welch's coherence alone stays 1; the unexcited bins reveal it
    frf = identify(make_stage('spyder', FS), 'multisine', amplitude=5.0, duration=4.0)
    f, coh = frf.freq_hz, frf.coherence
    rel = np.abs(frf.response / zoh_model_response(f) - 1.0)
    assert np.median(coh[f < 300]) > 0.99 and np.median(rel[(f > 10) & (f < 300)]) < 0.01
    assert np.median(coh[f > 2000]) < 0.9


def test_refuses_an_amplitude_beyond_the_amplifier_limit():
    # an amplifier of 10 V (the spyder preset's is 60 V; see stage_sim.presets)
    with pytest.raises(ValueError, match=r'amplifier limit \(saturation\) 10 V'):
        identify(make_stage('spyder', FS, saturation=10.0), amplitude=12.0, duration=4.0)


def test_refuses_an_excitation_predicted_to_reach_the_end_stops():
    stage = make_stage('spyder', FS, end_stop=0.3e-3)
    with pytest.raises(ValueError, match=r'end stops at \+/-0.3 mm \(end_stop\)'):
        identify(stage, amplitude=5.0, duration=4.0)
    assert stage.end_stop_hits == 0


def test_refuses_a_closed_loop_command_predicted_to_saturate():
    stage = make_stage('nominal', FS, saturation=6.0)
    with pytest.raises(ValueError, match=r'closed-loop command peak .* \(saturation\) 6 V'):
        identify(stage, amplitude=5.0, duration=4.0, closed_loop=True)


def test_predicted_peak_displacement_matches_the_run():
    frf = identify(make_stage('nominal', FS), amplitude=2.0, duration=4.0)
    assert frf.info['peak_position_m'] == pytest.approx(frf.info['predicted_peak_position_m'],
                                                        rel=0.05)


@pytest.mark.parametrize('kwargs,limit', [
    ({'amplitude': 500.0}, r'amplitude must lie in \(0, 100\] V'),
    ({'duration': 1e4}, r'duration must lie in \(0, 600\] s'),
    ({'duration': 3.0}, r'at least 4 s'),
    ({'w_max': TWO_PI * 6e3}, r'w_max must lie'),
    ({'kind': 'square'}, 'excitation must be one of'),
])
def test_bad_plans_name_the_limit(kwargs, limit):
    with pytest.raises(ValueError, match=limit):
        plan_excitation(FS, **kwargs)


def test_record_size_is_checked_before_allocating():
    with pytest.raises(ValueError, match=f'at most {MAX_SAMPLES}'):
        plan_excitation(1e6, duration=600.0, w_min=TWO_PI * 100)


def test_cli_identify_writes_csv_json_and_plot(tmp_path, capsys):
    csv_path, plot = tmp_path / 'frf.csv', tmp_path / 'bode'
    assert main(['identify', '--duration', '4', '--amplitude', '1', '--out', str(csv_path),
                 '--plot', str(plot), '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['plot'] == str(plot) + '.png'
    assert (tmp_path / 'bode.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert csv_path.read_text().splitlines()[0] == ','.join(CSV_COLUMNS)
    assert out['vs_zoh_model']['median_rel_error'] < 0.05
    ref = out['reference_pid']
    assert ref['model']['pm_deg'] == pytest.approx(44.61, abs=0.01)
    assert ref['identified']['pm_deg'] == pytest.approx(ref['model']['pm_deg'], abs=2.5)
    assert 'G_pre at 10000 Hz' in out['g_pre_note'] and 'Nyquist' in out['g_pre_note']
    frf = FRFData.from_csv(csv_path)
    assert len(frf) == out['points']
    # the exact path given is written when it has a suffix
    other = tmp_path / 'plot.img'
    assert main(['identify', '--duration', '4', '--amplitude', '1', '--plot', str(other)]) == 0
    assert other.read_bytes()[:4] == b'\x89PNG' and f'wrote {other}' in capsys.readouterr().out
    # and the file designs: identify -> design --plant-frf
    assert main(['design', 'cglp-gfore', '--gamma', '0', '--plant-frf', str(csv_path),
                 '--json']) == 0
    design = json.loads(capsys.readouterr().out)
    assert design['plant']['extrapolated'] and design['wc_hz'] == pytest.approx(100.0)


def test_cli_identify_refusal_is_one_line_naming_the_flag(capsys):
    assert main(['identify', '--stage', 'spyder', '--amplitude', '20', '--duration', '4']) == 2
    err = capsys.readouterr().err.strip()
    # 20 V fits the 60 V amplifier but would drive the stage into its end stops
    assert len(err.splitlines()) == 1 and 'end_stop' in err
    with pytest.raises(SystemExit) as exc:      # the flag mirrors identifier.duration
        main(['identify', '--duration', '9999'])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and '--duration' in err and '600' in err


def test_default_amplitude_is_lowered_to_fit_the_limits():
    stage = make_stage('spyder', FS)
    frf = identify(stage, 'chirp', duration=4.0, closed_loop=False)
    info = frf.info
    assert info['amplitude_automatic'] and 0.5 < info['amplitude_v'] < 5.0
    # the end stop binds: predicted peak times the margin sits just inside 1 mm
    assert 0.99e-3 < info['predicted_peak_position_m'] * 1.5 <= 1e-3
    assert stage.end_stop_hits == 0
    assert identify(make_stage('nominal', FS), duration=4.0).info['amplitude_v'] == 5.0


def test_design_without_closed_loop_is_refused():
    from cglp_core.design import reference_design
    with pytest.raises(ValueError, match='closed_loop=True'):
        identify(make_stage('nominal', FS), duration=4.0, design=reference_design())


def test_cli_from_bag_refuses_what_is_not_a_bag(tmp_path, capsys):
    path = tmp_path / 'nothing'
    path.mkdir()
    assert main(['identify', '--from-bag', str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err
    assert main(['identify', '--bag', str(path)]) == 2      # --bag belongs to --ros
    assert '--from-bag' in capsys.readouterr().err


@pytest.mark.parametrize('flag', [['--amplitude', '1'], ['--closed-loop'], ['--points', '50']])
def test_plan_flags_beside_from_bag_are_refused(tmp_path, capsys, flag):
    assert main(['identify', '--from-bag', str(tmp_path / 'bag'), *flag]) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and f'{flag[0]} does not apply with --from-bag' in err
