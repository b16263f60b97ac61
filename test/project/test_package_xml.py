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
package.xml declares every third-party import of the package and its tests as a rosdep key.

rosdep reads package.xml, not setup.py: an import missing here is an ImportError
on the first ``ros2 run`` of a lab PC set up with ``rosdep install``.
"""
from __future__ import annotations

import ast
from pathlib import Path
import sys
import xml.etree.ElementTree as ET

ROOT = Path(__file__).resolve().parents[2]
OURS = {'cglp_core', 'cglp_ros', 'stage_sim'}
# import name -> rosdep key (ROS packages are their own key)
KEYS = {
    'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'matplotlib': 'python3-matplotlib',
    'numba': 'python3-numba', 'yaml': 'python3-yaml', 'control': 'python-control-pip',
    'cvxpy': 'python3-cvxpy-pip', 'rosbags': 'python3-rosbags-pip',
    'pytest': 'python3-pytest', 'hypothesis': 'python3-hypothesis',
    'packaging': 'python3-packaging',
    'ament_flake8': 'ament_flake8', 'ament_pep257': 'ament_pep257',
    # dependencies of a declared key, used directly: covered by that key
    'ruamel': 'python3-rosbags-pip', 'lz4': 'python3-rosbags-pip',
    'backports': 'python3-rosbags-pip', 'compression': 'python3-rosbags-pip',
    'clarabel': 'python3-cvxpy-pip', 'llvmlite': 'python3-numba',
}
#: Imports with no rosdep key at all, and why that is acceptable.
WITHOUT_KEY = {'optuna': 'only cglp tune imports it; the README says to pip install it'}
TEST_ONLY = {'pytest', 'hypothesis', 'packaging', 'ament_flake8', 'ament_pep257'}
# test helpers of our own, imported by the tests by file name
LOCAL_TEST_MODULES = {p.stem for p in (ROOT / 'test').glob('*.py')}


def _declared():
    root = ET.parse(ROOT / 'package.xml').getroot()
    run = {e.text for tag in ('exec_depend', 'depend') for e in root.iter(tag)}
    test = run | {e.text for e in root.iter('test_depend')}
    return run, test


def _imports(folder: str) -> set[str]:
    names = set()
    for path in (ROOT / folder).rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names.update(a.name.split('.')[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names.add(node.module.split('.')[0])
    return names - set(sys.stdlib_module_names) - OURS - {'__future__'}


def _key(name: str) -> str:
    return KEYS.get(name, name)


def _undeclared(imported, declared, skip=frozenset()) -> list[str]:
    return sorted(f'{name} (key {_key(name)})' for name in imported
                  if _key(name) not in declared and name not in skip)


def test_every_runtime_import_is_an_exec_depend():
    run, _ = _declared()
    imported = set()
    for folder in ('cglp_core', 'stage_sim', 'cglp_ros', 'launch'):
        imported |= _imports(folder)
    missing = _undeclared(imported, run, TEST_ONLY | set(WITHOUT_KEY))
    assert not missing, f'package.xml lacks exec_depend for: {missing}'


def test_every_test_import_is_declared():
    _, test = _declared()
    imported = _imports('test') - LOCAL_TEST_MODULES
    missing = _undeclared(imported, test, set(WITHOUT_KEY))
    assert not missing, f'package.xml lacks test_depend for: {missing}'


def test_the_check_would_catch_an_undeclared_import():
    """A third-party import without a key is reported (the test is not vacuous)."""
    run, _ = _declared()
    assert _undeclared({'numba', 'somepkg', 'control'}, run) == ['somepkg (key somepkg)']
    assert _undeclared({'numba'}, run - {'python3-numba'}) == ['numba (key python3-numba)']
