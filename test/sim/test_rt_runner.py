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
The real-time runner against the emulator: determinism, exact overrun accounting, faults.

Independent truth: the offline simulator (``cglp_core.sim.experiment.run_experiment``)
and a plain replay of the loop with ``RuntimeController.step`` and
``stage_sim.physics.Stage``.  No assertion depends on wall-clock timing: the
runs that need time use a simulated clock (a slow call advances it exactly),
and the real-clock runs assert on accounting only.
"""
from __future__ import annotations

import math
import threading
import time

from cglp_core.design import design_from_params
from cglp_core.runtime.controller import RuntimeController
from cglp_core.runtime.hardware import DriverTemplate, HardwareLimits, Watchdog
from cglp_core.runtime.rt_runner import (
    deadline_ns,
    FLAG_FAULT,
    FLAG_MISSED,
    FLAG_SWITCH,
    hist_percentile_us,
    RealtimeRunner,
    SimulatedClock,
    STUCK_POLLS,
    TelemetryRing,
    tick_index,
)
from cglp_core.sim.experiment import experiment_signals, ExperimentConfig
from cglp_ros.lab.experiments import run_experiment
import numpy as np
import pytest
from stage_sim.hardware import EmulatedStage
from stage_sim.physics import make_stage

ENGINES = ('numba', 'python')
K, T, R, Y, E, U, FLAGS = range(7)


@pytest.fixture(scope='module')
def design():
    return design_from_params('cglp-gfore', 0.5)


def _runner(design, config, engine='python', clock=None, hardware=None, **kwargs):
    r, u_ff, noise = experiment_signals(config)
    rc = RuntimeController(design, fs=config.fs)
    hw = hardware or EmulatedStage(preset=config.stage, initial_position=float(r[0]))
    run = RealtimeRunner(rc, hw, r, u_ff, noise, engine=engine,
                         clock=SimulatedClock() if clock is None else clock,
                         n_ticks=config.samples, **kwargs)
    return run, hw


class Wrapped:
    """Hardware passing through to an EmulatedStage, with hooks per read/write call."""

    def __init__(self, inner, on_read=None, on_write=None):
        self.inner, self.on_read, self.on_write = inner, on_read, on_write
        self.limits, self.fs = inner.limits, inner.fs
        self.reads = self.writes = 0

    def open(self):  # noqa: A003 (the Hardware protocol method name)
        self.inner.open()

    def sync_clock(self, clock, t0_ns):
        self.inner.sync_clock(clock, t0_ns)

    def read(self):
        y, t = self.inner.read()
        n = self.reads
        self.reads += 1
        if self.on_read is not None:
            y = self.on_read(n, y)
        return y, t

    def write(self, u):
        n = self.writes
        self.writes += 1
        if self.on_write is not None:
            self.on_write(n, u)
        self.inner.write(u)

    def close(self):
        self.inner.close()

    def safe_output(self):
        self.inner.safe_output()

    @property
    def output_v(self):
        return self.inner.output_v


# ---------------------------------------------------------------- determinism
@pytest.mark.parametrize('engine', ENGINES)
@pytest.mark.parametrize('test', ['tracking', 'precision'])
def test_simulated_clock_run_equals_the_offline_simulator(design, engine, test):
    config = ExperimentConfig(test=test, duration=0.3, stage='spyder', skip_s=0.05)
    offline = run_experiment(design, config)
    run, hw = _runner(design, config, engine)
    assert run.engine == engine
    assert run.run() == config.samples
    tel = run.ring.drain()
    st = run.status()
    assert st['ticks'] == st['scheduled'] == config.samples == tel.shape[0]
    assert st['missed'] == st['skipped'] == st['late'] == st['faulted'] == 0
    np.testing.assert_array_equal(tel[:, K], np.arange(config.samples))
    # the simulated clock sleeps to each deadline exactly (integer ns, a period of 1e5
    # ns) and the tick stamps (now - t0) 1e-9: two roundings against one for k / fs,
    # so 4 eps of the last stamp (measured 1 eps); the default rtol of 1e-7 is dropped
    np.testing.assert_allclose(tel[:, T], np.arange(config.samples) / config.fs, rtol=0,
                               atol=4 * np.finfo(float).eps * config.duration)
    # the runner's tick calls the offline simulator's kernels in its loop order
    # (sample_loop), on this machine in this run: the same bits
    for col, ref in ((E, offline.e), (U, offline.u), (Y, offline.y), (R, offline.r)):
        np.testing.assert_array_equal(tel[:, col], ref)
    assert hw.output_v == 0.0                       # the end of the run writes 0 V


@pytest.mark.parametrize('engine', ENGINES)
def test_gamma_switch_is_the_runtime_controllers_bumpless_switch(design, engine):
    """A switch armed at tick S equals RuntimeController.set_gamma before its step S."""
    config = ExperimentConfig(test='tracking', duration=0.25, stage='nominal', skip_s=0.0)
    r, u_ff, noise = experiment_signals(config)
    switch_at = 0 if engine == 'numba' else 1200
    run, hw = _runner(design, config, engine)
    if engine == 'numba':
        run.request_gamma(0.2)                      # pending before the first tick
    else:
        def on_read(n, y):
            if n == switch_at:
                run.request_gamma(0.2)              # arms during tick S: applied at S
            return y
        run.hardware = Wrapped(hw, on_read=on_read)
    run.run()
    tel = run.ring.drain()
    assert run.poll_switch() == (switch_at, 0.2) and run.gamma == 0.2
    assert run.status()['switches'] == 1
    assert tel[switch_at, FLAGS].astype(int) & FLAG_SWITCH
    # replay: the same loop with RuntimeController.step and the stage physics
    rc = RuntimeController(design, fs=config.fs)
    stage = make_stage('nominal', config.fs)
    stage.reset(float(r[0]))
    u_ref = np.empty(config.samples)
    for k in range(config.samples):
        if k == switch_at:
            rc.set_gamma(0.2)
        y = stage.measure()
        u_ref[k] = rc.step(r[k] - (y + noise[k]), u_ff[k])
        stage.step(u_ref[k])
    # the same kernels in the same order, in this run: the same bits
    np.testing.assert_array_equal(tel[:, U], u_ref)


def test_a_rejected_gamma_changes_nothing(design):
    config = ExperimentConfig(test='precision', duration=0.01, skip_s=0.0)
    run, _ = _runner(design, config)
    before = run._Mb.copy(), run._pb.copy()
    with pytest.raises(ValueError, match='gamma'):
        run.request_gamma(1.5)
    assert run.ctl[1] == 0 and run.gamma == 0.5
    np.testing.assert_array_equal(run._Mb, before[0])
    np.testing.assert_array_equal(run._pb, before[1])


# ---------------------------------------------------------------- overruns, exactly
def _expected_slow_read_accounting(n_ticks, every, stall_periods):
    """
    Count what slow reads cost, by an independent model.

    The read call number ``every-1 (mod every)`` takes
    ``stall_periods`` periods; its command is late and the ticks whose deadlines
    passed meanwhile are skipped (never run).
    """
    k = reads = skipped = late_writes = 0
    while k < n_ticks:
        slow = reads % every == every - 1
        reads += 1
        if slow:
            late_writes += 1
            skipped += min(stall_periods - 1, n_ticks - k - 1)   # none beyond the run
            k += stall_periods
        else:
            k += 1
    return {'ticks': reads, 'late_writes': late_writes, 'skipped': skipped,
            'missed': late_writes + skipped}


def test_slow_read_every_50th_tick_counts_missed_deadlines_exactly(design):
    config = ExperimentConfig(test='tracking', duration=0.5, stage='spyder', skip_s=0.05)
    clock = SimulatedClock()
    period_ns = 100_000
    slow_ns = 300_000                                # 3 periods

    def on_read(n, y):
        if n % 50 == 49:
            clock.advance(slow_ns)                   # a read that takes 300 us
        return y

    r, _, _ = experiment_signals(config)
    inner = EmulatedStage(preset='spyder', initial_position=float(r[0]))
    run, _ = _runner(design, config, clock=clock, hardware=Wrapped(inner, on_read=on_read))
    run.run()
    st = run.status()
    expected = _expected_slow_read_accounting(config.samples, 50, slow_ns // period_ns)
    assert expected['missed'] > 0
    assert _expected_slow_read_accounting(103, 50, 3)['skipped'] == 3   # 49: 2, 99: 1 + end
    for key, value in expected.items():
        assert st[key] == value, key
    assert st['scheduled'] == config.samples == st['ticks'] + st['skipped']
    assert st['faulted'] == 0
    tel = run.ring.drain()
    assert tel.shape[0] == st['ticks']
    k = tel[:, K].astype(int)
    assert np.all(np.diff(k) >= 1) and int(np.sum(np.diff(k) - 1)) == st['skipped']
    assert int(np.sum(tel[:, FLAGS].astype(int) & FLAG_MISSED > 0)) == st['late_writes']
    # the loop stayed closed: the error is that of the offline run, give or take the holds
    offline = run_experiment(design, config)
    skip = int(config.skip_s * config.fs)
    e = tel[k >= skip, E]
    assert np.sqrt(np.mean(e ** 2)) < 2.0 * offline.e_rms_nm * 1e-9
    assert np.max(np.abs(e)) < 2.0 * offline.e_max_nm * 1e-9


def test_slow_write_counted(design):
    config = ExperimentConfig(test='precision', duration=0.05, skip_s=0.0)
    clock = SimulatedClock()

    def on_write(n, u):
        if n in (10, 20):
            clock.advance(250_000)                   # blocks 2.5 periods

    r, _, _ = experiment_signals(config)
    run, _ = _runner(design, config, clock=clock,
                     hardware=Wrapped(EmulatedStage(), on_write=on_write))
    run.run()
    st = run.status()
    assert st['slow_writes'] == 2 and st['late_writes'] == 2
    assert st['skipped'] == 2 and st['missed'] == 4          # the tick after each is skipped
    assert st['scheduled'] == st['ticks'] + st['skipped']


class StuckClock(SimulatedClock):
    """
    A 'real' clock (the runner polls it) that advances 1 us per reading.

    It freezes on demand for ``polls`` readings (sleeping on it does not help).
    """

    simulated = False

    def __init__(self):
        super().__init__(0)
        self.frozen = 0

    def now_ns(self):
        if self.frozen > 0:
            self.frozen -= 1
            return self.t
        self.t += 1000
        return self.t

    def sleep_ns(self, ns):
        if self.frozen <= 0:
            self.t += max(0, int(ns))


def test_stuck_clock_is_counted_and_the_loop_goes_on(design):
    config = ExperimentConfig(test='precision', duration=0.02, skip_s=0.0)
    clock = StuckClock()

    def on_write(n, u):
        if n == 50:
            clock.frozen = STUCK_POLLS + 10

    run, hw = _runner(design, config, clock=clock, watchdog_timeout_s=None,
                      hardware=Wrapped(EmulatedStage(), on_write=on_write))
    run.run()
    st = run.status()
    assert st['clock_stuck'] == 1
    assert st['scheduled'] == config.samples == st['ticks'] + st['skipped']
    assert st['ticks'] > 51


# ---------------------------------------------------------------- faults
def test_read_faults_give_zero_volts_and_recover(design):
    """Raising and NaN reads: 0 V, counted, state untouched, recovery (replayed exactly)."""
    config = ExperimentConfig(test='tracking', duration=0.2, stage='nominal', skip_s=0.0)
    raising, nan = set(range(100, 110)), set(range(300, 305))

    def on_read(n, y):
        if n in raising:
            raise OSError('encoder bus error')
        return math.nan if n in nan else y

    r, u_ff, noise = experiment_signals(config)
    inner = EmulatedStage(initial_position=float(r[0]))
    run, _ = _runner(design, config, hardware=Wrapped(inner, on_read=on_read))
    run.run()
    st = run.status()
    assert st['read_errors'] == 10 and st['nonfinite_reads'] == 5 and st['faulted'] == 15
    assert st['recoveries'] == 2 and st['fault_active'] == 0
    assert 'encoder bus error' in run.last_fault or 'nan' in run.last_fault
    tel = run.ring.drain()
    bad = sorted(raising | nan)
    assert np.all(tel[bad, U] == 0.0) and np.all(tel[bad, FLAGS].astype(int) & FLAG_FAULT)
    # replay: 0 V on the faulted samples, the controller not stepped there
    rc = RuntimeController(design, fs=config.fs)
    stage = make_stage('nominal', config.fs)
    stage.reset(float(r[0]))
    u_ref = np.empty(config.samples)
    for k in range(config.samples):
        y = stage.measure()
        u_ref[k] = 0.0 if k in raising or k in nan else rc.step(r[k] - (y + noise[k]), u_ff[k])
        stage.step(u_ref[k])
    # the same kernels in the same order, in this run: the same bits
    np.testing.assert_array_equal(tel[:, U], u_ref)


@pytest.mark.parametrize('engine', ENGINES)
def test_stopping_leaves_zero_volts(design, engine):
    """Real clock: stop() mid-run; the stage holds 0 V and the accounting adds up."""
    r, u_ff, noise = experiment_signals(ExperimentConfig(test='tracking', duration=1.0))
    rc = RuntimeController(design)
    hw = EmulatedStage(initial_position=float(r[0]))
    # no watchdog: a long preemption would make it write 0 V too
    run = RealtimeRunner(rc, hw, r, u_ff, noise, engine=engine, watchdog_timeout_s=None)
    run.start()
    deadline = time.monotonic() + 30.0
    while run.status()['ticks'] < 500 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert hw.output_v != 0.0                       # the loop holds the stage at -0.5 mm
    run.stop()
    assert not run.running and hw.output_v == 0.0
    st = run.status()
    assert st['ticks'] >= 500
    assert st['scheduled'] == st['ticks'] + st['skipped']
    assert st['missed'] == st['late_writes'] + st['skipped']
    assert st['telemetry_written'] + st['telemetry_dropped'] == st['ticks']
    assert int(run.hist.sum()) == st['ticks']        # every tick run is in the histogram


def test_watchdog_commands_zero_volts_when_the_loop_hangs(design):
    release, hung = threading.Event(), threading.Event()
    trips_before = []

    def on_write(n, u):
        if n == 300:
            trips_before.append(run.watchdog.trips)  # (a long preemption may have tripped it)
            hung.set()
            release.wait(30.0)                       # the loop thread hangs in write()

    r, u_ff, noise = experiment_signals(ExperimentConfig(test='tracking', duration=1.0))
    inner = EmulatedStage(initial_position=float(r[0]))
    run = RealtimeRunner(RuntimeController(design), Wrapped(inner, on_write=on_write), r,
                         u_ff, noise, engine='python', watchdog_timeout_s=0.02)
    run.start()
    try:
        assert hung.wait(30.0)
        deadline = time.monotonic() + 30.0
        while run.watchdog.trips == trips_before[0] and time.monotonic() < deadline:
            time.sleep(0.01)
        assert run.watchdog.trips == trips_before[0] + 1
        assert inner.output_v == 0.0
        assert run.running                           # still stuck in write()
    finally:
        release.set()
        run.stop()
    assert inner.output_v == 0.0


def test_watchdog_check_is_exact():
    state = {'last': 0, 'zeroed': 0}
    wd = Watchdog(0.01, lambda: state['last'], lambda: state.__setitem__('zeroed',
                                                                         state['zeroed'] + 1))
    assert not wd.check(now_ns=10**9)                 # nothing written yet: not armed
    state['last'] = 1_000_000_000
    assert not wd.check(now_ns=1_010_000_000)         # exactly the timeout: not yet
    assert wd.check(now_ns=1_010_000_001)
    assert not wd.check(now_ns=1_100_000_000)         # once per silence
    state['last'] = 1_200_000_000
    assert wd.check(now_ns=1_300_000_000)
    assert state['zeroed'] == wd.trips == 2
    with pytest.raises(ValueError, match='timeout_s'):
        Watchdog(0.0, lambda: 0, lambda: None)


# ---------------------------------------------------------------- pieces
def test_telemetry_ring_counts_what_it_drops(design):
    config = ExperimentConfig(test='precision', duration=0.01, skip_s=0.0)
    run, _ = _runner(design, config, telemetry_capacity=16)
    run.run()
    assert run.ring.written == 16 and run.ring.dropped == config.samples - 16
    rows = run.ring.drain()
    np.testing.assert_array_equal(rows[:, K], np.arange(16))
    ring = TelemetryRing(4)
    for k in range(6):
        ring.push(float(k), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        if k == 2:
            np.testing.assert_array_equal(ring.drain()[:, K], [0, 1, 2])
    np.testing.assert_array_equal(ring.drain()[:, K], [3, 4, 5])      # wraps around
    assert ring.dropped == 0 and ring.drain().shape == (0, 7)


def test_deadlines_and_tick_index_are_inverse():
    for fs in (10e3, 3e3, 7777.0):
        period = 1e9 / fs
        for k in (0, 1, 2, 3, 999, 10**7 + 3):
            d = deadline_ns(5, k, period)
            assert tick_index(5, d, period) == k
            assert tick_index(5, d - 1, period) == max(k - 1, 0)
            assert tick_index(5, deadline_ns(5, k + 1, period) - 1, period) == k


def test_histogram_percentiles():
    hist = np.zeros(2001, dtype=np.int64)
    hist[0], hist[5], hist[2000] = 989, 10, 1
    assert hist_percentile_us(hist, 0.5) == 1.0
    assert hist_percentile_us(hist, 0.99) == 6.0
    assert hist_percentile_us(hist, 0.999) == 6.0
    assert hist_percentile_us(hist, 1.0) == 2001.0
    assert math.isnan(hist_percentile_us(np.zeros(3, dtype=np.int64), 0.5))


def test_bad_parameters_are_rejected_by_name(design):
    rc = RuntimeController(design)
    hw = EmulatedStage()
    for kwargs, name in (({'engine': 'fpga'}, 'engine'), ({'n_ticks': 0}, 'n_ticks'),
                         ({'sleep_margin_s': -1.0}, 'sleep_margin_s'),
                         ({'watchdog_timeout_s': 0.0}, 'watchdog_timeout_s'),
                         ({'fifo_priority': 100}, 'fifo_priority'),
                         ({'telemetry_capacity': 1}, 'capacity'),
                         ({'r': [0.0, math.nan]}, 'r')):
        with pytest.raises(ValueError, match=name):
            RealtimeRunner(rc, hw, **kwargs)
    with pytest.raises(ValueError, match='Hardware protocol'):
        RealtimeRunner(rc, object())
    with pytest.raises(ValueError, match='command_min_v'):
        HardwareLimits(1.0, 2.0)
    with pytest.raises(NotImplementedError, match='read'):
        DriverTemplate().read()
    assert HardwareLimits(-5.0, 5.0).clamp(7.0) == 5.0


@pytest.mark.parametrize('engine', ENGINES)
def test_a_silent_supervisor_stops_the_loop_at_zero_volts(design, engine):
    """The owner (the ROS node) stops kicking: the loop stops itself and leaves 0 V."""
    r, u_ff, noise = experiment_signals(ExperimentConfig(test='tracking', duration=1.0))
    hw = EmulatedStage(initial_position=float(r[0]))
    run = RealtimeRunner(RuntimeController(design), hw, r, u_ff, noise, engine=engine,
                         supervisor_timeout_s=0.05)
    run.start()
    deadline = time.monotonic() + 30.0
    while run.running and run.status()['ticks'] < 100 and time.monotonic() < deadline:
        run.kick()                                   # the owner is alive ...
        time.sleep(0.005)
    assert run.join(30.0)                            # ... then silent: the loop stops itself
    st = run.status()
    assert st['supervisor_lost'] == 1 and not run.running and hw.output_v == 0.0
    assert st['ticks'] >= 100
    run.stop()


def test_separate_process_option_delivers_every_row_over_shared_memory(monkeypatch):
    """
    Run option (b) of the benchmark: the loop in a child process.

    Accounting and telemetry go over shared memory; every tick it ran reaches the
    parent exactly once.
    """
    from cglp_ros.bench import realtime as bench
    monkeypatch.setattr(bench, 'DURATION', 0.2)
    out = bench.process_variant()
    assert 0 < out['ticks'] <= 2000 and out['rows'] == out['ticks']
    assert 0.0 <= out['missed_fraction'] <= 1.0


@pytest.mark.parametrize('engine', ENGINES)
def test_gamma_requests_in_a_row_while_running_are_each_applied_once(design, engine):
    r, u_ff, noise = experiment_signals(ExperimentConfig(test='tracking', duration=1.0))
    run = RealtimeRunner(RuntimeController(design), EmulatedStage(initial_position=float(r[0])),
                         r, u_ff, noise, engine=engine)
    run.start()
    try:
        run.request_gamma(0.3)
        run.request_gamma(0.7)                       # waits for the loop to take the first
        deadline = time.monotonic() + 30.0
        while run.status()['switches'] < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        run.stop()
    st = run.status()
    assert st['switches'] == 2 and run.gamma == 0.7
    assert [g for _, g in run.switch_log] == [0.3, 0.7]
    assert run.switch_log[0][0] < run.switch_log[1][0]
    with pytest.raises(RuntimeError, match='runs once'):
        run.start()


def test_real_clock_slow_reads_are_each_a_missed_deadline(design):
    """
    Run on the real clock with read() sleeping 300 us every 50th call.

    Each of those ticks is flagged missed (its write comes after the next deadline),
    whatever else the machine does.
    """
    config = ExperimentConfig(test='tracking', duration=0.5, skip_s=0.0)
    r, u_ff, noise = experiment_signals(config)
    inner = EmulatedStage(initial_position=float(r[0]))
    slow_ticks = []

    class SlowRead(Wrapped):

        def read(self):
            y, t = self.inner.read()
            n = self.reads
            self.reads += 1
            if n % 50 == 49:
                slow_ticks.append(n)                 # the n-th tick run (telemetry row n)
                time.sleep(300e-6)
            return y, t

    run = RealtimeRunner(RuntimeController(design), SlowRead(inner), r, u_ff, noise,
                         engine='python', n_ticks=config.samples)
    run.run()
    st = run.status()
    tel = run.ring.drain()
    k = tel[:, K].astype(int)
    flagged = set(k[(tel[:, FLAGS].astype(int) & FLAG_MISSED) > 0])
    assert len(slow_ticks) == st['ticks'] // 50 and set(k[slow_ticks]) <= flagged
    assert st['late_writes'] == len(flagged) >= len(slow_ticks)
    assert st['missed'] == st['late_writes'] + st['skipped'] >= 3 * len(slow_ticks) - 2
    assert st['scheduled'] == config.samples == st['ticks'] + st['skipped']
    assert tel.shape[0] == st['ticks']
    assert st['faulted'] == 0


@pytest.mark.parametrize('engine', ENGINES)
def test_divergence_stops_the_loop_at_the_offline_simulators_detection_sample(design, engine):
    from cglp_core.runtime.divergence import DivergenceMonitor
    config = ExperimentConfig(test='tracking', duration=0.3, stage='spyder', skip_s=0.0,
                              e_limit=2e-7, hold_samples=20)
    offline = run_experiment(design, config)
    assert offline.diverged and offline.diverged_signal == 'e'
    detect = offline.samples - 1
    run, hw = _runner(design, config, engine,
                      divergence=DivergenceMonitor(config.e_limit, config.u_limit,
                                                   config.hold_samples))
    assert run.run() == detect + 1                   # stops after the detection tick
    st = run.status()
    assert st['diverged'] == 1 and st['diverged_tick'] == detect
    tel = run.ring.drain()
    # the same kernels in the same order up to the detection, in this run: the same bits
    np.testing.assert_array_equal(tel[:detect, U], offline.u[:detect])
    assert tel[detect, U] == 0.0 and int(tel[detect, FLAGS]) & FLAG_FAULT
    assert hw.output_v == 0.0
    assert run.divergence_message().startswith(f'diverged at t = {detect / config.fs:.4f} s')


def test_realtime_policy_is_best_effort_with_one_log_line(monkeypatch, caplog):
    import logging
    import os

    from cglp_core.runtime import rt_runner

    def refuse(*args):
        raise PermissionError(1, 'Operation not permitted')

    out = {}

    def in_thread():                                 # the policy applies to the calling thread
        monkeypatch.setattr(os, 'sched_setscheduler', refuse)
        out.update(rt_runner.apply_realtime_policy(cpu=sorted(os.sched_getaffinity(0))[0],
                                                   fifo_priority=50))

    with caplog.at_level(logging.WARNING, logger='cglp.rt'):
        t = threading.Thread(target=in_thread)
        t.start()
        t.join()
    assert out['fifo_priority'] is None and out['cpu'] is not None
    lines = [r.getMessage() for r in caplog.records if 'SCHED_FIFO' in r.getMessage()]
    assert len(lines) == 1 and 'best effort' in lines[0]
