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
Test the sample protocol without DDS.

Every fault case of the ROS tests on SampleLoop and StageStepper, the robustness
rules of issue 13 and property tests.

The truth each test compares with is independent of the loop: the offline
simulator (:func:`cglp_core.sim.simulate.simulate`), a plain
``RuntimeController.step`` replay, or the count of the events the test injected.
Time is an argument of the loop, so stalls happen exactly when a test says.
"""
from __future__ import annotations

import math

from cglp_core.errors import ParameterError
from cglp_core.runtime.controller import RuntimeController
from cglp_core.runtime.sample_loop import (
    Command,
    COUNTERS,
    ERROR,
    JUMP_CONFIRM,
    LoopConfig,
    max_sample_index,
    MeasurementNoise,
    OK,
    SampleLoop,
    WARN,
)
from cglp_core.sim.experiment import experiment_signals, ExperimentConfig
import numpy as np
import pytest
from stage_sim.physics import make_stage
from stage_sim.stepper import StageStepper, STARTUP_GRACE_S, StepperConfig
from stage_sim.stepper import WARN as STAGE_WARN

FS = 10e3
TS = 1.0 / FS
N = 600


# ---------------------------------------------------------------- helpers
def controller(element='cglp-gfore', gamma=0.5, **kw):
    return RuntimeController.from_params(element, None if element == 'linear' else gamma,
                                         fs=FS, **kw)


def tracking(n=N):
    r, u_ff, _ = experiment_signals(ExperimentConfig(test='tracking', duration=n / FS, fs=FS,
                                                     skip_s=0.0))
    return r, u_ff


def plant(position):
    st = make_stage('nominal', FS)
    st.reset(position)
    return st


class Driver:
    """
    Plays stage and trajectory for a SampleLoop: r_k, then y_k, then steps with u_k.

    ``t`` is the test's clock; each sample advances it by one sample period.
    """

    def __init__(self, element='cglp-gfore', gamma=0.5, activate=True, ctrl=None, **config):
        self.events = []
        self.ctrl = controller(element, gamma) if ctrl is None else ctrl
        config.setdefault('fs', FS)
        self.loop = SampleLoop(self.ctrl, LoopConfig(**config), self.events.append)
        self.t = 0.0
        self.u, self.e = {}, {}
        if activate:
            self.take(self.loop.activate(self.t))

    def take(self, cmd):
        if cmd is not None:
            assert isinstance(cmd, Command)
            self.u.setdefault(cmd.k, cmd.u)
            if cmd.e is not None:
                self.e[cmd.k] = cmd.e
        return cmd

    def reference(self, k, r, ff=0.0):
        return self.take(self.loop.on_reference(k, r, ff, self.t))

    def measurement(self, k, y):
        return self.take(self.loop.on_measurement(k, y, self.t))

    def step(self, k, y, r, ff=0.0):
        """r_k and y_k; returns u_k (None if the loop gave no command for k now)."""
        self.t += TS
        cmds = [self.reference(k, r, ff), self.measurement(k, y)]
        for cmd in cmds:
            if cmd is not None and cmd.k == k:
                return cmd.u
        return None

    def run(self, r, ff, start, stop, st, y_override=None):
        us = []
        for k in range(start, stop):
            y = st.measure()
            if y_override is not None and k in y_override:
                y = y_override[k]
            u = self.step(k, y, r[k], ff[k])
            assert u is not None, f'no command for sample {k}'
            us.append(u)
            st.step(u)
        return us

    def messages(self, level=None):
        return [ev.message for ev in self.events if level is None or ev.level == level]


def offline(rc, r, ff, start, stop, st, skip=(), events=None):
    """Run the same loop with RuntimeController.step and nothing else (the truth)."""
    us = []
    for k in range(start, stop):
        if events and k in events:
            events[k](rc)
        y = st.measure()
        u = 0.0 if k in skip else rc.step(r[k] - y, ff[k])
        us.append(u)
        st.step(u)
    return us


# ---------------------------------------------------------------- configuration
@pytest.mark.parametrize('name, value, match', [
    ('fs', 0.5, r'fs must be a number in \[1, 1e\+06\] Hz'),
    ('stall_timeout_s', 0.0, r'stall_timeout_s must be a number in \(0, 3600\] s'),
    ('e_limit', -1.0, r'e_limit must be a number in \(0, inf\] m'),
    ('hold_samples', 0, r'hold_samples must be an integer in \[1,'),
    ('noise_amplitude', 1.0, r'noise_amplitude must be a number in \[0, 0.001\] m'),
    ('window', 0, r'window must be an integer in \[1,'),
    ('n_samples', -1, r'n_samples must be an integer in \[0,'),
    ('restart_gap_s', math.nan, r'restart_gap_s must be a number'),
    ('pause_repair_s', -0.1, r'pause_repair_s must be a number in \[0, 3600\] s'),
])
def test_bad_config_names_the_parameter_and_its_range(name, value, match):
    with pytest.raises(ParameterError, match=match):
        LoopConfig(**{name: value})


def test_update_rejects_bad_values_without_changing_anything():
    d = Driver()
    before = d.loop.config
    with pytest.raises(ParameterError, match='e_limit'):
        d.loop.update(e_limit=0.0)
    with pytest.raises(ParameterError, match='noise_amplitude cannot change'):
        d.loop.update(noise_amplitude=1e-6)
    assert d.loop.config is before
    d.loop.update(stall_timeout_s=2.0)
    assert d.loop.config.stall_timeout_s == 2.0 and d.loop.config.e_limit == before.e_limit


def test_defaults_per_mode():
    assert LoopConfig(lockstep=True).window == 1 and not LoopConfig(lockstep=True).follow_jumps
    rt = LoopConfig(lockstep=False, stall_samples=20.0)
    assert rt.window == 200 and rt.follow_jumps


# ---------------------------------------------------------------- the loop closes
def test_lockstep_loop_equals_the_replay_and_waits_for_the_reference():
    r, ff = tracking()
    d = Driver()
    st = plant(r[0])
    us = []
    for k in range(N):                                   # y_k first this time: it waits
        d.t += TS
        assert d.measurement(k, st.measure()) is None
        cmd = d.reference(k, r[k], ff[k])
        assert cmd is not None and cmd.k == k and cmd.t_sample == d.t
        us.append(cmd.u)
        st.step(cmd.u)
    assert us == offline(controller(), r, ff, 0, N, plant(r[0]))
    status = d.loop.status()
    assert status['samples'] == N and status['sample'] == N - 1
    assert all(status[c] == 0 for c in COUNTERS if c != 'saturated_samples')
    assert d.e == {k: r[k] - y for k, y in enumerate(_measurements(us, r[0]))}


def _measurements(us, y0):
    st = plant(y0)
    ys = []
    for u in us:
        ys.append(st.measure())
        st.step(u)
    return ys


def test_lockstep_with_the_stage_stepper_equals_the_offline_simulator_to_the_bit():
    """
    Run the ROS lockstep loop (test_ros_lockstep) without DDS.

    SampleLoop + StageStepper on the spyder stage with injected noise against
    cglp_core.sim.simulate.
    """
    from cglp_core.design import design_from_params
    from cglp_ros.lab.experiments import command_limits, make_plant, run_experiment
    config = ExperimentConfig(test='precision', duration=0.3, stage='spyder', seed=3)
    r, u_ff, noise = experiment_signals(config)
    assert np.any(noise != 0.0)
    design = design_from_params('cglp-gsore', 0.2)
    ref = run_experiment(design, config)
    u_min, u_max = command_limits(config)
    rc = RuntimeController(design, fs=config.fs, u_min=u_min, u_max=u_max)
    div = config.divergence()
    loop = SampleLoop(rc, LoopConfig(fs=config.fs, n_samples=r.size,
                                     noise_amplitude=config.noise_amplitude,
                                     noise_seed=config.seed, e_limit=div.e_limit,
                                     u_limit=div.u_limit, hold_samples=div.hold_samples))
    stage = StageStepper(make_plant(config),
                         StepperConfig(fs=config.fs, n_samples=r.size,
                                       initial_position=float(r[0])))
    loop.activate(0.0)
    sample = stage.start(0.0)
    e, u = [], []
    while sample is not None:
        k = sample.k
        loop.on_reference(k, r[k], u_ff[k], 0.0)
        cmd = loop.on_measurement(k, sample.y, 0.0)
        e.append(cmd.e)
        u.append(cmd.u)
        sample = stage.on_command(cmd.k, cmd.u, 0.0)
    assert stage.finished and stage.k == r.size == ref.samples
    np.testing.assert_array_equal(np.array(e), ref.e)
    np.testing.assert_array_equal(np.array(u), ref.u)


# ---------------------------------------------------------------- faults (test_ros_controller)
def test_rejected_gamma_leaves_the_controller_untouched():
    r, ff = tracking()
    d = Driver()
    st = plant(r[0])
    us = d.run(r, ff, 0, 300, st)
    for bad in (2.0, -1.0):
        with pytest.raises(ParameterError, match='gamma'):
            d.loop.set_gamma(bad)
    us += d.run(r, ff, 300, N, st)
    assert d.loop.gamma_switches == []
    assert us == offline(controller(), r, ff, 0, N, plant(r[0]))


def test_live_gamma_change_is_bumpless_and_switches_at_the_next_sample():
    r, ff = tracking()
    d = Driver()
    st = plant(r[0])
    us = d.run(r, ff, 0, 300, st)
    d.loop.set_gamma(0.2)
    us += d.run(r, ff, 300, N, st)
    assert d.loop.gamma_switches == [300] and d.ctrl.gamma == pytest.approx(0.2)
    assert us == offline(controller(), r, ff, 0, N, plant(r[0]),
                         events={300: lambda rc: rc.set_gamma(0.2)})


def test_realtime_prepared_gamma_switches_where_it_is_armed():
    r, ff = tracking()
    d = Driver(lockstep=False, stall_samples=1000.0)
    st = plant(r[0])
    us = d.run(r, ff, 0, 200, st)
    prepared = d.ctrl.prepare_gamma(0.2)               # the node's worker thread does this
    us += d.run(r, ff, 200, 300, st)                   # the old controller meanwhile
    d.loop.set_prepared(prepared)
    us += d.run(r, ff, 300, N, st)
    assert d.loop.gamma_switches == [300]
    assert us == offline(controller(), r, ff, 0, N, plant(r[0]),
                         events={300: lambda rc: rc.set_gamma(0.2)})
    with pytest.raises(ParameterError, match='prepare_gamma'):
        d.loop.set_prepared('not a design')
    assert d.loop.gamma_switches == [300] and d.loop.status()['late_references'] == 0


def _gated_prepare(ctrl, fail=None):
    """Hold ``ctrl.prepare_gamma`` in its worker until the test releases it."""
    import threading
    release, entered = threading.Event(), threading.Event()
    original = ctrl.prepare_gamma

    def gated(gamma):
        entered.set()
        assert release.wait(60.0), 'never released'
        if fail is not None:
            raise fail
        return original(gamma)

    ctrl.prepare_gamma = gated
    return release, entered


def test_background_redesign_switches_at_the_first_sample_after_it_is_armed():
    from cglp_core.runtime.sample_loop import BackgroundRedesign
    r, ff = tracking()
    d = Driver(lockstep=False, stall_samples=1000.0)
    redesign = BackgroundRedesign(d.loop)
    st = plant(r[0])
    us = d.run(r, ff, 0, 200, st)
    release, entered = _gated_prepare(d.ctrl)
    redesign.request(0.2)
    assert entered.wait(60.0) and redesign.drain() == []    # still redesigning
    us += d.run(r, ff, 200, 300, st)                        # the old controller runs on
    release.set()
    redesign.worker.join(60.0)
    assert redesign.waiting and redesign.drain() == [(0.2, None)] and not redesign.waiting
    us += d.run(r, ff, 300, N, st)
    assert d.loop.gamma_switches == [300] and d.ctrl.gamma == pytest.approx(0.2)
    assert us == offline(controller(), r, ff, 0, N, plant(r[0]),
                         events={300: lambda rc: rc.set_gamma(0.2)})


def test_background_redesign_failure_and_superseded_requests_keep_the_controller():
    from cglp_core.runtime.sample_loop import BackgroundRedesign
    d = Driver(lockstep=False, stall_samples=1000.0)
    redesign = BackgroundRedesign(d.loop)
    release, entered = _gated_prepare(d.ctrl, fail=ValueError('no phase margin left'))
    redesign.request(0.3)
    release.set()
    redesign.worker.join(60.0)
    (gamma, exc), = redesign.drain()
    assert gamma == 0.3 and 'no phase margin' in str(exc)
    assert d.ctrl.gamma == 0.5 and d.loop.gamma_switches == []
    # two requests: only the newer one is armed
    del d.ctrl.prepare_gamma                                 # the real redesign again
    redesign.request(0.4)
    first = redesign.worker
    redesign.request(0.2)
    first.join(60.0)
    redesign.worker.join(60.0)
    assert redesign.drain() == [(0.2, None)]
    d.step(0, 0.0, 1e-6)
    assert d.ctrl.gamma == pytest.approx(0.2) and d.loop.gamma_switches == [0]


def test_nonfinite_measurement_gives_zero_volts_and_recovers():
    r, ff = tracking()
    d = Driver()
    st = plant(r[0])
    bad = {k: (math.nan if k % 2 else math.inf) for k in range(200, 205)}
    us = d.run(r, ff, 0, N, st, y_override=bad)
    assert [us[k] for k in bad] == [0.0] * len(bad)
    assert not any(k in d.e for k in bad)
    errors = [m for m in d.messages(ERROR) if 'non-finite measurement' in m]
    assert len(errors) == 1                             # one event per fault, not per sample
    assert 'recovered at sample 205' in d.messages(OK)[-1]
    assert us == offline(controller(), r, ff, 0, N, plant(r[0]), skip=bad)
    s = d.loop.status()
    assert s['nonfinite_measurements'] == s['faulted_samples'] == len(bad)
    assert s['samples'] == N - len(bad) and len(d.e) == N - len(bad)


def test_nonfinite_reference_and_feedforward():
    r, ff = tracking()
    r, ff = r.copy(), ff.copy()
    r[100], ff[101] = math.nan, math.inf
    d = Driver()
    us = d.run(r, ff, 0, 200, plant(r[0]))
    assert us[100] == us[101] == 0.0 and all(math.isfinite(u) for u in us)
    assert d.loop.counts['nonfinite_references'] == 2
    assert any('non-finite reference' in m for m in d.messages(ERROR))


def test_duplicate_and_out_of_order_samples_are_ignored_and_counted():
    r, ff = tracking()
    d = Driver()
    st = plant(r[0])
    us = d.run(r, ff, 0, 50, st)
    assert d.measurement(49, 0.0) is None               # duplicate
    assert d.measurement(20, 0.0) is None               # out of order
    assert d.reference(49, 0.0) is None                 # a late reference
    us += d.run(r, ff, 50, 100, st)
    c = d.loop.counts
    assert (c['duplicate_samples'], c['out_of_order_samples'], c['late_references']) == (1, 1, 1)
    assert us == offline(controller(), r, ff, 0, 100, plant(r[0]))


def test_duplicate_reference_keeps_the_first():
    d = Driver()
    d.reference(0, 1e-6)
    d.reference(0, 5e-6)
    cmd = d.measurement(0, 0.0)
    assert cmd.e == 1e-6 and d.loop.counts['duplicate_references'] == 1


def test_stalled_trajectory_is_reported_and_waited_for_in_lockstep():
    """Lockstep: no reference is an ERROR naming the trajectory; the run resumes unchanged."""
    r, ff = tracking()
    d = Driver(stall_timeout_s=0.1)
    st = plant(r[0])
    us = d.run(r, ff, 0, 100, st)
    d.t += TS
    assert d.measurement(100, st.measure()) is None     # y_100 without r_100: waits
    assert d.loop.check_stall(d.t + 0.05) is None
    assert d.loop.check_stall(d.t + 0.1) is None        # not yet (the limit is "more than")
    assert d.loop.check_stall(d.t + 0.1 + 1e-9) is None  # no 0 V: the stage waits too
    assert 'trajectory stalled' in d.messages(ERROR)[-1]
    assert 'sample 100' in d.messages(ERROR)[-1]
    assert d.loop.check_stall(d.t + 0.15) is None and len(d.messages(ERROR)) == 1
    assert d.loop.waiting_for == 'reference r_100 (trajectory)'
    d.t += 0.2
    cmd = d.reference(100, r[100], ff[100])             # the trajectory is back
    assert cmd.k == 100 and cmd.e == r[100] - st.measure()
    assert 'recovered at sample 100' in d.messages(OK)[-1]
    us.append(cmd.u)
    st.step(cmd.u)
    us += d.run(r, ff, 101, 200, st)
    assert us == offline(controller(), r, ff, 0, 200, plant(r[0]))   # nothing lost
    c = d.loop.counts
    assert c['faulted_samples'] == 0 and c['stalls'] == 1


def test_stalled_trajectory_holds_zero_volts_in_realtime():
    d = Driver(lockstep=False, stall_timeout_s=0.1, stall_samples=2)
    for k in range(3):
        assert d.step(k, 0.0, 1e-6) is not None
    cmd = d.measurement(6, 0.0)                          # r_6 missing, newest r_2: stalled
    assert cmd == Command(6, 0.0, None, d.t) and 'trajectory stalled' in d.messages(ERROR)[-1]
    assert 'holding 0 V' in d.messages(ERROR)[-1]


@pytest.mark.parametrize('lockstep', [True, False])
def test_stalled_stage_is_reported_once(lockstep):
    """Realtime: 0 V stamped with the last sample; lockstep: no command (the stage stands)."""
    r, ff = tracking()
    d = Driver(stall_timeout_s=0.1, lockstep=lockstep, stall_samples=1e6)
    st = plant(r[0])
    d.run(r, ff, 0, 50, st)
    assert d.loop.check_stall(d.t + 0.05) is None
    cmd = d.loop.check_stall(d.t + 0.2)
    assert cmd == (None if lockstep else Command(49, 0.0, None))
    assert 'stage stalled' in d.messages(ERROR)[-1] and 'sample 50' in d.messages(ERROR)[-1]
    assert d.loop.check_stall(d.t + 0.4) is None        # one report per stall
    assert d.loop.counts['stalls'] == 1
    d.t += 0.4
    d.run(r, ff, 50, 60, st)
    assert 'recovered at sample 50' in d.messages(OK)[-1]


def test_no_stage_stall_before_the_first_sample_nor_after_the_run():
    d = Driver(stall_timeout_s=0.1, n_samples=10)
    assert d.loop.check_stall(10.0) is None and d.events == []
    r, ff = tracking(10)
    d.run(r, ff, 0, 10, plant(r[0]))
    assert d.loop.check_stall(d.t + 1.0) is None
    assert d.messages(OK)[-1] == 'finished 10 samples' and d.loop.run_finished


def test_divergence_commands_zero_and_deactivates():
    r, ff = tracking()
    d = Driver(e_limit=1e-9, hold_samples=10)
    st = plant(r[0])
    cmds = []
    for k in range(30):
        d.t += TS
        d.reference(k, r[k], ff[k])
        cmd = d.measurement(k, st.measure() + 1e-6)
        if cmd is None:
            break
        cmds.append(cmd)
        st.step(cmd.u)
    assert len(cmds) == 10 and cmds[-1].u == 0.0 and cmds[-1].diverged
    assert all(c.e is not None for c in cmds)          # every sample has its error
    assert not d.loop.active and d.loop.divergence
    assert any('|e| > 1e-09 m for 10 samples' in m for m in d.messages(ERROR))
    assert d.loop.deactivate() is None                  # inactive already: nothing more


# ---------------------------------------------------------------- faults (test_ros_faults)
def test_deactivate_then_activate_continues_from_the_waiting_sample():
    r, ff = tracking()
    d = Driver()
    st = plant(r[0])
    us = d.run(r, ff, 0, 300, st)
    d.t += TS
    d.reference(300, r[300], ff[300])
    for k in range(301, 320):                           # the trajectory previews on
        d.reference(k, r[k], ff[k])
    cmd = d.take(d.loop.deactivate())
    assert cmd == Command(299, 0.0, None) and not d.loop.active
    d.t += TS
    assert d.measurement(300, st.measure()) is None     # inactive: kept, not closed
    assert min(d.loop.refs) == 300                      # references kept while inactive
    cmd = d.take(d.loop.activate(d.t))                  # resumes at 300 with r_300
    assert cmd.k == 300 and cmd.e == r[300] - st.measure()
    us.append(cmd.u)
    st.step(cmd.u)
    us += d.run(r, ff, 301, N, st)
    assert d.loop.counts['stalls'] == 0 and d.loop.fault == ''
    # activation reset the controller state: the replay resets it there too
    assert us == offline(controller(), r, ff, 0, N, plant(r[0]),
                         events={300: lambda rc: rc.reset()})


def test_deactivate_consumes_the_sample_waiting_for_its_reference():
    d = Driver()
    d.step(0, 0.0, 1e-6)
    d.measurement(1, 0.0)                               # waits for r_1
    cmd = d.loop.deactivate()
    assert cmd == Command(1, 0.0, None) and d.loop.k_done == 1
    assert d.loop.counts['faulted_samples'] == 1


def test_activate_after_a_divergence_resumes_at_the_next_sample():
    r, ff = tracking(3000)
    d = Driver(element='linear', e_limit=1e-7, hold_samples=50)
    st = plant(r[0])
    k = 0
    while d.loop.active:
        d.step(k, st.measure(), r[k], ff[k])
        st.step(d.u[k])
        k += 1
    k_div = d.loop.k_done
    assert d.u[k_div] == 0.0 and k_div in d.e           # the detection sample has its error
    d.t += TS
    assert d.measurement(k_div + 1, st.measure()) is None   # the stage's next sample waits
    d.loop.update(e_limit=1e-3)
    d.reference(k_div + 1, r[k_div + 1], ff[k_div + 1])
    cmd = d.take(d.loop.activate(d.t))
    assert cmd.k == k_div + 1 and d.loop.divergence == ''
    st.step(cmd.u)
    d.run(r, ff, k_div + 2, 3000, st)
    assert len(d.e) == 3000 and d.loop.counts['stalls'] == 0


def test_stage_stall_is_reported_after_a_reactivation():
    r, ff = tracking(100)
    d = Driver(stall_timeout_s=0.1)
    st = plant(r[0])
    d.run(r, ff, 0, 50, st)
    d.loop.deactivate()
    d.loop.activate(d.t)                                # no sample came meanwhile
    assert d.loop.check_stall(d.t + 0.2) is None        # lockstep: reported, no 0 V
    assert 'stage stalled' in d.messages(ERROR)[-1] and 'sample 50' in d.messages(ERROR)[-1]
    assert d.loop.counts['stalls'] == 1
    d.t += 0.2
    d.run(r, ff, 50, 60, st)
    assert 'recovered at sample 50' in d.messages(OK)[-1]


@pytest.mark.parametrize('lockstep', [False, True])
def test_references_stay_bounded_while_inactive_and_activate_uses_them(lockstep):
    capacity = 100
    d = Driver(lockstep=lockstep, stall_samples=1000.0, reference_capacity=capacity)
    for k in range(10):
        assert d.step(k, 0.0, 1e-6) is not None
    d.loop.deactivate()
    total = 5000
    peak = 0
    for k in range(10, total):
        d.reference(k, 1e-6 * k)
        peak = max(peak, len(d.loop.refs))
    assert peak <= 2 * capacity
    assert min(d.loop.refs) >= total - 1 - 2 * capacity    # the newest ones were kept
    assert d.loop.status()['buffered_references'] == len(d.loop.refs)
    k = total - 50
    d.loop.activate(d.t)
    cmd = d.measurement(k, 0.0)
    assert cmd.k == k and cmd.e == 1e-6 * k
    assert d.loop.counts['late_references'] == 0 and d.loop.fault == ''


def test_activate_that_raises_leaves_the_loop_as_it_was():
    d = Driver(activate=False)
    d.measurement(7, 0.0)

    def boom():
        raise RuntimeError('amplifier enable failed')

    d.ctrl.reset = boom
    with pytest.raises(RuntimeError, match='amplifier'):
        d.loop.activate(0.0)
    assert not d.loop.active and d.loop.idle_sample.k == 7


def test_wall_clock_stamps_with_noise_give_a_fault_not_a_crash():
    d = Driver(noise_amplitude=1e-9)
    k = 17_000_000_000_000                              # a driver stamping with now()
    assert d.step(k, 0.0, 1e-6) == 0.0
    assert any('outside' in m for m in d.messages(ERROR))
    assert d.loop.counts['faulted_samples'] == 1 and k not in d.e and d.loop.active
    assert d.step(k + 1, 0.0, 1e-6) == 0.0 and d.loop.counts['faulted_samples'] == 2
    assert len(d.messages(ERROR)) == 1                  # reported once


@pytest.mark.parametrize('chunk', [4096, 1000])
def test_noise_by_counter_is_bit_equal_to_measurement_noise(chunk):
    from cglp_core.sim.simulate import measurement_noise
    a, seed = 5e-6, 11
    n = 5 * chunk + 7
    full = measurement_noise(n, a, seed)
    noise = MeasurementNoise(a, seed, n=chunk)
    ks = [0, 1, chunk - 1, chunk, chunk + 1, 2 * chunk - 1, 2 * chunk, 4 * chunk + 3,
          n - 1, 3, chunk - 1, 3 * chunk, 5 * chunk, 2 * chunk - 1]   # jumps back and forth
    for k in ks:
        assert noise[k] == full[k], k
    assert [noise[k] for k in range(n)] == full.tolist()
    assert len(noise._v0) == len(noise._v1) == chunk    # memory stays at two chunks
    far = 123_456_789_012
    value = noise[far]
    assert abs(value) <= a and value == MeasurementNoise(a, seed, n=chunk)[far]
    bits = np.random.PCG64(seed)
    bits.advance(far)
    assert value == np.random.Generator(bits).uniform(-a, a, 1)[0]


def test_noise_rejects_implausible_indices():
    noise = MeasurementNoise(1e-6, 0)
    for k in (-1, 10 ** 13, 17_000_000_000_000):
        with pytest.raises(ParameterError, match='outside'):
            noise[k]
    assert MeasurementNoise(0.0, 0)[10 ** 13] == 0.0    # no noise: any index


def test_nonfinite_controller_output_resets_the_state():
    class Exploding:
        """A controller whose output is NaN once (RuntimeController cannot produce it)."""

        def __init__(self):
            self.real = controller()
            self.calls = 0
            self.resets = 0

        def __getattr__(self, name):
            return getattr(self.real, name)

        def step(self, e, ff):
            self.calls += 1
            return math.nan if self.calls == 3 else self.real.step(e, ff)

        def reset(self):
            self.resets += 1
            self.real.reset()

    ctrl = Exploding()
    d = Driver(ctrl=ctrl)
    resets = ctrl.resets
    us = [d.step(k, 0.0, 1e-7) for k in range(5)]
    assert us[2] == 0.0 and all(math.isfinite(u) for u in us)
    assert ctrl.resets == resets + 1 and d.loop.counts['nonfinite_commands'] == 1
    assert 2 in d.e                                     # the error sample itself was good
    assert 'recovered at sample 3' in d.messages(OK)[-1]


# ---------------------------------------------------------------- realtime rules
def test_realtime_late_reference_and_stalled_trajectory():
    d = Driver(lockstep=False, stall_samples=5.0)
    d.step(0, 0.0, 1e-6)
    cmd = d.measurement(3, 0.0)                         # no r_3: the newest r (r_0) is used
    assert cmd.e == 1e-6 and d.loop.counts['late_references'] == 1
    assert d.loop.counts['missed_samples'] == 2          # samples 1 and 2 never came
    cmd = d.measurement(6, 0.0)                         # r_0 is 6 > 5 samples old: a stall
    assert cmd == Command(6, 0.0, None, d.t) and 'trajectory stalled' in d.messages(ERROR)[-1]


# ---------------------------------------------------------------- issue 13: stamps
@pytest.mark.parametrize('k', [-1, -10 ** 9, max_sample_index(FS) + 1, 2 ** 70])
def test_invalid_stamps_are_counted_and_ignored(k):
    d = Driver()
    d.step(0, 0.0, 1e-6)
    assert d.measurement(k, 0.0) is None and d.reference(k, 1e-6) is None
    c = d.loop.counts
    assert c['invalid_stamps'] == 1 and c['invalid_reference_stamps'] == 1
    assert d.step(1, 0.0, 2e-6) is not None             # the loop goes on


def test_largest_valid_stamp_fits_a_ros_time():
    from cglp_ros.wire.stamps import split_stamp, stamp_ns
    for fs in (1.0, 3.0, 10e3, 1e6, 12345.678):
        k = max_sample_index(fs)
        sec, nsec = split_stamp(stamp_ns(k, fs))
        assert 0 <= sec <= 2 ** 31 - 1 and 0 <= nsec < 10 ** 9


def test_the_int32_stall_crash_of_issue_13_cannot_happen():
    """
    Check that the int32 stall crash of issue 13 cannot happen.

    A sample stamped sec=2147483647, nanosec=999999999 used to be taken; the stall
    0 V was then stamped beyond int32 and killed the node.
    """
    from cglp_ros.wire.stamps import sample_of
    d = Driver(stall_timeout_s=0.1)
    k = sample_of(2 ** 31 - 1, 999_999_999, FS)
    assert d.measurement(k, 0.0) is None and d.loop.counts['invalid_stamps'] == 1
    assert d.loop.check_stall(5.0) is None              # nothing was taken: nothing stalls


def test_stamps_beyond_the_run_are_invalid():
    d = Driver(n_samples=10)
    d.step(9, 0.0, 1e-6)
    assert d.measurement(10, 0.0) is None and d.loop.counts['invalid_stamps'] == 1


def test_garbage_buffers_are_counted():
    d = Driver()
    d.loop.on_garbage('measurement')
    d.loop.on_garbage('reference')
    d.loop.on_garbage('reference')
    assert d.loop.counts['garbage_measurements'] == 1 and d.loop.counts['garbage_references'] == 2
    with pytest.raises(ParameterError, match='topic'):
        d.loop.on_garbage('clock')


# ---------------------------------------------------------------- issue 13: window
@pytest.mark.parametrize('ahead, y', [(30, math.nan), (50, 1e-6), (10 ** 9, 0.0)])
def test_a_far_future_sample_never_blocks_the_real_next_one(ahead, y):
    r, ff = tracking()
    d = Driver()
    st = plant(r[0])
    us = d.run(r, ff, 0, 100, st)
    assert d.measurement(99 + ahead, y) is None
    assert d.loop.counts['out_of_window_samples'] == 1
    us += d.run(r, ff, 100, 200, st)                    # the stage's real samples close
    assert us == offline(controller(), r, ff, 0, 200, plant(r[0]))
    assert d.loop.counts['out_of_order_samples'] == d.loop.counts['missed_samples'] == 0


def test_realtime_window_and_a_confirmed_jump_is_followed():
    d = Driver(lockstep=False, stall_samples=1000.0, window=10)
    for k in range(5):
        d.step(k, 0.0, 1e-6)
    assert d.measurement(500, 0.0) is None              # beyond 4 + 10
    assert d.step(5, 0.0, 1e-6) is not None             # the real next one closes
    # the stage really jumped (its timer was late): JUMP_CONFIRM samples in a row
    for i in range(JUMP_CONFIRM - 1):
        assert d.measurement(1000 + i, 0.0) is None
    cmd = d.measurement(1000 + JUMP_CONFIRM - 1, 0.0)
    assert cmd is not None and cmd.k == 1000 + JUMP_CONFIRM - 1
    assert any('jumped' in m for m in d.messages(WARN))
    assert d.loop.counts['out_of_window_samples'] == 1 + JUMP_CONFIRM


def test_first_sample_defines_the_run():
    d = Driver()
    assert d.step(123_456, 0.0, 1e-6) is not None       # not a window violation
    assert d.loop.counts['out_of_window_samples'] == 0 and d.loop.counts['missed_samples'] == 0


# ---------------------------------------------------------------- issue 13: restart
def test_stage_restart_after_a_gap_is_resynchronised():
    r, ff = tracking()
    d = Driver(restart_gap_s=0.1)
    st = plant(r[0])
    us = d.run(r, ff, 0, 300, st)
    d.reference(350, 9.0)                               # preview of the old run
    d.t += 0.5                                          # the stage process restarts
    st = plant(r[0])
    us2 = d.run(r, ff, 0, 200, st)
    assert d.loop.counts['restarts'] == 1
    assert any('stage restarted' in m for m in d.messages(WARN))
    assert 9.0 not in [v[0] for v in d.loop.refs.values()]    # the old run's preview is gone
    assert us2 == offline(controller(), r, ff, 0, 200, plant(r[0]))
    assert us == offline(controller(), r, ff, 0, 300, plant(r[0]))


def test_sample_zero_without_a_gap_is_out_of_order():
    d = Driver(restart_gap_s=0.1)
    for k in range(5):
        d.step(k, 0.0, 1e-6)
    assert d.measurement(0, 0.0) is None
    assert d.loop.counts['out_of_order_samples'] == 1 and d.loop.counts['restarts'] == 0


def test_resync_takes_the_next_sample_whatever_its_index():
    d = Driver()
    for k in range(5):
        d.step(k, 0.0, 1e-6)
    d.loop.resync('new encoder publisher')
    assert d.step(0, 0.0, 1e-6) is not None and d.loop.counts['restarts'] == 1
    d2 = Driver()
    d2.step(0, 0.0, 1e-6)
    d2.loop.resync()
    assert d2.step(700, 0.0, 1e-6) is not None          # forward beyond the window too
    assert d2.loop.counts['out_of_window_samples'] == 0


def test_restart_while_inactive_is_resumed_on_activation():
    d = Driver()
    for k in range(5):
        d.step(k, 0.0, 1e-6)
    d.loop.deactivate()
    d.measurement(0, 0.0)                               # the restarted stage's y_0
    d.reference(0, 3e-6)
    cmd = d.loop.activate(d.t)
    assert cmd.k == 0 and cmd.e == 3e-6


# ---------------------------------------------------------------- stage stepper
def test_stepper_lockstep_duplicates_early_and_nonfinite_commands():
    events = []
    st = StageStepper(make_stage('nominal', FS), StepperConfig(fs=FS, n_samples=5), events.append)
    assert st.on_command(0, 1.0, 0.0) is None and st.counts['ignored_commands'] == 1
    assert st.start(0.0).k == 0 and st.start(0.0) is None
    assert st.on_command(1, 1.0, 0.0) is None           # early
    s1 = st.on_command(0, 1.0, 1e-4)
    assert s1.k == 1 and st.last_latency == pytest.approx(1e-4)
    assert st.on_command(0, 1.0, 0.0) is None           # duplicate
    s2 = st.on_command(1, math.nan, 0.0)                # applied as 0 V
    assert s2.k == 2 and st.counts['nonfinite_commands'] == 1
    assert 'non-finite command' in events[-1].message and st.fault
    st.on_command(2, 0.0, 0.0)
    assert events[-1].level == OK and 'good command again' in events[-1].message
    st.on_command(3, 0.0, 0.0)
    assert st.on_command(4, 0.0, 0.0) is None and st.finished
    assert events[-1].message == 'finished 5 samples'
    assert st.on_command(5, 0.0, 0.0) is None and st.counts['ignored_commands'] == 2
    c = st.counts
    assert (c['early_commands'], c['duplicate_commands']) == (1, 1)
    # the physics saw exactly 1 V, 0 V (for the NaN), 0, 0, 0 V
    ref = make_stage('nominal', FS)
    ref.reset(0.0)
    for u in (1.0, 0.0, 0.0, 0.0, 0.0):
        ref.step(u)
    assert st.y == ref.measure()


def test_stepper_lockstep_waits_out_a_slow_start_before_blaming_the_controller():
    """
    Before the run's first command a late controller is a WARN; the ERROR comes after the grace.

    A controller still configuring or being discovered on a loaded machine is
    not a fault: the stage says it is waiting, resends y_0, and reports the
    missing controller only after STARTUP_GRACE_S.  After the first command,
    the plain limit holds again.
    """
    events = []
    limit = 1.0
    st = StageStepper(make_stage('nominal', FS), StepperConfig(
        fs=FS, n_samples=100, lockstep_stall_timeout_s=limit), events.append)
    assert st.start(0.0).k == 0
    t = 0.0
    while t < STARTUP_GRACE_S - 0.1:
        t += 0.05
        st.check(t)
    assert [e.level for e in events] == [STAGE_WARN]
    assert 'waiting for the first command' in events[0].message
    assert st.fault == '' and st.counts['command_stalls'] == 0
    assert st.counts['resent_samples'] > 0               # y_0 went out again meanwhile
    while t < STARTUP_GRACE_S + 0.1:
        t += 0.05
        st.check(t)
    assert events[-1].level == ERROR and 'controller stalled' in events[-1].message
    assert st.counts['command_stalls'] == 1
    # the controller comes: recovered; from now on the plain limit applies
    assert st.on_command(0, 0.0, t).k == 1
    assert events[-1].level == OK and st.fault == ''
    t0 = t
    while t < t0 + limit + 0.1:
        t += 0.05
        st.check(t)
    assert events[-1].level == ERROR and st.counts['command_stalls'] == 2


def test_stepper_realtime_holds_0v_quietly_until_the_first_command():
    events = []
    stall = 10 * TS
    st = StageStepper(make_stage('nominal', FS), StepperConfig(
        fs=FS, realtime=True, stall_timeout_s=stall), events.append)
    st.start(0.0)
    st.tick(0.5)                                          # 5000 samples, no command yet
    assert events == [] and st.u_held == 0.0 and st.counts['command_stalls'] == 0
    st.tick(STARTUP_GRACE_S + 0.1)                        # nothing at all: now it is a stall
    assert events[-1].level == ERROR and st.counts['command_stalls'] == 1


def test_stepper_realtime_ticks_late_commands_and_stall():
    events = []
    stall = 10 * TS
    st = StageStepper(make_stage('nominal', FS), StepperConfig(
        fs=FS, realtime=True, n_samples=100, stall_timeout_s=stall), events.append)
    st.start(0.0)
    assert st.tick(0.5 * TS) is None                    # not a sample period yet
    assert st.tick(1.0 * TS).k == 1
    assert st.on_command(1, 2.0, 1.2 * TS) is None and st.u_held == 2.0
    assert st.tick(4.0 * TS).k == 4 and st.counts['missed_ticks'] == 2
    st.on_command(2, 3.0, 4.1 * TS)                     # late: applied
    st.on_command(1, 9.0, 4.2 * TS)                     # older than one applied: duplicate
    st.on_command(9, 9.0, 4.3 * TS)                     # for a sample not given yet: early
    c = st.counts
    assert (c['late_commands'], c['duplicate_commands'], c['early_commands']) == (1, 1, 1)
    assert st.u_held == 3.0
    st.tick(20 * TS)                                    # no command for 15.9 samples > 10
    assert st.u_held == 0.0 and st.counts['command_stalls'] == 1
    assert 'holding 0 V' in events[-1].message and events[-1].level == ERROR
    assert events[-1].kind == 'stall'                   # the node throttles its log per kind
    st.on_command(20, 1.0, 20.5 * TS)
    assert events[-1].level == OK and 'commands again' in events[-1].message
    assert st.tick(1.0) is None                         # to the end of the run
    assert st.finished and st.k == 100 and events[-1].message == 'finished 100 samples'


def test_stepper_reports_end_stop_hits():
    events = []
    stage = make_stage('nominal', FS, end_stop=1e-6)
    st = StageStepper(stage, StepperConfig(fs=FS), events.append)
    st.start(0.0)
    for k in range(200):
        st.on_command(k, 50.0, 0.0)
    hits = [e for e in events if 'end stop hit' in e.message]
    assert hits and hits[0].level == ERROR and st.status()['end_stop_hits'] == len(hits)
    assert 'limit +/-1e-06 m' in hits[0].message


def test_stepper_bad_config_names_the_parameter():
    with pytest.raises(ParameterError, match=r'fs must be a number in \[1, 1e6\]'):
        StepperConfig(fs=0.0)
    with pytest.raises(ParameterError, match='stall_timeout_s'):
        StepperConfig(stall_timeout_s=0.0)
    st = StageStepper(make_stage('nominal', FS))
    with pytest.raises(ParameterError, match='stall_timeout_s'):
        st.set_stall_timeout(-1.0)
    assert st.stall_timeout_s == StepperConfig().stall_timeout_s


def test_divergence_stops_the_lockstep_stage():
    """test_ros_lockstep's divergence case: the stage waits after the detection sample."""
    r, ff = tracking(3000)
    loop = SampleLoop(controller('linear'), LoopConfig(fs=FS, e_limit=1e-7, hold_samples=50))
    stage = StageStepper(make_stage('nominal', FS), StepperConfig(fs=FS,
                                                                  initial_position=r[0]))
    loop.activate(0.0)
    sample = stage.start(0.0)
    while sample is not None and loop.active:
        loop.on_reference(sample.k, r[sample.k], ff[sample.k], 0.0)
        cmd = loop.on_measurement(sample.k, sample.y, 0.0)
        sample = stage.on_command(cmd.k, cmd.u, 0.0)
    assert cmd.diverged and cmd.u == 0.0 and not loop.active
    assert loop.on_measurement(sample.k, sample.y, 0.0) is None    # kept for activation
    assert stage.k == cmd.k + 1 < 3000


