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


"""The general loop C_pre -> [R beside C_par] -> C_pos -> P: the toolbox and the series loop."""
from __future__ import annotations

import csv
from pathlib import Path

from cglp_core.analysis.lure import lure_harmonics
from cglp_core.analysis.pseudo_sensitivity import pseudo_sensitivity
from cglp_core.analysis.reset_events import _points, SAMPLE_RATE_HZ, trigger_signal_metrics
from cglp_core.analysis.theta_n import theta_n_test
from cglp_core.design import design_from_params
from cglp_core.errors import ParameterError
from cglp_core.model.elements import gfore
from cglp_core.model.plant import stage_model
from cglp_core.model.trigger_filter import trigger_filter
import numpy as np
import pytest

DATA = Path(__file__).resolve().parent.parent / 'data'
DESIGN = design_from_params('cglp-gfore', 0.4)


def _rows(name):
    with open(DATA / name) as fh:
        return list(csv.DictReader(line for line in fh if not line.startswith('#')))


def c_pre(w):
    """Return the shaping pre-filter of the toolbox run: a lead from 30 to 300 Hz."""
    s = 1j * np.asarray(w)
    return (s / (2 * np.pi * 30) + 1) / (s / (2 * np.pi * 300) + 1)


def c_par(w):
    return np.full(np.shape(w), 0.3 + 0j)


def c_pos(w):
    """Return the design's linear tail after undoing the pre-filter (complementary)."""
    return DESIGN.controller.linear_tail_response(w) / c_pre(w)


def test_series_loop_is_the_pseudo_sensitivity():
    w = 2 * np.pi * np.array([3.0, 20.0, 60.0, 300.0])
    for name, gamma in (('cglp-gfore', 0.0), ('cglp-gsore', 0.4), ('ri', 0.4)):
        d = design_from_params(name, gamma)
        ps = pseudo_sensitivity(d, stage_model(), w, n_harmonics=24)
        lure = lure_harmonics(d.controller.reset_element, stage_model(), w,
                              c_pos=d.controller.linear_tail_response, n_harmonics=24)
        # the same products in another order: rounding only. A few dozen complex
        # roundings a side, amplified in the small harmonics (|s_n| down to 3e-6
        # of |s_1| ~ 1) by the cancellation in their sums: 1024 eps (measured 114
        # eps, at |s_n| = 7e-5); atol 1e-15 is 4.5 eps of |s_1|
        eps = np.finfo(float).eps
        np.testing.assert_allclose(lure.s_z, ps.s_n, rtol=1024 * eps, atol=1e-15)
        np.testing.assert_allclose(lure.s_y, ps.s_n, rtol=1024 * eps, atol=1e-15)
        # the peak moves by at most sum |ds_n| <= 1024 eps sum |s_n| and sum |s_n|
        # <= 1.5 s_inf here, plus the peak search's own rounding: 2048 eps (measured 8)
        np.testing.assert_allclose(lure.s_inf, ps.s_inf, rtol=2048 * eps)


@pytest.mark.parametrize('row', _rows('lure_toolbox_figures.csv'),
                         ids=lambda r: f'{r["freq_hz"]}Hz-filter{r["reset_filter_hz"]}')
def test_shaped_loop_equals_the_toolbox(row):
    f = float(row['freq_hz'])
    lure = lure_harmonics(DESIGN.controller.reset_element, stage_model(), [2 * np.pi * f],
                          c_pos=c_pos, c_pre=c_pre, c_par=c_par,
                          trigger_filter=trigger_filter(float(row['reset_filter_hz']), 10e3),
                          n_harmonics=(int(row['nharm']) + 1) // 2)
    # the toolbox printed 10 digits
    assert abs(lure.s_z[0, 0]) == pytest.approx(float(row['s1_abs']), rel=1e-8)
    assert lure.s_z[0, 1] == pytest.approx(complex(float(row['s3_re']), float(row['s3_im'])),
                                           rel=1e-8)
    assert lure.s_y[0, 1] == pytest.approx(complex(float(row['y3_re']), float(row['y3_im'])),
                                           rel=1e-8)
    # the toolbox takes max|e| on a 1 us grid, we refine the grid maximum
    assert lure.s_inf[0] == pytest.approx(float(row['s_inf']), rel=1e-5)
    assert 100 * lure.sigma2[0] == pytest.approx(float(row['sigma2_pct']), rel=1e-4)
    points = _points(f, int(lure.orders.max()), SAMPLE_RATE_HZ)
    q = lure.trigger_waveform(0, points)
    q1 = np.real(-1j * lure.trigger_n[0, 0] * np.exp(1j * np.arange(points) * 2 * np.pi / points))
    resets, sigma_t, sigma_d = trigger_signal_metrics(q, q1)
    assert resets == int(row['resets_per_period'])
    samples_tb = SAMPLE_RATE_HZ / f + 1        # one sample on either grid, as in test_reset_events
    assert sigma_t == pytest.approx(float(row['sigma_t_pct']),
                                    abs=100 * (2 / (samples_tb / 2) + 2 / (points / 2)))
    assert sigma_d == pytest.approx(float(row['sigma_d_pct']), abs=0.01)


def test_theta_n_of_the_shaped_loop_equals_the_toolbox():
    (row,) = _rows('lure_theta_n_toolbox.csv')
    controller = DESIGN.controller
    # theta_n_test takes C_pos from the controller: give it a reset element whose tail is 1
    # and put the design's tail into the blocks instead
    from cglp_core.model.reset_system import ResetController
    bare = ResetController(controller.reset_element, [], name='shaped GFORE')
    r = theta_n_test(bare, _PlantTimesPos(), c_pre=c_pre, c_par=c_par,
                     c_s=trigger_filter(float(row['reset_filter_hz']), 10e3),
                     freq_hz=0.1 * np.arange(1, 50001))
    assert r.min_deg == pytest.approx(float(row['min_deg']), abs=1e-6)
    assert r.max_deg == pytest.approx(float(row['max_deg']), abs=1e-6)
    assert r.certified == (row['certified'] == '1')
    # with C_pre and C_par as FRFs the base loop is not checked, and the output says so
    assert r.base_stable is None and any('not checked' in n for n in r.notes)


class _PlantTimesPos:
    """``C_pos P`` as one plant: a callable of ``s = jw`` (pseudo_sensitivity's convention)."""

    def __call__(self, s):
        w = np.imag(np.asarray(s))
        from cglp_core.analysis.loop import plant_response
        return c_pos(w) * plant_response(stage_model(), w)


def test_refuses_a_reset_element_with_feedthrough():
    r = gfore(100.0, 0.4)
    leaky = type(r)(r.A, r.B, r.C, 0.1, r.A_rho)
    with pytest.raises(ParameterError, match='c_par'):
        lure_harmonics(leaky, stage_model(), [10.0])
