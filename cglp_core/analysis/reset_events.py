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
Reset events predicted in the frequency domain: resets per period, sigma_t, sigma_d.

From the closed-loop harmonics ``S_n`` of the reset element's input
(:mod:`cglp_core.analysis.pseudo_sensitivity`) and the trigger's shaping filter
``C_s`` (1 without one), the predicted reset-trigger signal over one period is
(SPEC section 9; Hosseini, Kostic & HosseinNia, arXiv 2026)::

    q(t)  = sum over odd n of |C_s(jnw) S_n| sin(n w t + angle(C_s(jnw) S_n))
    q1(t) = the n = 1 term alone

sampled, as the TU Delft toolbox samples it, at :data:`SAMPLE_RATE_HZ`
(100 times the 10 kHz loop rate; at least 32 points per period of the
highest harmonic).

* ``resets_per_period``: the sign changes of ``q`` over one period (made even).
  The prediction assumes 2.
* ``sigma_t_pct``: in the half period between the extremes of ``q1`` (which
  holds one crossing of ``q1``), the spread between that crossing and every
  crossing of ``q``, in percent of half a period.  0 when ``q`` crosses where
  its first harmonic does.
* ``sigma_d_pct``: how close ``q`` comes back to zero.  With one crossing of
  ``q`` in that half period (two resets per period), take the stationary
  points of ``q`` between its maximum and minimum where ``q`` turns back
  towards zero without crossing (``q q'' > 0``); ``Delta = min |q|`` over
  them and ``sigma_d = (1 - Delta / max|q|) 100`` (0 with none: the most
  reliable case; near 100 a near-tangency, where a little noise adds resets).
  With several crossings, take the stationary points between the first
  harmonic's crossing and the group of ``q``'s crossings that are extremes
  turning against the first harmonic's slope (``q q'' < 0``,
  ``q1' q'' > 0``); ``Delta = max |q|`` over them and
  ``sigma_d = (1 + Delta / max|q|) 100`` (above 100: extra resets happen).

The counts depend on how many harmonics are kept: near a tangency a few more
harmonics add or remove a pair of crossings.  :func:`reset_event_metrics`
doubles the harmonic count from :data:`START_HARMONICS` until two doublings
in a row leave the count unchanged and reports that settled count.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

from cglp_core.analysis.pseudo_sensitivity import error_waveform, pseudo_sensitivity
from cglp_core.errors import ParameterError
import numpy as np

__all__ = ['ResetEvents', 'trigger_signal_metrics', 'reset_event_metrics', 'SAMPLE_RATE_HZ',
           'START_HARMONICS', 'MAX_HARMONICS']

#: Sample rate of q(t), Hz: 100 times the 10 kHz loop rate, as the toolbox samples.
SAMPLE_RATE_HZ = 1e6
#: Odd harmonics of the first count (orders 1 .. 63).
START_HARMONICS = 32
#: Most odd harmonics tried before the count is reported as not settled.
MAX_HARMONICS = 512


@dataclass(frozen=True)
class ResetEvents:
    """
    Predicted reset events at one frequency (module notes).

    Attributes
    ----------
    resets_per_period : int or None
        None when ``q`` has no crossing between the extremes of ``q1``.
    sigma_t_pct, sigma_d_pct : float or None
        None where the metric cannot be evaluated.
    n_harmonics : int
        Odd harmonics of the reported figures.
    settled : bool
        Two doublings of the harmonic count left the count unchanged.
    counts : dict
        ``{odd harmonics: resets_per_period}`` of every count tried.

    """

    resets_per_period: int | None
    sigma_t_pct: float | None
    sigma_d_pct: float | None
    n_harmonics: int
    settled: bool
    counts: dict

    def to_dict(self) -> dict:
        return {'resets_per_period': self.resets_per_period, 'sigma_t_pct': self.sigma_t_pct,
                'sigma_d_pct': self.sigma_d_pct, 'reset_harmonics': self.n_harmonics,
                'resets_settled': self.settled,
                'resets_by_harmonics': {str(k): v for k, v in self.counts.items()}}


def _crossings(x: np.ndarray) -> np.ndarray:
    """Return the ``k`` with ``x[k-1] x[k] <= 0`` (circular), neighbours merged into the first."""
    k = np.flatnonzero(x * np.roll(x, 1) <= 0.0)
    if k.size:
        k = k[np.concatenate([[True], np.diff(k) > 1])]
    return k


def _stationary(dq: np.ndarray, lo: int, hi: int) -> np.ndarray:
    k = np.flatnonzero(dq * np.roll(dq, 1) <= 0.0)
    k = k[(k >= lo) & (k <= hi)]
    if k.size:
        k = k[np.concatenate([[True], np.diff(k) > 1])]
    return k


