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
Controller faults and lifecycle over real rclpy.

Re-activation, bounded buffers, transitions that raise, implausible stamps, the
executor fallback, bringup's signals.

Time limits here only guard against hangs; no assertion depends on how fast a
run is.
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

sys.path.insert(0, str(Path(__file__).parents[1]))   # test/: the shared helpers
pytest.importorskip('rclpy')

from ros_harness import Harness, make_plant, tracking_signals  # noqa: E402

pytestmark = pytest.mark.timeout(180)
ROOT = Path(__file__).resolve().parents[2]
HANG_S = 60.0


# ---------------------------------------------------------------- helpers
def spin_until(executor, cond, timeout=HANG_S) -> bool:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.01)
    return True


def spin_for(executor, seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)


def lockstep_bringup(context, n, element='cglp-gfore', **params):
    """Stage, trajectory, controller and a monitor of n samples (no recorder), started."""
    from cglp_ros.bringup import _split_params, Bringup, experiment_overrides
    base = experiment_overrides('tracking', n / 1e4, 'nominal')
    base.update({'controller.element': element, 'controller.gamma': 0.5,
                 'controller.diagnostics_period_s': 3600.0})
    base.update({f'controller.{k}': v for k, v in params.items()})
    bring = Bringup(context, _split_params(base), record=False, monitor_samples=n)
    assert bring.controller.state_label == 'active', bring.controller.fault
    bring.wait_matched()
    bring.start()
    return bring


def lifecycle_state(node) -> str:
    return node._state_machine.current_state[1]


# ---------------------------------------------------------------- 1. re-activation
def test_lockstep_deactivate_then_activate_completes_the_run(ros_context):
    n = 2000
    bring = lockstep_bringup(ros_context, n)
    try:
        ctrl, stage, ex = bring.controller, bring.stage, bring.executor
        assert spin_until(ex, lambda: stage.k >= 500)
        ctrl.trigger_deactivate()
        assert lifecycle_state(ctrl) == 'inactive'
        spin_for(ex, 0.3)
        k_stop = stage.k
        spin_for(ex, 0.3)
        assert stage.k == k_stop and not stage.finished    # lockstep: the stage waits
        assert ctrl.refs and min(ctrl.refs) <= k_stop       # references kept while inactive
        ctrl.trigger_activate()
        assert spin_until(ex, lambda: stage.finished), (stage.k, ctrl.fault, ctrl.counts)
        assert stage.k == n and ctrl.active and lifecycle_state(ctrl) == 'active'
        assert ctrl.counts['stalls'] == 0 and ctrl.fault == ''
        mon = bring.monitor
        assert spin_until(ex, lambda: mon.last_k == n - 1)
        # every sample has its error except at most the one the deactivation gave 0 V
        assert mon.count >= n - 1
        e = mon.e[np.isfinite(mon.e)]
        assert e.size >= n - 1 and np.max(np.abs(e)) < 1e-4  # the loop closed again
    finally:
        bring.destroy()


def test_activate_after_a_divergence_resumes(ros_context):
    from rclpy.parameter import Parameter
    n = 3000
    # u_limit, not e_limit: a safety limit (e_limit) may be raised only while unconfigured
    bring = lockstep_bringup(ros_context, n, element='linear', u_limit=1e-6,
                             divergence_hold_samples=50)
    try:
        ctrl, stage, ex = bring.controller, bring.stage, bring.executor
        assert spin_until(ex, lambda: bool(ctrl.divergence))
        k_div = ctrl.k_done
        spin_for(ex, 0.3)
        assert lifecycle_state(ctrl) == 'inactive' and not stage.finished
        assert stage.k == k_div + 1                         # waiting for its command
        message = ctrl.fault
        result = ctrl.set_parameters([Parameter('u_limit', value=1e3)])[0]
        assert result.successful, result.reason
        ctrl.trigger_activate()
        assert spin_until(ex, lambda: stage.finished), (stage.k, ctrl.fault, ctrl.counts)
        assert ctrl.active and ctrl.divergence == '' and ctrl.counts['stalls'] == 0
        mon = bring.monitor
        assert spin_until(ex, lambda: mon.last_k == n - 1)
        assert mon.count == n                               # k_div had its error, 0 V
        assert 'activate again to resume' in message
    finally:
        bring.destroy()


