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

"""Controllers and both design procedures (SPEC section 3)."""
from __future__ import annotations

from cglp_core import design as dz
from cglp_core.analysis.loop import gain_db_at, open_loop_df, phase_margin
from cglp_core.model.controllers import make_controller
from cglp_core.model.describing_function import describing_function
import control
import numpy as np
import pytest

PLANT = control.tf([1.429e2], [175.9, 7738, 1.361e6])     # SPEC section 4, in m/V
WC = 2 * np.pi * 100
W = np.geomspace(1, 1e5, 200)
EPS = np.finfo(float).eps
# state-space DF against python-control's polynomials: (jw I - A) has the
# integrator's pole at 0 and the filter's at wf = 10 wc, so it is conditioned
# up to (w + wf) / w ~ 6e3 at the lowest w; 8 eps of that is 1e-11 (measured
# 5e-15), while a corner 0.1 % off moves the response by 1e-3
DF_RTOL = 8 * EPS * (1 + 10 * WC / W[0])
# a = tan((phase + 90 deg) / 2) of a phase budget made of angles of loop DFs:
# da / a = 1.6 dphi, dphi ~ 10 eps over ~100 operations; 256 eps (measured 8.5
# eps between the two rules' paths); a budget 0.01 deg off moves a by 3e-4
SCALE_REL = 256 * EPS


def spec_pid(kp, a, wc=WC):
    """Write out SPEC's linear PID from its formula."""
    s = control.tf('s')
    wi, wf, wd, wt = wc / 10, 10 * wc, wc / a, a * wc
    return kp * (s + wi) / s * (1 + s / wd) / (1 + s / wt) / (1 + s / wf)


def test_linear_controller_is_the_spec_pid():
    c = make_controller('linear', WC, 2.9, 1234.0)
    np.testing.assert_allclose(describing_function(c, W), spec_pid(1234.0, 2.9)(1j * W),
                               rtol=DF_RTOL)


def test_first_order_cglp_pid_at_gamma_one_is_the_linear_pid():
    c = make_controller('cglp-gfore', WC, 2.9, 1234.0, gamma=1.0)
    np.testing.assert_allclose(describing_function(c, W), spec_pid(1234.0, 2.9)(1j * W),
                               rtol=DF_RTOL)
    d = dz.design_same_bandwidth('cglp-gfore', 1.0, plant=PLANT)
    assert d.scale_a == pytest.approx(2.9, rel=SCALE_REL)
    ri = dz.design_same_bandwidth('ri', 1.0, plant=PLANT)
    assert ri.scale_a == pytest.approx(2.9, rel=SCALE_REL)


def test_reference_design_crossover_and_margin_from_the_formula():
    ref = dz.reference_design(plant=PLANT)
    loop = spec_pid(ref.kp, 2.9) * PLANT
    assert abs(loop(1j * WC)) == pytest.approx(1.0, rel=1e-9)
    gm, pm, wg, wp = control.margin(loop)
    assert ref.pm_deg == pytest.approx(pm, abs=1e-6)
    assert ref.g_pre_db == pytest.approx(20 * np.log10(abs(loop(1j * dz.W_HIGH))), abs=1e-9)


def test_pm_deg_solves_the_reference_scale():
    ref = dz.reference_design(plant=PLANT, pm_deg=30.0)
    assert ref.pm_deg == pytest.approx(30.0, abs=1e-6)
    assert ref.scale_a < 2.9 and ref.scale_a > 1.0


@pytest.mark.parametrize('element', ['ri', 'cglp-gfore', 'cglp-gsore'])
@pytest.mark.parametrize('gamma', [0.8, 0.4, 0.0])
def test_same_bandwidth_design_keeps_crossover_and_margin_with_less_derivative(element, gamma):
    ref = dz.reference_design(plant=PLANT)
    d = dz.design_same_bandwidth(element, gamma, ref, PLANT)
    L = open_loop_df(d.controller, PLANT, [WC])[0]
    assert abs(L) == pytest.approx(1.0, rel=1e-9)
    assert d.phase_lead_deg > 0
    assert d.scale_rule == 'paper' and d.target_pm_deg == pytest.approx(ref.pm_deg, abs=1e-9)
    # SPEC step 5 exactly, for every element: derivative phase = reference's - Ph_nl.
    ref_phase = np.degrees(np.arctan(2.9) - np.arctan(1 / 2.9))
    got = np.degrees(np.arctan(d.scale_a) - np.arctan(1 / d.scale_a))
    assert got == pytest.approx(ref_phase - d.phase_lead_deg, abs=1e-6)
    assert d.scale_a < 2.9
    if element == 'cglp-gsore':
        # the lead filter's second pole at wf = 10 wc is not paid for: atan(0.1) short
        assert d.pm_deg == pytest.approx(ref.pm_deg - np.degrees(np.arctan(0.1)), abs=1e-6)
    else:
        assert d.pm_deg == pytest.approx(ref.pm_deg, abs=1e-6)
    m = dz.design_same_bandwidth(element, gamma, ref, PLANT, scale_rule='margin')
    assert m.pm_deg == pytest.approx(ref.pm_deg, abs=1e-6)
    assert m.scale_rule == 'margin'
    if element != 'cglp-gsore':   # RI and GFORE: their gamma = 1 counterpart is the PID
        assert m.scale_a == pytest.approx(d.scale_a, rel=SCALE_REL)


