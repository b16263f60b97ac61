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

"""Feedforward: inverse model with low-pass vs the analytic derivative form."""
from __future__ import annotations

import math

from cglp_core.model.plant import stage_model
from cglp_core.sim.feedforward import (
    analytic_feedforward,
    feedforward_filter,
    inverse_model_feedforward,
)
from cglp_core.sim.trajectory import make4, profile, triangle
import control
import numpy as np
import pytest
from stage_sim import make_stage

FS = 10e3
EPS = np.finfo(float).eps
W_LP = 2 * math.pi * 1000.0


def _um_formula(traj):
    """Evaluate SPEC's model in its identified units: position in um, command in V."""
    return (175.9 * 1e6 * traj.acc + 7738 * 1e6 * traj.vel + 1.361e6 * 1e6 * traj.pos) / 1.429e8


def test_analytic_form_is_the_model_equation():
    tr = triangle(periods=1)
    # the same three-term sum in other units: a few roundings of each term (and
    # of the um -> m coefficients), so 100 eps of the largest term (~5 V); a
    # coefficient off by 1e-9 of itself is 1e-6 of the hold, far above that
    terms = np.abs(175.9 * tr.acc) + np.abs(7738 * tr.vel) + np.abs(1.361e6 * tr.pos)
    np.testing.assert_allclose(analytic_feedforward(tr), _um_formula(tr), rtol=0,
                               atol=100 * EPS * np.max(terms) / 142.9)
    # holding -0.5 mm needs 1.361e6 * 500 um / 1.429e8 V (a product and a
    # quotient each side, plus the unit conversion: 16 eps)
    assert analytic_feedforward(tr)[0] == pytest.approx(-1.361e6 * 500 / 1.429e8, rel=16 * EPS)


def test_inverse_model_starts_in_steady_state():
    hold = -1.361e6 * 500 / 1.429e8
    u = inverse_model_feedforward(np.full(500, -0.5e-3), FS)
    assert u[0] == pytest.approx(hold, rel=1e-7)
    # roundoff of a constant input through the recursive filter: each step rounds
    # products of size sum|b| |r| + sum|a| |u| (the inverse plant's coefficients
    # cancel at DC, sum|b| ~ 2.6e4 |sum b|) and 1/A adds them up with its l1 gain,
    # 1/|sum a| ~ 10 (three real poles at 0.53: a positive impulse response);
    # 4 roundings a step: ~2e-11 of the hold. A start that is not in steady
    # state is O(1) off (zero state: 100 %).
    Fd = feedforward_filter(FS)
    b, a = (np.asarray(p[0][0], dtype=float) for p in (Fd.num, Fd.den))
    roundoff = (4 * EPS * (np.sum(np.abs(b)) * 0.5e-3 + np.sum(np.abs(a)) * abs(hold))
                / abs(np.sum(a)))
    np.testing.assert_allclose(u, u[0], rtol=0, atol=roundoff)
    # a trajectory that starts at rest at -0.5 mm: no start-up transient, the
    # command follows the (low-pass delayed) model command from the first sample
    tr = triangle(periods=1)
    u = inverse_model_feedforward(tr.pos, FS)
    assert u[0] == pytest.approx(hold, rel=1e-7)
    u_an = analytic_feedforward(tr)
    delayed = np.interp(tr.t - 3 / W_LP, tr.t, u_an, left=u_an[0])
    assert np.max(np.abs(u[:300] - delayed[:300])) < 5e-4 * abs(hold)  # zero start: ~100 %


def test_inverse_and_analytic_agree_away_from_the_lowpass():
    tr = triangle(periods=2)
    u_inv = inverse_model_feedforward(tr.pos, FS)
    u_an = analytic_feedforward(tr)
    peak = np.max(np.abs(u_an))
    assert np.max(np.abs(u_inv - u_an)) < 0.02 * peak
    # the difference is the low-pass: its group delay 3/w explains almost all of it
    delayed = np.interp(tr.t - 3 / W_LP, tr.t, u_an, left=u_an[0])
    assert np.max(np.abs(u_inv - delayed)) < 5e-4 * peak


def test_difference_shrinks_with_the_lowpass_corner():
    fs = 40e3
    tm = make4(1e-3, 0.01, 0.5, 50.0, 1e4, 1 / fs)
    tr = profile(tm, fs, start=-0.5e-3)
    u_an = analytic_feedforward(tr)
    err = [np.max(np.abs(inverse_model_feedforward(tr.pos, fs, lowpass_hz=f) - u_an))
           for f in (1000.0, 4000.0)]
    # first-order effect of the low-pass: error ~ 1/w
    assert err[0] / err[1] == pytest.approx(4.0, rel=0.1)


