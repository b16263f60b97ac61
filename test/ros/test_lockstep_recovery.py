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
Faults of the lockstep loop over DDS, each node in its own process (as ``ros2 launch``).

Pause (SIGSTOP) and resume of every node, kill (SIGKILL) and restart of every
node, two start orders, the README's reconfiguration sequence over the
lifecycle and parameter services, and stray samples (stale, future, zero
stamped, of another run) in a quiet gap.  Each fault is held until the data
shows it (the ERROR naming the missing peer, the counters of the strays) and
each test waits for the loop to close samples again; where nothing was lost
the commands equal the offline run to the bit.

Every wait is a deadline on data (generous, it only guards against hangs);
no assertion depends on how fast anything runs.  The truth is
:func:`cglp_ros.lab.experiments.run_experiment` (the offline simulator).
"""
from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip('rclpy')   # the tests need it; the module imports it lazily

pytestmark = [pytest.mark.timeout(300), pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[2]
HANG_S = 90.0
FS = 10000.0
DURATION = 0.5
N = int(DURATION * FS)
ELEMENT, GAMMA = 'cglp-gfore', 0.5
COMMON = [f'duration:={DURATION}', 'mode:=lockstep', f'sample_rate_hz:={FS}']
NODES = {
    'stage_sim': ('cglp_ros.nodes.stage', ['preset:=nominal', 'initial_position:=-0.0005']),
    'controller': ('cglp_ros.nodes.controller', [f'element:={ELEMENT}', f'gamma:={GAMMA}',
                                                 'diagnostics_period_s:=0.2']),
    'trajectory': ('cglp_ros.nodes.trajectory', ['test:=tracking']),
    'recorder': ('cglp_ros.nodes.recorder', ['stamp_source:=header']),
}


def offline_u():
    """Return the offline run's commands (the truth for a run in which nothing was lost)."""
    from cglp_core.design import design_from_params
    from cglp_core.sim.experiment import ExperimentConfig
    from cglp_ros.lab.experiments import run_experiment
    ref = run_experiment(design_from_params(ELEMENT, GAMMA),
                         ExperimentConfig(test='tracking', duration=DURATION, stage='nominal'))
    return np.asarray(ref.u)


