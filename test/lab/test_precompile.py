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

"""``cglp precompile`` leaves nothing for a later process to compile."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

pytest.importorskip('numba')
pytestmark = pytest.mark.slow

# Run precompile, then report every compiled dispatcher's cache misses.
PROBE = r"""
import json, sys
from cglp_ros.cli import main
assert main(['precompile']) == 0
from cglp_core import _jit
misses = {f.__name__: sum(d.stats.cache_misses.values()) for f, d in _jit._compiled.items()}
hits = {f.__name__: sum(d.stats.cache_hits.values()) for f, d in _jit._compiled.items()}
print(json.dumps({'misses': misses, 'hits': hits}))
"""


def _probe():
    # the suite's own cache (scripts/test.sh precompiles into it first): a fresh cache
    # would compile every kernel once more, 20 s of CPU, for no further check
    env = dict(os.environ)
    env.pop('CGLP_NO_NUMBA', None)
    out = subprocess.run([sys.executable, '-c', PROBE], env=env, capture_output=True,
                         text=True, timeout=600, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1]), out.stderr


def test_a_second_process_compiles_nothing():
    first, progress = _probe()          # compiles what the cache lacks, if anything
    assert first['misses'], first
    assert [line.split(':')[0] for line in progress.splitlines() if line.startswith('[')] == [
        '[1/4] runtime controllers', '[2/4] offline closed loops', '[3/4] stage emulator',
        '[4/4] real-time loop']
    # after scripts/test.sh's own precompile the first probe is the later process already;
    # a colder cache (a run without it) needs the second
    second = first if not any(first['misses'].values()) else _probe()[0]
    assert set(second['misses']) == set(first['misses'])
    assert all(n == 0 for n in second['misses'].values()), second     # all loaded
    # the heavy ones came from the disk (callees inlined into them may count neither):
    # the counters count, so the zero misses above are not vacuous
    assert all(second['hits'][k] >= 1 for k in ('rt_loop', 'controller_step', 'stage_step'))