# ---------------------------------------------------------------- property tests (issue 13)
hypothesis = pytest.importorskip('hypothesis')
hs = pytest.importorskip('hypothesis.strategies')
given, HealthCheck, settings = hypothesis.given, hypothesis.HealthCheck, hypothesis.settings

U_LIMIT = 10.0
_PROPERTY_CTRL = []


def _property_ctrl():
    if not _PROPERTY_CTRL:                 # one design for all examples (activate resets it)
        _PROPERTY_CTRL.append(controller(u_min=-U_LIMIT, u_max=U_LIMIT))
    return _PROPERTY_CTRL[0]


_finite = hs.floats(-1e-3, 1e-3)
_nonfinite = hs.sampled_from([math.nan, math.inf, -math.inf])
_K_MAX = max_sample_index(FS)
_ACTIONS = hs.one_of(
    hs.tuples(hs.just('good'), _finite, _finite, hs.floats(-1.0, 1.0)),
    hs.tuples(hs.just('bad_y'), _nonfinite, _finite),
    hs.tuples(hs.just('bad_ref'), _finite, _nonfinite, hs.booleans()),
    hs.tuples(hs.just('dup'), _finite),
    hs.tuples(hs.just('stale'), hs.integers(1, 10 ** 6), _finite),
    hs.tuples(hs.just('future'), hs.integers(1, 10 ** 12), hs.one_of(_finite, _nonfinite)),
    hs.tuples(hs.just('invalid'), hs.one_of(hs.integers(max_value=-1),
                                            hs.integers(min_value=_K_MAX + 1),
                                            hs.sampled_from([math.nan, 1.5, 'k', None])),
              hs.booleans()),
    hs.tuples(hs.just('garbage'), hs.sampled_from(['measurement', 'reference'])),
    hs.tuples(hs.just('late_ref'), hs.integers(1, 10 ** 6), _finite),
    hs.tuples(hs.just('preview'), hs.integers(1, 50), _finite),
    hs.tuples(hs.just('stall')),
)


