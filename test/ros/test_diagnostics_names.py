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

"""Diagnostics that aggregate: both status name forms, and the recorder's namespace filter."""
from __future__ import annotations

import pytest

pytest.importorskip('rclpy')

pytestmark = pytest.mark.ros


def _array(*statuses):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.serialization import serialize_message
    return serialize_message(DiagnosticArray(status=[
        DiagnosticStatus(name=name, hardware_id=hwid) for name, hwid in statuses]))


def test_a_namespaced_recorder_keeps_its_own_namespaces_statuses(ros_context):
    from cglp_ros.nodes.recorder import namespace_diagnostics
    from rclpy.node import Node
    node = Node('recorder', namespace='/axis1', context=ros_context)
    root = Node('recorder', context=ros_context)
    try:
        keep = namespace_diagnostics(node)
        assert keep(_array(('/axis1/controller: control loop', 'axis1')))
        assert keep(_array(('/axis1/sub/driver: encoder', 'x')))       # below the namespace
        assert keep(_array(('controller: control loop', 'axis1')))     # plain name, our hwid
        assert not keep(_array(('/axis2/controller: control loop', 'axis2')))
        assert not keep(_array(('controller: control loop', 'axis2')))
        assert not keep(_array(('/axis10/controller: control loop', 'axis10')))
        # an array with one status of ours is kept whole
        assert keep(_array(('/axis2/stage_sim: stage', 'axis2'),
                           ('/axis1/stage_sim: stage', 'axis1')))
        assert keep(b'\x00\x01not a message')          # unreadable: kept, not judged
        assert namespace_diagnostics(root) is None     # the root: every status is its own
    finally:
        node.destroy_node()
        root.destroy_node()


@pytest.mark.parametrize('use_fqn, name', [(True, '/axis1/stage_sim: stage'),
                                           (False, 'stage_sim: stage')])
def test_status_names_in_both_forms(ros_context, use_fqn, name):
    from cglp_ros.nodes.common import diagnostic_array, OK
    from cglp_ros.nodes.stage import StageNode
    from rclpy.parameter import Parameter
    node = StageNode(namespace='/axis1', context=ros_context, parameter_overrides=[
        Parameter('diagnostic_use_fqn', value=use_fqn)])
    try:
        (status,) = diagnostic_array(node, 'stage', OK, 'fine', {}).status
        assert status.name == name and status.hardware_id == 'axis1'
    finally:
        node.destroy_node()