def test_discrete_filter_matches_continuous_inverse_with_lowpass():
    G = stage_model()
    s = control.tf('s')
    F = (1 / G) * (W_LP / (s + W_LP)) ** 3
    Fd = feedforward_filter(FS)
    assert Fd.dt == pytest.approx(1 / FS)
    for f in (1.0, 14.0, 50.0, 200.0):
        w = 2 * math.pi * f
        c = complex(F(1j * w))
        d = complex(Fd(np.exp(1j * w / FS)))
        assert abs(d - c) < 2e-3 * abs(c) * max(1.0, f / 50.0) ** 2, f
    assert float(np.real(Fd(1.0))) == pytest.approx(1.361e6 / 142.9, rel=1e-6)


def test_custom_plant():
    # a stiffer, lighter plant: the analytic form follows its own coefficients
    P = control.tf([200.0], [100.0, 5000.0, 2e6])
    tr = triangle(periods=1)
    # same three-term sum, coefficients taken from the tf: a few roundings of
    # the largest term (a swapped coefficient is O(1) off)
    terms = np.abs(100.0 * tr.acc) + np.abs(5000.0 * tr.vel) + np.abs(2e6 * tr.pos)
    np.testing.assert_allclose(analytic_feedforward(tr, P),
                               (100.0 * tr.acc + 5000.0 * tr.vel + 2e6 * tr.pos) / 200.0,
                               rtol=0, atol=16 * EPS * np.max(terms) / 200.0)
    u = inverse_model_feedforward(tr.pos, FS, plant=P)
    assert u[0] == pytest.approx(2e6 * -0.5e-3 / 200.0, rel=1e-7)


def test_feedforward_drives_the_nominal_stage_along_the_reference():
    tr = triangle(periods=1)
    stage = make_stage('nominal')
    stage.reset(tr.pos[0])
    for name, u in (('analytic', analytic_feedforward(tr)),
                    ('inverse', inverse_model_feedforward(tr.pos, FS))):
        stage.reset(tr.pos[0])
        y = np.concatenate([[stage.measure()], stage.run(u[:-1])])
        err = np.max(np.abs(y - tr.pos))
        # only the hold (half a sample) and, for the filter, the low-pass delay remain
        vmax = np.max(np.abs(tr.vel))
        delay = 0.5 / FS if name == 'analytic' else 3 / W_LP + 0.5 / FS
        bound = 1.5 * vmax * delay
        assert err < bound, name
    # on the realistic stage the hardening leaves a position-dependent error at the ends
    spy = make_stage('spyder')
    spy.reset(tr.pos[0])
    y = np.concatenate([[spy.position()], spy.run(analytic_feedforward(tr)[:-1])])
    assert np.max(np.abs(y - tr.pos)) > 10e-6


@pytest.mark.parametrize('call, name', [
    (lambda: inverse_model_feedforward([0.0, 1e-6], 0.0), 'fs'),
    (lambda: inverse_model_feedforward([0.0, 1e-6], FS, lowpass_hz=5000.0), 'lowpass_hz'),
    (lambda: inverse_model_feedforward([0.0, 1e-6], FS, lowpass_hz=-1.0), 'lowpass_hz'),
    (lambda: inverse_model_feedforward([0.0, math.nan], FS), 'reference'),
    (lambda: inverse_model_feedforward([], FS), 'reference'),
    (lambda: inverse_model_feedforward([0.0], FS, plant='G'), 'plant'),
    (lambda: inverse_model_feedforward([0.0], FS, plant=control.tf([1.0, -5.0], [1.0, 2.0, 3.0])),
     'plant'),
    (lambda: inverse_model_feedforward([0.0], FS, plant=control.tf([1.0], [1.0, 2.0, 3.0, 4.0])),
     'plant'),
    (lambda: inverse_model_feedforward([0.0], FS, plant=control.tf([1.0], [1.0, 2.0], 1e-4)),
     'plant'),
    (lambda: analytic_feedforward(triangle(), control.tf([1.0, 1.0], [1.0, 2.0, 3.0])), 'plant'),
])
def test_bad_input(call, name):
    with pytest.raises(ValueError, match=rf'^{name}'):
        call()
