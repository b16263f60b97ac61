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
The ament_python template's flake8 test: zero findings over the whole package.

ament_flake8 runs in a child process, not in pytest's: flake8 forks worker
processes, and a fork after the ROS tests have started rclpy and DDS threads in
this process can deadlock in the child (it hung in combined runs).
"""

from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[2]
SOURCES = ['cglp_core', 'stage_sim', 'cglp_ros', 'test', 'launch', 'setup.py']


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    # ament_flake8 is a test dependency: an ImportError in the child fails, never skips.
    script = ('import sys\n'
              'from ament_flake8.main import main_with_errors\n'
              'rc, errors = main_with_errors(argv=sys.argv[1:])\n'
              'print("\\n".join(errors))\n'
              'sys.exit(rc)\n')
    run = subprocess.run([sys.executable, '-c', script, *SOURCES], cwd=ROOT,
                         capture_output=True, text=True)
    assert run.returncode == 0, f'ament_flake8 found code style errors:\n{run.stdout}{run.stderr}'