def _sign_changes(q: np.ndarray) -> int:
    """Sign changes over one period (circular), an exact zero keeping the sign before it."""
    sign = np.sign(q)
    nonzero = sign[sign != 0.0]
    if nonzero.size == 0:
        return 0
    return int(np.sum(nonzero != np.roll(nonzero, 1)))


def trigger_signal_metrics(q: np.ndarray, q1: np.ndarray) -> tuple:
    """
    ``(resets_per_period, sigma_t_pct, sigma_d_pct)`` of one sampled period of ``q``.

    Parameters
    ----------
    q, q1 : ndarray
        The trigger signal and its first harmonic on the same uniform grid
        over one period (module notes).

    """
    q = np.asarray(q, dtype=float)
    q1 = np.asarray(q1, dtype=float)
    size = q.size
    count = _sign_changes(q)
    count += count % 2
    lo, hi = sorted((int(np.argmax(q1)), int(np.argmin(q1))))
    nominal = _crossings(q1)
    nominal = nominal[(nominal > lo) & (nominal < hi)]
    actual = _crossings(q)
    actual = actual[(actual > lo) & (actual < hi)]
    if nominal.size == 0 or actual.size == 0:
        return None, None, None
    first = int(nominal[0])
    group = np.concatenate([[first], actual])
    sigma_t = float(group.max() - group.min()) / (size / 2.0) * 100.0
    q_inf = float(np.max(np.abs(q)))
    if q_inf == 0.0:
        return count, sigma_t, None
    dq = np.gradient(q)
    ddq = np.gradient(dq)
    if actual.size > 1:
        # several crossings: the extremes between them that turn against q1's slope
        dq1 = np.gradient(q1)
        k = _stationary(dq, max(int(group.min()), 1), min(int(group.max()), size - 2))
        k = k[(q[k] * ddq[k] < 0.0) & (dq1[k] * ddq[k] > 0.0)]
        sigma_d = (1.0 + float(np.max(np.abs(q[k]))) / q_inf) * 100.0 if k.size else None
    else:
        lo_q, hi_q = sorted((int(np.argmax(q)), int(np.argmin(q))))
        k = _stationary(dq, max(lo_q, 1), min(hi_q, size - 2))
        k = k[q[k] * ddq[k] > 0.0]
        sigma_d = (1.0 - float(np.min(np.abs(q[k]))) / q_inf) * 100.0 if k.size else 0.0
    return count, sigma_t, sigma_d


def _points(freq_hz: float, highest: int, sample_rate: float) -> int:
    wanted = max(sample_rate / freq_hz, 32.0 * (highest + 1), 1024.0)
    return 1 << int(math.ceil(math.log2(wanted)))


def reset_event_metrics(controller, plant, w, trigger_filter=None,
                        sample_rate: float = SAMPLE_RATE_HZ, start: int = START_HARMONICS,
                        max_harmonics: int = MAX_HARMONICS,
                        check_stability: bool = True) -> list[ResetEvents]:
    """
    Predicted resets per period, sigma_t and sigma_d at each frequency, settled in harmonics.

    Parameters
    ----------
    controller, plant, trigger_filter, check_stability
        As :func:`cglp_core.analysis.pseudo_sensitivity.pseudo_sensitivity`.
    w : array_like
        Reference frequencies, rad/s.
    sample_rate : float
        Sample rate of ``q(t)``, Hz.
    start, max_harmonics : int
        First and largest odd-harmonic count.

    Returns
    -------
    list of ResetEvents, one per frequency.

    """
    w = np.atleast_1d(np.asarray(w, dtype=float))
    if isinstance(sample_rate, bool) or not math.isfinite(sample_rate) or sample_rate <= 0:
        raise ParameterError(f'sample_rate must be a finite rate > 0 Hz, got {sample_rate!r}')
    out = []
    for wi in w:
        counts, results = {}, {}
        n = int(start)
        settled = False
        while True:
            ps = pseudo_sensitivity(controller, plant, [wi], n_harmonics=n,
                                    check_stability=check_stability,
                                    trigger_filter=trigger_filter)
            check_stability = False          # the same loop: checked once is enough
            q_n = ps.s_n[0] if ps.trigger_n is None else ps.s_n[0] * ps.trigger_n[0]
            points = _points(wi / (2 * math.pi), int(ps.orders.max()), sample_rate)
            q = error_waveform(q_n, ps.orders, points)
            q1 = error_waveform(q_n[:1], ps.orders[:1], points)
            results[n] = trigger_signal_metrics(q, q1)
            counts[n] = results[n][0]
            done = sorted(counts)
            if len(done) >= 3 and counts[done[-1]] == counts[done[-2]] == counts[done[-3]]:
                settled = True
                break
            if 2 * n > max_harmonics:
                break
            n *= 2
        done = sorted(counts)
        pick = done[-3] if settled else done[-1]
        resets, sigma_t, sigma_d = results[pick]
        out.append(ResetEvents(resets, sigma_t, sigma_d, pick, settled, counts))
    return out
