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
Open-loop describing-function analysis of a reset control loop.

The open-loop DF is ``L(jw) = DF_C(w) G(jw)``: the controller's DF times the
plant's frequency response.  Crossover, phase margin and the gain at a high
frequency (the precision measure ``G_pre``) are read from it as for a linear
loop; for a reset loop they are DF predictions, not guarantees.
"""
from __future__ import annotations

from dataclasses import dataclass

from cglp_core.model.describing_function import harmonics
from cglp_core.model.frf_data import as_frf_data, model_response
import numpy as np

__all__ = ['plant_response', 'open_loop_df', 'crossovers', 'phase_margin', 'gain_db_at',
           'LoopMargins']


def plant_response(plant, w) -> np.ndarray:
    """
    Frequency response of a plant at ``w`` rad/s: the one place plants are evaluated.

    ``plant`` is a continuous python-control LTI model (evaluated at
    ``s = jw``), a discrete one (at ``z = exp(jw dt)``, e.g. the ZOH-sampled
    stage), ``(num, den)`` in ``s``, or frequency-response data:
    :class:`cglp_core.model.frf_data.FRFData` or ``control.FrequencyResponseData``
    (log-frequency interpolation, asymptote beyond the data; see
    :mod:`cglp_core.model.frf_data`).
    """
    data = as_frf_data(plant)
    if data is not None:
        return data.response_at(np.atleast_1d(np.asarray(w, dtype=float)))
    return model_response(plant, w)


def open_loop_df(controller, plant, w, n: int = 1) -> np.ndarray:
    """``n``-th harmonic of the open loop: ``H_n,C(w) G(j n w)``."""
    w = np.atleast_1d(np.asarray(w, dtype=float))
    return harmonics(controller, w, (n,))[n] * plant_response(plant, n * w)


def crossovers(controller, plant, w_min: float, w_max: float, points: int = 400) -> np.ndarray:
    """All frequencies in ``[w_min, w_max]`` where ``|L(jw)| = 1``, refined to 1e-10."""
    from scipy import optimize      # 1.4 s to import: not for the nodes' parameter tables
    grid = np.geomspace(w_min, w_max, points)
    with np.errstate(all='ignore'):
        log_gain = np.log(np.abs(open_loop_df(controller, plant, grid)))
    # a bracket needs a finite gain at both ends: at frequencies far off the plant's range
    # (a crossover asked at 1e-308 Hz) the response under- or overflows to 0, inf or NaN
    finite = np.isfinite(log_gain)
    found = []
    for i in np.flatnonzero((np.sign(log_gain[:-1]) != np.sign(log_gain[1:]))
                            & finite[:-1] & finite[1:]):
        def f(lw):
            return float(np.log(np.abs(open_loop_df(controller, plant, [np.exp(lw)])[0])))
        found.append(np.exp(optimize.brentq(f, np.log(grid[i]), np.log(grid[i + 1]), xtol=1e-12)))
    return np.asarray(found)


@dataclass(frozen=True)
class LoopMargins:
    """
    Phase margin and where it is taken.

    Attributes
    ----------
    pm_deg : float
        Smallest phase margin over all crossovers, degrees (nan if none).
    wc : float
        Crossover frequency of that margin, rad/s.
    crossovers : ndarray
        Every gain crossover found, rad/s.

    """

    pm_deg: float
    wc: float
    crossovers: np.ndarray


def phase_margin(controller, plant, w_guess: float, decades: float = 2.0) -> LoopMargins:
    """DF phase margin, searching ``decades`` either side of ``w_guess`` rad/s."""
    found = crossovers(controller, plant, w_guess * 10 ** -decades, w_guess * 10 ** decades)
    if found.size == 0:
        return LoopMargins(float('nan'), float('nan'), found)
    # angle(-L) is 180 deg + phase(L), wrapped to (-180, 180].
    pms = np.angle(-open_loop_df(controller, plant, found), deg=True)
    i = int(np.argmin(pms))
    return LoopMargins(float(pms[i]), float(found[i]), found)


def gain_db_at(controller, plant, w: float) -> float:
    """Open-loop DF gain at ``w`` rad/s in dB (``G_pre`` at ``w_high``)."""
    return float(20.0 * np.log10(np.abs(open_loop_df(controller, plant, [w])[0])))


def loop_predictions(controller, plant, wc: float, w_low: float, w_high: float) -> dict:
    """
    DF predictions that sit beside measured tracking and precision.

    Parameters
    ----------
    controller : ResetController
        The controller of the loop.
    plant : LTI
        The plant of the loop.
    wc : float
        Design crossover, rad/s.
    w_low : float
        A frequency where tracking is decided (e.g. the reference's fundamental), rad/s.
    w_high : float
        Where precision is decided (``G_pre``), rad/s.

    Returns
    -------
    dict
        ``l_low_db`` (|L| at ``w_low``), ``g_pre_db`` (|L| at ``w_high``),
        ``h3_wc_db`` (|H3 of the open loop| at ``wc``) and ``h3_ratio_wc``
        (controller ``|H3| / |H1|`` at ``wc``, the nonlinearity measure).

    """
    h = harmonics(controller, np.array([wc]), (1, 3))
    l3 = h[3][0] * plant_response(plant, [3 * wc])[0]
    return {
        'l_low_db': gain_db_at(controller, plant, w_low),
        'g_pre_db': gain_db_at(controller, plant, w_high),
        'h3_wc_db': float(20 * np.log10(abs(l3))) if l3 != 0 else float('-inf'),
        'h3_ratio_wc': float(abs(h[3][0]) / abs(h[1][0])),
    }