@pytest.mark.parametrize('element', dz.SWEEP_ELEMENTS)
def test_paper_rule_gives_the_reference_scale_at_gamma_one(element):
    """Seed Table I, first row: a = 2.9 at gamma = 1 for every element."""
    ref = dz.reference_design(plant=PLANT)
    assert dz.design_same_bandwidth(element, 1.0, ref, PLANT).scale_a == pytest.approx(2.9,
                                                                                       rel=1e-9)
    margin = dz.design_same_bandwidth(element, 1.0, ref, PLANT, scale_rule='margin').scale_a
    if element == 'cglp-gsore':
        # pays atan(0.1) more: 2 atan(a) - 90 = 51.94 + 5.71 deg -> a = 3.45
        assert margin == pytest.approx(np.tan(np.radians(2 * np.degrees(np.arctan(2.9))
                                                         + np.degrees(np.arctan(0.1))) / 2),
                                       rel=1e-3)
    else:
        assert margin == pytest.approx(2.9, rel=1e-9)


def test_unknown_scale_rule_is_refused():
    with pytest.raises(ValueError, match="scale_rule must be one of paper, margin; got 'x'"):
        dz.design_same_bandwidth('cglp-gfore', 0.4, plant=PLANT, scale_rule='x')


@pytest.mark.parametrize('element', ['ri', 'cglp-gfore', 'cglp-gsore'])
@pytest.mark.parametrize('rule', dz.SCALE_RULES)
def test_more_bandwidth_design_matches_reference_precision(element, rule):
    ref = dz.reference_design(plant=PLANT)
    d = dz.design_more_bandwidth(element, 0.4, ref, PLANT, scale_rule=rule)
    assert d.g_pre_db == pytest.approx(ref.g_pre_db, abs=1e-6)
    short = np.degrees(np.arctan(0.1)) if (element, rule) == ('cglp-gsore', 'paper') else 0.0
    assert d.pm_deg == pytest.approx(ref.pm_deg - short, abs=0.05)
    assert gain_db_at(d.controller, PLANT, dz.W_HIGH) == pytest.approx(ref.g_pre_db, abs=1e-6)
    assert d.wc > ref.wc


def test_ri_phase_lead_is_the_clegg_lag_reduction():
    d = dz.design_same_bandwidth('ri', 0.0, plant=PLANT)
    assert d.phase_lead_deg == pytest.approx(np.degrees(np.arctan(4 / np.pi)), abs=1e-9)


def test_sweep_has_eighteen_designs_in_order():
    designs = dz.gamma_sweep(plant=PLANT)
    assert [(d.element, d.gamma) for d in designs] == [
        (e, g) for e in dz.SWEEP_ELEMENTS for g in dz.GAMMAS]
    for d in designs:
        assert set(d.to_dict()) == {'element', 'gamma', 'beta', 'alpha', 'phase_lead_deg',
                                    'scale_a', 'kp', 'wc_hz', 'pm_deg', 'target_pm_deg',
                                    'g_pre_db', 'scale_rule'}


def test_phase_margin_reads_a_known_linear_loop():
    # Pure integrator plant with unit gain: crossover 1 rad/s, margin 90 deg.
    c = make_controller('linear', 1.0, 1.0, 1.0)
    margins = phase_margin(c, (np.array([1.0]), np.array([1.0])), 1.0)
    loop = spec_pid(1.0, 1.0, 1.0)
    gm, pm, wg, wp = control.margin(loop)
    assert margins.pm_deg == pytest.approx(pm, abs=1e-6)
    assert margins.wc == pytest.approx(wp, rel=1e-6)


@pytest.mark.parametrize('kwargs,match', [
    ({'element': 'nope'}, 'element must be one of'),
    ({'gamma': 1.5}, 'gamma must lie in'),
    ({'scale_a': -1.0}, 'scale_a must be'),
    ({'kp': 0.0}, 'kp must be'),
    ({'wc': np.nan}, 'wc must be'),
    ({'wf_ratio': 0.5}, 'wf_ratio must exceed'),
])
def test_bad_controller_arguments_name_the_parameter(kwargs, match):
    args = {'element': 'cglp-gfore', 'wc': WC, 'scale_a': 2.0, 'kp': 1.0, 'gamma': 0.5}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        make_controller(**args)


def test_unreachable_margin_is_a_clear_error():
    with pytest.raises(ValueError, match='pm_deg must lie in'):
        dz.design_for_phase_margin('cglp-gfore', 0.5, 95.0, plant=PLANT)
    with pytest.raises(ValueError, match='lead-lag must give a phase'):
        dz.scale_for_phase(95.0)
    assert dz.scale_for_phase(0.0) == pytest.approx(1.0)


@pytest.mark.filterwarnings('ignore::RuntimeWarning')
def test_an_unusable_reference_is_named_not_its_consequence():
    """At a crossover far below the stage's, the reference PID has a negative margin."""
    from cglp_core.errors import DesignError
    ref = dz.reference_design(wc=2 * np.pi * 1e-3)
    assert ref.pm_deg < 0                               # the fact the message must name
    with pytest.raises(DesignError, match=r'reference linear PID \(wc = 0.001 Hz.*phase margin '
                                          r'of -\d+\.\d deg'):
        dz.design_from_params('cglp-gfore', 0.3, wc_hz=1e-3)
    with pytest.raises(DesignError, match='reference linear PID'):
        dz.design_from_params('ri', 0.3, wc_hz=1e-3, goal='bandwidth')