def test_no_stall_before_the_first_round_trip():
    """
    A command sent and not yet answered at start-up is no stall; once answered, it is.

    On a loaded machine the stage may discover the command topic after u_0
    went out; it resends y_0 and the loop goes on.  Only after a sample came
    back from a stage that stepped on a command does a silent stage count.
    """
    timeout = 0.01
    loop = SampleLoop(_property_ctrl(), LoopConfig(fs=FS, stall_timeout_s=timeout))
    loop.activate(0.0)
    loop.on_reference(0, 0.0, 0.0, 0.0)
    assert loop.on_measurement(0, 0.0, 0.0).k == 0            # u_0 out
    assert loop.check_stall(100 * timeout) is None           # unanswered: start-up
    assert loop.counts['stalls'] == 0 and loop.fault == ''
    loop.on_reference(1, 0.0, 0.0, 101 * timeout)
    assert loop.on_measurement(1, 0.0, 101 * timeout).k == 1  # the round trip
    loop.check_stall(103 * timeout)
    assert loop.counts['stalls'] == 1 and 'stage stalled' in loop.fault


@pytest.mark.parametrize('lockstep', [True, False])
def test_after_an_own_pause_a_stall_waits_for_the_transport_repair(lockstep):
    """
    A resumed controller waits stall_timeout_s + pause_repair_s before it blames the stage.

    While a reader is paused its queue overflows; the reliable topic then holds
    the stage's resends back until the writer's next heartbeat (Fast DDS: 3 s),
    so a silence that long after resuming is the transport, not the stage.
    Input after the resume ends the allowance: the next silence is a stall after
    stall_timeout_s again.  Without a pause the limit is stall_timeout_s.
    """
    timeout, repair, period = 0.1, 0.5, 1e-3
    max_gap = 10 * period                        # what the caller calls a pause
    r, ff = tracking()
    d = Driver(stall_timeout_s=timeout, pause_repair_s=repair, lockstep=lockstep,
               stall_samples=1e6)
    st = plant(r[0])
    d.run(r, ff, 0, 50, st)

    def silence(t0, t1):
        """check_stall every period over [t0, t1); the stalls counted."""
        for t in np.arange(t0, t1, period):
            d.loop.check_stall(t, max_gap=max_gap)
        return d.loop.counts['stalls']

    d.loop.check_stall(d.t, max_gap=max_gap)     # the last check before the pause
    t_resume = d.t + 10.0                        # the process stood for 10 s
    limit = timeout + repair
    assert silence(t_resume, t_resume + limit - 2 * period) == 0
    assert silence(t_resume + limit - 2 * period, t_resume + limit + 3 * period) == 1
    assert 'stage stalled' in d.messages(ERROR)[-1]

    d.t = t_resume + limit + 3 * period         # input again: recovered
    d.run(r, ff, 50, 60, st)
    assert 'recovered at sample 50' in d.messages(OK)[-1]
    assert silence(d.t, d.t + timeout - 2 * period) == 1      # no pause since: the plain limit
    assert silence(d.t + timeout - 2 * period, d.t + timeout + 3 * period) == 2


