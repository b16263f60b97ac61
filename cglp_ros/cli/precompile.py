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

"""``cglp precompile``: fill numba's disk cache once, after an install."""
from __future__ import annotations

import sys


def register(sub) -> None:
    p = sub.add_parser(
        'precompile', help="compile every numba kernel once into numba's disk cache",
        description='Compile every numba kernel once, so that the nodes of a first launch '
                    'load them from the cache instead of each compiling them at once.')
    p.set_defaults(func=run)


def run(args) -> int:
    from cglp_ros.lab.precompile import precompile
    steps = precompile(progress=lambda line: print(line, file=sys.stderr, flush=True))
    if not steps:
        print('numba is not available: nothing to compile (the pure-Python kernels run)')
        return 0
    print(f'precompiled in {sum(s for _, s in steps):.1f} s: '
          + ', '.join(what for what, _ in steps))
    return 0
