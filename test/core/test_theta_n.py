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


"""theta_N (SPEC section 9) against SPEC's checked figure and the toolbox's own numbers."""
from __future__ import annotations

import csv
from pathlib import Path

from cglp_core.analysis.stability import h_beta_test
from cglp_core.analysis.theta_n import (
    GRID_TOL_DEG,
    theta_n_angles,
    theta_n_test,
    theta_n_verdict,
)
from cglp_core.design import design_from_params, GAMMAS, reference_design
from cglp_core.model.frf_data import FRFData
from cglp_core.model.plant import stage_model
import numpy as np
import pytest

DATA = Path(__file__).resolve().parent.parent / 'data'
#: SPEC section 9's grid: 0.1 Hz to 5 kHz in 0.1 Hz steps.
SPEC_GRID_HZ = 0.1 * np.arange(1, 50001)


def _toolbox_rows():
    with open(DATA / 'theta_n_toolbox.csv') as fh:
        return list(csv.DictReader(line for line in fh if not line.startswith('#')))


def test_spec_checked_figure_of_cglp_gfore_gamma_0_4():
    d = design_from_params('cglp-gfore', 0.4)
    r = theta_n_test(d.controller, stage_model(), freq_hz=SPEC_GRID_HZ)
    # SPEC gives two decimals
    assert r.min_deg == pytest.approx(-6.82, abs=0.005)
    assert r.max_deg == pytest.approx(157.37, abs=0.005)
    assert r.certified and r.verdict == 'certified'


@pytest.mark.parametrize('row', _toolbox_rows(), ids=lambda r: f'{r["element"]}-{r["gamma"]}')
def test_angles_equal_the_toolbox_on_its_grid(row):
    d = design_from_params(row['element'], float(row['gamma']))
    r = theta_n_test(d.controller, stage_model(), freq_hz=SPEC_GRID_HZ)
    if float(row['gamma']) == 1.0:
        # A_rho = 1: no resetting state; the toolbox computes angles anyway, we refuse
        assert not r.applicable and 'no resetting state' in r.reason
        return
    # both evaluate the same doubles; the toolbox printed 10 decimals
    assert r.min_deg == pytest.approx(float(row['min_deg']), abs=1e-6)
    assert r.max_deg == pytest.approx(float(row['max_deg']), abs=1e-6)
    if r.base_stable:
        assert r.certified == (row['certified'] == '1')
    else:
        # the toolbox does not check the base loop; on an unstable one we certify nothing
        assert r.verdict == 'base_unstable' and not r.certified


def test_model_grid_is_converged_and_ends_at_nyquist():
    d = design_from_params('cglp-gfore', 0.0)
    r = theta_n_test(d.controller, stage_model(), fs=10e3)
    assert r.band_hz == (pytest.approx(0.1), 5000.0)
    assert r.grid_check['converged'] and r.grid_check['min_max_change_deg'] < GRID_TOL_DEG
    step = r.grid_check['step_hz']
    assert np.allclose(np.diff(r.freq_hz), step)
    # independent of the refinement loop: a grid 4x finer than the one used
    fine = np.arange(0.1, 5000.0 + 1e-9, step / 4)
    r4 = theta_n_test(d.controller, stage_model(), freq_hz=fine)
    assert abs(r4.min_deg - r.min_deg) < GRID_TOL_DEG
    assert abs(r4.max_deg - r.max_deg) < GRID_TOL_DEG


def test_second_order_and_linear_controllers_are_not_applicable_never_not_certified():
    for d in (design_from_params('cglp-gsore', 0.4), design_from_params('cglp-gsore', 0.0)):
        r = theta_n_test(d.controller, stage_model())
        assert not r.applicable and r.verdict == 'not_applicable' and r.certified is None
        assert 'first-order' in r.reason and '2 states' in r.reason
    r = theta_n_test(reference_design().controller, stage_model())
    assert r.verdict == 'not_applicable' and 'linear' in r.reason
    assert r.to_dict()['curve'] == []


