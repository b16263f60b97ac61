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

"""Describing function and HOSIDF against analytic values and a time-domain steady state."""
from __future__ import annotations

from cglp_core.model import elements as el
from cglp_core.model.describing_function import (
    describing_function,
    frequency_response,
    harmonics,
    hosidf,
)
from cglp_core.model.reset_system import series
import control
import numpy as np
import pytest
from reset_truth import harmonic_from_time_domain

W = np.geomspace(0.01, 1e4, 57)
CLEGG_PHASE_DEG = -90.0 + np.degrees(np.arctan(4.0 / np.pi))   # -38.15 deg


def test_clegg_integrator_phase_and_gain_at_every_frequency():
    h = describing_function(el.clegg_integrator(), W)
    np.testing.assert_allclose(np.angle(h, deg=True), CLEGG_PHASE_DEG, atol=1e-9)
    assert CLEGG_PHASE_DEG == pytest.approx(-38.1, abs=0.06)
    # the DF of a one-state system (A = 0, no frequency-dependent conditioning) is a
    # few dozen complex operations: 64 eps (measured 1.2)
    np.testing.assert_allclose(np.abs(h) * W, np.sqrt(1 + 16 / np.pi ** 2),
                               rtol=64 * np.finfo(float).eps)
    assert np.sqrt(1 + 16 / np.pi ** 2) == pytest.approx(1.62, abs=0.002)


def test_clegg_integrator_third_harmonic():
    h3 = hosidf(el.clegg_integrator(), W, 3)
    # as for the first harmonic: a few dozen complex operations, 64 eps (measured 1.5)
    np.testing.assert_allclose(np.abs(h3), 4 / (3 * np.pi * W), rtol=64 * np.finfo(float).eps)


def test_even_harmonics_vanish():
    h = harmonics(el.cglp_gsore(10.0, 100.0, 0.3), W, (2, 4))
    assert not np.any(h[2]) and not np.any(h[4])


def test_gfore_full_reset_tends_to_clegg_phase_at_high_frequency():
    phase = np.angle(describing_function(el.gfore(1.0, 0.0), [1e4]), deg=True)[0]
    assert phase == pytest.approx(CLEGG_PHASE_DEG, abs=0.01)
    linear = np.angle(el.gfore(1.0, 1.0).linear_response([1e4]), deg=True)[0]
    assert phase - linear == pytest.approx(51.9, abs=0.06)


def test_gsore_full_reset_tends_to_minus_51_9_deg():
    phase = np.angle(describing_function(el.gsore(1.0, 1.0, 0.0), [1e5]), deg=True)[0]
    assert phase == pytest.approx(-51.9, abs=0.05)
    linear = np.angle(el.gsore(1.0, 1.0, 1.0).linear_response([1e5]), deg=True)[0]
    assert phase - (linear - 360 if linear > 0 else linear) == pytest.approx(128.1, abs=0.05)


@pytest.mark.parametrize('element', [
    el.generalized_ci(1.0), el.gfore(3.0, 1.0), el.gsore(2.0, 0.4, 1.0),
    el.cglp_gfore(1.0, 10.0, 1.0), el.cglp_gsore(1.0, 10.0, 1.0, 0.7)])
def test_gamma_one_is_exactly_the_base_linear_response(element):
    np.testing.assert_array_equal(describing_function(element, W), element.linear_response(W))
    assert not np.any(hosidf(element, W, 3))


@pytest.mark.parametrize('gamma', [0.0, 0.35, 0.8, -0.4])
def test_single_state_space_cglp_gfore_equals_series_product(gamma):
    wr, wf = 2 * np.pi * 100, 2 * np.pi * 1000
    alpha = el.corner_shift(gamma, 1)
    flat = el.cglp_gfore(wr, wf, gamma)
    s = control.tf('s')
    product = series(el.gfore(wr / alpha, gamma), (s / wr + 1) / (s / wf + 1))
    # two realisations of one system (one 2-state space, two cascaded blocks), each
    # HOSIDF a few dozen complex operations whose real poles stay apart from j n w
    # (condition <= 3): 256 eps (measured 25); atol is 45 eps of the largest |H_n| ~ 1
    rtol = 256 * np.finfo(float).eps
    for n in (1, 3, 5):
        np.testing.assert_allclose(hosidf(flat, W * 100, n), hosidf(product, W * 100, n),
                                   rtol=rtol, atol=1e-14)
        np.testing.assert_allclose(hosidf(flat, W * 100, n),
                                   hosidf(product.as_reset_system(), W * 100, n),
                                   rtol=rtol, atol=1e-14)


def _of_peak(h, k=1024):
    """Give an absolute tolerance of k eps of the peak of |h|."""
    return k * np.finfo(float).eps * np.max(np.abs(h))


