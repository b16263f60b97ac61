"""The two experiments of SPEC section 5, offline, deterministic for a seed.

``precision``
    Zero reference, no feedforward; uniform noise in
    ``[-noise_amplitude, +noise_amplitude]`` (default 5 um) is added to the
    fed-back position (:func:`cglp_core.simulate.measurement_noise` with
    ``seed``).  Reported: RMS and max of ``e = r - y`` (y without the noise),
    in nm.
``tracking``
    The fourth-order (snap-limited) triangle of ``amplitude_pp`` (default
    1 mm) peak-to-peak (:func:`cglp_core.trajectory.triangle`, repeated to
    fill ``duration``) with the inverse-model feedforward
    (:func:`cglp_core.feedforward.inverse_model_feedforward`); no injected
    noise.  The stage starts at rest at the trajectory's first position
    (``-amplitude_pp/2``) and the feedforward starts with its holding command.

The plant is the stage emulator preset ``stage``
(:func:`stage_sim.physics.make_stage`; ``'nominal'`` is the linear model,
``'spyder'`` adds hardening, the second mode, 100 nm quantization,
saturation and end stops), stepped through its compiled kernel.
:func:`experiment_signals` gives exactly the arrays the ROS trajectory and
controller nodes publish and use, so a lockstep ROS run reproduces
:func:`run_experiment`.  Metrics skip the first ``skip_s`` seconds
(:mod:`cglp_core.metrics`).
"""
from __future__ import annotations

import dataclasses
import math
import os
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .divergence import U_LIMIT_DEFAULT, DivergenceMonitor
from .metrics import DEFAULT_SKIP_S
from .simulate import SimResult, measurement_noise, simulate
from .validation import in_range

__all__ = ['TESTS', 'ExperimentConfig', 'experiment_signals', 'make_plant', 'run_experiment',
           'run_sweep']

TESTS = ('precision', 'tracking')


def _number(value, name, lo, hi, lo_open=False, unit=''):
    return in_range(value, name, lo, hi, lo_open=lo_open, unit=unit)


@dataclass(frozen=True)
class ExperimentConfig:
    """One offline (or lockstep ROS) experiment.

    Parameters
    ----------
    test : {'precision', 'tracking'}
    duration : float
        Run length, s, (0, 3600].
    fs : float
        Sampling frequency, Hz, (0, 1e6].
    seed : int
        Seed of the injected noise (precision test), >= 0.
    noise_amplitude : float
        Precision test noise half-width, m, [0, 1e-3] (default 5 um); the
        tracking test injects none.
    stage : str
        Stage emulator preset (``'nominal'``, ``'spyder'``).
    amplitude_pp : float
        Tracking triangle peak-to-peak amplitude, m (default 1 mm).
    period : float, optional
        Triangle period, s (default: the trajectory module's bounds, 0.27 s).
    skip_s : float
        Settling window excluded from the metrics, s.
    saturation : float, optional
        Amplifier limit of the stage, V, (0, inf] (inf = none).  Default: the
        preset's (:func:`stage_sim.presets.amplifier_limit`): none on
        ``nominal``, so that it stays the linear model the DF analysis
        describes.  Set it for a saturation study.
    u_min, u_max : float, optional
        Controller command limits, V.  Default: the stage's amplifier limit
        ``-/+saturation`` (a controller saturates where its amplifier does); set
        them to override.
    method, prewarp, anti_windup, backend
        Passed to :class:`~cglp_core.runtime.RuntimeController`.
    e_limit, u_limit, hold_samples
        Divergence limits (:class:`~cglp_core.divergence.DivergenceMonitor`).
    """

    test: str
    duration: float = 2.0
    fs: float = 10e3
    seed: int = 0
    noise_amplitude: float = 5e-6
    stage: str = 'nominal'
    amplitude_pp: float = 1e-3
    period: float | None = None
    skip_s: float = DEFAULT_SKIP_S
    method: str = 'tustin'
    prewarp: bool = False
    saturation: float | None = None
    u_min: float | None = None
    u_max: float | None = None
    anti_windup: str = 'conditional'
    backend: str = 'auto'
    e_limit: float = 1e-3
    u_limit: float = U_LIMIT_DEFAULT
    hold_samples: int = 100

    def __post_init__(self):
        if self.test not in TESTS:
            raise ValueError(f"test must be 'precision' or 'tracking', got {self.test!r}")
        _number(self.duration, 'duration', 0.0, 3600.0, lo_open=True, unit=' s')
        _number(self.fs, 'fs', 0.0, 1e6, lo_open=True, unit=' Hz')
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                or self.seed < 0:
            raise ValueError(f'seed must be an integer >= 0, got {self.seed!r}')
        _number(self.noise_amplitude, 'noise_amplitude', 0.0, 1e-3, unit=' m')
        _number(self.amplitude_pp, 'amplitude_pp', 0.0, 0.1, lo_open=True, unit=' m')
        if self.period is not None:
            _number(self.period, 'period', 0.0, 1e4, lo_open=True, unit=' s')
        if self.samples < 2:
            raise ValueError(f'duration * fs must give at least 2 samples, got {self.samples}')
        if self.saturation is not None and self.saturation != math.inf:
            _number(self.saturation, 'saturation', 0.0, math.inf, lo_open=True, unit=' V')
        for name in ('u_min', 'u_max'):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(
                    value, (int, float, np.floating)) or math.isnan(value)):
                raise ValueError(f'{name} must be a number of volts (or None for the '
                                 f"stage's amplifier limit), got {value!r}")
        lo, hi = self.command_limits
        if not lo < hi:
            raise ValueError(f'u_min must be below u_max, got u_min = {lo!r}, u_max = {hi!r}')
        skip = _number(self.skip_s, 'skip_s', 0.0, math.inf, unit=' s')
        if round(skip * self.fs) >= self.samples:
            raise ValueError(f'skip_s must lie in [0, duration = {self.duration:g}) s, '
                             f'got {self.skip_s!r}')

    @property
    def amplifier_limit(self) -> float:
        """The stage's amplifier limit, V (``saturation`` or the preset's; inf = none)."""
        if self.saturation is not None:
            return float(self.saturation)
        from stage_sim.presets import amplifier_limit
        return amplifier_limit(self.stage)

    @property
    def command_limits(self) -> tuple[float, float]:
        """``(u_min, u_max)`` of the controller: as given, else the amplifier's."""
        limit = self.amplifier_limit
        lo = -limit if self.u_min is None else float(self.u_min)
        hi = limit if self.u_max is None else float(self.u_max)
        return lo, hi

    @property
    def samples(self) -> int:
        """``round(duration fs)``."""
        return int(round(float(self.duration) * float(self.fs)))

    def divergence(self) -> DivergenceMonitor:
        return DivergenceMonitor(self.e_limit, self.u_limit, self.hold_samples, fs=self.fs)


