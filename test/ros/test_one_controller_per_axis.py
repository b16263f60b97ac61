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
A second controller on an axis is seen in the ROS graph and refused; diagnostics name nodes.

Each controller lives in its own rclpy context (its own DDS participant), so
what one learns of the other comes over DDS discovery, as between two
processes.
"""
from __future__ import annotations

import time

import pytest

pytest.importorskip('rclpy')

pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def two_contexts(ros_domain_id):
    import rclpy
    contexts = []
    for _ in range(2):
        context = rclpy.context.Context()
        rclpy.init(context=context, domain_id=ros_domain_id)
        contexts.append(context)
    yield contexts
    for context in contexts:
        if context.ok():
            rclpy.shutdown(context=context)


def _spin(executors, until, timeout_s=20.0):
    deadline = time.monotonic() + timeout_s
    while not until():
        assert time.monotonic() < deadline, 'condition not reached in time'
        for ex in executors:
            ex.spin_once(timeout_sec=0.01)


def _controller(context, namespace, name='controller', **params):
    from cglp_ros.nodes.controller import ControllerNode
    from rclpy.parameter import Parameter
    values = {'autostart': False, 'diagnostics_period_s': 0.1, **params}
    return ControllerNode(name, context=context, namespace=namespace,
                          parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])


def _collect(node, statuses):
    from cglp_ros.wire import topics as T
    from diagnostic_msgs.msg import DiagnosticArray

    def on_diag(msg):
        for st in msg.status:
            level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
            statuses.append((st.name, level, st.message, st.hardware_id))
    node.create_subscription(DiagnosticArray, T.DIAGNOSTICS, on_diag, 100)


@pytest.mark.parametrize('second_name', ['controller_b', 'controller'])
def test_a_second_controller_on_an_axis_is_refused_and_reported(two_contexts, second_name):
    """Same axis, another participant: refused at activate; the running one reports it."""
    from cglp_ros.nodes.common import make_executor
    from rclpy.lifecycle import TransitionCallbackReturn
    from rclpy.node import Node
    ctx_a, ctx_b = two_contexts
    first = _controller(ctx_a, '/axis1')
    other_axis = _controller(ctx_a, '/axis2')
    second = _controller(ctx_b, '/axis1', second_name)
    probe = Node('probe', context=ctx_b)
    statuses = []
    _collect(probe, statuses)
    ex_a, ex_b = make_executor(ctx_a), make_executor(ctx_b)
    for node in (first, other_axis):
        ex_a.add_node(node)
    for node in (second, probe):
        ex_b.add_node(node)
    try:
        for node in (first, other_axis):
            assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
            assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        assert first.command_collision == '' and other_axis.command_collision == ''
        # the second participant has discovered the first controller's publisher and node
        _spin([ex_a, ex_b], lambda: [
            i.node_name for i in second.get_publishers_info_by_topic('/axis1/cglp/command')]
            == ['controller'])
        # and the probe hears every controller's /diagnostics (the refusal is sent once)
        _spin([ex_a, ex_b], lambda: probe.count_publishers('/diagnostics') >= 3
              and second.diag_pub.get_subscription_count() >= 1)
        assert second.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert second.trigger_activate() == TransitionCallbackReturn.FAILURE
        assert second.state_label == 'inactive' and not second.active
        assert 'refused to activate' in second.fault and '/axis1/controller' in second.fault
        assert '/axis1/controller' in second.command_collision, second.command_collision
        # the running controller notices the newcomer on its next periodic check
        second_fqn = f'/axis1/{second_name}'
        _spin([ex_a, ex_b], lambda: second_fqn in first.command_collision, 30.0)
        assert first.active                                   # it keeps the axis
        assert other_axis.command_collision == ''             # /axis2 is another topic
        _spin([ex_a, ex_b], lambda: any(
            name == '/axis1/controller: command topic' and level == 2 and second_fqn in message
            for name, level, message, _ in statuses))
        if second_name != 'controller':
            # (two nodes of one name: the probe did not always receive the newcomer's status)
            refusals = [s for s in statuses
                        if s[0] == f'{second_fqn}: control loop' and s[1] == 2]
            assert refusals and 'refused to activate' in refusals[0][2], statuses
        assert all(hw == 'axis1' for name, *_, hw in statuses if name.startswith('/axis1/'))
        # the newcomer cleans up (its publisher goes): the first reports the collision gone
        assert second.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
        _spin([ex_a, ex_b], lambda: first.command_collision == '')
    finally:
        for ex in (ex_a, ex_b):
            ex.shutdown(timeout_sec=1.0)
        for node in (first, other_axis, second, probe):
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001 - already destroyed above
                pass


def test_status_names_hardware_id_and_realtime_stamps(ros_context):
    """Statuses are '<fqn>: <task>'; hardware_id: the parameter, else namespace or node name."""
    from cglp_ros.nodes.common import diagnostic_array, OK
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    axis = Node('stage_sim', namespace='/lab/axis1', context=ros_context)
    root = Node('controller', context=ros_context)
    named = Node('controller', namespace='/axis2', context=ros_context,
                 parameter_overrides=[Parameter('hardware_id', value='spyder-07')],
                 automatically_declare_parameters_from_overrides=True)
    try:
        before = time.time_ns()
        arr = diagnostic_array(axis, 'stage', OK, 'running', {'x': 1.5})
        after = time.time_ns()
        st = arr.status[0]
        assert (st.name, st.hardware_id) == ('/lab/axis1/stage_sim: stage', 'lab/axis1')
        stamp = arr.header.stamp.sec * 10**9 + arr.header.stamp.nanosec
        assert before <= stamp <= after                     # realtime: the node clock
        assert diagnostic_array(axis, 'stage', OK, '', {}, (3, 5)).header.stamp.nanosec == 5
        assert diagnostic_array(root, 'control loop', OK, '', {}).status[0].hardware_id == \
            'controller'
        st = diagnostic_array(named, 'control loop', OK, '', {}).status[0]
        assert (st.name, st.hardware_id) == ('/axis2/controller: control loop', 'spyder-07')
    finally:
        for node in (axis, root, named):
            node.destroy_node()


def test_the_stage_publishes_sim_clock_only_when_asked_and_only_in_lockstep(ros_context):
    from cglp_ros import params as P
    from cglp_ros.nodes.stage import StageNode
    from rclpy.parameter import Parameter

    def stage(**values):
        return StageNode(context=ros_context, namespace='/axis1', parameter_overrides=[
            Parameter(k, value=v) for k, v in {'autostart': False, **values}.items()])
    plain = stage()
    asked = stage(publish_sim_clock=True)
    try:
        assert plain.clock_pub.topic_name == '/axis1/cglp/clock'
        assert plain.sim_clock_pub is None
        assert asked.sim_clock_pub.topic_name == '/clock'       # absolute: rclpy's TimeSource
    finally:
        plain.destroy_node()
        asked.destroy_node()
    with pytest.raises(P.ParamError, match='publish_sim_clock: true needs mode lockstep'):
        stage(publish_sim_clock=True, mode='realtime')