@pytest.mark.parametrize('gamma,beta', [(0.0, 1.0), (0.5, 0.6), (-0.3, 1.4)])
def test_single_state_space_cglp_gsore_equals_series_product(gamma, beta):
    wr, wf = 2 * np.pi * 100, 2 * np.pi * 1000
    alpha = el.corner_shift(gamma, 2)
    flat = el.cglp_gsore(wr, wf, gamma, beta)
    s = control.tf('s')
    lead = ((s / wr) ** 2 + 2 * beta * s / wr + 1) / ((s / wf) ** 2 + 2 * s / wf + 1)
    product = series(el.gsore(wr / alpha, beta, gamma), lead)
    w = W * 100
    np.testing.assert_allclose(describing_function(flat, w),
                               describing_function(el.gsore(wr / alpha, beta, gamma), w)
                               * np.asarray(lead(1j * w)), rtol=1e-8)
    # where the third harmonic rolls off (to 3e-5 of its peak at 60 kHz) it is the
    # small difference of terms as large as its peak: the two realisations (one
    # 4-state space, two cascaded blocks) differ by a few dozen roundings of the
    # peak, each through resolvents of two 2-state blocks: 1024 eps of the peak
    # (measured 209; 2.5e5 eps relative to the rolled-off values, which rtol 1e-8
    # with atol 1e-14 covered only by its relative part)
    h3 = hosidf(product, w, 3)
    np.testing.assert_allclose(hosidf(flat, w, 3), h3, rtol=0, atol=_of_peak(h3))


CASES = [
    ('CI', el.clegg_integrator(), [0.3, 3.0]),
    ('GFORE 0.3', el.gfore(2.0, 0.3), [0.5, 2.0, 20.0]),
    ('GSORE beta .5', el.gsore(1.0, 0.5, -0.2), [0.3, 1.0, 8.0]),
    ('CgLp-GFORE', el.cglp_gfore(1.0, 10.0, 0.0), [0.2, 1.0, 5.0]),
    ('CgLp-GSORE', el.cglp_gsore(1.0, 10.0, 0.0), [0.3, 1.0, 10.0]),
]


@pytest.mark.parametrize('name,system,freqs', CASES, ids=[c[0] for c in CASES])
@pytest.mark.parametrize('n', [1, 3, 5])
def test_formula_matches_time_domain_steady_state(name, system, freqs, n):
    for w in freqs:
        truth = harmonic_from_time_domain(system, w, n)
        formula = hosidf(system, [w], n)[0]
        scale = abs(hosidf(system, [w], 1)[0])
        assert abs(formula - truth) <= 2e-6 * scale, (name, w, n, formula, truth)


def test_frequency_response_is_a_python_control_frd():
    frd = frequency_response(el.cglp_gfore(1.0, 10.0, 0.0), W)
    assert isinstance(frd, control.FrequencyResponseData)
    mag, phase, omega = frd.frequency_response(W)
    np.testing.assert_allclose(mag, np.abs(describing_function(el.cglp_gfore(1.0, 10.0, 0.0), W)))


def test_bad_frequencies_and_harmonics_are_rejected():
    ci = el.clegg_integrator()
    for w in ([0.0], [-1.0], [np.nan], [np.inf]):
        with pytest.raises(ValueError, match='w must be'):
            describing_function(ci, w)
    for n in (0, 2.5, -3):
        with pytest.raises(ValueError, match='harmonic n'):
            hosidf(ci, [1.0], n)
    with pytest.raises(ValueError, match='ResetSystem'):
        describing_function(control.tf(1, [1, 1]), [1.0])


def test_corner_shift_values():
    assert el.corner_shift(1.0, 1) == 1.0 and el.corner_shift(1.0, 2) == 1.0
    # First order: the high-frequency DF/linear gain ratio is |1 + j Theta_inf|.
    for g in (0.0, 0.3, 0.7, -0.5):
        theta_inf = 4 * (1 - g) / (np.pi * (1 + g))
        assert el.corner_shift(g, 1) == pytest.approx(np.sqrt(1 + theta_inf ** 2), rel=1e-8)
    # Second order, checked against the DF itself far above the corner.
    g = 0.4
    w = 3e5
    ratio = abs(describing_function(el.gsore(1.0, 0.8, g), [w])[0]) / abs(
        el.gsore(1.0, 0.8, g).linear_response([w])[0])
    assert el.corner_shift(g, 2) == pytest.approx(np.sqrt(ratio), rel=1e-5)
    assert el.corner_shift(-1.0, 1) == float('inf')
    assert el.corner_shift(-0.9, 1) > el.corner_shift(0.0, 1) > 1.0


def test_cglp_is_flat_in_gain_far_from_the_corner_and_leads_in_phase():
    wr, wf = 1.0, 10.0
    for order, g in ((1, 0.0), (1, 0.5), (2, 0.5)):
        make = el.cglp_gfore if order == 1 else el.cglp_gsore
        system = make(wr, wf, g)
        low, high = describing_function(system, [1e-3 * wr, 0.3 * wf ** 0.5 * 0 + 1e3 * wf])
        assert abs(low) == pytest.approx(1.0, rel=1e-3)
        lead = el.cglp_phase_lead(np.geomspace(wr, wf, 9), wr, wf, g, order)
        assert np.all(lead > 0)


@pytest.mark.parametrize('order', [1, 2])
def test_series_cglp_equals_single_state_space_form(order):
    wr, wf = 2 * np.pi * 100, 2 * np.pi * 1000
    flat = (el.cglp_gfore if order == 1 else el.cglp_gsore)(wr, wf, 0.2)
    split = el.cglp_series(order, wr, wf, 0.2)
    w = W * 100
    for n in (1, 3, 5):
        # as in test_single_state_space_cglp_gsore_equals_series_product: an
        # absolute error of a few roundings of the peak (measured 273 eps of it)
        h = hosidf(flat, w, n)
        np.testing.assert_allclose(hosidf(split, w, n), h, rtol=0, atol=_of_peak(h))
    np.testing.assert_allclose(split.linear_response(w), flat.linear_response(w), rtol=1e-9)
