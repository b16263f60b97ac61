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
QoS a driver can choose: ``qos_overrides`` on every endpoint, over real DDS.

A hardware driver that publishes the encoder with ``qos_profile_sensor_data``
(best effort) matches none of the reliable subscriptions by default; with
``qos_overrides./cglp/encoder.subscription.reliability: best_effort`` the
controller (realtime mode) closes its samples on it and counts every sample
that did not arrive, and the recorder records it.  Lockstep refuses it.
"""
from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys
import time

import pytest

pytest.importorskip('rclpy')

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]

ROOT = Path(__file__).resolve().parents[2]
BEST_EFFORT = {'qos_overrides./cglp/encoder.subscription.reliability': 'best_effort'}
N = 400


def _spin_until(executor, cond, timeout_s):
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, 'condition not met in time'
        executor.spin_once(timeout_sec=0.01)


class Driver:
    """A stand-in hardware driver: the encoder best effort, as sensor drivers publish it."""

    def __init__(self, context):
        from cglp_ros.wire import topics as T
        from cglp_ros.wire.codec import joint_decoder, joint_encoder
        from cglp_ros.wire.stamps import sample_of, split_stamp, stamp_ns
        from rclpy.node import Node
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import JointState
        self.node = Node('driver', context=context)
        self.enc_pub = self.node.create_publisher(JointState, T.ENCODER, qos_profile_sensor_data)
        self.ref_pub = self.node.create_publisher(JointState, T.REFERENCE, T.data_qos())
        self.u = {}
        dec = joint_decoder((0, 0, 1))

        def on_u(raw):
            sec, nsec, _, _, eff = dec(raw)
            self.u[sample_of(sec, nsec, 10e3)] = eff[0]
        self.node.create_subscription(JointState, T.COMMAND, on_u, T.data_qos(), raw=True)
        self._stamp = lambda k: split_stamp(stamp_ns(k, 10e3))
        self._y, self._r = joint_encoder((1, 0, 0)), joint_encoder((1, 1, 1))

    def send(self, k, y=0.0, r=1e-6):
        sec, nsec = self._stamp(k)
        self.ref_pub.publish(self._r(sec, nsec, r, 0.0, 0.0))
        self.enc_pub.publish(self._y(sec, nsec, y))


def _send_all(executor, driver, idle_s=0.5):
    """Send y_0 .. y_N-1 paced by the spinning, then spin until nothing moves for idle_s."""
    for k in range(N):
        driver.send(k)
        executor.spin_once(timeout_sec=0.001)
    last, moved = None, time.monotonic()
    deadline = moved + 30.0
    while time.monotonic() - moved < idle_s:
        assert time.monotonic() < deadline, 'the nodes never went quiet'
        executor.spin_once(timeout_sec=0.01)
        now = len(driver.u)
        if now != last:
            last, moved = now, time.monotonic()


def _controller(context, overrides, name='controller', cli_args=None):
    from cglp_ros.nodes.controller import ControllerNode
    from rclpy.parameter import Parameter
    values = {'mode': 'realtime', 'element': 'cglp-gfore', 'gamma': 0.5,
              'diagnostics_period_s': 3600.0, **overrides}
    return ControllerNode(name, context=context, cli_args=cli_args, parameter_overrides=[
        Parameter(k, value=v) for k, v in values.items()])


def test_a_best_effort_encoder_matches_only_with_the_override(ros_context):
    from cglp_ros.nodes.common import make_executor
    driver = Driver(ros_context)
    # side by side: one controller as it comes, one with the override
    # (its commands on a topic of their own: two controllers never command one stage)
    plain = _controller(ros_context, {}, 'plain',
                        cli_args=['--ros-args', '-r', 'cglp/command:=cglp/plain_command'])
    lossy = _controller(ros_context, BEST_EFFORT)
    executor = make_executor(ros_context)
    for node in (driver.node, plain, lossy):
        executor.add_node(node)
    try:
        assert lossy.get_parameter(next(iter(BEST_EFFORT))).value == 'best_effort'
        _spin_until(executor, lambda: lossy.encoder_sub.get_publisher_count() >= 1
                    and lossy.command_pub.get_subscription_count() >= 1
                    and plain.reference_sub.get_publisher_count() >= 1, 10.0)
        # the same discovery, the reliable reference matched: the best-effort encoder
        # matches only the subscription that was told to take best effort
        assert plain.count_publishers('/cglp/encoder') >= 1
        assert plain.encoder_sub.get_publisher_count() == 0
        _send_all(executor, driver)
        status = lossy.loop.status()
        # samples closed, and every k from the first to the newest accounted for: its
        # command reached the driver, or the loop counted it missed (a best-effort
        # sample that never arrived)
        assert status['samples'] > N // 2, status
        span = status['sample'] - status['first_sample'] + 1
        _spin_until(executor, lambda: len(driver.u) >= span - status['missed_samples'], 10.0)
        assert sorted(driver.u) == [k for k in range(status['first_sample'],
                                                     status['sample'] + 1)
                                    if k in driver.u]
        assert len(driver.u) + status['missed_samples'] == span, status
        assert plain.loop.samples == 0
        # the reliable topics kept their QoS: the override is the encoder's alone
        assert lossy.reference_sub.qos_profile.reliability.name == 'RELIABLE'
        assert lossy.encoder_sub.qos_profile.reliability.name == 'BEST_EFFORT'
    finally:
        for node in (plain, lossy, driver.node):
            executor.remove_node(node)
        executor.shutdown(timeout_sec=1.0)
        for node in (plain, lossy, driver.node):
            node.destroy_node()


def test_the_recorder_records_a_best_effort_encoder_with_the_override(ros_context, tmp_path):
    from cglp_ros.bag import open_bag
    from cglp_ros.nodes.common import make_executor
    from cglp_ros.nodes.recorder import RecorderNode
    from rclpy.parameter import Parameter
    driver = Driver(ros_context)
    rec = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter('bag_path', value=str(tmp_path / 'bag')),
        *(Parameter(k, value=v) for k, v in BEST_EFFORT.items())])
    executor = make_executor(ros_context)
    for node in (driver.node, rec):
        executor.add_node(node)
    try:
        _spin_until(executor, lambda: driver.enc_pub.get_subscription_count() >= 1, 10.0)
        _send_all(executor, driver)
        _spin_until(executor, lambda: rec.recorder.counts['/cglp/encoder'] >= N // 2, 10.0)
        rec.recorder.close()
        encoder = open_bag(tmp_path / 'bag').signal('/cglp/encoder', 'position[0]')
        assert len(encoder.samples(10e3)) == rec.recorder.counts['/cglp/encoder'] > N // 2
    finally:
        for node in (rec, driver.node):
            executor.remove_node(node)
        executor.shutdown(timeout_sec=1.0)
        for node in (rec, driver.node):
            node.destroy_node()


def test_lockstep_refuses_a_best_effort_loop_topic(ros_context):
    from cglp_core.errors import ParameterError
    from cglp_ros.nodes.stage import StageNode
    from rclpy.parameter import Parameter
    ctrl = _controller(ros_context, {'mode': 'lockstep', **BEST_EFFORT})
    try:
        assert ctrl.state_label == 'unconfigured'
        name = 'qos_overrides./cglp/encoder.subscription.reliability'
        assert name in ctrl.fault and 'lockstep' in ctrl.fault and '\n' not in ctrl.fault
    finally:
        ctrl.destroy_node()
    with pytest.raises(ParameterError, match=r'qos_overrides\./cglp/encoder\.publisher\.'
                                             r'reliability: best_effort is refused in lockstep'):
        StageNode(context=ros_context, parameter_overrides=[Parameter(
            'qos_overrides./cglp/encoder.publisher.reliability', value='best_effort')])


@pytest.mark.parametrize('name, value, says', [
    ('qos_overrides./cglp/encoder.publisher.reliability', 'sometimes',
     "'sometimes' is not a reliability rclpy knows (system_default, reliable, best_effort"),
    ('qos_overrides./cglp/encoder.publisher.depth', 'ten', 'depth'),
])
def test_a_qos_value_rclpy_does_not_know_is_one_line_at_start_up(ros_domain_id, name,
                                                                 value, says):
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.run(
        [sys.executable, '-m', 'cglp_ros.nodes.stage', '--ros-args', '-p', f'{name}:={value}'],
        capture_output=True, text=True, env=env, cwd=ROOT, timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    errors = [line for line in lines if name in line]
    assert len(errors) == 1 and says in errors[0], proc.stderr
    assert not any('Traceback' in line for line in lines), proc.stderr
