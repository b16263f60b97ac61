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
Reconfiguring the controller node over real DDS: cleanup, set, configure.

The lifecycle transitions go through ``/controller/change_state`` and the
parameters through ``/controller/set_parameters``, from another node.  The
harness (test/ros_harness.py) plays a lockstep stage, so the commands of the
run can be replayed offline: the old design until the cleanup, then the
design of the new parameters (``RuntimeController.from_params``) on the same
plant.
"""
from __future__ import annotations

from pathlib import Path
import sys
import time

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[1]))   # test/: the shared helpers
pytest.importorskip('rclpy')

from ros_harness import Harness, make_plant, offline_controller, tracking_signals  # noqa: E402

pytestmark = pytest.mark.timeout(180)

N1, N = 300, 700
#: The new design: another element, gamma and design targets.
NEW = {'element': 'cglp-gsore', 'gamma': 0.2, 'wc_hz': 150.0, 'pm_deg': 45.0}


class _Lifecycle:
    """Lifecycle service clients on the harness's own node (a separate DDS participant)."""

    def __init__(self, h: Harness):
        from lifecycle_msgs.srv import ChangeState, GetState
        self.h = h
        self.change = h.node.create_client(ChangeState, '/controller/change_state')
        self.get = h.node.create_client(GetState, '/controller/get_state')
        assert self.change.wait_for_service(10.0) and self.get.wait_for_service(10.0)

    def transition(self, label: str) -> bool:
        from lifecycle_msgs.srv import ChangeState
        request = ChangeState.Request()
        request.transition.label = label
        return self.h.call(self.change.call_async(request)).success

    def state(self) -> str:
        from lifecycle_msgs.srv import GetState
        return self.h.call(self.get.call_async(GetState.Request())).current_state.label


@pytest.fixture
def harness(ros_context):
    h = Harness(ros_context, {'element': 'cglp-gfore', 'gamma': 0.5,
                              'lockstep_stall_timeout_s': 0.5,
                              'diagnostics_period_s': 3600.0})
    yield h
    h.close()


def _remote_value(h: Harness, name: str):
    """Read a parameter through the node's ``get_parameters`` service."""
    from rclpy.parameter import parameter_value_to_python
    resp = h.call(h.params.get_parameters([name]))
    return parameter_value_to_python(resp.values[0])


def _run(h: Harness, r, ff, start: int, stop: int, plant) -> list[float]:
    us = []
    for k in range(start, stop):
        y = plant.measure()
        u = h.step(k, y, r[k], ff[k])
        assert u is not None, f'no command for sample {k}'
        us.append(u)
        plant.step(u)
    return us


def _offline(controllers, r, ff, plant) -> list[float]:
    """Replay: ``controllers`` = [(first sample, RuntimeController), ...] on one plant."""
    us = []
    bounds = [k for k, _ in controllers[1:]] + [N]
    for (start, rc), stop in zip(controllers, bounds):
        for k in range(start, stop):
            u = rc.step(r[k] - plant.measure(), ff[k])
            us.append(u)
            plant.step(u)
    return us


def _new_design():
    from cglp_core.runtime.controller import RuntimeController
    return RuntimeController.from_params(NEW['element'], NEW['gamma'], wc_hz=NEW['wc_hz'],
                                         pm_deg=NEW['pm_deg'], fs=1e4)


def test_cleanup_set_configure_runs_the_new_design(harness):
    h = harness
    life = _Lifecycle(h)
    r, ff = tracking_signals(N)
    plant = make_plant(r[0])
    assert life.state() == 'active'
    us = _run(h, r, ff, 0, N1, plant)

    # a configure-time parameter is refused while active, with the reason; nothing changes
    results = h.set_params(wc_hz=NEW['wc_hz'])
    assert not results[0].successful
    reason = results[0].reason
    assert 'wc_hz' in reason and 'configure' in reason and 'deactivate and cleanup' in reason
    results = h.set_params(element='ri')
    assert not results[0].successful and 'element is read-only' in results[0].reason
    assert _remote_value(h, 'wc_hz') == 100.0 and _remote_value(h, 'element') == 'cglp-gfore'
    assert _remote_value(h, 'gamma') == 0.5 and h.ctrl.ctrl.gamma == 0.5

    assert life.transition('deactivate') and life.state() == 'inactive'
    assert life.transition('cleanup') and life.state() == 'unconfigured'
    results = h.set_params(**NEW)
    assert all(res.successful for res in results), [res.reason for res in results]
    assert all(_remote_value(h, name) == value for name, value in NEW.items())
    assert life.transition('configure') and life.state() == 'inactive'
    assert h.wait(lambda: h.ctrl.encoder_sub.get_publisher_count() >= 1
                  and h.ctrl.command_pub.get_subscription_count() >= 1
                  and h.ctrl.error_pub.get_subscription_count() >= 1, 10.0)
    assert life.transition('activate') and life.state() == 'active'
    us += _run(h, r, ff, N1, N, plant)

    expected = _offline([(0, offline_controller()), (N1, _new_design())], r, ff,
                        make_plant(r[0]))
    assert us == expected                     # exactly the new design from sample N1 on
    old = _offline([(0, offline_controller())], r, ff, make_plant(r[0]))
    assert np.max(np.abs(np.subtract(us[N1:], old[N1:]))) > 1e-3   # not the old one
    assert h.ctrl.ctrl.gamma == NEW['gamma']


