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
The whole lockstep protocol without ROS: stage, controller and trajectory on a lossy bus.

:class:`~stage_sim.stepper.StageStepper`, :class:`~cglp_core.runtime.sample_loop.SampleLoop`
and :class:`~cglp_core.runtime.reference_server.ReferenceServer` exchange
their messages over an in-memory bus that loses any message with a given
probability, restarts a peer, or injects strays, on a simulated clock (the
periodic checks run whenever the bus is idle).  Every lost message is
resent by the protocol, so a run in which no peer lost its state equals
:func:`cglp_ros.lab.experiments.run_experiment` (the offline simulator) to
the bit; a restarted stage is a new run that equals it from sample 0.
"""
from __future__ import annotations

from collections import deque

from cglp_core.design import design_from_params
from cglp_core.runtime.controller import RuntimeController
from cglp_core.runtime.own_pause import TRANSPORT_REPAIR_S
from cglp_core.runtime.reference_server import ReferenceServer
from cglp_core.runtime.sample_loop import ERROR, LoopConfig, OK, SampleLoop, WARN
from cglp_core.sim.experiment import ExperimentConfig
from cglp_core.sim.reference_stream import ReferenceStream
import numpy as np
import pytest
from stage_sim.physics import make_stage
from stage_sim.stepper import StageStepper, StepperConfig

FS = 10e3
N = 1500
CONFIG = ExperimentConfig(test='tracking', duration=N / FS, stage='nominal')
DESIGN = design_from_params('cglp-gfore', 0.5)
TICK = 0.05          # simulated time between periodic checks when the bus is idle, s
RESEND = 0.1
TIMEOUT = 1.0


def truth():
    from cglp_ros.lab.experiments import run_experiment
    return np.asarray(run_experiment(DESIGN, CONFIG).u)


class Recorder:
    """
    A recorder of the encoder and command topics: ``speed`` messages written per bus message.

    It writes on while the bus is quiet too (``idle`` messages a tick): a real
    recorder's writer does not wait for traffic.

    ``backlog[topic]`` holds what it has not written yet (what DDS keeps in its
    reader history); ``peak`` is the longest backlog a topic had: above the
    history's depth, a real recorder loses messages.
    """

    TOPICS = ('encoder', 'command')

    def __init__(self, speed, idle=20):
        self.speed = speed
        self.idle = idle
        self.credit = 0.0
        self.backlog = {t: deque() for t in self.TOPICS}
        self.latest = dict.fromkeys(self.TOPICS)
        self.peak = 0

    def take(self, kind, k):
        if kind in self.backlog:
            self.backlog[kind].append(k)
            self.peak = max(self.peak, len(self.backlog[kind]))

    def write(self, n):
        """Write up to ``n`` more messages (topics in turn); the progress, or None."""
        self.credit += n
        while self.credit >= 1.0 and any(self.backlog.values()):
            for t in self.TOPICS:
                if self.backlog[t] and self.credit >= 1.0:
                    self.latest[t] = self.backlog[t].popleft()
                    self.credit -= 1.0
        self.credit = min(self.credit, 1.0)
        seen = [k for k in self.latest.values() if k is not None]
        return min(seen) if seen else None


class Net:
    """Stage, controller loop and trajectory server on one lossy FIFO bus."""

    def __init__(self, loss=0.0, seed=0, preview=50, recorder=None, window=0):
        self.rng = np.random.default_rng(seed)
        self.loss = loss
        self.bus = deque()
        self.t = 0.0
        self.events = []
        self.source = ReferenceStream(CONFIG)
        self.server = ReferenceServer(preview)
        self.runs = 0
        self.stage_paused = False
        self.held = []                         # messages queued for the paused stage
        self.applied: dict[str, dict[int, float]] = {}     # run -> k -> u_k the stage applied
        self.recorder = recorder
        self.window = window
        self.new_stage()
        self.new_controller()

    # ---------------------------------------------------------- peers
    def new_stage(self):
        self.runs += 1
        self.stage = StageStepper(make_stage('nominal', FS), StepperConfig(
            fs=FS, n_samples=N, initial_position=float(self.source[0][0]),
            resend_period_s=RESEND, lockstep_stall_timeout_s=TIMEOUT,
            recorder_window=self.window), self.events.append, run=f'cglp-run-{self.runs:08x}')
        self.applied[self.stage.run] = {}
        self.stage_out(self.stage.start(self.t))

    def new_controller(self):
        rc = RuntimeController(DESIGN, fs=FS)
        self.loop = SampleLoop(rc, LoopConfig(fs=FS, n_samples=N, stall_timeout_s=TIMEOUT),
                               self.events.append)
        self.loop.activate(self.t)

    def new_trajectory(self):
        self.server = ReferenceServer(self.server.preview)

    # ---------------------------------------------------------- messages
    def send(self, *msg):
        if self.loss and self.rng.random() < self.loss:
            return
        self.bus.append(msg)
        if self.recorder is not None:
            self.recorder.take(msg[0], msg[1])

    def record(self, n):
        """Let the recorder write ``n`` messages; its progress goes to the stage."""
        if self.recorder is not None:
            progress = self.recorder.write(n)
            if progress is not None:
                self.stage_out(self.stage.on_recorded(progress, self.t))

    def stage_out(self, sample):
        if sample is not None:
            self.send('encoder', sample.k, sample.y, self.stage.run)
            self.send('clock', sample.k)

    def controller_out(self, cmd):
        if cmd is not None:
            self.send('command', cmd.k, cmd.u, self.loop.run)

    def trajectory_out(self, span):
        if span is not None:
            for k in range(*span):
                self.send('reference', k, *self.source[k])

    def deliver(self, msg):
        kind, k = msg[0], msg[1]
        if kind == 'encoder':
            self.controller_out(self.loop.on_measurement(k, msg[2], self.t, msg[3]))
        elif kind == 'reference':
            self.controller_out(self.loop.on_reference(k, msg[2], msg[4], self.t))
        elif kind == 'command' and self.stage_paused:
            self.held.append(msg)
        elif kind == 'command':
            st = self.stage
            before = st.k
            sample = st.on_command(k, msg[2], self.t, msg[3])
            if st.k > before:
                self.applied[st.run].setdefault(before, msg[2])
            self.stage_out(sample)
        elif kind == 'clock':
            self.trajectory_out(self.server.on_clock(k))

    def run(self, until, max_ticks=100_000):
        """Deliver and tick until ``until()``; returns the simulated time it took."""
        t0 = self.t
        for _ in range(max_ticks):
            if until():
                return self.t - t0
            if self.bus:
                self.deliver(self.bus.popleft())
                if self.recorder is not None:
                    self.record(self.recorder.speed)
                continue
            self.t += TICK
            if self.recorder is not None:      # it writes on; its progress is sent again
                self.record(self.recorder.idle)
            if not self.stage_paused:
                self.stage_out(self.stage.check(self.t, max_gap=2 * TICK))
            self.controller_out(self.loop.check_stall(self.t, max_gap=2 * TICK))
        raise AssertionError(f'not done after {max_ticks} ticks: stage at {self.stage.k}, '
                             f'loop {self.loop.status()}')

    def start(self):
        self.trajectory_out(self.server.start())

    def u(self, run=None):
        got = self.applied[run or self.stage.run]
        return np.array([got.get(k, np.nan) for k in range(N)])

    def messages(self, level):
        return [e.message for e in self.events if e.level == level]


@pytest.mark.parametrize('loss, seed', [(0.0, 0), (0.02, 1), (0.2, 2)])
def test_lost_messages_are_resent_and_the_run_equals_offline(loss, seed):
    net = Net(loss=loss, seed=seed)
    net.start()
    net.run(lambda: net.stage.finished)
    np.testing.assert_array_equal(net.u(), truth())
    if loss:
        assert net.stage.counts['resent_samples'] > 0


def test_start_orders():
    """Trajectory first (its preview lost), or the stage long before the others."""
    net = Net()
    net.bus.clear()                                         # y_0 went to nobody
    net.start()
    net.bus.clear()                                         # so did the first preview
    net.run(lambda: net.stage.finished)
    np.testing.assert_array_equal(net.u(), truth())


def test_a_restarted_trajectory_serves_what_the_loop_waits_for():
    net = Net()
    net.start()
    net.run(lambda: net.stage.k >= 500)
    net.new_trajectory()                                    # its state gone, mid-run
    net.run(lambda: net.loop.pending is not None and net.loop.fault_kind == 'stall')
    assert 'trajectory stalled' in net.messages(ERROR)[-1]
    net.trajectory_out(net.server.start())
    net.run(lambda: net.stage.finished)
    np.testing.assert_array_equal(net.u(), truth())         # nothing lost


def test_a_restarted_controller_resumes_from_the_stage_sample():
    net = Net()
    net.start()
    net.run(lambda: net.stage.k >= 500)
    net.bus.clear()                                         # the old controller's queue
    k = net.stage.k
    net.new_controller()                                    # a fresh process
    net.run(lambda: net.stage.k > k + 10)
    assert net.stage.counts['command_stalls'] == 0     # y_k resent long before the limit
    net.run(lambda: net.stage.finished)
    u = net.u()
    assert not np.isnan(u).any()                            # every sample closed
    np.testing.assert_array_equal(u[:k], truth()[:k])       # before the restart: unchanged


def test_a_restarted_stage_is_a_new_run_equal_to_offline():
    net = Net()
    net.start()
    net.run(lambda: net.stage.k >= 700)
    old = net.stage.run
    net.bus.clear()
    net.new_stage()
    net.run(lambda: net.stage.finished)
    assert net.loop.run == net.stage.run != old and net.loop.counts['restarts'] == 1
    assert any('stage restarted' in m for m in net.messages(WARN))
    np.testing.assert_array_equal(net.u(), truth())


def test_a_missing_controller_is_reported_by_the_stage_and_recovers():
    net = Net()
    net.start()
    net.run(lambda: net.stage.k >= 300)
    saved = net.deliver
    k = net.stage.k
    # the controller is gone: drop everything addressed to it for a while
    net.deliver = lambda msg: None if msg[0] in ('encoder', 'reference') else saved(msg)
    net.run(lambda: net.stage.counts['command_stalls'] == 1)
    assert any(f'controller stalled: no command for sample {k}' in m
               for m in net.messages(ERROR)), net.messages(ERROR)
    net.deliver = saved
    net.run(lambda: net.stage.finished)
    assert any(f'commands again at sample {k}' in m for m in net.messages(OK))
    np.testing.assert_array_equal(net.u(), truth())         # y_k resent: nothing lost


def test_strays_in_a_quiet_gap_never_become_the_waited_for_sample():
    """While the stage stands (paused): strays of no run, another run, old and future samples."""
    net = Net()
    net.start()
    net.run(lambda: net.stage.k >= 400)
    net.stage_paused = True
    net.run(lambda: net.loop.fault_kind == 'stall')         # 'stage stalled'
    run, k = net.stage.run, net.loop.k_done
    for stray in [(N - 1, 0.0, ''), (0, 0.0, ''), (k + 1, 1e-3, 'cglp-run-0badf00d'),
                  (k - 3, 0.0, run), (k + 50, 1e-3, run), (k + 1, 1e-3, '')]:
        net.controller_out(net.loop.on_measurement(stray[0], stray[1], net.t, stray[2]))
    c = net.loop.counts
    assert (c['foreign_samples'], c['out_of_order_samples'], c['out_of_window_samples']) \
        == (4, 1, 1)
    assert net.loop.run == run and net.loop.pending is None
    net.stage_paused = False
    net.bus.extendleft(reversed(net.held))                  # the stage resumes: its queue
    net.run(lambda: net.stage.finished)
    np.testing.assert_array_equal(net.u(), truth())


def test_an_own_pause_blames_no_peer():
    """A process that did not run (SIGSTOP) for 10 stall limits reports no stall on resuming."""
    net = Net()
    net.start()
    net.run(lambda: net.stage.k >= 200)
    net.stage_paused = True                        # commands wait: both sides stand
    net.run(lambda: net.loop.pending is None and not net.bus)
    st, lp = net.stage, net.loop
    st.check(net.t, max_gap=2 * TICK)
    lp.check_stall(net.t, max_gap=2 * TICK)
    net.t += 10 * TIMEOUT                          # neither ran meanwhile
    assert st.check(net.t, max_gap=2 * TICK) is not None    # y_k sent again at once
    assert lp.check_stall(net.t, max_gap=2 * TICK) is None
    assert st.counts['command_stalls'] == 0 and lp.counts['stalls'] == 0
    # but a stage that runs on and gets no command does report: after the limit
    # plus the transport's repair time (what came while it stood may be held back)
    t_resume = net.t
    n_limit = round((TIMEOUT + TRANSPORT_REPAIR_S) / TICK)
    for j in range(1, n_limit):
        st.check(t_resume + j * TICK, max_gap=2 * TICK)
    assert st.counts['command_stalls'] == 0
    for j in range(n_limit, n_limit + 3):
        st.check(t_resume + j * TICK, max_gap=2 * TICK)
    assert st.counts['command_stalls'] == 1
    assert 'controller stalled' in net.messages(ERROR)[-1]


def test_a_slow_recorder_paces_the_loop_and_loses_nothing():
    """
    A recorder that writes a third of the loop's messages: the stage holds y_k for it.

    Its backlog (what DDS holds for it) stays within the window, so nothing is
    lost, and the loop is still the offline run.  Unpaced, the same recorder
    falls behind by most of the run: a real one loses what overflows its history.
    """
    window = 100
    net = Net(recorder=Recorder(speed=1 / 3), window=window)
    net.start()
    net.run(lambda: net.stage.finished)
    np.testing.assert_array_equal(net.u(), truth())
    assert net.stage.counts['recorder_holds'] > 0 and net.stage.counts['recorder_stalls'] == 0
    assert net.recorder.peak <= window + 1
    assert not net.messages(ERROR)
    unpaced = Net(recorder=Recorder(speed=1 / 3), window=0)
    unpaced.start()
    unpaced.run(lambda: unpaced.stage.finished)
    assert unpaced.recorder.peak > N / 2 and unpaced.stage.counts['recorder_holds'] == 0


def test_a_stopped_recorder_holds_the_loop_names_the_recorder_and_resumes():
    window = 100
    net = Net(recorder=Recorder(speed=1.0), window=window)
    net.start()
    net.run(lambda: net.stage.k >= 400)
    net.recorder.speed = net.recorder.idle = 0     # paused: it writes nothing
    net.run(lambda: net.stage.counts['recorder_stalls'] == 1)
    k, resent = net.stage.k, net.stage.counts['resent_samples']
    assert net.stage.held and k - net.recorder.write(0) > window
    stalled = [m for m in net.messages(ERROR) if 'recorder stalled' in m]
    assert stalled and f'holds y_{k}' in stalled[0], net.messages(ERROR)
    assert not any('controller stalled' in m for m in net.messages(ERROR))
    t_end = net.t + 5 * TIMEOUT
    net.run(lambda: net.t > t_end)                   # a while longer: still held
    assert net.stage.k == k and net.stage.counts['resent_samples'] == resent  # y_k never sent
    net.recorder.speed, net.recorder.idle = 1.0, 20
    net.run(lambda: net.stage.finished)
    assert any('the recorder caught up' in m for m in net.messages(OK))
    assert net.recorder.peak <= window + 1
    np.testing.assert_array_equal(net.u(), truth())   # held, not lost
