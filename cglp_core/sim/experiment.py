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
The two experiments of SPEC section 5, offline, deterministic for a seed.

``precision``
    Zero reference, no feedforward; uniform noise in
    ``[-noise_amplitude, +noise_amplitude]`` (default 5 um) is added to the
    fed-back position (:func:`cglp_core.sim.simulate.measurement_noise` with
    ``seed``).  Reported: RMS and max of ``e = r - y`` (y without the noise),
    in nm.
``tracking``
    The fourth-order (snap-limited) triangle of ``amplitude_pp`` (default
    1 mm) peak-to-peak (:func:`cglp_core.sim.trajectory.triangle`, repeated to
    fill ``duration``) with the inverse-model feedforward
    (:func:`cglp_core.sim.feedforward.inverse_model_feedforward`); no injected
    noise.  The stage starts at rest at the trajectory's first position
    (``-amplitude_pp/2``) and the feedforward starts with its holding command.

The plant is the stage emulator preset named ``stage``; running an
experiment needs the emulator, so :func:`cglp_ros.lab.experiments.run_experiment`
(above both this library and :mod:`stage_sim`) does it.  This module holds the
configuration and :func:`experiment_signals`, exactly the arrays the ROS
trajectory and controller nodes publish and use, so a lockstep ROS run
reproduces the offline one.  Metrics skip the first ``skip_s`` seconds
(:mod:`cglp_core.sim.metrics`).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

from cglp_core.errors import ParameterError
from cglp_core.runtime.controller import check_reset_variant
from cglp_core.runtime.divergence import DivergenceMonitor, U_LIMIT_DEFAULT
from cglp_core.sim.metrics import DEFAULT_SKIP_S
from cglp_core.sim.simulate import measurement_noise
from cglp_core.validation import in_range
import numpy as np

__all__ = ['TESTS', 'ExperimentConfig', 'experiment_signals']

#: The two experiments of SPEC section 5, in the paper's order.
TESTS = ('tracking', 'precision')


def _number(value, name, lo, hi, lo_open=False, unit=''):
    return in_range(value, name, lo, hi, lo_open=lo_open, unit=unit)


@dataclass(frozen=True)
class ExperimentConfig:
    """
    One offline (or lockstep ROS) experiment.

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
        Passed to :class:`~cglp_core.runtime.controller.RuntimeController`.
    e_limit, u_limit, hold_samples
        Divergence limits (:class:`~cglp_core.runtime.divergence.DivergenceMonitor`).
    reset_band, reset_min_interval, reset_filter_hz
        The controller's reset variant, m, s and Hz (0: off;
        :mod:`cglp_core.runtime.controller`, "Reset variants").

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
    reset_band: float = 0.0
    reset_min_interval: float = 0.0
    reset_filter_hz: float = 0.0

    def __post_init__(self):
        if self.test not in TESTS:
            raise ParameterError(f"test must be 'precision' or 'tracking', got {self.test!r}")
        _number(self.duration, 'duration', 0.0, 3600.0, lo_open=True, unit=' s')
        _number(self.fs, 'fs', 0.0, 1e6, lo_open=True, unit=' Hz')
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                or self.seed < 0:
            raise ParameterError(f'seed must be an integer >= 0, got {self.seed!r}')
        _number(self.noise_amplitude, 'noise_amplitude', 0.0, 1e-3, unit=' m')
        _number(self.amplitude_pp, 'amplitude_pp', 0.0, 0.1, lo_open=True, unit=' m')
        if self.period is not None:
            _number(self.period, 'period', 0.0, 1e4, lo_open=True, unit=' s')
        if self.samples < 2:
            raise ParameterError(f'duration * fs must give at least 2 samples, got {self.samples}')
        if self.saturation is not None and self.saturation != math.inf:
            _number(self.saturation, 'saturation', 0.0, math.inf, lo_open=True, unit=' V')
        for name in ('u_min', 'u_max'):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(
                    value, (int, float, np.floating)) or math.isnan(value)):
                raise ParameterError(f'{name} must be a number of volts (or None for the '
                                     f"stage's amplifier limit), got {value!r}")
        if self.u_min is not None and self.u_max is not None and not self.u_min < self.u_max:
            raise ParameterError(f'u_min must be below u_max, got u_min = {self.u_min!r}, '
                                 f'u_max = {self.u_max!r}')
        check_reset_variant(self.reset_band, self.reset_min_interval, self.reset_filter_hz,
                            self.fs)
        skip = _number(self.skip_s, 'skip_s', 0.0, math.inf, unit=' s')
        if round(skip * self.fs) >= self.samples:
            raise ParameterError(f'skip_s must lie in [0, duration = {self.duration:g}) s, '
                                 f'got {self.skip_s!r}')

    @property
    def samples(self) -> int:
        """``round(duration fs)``."""
        return int(round(float(self.duration) * float(self.fs)))

    def divergence(self) -> DivergenceMonitor:
        return DivergenceMonitor(self.e_limit, self.u_limit, self.hold_samples, fs=self.fs)


def _tracking_reference(config: ExperimentConfig) -> np.ndarray:
    from cglp_core.sim.trajectory import triangle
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
    """
    ``(r, u_ff, noise)``: reference (m), feedforward (V), injected noise (m).

    The exact arrays of the experiment, one entry per sample
    (``config.samples``).  Precision: ``r = u_ff = 0`` and
    ``noise = measurement_noise(N, noise_amplitude, seed)``; tracking: the
    triangle, its inverse-model feedforward and ``noise = 0``.
    """
    if not isinstance(config, ExperimentConfig):
        raise ParameterError(f'config must be an ExperimentConfig, got {type(config).__name__}')
    n = config.samples
    if config.test == 'precision':
        return np.zeros(n), np.zeros(n), measurement_noise(n, config.noise_amplitude,
                                                           config.seed)
    from cglp_core.sim.feedforward import inverse_model_feedforward
    r = _tracking_reference(config)
    return r, np.ascontiguousarray(inverse_model_feedforward(r, config.fs)), np.zeros(n)