def test_verdict_rule():
    assert theta_n_verdict([-89.0, 10.0, 88.0])[0]            # in (-90, 180), spread < 180
    assert theta_n_verdict([1.0, 179.0, 180.5])[0]            # in (0, 270)
    assert not theta_n_verdict([-10.0, 175.0])[0]             # spread 185
    assert not theta_n_verdict([-5.0, 100.0, 200.0])[0]       # neither sector holds all
    # the branch [-90, 270), computed another way: the angle of (Nx + j Ny) taken mod 360
    rng = np.random.default_rng(1)
    c_r, loop, c_par, c_s = (rng.normal(size=2000) + 1j * rng.normal(size=2000)
                             for _ in range(4))
    got = theta_n_angles(c_r, loop, c_par, c_s)
    m1 = 1 + loop * (c_r + c_par)
    vector = (np.real(np.conj(m1) * loop * c_s * c_r)
              + 1j * np.real(np.conj(m1) * (1 + loop * c_par) * c_r))
    expected = np.mod(np.degrees(np.angle(vector)) + 90.0, 360.0) - 90.0
    np.testing.assert_allclose(got, expected, atol=1e-9)
    assert np.all((got >= -90.0) & (got < 270.0))


def test_on_dense_frf_data_equals_the_model_on_the_measured_band():
    d = design_from_params('cglp-gfore', 0.4)
    w = 2 * np.pi * np.geomspace(0.5, 4000.0, 3000)
    frf = FRFData.from_model(stage_model(), w, source='model', fs=10e3)
    on_frf = theta_n_test(d.controller, frf)
    on_model = theta_n_test(d.controller, stage_model(), freq_hz=frf.freq_hz)
    assert on_frf.source == 'frf' and on_frf.band_hz == (pytest.approx(0.5), pytest.approx(4000))
    # the FRF holds the model's response at its own points (CSV-free round trip)
    np.testing.assert_allclose(on_frf.theta_deg, on_model.theta_deg, atol=1e-9)
    assert on_frf.certified
    assert any('measured band 0.5-4000 Hz only' in n for n in on_frf.notes)
    assert not any('too coarse' in n for n in on_frf.notes)


def test_coarse_frf_data_name_the_band():
    d = design_from_params('cglp-gfore', 0.4)
    dense = np.geomspace(1.0, 30.0, 200)
    sparse = np.geomspace(30.0, 3000.0, 12)[1:]     # 6 points per decade
    frf = FRFData.from_model(stage_model(), 2 * np.pi * np.concatenate([dense, sparse]))
    r = theta_n_test(d.controller, frf)
    coarse = [n for n in r.notes if 'too coarse' in n]
    assert len(coarse) == 1 and '30-3000 Hz' in coarse[0], r.notes
    assert r.applicable      # a note, not a refusal and not a silent pass


def test_unstable_base_loop_is_not_certified():
    d = design_from_params('ri', 0.0)          # a = 1.0: its gamma = 1 counterpart is unstable
    r = theta_n_test(d.controller, stage_model())
    assert r.verdict == 'base_unstable' and not r.certified and r.base_stable is False


def test_both_verdicts_on_the_nineteen_designs():
    """
    H_beta and theta_N on the 19 designs: where they differ, for the reasons in the note.

    theta_N does not apply to the second-order CgLp nor to the gamma = 1 designs (no
    resetting state), and certifies nothing on an unstable base loop, as H_beta does not;
    on the CgLp-GFORE designs both certify (the toolbox test above pins the angles).
    """
    model = stage_model()
    designs = [reference_design()] + [design_from_params(e, g) for e in
                                      ('ri', 'cglp-gfore', 'cglp-gsore') for g in GAMMAS]
    assert len(designs) == 19
    rows = []
    for d in designs:
        h = h_beta_test(d.controller, model).verdict
        t = theta_n_test(d.controller, model, fs=10e3)
        rows.append((d.element, d.gamma, h, t.verdict, t))
    for element, gamma, h, t, res in rows:
        if element == 'linear' or gamma == 1.0:
            assert t == 'not_applicable' and h == 'certified'
        elif element == 'cglp-gsore':
            assert t == 'not_applicable'
        if h == 'base_unstable':
            assert t in ('base_unstable', 'not_applicable')
        if element == 'cglp-gfore' and gamma < 1.0:
            assert h == t == 'certified'
        if element == 'ri' and t != 'base_unstable' and gamma < 1.0:
            # the reset integrator's theta_N runs from ~0 deg (mid band) to ~180 deg
            # (towards Nyquist): the verdict is decided by hundredths of a degree
            assert abs(res.spread_deg - 180.0) < 0.02
            assert any('band edge' in n for n in res.notes)