def test_stage_stall_is_reported_after_a_reactivation(ros_context):
    h = Harness(ros_context, {'element': 'cglp-gfore', 'gamma': 0.5,
                              'lockstep_stall_timeout_s': 0.1, 'diagnostics_period_s': 3600.0})
    try:
        r, ff = tracking_signals(100)
        plant = make_plant(r[0])
        for k in range(50):
            u = h.step(k, plant.measure(), r[k], ff[k])
            assert u is not None
            plant.step(u)
        h.ctrl.trigger_deactivate()
        h.ctrl.trigger_activate()                           # no sample came meanwhile
        assert h.wait(lambda: any(d[0] == 2 and 'stage stalled' in d[1] and 'sample 50' in d[1]
                                  for d in h.diags), 10.0), h.diags
        assert h.ctrl.counts['stalls'] == 1
        for k in range(50, 60):                             # and it resumes at 50
            u = h.step(k, plant.measure(), r[k], ff[k])
            assert u is not None
            plant.step(u)
        assert any('recovered at sample 50' in d[1] for d in h.diags)
    finally:
        h.close()


# ---------------------------------------------------------------- 2. bounded references
@pytest.mark.parametrize('mode', ['realtime', 'lockstep'])
def test_references_stay_bounded_while_inactive_and_activate_uses_them(ros_context, mode):
    from cglp_ros.wire import topics as T
    h = Harness(ros_context, {'element': 'cglp-gfore', 'gamma': 0.5, 'mode': mode,
                              'stall_timeout_factor': 1000.0, 'diagnostics_period_s': 3600.0})
    try:
        ctrl = h.ctrl
        r, ff = tracking_signals(200)
        plant = make_plant(r[0])
        for k in range(10):                                 # a few closed samples first
            assert h.step(k, plant.measure(), r[k], ff[k]) is not None
        ctrl.trigger_deactivate()
        total = 5 * T.QOS_DEPTH
        peak = 0
        for start in range(10, total, 250):                 # batches the QoS depth keeps
            last = min(start + 250, total) - 1
            for k in range(start, last + 1):
                h.send_reference(k, 1e-6 * k, 0.0)
            assert h.wait(lambda: ctrl.ref_latest is not None and ctrl.ref_latest[0] == last,
                          30.0)
            peak = max(peak, len(ctrl.refs))
        assert peak <= 2 * T.QOS_DEPTH
        assert min(ctrl.refs) >= total - 1 - 2 * T.QOS_DEPTH  # the newest ones were kept
        assert h.ctrl.status_values()['buffered_references'] == len(ctrl.refs)
        # activate: the next sample uses its buffered reference
        k = total - 100
        ctrl.trigger_activate()
        h.send_encoder(k, 0.0)
        assert h.wait(lambda: k in h.e)
        assert h.e[k] == pytest.approx(1e-6 * k, abs=0.0)
        assert ctrl.counts['late_references'] == 0 and ctrl.fault == ''
    finally:
        h.close()


