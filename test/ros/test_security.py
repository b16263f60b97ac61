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
Secure by default: the discovery warning of every process, and the safety limits against a peer.

The warning is checked with ``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF`` (not
LOCALHOST, and nothing leaves this machine): the rule is "anything but
LOCALHOST", and a test must never discover beyond localhost.
"""
from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

from cglp_ros.nodes.common import discovery_warning
import pytest

pytest.importorskip('rclpy')
pytestmark = pytest.mark.timeout(120)

ROOT = Path(__file__).resolve().parents[2]
WARNING = 'DDS discovery is not limited to this machine'


def test_the_warning_says_what_a_peer_could_do_and_where_to_read():
    assert discovery_warning({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}) == ''
    unset = discovery_warning({'ROS_DOMAIN_ID': '7'})
    assert 'ROS_AUTOMATIC_DISCOVERY_RANGE unset, so SUBNET; ROS_DOMAIN_ID=7' in unset
    for what in ('set parameters', 'lifecycle transitions', 'publish commands',
                 'doc/security.md'):
        assert what in unset
    assert 'ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET;' in discovery_warning(
        {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'})
    # SROS2 enforcing: peers without the keystore's certificates cannot join
    assert discovery_warning({'ROS_SECURITY_ENABLE': 'true',
                              'ROS_SECURITY_STRATEGY': 'Enforce'}) == ''
    assert discovery_warning({'ROS_SECURITY_ENABLE': 'true',
                              'ROS_SECURITY_STRATEGY': 'Permissive'}) != ''


def _start(argv, tmp_path, discovery):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE=discovery,
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get('PYTHONPATH', '')]))
    proc = subprocess.Popen([sys.executable, '-m', *argv], env=env, cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    proc.lines = []
    proc.reader = threading.Thread(target=lambda: proc.lines.extend(proc.stderr), daemon=True)
    proc.reader.start()
    return proc


def test_every_node_and_the_bringup_warn_at_start_up(tmp_path, ros_domain_id):
    """The three start-up paths: node_main (every node but the recorder), recorder, bringup."""
    from cglp_ros.nodes import controller, identifier, rt_controller, stage, trajectory
    import inspect
    for module in (controller, identifier, rt_controller, stage, trajectory):
        assert 'node_main(' in inspect.getsource(module.main), module.__name__
    argvs = {'trajectory': ['cglp_ros.nodes.trajectory'],
             'recorder': ['cglp_ros.nodes.recorder', '-o', str(tmp_path / 'bag')],
             'bringup': ['cglp_ros.bringup', '--no-record']}
    procs = {name: _start(argv, tmp_path, 'OFF') for name, argv in argvs.items()}
    quiet = _start(['cglp_ros.nodes.recorder', '-o', str(tmp_path / 'bag2')], tmp_path,
                   'LOCALHOST')
    try:
        deadline = time.monotonic() + 90
        for name, proc in procs.items():
            while not any(WARNING in ln for ln in proc.lines):
                assert proc.poll() is None and time.monotonic() < deadline, \
                    f'{name}: {"".join(proc.lines)}'
                time.sleep(0.05)
            line = next(ln for ln in proc.lines if WARNING in ln)
            assert '[WARN]' in line and 'ROS_AUTOMATIC_DISCOVERY_RANGE=OFF' in line, line
            assert f'[{name}]' in line, line          # the node's own logger
        while not any('recording 5 topic(s)' in ln for ln in quiet.lines):
            assert quiet.poll() is None and time.monotonic() < deadline, ''.join(quiet.lines)
            time.sleep(0.05)
        assert not any(WARNING in ln for ln in quiet.lines)
    finally:
        for proc in [*procs.values(), quiet]:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in [*procs.values(), quiet]:
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def _set(peer_executor, client, **values):
    from rclpy.parameter import Parameter
    future = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
    peer_executor.spin_until_future_complete(future, timeout_sec=20)
    assert future.done(), 'no answer from ~/set_parameters'
    results = future.result().results
    # rclpy answers one result per parameter: all set, or (one refused) none
    assert len(results) == len(values)
    return results[0] if all(r.successful for r in results) else \
        next(r for r in results if not r.successful)


def test_safety_limits_are_raised_only_while_unconfigured_and_a_peer_is_named(
        ros_context, capfd):
    """A peer node sets the limits over ~/set_parameters: raising them needs unconfigured."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from cglp_ros.nodes.controller import ControllerNode
    ctrl = ControllerNode(context=ros_context, parameter_overrides=[
        Parameter('amplifier_limit', value=10.0), Parameter('u_max', value=5.0),
        Parameter('u_min', value=-5.0), Parameter('e_limit', value=1e-3)])
    assert ctrl.state_label == 'active'
    peer = rclpy.create_node('peer', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(ctrl)
    executor.add_node(peer)
    client = AsyncParameterClient(peer, '/controller')
    assert client.wait_for_services(timeout_sec=20)
    try:
        # active: lowering a limit acts; raising it is refused with the way to do it
        assert _set(executor, client, e_limit=5e-4).successful
        refused = _set(executor, client, e_limit=2e-3)
        assert not refused.successful and 'e_limit 0.0005 -> 0.002 m: a safety limit may be ' \
            'raised only while the node is unconfigured' in refused.reason
        assert ctrl.get_parameter('e_limit').value == 5e-4
        # inactive: the command range may shrink, not grow
        ctrl.trigger_deactivate()
        assert not _set(executor, client, u_max=8.0).successful
        assert _set(executor, client, u_max=4.0).successful
        assert not _set(executor, client, u_min=-6.0).successful
        # unconfigured: raising is allowed, but never beyond the stage's amplifier limit
        ctrl.trigger_cleanup()
        assert _set(executor, client, u_max=8.0, e_limit=2e-3).successful
        beyond = _set(executor, client, u_max=20.0)
        assert not beyond.successful and 'within the stage amplifier limit' in beyond.reason
        assert ctrl.get_parameter('u_max').value == 8.0
        err = capfd.readouterr().err
        # every change from outside is logged with the nodes that have a client on the service
        assert 'safety limit changed from outside: e_limit 0.001 -> 0.0005' in err
        assert 'u_max 5.0 -> 4.0 (set through ~/set_parameters; nodes with a client on it: ' \
            '/peer)' in err, err
        assert 'parameter set refused: u_max 5 -> 8 V: a safety limit' in err
    finally:
        executor.shutdown()
        peer.destroy_node()
        ctrl.destroy_node()
