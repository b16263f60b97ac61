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
Benchmark group ``step``: one RuntimeController.step call from Python (CgLp-GSORE PID).

``step_us_numba`` / ``step_us_python``: microseconds per ``step(e)`` called
one sample at a time from a Python loop (what the ROS controller node does),
numba and pure-Python backends, best of several repeats.
"""
from __future__ import annotations

import time

import numpy as np


def _best_us(ctrl, e, repeat: int) -> float:
    step = ctrl.step
    best = float('inf')
    for _ in range(repeat):
        ctrl.reset()
        t0 = time.perf_counter()
        for v in e:
            step(v)
        best = min(best, time.perf_counter() - t0)
    return best / len(e) * 1e6


def run() -> dict:
    from cglp_core.runtime.controller import RuntimeController
    numba_ctrl = RuntimeController.from_params('cglp-gsore', 0.4, backend='auto')
    python_ctrl = RuntimeController(numba_ctrl.design, backend='python')
    e = (np.random.default_rng(0).standard_normal(50_000) * 1e-6).tolist()
    out = {'step_us_python': _best_us(python_ctrl, e[:5000], 3)}
    if numba_ctrl.backend == 'numba':
        out['step_us_numba'] = _best_us(numba_ctrl, e, 5)
    return out
