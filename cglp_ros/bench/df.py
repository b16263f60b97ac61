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

"""Benchmark group ``df``: DF + 3rd and 5th harmonics of CgLp-GSORE over 1000 frequencies."""
from __future__ import annotations

import timeit

import numpy as np


def _best_ms(fn, number: int = 5, repeat: int = 7) -> float:
    fn()
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e3


def run() -> dict:
    from cglp_core.model.describing_function import harmonics
    from cglp_core.model.elements import cglp_gsore, cglp_series

    wc = 2 * np.pi * 100
    w = np.geomspace(2 * np.pi, 2 * np.pi * 1e4, 1000)
    # The series form (reset filter + lead) is what controllers and `cglp df` use.
    split = cglp_series(2, wc, 10 * wc, 0.0)
    flat = cglp_gsore(wc, 10 * wc, 0.0)
    return {
        'df_gsore_1000_ms': _best_ms(lambda: harmonics(split, w, (1, 3, 5))),
        'df_gsore_flat_1000_ms': _best_ms(lambda: harmonics(flat, w, (1, 3, 5))),
    }
