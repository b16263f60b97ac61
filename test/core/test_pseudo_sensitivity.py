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
Pseudo-sensitivity (cglp_core.analysis.pseudo_sensitivity) against independent truths.

* gamma = 1: the linear sensitivity 1/(1 + L) exactly, every S_n (n >= 3) zero;
* the sampled time-domain loop (cglp_ros.lab.predict_validate): where the
  validity flag says the assumptions hold, S_inf is within 10 % of the
  simulated max|e|/|r|;
* the linear tracking loop: the harmonic-superposition e_RMS equals the
  simulated tracking experiment.
"""
from __future__ import annotations

import json
import math

from cglp_core.analysis.pseudo_sensitivity import (
    base_loop_is_stable,
    error_waveform,
    peak_of_odd_series,
    plant_frequency_response,
    pseudo_sensitivity,
)
from cglp_core.design import design_from_params
from cglp_core.model.plant import stage_model
from cglp_core.sim.prediction import (
    gamma_where_improvement_stops,
    precision_prediction,
    tracking_prediction,
)
from cglp_ros.cli import main
import control
import numpy as np
import pytest

PLANT = stage_model()
W = 2 * np.pi * np.array([1.0, 5.0, 20.0, 50.0, 100.0, 300.0])


@pytest.fixture(scope='module')
def designs():
    cache = {}

    def get(element, gamma=None, scale_rule='paper'):
        key = (element, gamma, scale_rule)
        if key not in cache:
            cache[key] = design_from_params(element, gamma, scale_rule=scale_rule)
        return cache[key]
    return get


@pytest.mark.parametrize('element', ['linear', 'ri', 'cglp-gfore', 'cglp-gsore'])
def test_gamma_one_is_the_linear_sensitivity_exactly(designs, element):
    design = designs(element, None if element == 'linear' else 1.0)
    ps = pseudo_sensitivity(design, PLANT, W, n_harmonics=20)
    loop = design.controller.linear_response(W) * np.asarray(PLANT(1j * W)).reshape(-1)
    # gamma = 1: the loop's first harmonic is the linear response bit for bit
    # (test_describing_function), so 1 / (1 + L) is the same rounding (measured 0);
    # another evaluation of L to a few eps moves S by |T| (<= 2) times that: 64 eps
    np.testing.assert_allclose(ps.s1, 1.0 / (1.0 + loop), rtol=64 * np.finfo(float).eps)
    assert np.all(ps.s_n[:, 1:] == 0.0)
    np.testing.assert_allclose(ps.s_inf, np.abs(ps.s1), rtol=1e-9)
    np.testing.assert_array_equal(ps.sigma2, 0.0)


def test_harmonic_count_is_converged_to_a_tenth_of_a_percent(designs):
    ps = pseudo_sensitivity(designs('cglp-gsore', 0.4), PLANT, W)
    assert set(ps.n_harmonics) <= {16, 32, 64, 128, 256}
    for i, n in enumerate(ps.n_harmonics):
        doubled = pseudo_sensitivity(designs('cglp-gsore', 0.4), PLANT, W[i:i + 1],
                                     n_harmonics=2 * int(n))
        assert doubled.s_inf[0] == pytest.approx(ps.s_inf[i], rel=1e-3)


def test_peak_of_a_two_term_series_matches_a_brute_force_grid():
    s_n = np.array([[1.0 * np.exp(0.3j), 0.4 * np.exp(-1.1j)]])
    orders = np.array([1, 3])
    theta = np.linspace(0, 2 * np.pi, 2_000_001)
    brute = np.max(np.abs(np.sin(theta + 0.3) + 0.4 * np.sin(3 * theta - 1.1)))
    assert peak_of_odd_series(s_n, orders)[0] == pytest.approx(brute, rel=1e-6)
    wave = error_waveform(s_n, orders, points=8)
    np.testing.assert_allclose(wave[0], [np.sin(t + 0.3) + 0.4 * np.sin(3 * t - 1.1)
                                         for t in np.arange(8) * 2 * np.pi / 8],
                               # two sines of arguments up to 17 rad a side: each <= 18 eps
                               # (the argument's rounding), amplitudes <= 1: 128 eps
                               # (measured 3.5)
                               atol=128 * np.finfo(float).eps)


def test_sigma2_is_the_rms_rise_of_the_harmonics(designs):
    ps = pseudo_sensitivity(designs('cglp-gfore', 0.0), PLANT, W)
    rms = np.sqrt(np.sum(np.abs(ps.s_n) ** 2, axis=1))
    # the library's own expression on the same array: the same roundings, so the
    # same bits (measured 0). Not a roundoff budget: sigma2 is down to 2e-7 here, so
    # a sum of the squares in another order (<= 24 eps) could move it by 24 eps /
    # sigma2 ~ 3e-8 relative; 4 eps checks that the expression is the library's
    np.testing.assert_allclose(ps.sigma2, (rms - np.abs(ps.s1)) / np.abs(ps.s1),
                               rtol=4 * np.finfo(float).eps)
    assert np.all(ps.sigma2 > 0)
    # the peak of a waveform lies between its RMS and the sum of its amplitudes
    assert np.all(rms / np.sqrt(2) <= ps.s_inf)
    assert np.all(ps.s_inf <= np.sum(np.abs(ps.s_n), axis=1))


def test_frequency_response_plants_give_the_lti_answer(designs):
    design = designs('cglp-gfore', 0.4)
    w = W[:4]
    lti = pseudo_sensitivity(design, PLANT, w)
    as_callable = pseudo_sensitivity(design, lambda s: PLANT(s), w)
    # the callable is the same python-control evaluation (measured 0: the same
    # bits); a plant evaluated another way to a few eps (its poles stay apart from
    # j n w: condition <= 4) moves S_n by a few dozen roundings: 256 eps
    np.testing.assert_allclose(as_callable.s_n, lti.s_n, rtol=256 * np.finfo(float).eps)
    grid = np.geomspace(1.0, 1e6, 4000)
    frd = control.frd(PLANT, grid, smooth=True)
    from_data = pseudo_sensitivity(design, frd, w)
    np.testing.assert_allclose(from_data.s_inf, lti.s_inf, rtol=2e-3)
    num, den = PLANT.num[0][0], PLANT.den[0][0]
    np.testing.assert_allclose(plant_frequency_response((num, den), w),
                               plant_frequency_response(frd, w), rtol=1e-3)


@pytest.mark.parametrize('element,gamma,stable', [('cglp-gfore', 0.4, True),
                                                  ('cglp-gsore', 0.4, True),
                                                  ('cglp-gsore', 0.0, False),
                                                  ('ri', 0.0, False)])
def test_base_loop_stability_lti_and_nyquist_agree(designs, element, gamma, stable):
    import scipy.signal
    design = designs(element, gamma)
    assert base_loop_is_stable(design, PLANT) is stable
    assert base_loop_is_stable(design, lambda s: PLANT(s)) is stable
    frd = control.frd(PLANT, np.geomspace(1.0, 1e6, 2000), smooth=True)
    assert base_loop_is_stable(design, frd) is stable
    assert base_loop_is_stable(design, scipy.signal.lti(PLANT.num[0][0], PLANT.den[0][0])) \
        is stable


def test_unstable_base_loop_is_refused_with_the_reason(designs):
    with pytest.raises(ValueError, match='base linear loop.*unstable'):
        pseudo_sensitivity(designs('cglp-gsore', 0.0), PLANT, W)


@pytest.mark.parametrize('kwargs,name', [({'w': [0.0]}, 'w'), ({'w': [-1.0]}, 'w'),
                                         ({'w': [1.0], 'rtol': 0.0}, 'rtol'),
                                         ({'w': [1.0], 'n_harmonics': 0}, 'n_harmonics')])
def test_bad_arguments_name_the_parameter(designs, kwargs, name):
    with pytest.raises(ValueError, match=name):
        pseudo_sensitivity(designs('cglp-gfore', 0.4), PLANT, **kwargs)


# ------------------------------------------------------------ time domain
VALIDATION_FREQS = [1.0, 5.0, 10.0, 20.0, 25.0, 30.0, 40.0, 50.0]


@pytest.fixture(scope='module')
def validation(designs):
    from cglp_ros.lab.predict_validate import validate_prediction
    return {(el, g): validate_prediction(designs(el, g), VALIDATION_FREQS)
            for el, g in [('cglp-gfore', 0.4), ('cglp-gfore', 0.0), ('cglp-gsore', 0.4)]}


@pytest.fixture(scope='module')
def validation_margin_rule(designs):
    """
    Validate the first round's designs, which met the margin.

    The SPEC figures were measured on them.
    """
    from cglp_ros.lab.predict_validate import validate_prediction
    return {(el, g): validate_prediction(designs(el, g, 'margin'), VALIDATION_FREQS)
            for el, g in [('cglp-gfore', 0.4), ('cglp-gfore', 0.0), ('cglp-gsore', 0.4)]}


@pytest.mark.parametrize('element,gamma', [('cglp-gfore', 0.4), ('cglp-gfore', 0.0),
                                           ('cglp-gsore', 0.4)])
def test_where_flagged_valid_the_prediction_is_within_ten_percent(validation, element, gamma):
    rows = validation[(element, gamma)]
    for row in rows:
        assert row['periodic'], row
        if row['valid']:
            assert abs(row['rel_error']) < 0.10, row
        else:
            assert row['reason'], row
    # the flag is not vacuous: the low frequencies are inside the assumptions
    assert all(r['valid'] for r in rows if r['freq_hz'] <= 5.0)


def test_validation_reproduces_the_spec_figures(validation_margin_rule):
    validation = validation_margin_rule

    # SPEC section 6: within 3 % at 5 and 20 Hz; at 50 Hz S_inf underestimates
    # by 3 % (GFORE 0.4), 18 % (GFORE 0) and 21 % (GSORE 0.4).
    def at(key, f):
        return next(r for r in validation[key] if r['freq_hz'] == f)
    for key in validation:
        for f in (5.0, 20.0):
            assert abs(at(key, f)['rel_error']) < 0.03
    for key, spec in [(('cglp-gfore', 0.4), -0.03), (('cglp-gfore', 0.0), -0.18),
                      (('cglp-gsore', 0.4), -0.21)]:
        assert at(key, 50.0)['rel_error'] == pytest.approx(spec, abs=0.015)
    # 50 Hz GFORE 0 and GSORE 0.4 (18 and 21 % off) are flagged, and so is any row off by 10 %
    assert not at(('cglp-gfore', 0.0), 50.0)['valid']
    assert not at(('cglp-gsore', 0.4), 50.0)['valid']
    # raw counts exceed 2 where the prediction is good: the flag is more than a count
    assert at(('cglp-gsore', 0.4), 5.0)['resets_per_period'] > 2.5
    assert at(('cglp-gsore', 0.4), 5.0)['valid']


def test_gsore_gamma_zero_is_refused_not_validated(designs):
    from cglp_ros.lab.predict_validate import validate_prediction
    with pytest.raises(ValueError, match='unstable'):
        validate_prediction(designs('cglp-gsore', 0.0), [5.0])


# ------------------------------------------------------------ experiments
def test_linear_triangle_e_rms_prediction_equals_the_simulated_tracking_test(designs):
    from cglp_core.sim.experiment import ExperimentConfig
    from cglp_core.sim.trajectory import triangle
    from cglp_ros.lab.experiments import run_experiment
    reference = designs('linear')
    pred = tracking_prediction(reference, triangle(fs=10e3), reference)
    assert pred['s_inf_ratio'] == pytest.approx(1.0) and pred['e_rms_ratio'] == pytest.approx(1.0)
    config = ExperimentConfig('tracking', duration=0.81, skip_s=0.27, u_min=-math.inf,
                              u_max=math.inf)
    sim = run_experiment(reference, config)
    assert pred['e_rms'] * 1e9 == pytest.approx(sim.e_rms_nm, rel=5e-3)
    assert pred['fundamental_hz'] == pytest.approx(1 / 0.27)


def test_triangle_ratios_order_the_designs_as_the_issue_table(designs):
    from cglp_core.sim.trajectory import triangle
    tri, reference = triangle(fs=10e3), designs('linear')
    # the issue's table was made with the first round's (margin rule) designs
    gfore = tracking_prediction(designs('cglp-gfore', 0.4, 'margin'), tri, reference)
    gsore = tracking_prediction(designs('cglp-gsore', 0.4, 'margin'), tri, reference)
    ri = tracking_prediction(designs('ri', 0.4, 'margin'), tri, reference)
    # issue 14: 0.77 (GFORE 0.4), 0.56 (GSORE 0.4); the reset integrator is worse than linear
    assert gfore['s_inf_ratio'] == pytest.approx(0.77, abs=0.02)
    assert gsore['s_inf_ratio'] == pytest.approx(0.56, abs=0.02)
    assert ri['s_inf_ratio'] > 2.0 and ri['e_rms_ratio'] > 2.0


def test_precision_prediction_is_the_sampled_linear_loop_noise_power(designs):
    from cglp_core.runtime.discretize import discretize
    from cglp_core.sim.simulate import linear_closed_loop
    reference = designs('linear')
    pred = precision_prediction(reference, reference=reference, points=800)
    # exact: the sampled loop from the injected noise to e, white noise of variance a^2/3
    loop = linear_closed_loop(discretize(reference, 10e3))
    theta = np.linspace(1e-6, np.pi, 4001)
    h = np.array([loop(np.exp(1j * t))[0, 1] for t in theta])
    expected = math.sqrt((5e-6) ** 2 / 3 * np.trapezoid(np.abs(h) ** 2, theta) / np.pi)
    assert pred['e_rms'] == pytest.approx(expected, rel=2e-3)
    assert pred['e_rms_ratio'] == pytest.approx(1.0) and pred['harmonic_share'] == 0.0


def test_gamma_where_improvement_stops_prefers_less_reset_among_equals():
    gammas = [1.0, 0.8, 0.6, 0.4, 0.2, 0.0]
    assert gamma_where_improvement_stops(gammas, [1.0, 0.9, 0.8, 0.7, 0.75, 0.9]) == 0.4
    assert gamma_where_improvement_stops(gammas, [1.0, 0.9, 0.8, 0.705, 0.7, None],
                                         rtol=0.01) == 0.4
    assert gamma_where_improvement_stops(gammas, [None] * 6) is None


# ------------------------------------------------------------ CLI
def _json(capsys, *argv):
    assert main(list(argv)) == 0
    return json.loads(capsys.readouterr().out)


def test_predict_json_contract(capsys):
    rows = _json(capsys, 'predict', 'cglp-gfore', '--gamma', '0.4', '--freq-hz', '5', '50',
                 '--json')
    assert [r['freq_hz'] for r in rows] == [5.0, 50.0]
    for r in rows:
        assert {'freq_hz', 's1_abs', 's1_phase_deg', 's_inf', 'sigma2', 'harmonics',
                'n_harmonics'} <= set(r)
        assert len(r['harmonics']) == r['n_harmonics']
        assert r['harmonics'][0]['n'] == 1
        assert r['harmonics'][0]['gain'] == pytest.approx(r['s1_abs'])
        assert [h['n'] for h in r['harmonics'][:3]] == [1, 3, 5]


def test_predict_json_matches_the_library_and_the_design(capsys, designs):
    rows = _json(capsys, 'predict', 'cglp-gsore', '--gamma', '0.4', '--freq-hz', '20', '--json')
    ps = pseudo_sensitivity(designs('cglp-gsore', 0.4), PLANT, [2 * np.pi * 20])
    # the same call in this process, written with json's exact float repr: the same
    # bits (measured 0)
    assert rows[0]['s_inf'] == pytest.approx(ps.s_inf[0], rel=2 * np.finfo(float).eps)


def test_predict_validate_json_and_plot(tmp_path, capsys):
    out = tmp_path / 'pred'
    assert main(['predict', 'cglp-gfore', '--gamma', '0.4', '--freq-hz', '5', '--validate',
                 '--json', '--plot', str(out)]) == 0
    captured = capsys.readouterr()
    rows = json.loads(captured.out)
    v = rows[0]['validation']
    assert v['valid'] is True and abs(v['rel_error']) < 0.01
    assert v['resets_per_period'] == pytest.approx(2.0)
    assert (tmp_path / 'pred.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert 'pred.png' in captured.err


def test_predict_plot_keeps_the_given_suffix(tmp_path, capsys):
    out = tmp_path / 'figure.svg'
    assert main(['predict', 'linear', '--freq-hz', '5', '--plot', str(out)]) == 0
    assert out.exists() and f'wrote {out}' in capsys.readouterr().out


@pytest.mark.parametrize('argv', [
    ['predict', 'cglp-gfore', '--gamma', '0.4', '--freq-hz', '0'],
    ['predict', 'cglp-gfore', '--gamma', '0.4', '--freq-hz', '5', '-3'],
    ['predict', 'cglp-gfore', '--gamma', '0.4', '--freq-hz', '6000', '--validate'],
])
def test_predict_bad_frequencies_exit_2_naming_the_flag(argv, capsys):
    try:
        status = main(argv)
    except SystemExit as exc:           # refused while parsing (the flag's range)
        status = exc.code
    assert status == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and '--freq-hz' in err


def test_predict_refuses_an_unstable_base_loop_in_one_line(capsys):
    assert main(['predict', 'cglp-gsore', '--gamma', '0', '--freq-hz', '5']) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and 'base linear loop' in err


def test_design_sweep_ranked_by_prediction(capsys):
    rows = _json(capsys, 'design', '--sweep', '--rank-by', 'prediction', '--json')
    assert len(rows) == 18
    ratios = [r['pred_s_inf_ratio'] for r in rows if r['pred_s_inf_ratio'] is not None]
    assert ratios == sorted(ratios)
    refused = [(r['element'], r['gamma']) for r in rows if r['pred_s_inf_ratio'] is None]
    assert ('cglp-gsore', 0.0) in refused and rows[-1]['prediction_refused']