# ---------------------------------------------------------------- 4. lifecycle errors
def test_configure_error_is_reported_and_a_later_configure_is_clean(ros_context, monkeypatch):
    from cglp_ros.nodes import controller as C
    from cglp_ros.nodes.common import make_executor
    from cglp_ros.wire import topics as T
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.lifecycle import TransitionCallbackReturn
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    ctrl = C.ControllerNode(context=ros_context, parameter_overrides=[
        Parameter('autostart', value=False), Parameter('diagnostics_period_s', value=3600.0)])
    probe = Node('probe', context=ros_context)
    diags = []
    probe.create_subscription(DiagnosticArray, T.DIAGNOSTICS, lambda m: diags.extend(
        (s.level, s.message) for s in m.status if s.name == f'/controller: {C.DIAG_TASK}'), 100)
    ex = make_executor(ros_context)
    ex.add_node(ctrl)
    ex.add_node(probe)
    try:
        assert spin_until(ex, lambda: ctrl.diag_pub.get_subscription_count() >= 1)

        def broken(v):
            raise RuntimeError('design service unavailable')

        monkeypatch.setattr(C, 'build_runtime', broken)
        assert ctrl.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert lifecycle_state(ctrl) == 'unconfigured'
        assert 'RuntimeError' in ctrl.fault and 'design service unavailable' in ctrl.fault
        assert ctrl.ctrl is None and ctrl.command_pub is None
        assert spin_until(ex, lambda: any(lv == b'\x02' and 'RuntimeError' in msg
                                          for lv, msg in diags)), diags
        monkeypatch.undo()

        assert ctrl.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert ctrl.trigger_activate() == TransitionCallbackReturn.SUCCESS
        assert spin_until(ex, lambda: probe.count_publishers(T.COMMAND) >= 1)
        spin_for(ex, 0.2)
        assert probe.count_publishers(T.COMMAND) == 1

        # a transition that raises -> error processing: topics and controller destroyed
        def boom():
            raise RuntimeError('amplifier enable failed')

        ctrl.trigger_deactivate()
        monkeypatch.setattr(ctrl.ctrl, 'reset', boom)
        assert ctrl.trigger_activate() == TransitionCallbackReturn.ERROR
        assert lifecycle_state(ctrl) == 'unconfigured'
        assert 'activate failed: RuntimeError: amplifier enable failed' in ctrl.fault
        assert ctrl.ctrl is None and ctrl.command_pub is None and not ctrl.active
        assert spin_until(ex, lambda: any('amplifier enable failed' in msg
                                          for _, msg in diags)), diags
        assert spin_until(ex, lambda: probe.count_publishers(T.COMMAND) == 0)
        assert ctrl.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert ctrl.trigger_activate() == TransitionCallbackReturn.SUCCESS
        assert spin_until(ex, lambda: probe.count_publishers(T.COMMAND) >= 1)
        spin_for(ex, 0.2)
        assert probe.count_publishers(T.COMMAND) == 1         # no duplicate publisher
        assert probe.count_subscribers(T.ENCODER) == 1
    finally:
        ex.remove_node(ctrl)
        ex.remove_node(probe)
        ctrl.destroy_node()
        probe.destroy_node()
        ex.shutdown(timeout_sec=1.0)


# ---------------------------------------------------------------- 3. stage restart
def test_a_new_encoder_publisher_resynchronises_the_loop(ros_context):
    """A restarted stage (a new publisher) starts again at sample 0 with no quiet gap."""
    from cglp_ros.wire import topics as T
    from sensor_msgs.msg import JointState
    h = Harness(ros_context, {'element': 'cglp-gfore', 'gamma': 0.5,
                              'diagnostics_period_s': 3600.0})
    try:
        r, ff = tracking_signals(100)
        plant = make_plant(r[0])
        for k in range(50):
            u = h.step(k, plant.measure(), r[k], ff[k])
            assert u is not None
            plant.step(u)
        h.spin_for(0.2)                                   # queued match events come in
        assert not any('new encoder publisher' in d[1] for d in h.diags), h.diags
        h.node.destroy_publisher(h.enc_pub)               # the stage process goes away
        h.enc_pub = h.node.create_publisher(JointState, T.ENCODER, T.data_qos())
        assert h.wait(lambda: any(d[0] == 1 and 'new encoder publisher' in d[1]
                                  for d in h.diags), 10.0), h.diags
        h.u.clear()
        plant = make_plant(r[0])
        for k in range(20):                               # the new run, from sample 0
            u = h.step(k, plant.measure(), r[k], ff[k])
            assert u is not None, k
            plant.step(u)
        assert h.ctrl.counts['restarts'] == 1 and h.ctrl.counts['out_of_order_samples'] == 0
        assert any('stage restarted' in d[1] for d in h.diags)
    finally:
        h.close()