def _tracking_reference(config: ExperimentConfig) -> np.ndarray:
    from .trajectory import triangle
    n = config.samples
    one = triangle(config.amplitude_pp, period=config.period, fs=config.fs)
    per = len(one)
    periods = max(1, -(-n // per))
    traj = one if periods == 1 else triangle(config.amplitude_pp, period=config.period,
                                             periods=periods, fs=config.fs)
    pos = np.asarray(traj.pos, dtype=float)
    if pos.size < n:  # pad with the final rest position
        pos = np.concatenate([pos, np.full(n - pos.size, pos[-1])])
    return np.ascontiguousarray(pos[:n])


def experiment_signals(config: ExperimentConfig):
    """``(r, u_ff, noise)``: reference (m), feedforward (V), injected noise (m).

    The exact arrays of the experiment, one entry per sample
    (``config.samples``).  Precision: ``r = u_ff = 0`` and
    ``noise = measurement_noise(N, noise_amplitude, seed)``; tracking: the
    triangle, its inverse-model feedforward and ``noise = 0``.
    """
    if not isinstance(config, ExperimentConfig):
        raise ValueError(f'config must be an ExperimentConfig, got {type(config).__name__}')
    n = config.samples
    if config.test == 'precision':
        return np.zeros(n), np.zeros(n), measurement_noise(n, config.noise_amplitude,
                                                           config.seed)
    from .feedforward import inverse_model_feedforward
    r = _tracking_reference(config)
    return r, np.ascontiguousarray(inverse_model_feedforward(r, config.fs)), np.zeros(n)


def make_plant(config: ExperimentConfig):
    """The stage emulator of ``config.stage`` at ``config.fs`` (its ``saturation`` applied)."""
    from stage_sim.physics import make_stage
    overrides = {} if config.saturation is None else {'saturation': float(config.saturation)}
    return make_stage(config.stage, config.fs, **overrides)


def run_experiment(design, config: ExperimentConfig) -> SimResult:
    """Run one experiment for a :class:`~cglp_core.design.Design`.

    Returns
    -------
    SimResult
        ``e_rms_nm``, ``e_max_nm`` (NaN if diverged), ``diverged``,
        ``diverged_at`` (s), ``samples``, ``t``, ``e``, ``u``, ``y``, ...;
        ``info`` holds the design summary and the config.
    """
    from .runtime import RuntimeController
    if not isinstance(config, ExperimentConfig):
        raise ValueError(f'config must be an ExperimentConfig, got {type(config).__name__}')
    r, u_ff, noise = experiment_signals(config)
    rc = RuntimeController(design, fs=config.fs, method=config.method, prewarp=config.prewarp,
                           u_min=config.command_limits[0], u_max=config.command_limits[1],
                           anti_windup=config.anti_windup, backend=config.backend)
    result = simulate(rc, r, u_ff, noise, plant=make_plant(config), y0=float(r[0]),
                      divergence=config.divergence(), skip_s=config.skip_s)
    result.info.update(design=design.to_dict(), test=config.test, stage=config.stage,
                       seed=config.seed)
    return result


def _run_one(args):
    design, config = args
    return run_experiment(design, config)


def _run_portable(args):
    """Process-pool worker: the controller is rebuilt from the design numbers
    (python-control systems do not pickle)."""
    design, config = args
    return run_experiment(dataclasses.replace(design, controller=design.rebuild()), config)


def run_sweep(designs, config: ExperimentConfig, workers: int | None = None) -> list:
    """Run ``config`` for every design, in parallel; results in the order of ``designs``.

    With numba the compiled loops release the GIL, so a thread pool runs the
    cases on all cores without process start-up or pickling; without numba a
    process pool is used instead.

    Parameters
    ----------
    designs : sequence of Design
    config : ExperimentConfig
    workers : int, optional
        Parallel workers (default: the number of CPUs, at most ``len(designs)``).
    """
    from ._jit import numba_available
    designs = list(designs)
    if workers is not None and (isinstance(workers, bool) or int(workers) != workers
                                or workers < 1):
        raise ValueError(f'workers must be an integer >= 1, got {workers!r}')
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
