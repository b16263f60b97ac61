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
Sinusoidal-input describing function (DF) and higher-order harmonics (HOSIDF).

For ``e = sin(w t)`` the steady-state output of a reset system (SPEC section 2)
has the first harmonic::

    G(jw) = C (jwI - A)^-1 (I + j Theta(w)) B + D
    Theta = (2/pi) (I + E) (I + A_rho E)^-1 (I - A_rho) ((A/w)^2 + I)^-1,
    E     = expm(pi A / w)

and, for odd ``n >= 3``, ``H_n(w) = C (j n w I - A)^-1 j Theta(w) B``; even
harmonics vanish.  All functions are vectorised over frequency.

With a shaping filter ``C_s`` in the reset-trigger path (the element resets
when ``C_s e`` crosses zero, SPEC section 9) only the filter's phase at the
input frequency enters, ``phi = -angle C_s(jw)``.  With
``Lambda = w^2 I + A^2``, ``Delta = I + E``, ``Delta_rho = I + A_rho E``::

    Z0      = (w cos(phi) I + A sin(phi)) Lambda^-1 B
    K       = Delta (I - Delta_rho^-1 A_rho Delta) Z0
    Theta_n = (-2 j w / pi) exp(-j n phi) K
    H_1     = C (A - j w I)^-1 Theta_1 + C (jw I - A)^-1 B + D
    H_n     = C (A - j n w I)^-1 Theta_n                 (odd n >= 3)

