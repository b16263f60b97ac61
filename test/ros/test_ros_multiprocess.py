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

"""Each node in its own process (``python -m ...``), own ROS_DOMAIN_ID: same result as offline."""
from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys
import time

from cglp_core.design import design_from_params
from cglp_core.sim.experiment import ExperimentConfig
from cglp_ros.lab.experiments import run_experiment
import numpy as np
import pytest

pytest.importorskip('rclpy')   # the imports above do not need it; the tests do

pytestmark = pytest.mark.timeout(240)
ROOT = Path(__file__).resolve().parents[2]


def start(module, *params, log):
    args = [sys.executable, '-m', module, '--ros-args']
    for p in params:
        args += ['-p', p]
    return subprocess.Popen(args, cwd=ROOT, env=dict(os.environ), stdout=log,
                            stderr=subprocess.STDOUT)


def test_separate_processes_match_offline(ros_context, tmp_path):
    from cglp_ros.bringup import _Monitor
    from cglp_ros.nodes.common import make_executor, stop_processes
    import rclpy
    from rclpy.node import Node

    duration, n = 1.0, 10000
    common = [f'duration:={duration}', 'mode:=lockstep', 'sample_rate_hz:=10000.0']
    log = open(tmp_path / 'nodes.log', 'w')
    node = Node('test_monitor', context=ros_context)
    mon = _Monitor(node, 1e4, n, collect_u=True)           # subscribed before the stage starts
    executor = make_executor(ros_context)
    executor.add_node(node)
    procs = [
        start('cglp_ros.nodes.stage', 'preset:=spyder', 'initial_position:=-0.0005',
              # the monitor's subscriptions are discovered by the controller process only;
              # settle long enough for that on a loaded machine
              'wait_for_subscribers:=1', 'start_settle_s:=3.0', *common, log=log),
        start('cglp_ros.nodes.controller', 'element:=cglp-gsore', 'gamma:=0.4', *common, log=log),
        start('cglp_ros.nodes.trajectory', 'test:=tracking', 'wait_for_subscribers:=1', *common,
              log=log),
    ]
    try:
        deadline = time.monotonic() + 180
        while mon.count < n and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
            if mon.count and time.monotonic() - mon.t_last > 10.0:
                break                                      # no progress: fail below
            assert all(p.poll() is None for p in procs), (tmp_path / 'nodes.log').read_text()
        assert mon.count == n, (tmp_path / 'nodes.log').read_text()[-3000:]
    finally:
        stop_processes(procs)
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        log.close()
    assert all(p.returncode == 0 for p in procs), (tmp_path / 'nodes.log').read_text()[-3000:]
    ref = run_experiment(design_from_params('cglp-gsore', 0.4),
                         ExperimentConfig(test='tracking', duration=duration, stage='spyder'))
    np.testing.assert_array_equal(mon.e, ref.e)             # the same operations: bit for bit
    np.testing.assert_array_equal(mon.u, ref.u)
    del rclpy


@pytest.mark.parametrize('script', ['controller', 'stage_sim', 'trajectory', 'bringup'])
def test_main_answers_help_without_ros(script):
    module = {'controller': 'cglp_ros.nodes.controller', 'stage_sim': 'cglp_ros.nodes.stage',
              'trajectory': 'cglp_ros.nodes.trajectory', 'bringup': 'cglp_ros.bringup'}[script]
    out = subprocess.run([sys.executable, '-m', module, '--help'], cwd=ROOT, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert 'usage:' in out.stdout
    if script != 'bringup':
        assert 'sample_rate_hz' in out.stdout and '--params-file' in out.stdout


def test_bad_parameter_exits_with_a_message(ros_domain_id):
    out = subprocess.run([sys.executable, '-m', 'cglp_ros.nodes.controller', '--ros-args', '-p',
                          'gamma:=3.0'], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert 'gamma' in out.stderr