def test_cleanup_and_configure_keep_the_waiting_lockstep_sample(ros_context):
    """Issue 13: cleanup, configure, activate while a lockstep stage waits forgot its sample."""
    h = Harness(ros_context, {'element': 'cglp-gfore', 'gamma': 0.5,
                              'diagnostics_period_s': 3600.0})
    try:
        for k in range(10):
            assert h.step(k, 0.0, 1e-6) is not None
        h.ctrl.trigger_deactivate()
        h.send_encoder(10, 0.0)                            # the stage waits for u_10
        assert h.wait(lambda: h.ctrl.loop.idle_sample is not None)
        from rclpy.lifecycle import TransitionCallbackReturn
        assert h.ctrl.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
        assert h.ctrl.loop is None
        assert h.ctrl.trigger_configure() == TransitionCallbackReturn.SUCCESS
        # configure made new endpoints: wait until both sides of every one have matched
        # (discovery is one-sided for a while, and a message sent meanwhile is lost)
        assert h.wait(lambda: h.ctrl.encoder_sub.get_publisher_count() >= 1
                      and h.ctrl.reference_sub.get_publisher_count() >= 1
                      and h.ctrl.command_pub.get_subscription_count() >= 1
                      and h.ctrl.error_pub.get_subscription_count() >= 1
                      and h.ref_pub.get_subscription_count() >= 1
                      and h.e_sub.get_publisher_count() >= 1
                      and h.u_sub.get_publisher_count() >= 1, 10.0)
        h.ctrl.trigger_activate()
        h.send_reference(10, 2e-6)
        assert h.wait(lambda: 10 in h.e), 'the waiting sample was forgotten'
        assert h.e[10] == 2e-6
    finally:
        h.close()


# ---------------------------------------------------------------- 5. injected noise
@pytest.mark.parametrize('chunk', [4096, 1000])
def test_noise_by_counter_is_bit_equal_to_measurement_noise(chunk):
    from cglp_core.runtime.sample_loop import MeasurementNoise as _Noise
    from cglp_core.sim.simulate import measurement_noise
    a, seed = 5e-6, 11
    n = 5 * chunk + 7
    full = measurement_noise(n, a, seed)
    noise = _Noise(a, seed, n=chunk)
    ks = [0, 1, chunk - 1, chunk, chunk + 1, 2 * chunk - 1, 2 * chunk, 4 * chunk + 3,
          n - 1, 3, chunk - 1, 3 * chunk, 5 * chunk, 2 * chunk - 1]   # jumps back and forth
    for k in ks:
        assert noise[k] == full[k], k
    assert [noise[k] for k in range(n)] == full.tolist()
    # memory stays at two chunks, whatever was asked
    assert len(noise._v0) == len(noise._v1) == chunk
    # far out (beyond any array measurement_noise could make): constant memory and cost,
    # the same value from a fresh instance, and the draw the advanced generator gives
    far = 123_456_789_012
    value = noise[far]
    assert abs(value) <= a and value == _Noise(a, seed, n=chunk)[far]
    bits = np.random.PCG64(seed)
    bits.advance(far)
    assert value == np.random.Generator(bits).uniform(-a, a, 1)[0]


def test_noise_rejects_implausible_indices():
    from cglp_core.runtime.sample_loop import MeasurementNoise as _Noise
    noise = _Noise(1e-6, 0)
    for k in (-1, 10 ** 13, 17_000_000_000_000):
        with pytest.raises(ValueError, match='outside'):
            noise[k]
    assert _Noise(0.0, 0)[10 ** 13] == 0.0                  # no noise: any index