(:func:`shaped_harmonics`); at ``phi = 0`` these are the harmonics above.
"""
from __future__ import annotations

from cglp_core.errors import ParameterError
from cglp_core.model.reset_system import ResetController, ResetSystem
import numpy as np

__all__ = ['theta', 'describing_function', 'hosidf', 'harmonics', 'shaped_harmonics',
           'frequency_response']


def _expm_stack(M: np.ndarray) -> np.ndarray:
    """
    ``expm`` of a stack of matrices; closed form for 1x1 and 2x2.

    Reset elements have one or two states, and the stacked Pade expm costs
    most of a DF evaluation; the Cayley-Hamilton form is exact and ~10x faster.
    """
    n = M.shape[-1]
    if n == 1:
        return np.exp(M)
    if n != 2:
        # imported here: the recorder and trajectory nodes reach this module through
        # the parameter table's constants and never evaluate a DF
        from scipy.linalg import expm
        return expm(M)
    half_trace = 0.5 * (M[:, 0, 0] + M[:, 1, 1])
    det = M[:, 0, 0] * M[:, 1, 1] - M[:, 0, 1] * M[:, 1, 0]
    d = np.sqrt((half_trace ** 2 - det).astype(complex))
    # exp(tr/2) cosh(d) and exp(tr/2) sinh(d)/d from exp(tr/2 +- d), so that a
    # large d (stiff, low frequency) neither overflows cosh nor multiplies 0*inf.
    plus, minus = np.exp(half_trace + d), np.exp(half_trace - d)
    cosh_part = 0.5 * (plus + minus)
    small = np.abs(d) < 1e-6
    d_safe = np.where(small, 1.0, d)
    # Near d = 0 (repeated eigenvalues, e.g. beta = 1) use the series of sinh(d)/d.
    sinhc_part = np.where(small, np.exp(half_trace) * (1.0 + d ** 2 / 6.0),
                          0.5 * (plus - minus) / d_safe)
    shifted = M - half_trace[:, None, None] * np.eye(2)
    out = cosh_part[:, None, None] * np.eye(2) + sinhc_part[:, None, None] * shifted
    return out.real


def _frequencies(w) -> np.ndarray:
    w = np.atleast_1d(np.asarray(w, dtype=float))
    if w.ndim != 1 or not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise ParameterError('w must be finite frequencies > 0 rad/s')
    return w


def theta(sys: ResetSystem, w) -> np.ndarray:
    """Return the ``Theta(w)`` matrices of SPEC section 2, shape ``(len(w), n, n)``."""
    w = _frequencies(w)
    n = sys.n_states
    eye = np.eye(n)
    rho = sys.A_rho
    Aw = sys.A[None, :, :] / w[:, None, None]
    E = _expm_stack(np.pi * Aw)
    first = (eye + E) @ np.linalg.inv(eye + rho @ E)
    last = np.linalg.inv(Aw @ Aw + eye)
    return (2.0 / np.pi) * first @ (eye - rho) @ last


def _reset_part(sys):
    """Split a system into (reset element, linear tail response function)."""
    if isinstance(sys, ResetController):
        return sys.reset_element, sys.linear_tail_response
    if isinstance(sys, ResetSystem):
        return sys, None
    raise ParameterError(f'expected a ResetSystem or ResetController, got {type(sys).__name__}')


def _harmonic(reset: ResetSystem, w: np.ndarray, n: int, th: np.ndarray) -> np.ndarray:
    size = reset.n_states
    eye = np.eye(size)
    if n == 1:
        mid = (eye + 1j * th) @ reset.B
    else:
        mid = 1j * th @ reset.B
    x = np.linalg.solve(1j * n * w[:, None, None] * eye - reset.A, mid)
    out = (reset.C @ x)[:, 0, 0]
    if n == 1:
        out = out + reset.D[0, 0]
    return out


def hosidf(sys, w, n: int = 1) -> np.ndarray:
    """
    Return the ``n``-th harmonic of the steady-state response to ``sin(w t)``.

    Parameters
    ----------
    sys : ResetSystem or ResetController
        For a controller the linear tail multiplies each harmonic at its own
        frequency ``n w``.
    w : array_like
        Input frequencies in rad/s (> 0).
    n : int
        Harmonic number (>= 1). ``n = 1`` is the describing function; even
        harmonics are identically zero.

    Returns
    -------
    ndarray of complex
        The harmonic's complex gain (output amplitude and phase relative to
        the input sine), one per frequency.

    """
    return harmonics(sys, w, (n,))[n]


def harmonics(sys, w, ns=(1, 3, 5)) -> dict[int, np.ndarray]:
    """
    Several harmonics at once, sharing one ``Theta(w)`` evaluation.

    Returns a dict ``{n: complex array}``; see :func:`hosidf`.
    """
    orders = []
    for n in ns:
        if isinstance(n, bool) or int(n) != n or n < 1:
            raise ParameterError(f'harmonic n must be an integer >= 1, got {n}')
        orders.append(int(n))
    w = _frequencies(w)
    reset, tail = _reset_part(sys)
    th = theta(reset, w) if any(n % 2 for n in orders) else None
    out = {}
    for n in orders:
        if n % 2 == 0:
            out[n] = np.zeros(w.shape, dtype=complex)
            continue
        h = _harmonic(reset, w, n, th)
        if tail is not None:
            h = h * tail(n * w)
        out[n] = h
    return out


def _shaped_kernel(reset: ResetSystem, w: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """``K(w)`` of the shaping-filter HOSIDF (module notes), shape ``(len(w), n, 1)``."""
    size = reset.n_states
    eye = np.eye(size)
    A = reset.A
    E = _expm_stack(np.pi * A[None, :, :] / w[:, None, None])
    delta = eye + E
    delta_rho = eye + reset.A_rho @ E
    lam = w[:, None, None] ** 2 * eye + A @ A
    z0 = (w[:, None, None] * np.cos(phi)[:, None, None] * eye
          + np.sin(phi)[:, None, None] * A) @ np.linalg.solve(lam, reset.B)
    inner = eye - np.linalg.solve(delta_rho, reset.A_rho @ delta)
    return delta @ inner @ z0


def shaped_harmonics(sys, w, ns=(1, 3, 5), trigger_phase=None) -> dict[int, np.ndarray]:
    """
    Harmonics of a reset element whose resets follow a shaped copy of its input.

    Parameters
    ----------
    sys : ResetSystem or ResetController
        As :func:`harmonics`; the linear tail multiplies each harmonic at ``n w``.
    w : array_like
        Input frequencies, rad/s (> 0).
    ns : sequence of int
        Harmonic numbers (>= 1).
    trigger_phase : array_like or None
        ``angle C_s(jw)`` of the trigger filter at ``w``, rad (``phi`` is its
        negative).  None or all zeros gives :func:`harmonics` exactly.

    Returns
    -------
    dict ``{n: complex array}``

    """
    w = _frequencies(w)
    if trigger_phase is None:
        return harmonics(sys, w, ns)
    phi = -np.broadcast_to(np.asarray(trigger_phase, dtype=float), w.shape)
    if not np.all(np.isfinite(phi)):
        raise ParameterError('trigger_phase must be finite angles (rad)')
    orders = []
    for n in ns:
        if isinstance(n, bool) or int(n) != n or n < 1:
            raise ParameterError(f'harmonic n must be an integer >= 1, got {n}')
        orders.append(int(n))
    reset, tail = _reset_part(sys)
    size = reset.n_states
    eye = np.eye(size)
    kernel = _shaped_kernel(reset, w, phi)
    out = {}
    for n in orders:
        if n % 2 == 0:
            out[n] = np.zeros(w.shape, dtype=complex)
            continue
        theta_n = (-2j * w / np.pi * np.exp(-1j * n * phi))[:, None, None] * kernel
        x = np.linalg.solve(reset.A - 1j * n * w[:, None, None] * eye, theta_n)
        h = (reset.C @ x)[:, 0, 0]
        if n == 1:
            h = h + reset.linear_response(w)
        if tail is not None:
            h = h * tail(n * w)
        out[n] = h
    return out


def describing_function(sys, w) -> np.ndarray:
    """First-harmonic describing function, ``hosidf(sys, w, 1)``."""
    return hosidf(sys, w, 1)


def frequency_response(sys, w, n: int = 1):
    """
    Return the ``n``-th harmonic as a :class:`control.FrequencyResponseData`.

    The result plots and analyses with python-control (``control.bode_plot``,
    ``control.stability_margins`` for the DF of an open loop, ...).
    """
    import control
    w = _frequencies(w)
    name = getattr(sys, 'name', 'reset')
    return control.frd(hosidf(sys, w, n), w, name=f'{name} H{n}' if n > 1 else f'{name} DF')
