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


"""The shaping-filter HOSIDF and the predicted reset events: time-domain truth, the toolbox."""
from __future__ import annotations

import csv
from pathlib import Path

from cglp_core.analysis.pseudo_sensitivity import error_waveform, pseudo_sensitivity
from cglp_core.analysis.reset_events import (
    _points,
    reset_event_metrics,
    SAMPLE_RATE_HZ,
    trigger_signal_metrics,
)
from cglp_core.design import design_from_params
from cglp_core.errors import ParameterError
from cglp_core.model.describing_function import harmonics, shaped_harmonics
from cglp_core.model.elements import gfore, gsore
from cglp_core.model.plant import stage_model
from cglp_core.model.trigger_filter import trigger_filter, trigger_filter_response
import numpy as np
import pytest
from scipy.integrate import simpson
from scipy.linalg import expm

DATA = Path(__file__).resolve().parent.parent / 'data'


def _toolbox_rows():
    with open(DATA / 'reset_toolbox_figures.csv') as fh:
        return list(csv.DictReader(line for line in fh if not line.startswith('#')))


def _filter(f_hz):
    return trigger_filter(f_hz, 10e3)


def shifted_reset_harmonic(sys, w: float, phi: float, n: int, points: int = 4001) -> complex:
    """
    Return harmonic ``n`` of ``sys`` driven by ``sin(w t)``, resetting at ``w t = phi + k pi``.

    Time-domain truth, no HOSIDF formula: exact transition over half a period
    (augmented matrix exponential carrying the sine), half-wave symmetry
    ``x(t + pi/w) = -x(t)``, then the Fourier integral.
    """
    size = sys.n_states
    M = np.zeros((size + 2, size + 2))
    M[:size, :size] = sys.A
    M[:size, size] = sys.B[:, 0]
    M[size, size + 1] = w
    M[size + 1, size] = -w
    half = np.pi / w
    big = expm(M * half)
    sine0 = np.array([np.sin(phi), np.cos(phi)])
    # just after a reset at t0: x0; just before the next: Phi x0 + Phi_xs s0; reset maps it to -x0
    rho = sys.A_rho
    x0 = np.linalg.solve(np.eye(size) + rho @ big[:size, :size], -rho @ big[:size, size:] @ sine0)
    t = np.linspace(0.0, half, points)
    step = expm(M * (t[1] - t[0]))
    z = np.concatenate([x0, sine0])
    ys = np.empty(points)
    for i in range(points):
        ys[i] = sys.C[0] @ z[:size]
        z = step @ z
    t_abs = t + phi / w
    period = 2 * np.pi / w
    a = 4 / period * simpson(ys * np.sin(n * w * t_abs), x=t_abs)
    b = 4 / period * simpson(ys * np.cos(n * w * t_abs), x=t_abs)
    return complex(a, b)


@pytest.mark.parametrize('element', [gfore(2 * np.pi * 100, 0.2),
                                     gsore(2 * np.pi * 100, 1.0, 0.3)], ids=['gfore', 'gsore'])
@pytest.mark.parametrize('phi_deg', [0.0, 25.0, 70.0])
def test_shaped_hosidf_equals_the_time_domain_steady_state(element, phi_deg):
    w = 2 * np.pi * 80.0
    phi = np.radians(phi_deg)
    # C_s with phase -phi: the element resets where sin(w t - phi) crosses zero
    h = shaped_harmonics(element, [w], (1, 3, 5), trigger_phase=[-phi])
    for n in (1, 3, 5):
        truth = shifted_reset_harmonic(element, w, phi, n)
        # Simpson on 4001 points of a piecewise-smooth half period: ~1e-9 relative
        assert h[n][0] == pytest.approx(truth, rel=1e-6, abs=1e-9), n


def test_zero_phase_is_the_plain_hosidf():
    c = design_from_params('cglp-gsore', 0.4).controller
    w = 2 * np.pi * np.geomspace(1.0, 3000.0, 9)
    plain = harmonics(c, w, (1, 3, 7))
    shaped = shaped_harmonics(c, w, (1, 3, 7), np.zeros(w.size))
    for n in plain:
        # two formulas, same value: rounding of 2x2 solves at a large condition number.
        # The matrices solved ((A/w)^2 + I, I + rho E, j n w - A) have 2-norm
        # condition up to 2e6, but mostly from A's scaling (entries 1 to 5e5), which
        # the solves' componentwise backward error ignores. The error is largest where
        # the harmonics roll off instead (measured 4e3 eps: 3 kHz, 7th harmonic, <= 5
        # eps below 200 Hz); 1e-10 = 4.5e5 eps is 100x that, a margin, not a bound
        np.testing.assert_allclose(shaped[n], plain[n], rtol=1e-10)