class Loop:
    """The three node processes, a monitor node in this process, and the faults."""

    def __init__(self, context, log_path: Path):
        from cglp_ros.nodes.common import make_executor
        from cglp_ros.wire import topics as T
        from cglp_ros.wire.codec import tagged_joint_decoder
        from cglp_ros.wire.stamps import RUN_ID_LEN, sample_of
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node
        from sensor_msgs.msg import JointState
        self.context = context
        self.log_path = log_path
        self.log = open(log_path, 'w')
        self.procs: dict[str, subprocess.Popen] = {}
        self.node = Node('recovery_monitor', context=context)
        self.executor = make_executor(context)
        self.executor.add_node(self.node)
        self.u: dict[str, dict[int, float]] = {}        # run id -> k -> u_k (first sent)
        self.last_k = -1                                # newest sample commanded
        self.commands = 0
        self.diags: list[tuple[str, int, str]] = []     # (node, level, message)
        self.values: dict[str, dict] = {}               # node -> newest status values
        dec = tagged_joint_decoder((0, 0, 1), RUN_ID_LEN)

        def on_command(raw):
            sec, nsec, run, _, _, eff = dec(raw)
            k = sample_of(sec, nsec, FS)
            self.u.setdefault(run, {}).setdefault(k, eff[0])
            self.last_k = k
            self.commands += 1

        def on_diag(msg):
            for s in msg.status:
                name = s.name.split(':')[0].lstrip('/')
                level = s.level[0] if isinstance(s.level, bytes) else int(s.level)
                self.diags.append((name, level, s.message))
                self.values[name] = {kv.key: kv.value for kv in s.values}

        self.subs = [self.node.create_subscription(JointState, T.COMMAND, on_command,
                                                   T.data_qos(), raw=True),
                     self.node.create_subscription(DiagnosticArray, T.DIAGNOSTICS, on_diag, 100)]

    # ------------------------------------------------------------ processes
    def start(self, name: str, *extra: str) -> None:
        module, params = NODES[name]
        args = [sys.executable, '-m', module, '--ros-args']
        common = () if name == 'recorder' else COMMON       # it has no mode or duration
        for p in (*common, *params, *extra):
            args += ['-p', p]
        self.procs[name] = subprocess.Popen(args, cwd=ROOT, env=dict(os.environ),
                                            stdout=self.log, stderr=subprocess.STDOUT)

    def pause(self, name: str) -> None:
        self.procs[name].send_signal(signal.SIGSTOP)

    def resume(self, name: str) -> None:
        self.procs[name].send_signal(signal.SIGCONT)

    def kill(self, name: str) -> None:
        proc = self.procs.pop(name)
        proc.kill()
        proc.wait(30)

    def close(self) -> None:
        from cglp_ros.nodes.common import stop_processes
        for proc in self.procs.values():
            proc.send_signal(signal.SIGCONT)            # a paused node must see its SIGTERM
        stop_processes(list(self.procs.values()))
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.log.close()

    # ------------------------------------------------------------ waiting on data
    def tail(self) -> str:
        self.log.flush()
        return self.log_path.read_text()[-4000:]

    def wait(self, cond, what: str) -> None:
        deadline = time.monotonic() + HANG_S
        while not cond():
            for name, proc in self.procs.items():
                assert proc.poll() is None, f'{name} exited\n{self.tail()}'
            assert time.monotonic() < deadline, (
                f'no {what} within {HANG_S} s\n{self.tail()}\nlatest status values: '
                f'{self.values}\nlast statuses: {self.diags[-12:]}')
            self.executor.spin_once(timeout_sec=0.01)

    def wait_progress(self, k_min: int, what: str = 'progress') -> None:
        """Wait until a command for sample k_min or later came (the loop closes samples)."""
        self.wait(lambda: self.last_k >= k_min, f'{what} (command for sample {k_min})')

    def wait_diag(self, node: str, level, text: str, since: int = 0) -> int:
        """Wait for a status of ``node`` at ``level`` (None: any) with ``text``; its index."""
        found = []

        def seen():
            for i in range(since, len(self.diags)):
                n, lv, msg = self.diags[i]
                if n == node and (level is None or lv == level) and text in msg:
                    found.append(i)
                    return True
            return False
        self.wait(seen, f'{node} status {level} {text!r}')
        return found[0]

    def wait_finished(self) -> None:
        self.wait(lambda: any(len(u) == N and max(u) == N - 1 for u in self.u.values()),
                  f'a run with all {N} commands')

    def run_ids(self) -> list[str]:
        return list(self.u)

    def commands_of(self, run: str) -> np.ndarray:
        u = np.full(N, np.nan)
        for k, v in self.u[run].items():
            if 0 <= k < N:
                u[k] = v
        return u


@pytest.fixture
def loop(ros_context, tmp_path):
    lp = Loop(ros_context, tmp_path / 'nodes.log')
    yield lp
    lp.close()


ERROR, WARN, OK = 2, 1, 0