def test_pause_repair_s_zero_restores_the_plain_limit_after_a_pause():
    r, ff = tracking()
    d = Driver(stall_timeout_s=0.1, pause_repair_s=0.0)
    d.run(r, ff, 0, 50, plant(r[0]))
    d.loop.check_stall(d.t, max_gap=0.01)
    t_resume = d.t + 10.0
    for t in np.arange(t_resume, t_resume + 0.098, 0.005):
        assert d.loop.check_stall(t, max_gap=0.01) is None
    assert d.loop.counts['stalls'] == 0
    d.loop.check_stall(t_resume + 0.102, max_gap=0.01)
    assert d.loop.counts['stalls'] == 1


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(hs.lists(_ACTIONS, max_size=120))
def test_property_random_interleavings_lockstep(actions):
    """
    Check the lockstep invariants on random interleavings.

    Never raises; every command finite and within the limits; every good in-order
    sample closed with e = r - y; every counter equals the events of its kind injected.
    """
    timeout = 0.01
    loop = SampleLoop(_property_ctrl(), LoopConfig(fs=FS, e_limit=1.0, u_limit=math.inf,
                                                   stall_timeout_s=timeout, restart_gap_s=3600.0))
    t = 0.0
    assert loop.activate(t) is None
    want = dict.fromkeys(COUNTERS, 0)
    buffered = {}                          # the model's reference buffer: k -> r
    stage_stall_counted = False

    def check(cmd, k=None):
        assert isinstance(cmd, Command)
        if k is not None:
            assert cmd.k == k
        assert math.isfinite(cmd.u) and -U_LIMIT <= cmd.u <= U_LIMIT
        assert cmd.e is None or math.isfinite(cmd.e)
        return cmd

    # samples 0 and 1 are good: 0 starts the run (the first sample defines it),
    # 1 completes the first round trip, after which stalls are reported
    for k in (0, 1):
        loop.on_reference(k, 0.0, 0.0, t)
        check(loop.on_measurement(k, 0.0, t), k)
    expected = 2
    for action in actions:
        t += TS
        kind = action[0]
        if kind == 'good':
            _, y, r, ff = action
            if expected in buffered:
                want['duplicate_references'] += 1
                r_used = buffered.pop(expected)
            else:
                r_used = r
            assert loop.on_reference(expected, r, ff, t) is None
            cmd = check(loop.on_measurement(expected, y, t), expected)
            assert cmd.e == r_used - y and cmd.t_sample == t
            stage_stall_counted = False
            expected += 1
        elif kind in ('bad_y', 'bad_ref'):
            if kind == 'bad_y':
                _, y, r = action
                ff = 0.0
            else:
                _, y, bad, in_ff = action
                r, ff = (0.0, bad) if in_ff else (bad, 0.0)
            if expected in buffered:       # the buffered (finite) reference is used
                want['duplicate_references'] += 1
                r = buffered.pop(expected)
                ff = 0.0
                loop.on_reference(expected, math.nan, math.nan, t)
            else:
                loop.on_reference(expected, r, ff, t)
            cmd = check(loop.on_measurement(expected, y, t), expected)
            if kind == 'bad_y':
                want['nonfinite_measurements'] += 1
            elif not (math.isfinite(r) and math.isfinite(ff)):
                want['nonfinite_references'] += 1
            if math.isfinite(y) and math.isfinite(r) and math.isfinite(ff):
                assert cmd.e == r - y
                stage_stall_counted = False
            else:
                assert cmd.u == 0.0 and cmd.e is None
                want['faulted_samples'] += 1
            expected += 1
        elif kind == 'dup':
            assert loop.on_measurement(expected - 1, action[1], t) is None
            want['duplicate_samples'] += 1
        elif kind == 'stale':
            if expected < 2:
                continue
            k = max(0, expected - 1 - action[1])
            assert loop.on_measurement(k, action[2], t) is None
            want['out_of_order_samples'] += 1
        elif kind == 'future':
            k = expected + action[1]
            assert loop.on_measurement(k, action[2], t) is None
            want['out_of_window_samples' if k <= _K_MAX else 'invalid_stamps'] += 1
        elif kind == 'invalid':
            _, k, on_reference = action
            if on_reference:
                assert loop.on_reference(k, 0.0, 0.0, t) is None
                want['invalid_reference_stamps'] += 1
            else:
                assert loop.on_measurement(k, 0.0, t) is None
                want['invalid_stamps'] += 1
        elif kind == 'garbage':
            loop.on_garbage(action[1])
            want['garbage_measurements' if action[1] == 'measurement'
                 else 'garbage_references'] += 1
        elif kind == 'late_ref':
            k = max(0, expected - action[1])
            assert loop.on_reference(k, action[2], 0.0, t) is None
            want['late_references'] += 1
        elif kind == 'preview':
            k = expected + action[1]
            assert loop.on_reference(k, action[2], 0.0, t) is None
            if k in buffered:
                want['duplicate_references'] += 1
            else:
                buffered[k] = action[2]
        elif kind == 'stall':
            t += 2 * timeout
            cmd = loop.check_stall(t)
            if stage_stall_counted:
                assert cmd is None
            else:
                assert cmd is None                 # lockstep: reported, no 0 V (the stage stands)
                want['stalls'] += 1
                stage_stall_counted = True
    got = loop.status()
    assert got['sample'] == expected - 1 and loop.active
    for name in COUNTERS:
        if name != 'saturated_samples':
            assert got[name] == want[name], name