def test_trigger_filter_is_the_kernel_recursion():
    fs, f_hz, f_in = 10e3, 300.0, 170.0
    c = 1 - np.exp(-2 * np.pi * f_hz / fs)
    k = np.arange(40000)
    e = np.sin(2 * np.pi * f_in * k / fs)
    z = np.empty_like(e)
    prev = 0.0
    for i, v in enumerate(e):
        prev = prev + c * (v - prev)
        z[i] = prev
    tail = slice(20000, None)        # the filter's transient is gone (c ~ 0.17)
    basis = np.column_stack([np.sin(2 * np.pi * f_in * k[tail] / fs),
                             np.cos(2 * np.pi * f_in * k[tail] / fs)])
    (a, b), *_ = np.linalg.lstsq(basis, z[tail], rcond=None)
    assert complex(a, b) == pytest.approx(trigger_filter_response(f_hz, fs, 2 * np.pi * f_in),
                                          rel=1e-9)
    with pytest.raises(ParameterError, match='reset_filter_hz'):
        trigger_filter_response(5000.0, fs, [1.0])
    with pytest.raises(ParameterError, match='reset_filter_hz'):
        trigger_filter_response(-1.0, fs, [1.0])


@pytest.mark.parametrize('row', _toolbox_rows(),
                         ids=lambda r: '-'.join(r[k] for k in ('element', 'gamma', 'freq_hz',
                                                               'reset_filter_hz', 'nharm')))
def test_equals_the_toolbox(row):
    d = design_from_params(row['element'], float(row['gamma']))
    f = float(row['freq_hz'])
    nharm = int(row['nharm'])
    ps = pseudo_sensitivity(d, stage_model(), [2 * np.pi * f], n_harmonics=(nharm + 1) // 2,
                            trigger_filter=_filter(float(row['reset_filter_hz'])),
                            check_stability=False)     # the toolbox does not check
    assert ps.s1[0].__abs__() == pytest.approx(float(row['s1_abs']), rel=1e-8)   # 10 digits
    s3 = complex(float(row['s3_re']), float(row['s3_im']))
    assert ps.s_n[0, 1] == pytest.approx(s3, rel=1e-8)
    # the toolbox takes max|e| on a 1 us grid, we refine the grid maximum: ~1e-7 apart
    assert ps.s_inf[0] == pytest.approx(float(row['s_inf']), rel=1e-5)
    assert 100 * ps.sigma2[0] == pytest.approx(float(row['sigma2_pct']), rel=1e-4, abs=1e-6)
    q_n = ps.s_n[0] * (1.0 if ps.trigger_n is None else ps.trigger_n[0])
    points = _points(f, int(ps.orders.max()), SAMPLE_RATE_HZ)
    q = error_waveform(q_n, ps.orders, points)
    q1 = error_waveform(q_n[:1], ps.orders[:1], points)
    resets, sigma_t, sigma_d = trigger_signal_metrics(q, q1)
    assert resets == int(row['resets_per_period'])
    # crossings are located to one sample on either grid (the toolbox's 1 us, ours finer)
    samples_tb = SAMPLE_RATE_HZ / f + 1
    tol_t = 100 * (2 / (samples_tb / 2) + 2 / (points / 2))
    assert sigma_t == pytest.approx(float(row['sigma_t_pct']), abs=tol_t)
    # q at a stationary point moves by second order in the sample step
    assert sigma_d == pytest.approx(float(row['sigma_d_pct']), abs=0.01)


def test_count_settles_where_the_harmonic_count_first_changes_it():
    # SPEC section 9: CgLp-GFORE gamma 0 at 5 Hz gives 2 with 63 harmonics, 6 with 127
    d = design_from_params('cglp-gfore', 0.0)
    (ev,) = reset_event_metrics(d, stage_model(), [2 * np.pi * 5.0])
    assert ev.counts[32] == 2 and ev.counts[64] == 6
    assert ev.settled and ev.resets_per_period == 6 and ev.n_harmonics == 64
    (ev,) = reset_event_metrics(design_from_params('cglp-gfore', 0.4), stage_model(),
                                [2 * np.pi * 20.0])
    assert ev.settled and ev.resets_per_period == 2 and ev.n_harmonics == 32


def test_a_pure_sine_trigger_is_two_clean_resets():
    theta = np.linspace(0, 2 * np.pi, 4096, endpoint=False)
    q = np.sin(theta + 0.3)
    assert trigger_signal_metrics(q, q) == (2, 0.0, 0.0)
