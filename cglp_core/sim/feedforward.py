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
Model-based feedforward for the stage (SPEC section 5).

Two forms of the same idea, "apply the command the model needs to follow the
reference":

* :func:`inverse_model_feedforward` filters the sampled reference position
  through ``F(s) = G(s)^-1 (w / (s + w))^3``: the inverse plant made strictly
  proper by a third-order low-pass at ``lowpass_hz`` (1 kHz by default),
  discretized at ``fs``.  It needs only the position reference.
* :func:`analytic_feedforward` uses the trajectory's exact derivatives: for
  ``G = b / (a_n s^n + ... + a_0)`` (here ``175.9 acc + 7738 vel + 1.361e6 pos``
  over 1.429e8, in um, i.e. ``(m a + c v + k x) / b`` with ``b = 142.9`` in SI)
  ``u = (a_n x^(n) + ... + a_0 x) / b``.

They differ by the low-pass: about its group delay ``3 / w`` (0.48 ms at
1 kHz) times the command's rate of change.

The low-pass is three coincident real poles rather than a Butterworth: it has
no overshoot, so it adds no ringing to the command when jerk switches, and it
is the filter the SPEC names.  The discretization is the first-order
(triangle) hold, exact for a reference linear between samples: a smooth
reference is reproduced to O(Ts^2), without the half-sample delay that a
zero-order-hold discretization adds.
"""
from __future__ import annotations

import math

from cglp_core.errors import ParameterError
from cglp_core.model.plant import stage_model
import control
import numpy as np
import scipy.signal

__all__ = ['inverse_model_feedforward', 'analytic_feedforward', 'feedforward_filter']


def _plant_polys(plant):
    if plant is None:
        plant = stage_model()
    if not isinstance(plant, control.TransferFunction):
        raise ParameterError(
            f'plant must be a control.TransferFunction, got {type(plant).__name__}')
    if plant.ninputs != 1 or plant.noutputs != 1:
        raise ParameterError('plant must be single-input single-output')
    if not plant.isctime(strict=True):
        raise ParameterError('plant must be a continuous-time transfer function (dt = 0)')
    num = np.trim_zeros(np.atleast_1d(np.asarray(plant.num[0][0], dtype=float)), 'f')
    den = np.trim_zeros(np.atleast_1d(np.asarray(plant.den[0][0], dtype=float)), 'f')
    if num.size == 0 or not np.all(np.isfinite(num)) or not np.all(np.isfinite(den)):
        raise ParameterError('plant must have a finite, non-zero numerator and denominator')
    return plant, num, den


def feedforward_filter(fs: float, plant=None,
                       lowpass_hz: float = 1000.0) -> control.TransferFunction:
    """
    Build the discrete feedforward filter ``G^-1 (w/(s+w))^3`` (m -> V) at ``fs``.

    Parameters
    ----------
    fs : float
        Sample rate (Hz), > 0.
    plant : control.TransferFunction, optional
        Continuous SISO plant in m/V, default :func:`cglp_core.model.plant.stage_model`.
        It must be minimum phase (else its inverse is unstable), have a
        non-zero static gain, and relative degree 1 or 2 so that the filter
        is strictly proper; a mass-spring-damper like the stage is the
        intended case.
    lowpass_hz : float
        Low-pass corner (Hz), in (0, fs/2).

    Returns
    -------
    control.TransferFunction
        Discrete time, ``dt = 1/fs``, first-order-hold discretization.

    Raises
    ------
    ValueError
        A parameter outside its range, named in the message.

    """
    try:
        fs = float(fs)
    except (TypeError, ValueError):
        fs = math.nan
    if not math.isfinite(fs) or fs <= 0.0:
        raise ParameterError(f'fs must be a finite number > 0 (Hz), got {fs!r}')
    try:
        f_lp = float(lowpass_hz)
    except (TypeError, ValueError):
        f_lp = math.nan
    if not math.isfinite(f_lp) or not 0.0 < f_lp < fs / 2:
        raise ParameterError(
            f'lowpass_hz must be in (0, fs/2 = {fs / 2:g}) Hz, got {lowpass_hz!r}')
    plant, num, den = _plant_polys(plant)
    rel_degree = den.size - num.size
    if rel_degree not in (1, 2):
        raise ParameterError(f'plant must have relative degree 1 or 2 for a strictly proper '
                             f'inverse with a third-order low-pass, got {rel_degree}')
    zeros = np.roots(num) if num.size > 1 else np.array([])
    if np.any(zeros.real >= 0.0):
        raise ParameterError('plant must be minimum phase (all zeros in the open left '
                             'half-plane): its inverse would be unstable')
    if den[-1] == 0.0 or num[-1] == 0.0:
        raise ParameterError('plant must have a finite non-zero static gain')
    w = 2.0 * math.pi * f_lp
    lp_den = np.poly([-w, -w, -w])
    F = control.tf(den * w ** 3, np.polymul(num, lp_den))
    return control.sample_system(F, 1.0 / fs, method='foh')


def inverse_model_feedforward(reference, fs: float, plant=None,
                              lowpass_hz: float = 1000.0) -> np.ndarray:
    """
    Feedforward command (V) from a sampled position reference (m).

    The filter :func:`feedforward_filter` starts in steady state for the first
    reference value, so a reference that starts at rest anywhere (for example
    -0.5 mm) gives the holding command from the first sample on, with no
    start-up transient.

    Parameters
    ----------
    reference : array_like
        Reference position samples (m), finite, one-dimensional.
    fs : float
        Sample rate (Hz).
    plant : control.TransferFunction, optional
        See :func:`feedforward_filter`.
    lowpass_hz : float
        Low-pass corner (Hz), default 1000.

    Returns
    -------
    ndarray
        Command in volts, same length as ``reference``.

    """
    r = np.asarray(reference, dtype=float)
    if r.ndim != 1 or r.size == 0 or not np.all(np.isfinite(r)):
        raise ParameterError('reference must be a non-empty one-dimensional array of finite '
                             'positions (m)')
    Fd = feedforward_filter(fs, plant, lowpass_hz)
    b = np.asarray(Fd.num[0][0], dtype=float)
    a = np.asarray(Fd.den[0][0], dtype=float)
    zi = scipy.signal.lfilter_zi(b, a) * r[0]
    u, _ = scipy.signal.lfilter(b, a, r, zi=zi)
    return u


def analytic_feedforward(traj, plant=None) -> np.ndarray:
    """
    Feedforward command (V) from a trajectory's derivatives.

    ``u = (a_n x^(n) + ... + a_1 x' + a_0 x) / b`` for a plant
    ``b / (a_n s^n + ... + a_0)`` with constant numerator and ``n <= 4``
    (position to snap are available); for the stage model this is
    ``(175.9 acc + 7738 vel + 1.361e6 pos) / 142.9`` in SI units.

    Parameters
    ----------
    traj : Trajectory
        From :mod:`cglp_core.sim.trajectory` (anything with ``pos``, ``vel``,
        ``acc``, ``jerk``, ``snap`` arrays).
    plant : control.TransferFunction, optional
        Continuous plant in m/V, default :func:`cglp_core.model.plant.stage_model`.

    Returns
    -------
    ndarray
        Command in volts, one per sample of ``traj``.

    """
    _, num, den = _plant_polys(plant)
    if num.size != 1:
        raise ParameterError('plant must have a constant numerator for the analytic feedforward')
    if den.size > 5:
        raise ParameterError(f'plant denominator must have degree <= 4 (derivatives up to snap), '
                             f'got {den.size - 1}')
    derivs = [traj.pos, traj.vel, traj.acc, traj.jerk, traj.snap]
    u = np.zeros(np.shape(traj.pos))
    for order, coef in enumerate(den[::-1]):
        u = u + coef * np.asarray(derivs[order], dtype=float)
    return u / num[0]
