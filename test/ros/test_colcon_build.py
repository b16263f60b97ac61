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
Check what ``colcon build`` of a copy of the package installs.

It installs the eight executables (seven nodes and cglp) and the ament index.
"""
from __future__ import annotations

import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = ('controller', 'stage_sim', 'trajectory', 'recorder', 'bringup', 'rt_controller',
           'identifier', 'cglp')
pytestmark = pytest.mark.timeout(400)


@pytest.fixture(scope='module')
def install(tmp_path_factory):
    pytest.importorskip('colcon_core')
    ws = tmp_path_factory.mktemp('colcon_ws')
    src = ws / 'src' / 'cglp_ros'
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        '.git', 'build', 'install', 'log', '__pycache__', '*.egg-info', '.pytest_cache',
        '.ci', 'cglp_bag_*'))
    env = dict(os.environ)
    env['PATH'] = str(Path(sys.executable).parent) + os.pathsep + env.get('PATH', '')
    env.pop('PYTHONPATH', None)
    out = subprocess.run([sys.executable, '-m', 'colcon', 'build', '--base-paths', str(src),
                          '--build-base', str(ws / 'build'), '--install-base',
                          str(ws / 'install'), '--event-handlers', 'console_direct-'],
                         cwd=ws, env=env, capture_output=True, text=True, timeout=360)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return ws / 'install' / 'cglp_ros'


def test_ament_index_and_package_xml(install):
    assert (install / 'share' / 'ament_index' / 'resource_index' / 'packages' /
            'cglp_ros').is_file()
    assert (install / 'share' / 'cglp_ros' / 'package.xml').is_file()
    assert (install / 'share' / 'cglp_ros' / 'config' / 'cglp.yaml').is_file()
    assert (install / 'share' / 'cglp_ros' / 'launch' / 'cglp_stage.launch.py').is_file()


@pytest.mark.parametrize('script', SCRIPTS)
def test_executable_answers_help(install, script):
    exe = install / 'lib' / 'cglp_ros' / script
    assert exe.is_file() and os.access(exe, os.X_OK)
    site = sorted((install / 'lib').glob('python3*/site-packages'))
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(str(s) for s in site)
    out = subprocess.run([sys.executable, str(exe), '--help'], capture_output=True, text=True,
                         timeout=60, env=env, cwd=install)
    assert out.returncode == 0, out.stderr[-2000:]
    assert 'usage:' in out.stdout
