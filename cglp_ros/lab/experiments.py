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
The offline experiments of SPEC section 5 on the stage emulator.

Above both :mod:`cglp_core` (controllers, simulator, experiment signals) and
:mod:`stage_sim` (the emulator), since it needs both: the configuration and
the signals are :class:`cglp_core.sim.experiment.ExperimentConfig` and
:func:`~cglp_core.sim.experiment.experiment_signals`; this module builds the
emulated stage of ``config.stage`` and runs the sampled loop through the
compiled kernels, deterministic for a seed.
"""
from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
import dataclasses
import os

from cglp_core.errors import ParameterError
from cglp_core.sim.experiment import experiment_signals, ExperimentConfig
from cglp_core.sim.simulate import SimResult, simulate
from stage_sim import presets

__all__ = ['amplifier_limit', 'command_limits', 'make_plant', 'run_experiment', 'run_sweep']


def amplifier_limit(config: ExperimentConfig) -> float:
    """
    Return the stage's amplifier limit, V.

    ``config.saturation`` or the preset's (inf = none).
    """
    if config.saturation is not None:
        return float(config.saturation)
    return presets.amplifier_limit(config.stage)


def command_limits(config: ExperimentConfig) -> tuple[float, float]:
    """``(u_min, u_max)`` of the controller: as configured, else the amplifier's."""
    limit = amplifier_limit(config)
    lo = -limit if config.u_min is None else float(config.u_min)
    hi = limit if config.u_max is None else float(config.u_max)
    return lo, hi


def make_plant(config: ExperimentConfig):
    """
    Build the stage emulator of ``config.stage`` at ``config.fs``.

    The config's ``saturation`` is applied.
    """
    from stage_sim.physics import make_stage
    overrides = {} if config.saturation is None else {'saturation': float(config.saturation)}
    return make_stage(config.stage, config.fs, **overrides)


def run_experiment(design, config: ExperimentConfig, plant=None) -> SimResult:
    """
    Run one experiment for a :class:`~cglp_core.design.Design`.

    ``plant`` replaces the emulator of ``config.stage`` (e.g. a variant of it
    in a robustness set, :mod:`cglp_ros.lab.tune`); the command limits still
    follow ``config``.

    Returns
    -------
    SimResult
        ``e_rms_nm``, ``e_max_nm`` (NaN if diverged), ``diverged``,
        ``diverged_at`` (s), ``samples``, ``t``, ``e``, ``u``, ``y``, ...;
        ``info`` holds the design summary and the config.

    """
    from cglp_core.runtime.controller import RuntimeController
    if not isinstance(config, ExperimentConfig):
        raise ParameterError(f'config must be an ExperimentConfig, got {type(config).__name__}')
    r, u_ff, noise = experiment_signals(config)
    rc = RuntimeController(design, fs=config.fs, method=config.method, prewarp=config.prewarp,
                           u_min=command_limits(config)[0], u_max=command_limits(config)[1],
                           anti_windup=config.anti_windup, backend=config.backend,
                           reset_band=config.reset_band,
                           reset_min_interval=config.reset_min_interval,
                           reset_filter_hz=config.reset_filter_hz)
    result = simulate(rc, r, u_ff, noise, plant=make_plant(config) if plant is None else plant,
                      y0=float(r[0]),
                      divergence=config.divergence(), skip_s=config.skip_s)
    result.info.update(design=design.to_dict(), test=config.test, stage=config.stage,
                       seed=config.seed)
    return result


def _run_one(args):
    design, config = args
    return run_experiment(design, config)


def _run_portable(args):
    """
    Run one case as a process-pool worker.

    The controller is rebuilt from the design numbers (python-control systems
    do not pickle).
    """
    design, config = args
    return run_experiment(dataclasses.replace(design, controller=design.rebuild()), config)


def run_sweep(designs, config: ExperimentConfig, workers: int | None = None) -> list:
    """
    Run ``config`` for every design, in parallel; results in the order of ``designs``.

    With numba the compiled loops release the GIL, so a thread pool runs the
    cases on all cores without process start-up or pickling; without numba a
    process pool is used instead.

    Parameters
    ----------
    designs : sequence of Design
        The controllers to run.
    config : ExperimentConfig
        The experiment every design runs.
    workers : int, optional
        Parallel workers (default: the number of CPUs, at most ``len(designs)``).

    """
    from cglp_core._jit import numba_available
    designs = list(designs)
    if workers is not None and (isinstance(workers, bool) or int(workers) != workers
                                or workers < 1):
        raise ParameterError(f'workers must be an integer >= 1, got {workers!r}')
    if not designs:
        return []
    n = min(len(designs), int(workers or os.cpu_count() or 1))
    jobs = [(d, config) for d in designs]
    if n == 1:
        return [_run_one(j) for j in jobs]
    if config.backend != 'python' and numba_available():
        # compile (or load) the kernels once before the threads start
        run_experiment(designs[0], dataclasses.replace(config, duration=2.0 / config.fs,
                                                       skip_s=0.0))
        with ThreadPoolExecutor(n) as pool:
            return list(pool.map(_run_one, jobs))
    portable = [(dataclasses.replace(d, controller=None), config) for d in designs]
    with ProcessPoolExecutor(n) as pool:
        return list(pool.map(_run_portable, portable))