def test_pauses_strays_and_reconfiguration(loop):
    """
    Start trajectory, controller, stage in that order; pause each node; strays; reconfigure.

    Up to the reconfiguration nothing is lost, so the commands equal the offline
    run to the bit; a paused controller is never reported as a stage stall.
    Then the README's sequence (deactivate, cleanup, set gamma, configure,
    activate) with strays (zero and future stamped) while the controller is
    inactive: the loop resumes by itself and runs to the end.
    """
    from cglp_ros.wire import topics as T
    from cglp_ros.wire.codec import tagged_joint_encoder
    from cglp_ros.wire.stamps import split_stamp, stamp_ns
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    stray_pub = loop.node.create_publisher(JointState, T.ENCODER, T.data_qos())
    change = loop.node.create_client(ChangeState, '/controller/change_state')
    setp = loop.node.create_client(SetParameters, '/controller/set_parameters')
    # start order: the trajectory first (its first preview goes to nobody), then the
    # controller, then the stage, each once the one before reports on /diagnostics
    loop.start('trajectory', 'wait_for_subscribers:=0')
    loop.wait_diag('trajectory', WARN, '')
    loop.start('controller')
    loop.wait_diag('controller', None, 'active')
    loop.start('stage_sim')
    loop.wait_progress(1000, 'a loop started trajectory first')
    run = loop.run_ids()[0]

    # the stage paused: the controller names the stage; strays meanwhile are ignored
    loop.pause('stage_sim')
    mark = len(loop.diags)
    loop.wait_diag('controller', ERROR, 'stage stalled', mark)
    k = loop.last_k
    raw = lambda k, frame, y=0.0: tagged_joint_encoder((1, 0, 0), frame)(  # noqa: E731
        *split_stamp(stamp_ns(k, FS)), y)
    strays = [raw(N - 1, ''), raw(0, ''), raw(k + 1, 'cglp-run-0badf00d'),
              raw(k - 3, run), raw(k + 50, run, 1e-3)]
    for message in strays:
        stray_pub.publish(message)

    def counted():
        v = loop.values.get('controller', {})
        return (int(v.get('foreign_samples', 0)) >= 3 and int(v.get('out_of_order_samples', 0))
                >= 1 and int(v.get('out_of_window_samples', 0)) >= 1)
    loop.wait(counted, 'the strays in the controller counters')
    loop.resume('stage_sim')
    loop.wait_diag('controller', OK, 'recovered', mark)
    loop.wait_progress(k + 500, 'progress after the stage resumed')

    # the controller paused: the stage names the controller, the controller blames nobody
    loop.pause('controller')
    mark = len(loop.diags)
    loop.wait_diag('stage_sim', ERROR, 'controller stalled', mark)
    k = loop.last_k
    loop.resume('controller')
    loop.wait_diag('stage_sim', OK, 'commands again', mark)
    loop.wait_progress(k + 500, 'progress after the controller resumed')
    assert not any(n == 'controller' and 'stage stalled' in m for n, _, m in loop.diags[mark:]), \
        [d for d in loop.diags[mark:] if d[0] == 'controller' and d[1]] + [loop.tail()]

    # the trajectory paused: the loop runs out of references and waits for them
    loop.pause('trajectory')
    mark = len(loop.diags)
    loop.wait_diag('controller', ERROR, 'trajectory stalled', mark)
    loop.resume('trajectory')
    loop.wait_diag('controller', OK, 'recovered', mark)
    loop.wait_progress(loop.last_k + 200, 'progress after the trajectory resumed')

    # the reconfiguration sequence, strays while inactive
    def call(client, request):
        future = client.call_async(request)
        loop.wait(future.done, f'an answer of {client.srv_name}')
        return future.result()

    def transition(tid):
        request = ChangeState.Request()
        request.transition.id = tid
        assert call(change, request).success, tid

    transition(Transition.TRANSITION_DEACTIVATE)
    k_off = loop.last_k
    before = loop.values['controller'].get('foreign_samples')
    for j in (N - 1, 0):
        stray_pub.publish(raw(j, ''))
    loop.wait(lambda: loop.values['controller'].get('foreign_samples') != before
              and int(loop.values['controller'].get('foreign_samples', 0)) >= 2,
              'the strays in the inactive controller counters')
    transition(Transition.TRANSITION_CLEANUP)
    request = SetParameters.Request()
    request.parameters = [Parameter('gamma', value=0.3).to_parameter_msg()]
    assert call(setp, request).results[0].successful
    transition(Transition.TRANSITION_CONFIGURE)
    transition(Transition.TRANSITION_ACTIVATE)
    loop.wait_progress(k_off + 500, 'progress after the reconfiguration')
    loop.wait_finished()
    assert loop.run_ids() == [run]                          # one run throughout
    u, truth = loop.commands_of(run), offline_u()
    # up to the deactivation nothing was lost: the offline run to the bit
    np.testing.assert_array_equal(u[:k_off], truth[:k_off])
    assert not np.isnan(u).any()                            # and every sample closed


