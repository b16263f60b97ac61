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
Reset variants in the kernel: reset band, time regularisation, trigger filter.

Independent truth: reset instants worked out by hand from the rule's
definition (module notes of :mod:`cglp_core.runtime.controller`, "Reset
variants"), written next to each sequence; and, for the closed loop, the
other copies of the loop (the offline simulator's compiled loop, the
real-time runner, a plain ``RuntimeController.step`` replay), which must give
the same numbers with every variant.
"""
from __future__ import annotations

import math

from cglp_core.design import design_from_params
from cglp_core.errors import ParameterError
from cglp_core.runtime.controller import reset_hold_samples, RuntimeController
from cglp_core.runtime.rt_runner import RealtimeRunner, SimulatedClock
from cglp_core.sim.experiment import experiment_signals, ExperimentConfig
from cglp_core.sim.simulate import simulate
from cglp_ros.lab.experiments import run_experiment
import numpy as np
import pytest
from stage_sim.hardware import EmulatedStage
from stage_sim.physics import make_stage

FS = 10e3
COUNT = 1e-7                       # one encoder count of the spyder stage, m
BACKENDS = ('numba', 'python')
#: c = 1 - exp(-2 pi f / fs) = 1/2: z_k = (z_{k-1} + e_k) / 2, easy to follow by hand
HALF_FILTER_HZ = FS * math.log(2.0) / (2.0 * math.pi)
VARIANTS = {
    'band': {'reset_band': 2 * COUNT},
    'interval': {'reset_min_interval': 1e-3},
    'filter': {'reset_filter_hz': 500.0},
    'all': {'reset_band': COUNT, 'reset_min_interval': 5e-4, 'reset_filter_hz': 2000.0},
}


@pytest.fixture(scope='module')
def gfore():
    return design_from_params('cglp-gfore', 0.4)


def reset_instants(design, counts, backend='python', **variant):
    """Return the samples at which the controller resets for the error ``counts`` (x 100 nm)."""
    rc = RuntimeController(design, fs=FS, backend=backend, **variant)
    out = []
    for k, c in enumerate(counts):
        before = rc.reset_count
        rc.step(c * COUNT)
        if rc.reset_count != before:
            out.append(k)
    return out


# ------------------------------------------------------------------ reset band
#          sample:  0  1  2  3   4  5  6  7   8   9  10 11 12 13 14 15 16
BAND_SEQ = [3, 2, 1, 0, -1, 0, 1, 0, -1, -2, -1, 0, 1, 2, 1, 2, 0]


@pytest.mark.parametrize('backend', BACKENDS)
@pytest.mark.parametrize('band_counts,expected', [
    # zero crossings, zeros keep the last sign: - at 4, + at 6, - at 8, + at 12
    (0, [4, 6, 8, 12]),
    # +1 count going down: 1 -> 0 at 3 (the 1 at 2 is on the edge: side kept);
    # -1 count going up: -2 -> -1 (edge, kept) -> 0 at 11; +1 down again: 1 -> 2 -> 0 at 16.
    # The one-count chatter 0, -1, 0, 1, 0, -1 (samples 3..8) never resets.
    (1, [3, 11, 16]),
    # +2 going down: 3 -> 2 (edge) -> 1 at 2; e never goes below -2, and the later
    # 2 -> 1 (samples 13, 14) starts on the edge: the side stayed "below" since 2.
    (2, [2]),
])
def test_reset_band_resets_at_the_hand_computed_samples(gfore, band_counts, expected, backend):
    assert reset_instants(gfore, BAND_SEQ, backend, reset_band=band_counts * COUNT) == expected


# ------------------------------------------------------------------ time regularisation
ALTERNATING = [1, -1] * 6          # a crossing at every sample from 1 on


@pytest.mark.parametrize('backend', BACKENDS)
@pytest.mark.parametrize('seq,interval_s,expected', [
    (ALTERNATING, 0.0, list(range(1, 12))),
    (ALTERNATING, 1e-4, list(range(1, 12))),       # 1 sample: at most one per sample anyway
    (ALTERNATING, 2e-4, [1, 3, 5, 7, 9, 11]),
    (ALTERNATING, 3e-4, [1, 4, 7, 10]),            # 2 and 3 are within 0.3 ms of 1, ...
    (ALTERNATING, 2.5e-4, [1, 4, 7, 10]),          # ceil(2.5) = 3 samples
    # a dropped crossing is not deferred: the sign stays + after 2, so no reset until 6
    ([1, -1, 1, 1, 1, 1, -1], 3e-4, [1, 6]),
])
def test_min_interval_drops_the_crossings_inside_it(gfore, seq, interval_s, expected, backend):
    assert reset_instants(gfore, seq, backend, reset_min_interval=interval_s) == expected


def test_hold_samples_of_a_whole_number_of_samples_is_not_rounded_up():
    assert reset_hold_samples(1e-3, 10e3) == 10          # 1e-3 * 1e4 is 10.000000000000002
    assert reset_hold_samples(0.0, 10e3) == 0
    assert reset_hold_samples(1.01e-3, 10e3) == 11


# ------------------------------------------------------------------ trigger filter
# z_k = (z_{k-1} + e_k) / 2 from z = 0:
#   e:  4    -1    -1     -1      2       2        -8         1          1         1
#   z:  2    0.5  -0.25  -0.625  0.6875  1.34375  -3.328125  -1.1640625 -0.0820313 0.4589844
FILTER_SEQ = [4, -1, -1, -1, 2, 2, -8, 1, 1, 1]


@pytest.mark.parametrize('backend', BACKENDS)
def test_trigger_filter_resets_at_the_filtered_crossings(gfore, backend):
    assert reset_instants(gfore, FILTER_SEQ, backend) == [1, 4, 6, 7]
    assert reset_instants(gfore, FILTER_SEQ, backend,
                          reset_filter_hz=HALF_FILTER_HZ) == [2, 4, 6, 9]


def test_the_filter_only_moves_the_reset_decision(gfore):
    """Between resets the controller still integrates e itself, not the filtered copy."""
    plain = RuntimeController(gfore, fs=FS, backend='python')
    shaped = RuntimeController(gfore, fs=FS, backend='python', reset_filter_hz=HALF_FILTER_HZ)
    e = [c * COUNT for c in (4, 3, 2, 1)]                  # no crossing: no reset in either
    assert [plain.step(v) for v in e] == [shaped.step(v) for v in e]


# ------------------------------------------------------------------ backends, loops
@pytest.mark.parametrize('variant', sorted(VARIANTS))
def test_numba_and_python_give_the_same_commands(gfore, variant):
    rng = np.random.default_rng(3)
    e = COUNT * np.round(rng.normal(0.0, 3.0, 3000))       # quantized: edges are hit
    out = {}
    for backend in BACKENDS:
        rc = RuntimeController(gfore, fs=FS, backend=backend, u_min=-3.0, u_max=3.0,
                               **VARIANTS[variant])
        out[backend] = (rc.step_many(e), rc.reset_count)
    np.testing.assert_array_equal(out['numba'][0], out['python'][0])
    assert out['numba'][1] == out['python'][1] > 0


@pytest.mark.parametrize('variant', sorted(VARIANTS))
@pytest.mark.parametrize('test', ['tracking', 'precision'])
def test_offline_loop_equals_a_step_by_step_replay(gfore, variant, test):
    """The simulator's compiled loop inlines the sample; RuntimeController.step calls it."""
    config = ExperimentConfig(test=test, duration=0.2, stage='spyder', skip_s=0.0,
                              **VARIANTS[variant])
    offline = run_experiment(gfore, config)
    r, u_ff, noise = experiment_signals(config)
    rc = RuntimeController(gfore, fs=FS, **VARIANTS[variant])
    stage = make_stage('spyder', FS)
    stage.reset(float(r[0]))
    u = np.empty(config.samples)
    for k in range(config.samples):
        u[k] = rc.step(r[k] - (stage.measure() + noise[k]), u_ff[k])
        stage.step(u[k])
    np.testing.assert_array_equal(offline.u, u)
    assert offline.reset_count == rc.reset_count


def test_each_variant_changes_the_precision_run(gfore):
    """
    Check that the options reach the offline loop.

    A variant that changed nothing would pass the equality tests trivially.
    """
    base = run_experiment(gfore, ExperimentConfig(test='precision', duration=0.2))
    for name, variant in VARIANTS.items():
        run = run_experiment(gfore, ExperimentConfig(test='precision', duration=0.2, **variant))
        assert run.reset_count != base.reset_count, name
        if name != 'band':     # a band far below the 5 um noise does not thin its crossings
            assert run.reset_count < base.reset_count, name


# ------------------------------------------------------------------ bumpless switch
@pytest.mark.parametrize('backend', BACKENDS)
def test_the_hold_runs_on_across_a_gamma_switch(gfore, backend):
    """
    Check that the hold carries on across a gamma switch.

    Reset at 1, switch at 2 (the old controller's decision: dropped, inside the hold),
    3 dropped by the new controller, 4 resets: the instants of the unswitched run.
    """
    rc = RuntimeController(gfore, fs=FS, backend=backend, reset_min_interval=3e-4)
    resets = []
    for k, c in enumerate(ALTERNATING):
        if k == 2:
            rc.set_gamma(0.0)
        before = rc.reset_count
        rc.step(c * COUNT)
        if rc.reset_count != before:
            resets.append(k)
    assert rc.gamma == 0.0
    assert resets == [1, 4, 7, 10]


@pytest.mark.parametrize('variant', sorted(VARIANTS))
def test_gamma_switch_with_a_variant_is_bumpless_and_the_same_in_every_loop(gfore, variant):
    """
    Check the gamma switch with a variant: bumpless, and the same in every loop.

    Switch 0.4 -> 0.1 at sample S of a tracking run with the variant on:
    the command at S is the unswitched run's; the offline loop (switch pending before
    its first sample), RuntimeController.step and the real-time runner agree.
    """
    opts = VARIANTS[variant]
    config = ExperimentConfig(test='tracking', duration=0.15, stage='nominal', skip_s=0.0,
                              **opts)
    r, u_ff, noise = experiment_signals(config)
    n, switch_at = config.samples, 700

    def replay(switch):
        rc = RuntimeController(gfore, fs=FS, **opts)
        stage = make_stage('nominal', FS)
        stage.reset(float(r[0]))
        u = np.empty(n)
        for k in range(n):
            if switch and k == switch_at:
                rc.set_gamma(0.1)
            u[k] = rc.step(r[k] - (stage.measure() + noise[k]), u_ff[k])
            stage.step(u[k])
        return u, rc

    u_base, _ = replay(False)
    u_sw, rc_sw = replay(True)
    # the bumpless state makes the new C x + D e equal the old one up to roundoff:
    # two sums of <= 8 terms of up to ~1e3 |u| (at most 700 measured in
    # test_runtime's switch), 2 * 8 * 1e3 eps = 3.6e-12 relative; a switch that
    # is not bumpless jumps by volts
    assert u_sw[switch_at] == pytest.approx(u_base[switch_at],
                                            rel=2 * 8 * 1e3 * np.finfo(float).eps)
    np.testing.assert_array_equal(u_sw[:switch_at], u_base[:switch_at])
    assert rc_sw.reset_variant == pytest.approx({'reset_band': 0.0, 'reset_min_interval': 0.0,
                                                 'reset_filter_hz': 0.0, **opts})
    # the offline loop with the switch pending at its first sample, vs the replay
    sim_rc = RuntimeController(gfore, fs=FS, **opts)
    stage = make_stage('nominal', FS)
    sim_rc.set_gamma(0.1)
    offline = simulate(sim_rc, r, u_ff, noise, plant=stage, skip_s=0.0)
    rc = RuntimeController(gfore, fs=FS, **opts)
    stage = make_stage('nominal', FS)
    stage.reset(float(r[0]))
    rc.set_gamma(0.1)
    u = np.empty(n)
    for k in range(n):
        u[k] = rc.step(r[k] - (stage.measure() + noise[k]), u_ff[k])
        stage.step(u[k])
    np.testing.assert_array_equal(offline.u, u)
    # the real-time runner's packed switch (rt_runner.apply_switch), armed before tick 0
    run = RealtimeRunner(RuntimeController(gfore, fs=FS, **opts),
                         EmulatedStage(preset='nominal', initial_position=float(r[0])),
                         r, u_ff, noise, engine='numba', clock=SimulatedClock(), n_ticks=n)
    run.request_gamma(0.1)
    assert run.run() == n
    # the numba tick runs the same kernels in the same order as the loop above, on
    # this machine in this run: the same bits
    np.testing.assert_array_equal(run.ring.drain()[:, 5], u)


@pytest.mark.parametrize('engine', ['numba', 'python'])
def test_realtime_runner_with_a_variant_equals_the_offline_simulator(gfore, engine):
    opts = VARIANTS['all']
    config = ExperimentConfig(test='precision', duration=0.2, stage='spyder', skip_s=0.0,
                              **opts)
    offline = run_experiment(gfore, config)
    r, u_ff, noise = experiment_signals(config)
    run = RealtimeRunner(RuntimeController(gfore, fs=FS, **opts),
                         EmulatedStage(preset='spyder', initial_position=float(r[0])),
                         r, u_ff, noise, engine=engine, clock=SimulatedClock(),
                         n_ticks=config.samples)
    assert run.run() == config.samples
    tel = run.ring.drain()
    # the runner's tick calls the offline simulator's kernels in its loop order, on
    # this machine in this run: the same bits
    np.testing.assert_array_equal(tel[:, 4], offline.e)
    np.testing.assert_array_equal(tel[:, 5], offline.u)


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize('kwargs,name', [
    ({'reset_band': -1e-7}, 'reset_band'),
    ({'reset_band': float('nan')}, 'reset_band'),
    ({'reset_min_interval': -1e-3}, 'reset_min_interval'),
    ({'reset_min_interval': 'x'}, 'reset_min_interval'),
    ({'reset_filter_hz': -1.0}, 'reset_filter_hz'),
    ({'reset_filter_hz': 6000.0}, 'reset_filter_hz'),        # above Nyquist at 10 kHz
])
def test_bad_variant_is_rejected_by_name(gfore, kwargs, name):
    with pytest.raises(ParameterError, match=name):
        RuntimeController(gfore, fs=FS, **kwargs)
    with pytest.raises(ParameterError, match=name):
        ExperimentConfig(test='precision', **kwargs)


@pytest.mark.parametrize('flag', ['--reset-band=-1e-07', '--reset-min-interval=-0.001'])
def test_a_negative_band_or_interval_flag_is_one_line_naming_it(capsys, flag):
    from cglp_ros.cli import main
    with pytest.raises(SystemExit) as exc:
        main(['simulate', 'cglp-gfore', '--gamma', '0.4', '--test', 'precision', flag])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and flag.split('=')[0] in err and 'out of range' in err


def test_a_negative_band_is_a_rejected_parameter_set_with_its_reason():
    """The controller node's set-parameters callback answers check_update's reason."""
    from types import SimpleNamespace

    from cglp_ros import params as P
    current = {p.name: p.default for p in P.CONTROLLER}
    for name, bad in (('reset_band', -1e-7), ('reset_min_interval', -1e-3),
                      ('reset_filter_hz', 6000.0)):          # above Nyquist at 10 kHz
        new, reason = P.check_update(P.CONTROLLER, current,
                                     [SimpleNamespace(name=name, value=bad)], configurable=True)
        assert new is current and reason and name in reason
    new, reason = P.check_update(P.CONTROLLER, current,
                                 [SimpleNamespace(name='reset_band', value=2e-7)],
                                 configurable=True)
    assert reason is None and new['reset_band'] == 2e-7


# ------------------------------------------------------------------ ROS lockstep
@pytest.mark.timeout(180)
@pytest.mark.parametrize('test,variant', [('precision', 'all'), ('tracking', 'band')])
def test_lockstep_ros_run_with_a_variant_equals_the_offline_simulator(ros_domain_id, test,
                                                                      variant):
    pytest.importorskip('rclpy')
    from cglp_ros.bringup import run_lockstep
    opts = VARIANTS[variant]
    ref = run_experiment(design_from_params('cglp-gsore', 0.4),
                         ExperimentConfig(test=test, duration=0.3, stage='spyder', **opts))
    res = run_lockstep('cglp-gsore', 0.4, test, 0.3, stage='spyder',
                       params={f'controller.{k}': v for k, v in opts.items()})
    assert res.samples == ref.samples == 3000 and res.controller_state == 'active'
    np.testing.assert_array_equal(res.e, ref.e)
    np.testing.assert_array_equal(res.u, ref.u)
    plain = run_experiment(design_from_params('cglp-gsore', 0.4),
                           ExperimentConfig(test=test, duration=0.3, stage='spyder'))
    assert not np.array_equal(plain.u, ref.u)          # the variant reached the node


# ------------------------------------------------------------------ predict --validate
def test_validation_takes_a_variants_reset_instants_from_the_controller(gfore):
    """
    Check that --validate takes a variant's reset instants from the controller.

    --validate locates the resets in e: by the sign rule without a variant, by replaying
    the controller with one; both agree where they must, and the replay gives the hand-
    computed band instants.
    """
    from cglp_ros.lab.predict_validate import _replayed_reset_samples, _reset_samples
    e = COUNT * np.asarray(BAND_SEQ, dtype=float)
    assert list(_replayed_reset_samples(gfore, FS, e, reset_band=COUNT)) == [3, 11, 16]
    rng = np.random.default_rng(5)
    noisy = COUNT * np.round(rng.normal(0.0, 2.0, 2000))
    np.testing.assert_array_equal(_replayed_reset_samples(gfore, FS, noisy),
                                  _reset_samples(noisy, 0.0))


def test_validation_with_regularisation_gives_the_two_resets_the_prediction_assumes():
    """
    Check that regularisation leaves the two resets the prediction assumes.

    CgLp-GSORE gamma 0.4 at 20 Hz chatters (6 resets per period); a 5 ms hold (a fifth
    of the 50 ms period) leaves the two main ones, and the simulated max|e|/|r| moves
    toward the pseudo-sensitivity, which assumes exactly those two.
    """
    from cglp_ros.lab.predict_validate import validate_prediction
    design = design_from_params('cglp-gsore', 0.4)
    plain, = validate_prediction(design, [20.0])
    held, = validate_prediction(design, [20.0], reset_min_interval=5e-3)
    assert plain['resets_per_period'] > 4.0
    assert held['resets_per_period'] == held['main_resets_per_period'] == 2.0
    assert abs(held['rel_error']) < abs(plain['rel_error'])
