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
Closed-loop higher-order harmonics of a reset loop: the pseudo-sensitivity (SPEC section 6).

For the series loop ``r -> e -> R -> C_L -> P -> y``, ``e = r - y``, with
``R`` the reset element fed by the error and ``C_L`` the linear rest of the
controller, and ``H_n`` the HOSIDF of ``R``
(:mod:`cglp_core.model.describing_function`), Saikumar, Heinen & HosseinNia (CEP
2021) give, for ``r = |r| sin(w t)`` in periodic steady state::

    L_n(w)  = H_n(w) C_L(j n w) P(j n w)
    S_bl(s) = 1 / (1 + R_bl(s) C_L(s) P(s))                 R_bl: R with A_rho = I
    S_1(w)  = 1 / (1 + L_1(w))
    S_n(w)  = -L_n(w) S_bl(j n w) |S_1(w)| exp(j n angle S_1(w))     odd n >= 3
    e(t)/|r| = sum over odd n of |S_n| sin(n w t + angle S_n)
    S_inf(w) = max over one period of |e(t)| / |r|
    sigma_2  = (sqrt(sum_n |S_n|^2) - |S_1|) / |S_1|

The derivation assumes exactly two resets per period, at the zero crossings
of the first harmonic of ``e``; :mod:`cglp_ros.lab.predict_validate` checks that
against the sampled time-domain loop.  At ``gamma = 1`` (no reset)
``Theta = 0``, so ``S_1`` is the linear sensitivity ``1/(1 + L)`` and every
``S_n`` with ``n >= 3`` vanishes.

Plants
------
Every plant evaluation goes through :func:`plant_frequency_response`, so any
of these work:

* an LTI model: ``control.TransferFunction`` / ``control.StateSpace``, a
  ``scipy.signal`` LTI object, or a ``(num, den)`` tuple of polynomial
  coefficients in ``s``;
* frequency-response data: ``control.FrequencyResponseData`` (evaluated with
  its ``eval(omega)``; it must cover every harmonic frequency ``n w`` asked
  for, or interpolate, e.g. ``control.frd(..., smooth=True)``), any other
  object with an ``eval(omega)`` method taking rad/s, or a plain callable
  taking ``s = j w`` (the python-control ``__call__`` convention).

The stability of the base linear loop is checked exactly (closed-loop
eigenvalues) for an LTI plant; for frequency-response data it is checked with
the Nyquist criterion on a dense grid under the assumption that the plant is
open-loop stable (:func:`base_loop_is_stable`).
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import numbers

from cglp_core.analysis.loop import plant_response
from cglp_core.errors import DesignError, InputError, ParameterError
from cglp_core.model.describing_function import shaped_harmonics
from cglp_core.model.reset_system import as_state_space, ResetController, ResetSystem
import numpy as np

__all__ = ['PseudoSensitivity', 'pseudo_sensitivity', 'plant_frequency_response',
           'base_loop_is_stable', 'error_waveform', 'peak_of_odd_series', 'as_reset_controller',
           'DEFAULT_RTOL', 'START_HARMONICS', 'MAX_HARMONICS']

#: S_inf must change by less than this fraction when the harmonic count doubles.
DEFAULT_RTOL = 1e-3
#: Odd harmonics in the first evaluation (n = 1, 3, ..., 15).
START_HARMONICS = 8
#: Upper bound on the number of odd harmonics (n up to 8191).
MAX_HARMONICS = 4096


def as_reset_controller(controller) -> ResetController:
    """
    Build a :class:`ResetController` from a controller, a bare reset element or a Design.

    Parameters
    ----------
    controller : ResetController, ResetSystem or cglp_core.design.Design
        A bare :class:`ResetSystem` is a controller with no linear tail.

    Raises
    ------
    ValueError
        For anything else.

    """
    if isinstance(controller, ResetController):
        return controller
    if isinstance(controller, ResetSystem):
        return ResetController(controller, (), name=controller.name)
    inner = getattr(controller, 'controller', None)
    if isinstance(inner, ResetController):
        return inner
    raise ParameterError(f'controller must be a ResetController, a ResetSystem or a Design, '
                         f'got {type(controller).__name__}')


def _is_lti_model(plant) -> bool:
    import control
    if isinstance(plant, control.FrequencyResponseData):
        return False
    if isinstance(plant, (control.StateSpace, control.TransferFunction)):
        return True
    if isinstance(plant, tuple) and len(plant) == 2:
        return True
    return hasattr(plant, 'to_ss') and not callable(getattr(plant, 'eval', None))