def test_kill_and_restart_of_every_node(loop):
    """
    Start stage, controller, trajectory (the stage first, not waiting); kill and restart each.

    A restarted trajectory serves the references the loop waits for (nothing
    lost); a restarted controller starts from the stage's current sample; a
    restarted stage is a new run from sample 0 that the controller follows
    (reset), so that run equals the offline run to the bit.
    """
    loop.start('stage_sim', 'wait_for_subscribers:=0')
    loop.start('controller')
    loop.wait_diag('controller', WARN, 'waiting for')
    loop.start('trajectory')
    loop.wait_progress(1000, 'a loop started stage first')

    loop.kill('trajectory')
    mark = len(loop.diags)
    loop.wait_diag('controller', ERROR, 'trajectory stalled', mark)
    k = loop.last_k
    loop.start('trajectory')
    loop.wait_progress(k + 500, 'progress after the trajectory restarted')

    loop.kill('controller')
    mark = len(loop.diags)
    loop.wait_diag('stage_sim', ERROR, 'controller stalled', mark)
    k = loop.last_k
    loop.start('controller')
    loop.wait_progress(k + 500, 'progress after the controller restarted')

    first = loop.run_ids()
    loop.kill('stage_sim')
    mark = len(loop.diags)
    loop.wait_diag('controller', ERROR, 'stage stalled', mark)
    loop.start('stage_sim')
    loop.wait(lambda: len(loop.run_ids()) == 2, 'commands of the new stage run')
    new = [r for r in loop.run_ids() if r not in first][0]
    loop.wait_diag('controller', WARN, 'stage restarted', mark)
    loop.wait(lambda: len(loop.u[new]) == N and max(loop.u[new]) == N - 1,
              'every command of the new run')
    np.testing.assert_array_equal(loop.commands_of(new), offline_u())


def test_a_paused_recorder_holds_a_paced_loop_and_the_bag_is_complete(loop, tmp_path):
    """
    The stage paced by the recorder (recorder_window): pause the recorder for 3 s.

    The stage holds y_k and names the recorder; after SIGCONT the loop goes
    on by itself; the bag holds every sample of every topic, ``cglp analyze``
    calls it complete, and the commands are the offline run to the bit.
    """
    from cglp_ros.wire.topics import LOCKSTEP_RECORDER_WINDOW as W
    bag = tmp_path / 'bag'
    loop.start('recorder', f'bag_path:={bag}')
    loop.wait_diag('recorder', None, 'recording')
    loop.start('controller')
    loop.start('trajectory', 'wait_for_subscribers:=2')
    loop.start('stage_sim', 'wait_for_subscribers:=2', f'recorder_window:={W}')
    loop.wait_progress(500, 'a paced loop started')
    loop.pause('recorder')
    mark = len(loop.diags)
    loop.wait_diag('stage_sim', ERROR, 'recorder stalled', mark)
    held = loop.values['stage_sim']
    assert held.get('held') == 'True', held
    k = loop.last_k
    time.sleep(2.0)                                    # held: nothing moves meanwhile
    loop.executor.spin_once(timeout_sec=0.1)
    assert loop.last_k == k
    assert k - int(held['recorded_sample']) <= W + 1, held
    loop.resume('recorder')
    loop.wait_diag('stage_sim', OK, 'the recorder caught up', mark)
    loop.wait_finished()
    run = loop.run_ids()[0]
    np.testing.assert_array_equal(loop.commands_of(run), offline_u())
    proc = loop.procs.pop('recorder')
    proc.send_signal(signal.SIGINT)
    assert proc.wait(60) == 0, loop.tail()
    from rosbags.rosbag2 import Reader

    from cglp_ros.bag import analyze_bag
    from cglp_ros.wire import topics as T
    from cglp_ros.wire.codec import decode_stamp
    ks: dict[str, set[int]] = {}
    with Reader(bag) as reader:
        for conn, _, raw in reader.messages():
            if conn.msgtype == T.JOINT_STATE:
                sec, nsec = decode_stamp(raw)
                ks.setdefault(conn.topic, set()).add((sec * 10**9 + nsec) * int(FS) // 10**9)
    for topic in ('/' + T.ENCODER, '/' + T.COMMAND, '/' + T.ERROR):
        missing = sorted(set(range(N)) - ks[topic])
        assert not missing, (topic, len(missing), missing[:3], missing[-3:],
                             {t: len(v) for t, v in ks.items()}, loop.tail())
    analysis = analyze_bag(bag)
    assert analysis.complete and analysis.samples == N, analysis.notes
