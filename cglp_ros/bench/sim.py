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
Benchmark group ``sim``: offline closed-loop throughput.

* ``sim_msamples_per_s``: compiled closed loop (CgLp-GSORE PID at gamma 0.4,
  nominal stage model, divergence monitor on), million samples per second;
* ``sim_msamples_per_s_python``: the same loop on the pure-Python kernels;
* ``sim_speedup_vs_dlsim``: ``scipy.signal.dlsim`` time over the compiled
  loop's time for the same number of samples of the *equivalent linear loop*
  (gamma = 1, no saturation: the simulator then equals the linear closed
  loop, checked in test_simulate), measured side by side in this run.
"""
from __future__ import annotations

import time

import numpy as np


def _best(fn, repeat: int) -> float:
    fn()
    best = float('inf')
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run() -> dict:
    from cglp_core._jit import jit, numba_available
    from cglp_core.design import design_from_params
    from cglp_core.runtime.controller import RuntimeController
    from cglp_core.sim.simulate import (
        closed_loop_kernel,
        linear_closed_loop,
        lti_plant_step,
        LTIPlant,
    )
    from scipy.signal import dlsim

    n = 1_000_000
    r = 1e-4 * np.sin(2 * np.pi * 5 * np.arange(n) / 10e3)
    noise = np.random.default_rng(0).uniform(-5e-6, 5e-6, n)
    out = {}

    def kernel_time(design, samples, python=False, repeat=5, limits=(-10.0, 10.0)):
        ctrl = RuntimeController(design, backend='python' if python else 'auto',
                                 u_min=limits[0], u_max=limits[1])
        plant = LTIPlant(None, ctrl.fs)
        M, p, s = ctrl.packed
        _, st, pp = plant.kernel()
        compiled = not python and numba_available()
        loop = closed_loop_kernel(ctrl.n_states, compiled)
        step = jit(lti_plant_step) if compiled else lti_plant_step
        div = np.array([1.0, 1e-3, 50.0, 100.0])
        bufs = [np.empty(samples) for _ in range(3)]
        zeros = np.zeros(samples)

        def go():
            s[:] = 0.0
            plant.reset(0.0)
            loop(step, st, pp, plant.measure(), M, p, s, r[:samples], zeros, noise[:samples],
                 div, *bufs, np.zeros(3))
        return _best(go, repeat)

    reset_design = design_from_params('cglp-gsore', 0.4)
    out['sim_msamples_per_s'] = n / kernel_time(reset_design, n) / 1e6
    m = 20_000
    out['sim_msamples_per_s_python'] = m / kernel_time(reset_design, m, python=True,
                                                       repeat=1) / 1e6
    linear = design_from_params('cglp-gsore', 1.0)
    t_ours = kernel_time(linear, n, limits=(-np.inf, np.inf))
    cl = linear_closed_loop(RuntimeController(linear).discrete)
    u = np.column_stack([r, noise, np.zeros(n)])
    system = (cl.A, cl.B, cl.C, cl.D, cl.dt)
    t_dlsim = _best(lambda: dlsim(system, u), 1)
    out['sim_dlsim_msamples_per_s'] = n / t_dlsim / 1e6
    out['sim_speedup_vs_dlsim'] = t_dlsim / t_ours
    return out