def plant_frequency_response(plant, w) -> np.ndarray:
    """
    Return the plant's complex frequency response at ``w`` rad/s.

    This is the one place a plant is evaluated.

    Parameters
    ----------
    plant : LTI model, frequency-response data or callable
        See the module notes: python-control / scipy LTI, ``(num, den)``,
        ``control.FrequencyResponseData`` or anything with ``eval(omega)``,
        or a callable of ``s = j w``.
    w : array_like
        Frequencies, rad/s (> 0).

    Returns
    -------
    ndarray of complex, the shape of ``w``.

    Raises
    ------
    ValueError
        The plant cannot be evaluated at ``w`` (e.g. FRF data that does not
        cover it), or returns non-finite values.

    """
    w = np.asarray(w, dtype=float)
    flat = w.reshape(-1)
    # one evaluation rule for every plant (FRF interpolation and asymptote included)
    response = plant_response(plant, flat)
    response = np.asarray(response, dtype=complex).reshape(-1)
    if response.size != flat.size:
        raise InputError(f'plant must be single-input single-output: {flat.size} frequencies '
                         f'gave {response.size} values')
    if not np.all(np.isfinite(response)):
        raise InputError('plant: the frequency response is not finite at some frequency '
                         '(a pole on the imaginary axis at a harmonic frequency?)')
    return response.reshape(w.shape)


def _closed_loop_poles(controller: ResetController, plant) -> np.ndarray:
    """
    Eigenvalues of the base linear loop (negative unity feedback, ``r = 0``).

    ``u = Cc xc + Dc e`` and ``e = -(Cp xp + Dp u)`` give
    ``u = (Cc xc - Dc Cp xp) / (1 + Dc Dp)``.
    """
    c = controller.base()
    p = as_state_space(plant)
    Ac, Bc, Cc, Dc = (np.asarray(m, dtype=float) for m in (c.A, c.B, c.C, c.D))
    Ap, Bp, Cp, Dp = (np.asarray(m, dtype=float) for m in (p.A, p.B, p.C, p.D))
    denom = 1.0 + float(Dc[0, 0] * Dp[0, 0])
    if abs(denom) < 1e-12:
        raise InputError('plant: the loop 1 + Dc Dp = 0 is ill-posed (algebraic loop)')
    u_x = np.hstack([-Dc @ Cp, Cc]) / denom              # u as a function of [xp; xc]
    e_x = -np.hstack([Cp, np.zeros((1, Ac.shape[0]))]) - Dp @ u_x
    A = np.block([[Ap, np.zeros((Ap.shape[0], Ac.shape[0]))],
                  [np.zeros((Ac.shape[0], Ap.shape[0])), Ac]])
    A = A + np.vstack([Bp @ u_x, Bc @ e_x])
    return np.linalg.eigvals(A)


def _wrap(angle: float) -> float:
    """Wrap an angle into (-pi, pi]."""
    return float(np.angle(np.exp(1j * angle)))


def _nyquist_is_stable(controller: ResetController, plant) -> bool:
    """
    Nyquist count for a frequency-response plant assumed open-loop stable.

    Contour: the imaginary axis indented around the controller's poles at the
    origin (its integrators, ``k`` of them).  With ``D`` the change of
    ``arg(1 + L)`` from ``w = 0+`` to ``w = inf``, the net anticlockwise phase
    of ``1 + L`` around the contour is ``2 D - k pi``; the closed loop has
    ``Z = P - (2 D - k pi) / (2 pi)`` right-half-plane poles, ``P`` the
    controller's own unstable poles.  ``D`` is tracked on a dense grid (the
    FRF data's own band when it has one); outside the grid ``1 + L`` is taken
    to be at its asymptotes, ``arg = -k pi/2`` (0 without integrators) below
    and ``arg = 0`` (``|L| -> 0``) above, and the small remainders are added.
    """
    base = controller.base()
    poles = np.linalg.eigvals(np.asarray(base.A, dtype=float))
    scale = np.abs(poles[np.abs(poles) > 0])
    w_lo = 1e-4 * (scale.min() if scale.size else 1.0)
    w_hi = 1e4 * (scale.max() if scale.size else 1.0)
    at_origin = int(np.sum(np.abs(poles) <= 1e-9 * max(1.0, w_hi)))
    unstable = int(np.sum(poles.real > 1e-9 * max(1.0, w_hi)))
    omega = getattr(plant, 'omega', None)
    if omega is not None:   # FRF data: its own band and points
        omega = np.asarray(omega, dtype=float)
        grid = np.unique(np.concatenate([omega, np.geomspace(omega.min(), omega.max(), 4000)]))
    else:
        grid = np.geomspace(w_lo, w_hi, 20000)
    one_plus_loop = 1.0 + controller.linear_response(grid) * plant_frequency_response(plant, grid)
    phase = np.unwrap(np.angle(one_plus_loop))
    below = _wrap(phase[0] + at_origin * np.pi / 2)       # from the asymptote to the grid
    above = _wrap(-phase[-1])                             # from the grid to arg = 0
    gained = below + (phase[-1] - phase[0]) + above
    z = unstable - (2.0 * gained - at_origin * np.pi) / (2.0 * np.pi)
    return bool(abs(z) < 0.5)


