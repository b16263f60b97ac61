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
Invalid lifecycle transitions are refused, over the real ``~/change_state`` service.

rclpy 7.1.x raises ``RCLError: Transition is not registered`` out of the
executor for a transition the current state does not offer (ros2/rclpy#1209),
which kills the node's process.  Both lifecycle nodes must answer
``success=False``, log why, and stay where they were.
"""
from __future__ import annotations

import time

import pytest

pytest.importorskip('rclpy')

pytestmark = pytest.mark.timeout(120)
HANG_S = 10.0


class _Lifecycle:
    """A lifecycle node, spun with a probe node that calls its lifecycle services."""

    def __init__(self, context, node, name: str):
        from cglp_ros.nodes.common import make_executor
        from lifecycle_msgs.srv import ChangeState, GetState
        from rclpy.node import Node
        self.node = node
        self.probe = Node(f'{name}_lifecycle_probe', context=context)
        self.change = self.probe.create_client(ChangeState, f'/{name}/change_state')
        self.get = self.probe.create_client(GetState, f'/{name}/get_state')
        self.executor = make_executor(context)
        self.executor.add_node(node)
        self.executor.add_node(self.probe)
        assert self.change.wait_for_service(HANG_S) and self.get.wait_for_service(HANG_S)

    def _call(self, client, request):
        future = client.call_async(request)
        deadline = time.monotonic() + HANG_S
        while not future.done():
            assert time.monotonic() < deadline, 'lifecycle service call timed out'
            self.executor.spin_once(timeout_sec=0.01)
        return future.result()

    def request(self, transition_id: int = 0, label: str = '') -> bool:
        """Ask for a transition through ``~/change_state``; return ``success``."""
        from lifecycle_msgs.srv import ChangeState
        request = ChangeState.Request()
        request.transition.id, request.transition.label = transition_id, label
        return self._call(self.change, request).success

    def state(self) -> str:
        """Return the node's state label, read through ``~/get_state``."""
        from lifecycle_msgs.srv import GetState
        return self._call(self.get, GetState.Request()).current_state.label

    def close(self) -> None:
        self.executor.remove_node(self.node)
        self.executor.remove_node(self.probe)
        self.node.destroy_node()
        self.probe.destroy_node()
        self.executor.shutdown(timeout_sec=1.0)


@pytest.fixture
def controller(ros_context):
    from cglp_ros.nodes.controller import ControllerNode
    from rclpy.parameter import Parameter
    node = ControllerNode(context=ros_context, parameter_overrides=[
        Parameter('autostart', value=False), Parameter('element', value='cglp-gfore'),
        Parameter('diagnostics_period_s', value=3600.0)])
    lifecycle = _Lifecycle(ros_context, node, 'controller')
    yield lifecycle
    lifecycle.close()


@pytest.fixture
def rt_controller(ros_context):
    from cglp_ros.nodes.rt_controller import RtControllerNode
    from rclpy.parameter import Parameter
    node = RtControllerNode(context=ros_context, parameter_overrides=[
        Parameter('autostart', value=False), Parameter('duration', value=5.0),
        Parameter('preset', value='spyder')])
    lifecycle = _Lifecycle(ros_context, node, 'rt_controller')
    yield lifecycle
    lifecycle.close()


def _refusal_logged(capfd, transition: str, state: str) -> bool:
    """Whether rcl's log (on the stderr file descriptor) names the refused transition."""
    time.sleep(0.05)                   # rcutils writes the line from C; let it land
    err = capfd.readouterr().err
    return f"refused lifecycle transition '{transition}'" in err and f"'{state}'" in err


def test_controller_refuses_invalid_transitions_and_stays_in_its_state(controller, capfd):
    from lifecycle_msgs.msg import Transition
    assert controller.state() == 'unconfigured'

    assert controller.request(Transition.TRANSITION_DEACTIVATE) is False
    assert _refusal_logged(capfd, 'deactivate', 'unconfigured')
    assert controller.state() == 'unconfigured'
    assert controller.request(label='activate') is False        # by label, as ros2 lifecycle
    assert _refusal_logged(capfd, 'activate', 'unconfigured')
    assert controller.state() == 'unconfigured'

    assert controller.request(Transition.TRANSITION_CONFIGURE) is True
    assert controller.request(Transition.TRANSITION_ACTIVATE) is True
    assert controller.state() == 'active' and controller.node.active

    assert controller.request(Transition.TRANSITION_ACTIVATE) is False     # activate twice
    assert _refusal_logged(capfd, 'activate', 'active')
    assert controller.request(Transition.TRANSITION_CLEANUP) is False      # cleanup while active
    assert _refusal_logged(capfd, 'cleanup', 'active')
    assert controller.request(99) is False                                # no such transition
    assert _refusal_logged(capfd, 'id 99', 'active')
    assert controller.state() == 'active' and controller.node.active

    # the refusals left rclpy's state machine intact: the valid path still works
    assert controller.request(Transition.TRANSITION_DEACTIVATE) is True
    assert controller.request(Transition.TRANSITION_CLEANUP) is True
    assert controller.state() == 'unconfigured'


def test_controller_refuses_an_invalid_internal_trigger(controller, capfd):
    from rclpy.lifecycle import TransitionCallbackReturn
    # the controller deactivates itself on a divergence; a trigger that does
    # not apply must be refused, not raise out of the sample callback
    assert controller.node.trigger_deactivate() == TransitionCallbackReturn.FAILURE
    assert _refusal_logged(capfd, 'deactivate', 'unconfigured')
    assert controller.state() == 'unconfigured'
    assert controller.node.trigger_configure() == TransitionCallbackReturn.SUCCESS
    assert controller.state() == 'inactive'
    assert controller.node.trigger_shutdown() == TransitionCallbackReturn.SUCCESS
    assert controller.state() == 'finalized'
    assert controller.node.trigger_shutdown() == TransitionCallbackReturn.FAILURE
    assert _refusal_logged(capfd, 'shutdown', 'finalized')
    assert controller.request(label='configure') is False
    assert _refusal_logged(capfd, 'configure', 'finalized')
    assert controller.state() == 'finalized'


def test_rt_controller_refuses_invalid_transitions_and_stays_in_its_state(rt_controller, capfd):
    from lifecycle_msgs.msg import Transition
    assert rt_controller.request(Transition.TRANSITION_DEACTIVATE) is False
    assert _refusal_logged(capfd, 'deactivate', 'unconfigured')
    assert rt_controller.request(Transition.TRANSITION_CLEANUP) is False
    assert _refusal_logged(capfd, 'cleanup', 'unconfigured')
    assert rt_controller.state() == 'unconfigured'

    assert rt_controller.request(Transition.TRANSITION_CONFIGURE) is True
    assert rt_controller.request(Transition.TRANSITION_CONFIGURE) is False   # configure twice
    assert _refusal_logged(capfd, 'configure', 'inactive')
    assert rt_controller.state() == 'inactive'
    assert rt_controller.request(Transition.TRANSITION_CLEANUP) is True
    assert rt_controller.state() == 'unconfigured'
