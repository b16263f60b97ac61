"""The seed paper's headline claims, and the command limits that decide whether they hold.

"Better tracking and precision at the same bandwidth": every CgLp-PID of the
gamma sweep beats the linear PID in both tests, while the reset integrator,
which the DF also calls better, tracks worse at low gamma.  The numbers come
from the simulator (offline) and from the ROS nodes in lockstep, never from
pasted figures.  They hold only if the amplifier limit is the stage's and does
not bind: the +/-10 V of our first round made CgLp-GSORE limit-cycle.
"""
from __future__ import annotations

import math

import pytest

from cglp_core.design import GAMMAS, SCALE_RULES, design_same_bandwidth, gamma_sweep, \
    reference_design
from cglp_core.runtime.divergence import U_LIMIT_DEFAULT
from cglp_core.sim.experiment import ExperimentConfig
from cglp_ros.lab.experiments import command_limits, run_experiment, run_sweep
from stage_sim.presets import amplifier_limit

CLAIM_GAMMAS = tuple(g for g in GAMMAS if g < 1.0)
TESTS = ('tracking', 'precision')


def _sweep_results(stage: str, saturation=None, scale_rule: str = 'paper'):
    designs = gamma_sweep('tracking', include_reference=True, scale_rule=scale_rule)
    out = {}
    for test in TESTS:
        config = ExperimentConfig(test, stage=stage, saturation=saturation)
        for d, res in zip(designs, run_sweep(designs, config)):
            out[(d.element, d.gamma, test)] = res
    return out


@pytest.fixture(scope='module')
def nominal():
    return _sweep_results('nominal')


@pytest.fixture(scope='module')
def spyder():
    return _sweep_results('spyder')


def _ratio(results, element, gamma, test):
    res = results[(element, gamma, test)]
    assert not res.diverged, f'{element} gamma={gamma} {test}: {res.message}'
    return res.e_rms_nm / results[('linear', 1.0, test)].e_rms_nm


@pytest.mark.parametrize('element', ['cglp-gfore', 'cglp-gsore'])
@pytest.mark.parametrize('test', TESTS)
def test_every_cglp_beats_the_linear_pid_on_the_nominal_stage(nominal, element, test):
    ratios = {g: _ratio(nominal, element, g, test) for g in CLAIM_GAMMAS}
    assert all(r < 1.0 for r in ratios.values()), ratios


def test_the_reset_integrator_tracks_worse_at_low_gamma(nominal):
    ratios = {g: _ratio(nominal, 'ri', g, 'tracking') for g in CLAIM_GAMMAS if g <= 0.4}
    assert all(r > 1.0 for r in ratios.values()), ratios


def test_the_nominal_stage_has_no_command_limit_anywhere(nominal):
    assert amplifier_limit('nominal') == math.inf
    assert command_limits(ExperimentConfig('precision')) == (-math.inf, math.inf)
    for res in nominal.values():
        assert res.command_limits == (-math.inf, math.inf)
        assert res.saturated_pct == 0.0


def test_the_spyder_amplifier_limit_never_binds_in_the_paper_tests(spyder):
    """All 18 sweep designs and the reference, both tests: the seed reports no saturation."""
    limit = amplifier_limit('spyder')
    assert len(spyder) == 2 * 19
    for (element, gamma, test), res in spyder.items():
        assert res.command_limits == (-limit, limit)
        assert res.peak_u < 0.9 * limit, (element, gamma, test, res.peak_u)
        assert res.saturated_pct == 0.0
        # and no design the paper ran is called diverged for its command alone
        assert res.peak_u < U_LIMIT_DEFAULT and not res.diverged


@pytest.mark.parametrize('element', ['cglp-gfore', 'cglp-gsore'])
def test_every_cglp_beats_the_linear_pid_on_the_spyder_stage(spyder, element):
    for test in TESTS:
        ratios = {g: _ratio(spyder, element, g, test) for g in CLAIM_GAMMAS}
        assert all(r < 1.0 for r in ratios.values()), (test, ratios)


def test_a_10_volt_amplifier_makes_cglp_gsore_limit_cycle_on_noisy_feedback():
    """The first round's finding, now reproduced on purpose: a saturation study."""
    ref = reference_design()
    free = ExperimentConfig('precision', stage='spyder')
    clipped = ExperimentConfig('precision', stage='spyder', saturation=10.0)
    assert command_limits(clipped) == (-10.0, 10.0)
    linear = run_experiment(ref, clipped)
    assert linear.saturated_pct == 0.0
    for gamma in (0.6, 0.4):
        d = design_same_bandwidth('cglp-gsore', gamma, ref)
        a, b = run_experiment(d, free), run_experiment(d, clipped)
        assert a.saturated_pct == 0.0 and a.e_rms_nm < linear.e_rms_nm
        # clipped: the command sits at the limit for a good share of the run and the
        # error is tens of times larger, far from the DF picture
        assert b.saturated_pct > 10.0
        assert b.e_rms_nm > 20 * a.e_rms_nm
    # CgLp-GFORE's reset spikes stay below 10 V on the same noise
    g = run_experiment(design_same_bandwidth('cglp-gfore', 0.4, ref), clipped)
    assert g.e_rms_nm < linear.e_rms_nm


def test_an_explicit_command_limit_wins_over_the_stage():
    config = ExperimentConfig('precision', stage='spyder', u_min=-5.0, u_max=7.0)
    assert command_limits(config) == (-5.0, 7.0)
    res = run_experiment(reference_design(), ExperimentConfig(
        'precision', stage='nominal', u_min=-1.0, u_max=1.0, duration=0.5))
    assert res.command_limits == (-1.0, 1.0) and res.peak_u <= 1.0 and res.saturated_pct > 0


@pytest.mark.parametrize('kwargs, match', [
    (dict(saturation=0.0), 'saturation must lie in'),
    (dict(saturation=-3.0), 'saturation must lie in'),
    (dict(saturation=math.nan), 'saturation must lie in'),
    (dict(u_min=math.nan), 'u_min must be a number'),
    (dict(u_min=3.0, u_max=2.0), 'u_min must be below u_max'),
])
def test_bad_limits_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ExperimentConfig('precision', **kwargs)


def test_the_node_defaults_are_the_cores():
    from cglp_ros import params
    controller = params.by_name(params.CONTROLLER)
    assert controller['scale_rule'].choices == SCALE_RULES
    assert controller['scale_rule'].default == SCALE_RULES[0]
    assert controller['u_limit'].default == U_LIMIT_DEFAULT


def test_controller_parameters_take_the_limit_from_the_amplifier():
    from cglp_ros import params
    base = {p.name: p.default for p in params.CONTROLLER}
    assert params.command_limits(base) == (-math.inf, math.inf)
    assert params.command_limits(base | {'amplifier_limit': 60.0}) == (-60.0, 60.0)
    assert params.command_limits(base | {'amplifier_limit': 60.0, 'u_max': 5.0}) == (-60.0, 5.0)
    by_name = params.by_name(params.CONTROLLER)
    assert 'out of range' in params.check_value(by_name['amplifier_limit'], -1.0)
    assert 'not one of paper, margin' in params.check_value(by_name['scale_rule'], 'best')
    reason = params.cross_check(params.CONTROLLER, base | {'u_min': -2.0, 'u_max': 0.0,
                                                           'amplifier_limit': 0.0})
    assert reason is None