def base_loop_is_stable(controller, plant) -> bool:
    """
    Whether the base linear loop (every ``A_rho`` replaced by ``I``) is stable.

    Parameters
    ----------
    controller : ResetController, ResetSystem or Design
        The controller of the loop (see :func:`as_reset_controller`).
    plant : LTI model or frequency-response data
        LTI: exact closed-loop eigenvalues.  Frequency-response data or a
        callable: the Nyquist criterion, assuming the plant itself is
        open-loop stable (FRF data cannot show unstable plant poles).

    Returns
    -------
    bool

    """
    controller = as_reset_controller(controller)
    if _is_lti_model(plant):
        poles = _closed_loop_poles(controller, plant)
        return bool(np.all(poles.real < 0.0))
    return _nyquist_is_stable(controller, plant)


def _check_frequencies(w) -> np.ndarray:
    w = np.atleast_1d(np.asarray(w, dtype=float))
    if w.ndim != 1 or w.size == 0 or not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise ParameterError('w must be a non-empty list of finite frequencies > 0 rad/s')
    return w


def _odd_orders(count: int) -> np.ndarray:
    return 2 * np.arange(count) + 1


def _fft_size(highest_order: int) -> int:
    # 32 points per period of the highest harmonic, a power of two.
    return 1 << max(10, int(math.ceil(math.log2(32 * (highest_order + 1)))))


