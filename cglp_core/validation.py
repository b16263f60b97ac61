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
Argument checks shared by the library: one wording for every range error.

Each returns the value as ``float`` or raises ``ValueError`` naming the
argument and the allowed range, before anything changes state.
"""
from __future__ import annotations

import math

from cglp_core.errors import ParameterError

__all__ = ['positive', 'in_range']


def _as_float(value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def positive(value, name: str, what: str = 'a finite number', unit: str = '') -> float:
    """``value`` as a finite float > 0, else ``'{name} must be {what} > 0{unit}, got ...'``."""
    v = _as_float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ParameterError(f'{name} must be {what} > 0{unit}, got {value!r}')
    return v


def in_range(value, name: str, lo: float, hi: float, lo_open: bool = False,
             hi_open: bool = False, unit: str = '') -> float:
    """``value`` as a finite float in the interval, else ``'{name} must lie in [lo, hi]...'``."""
    v = _as_float(value)
    ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    if not ok:
        lb, hb = '(' if lo_open else '[', ')' if hi_open else ']'
        raise ParameterError(f'{name} must lie in {lb}{lo:g}, {hi:g}{hb}{unit}, got {value!r}')
    return v