_RT_ACTIONS = hs.one_of(
    hs.tuples(hs.just('good'), _finite, _finite),
    hs.tuples(hs.just('gap'), hs.integers(1, 50), _finite, _finite),
    hs.tuples(hs.just('no_ref'), _finite),
    hs.tuples(hs.just('bad_y'), _nonfinite, _finite),
    hs.tuples(hs.just('dup'), _finite),
    hs.tuples(hs.just('stale'), hs.integers(1, 10 ** 6), _finite),
    hs.tuples(hs.just('future'), hs.integers(101, 10 ** 12), _finite),
    hs.tuples(hs.just('invalid'), hs.integers(max_value=-1), hs.booleans()),
    hs.tuples(hs.just('garbage'), hs.sampled_from(['measurement', 'reference'])),
)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(hs.lists(_RT_ACTIONS, max_size=120))
def test_property_random_interleavings_realtime(actions):
    """
    Check the realtime rules on random interleavings.

    Gaps are missed samples, a missing reference is a late one (the newest, at most
    stall_samples old) or a trajectory stall; the same invariants.
    """
    stall_samples = 20
    loop = SampleLoop(_property_ctrl(), LoopConfig(
        fs=FS, lockstep=False, e_limit=1.0, u_limit=math.inf, stall_samples=stall_samples,
        window=100, follow_jumps=False, restart_gap_s=3600.0))
    t = 0.0
    loop.activate(t)
    want = dict.fromkeys(COUNTERS, 0)
    loop.on_reference(0, 0.0, 0.0, t)
    assert loop.on_measurement(0, 0.0, t).k == 0
    expected, newest_ref = 1, (0, 0.0)     # next sample, (k, r) of the newest reference
    stalled = False

    def check(cmd, k):
        assert isinstance(cmd, Command) and cmd.k == k
        assert math.isfinite(cmd.u) and -U_LIMIT <= cmd.u <= U_LIMIT
        assert cmd.e is None or math.isfinite(cmd.e)
        return cmd

    for action in actions:
        t += TS
        kind = action[0]
        if kind in ('good', 'gap'):
            if kind == 'gap':
                _, skip, y, r = action
                want['missed_samples'] += skip
                expected += skip
            else:
                _, y, r = action
            loop.on_reference(expected, r, 0.0, t)
            cmd = check(loop.on_measurement(expected, y, t), expected)
            assert cmd.e == r - y
            newest_ref = (expected, r)
            stalled = False
            expected += 1
        elif kind == 'no_ref':
            cmd = check(loop.on_measurement(expected, action[1], t), expected)
            if expected - newest_ref[0] <= stall_samples:
                assert cmd.e == newest_ref[1] - action[1]
                want['late_references'] += 1
                stalled = False
            else:
                assert cmd.u == 0.0 and cmd.e is None
                want['faulted_samples'] += 1
                if not stalled:
                    want['stalls'] += 1
                    stalled = True
            expected += 1
        elif kind == 'bad_y':
            loop.on_reference(expected, action[2], 0.0, t)
            cmd = check(loop.on_measurement(expected, action[1], t), expected)
            assert cmd.u == 0.0 and cmd.e is None
            newest_ref = (expected, action[2])
            want['nonfinite_measurements'] += 1
            want['faulted_samples'] += 1
            expected += 1
        elif kind == 'dup':
            assert loop.on_measurement(expected - 1, action[1], t) is None
            want['duplicate_samples'] += 1
        elif kind == 'stale':
            if expected < 2:
                continue
            assert loop.on_measurement(max(0, expected - 1 - action[1]), action[2], t) is None
            want['out_of_order_samples'] += 1
        elif kind == 'future':
            k = expected - 1 + action[1]
            assert loop.on_measurement(k, action[2], t) is None
            want['out_of_window_samples' if k <= _K_MAX else 'invalid_stamps'] += 1
        elif kind == 'invalid':
            if action[2]:
                assert loop.on_reference(action[1], 0.0, 0.0, t) is None
                want['invalid_reference_stamps'] += 1
            else:
                assert loop.on_measurement(action[1], 0.0, t) is None
                want['invalid_stamps'] += 1
        elif kind == 'garbage':
            loop.on_garbage(action[1])
            want['garbage_measurements' if action[1] == 'measurement'
                 else 'garbage_references'] += 1
    got = loop.status()
    assert got['sample'] == expected - 1
    for name in COUNTERS:
        if name != 'saturated_samples':
            assert got[name] == want[name], name