def error_waveform(s_n: np.ndarray, orders: np.ndarray, points: int | None = None) -> np.ndarray:
    """
    ``e(theta)/|r| = sum_n |S_n| sin(n theta + angle S_n)`` on a uniform grid over one period.

    Parameters
    ----------
    s_n : ndarray of complex, shape ``(..., len(orders))``
        Harmonic phasors (sine convention).
    orders : ndarray of int
        Harmonic numbers ``n`` of the last axis of ``s_n``.
    points : int, optional
        Grid points over ``theta`` in [0, 2 pi) (default: 32 per period of the
        highest harmonic, at least 1024).

    Returns
    -------
    ndarray, shape ``(..., points)``

    """
    orders = np.asarray(orders, dtype=int)
    points = _fft_size(int(orders.max())) if points is None else int(points)
    if points <= 2 * int(orders.max()):
        raise ParameterError(f'points must exceed twice the highest harmonic ({orders.max()}), '
                             f'got {points}')
    spectrum = np.zeros(s_n.shape[:-1] + (points // 2 + 1,), dtype=complex)
    # sin(n th + phi) = Re(-j S_n e^{j n th}); irfft scales bin n by 2/points.
    spectrum[..., orders] = -1j * s_n * (points / 2.0)
    return np.fft.irfft(spectrum, n=points, axis=-1)


def peak_of_odd_series(s_n: np.ndarray, orders: np.ndarray) -> np.ndarray:
    """
    ``max over theta of |sum_n |S_n| sin(n theta + angle S_n)|``, refined between grid points.

    The grid maximum is refined by a parabola through it and its neighbours
    (the waveform is smooth, so the error is far below the 0.1 % the harmonic
    count is chosen for).
    """
    wave = np.abs(error_waveform(s_n, orders))
    i = np.argmax(wave, axis=-1)
    size = wave.shape[-1]

    def take(index):
        return np.take_along_axis(wave, (index % size)[..., None], axis=-1)[..., 0]
    mid, left, right = take(i), take(i - 1), take(i + 1)
    curvature = left - 2.0 * mid + right
    safe = np.where(curvature < 0.0, curvature, -1.0)
    offset = np.where(curvature < 0.0, 0.5 * (left - right) / safe, 0.0)
    return mid - 0.25 * (left - right) * offset


@dataclass(frozen=True)
class PseudoSensitivity:
    """
    Closed-loop harmonics of a reset loop at a set of frequencies.

    Attributes
    ----------
    w : ndarray
        Reference frequencies, rad/s.
    orders : ndarray of int
        Odd harmonic numbers ``1, 3, ..., 2 N - 1`` (``N`` the largest count used).
    s_n : ndarray of complex, shape ``(len(w), len(orders))``
        ``S_n(w)``; column 0 is ``S_1``.  Entries above a frequency's own
        count (:attr:`n_harmonics`) are set to zero.
    s_inf : ndarray
        Pseudo-sensitivity: max over a period of ``|e(t)| / |r|``.
    sigma2 : ndarray
        RMS rise due to the harmonics, ``(sqrt(sum |S_n|^2) - |S_1|) / |S_1|``.
    n_harmonics : ndarray of int
        Odd harmonics used per frequency: a count ``N`` such that both
        halving it and doubling it change ``S_inf`` by less than ``rtol``.
    s_linear : ndarray of complex
        Sensitivity of the base linear loop at ``w``, ``S_bl(j w)``.
    rtol : float
        The convergence tolerance on ``S_inf``.
    trigger_n : ndarray of complex or None
        The reset-trigger shaping filter at the harmonics, ``C_s(j n w)``,
        shaped as ``s_n`` (None without a filter: ``C_s = 1``).

    """

    w: np.ndarray
    orders: np.ndarray
    s_n: np.ndarray
    s_inf: np.ndarray
    sigma2: np.ndarray
    n_harmonics: np.ndarray
    s_linear: np.ndarray
    rtol: float
    trigger_n: np.ndarray | None = None

    @property
    def s1(self) -> np.ndarray:
        """``S_1(w)``, the describing-function sensitivity ``1/(1 + L_1)``."""
        return self.s_n[:, 0]

    @property
    def freq_hz(self) -> np.ndarray:
        return self.w / (2.0 * np.pi)

    def waveform(self, index: int, points: int | None = None) -> np.ndarray:
        """Predicted ``e(theta)/|r|`` over one period at ``w[index]``; ``theta = w t``."""
        return error_waveform(self.s_n[index], self.orders, points)

    def harmonic_rows(self, index: int) -> list[dict]:
        """``[{n, gain, phase_deg}, ...]`` for the harmonics used at ``w[index]``."""
        used = int(self.n_harmonics[index])
        return [{'n': int(n), 'gain': float(abs(s)), 'phase_deg': float(np.degrees(np.angle(s)))}
                for n, s in zip(self.orders[:used], self.s_n[index, :used])]


def _loop_harmonics(controller: ResetController, plant, w: np.ndarray, orders: np.ndarray,
                    trigger_phase=None):
    """``S_n`` factors for ``orders``: ``(L_n, S_bl(j n w))``, shape ``(len(w), len(orders))``."""
    h = shaped_harmonics(controller, w, tuple(int(n) for n in orders), trigger_phase)
    nw = w[:, None] * orders[None, :]
    p = plant_frequency_response(plant, nw)
    loop_n = np.stack([h[int(n)] for n in orders], axis=1) * p
    s_bl = 1.0 / (1.0 + controller.linear_response(nw.reshape(-1)).reshape(nw.shape) * p)
    return loop_n, s_bl


def pseudo_sensitivity(controller, plant, w, rtol: float = DEFAULT_RTOL,
                       n_harmonics: int | None = None, max_harmonics: int = MAX_HARMONICS,
                       check_stability: bool = True, trigger_filter=None) -> PseudoSensitivity:
    """
    Closed-loop harmonics ``S_n``, ``S_inf`` and ``sigma_2`` of a reset loop (SPEC section 6).

    Parameters
    ----------
    controller : ResetController, ResetSystem or cglp_core.design.Design
        Reset element first (fed by the error), then the linear blocks; any
        controller of this package.
    plant : LTI model or frequency-response data
        See :func:`plant_frequency_response`.
    w : array_like
        Reference frequencies, rad/s (> 0).
    rtol : float
        Adaptive harmonic count: starting from :data:`START_HARMONICS` odd
        harmonics, the count doubles until two doublings in a row change
        ``S_inf`` by less than ``rtol`` (relative), per frequency; the count
        in the middle is used, so doubling it changes ``S_inf`` by less than
        ``rtol``.  In (0, 0.1].
    n_harmonics : int, optional
        Use exactly this many odd harmonics instead (``n = 1 .. 2 N - 1``).
    max_harmonics : int
        Upper bound of the adaptive count; a frequency that has not
        converged by then raises.
    check_stability : bool
        Refuse when the base linear loop is unstable (default True).
    trigger_filter : callable or None
        Shaping filter ``C_s`` of the reset trigger: a function of ``w``
        (rad/s) returning ``C_s(jw)`` (e.g. the kernel's trigger filter,
        :func:`cglp_core.model.trigger_filter.trigger_filter_response`).  The
        harmonics ``H_n`` are then the shaping-filter HOSIDF
        (:func:`cglp_core.model.describing_function.shaped_harmonics`); the
        loop equations are unchanged.  None: resets on ``e`` itself.

    Returns
    -------
    PseudoSensitivity

    Raises
    ------
    ValueError
        Bad frequencies or tolerance; the base linear loop (``gamma = 1``
        counterpart) is unstable, where ``S_bl`` and therefore the prediction
        mean nothing; or no convergence within ``max_harmonics``.

    """
    ctrl = as_reset_controller(controller)
    w = _check_frequencies(w)
    if isinstance(rtol, bool) or not isinstance(rtol, numbers.Real) or not 0.0 < rtol <= 0.1:
        raise ParameterError(f'rtol must be a number in (0, 0.1], got {rtol!r}')
    if check_stability and not base_loop_is_stable(ctrl, plant):
        raise DesignError(f'the base linear loop (every A_rho = I, the gamma = 1 counterpart) of '
                          f'{ctrl.name} with this plant is unstable: its sensitivity S_bl, and so '
                          'the pseudo-sensitivity, is meaningless; refusing the prediction')
    if n_harmonics is not None:
        if isinstance(n_harmonics, bool) or int(n_harmonics) != n_harmonics or n_harmonics < 1:
            raise ParameterError(f'n_harmonics must be an integer >= 1, got {n_harmonics!r}')
        counts = [int(n_harmonics)]
    else:
        counts = [START_HARMONICS]
        while counts[-1] < max_harmonics:
            counts.append(min(2 * counts[-1], max_harmonics))

    phase = None
    if trigger_filter is not None:
        c_s = np.asarray(trigger_filter(w), dtype=complex).reshape(w.shape)
        if not np.all(np.isfinite(c_s)) or np.any(c_s == 0):
            raise ParameterError('trigger_filter: C_s(jw) must be finite and non-zero')
        phase = np.angle(c_s)
    loop_1, _ = _loop_harmonics(ctrl, plant, w, np.array([1]), phase)
    s1 = 1.0 / (1.0 + loop_1[:, 0])
    unit = np.exp(1j * np.angle(s1))
    columns = [s1[:, None]]
    have = 1
    previous = None
    previous_count = 0
    calm = np.zeros(w.size, dtype=bool)      # the last doubling changed S_inf by < rtol
    used = np.zeros(w.size, dtype=int)       # 0: not converged yet
    for count in counts:
        orders_new = _odd_orders(count)[have:]
        if orders_new.size:
            loop_n, s_bl = _loop_harmonics(ctrl, plant, w, orders_new, phase)
            # S_n = -L_n S_bl(jnw) |S_1| exp(j n angle S_1)
            columns.append(-loop_n * s_bl * np.abs(s1)[:, None] * unit[:, None] ** orders_new)
            have = count
        if n_harmonics is not None:
            used[:] = count
            break
        current = peak_of_odd_series(np.concatenate(columns, axis=1), _odd_orders(have))
        if previous is not None:
            # Two calm doublings in a row: the harmonics near the loop's
            # resonance can make one doubling look converged by accident.
            now_calm = np.abs(current - previous) <= rtol * np.abs(previous)
            used[(used == 0) & calm & now_calm] = previous_count
            calm = now_calm
        previous, previous_count = current, count
        if np.all(used > 0):
            break
    if np.any(used == 0):
        bad = w[used == 0] / (2 * np.pi)
        raise DesignError(f'S_inf did not converge to rtol = {rtol:g} within max_harmonics = '
                          f'{max_harmonics} odd harmonics at {bad.tolist()} Hz')
    keep = int(used.max())
    s_all = np.concatenate(columns, axis=1)[:, :keep]
    orders = _odd_orders(keep)
    s_all = np.where(orders[None, :] <= 2 * used[:, None] - 1, s_all, 0.0)
    # Report S_inf from exactly the harmonics kept.
    s_inf = peak_of_odd_series(s_all, orders)
    s1_abs = np.abs(s1)
    sigma2 = (np.sqrt(np.sum(np.abs(s_all) ** 2, axis=1)) - s1_abs) / s1_abs
    s_linear = 1.0 / (1.0 + ctrl.linear_response(w) * plant_frequency_response(plant, w))
    trigger_n = None
    if trigger_filter is not None:
        nw = w[:, None] * orders[None, :]
        trigger_n = np.asarray(trigger_filter(nw.reshape(-1)), dtype=complex).reshape(nw.shape)
    return PseudoSensitivity(w=w, orders=orders, s_n=s_all, s_inf=s_inf, sigma2=sigma2,
                             n_harmonics=used, s_linear=s_linear, rtol=float(rtol),
                             trigger_n=trigger_n)
