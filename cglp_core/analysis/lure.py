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
Closed-loop harmonics of the general reset loop ``C_pre -> [R beside C_par] -> C_pos -> P``.

The loop of van Eijk, Kostic & HosseinNia (IEEE L-CSS 2025) and Hosseini,
Kostic & HosseinNia (TCST 2026): the error ``e = r - y`` passes a linear
pre-filter ``C_pre``; its output feeds the reset element ``R`` (strictly
proper) and, beside it, a linear path ``C_par``; their sum passes ``C_pos``
into the plant.  A nonlinearity-shaping design puts complementary filters
around ``R`` this way, which the series kernel (``C_pre = 1``, ``C_par = 0``)
cannot run; this module predicts such a design from FRFs.

In Lur'e form (external input ``r``, performance output ``z = e``, ``y`` the
reset element's input, ``u`` its output)::

    G_wz = 1 / (1 + P C_pos C_par C_pre)     G_uz = -P C_pos G_wz
    G_wy = C_pre G_wz                         G_uy = C_pre G_uz

and with ``H_n`` the HOSIDF of ``R`` (with the trigger's shaping filter,
:func:`cglp_core.model.describing_function.shaped_harmonics`) and ``R_bl``
its base-linear FRF::

    S_y,1 = G_wy / (1 - G_uy H_1)              S_z,1 = G_wz + G_uz H_1 S_y,1
    D_n   = H_n(w) S_y,1 exp(j (n - 1) angle S_y,1) / (1 - G_uy(jnw) R_bl(jnw))
    S_y,n = G_uy(jnw) D_n                      S_z,n = G_uz(jnw) D_n        (odd n >= 3)

``S_z,n`` are the error's harmonics (``S_inf`` and ``sigma_2`` from them as in
:mod:`cglp_core.analysis.pseudo_sensitivity`) and ``C_s(jnw) S_y,n`` those of
the reset-trigger signal.  With ``C_pre = 1`` and ``C_par = 0`` this is the
series loop's pseudo-sensitivity exactly.  The stability counterpart is
:func:`cglp_core.analysis.theta_n.theta_n_test` with the same blocks.
"""
from __future__ import annotations

from dataclasses import dataclass

from cglp_core.analysis.pseudo_sensitivity import (
    error_waveform,
    peak_of_odd_series,
    plant_frequency_response,
)
from cglp_core.errors import ParameterError
from cglp_core.model.describing_function import shaped_harmonics
from cglp_core.model.reset_system import ResetSystem
import numpy as np

__all__ = ['LureHarmonics', 'lure_harmonics']


@dataclass(frozen=True)
class LureHarmonics:
    """
    Closed-loop harmonics of the general loop (module notes).

    Attributes
    ----------
    w : ndarray
        Reference frequencies, rad/s.
    orders : ndarray of int
        Odd harmonic numbers ``1, 3, ..., 2 N - 1``.
    s_z, s_y : ndarray of complex, shape ``(len(w), len(orders))``
        Harmonics of the error and of the reset element's input.
    trigger_n : ndarray of complex
        ``C_s(jnw) S_y,n``: harmonics of the reset-trigger signal.
    s_inf, sigma2 : ndarray
        Pseudo-sensitivity and the RMS rise of the harmonics, per frequency.

    """

    w: np.ndarray
    orders: np.ndarray
    s_z: np.ndarray
    s_y: np.ndarray
    trigger_n: np.ndarray
    s_inf: np.ndarray
    sigma2: np.ndarray

    def trigger_waveform(self, index: int, points: int | None = None) -> np.ndarray:
        """Predicted reset-trigger signal ``q(theta)`` over one period at ``w[index]``."""
        return error_waveform(self.trigger_n[index], self.orders, points)


def _block(block, w, default):
    if block is None:
        return np.full(w.shape, default, dtype=complex)
    out = np.asarray(block(w.reshape(-1)), dtype=complex).reshape(w.shape)
    if not np.all(np.isfinite(out)):
        raise ParameterError('a linear block of the loop is not finite at some harmonic')
    return out


def lure_harmonics(reset: ResetSystem, plant, w, c_pos=None, c_pre=None, c_par=None,
                   trigger_filter=None, n_harmonics: int = 32) -> LureHarmonics:
    """
    Closed-loop harmonics of ``C_pre -> [R beside C_par] -> C_pos -> P`` (module notes).

    Parameters
    ----------
    reset : ResetSystem
        The reset element ``R``, strictly proper (``D = 0``; a feedthrough
        belongs in ``c_par``).
    plant : LTI model or frequency-response data
        As :func:`cglp_core.analysis.pseudo_sensitivity.plant_frequency_response`.
    w : array_like
        Reference frequencies, rad/s (> 0).
    c_pos, c_pre, c_par, trigger_filter : callable of w (rad/s) or None
        FRFs of the linear blocks and of the trigger's shaping filter
        (defaults 1, 1, 0, 1).
    n_harmonics : int
        Odd harmonics kept (``n = 1 .. 2 N - 1``).

    Returns
    -------
    LureHarmonics

    """
    if not isinstance(reset, ResetSystem):
        raise ParameterError(f'reset must be a ResetSystem, got {type(reset).__name__}')
    if float(reset.D[0, 0]) != 0.0:
        raise ParameterError('reset must be strictly proper (D = 0): put its feedthrough in '
                             'c_par')
    if isinstance(n_harmonics, bool) or int(n_harmonics) != n_harmonics or n_harmonics < 1:
        raise ParameterError(f'n_harmonics must be an integer >= 1, got {n_harmonics!r}')
    w = np.atleast_1d(np.asarray(w, dtype=float))
    if w.ndim != 1 or w.size == 0 or not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise ParameterError('w must be a non-empty list of finite frequencies > 0 rad/s')
    orders = 2 * np.arange(int(n_harmonics)) + 1
    nw = w[:, None] * orders[None, :]
    p = plant_frequency_response(plant, nw)
    pre, par, pos = _block(c_pre, nw, 1.0), _block(c_par, nw, 0.0), _block(c_pos, nw, 1.0)
    c_s = _block(trigger_filter, nw, 1.0)
    g_wz = 1.0 / (1.0 + p * pos * par * pre)
    g_uz = -p * pos * g_wz
    g_wy = pre * g_wz
    g_uy = pre * g_uz
    phase = None if trigger_filter is None else np.angle(c_s[:, 0])
    h = shaped_harmonics(reset, w, tuple(int(n) for n in orders), phase)
    h_n = np.stack([h[int(n)] for n in orders], axis=1)
    r_bl = reset.linear_response(nw.reshape(-1)).reshape(nw.shape)
    s_y1 = g_wy[:, 0] / (1.0 - g_uy[:, 0] * h_n[:, 0])
    s_z1 = g_wz[:, 0] + g_uz[:, 0] * h_n[:, 0] * s_y1
    unit = np.exp(1j * np.angle(s_y1))[:, None] ** (orders[None, :] - 1)
    d_n = h_n * s_y1[:, None] * unit / (1.0 - g_uy * r_bl)
    s_y = g_uy * d_n
    s_z = g_uz * d_n
    s_y[:, 0], s_z[:, 0] = s_y1, s_z1
    s_inf = peak_of_odd_series(s_z, orders)
    s1 = np.abs(s_z1)
    sigma2 = (np.sqrt(np.sum(np.abs(s_z) ** 2, axis=1)) - s1) / s1
    return LureHarmonics(w=w, orders=orders, s_z=s_z, s_y=s_y, trigger_n=c_s * s_y,
                         s_inf=s_inf, sigma2=sigma2)
