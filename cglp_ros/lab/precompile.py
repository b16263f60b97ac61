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
Compile every numba kernel once, in one process, into numba's disk cache.

After an install nothing is compiled yet.  Without this step each node of a
first launch (stage, controller, trajectory, the offline check) compiles the
same kernels at the same time on the lab PC's cores; with it, every later
process loads them from the cache in milliseconds.  ``cglp precompile`` runs
it, and ``scripts/test.sh`` runs it before the suite.

Each step runs a tiny real workload (a few samples) through the public API
rather than listing kernels: whatever a node, the simulator or the runner
compiles, this compiles, including the closed loops specialised per
controller order.
"""
from __future__ import annotations

import time

__all__ = ['STEPS', 'precompile']


def _controllers() -> None:
    """Step the runtime controller of every element (the nodes' and the runner's kernels)."""
    import numpy as np

    from cglp_core.design import design_from_params
    from cglp_core.model.controllers import ELEMENTS
    from cglp_core.runtime.controller import RuntimeController
    for element in ELEMENTS:
        rc = RuntimeController(design_from_params(element, 0.5 if element != 'linear' else 1.0))
        rc.step(1e-6)
        rc.step_many(np.full(4, 1e-6))


def _closed_loops() -> None:
    """Simulate every element on both stages (one closed loop per controller order)."""
    from cglp_core.design import design_same_bandwidth, reference_design
    from cglp_core.model.controllers import ELEMENTS
    from cglp_core.sim.experiment import ExperimentConfig
    from cglp_core.sim.simulate import LTIPlant
    from cglp_ros.lab.experiments import run_experiment
    ref = reference_design()
    for element in ELEMENTS:
        design = ref if element == 'linear' else design_same_bandwidth(element, 0.5, ref)
        for stage in ('nominal', 'spyder'):
            run_experiment(design, ExperimentConfig('tracking', duration=0.002, stage=stage,
                                                    skip_s=0.0))
    # a linear plant model in place of the emulator (tune's robustness sets, bench)
    run_experiment(ref, ExperimentConfig('tracking', duration=0.002, skip_s=0.0),
                   plant=LTIPlant())


def _stage() -> None:
    """Step the stage emulator as the stage node does."""
    import numpy as np

    from stage_sim.physics import make_stage
    for preset in ('nominal', 'spyder'):
        stage = make_stage(preset)
        stage.step(0.0)
        stage.run(np.zeros(4))


def _realtime_loop() -> None:
    """Run the real-time runner's compiled tick loop on a simulated clock (no waiting)."""
    from cglp_core.design import design_from_params
    from cglp_core.runtime.controller import RuntimeController
    from cglp_core.runtime.rt_runner import RealtimeRunner, SimulatedClock
    from cglp_core.sim.experiment import experiment_signals, ExperimentConfig
    from stage_sim.hardware import EmulatedStage
    r, u_ff, noise = experiment_signals(ExperimentConfig('tracking', duration=0.002,
                                                         stage='spyder', skip_s=0.0))
    rc = RuntimeController(design_from_params('cglp-gfore', 0.5))
    hw = EmulatedStage(preset='spyder', initial_position=float(r[0]))
    RealtimeRunner(rc, hw, r, u_ff, noise, engine='numba', n_ticks=r.size,
                   clock=SimulatedClock()).run()


#: ``(what, function)``, in the order :func:`precompile` runs them.
STEPS = (('runtime controllers', _controllers),
         ('offline closed loops', _closed_loops),
         ('stage emulator', _stage),
         ('real-time loop', _realtime_loop))


def precompile(progress=None) -> list[tuple[str, float]]:
    """
    Compile (or load from the cache) every kernel; return ``[(step, seconds), ...]``.

    Parameters
    ----------
    progress : callable, optional
        Called with one line of text as each step ends.

    Returns
    -------
    list of (str, float)
        Each step and its wall time; empty when numba is not installed (the
        pure-Python kernels need no compilation).

    """
    from cglp_core._jit import numba_available
    if not numba_available():
        return []
    done = []
    for i, (what, step) in enumerate(STEPS, 1):
        t0 = time.perf_counter()
        step()
        done.append((what, time.perf_counter() - t0))
        if progress is not None:
            progress(f'[{i}/{len(STEPS)}] {what}: {done[-1][1]:.1f} s')
    return done
