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

"""Benchmark group ``design``: the 18-design gamma sweep on the stage model."""
from __future__ import annotations

import time


def run() -> dict:
    from cglp_core import design
    from cglp_core.model.elements import _corner_shift

    design.gamma_sweep()                              # imports, python-control set-up
    _corner_shift.cache_clear()                        # time alpha too, as a cold sweep needs it
    start = time.perf_counter()
    design.gamma_sweep('tracking')
    tracking = time.perf_counter() - start
    start = time.perf_counter()
    design.gamma_sweep('bandwidth')
    bandwidth = time.perf_counter() - start
    return {'design_sweep_s': tracking, 'design_sweep_bandwidth_s': bandwidth}
