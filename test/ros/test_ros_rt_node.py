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
The rt_controller node over real DDS (localhost): every sample published once, gamma, 0 V.

The node runs its real-time loop against the stage emulator for a few seconds
of wall time; the assertions are on accounting (what the loop ran equals what
arrived), never on timing.
"""
from __future__ import annotations

import time

from cglp_core.runtime.rt_runner import FLAG_SWITCH
import numpy as np
import pytest

pytest.importorskip('rclpy')   # the import above does not need it; the tests do

BATCH = 500


def _spin_until(executor, cond, timeout):
    deadline = time.monotonic() + timeout
    while not cond() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
    return cond()


def _spin_for(executor, seconds):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)


def test_rt_node_publishes_every_sample_once_switches_gamma_and_stops_at_zero(ros_context):
    from cglp_ros.nodes.common import make_executor
    from cglp_ros.nodes.rt_controller import (
        DIAG_TASK,
        LIVE_TOPIC,
        RtControllerNode,
        TELEMETRY_LAYOUT,
        TELEMETRY_TOPIC,
    )
    from cglp_ros.wire import topics as T
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.lifecycle import TransitionCallbackReturn
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    node = RtControllerNode(context=ros_context, parameter_overrides=[
        Parameter('autostart', value=False), Parameter('duration', value=5.0),
        Parameter('batch_samples', value=BATCH), Parameter('preset', value='spyder')])
    probe = Node('rt_probe', context=ros_context)
    batches, diags = [], []
    probe.create_subscription(Float64MultiArray, TELEMETRY_TOPIC, batches.append, T.data_qos())
    live = []
    probe.create_subscription(JointState, LIVE_TOPIC, live.append, 100)

    def on_diag(msg):
        for st in msg.status:
            if st.name == f'/rt_controller: {DIAG_TASK}':
                diags.append({kv.key: kv.value for kv in st.values})

    probe.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 100)
    client = AsyncParameterClient(probe, 'rt_controller')
    executor = make_executor(ros_context)
    executor.add_node(node)
    executor.add_node(probe)
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert node.hardware.output_v == 0.0
        assert _spin_until(executor, lambda: node.telemetry_pub.get_subscription_count() >= 1
                           and node.live_pub.get_subscription_count() >= 1, 10.0)
        assert client.wait_for_services(10.0)
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        _spin_for(executor, 1.5)
        # a value outside the design range is rejected with a reason and changes nothing
        future = client.set_parameters([Parameter('gamma', value=-1.0)])
        assert _spin_until(executor, future.done, 10.0)
        result = future.result().results[0]
        assert not result.successful and 'gamma' in result.reason
        assert node.params['gamma'] == 0.5
        future = client.set_parameters([Parameter('gamma', value=0.3)])
        assert _spin_until(executor, future.done, 10.0)
        assert future.result().results[0].successful
        _spin_for(executor, 1.0)
        assert node.runner.running
        outputs = []
        for _ in range(20):                                  # (the watchdog may just have
            outputs.append(node.hardware.output_v)           # zeroed it in a long preemption)
            time.sleep(0.002)
        assert any(u != 0.0 for u in outputs)                # holding the stage off centre
        assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
        assert node.hardware.output_v == 0.0
        assert not node.runner.running
        st = node.runner.status()
        assert _spin_until(executor, lambda: sum(len(b.data) for b in batches) // 7
                           >= st['ticks'], 20.0)
        _spin_for(executor, 0.2)
    finally:
        executor.remove_node(node)
        executor.remove_node(probe)
        executor.shutdown(timeout_sec=1.0)

    # every sample the loop ran arrived exactly once, in order
    assert st['ticks'] > 1000 and node.published_samples == st['ticks']
    assert st['telemetry_dropped'] == 0
    assert st['scheduled'] == st['ticks'] + st['skipped']
    rows = []
    for i, b in enumerate(batches):
        dims = b.layout.dim
        assert dims[0].label == TELEMETRY_LAYOUT and dims[0].size == 7
        n = dims[1].size
        assert dims[1].label == 'sample' and len(b.data) == 7 * n
        assert n == BATCH or i == len(batches) - 1           # only the last batch is short
        rows.append(np.asarray(b.data).reshape(7, n).T)
    rows = np.concatenate(rows)
    k = rows[:, 0].astype(int)
    assert rows.shape[0] == st['ticks']
    assert np.all(np.diff(k) >= 1)                           # no duplicate, no reordering
    assert int(np.sum(np.diff(k) - 1)) + k[0] == st['skipped']   # gaps are the skipped ticks
    assert np.all(np.diff(rows[:, 1]) > 0)                   # node-clock stamps increase
    assert abs(rows[-1, 1] - time.time()) < 3600.0           # node clock, s since the epoch
    # gamma switched once, inside the loop, at a sample boundary
    assert len(node.switches) == 1 and node.switches[0][1] == 0.3
    at = node.switches[0][0]
    assert int(rows[k == at][0, 6]) & FLAG_SWITCH
    assert st['switches'] == 1 and node.runner.gamma == 0.3
    # the loop stayed closed on the 1 mm tracking trajectory: open loop would be off by
    # ~0.5 mm; the offline run's max |e| is 0.8 um.  Preemptions of the loop thread on a
    # shared machine (counted as skipped) open it for ms at a time, so the median.
    assert np.median(np.abs(rows[k > 2000, 4])) < 5e-6
    assert diags and 'missed' in diags[-1] and 'jitter_p99_us' in diags[-1]
    # the decimated live view: every 100th sample, its y and u, stamped with its t
    every = rows[k % 100 == 0]
    assert len(live) == every.shape[0]
    got = np.array([[m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, m.position[0],
                     m.effort[0]] for m in live])
    np.testing.assert_allclose(got[:, 1:], every[:, [3, 5]], rtol=0, atol=0)
    np.testing.assert_allclose(got[:, 0], every[:, 1], rtol=0, atol=1e-6)
    node.destroy_node()
    probe.destroy_node()


def test_rt_node_reports_a_failing_read_as_error_and_recovers(ros_context):
    """A driver whose read() raises for 1000 calls: ERROR diagnostics, 0 V, then recovery."""
    from cglp_ros.nodes.common import make_executor
    from cglp_ros.nodes.rt_controller import DIAG_TASK, RtControllerNode
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.lifecycle import TransitionCallbackReturn
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    node = RtControllerNode(context=ros_context, parameter_overrides=[
        Parameter('autostart', value=False), Parameter('diagnostics_period_s', value=0.1),
        Parameter('live_decimation', value=0)])
    probe = Node('rt_probe', context=ros_context)
    diags = []

    def on_diag(msg):
        for st in msg.status:
            if st.name == f'/rt_controller: {DIAG_TASK}':
                level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
                diags.append((level, st.message, {kv.key: kv.value for kv in st.values}))

    probe.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 100)
    executor = make_executor(ros_context)
    executor.add_node(node)
    executor.add_node(probe)
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        inner = node.hardware
        calls = {'n': 0}

        class FailingRead:
            limits, fs = inner.limits, inner.fs
            open, write, close = inner.open, inner.write, inner.close  # noqa: A003 (Hardware)
            safe_output, sync_clock = inner.safe_output, inner.sync_clock

            @property
            def output_v(self):
                return inner.output_v

            def read(self):
                calls['n'] += 1
                if 2000 < calls['n'] <= 3000:
                    raise OSError('DAQ timeout')
                return inner.read()

        node.hardware = FailingRead()
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        assert node.runner.engine == 'python'            # a Python driver: the Python engine
        assert _spin_until(executor, lambda: node.runner.status()['recoveries'] >= 1
                           and calls['n'] > 6000, 30.0)
        _spin_for(executor, 0.5)
        assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
        _spin_for(executor, 0.3)
    finally:
        executor.remove_node(node)
        executor.remove_node(probe)
        executor.shutdown(timeout_sec=1.0)
    st = node.runner.status()
    assert st['read_errors'] == 1000 and st['faulted'] == 1000 and st['recoveries'] == 1
    assert st['fault_active'] == 0 and inner.output_v == 0.0
    errors = [i for i, d in enumerate(diags) if d[0] == 2]
    assert errors and any('DAQ timeout' in diags[i][1] for i in errors)
    assert diags[-1][0] != 2                             # recovered: no longer an error
    node.destroy_node()
    probe.destroy_node()


def test_a_driver_class_plugs_in_by_name_and_the_template_says_what_is_missing(ros_context):
    from cglp_ros.nodes.rt_controller import RtControllerNode
    from rclpy.lifecycle import TransitionCallbackReturn
    from rclpy.parameter import Parameter

    # 'template' is registered under the entry-point group cglp_ros.hardware (setup.py)
    node = RtControllerNode(context=ros_context, parameter_overrides=[
        Parameter('autostart', value=False), Parameter('hardware', value='template')])
    assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
    assert 'NotImplementedError' in node.fault and 'DriverTemplate.open' in node.fault
    assert node.hardware is None and node.state_label == 'unconfigured'
    # a module path is never loaded: not at start-up, not by a later set (a peer's os:abort)
    for spec in ('os:abort', 'cglp_core.runtime.hardware:DriverTemplate'):
        result = node.set_parameters([Parameter('hardware', value=spec)])[0]
        assert not result.successful and 'registered drivers (emulator, template' in \
            result.reason
    assert node.get_parameter('hardware').value == 'template'
    node.destroy_node()
    with pytest.raises(Exception, match='hardware'):
        RtControllerNode(context=ros_context, parameter_overrides=[
            Parameter('hardware', value='os:abort')])


def test_rt_node_goes_inactive_with_an_error_when_the_loop_diverges(ros_context):
    from cglp_ros.nodes.common import make_executor
    from cglp_ros.nodes.rt_controller import RtControllerNode
    from rclpy.lifecycle import TransitionCallbackReturn
    from rclpy.parameter import Parameter

    # a 0.2 um error limit: the tracking run "diverges" within the first samples
    node = RtControllerNode(context=ros_context, parameter_overrides=[
        Parameter('autostart', value=False), Parameter('e_limit', value=2e-7),
        Parameter('divergence_hold_samples', value=20), Parameter('live_decimation', value=0)])
    executor = make_executor(ros_context)
    executor.add_node(node)
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        assert _spin_until(executor, lambda: node.state_label == 'inactive', 30.0)
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=1.0)
    st = node.runner.status()
    assert st['diverged'] == 1 and not node.runner.running
    assert 'diverged at' in node.fault and node.hardware.output_v == 0.0
    assert node.published_samples == st['ticks']           # flushed on the way out
    assert st['scheduled'] == st['diverged_tick'] + 1      # stopped at the detection tick
    node.destroy_node()


def test_a_recorded_rt_run_analyses_to_the_runners_counts(ros_context, tmp_path):
    """Record the telemetry of an rt_controller run; ``cglp analyze`` matches the runner."""
    from cglp_ros.bag import analyze_bag
    from cglp_ros.nodes.common import make_executor
    from cglp_ros.nodes.recorder import BagRecorder
    from cglp_ros.nodes.rt_controller import RtControllerNode, TELEMETRY_TOPIC
    from rclpy.lifecycle import TransitionCallbackReturn
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosbags.highlevel import AnyReader

    node = RtControllerNode(context=ros_context, parameter_overrides=[
        Parameter('autostart', value=False), Parameter('duration', value=1.5),
        Parameter('batch_samples', value=BATCH), Parameter('live_decimation', value=0)])
    host = Node('rt_recorder', context=ros_context)
    bag = tmp_path / 'bag'
    recorder = BagRecorder(host, bag, [TELEMETRY_TOPIC], max_bag_duration=0.0)
    executor = make_executor(ros_context)
    executor.add_node(node)
    executor.add_node(host)
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert _spin_until(executor, lambda: node.telemetry_pub.get_subscription_count() >= 1,
                           10.0)
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        _spin_until(executor, lambda: not node.runner.running, 30.0)
        if node.state_label == 'active':
            assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
        st = node.runner.status()
        assert _spin_until(executor, lambda: recorder.message_count >= node.published_batches,
                           20.0)
        _spin_for(executor, 0.2)
    finally:
        recorder.close()
        executor.remove_node(node)
        executor.remove_node(host)
        executor.shutdown(timeout_sec=1.0)
    assert st['ticks'] > 1000 and node.published_samples == st['ticks']

    a = analyze_bag(bag)
    assert a.source == 'telemetry' and a.complete
    assert a.samples == st['ticks']                         # every sample the loop ran
    assert a.telemetry['skipped_deadlines'] == st['skipped']
    assert a.telemetry['batches'] == node.published_batches
    assert a.missing_samples + a.telemetry['first_k'] == st['skipped']
    # an independent e_RMS: the raw messages through rosbags, e = r - y from the rows
    with AnyReader([bag]) as reader:
        rows = np.concatenate([
            np.asarray(reader.deserialize(raw, conn.msgtype).data).reshape(7, -1)
            for conn, _, raw in reader.messages()], axis=1)
    order = np.argsort(rows[1], kind='stable')
    r, y = rows[2, order], rows[3, order]
    assert rows.shape[1] == st['ticks']
    assert a.e_rms_nm == pytest.approx(np.sqrt(np.mean((r - y) ** 2)) * 1e9, rel=1e-9)
    node.destroy_node()
    host.destroy_node()
