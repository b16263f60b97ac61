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

"""scripts/lab_pc_check.sh reports on this machine, one line a check, and fails what fails."""
from __future__ import annotations

from importlib.metadata import version
import os
from pathlib import Path
import subprocess
import sys

ROOT = Path(__file__).resolve().parents[2]


def _check(**env):
    base = {k: v for k, v in os.environ.items() if k != 'ROS_DISTRO'}
    base.update(PYTHON=sys.executable, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                ROS_DOMAIN_ID='7', **env)
    proc = subprocess.run(['bash', str(ROOT / 'scripts' / 'lab_pc_check.sh')], env=base,
                          capture_output=True, text=True, timeout=120)
    lines = proc.stdout.splitlines()
    return proc.returncode, {line[5:].split(':')[0]: line for line in lines[:-1]}, lines[-1]


def test_this_machine_meets_it_and_every_range_is_checked():
    rc, checks, verdict = _check()
    assert rc == 0 and verdict == 'cglp lab PC check: everything cglp needs is here', checks
    assert all(line[:4] in ('ok  ', 'WARN') for line in checks.values()), checks
    assert checks['numpy'] == f'ok   numpy: {version("numpy")} (setup.py: >=2.4.6)'
    for name in ('python', 'rclpy', 'ROS_DISTRO', 'scipy', 'numba', 'control', 'rosbags',
                 'message type support', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'SCHED_FIFO',
                 'locked memory'):
        assert name in checks, sorted(checks)


def test_another_distribution_fails_and_says_so():
    rc, checks, verdict = _check(ROS_DISTRO='humble')
    assert rc == 1 and verdict == 'cglp lab PC check: missing: ROS_DISTRO'
    assert checks['ROS_DISTRO'].startswith("FAIL ROS_DISTRO: 'humble': cglp is built for Jazzy")