def test_set_while_inactive_takes_effect_at_the_next_configure(harness):
    h = harness
    life = _Lifecycle(h)
    r, ff = tracking_signals(N)
    plant = make_plant(r[0])
    us = _run(h, r, ff, 0, N1, plant)
    assert life.transition('deactivate')
    results = h.set_params(wc_hz=NEW['wc_hz'])              # accepted while inactive ...
    assert results[0].successful, results[0].reason
    assert h.ctrl.configured.wc_hz == 100.0                 # ... for the next configure
    assert life.transition('cleanup') and life.transition('configure')
    assert h.ctrl.configured.wc_hz == NEW['wc_hz']
    assert h.wait(lambda: h.ctrl.command_pub.get_subscription_count() >= 1
                  and h.ctrl.error_pub.get_subscription_count() >= 1, 10.0)
    assert life.transition('activate')
    us += _run(h, r, ff, N1, N, plant)
    from cglp_core.runtime.controller import RuntimeController
    new = RuntimeController.from_params('cglp-gfore', 0.5, wc_hz=NEW['wc_hz'], fs=1e4)
    assert us == _offline([(0, offline_controller()), (N1, new)], r, ff, make_plant(r[0]))


def test_running_parameters_still_change_while_active(harness):
    h = harness
    # e_limit may be lowered while active (raised only while unconfigured)
    results = h.set_params(e_limit=9e-4, gamma=0.3)
    assert all(res.successful for res in results), [res.reason for res in results]
    assert h.ctrl.loop.config.e_limit == 9e-4
    assert _remote_value(h, 'gamma') == 0.3 and _remote_value(h, 'e_limit') == 9e-4
    r, ff = tracking_signals(N1)
    plant = make_plant(r[0])
    _run(h, r, ff, 0, N1, plant)
    assert h.ctrl.gamma_switches == [0] and h.ctrl.ctrl.gamma == 0.3


def test_autostart_stays_read_only_and_says_why(harness):
    h = harness
    from rcl_interfaces.srv import DescribeParameters
    client = h.node.create_client(DescribeParameters, '/controller/describe_parameters')
    assert client.wait_for_service(10.0)
    request = DescribeParameters.Request(names=['autostart', 'wc_hz', 'gamma'])
    descriptors = h.call(client.call_async(request)).descriptors
    auto, wc, gamma = descriptors
    assert auto.read_only and 'it acts once, when the node starts' in auto.description
    assert not wc.read_only and 'next configure' in wc.description
    assert not gamma.read_only and 'while running' in gamma.description
    results = h.set_params(autostart=False)
    assert not results[0].successful and 'read-only' in results[0].reason


def _responses(ctrl, n: int = 50) -> list[float]:
    """Return the commands of ``ctrl`` to a fixed error sequence (small: no saturation)."""
    e = 1e-7 * np.sin(np.arange(n) * 0.3)
    return [ctrl.step(float(x), 0.0) for x in e]


def test_rt_controller_cleanup_set_configure(ros_context):
    from cglp_core.runtime.controller import RuntimeController
    from cglp_ros.nodes.common import make_executor
    from cglp_ros.nodes.rt_controller import RtControllerNode
    from rclpy.lifecycle import TransitionCallbackReturn as R
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    node = RtControllerNode(context=ros_context, parameter_overrides=[
        Parameter('autostart', value=False), Parameter('duration', value=2.0),
        Parameter('live_decimation', value=0), Parameter('diagnostics_period_s', value=3600.0)])
    probe = Node('rt_reconf_probe', context=ros_context)
    client = AsyncParameterClient(probe, 'rt_controller')
    executor = make_executor(ros_context)
    executor.add_node(node)
    executor.add_node(probe)

    def set_params(**values):
        future = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
        deadline = time.monotonic() + 10.0
        while not future.done() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        return list(future.result().results)

    try:
        assert client.wait_for_services(10.0)
        results = set_params(**NEW, preset='nominal', engine='python')     # unconfigured
        assert all(res.successful for res in results), [res.reason for res in results]
        assert node.trigger_configure() == R.SUCCESS
        expected = RuntimeController.from_params(NEW['element'], NEW['gamma'],
                                                 wc_hz=NEW['wc_hz'], pm_deg=NEW['pm_deg'],
                                                 fs=1e4)
        assert _responses(node.ctrl) == _responses(expected)
        assert node.configured['preset'] == 'nominal'
        assert node.trigger_activate() == R.SUCCESS
        results = set_params(preset='spyder')
        assert not results[0].successful
        assert 'preset' in results[0].reason and 'deactivate and cleanup' in results[0].reason
        assert node.params['preset'] == 'nominal' and node.runner.engine == 'python'
        assert node.trigger_deactivate() == R.SUCCESS and node.trigger_cleanup() == R.SUCCESS
        results = set_params(element='cglp-gfore', gamma=0.5, wc_hz=100.0, pm_deg=0.0)
        assert all(res.successful for res in results), [res.reason for res in results]
        assert node.trigger_configure() == R.SUCCESS
        assert _responses(node.ctrl) == _responses(offline_controller())
    finally:
        executor.remove_node(node)
        executor.remove_node(probe)
        node.close()
        node.destroy_node()
        probe.destroy_node()
        executor.shutdown(timeout_sec=1.0)
