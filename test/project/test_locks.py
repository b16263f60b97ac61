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
The locks agree with setup.py: every requirement is pinned inside its range.

``scripts/venv.sh`` installs ``locks/py<X.Y>.txt``; ``setup.py`` keeps ranges.
A lock that misses a package or pins it outside its range would install an
environment setup.py does not describe, and a lower bound that no lock pins
is a version nobody tests.
"""
from __future__ import annotations

import ast
from pathlib import Path
import re

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version
import pytest

ROOT = Path(__file__).resolve().parents[2]
LOCKS = sorted((ROOT / 'locks').glob('py*.txt'))
PIN = re.compile(r'^(?P<name>[A-Za-z0-9][A-Za-z0-9._-]*)==(?P<version>[^\s;#]+)$')


def setup_requirements(path: Path = ROOT / 'setup.py') -> list[Requirement]:
    """Return INSTALL_REQUIRES and every EXTRAS_REQUIRE list of ``setup.py`` (read, not run)."""
    values = {}
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 \
                and isinstance(node.targets[0], ast.Name) \
                and node.targets[0].id in ('INSTALL_REQUIRES', 'EXTRAS_REQUIRE'):
            values[node.targets[0].id] = ast.literal_eval(node.value)
    lines = list(values['INSTALL_REQUIRES'])
    for extra in values['EXTRAS_REQUIRE'].values():
        lines += extra
    return [Requirement(line) for line in lines]


def read_lock(path: Path) -> dict[str, Version]:
    """Return ``{canonical name: pinned version}``; every line is a comment or name==version."""
    pins = {}
    for number, raw in enumerate(path.read_text().splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith('#'):
            continue
        match = PIN.match(line)
        assert match, f'{path.name}:{number}: not "name==version": {raw!r}'
        name = canonicalize_name(match['name'])
        assert name not in pins, f'{path.name}:{number}: {name} pinned twice'
        pins[name] = Version(match['version'])
    return pins


def lock_python(path: Path) -> str:
    return re.fullmatch(r'py(\d+\.\d+)\.txt', path.name).group(1)


def mismatches(requirements, pins: dict[str, Version], python: str) -> list[str]:
    """Say, per requirement that applies on ``python``, why the lock does not satisfy it."""
    out = []
    for req in requirements:
        if req.marker is not None and not req.marker.evaluate({'python_version': python}):
            continue
        name = canonicalize_name(req.name)
        if name not in pins:
            out.append(f'{req.name}: required by setup.py ({req}) but not in the lock')
        elif pins[name] not in req.specifier:
            out.append(f"{req.name}: the lock pins {pins[name]}, outside setup.py's "
                       f'range {req.specifier}')
    return out


def test_there_is_a_lock_for_each_python_the_project_supports():
    assert [lock_python(p) for p in LOCKS] == ['3.11', '3.12']


@pytest.mark.parametrize('lock', LOCKS, ids=lambda p: p.name)
def test_each_lock_pins_every_requirement_inside_its_range(lock):
    problems = mismatches(setup_requirements(), read_lock(lock), lock_python(lock))
    assert not problems, f'{lock.name} does not match setup.py:\n' + '\n'.join(problems)


def test_every_lower_bound_is_a_version_a_lock_tests():
    pins = [read_lock(p) for p in LOCKS]
    untested = []
    for req in setup_requirements():
        name = canonicalize_name(req.name)
        for spec in req.specifier:
            if spec.operator == '>=' and all(p.get(name) != Version(spec.version)
                                             for p in pins):
                untested.append(f'{req.name}>={spec.version} (locked: '
                                f'{sorted({str(p[name]) for p in pins if name in p})})')
    assert not untested, 'lower bounds no lock tests: ' + ', '.join(untested)


def test_a_lock_that_misses_a_package_or_leaves_a_range_is_named(tmp_path):
    """The check itself: a dropped package and a pin out of range are each named."""
    lock = read_lock(LOCKS[0])
    python = lock_python(LOCKS[0])
    reqs = setup_requirements()
    assert mismatches(reqs, lock, python) == []
    broken = dict(lock)
    del broken['scipy']
    broken['numpy'] = Version('1.0')
    problems = mismatches(reqs, broken, python)
    assert any(p.startswith('scipy:') and 'not in the lock' in p for p in problems)
    assert any(p.startswith('numpy:') and 'outside' in p for p in problems)
    bad = tmp_path / 'py3.11.txt'
    bad.write_text('numpy>=2\n')
    with pytest.raises(AssertionError, match='not "name==version"'):
        read_lock(bad)


def test_the_lock_script_regenerates_both_locks():
    """Each lock names the script that wrote it, and the script writes the locks tested here."""
    script = (ROOT / 'scripts' / 'lock.sh').read_text()
    assert 'uv" pip compile setup.py --extra ros --extra test' in script
    for lock in LOCKS:
        assert f'bash scripts/lock.sh {lock_python(lock)}' in lock.read_text()