def test_wall_clock_stamps_with_noise_give_a_diagnostic_not_a_crash(ros_context):
    h = Harness(ros_context, {'element': 'cglp-gfore', 'gamma': 0.5, 'noise_amplitude': 1e-9,
                              'diagnostics_period_s': 3600.0})
    try:
        k = 17_000_000_000_000                             # a driver stamping with now()
        u = h.step(k, 0.0, 1e-6)
        assert u == 0.0
        assert h.wait(lambda: any(d[0] == 2 and 'outside' in d[1] for d in h.diags)), h.diags
        assert h.ctrl.counts['faulted_samples'] == 1 and k not in h.e
        assert h.ctrl.active and lifecycle_state(h.ctrl) == 'active'
        u = h.step(k + 1, 0.0, 1e-6)                        # still alive, still refusing
        assert u == 0.0 and h.ctrl.counts['faulted_samples'] == 2
    finally:
        h.close()


# ---------------------------------------------------------------- 6. executor fallback
def test_make_executor_falls_back_without_the_events_executor(ros_context, monkeypatch):
    from cglp_ros.nodes.common import make_executor
    from rclpy.executors import SingleThreadedExecutor
    monkeypatch.setitem(sys.modules, 'rclpy.experimental', None)   # as in rclpy < 7.1.4
    with pytest.warns(RuntimeWarning, match='EventsExecutor'):
        ex = make_executor(ros_context)
    try:
        assert isinstance(ex, SingleThreadedExecutor)
        assert ex.context is ros_context
    finally:
        ex.shutdown(timeout_sec=1.0)
    with pytest.raises(ValueError, match='executor'):
        make_executor(ros_context, 'fast')


# ---------------------------------------------------------------- 7. bringup and signals
def test_bringup_waiting_for_topics_stops_cleanly_on_sigint(ros_context, tmp_path):
    """
    Check that bringup waiting for topics stops cleanly on SIGINT.

    The recorder leaves /cglp/encoder unrecorded: bringup waits for a match that never
    comes; SIGINT must end it with status 0 and no traceback.
    """
    from cglp_ros.nodes.common import make_executor
    from cglp_ros.wire import topics as T
    from rclpy.node import Node
    probe = Node('probe', context=ros_context)
    ex = make_executor(ros_context)
    ex.add_node(probe)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get(
        'PYTHONPATH', '')]))
    proc = subprocess.Popen(
        [sys.executable, '-m', 'cglp_ros.bringup', '--ros-args', '-p',
         f'bag_path:={tmp_path / "bag"}', '-p', "topics:=['/diagnostics']"],
        cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # the stage exists (its encoder publisher is in the graph): bringup is set up
        assert spin_until(ex, lambda: probe.count_publishers(T.ENCODER) >= 1
                          or proc.poll() is not None), 'bringup did not come up'
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=HANG_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        ex.shutdown(timeout_sec=1.0)
        probe.destroy_node()
    assert proc.returncode == 0, err
    assert 'Traceback' not in err and 'TimeoutError' not in err, err


def test_wait_matched_returns_false_on_stop(ros_context):
    from cglp_ros.bringup import _split_params, Bringup
    bring = Bringup(ros_context, _split_params({}), record=False, monitor_samples=None)
    try:
        extra = bring.controller.create_publisher(
            __import__('sensor_msgs.msg', fromlist=['JointState']).JointState,
            '/cglp/unused', 10)
        real = bring.expected_matches
        bring.expected_matches = lambda: real() + [(extra, 1, '/cglp/unused')]
        assert bring.wait_matched(timeout_s=HANG_S, stop=lambda: True) is False
        with pytest.raises(TimeoutError, match='/cglp/unused'):
            bring.wait_matched(timeout_s=0.0)
        bring.expected_matches = real
        assert bring.wait_matched(timeout_s=HANG_S, stop=lambda: False) is True
    finally:
        bring.destroy()