_ANY_FLOAT = hs.floats(allow_nan=True, allow_infinity=True)
_ANY_K = hs.one_of(hs.integers(-5, 60), hs.integers(min_value=-2 ** 80, max_value=2 ** 80),
                   hs.sampled_from([math.nan, None, 'k', 1.5, True]))


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(hs.booleans(), hs.lists(hs.tuples(hs.sampled_from(['m', 'r', 'stall', 'garbage',
                                                          'off', 'on']),
                                         _ANY_K, _ANY_FLOAT, _ANY_FLOAT), max_size=150))
def test_property_anything_never_raises_and_commands_stay_finite(lockstep, events):
    """
    Feed anything: any value, any index, any order, lifecycle changes in between.

    The loop never raises, and every command it returns is finite and within the limits.
    """
    loop = SampleLoop(_property_ctrl(), LoopConfig(fs=FS, lockstep=lockstep, n_samples=50,
                                                   stall_timeout_s=0.001))
    t = 0.0
    loop.activate(t)
    for kind, k, a, b in events:
        t += 0.0007
        if kind == 'm':
            cmd = loop.on_measurement(k, a, t)
        elif kind == 'r':
            cmd = loop.on_reference(k, a, b, t)
        elif kind == 'stall':
            cmd = loop.check_stall(t)
        elif kind == 'garbage':
            loop.on_garbage('measurement')
            cmd = None
        elif kind == 'off':
            cmd = loop.deactivate()
        else:
            cmd = loop.activate(t) if not loop.active else None
        if cmd is not None:
            assert 0 <= cmd.k < 50
            assert math.isfinite(cmd.u) and -U_LIMIT <= cmd.u <= U_LIMIT
            assert cmd.e is None or math.isfinite(cmd.e)
    status = loop.status()
    assert all(isinstance(status[c], int) and status[c] >= 0 for c in COUNTERS)
