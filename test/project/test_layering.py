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
The folder order is the import order: every import of every module obeys the layers.

Layers, lowest first (a module may import its own layer and the ones below):

==  ==========================================  =========================================
 0  cglp_core._jit, .validation, .errors        foundations
 1  cglp_core.model                             reset systems, elements, controllers, plant
 2  cglp_core.analysis                          loop analysis, stability
 3  cglp_core.design, .design_file              loop-shaping design, design files
 4  cglp_core.runtime                           discretization, kernel, divergence
 5  cglp_core.sim                               simulator, experiment signals
 6  cglp_core (its __init__)                    the curated public API
 7  stage_sim                                   the emulator (ROS-free)
 8  cglp_ros.params, cglp_ros.wire              parameter schema, stamps, codec, topics
 9  cglp_ros.bag                                bag I/O and analysis
10  cglp_ros.lab                                offline experiments, sweep plan, report
11  cglp_ros.nodes                              the ROS nodes
12  cglp_ros.bringup                            the nodes in one process
13  cglp_ros.cli, cglp_ros.bench                the command-line tool
==  ==========================================  =========================================

Imports inside functions count too: a lazy import hides a dependency, it does
not remove it.  Third-party rules: cglp_core and stage_sim use only the
numerical stack; ROS packages are imported only where a node needs them.
"""
from __future__ import annotations

import ast
import json
from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ('cglp_core', 'stage_sim', 'cglp_ros')

LAYERS = (
    ('cglp_core._jit', 'cglp_core._lazy', 'cglp_core.validation', 'cglp_core.errors'),
    ('cglp_core.model',),
    ('cglp_core.analysis',),
    ('cglp_core.design', 'cglp_core.design_file'),
    ('cglp_core.runtime',),
    ('cglp_core.sim',),
    ('cglp_core',),
    ('stage_sim',),
    ('cglp_ros.params', 'cglp_ros.wire', 'cglp_ros'),
    ('cglp_ros.bag',),
    ('cglp_ros.lab',),
    ('cglp_ros.nodes',),
    ('cglp_ros.bringup',),
    ('cglp_ros.cli', 'cglp_ros.bench'),
)
NUMERICAL = {'numpy', 'scipy', 'control', 'numba', 'cvxpy', 'clarabel', 'llvmlite'}
ROS = {'rclpy', 'rcl_interfaces', 'std_msgs', 'sensor_msgs', 'geometry_msgs', 'diagnostic_msgs',
       'rosgraph_msgs', 'lifecycle_msgs', 'builtin_interfaces', 'trajectory_msgs',
       'ament_index_python'}
# What each package may import besides the standard library and our own modules.
THIRD_PARTY = {
    'cglp_core': NUMERICAL | {'matplotlib'},          # matplotlib only inside .plot() methods
    'stage_sim': NUMERICAL,
    # zstd: compression.zstd (Python 3.14) or its backport; lz4 and zstandard for bags
    'cglp_ros': NUMERICAL | ROS | {'rosbags', 'yaml', 'matplotlib', 'ruamel', 'zstandard',
                                   'lz4', 'optuna', 'compression', 'backports'},
}
# The only cglp_ros modules that may import ROS packages.
ROS_USERS = ('cglp_ros.nodes', 'cglp_ros.bringup', 'cglp_ros.bench', 'cglp_ros.wire.topics',
             'cglp_ros.params', 'cglp_ros.cli.bench')


def _modules():
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob('*.py')):
            parts = path.relative_to(ROOT).with_suffix('').parts
            if parts[-1] == '__init__':
                parts = parts[:-1]
            yield '.'.join(parts), path


def _imports(name: str, path: Path) -> set[str]:
    """Every module ``name`` imports, at module level or in a function."""
    out = set()
    is_pkg = path.name == '__init__.py'
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split('.')
                base = base if is_pkg else base[:-1]
                base = base[:len(base) - node.level + 1]
                mod = '.'.join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            out.add(mod)
            # "from pkg import module" imports the module
            out.update(f'{mod}.{a.name}' for a in node.names)
    return out


MODULES = dict(_modules())
OURS = set(MODULES)


def _ours(imported: str) -> str | None:
    """Return the module of ours that ``imported`` names (longest match), if any."""
    parts = imported.split('.')
    for n in range(len(parts), 0, -1):
        candidate = '.'.join(parts[:n])
        if candidate in OURS:
            return candidate
    return None


def layer_of(module: str) -> int:
    best, best_len = None, -1
    for i, prefixes in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + '.')) and len(prefix) > best_len:
                best, best_len = i, len(prefix)
    assert best is not None, f'{module} is in no layer of test_layering.LAYERS'
    return best


def _graph():
    graph = {}
    for name, path in MODULES.items():
        deps = {_ours(i) for i in _imports(name, path)} - {None, name}
        # importing a submodule runs its package __init__ (not a dependency on it)
        graph[name] = {d for d in deps if not name.startswith(d + '.')}
    return graph


GRAPH = _graph()


@pytest.mark.parametrize('module', sorted(MODULES))
def test_module_imports_only_its_layer_and_below(module):
    mine = layer_of(module)
    above = sorted(d for d in GRAPH[module] if layer_of(d) > mine)
    assert not above, f'{module} (layer {mine}) imports higher layers: {above}'


@pytest.mark.parametrize('module', sorted(MODULES))
def test_third_party_imports_follow_the_package_rules(module):
    pkg = module.split('.')[0]
    allowed = THIRD_PARTY[pkg]
    used = {i.split('.')[0] for i in _imports(module, MODULES[module])}
    used -= set(sys.stdlib_module_names) | set(PACKAGES) | {'__future__'}
    assert not used - allowed, f'{module} imports {sorted(used - allowed)}'
    if pkg == 'cglp_ros' and used & ROS:
        assert module.startswith(ROS_USERS), f'{module} imports ROS packages {used & ROS}'


def test_no_import_cycle():
    """Tarjan's strongly connected components over every import edge."""
    index, low, stack, on, cycles = {}, {}, [], set(), []
    counter = iter(range(10 ** 6))
    sys.setrecursionlimit(max(10_000, sys.getrecursionlimit()))

    def visit(v):
        index[v] = low[v] = next(counter)
        stack.append(v)
        on.add(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    assert not cycles, f'import cycles: {cycles}'


def test_every_folder_has_a_layer():
    assert {layer_of(m) for m in MODULES} == set(range(len(LAYERS)))


LAZY_PACKAGES = ('cglp_core', 'cglp_core.model', 'cglp_core.analysis', 'cglp_core.runtime',
                 'cglp_core.sim')

# One process imports every core module (5 s of CPU), then reports what got loaded
# and checks each lazy export against the module that defines it.  Importing the
# submodule ``cglp_core.runtime.discretize`` first binds the module's name on the
# package: the exported function of that name must still win, as with eager imports.
_CORE_PROBE = """
import importlib, json, sys
importlib.import_module('cglp_core.runtime.discretize')
for m in {modules!r}:
    importlib.import_module(m)
loaded = {{k: k in sys.modules for k in ('rclpy', 'numba')}}
bad = []
for package in {packages!r}:
    pkg = importlib.import_module(package)
    where = pkg.__dict__['_lazy_where']
    if sorted(pkg.__all__) != sorted(where):
        bad.append(package + '.__all__')
    for name in pkg.__all__:
        sub = importlib.import_module(pkg.__name__ + '.' + where[name])
        if getattr(pkg, name) is not getattr(sub, name) or name not in dir(pkg):
            bad.append(package + '.' + name)
print(json.dumps({{'loaded': loaded, 'bad_exports': bad}}))
"""


@pytest.fixture(scope='module')
def core_import_report():
    modules = sorted(m for m in MODULES if m.startswith(('cglp_core', 'stage_sim')))
    assert 'cglp_core.design' in modules and 'cglp_core.runtime.controller' in modules
    code = _CORE_PROBE.format(modules=modules, packages=LAZY_PACKAGES)
    out = subprocess.run([sys.executable, '-c', code], cwd=ROOT, capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_importing_every_core_module_loads_no_rclpy_and_no_numba(core_import_report):
    assert core_import_report['loaded'] == {'rclpy': False, 'numba': False}


def test_every_lazy_export_is_the_defining_modules_object(core_import_report):
    """``package.name`` is the object its module defines, even after that module is imported."""
    assert core_import_report['bad_exports'] == []
    from cglp_core.runtime import discretize
    assert callable(discretize) and not isinstance(discretize, type(sys))


def test_the_lab_tools_import_without_ros():
    """Bag I/O, the offline experiments and the report work in a venv without rclpy."""
    modules = sorted(m for m in MODULES if m.startswith(('cglp_ros.bag', 'cglp_ros.lab',
                                                         'cglp_ros.wire', 'cglp_ros.params')))
    code = (f'import importlib, json, sys\n'
            f'for m in {modules!r}: importlib.import_module(m)\n'
            f'print(json.dumps("rclpy" in sys.modules))')
    out = subprocess.run([sys.executable, '-c', code], cwd=ROOT, capture_output=True, text=True,
                         check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) is False


#: Libraries that cost seconds of CPU to import on the lab's 2-core PC (python-control
#: 4.2 s with scipy.signal and matplotlib, scipy.optimize 1.4 s, scipy.linalg 0.9 s).
HEAVY = ('control', 'scipy.signal', 'scipy.optimize', 'scipy.linalg', 'scipy.stats',
         'matplotlib')


STARTERS = ('cglp_core.errors', 'cglp_ros.params', 'cglp_ros.cli', 'cglp_ros.nodes.recorder',
            'cglp_ros.nodes.trajectory', 'cglp_ros.nodes.stage', 'cglp_ros.nodes.identifier',
            'cglp_ros.nodes.controller', 'cglp_ros.nodes.rt_controller')


def test_a_node_or_the_cli_starts_without_the_heavy_libraries():
    """
    Only the work that needs a heavy library imports it.

    A node answers ``--help``, rejects a parameter, or starts recording without
    them; the controller node loads python-control when it builds its design.
    One process imports the modules in turn and notes what each one added.
    """
    code = (f'import importlib, json, sys\n'
            f'added = {{}}\n'
            f'for m in {STARTERS!r}:\n'
            f'    importlib.import_module(m)\n'
            f'    added[m] = sorted(h for h in {HEAVY!r} if h in sys.modules)\n'
            f'print(json.dumps(added))')
    out = subprocess.run([sys.executable, '-c', code], cwd=ROOT, capture_output=True, text=True,
                         check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == {m: [] for m in STARTERS}
