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
