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
Divergence detection for closed-loop runs (simulator and ROS controller node).

A loop has *diverged* when ``|e|`` stays above ``e_limit`` or ``|u_unsat|``
(the controller command before saturation) stays above ``u_limit`` for
``hold_samples`` consecutive samples.  The sample reported is the one at
which the condition has held for ``hold_samples`` samples (the detection
sample); the condition started ``hold_samples - 1`` samples earlier
(:attr:`DivergenceMonitor.onset_sample`).  When both signals trip at the same
sample the error is reported.

The per-sample rule is the kernel :func:`divergence_update`, which the
compiled simulator inlines, so offline and online detection agree exactly.
"""
from __future__ import annotations

from cglp_core._jit import kernel
from cglp_core.errors import ParameterError
import numpy as np

__all__ = ['DivergenceMonitor', 'divergence_update', 'SIGNALS', 'U_LIMIT_DEFAULT']

#: Default unsaturated-command divergence limit, V: four times the largest peak
#: command of any sweep design with no amplifier limit (48 V, the reset
#: integrator's tracking limit cycles), and above the spyder amplifier's 60 V, so
#: that a design the paper ran is never called diverged for its command alone.
U_LIMIT_DEFAULT = 200.0

#: Signal names by code returned from :func:`divergence_update`.
SIGNALS = {1: 'e', 2: 'u'}


def _update_signature():
    from numba import types
    f8 = types.float64
    return types.int64(f8[::1], f8, f8, f8, f8, f8)


@kernel(signature=_update_signature)
def divergence_update(counts, e, u_unsat, e_limit, u_limit, hold):
    """
    Advance the two run-length counters; return 0, 1 (e diverged) or 2 (u diverged).

    ``counts`` is a float64 array ``[run of |e| > e_limit, run of |u| > u_limit]``.
    """
    if abs(e) > e_limit:
        counts[0] += 1.0
    else:
        counts[0] = 0.0
    if abs(u_unsat) > u_limit:
        counts[1] += 1.0
    else:
        counts[1] = 0.0
    if counts[0] >= hold:
        return 1
    if counts[1] >= hold:
        return 2
    return 0


def _positive(value, name, unit):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f'{name} must be a number > 0 ({unit}), got {value!r}') from None
    if not v > 0.0:
        raise ParameterError(f'{name} must be a number > 0 ({unit}), got {value!r}')
    return v


class DivergenceMonitor:
    """
    Report when ``|e|`` or ``|u_unsat|`` stays beyond its limit.

    Parameters
    ----------
    e_limit : float
        Error limit, m (> 0; default 1 mm, the whole stroke).
    u_limit : float
        Unsaturated-command limit, V (> 0; default :data:`U_LIMIT_DEFAULT`).
    hold_samples : int
        Consecutive samples beyond a limit that count as divergence (>= 1).
    fs : float, optional
        Sampling frequency (Hz) for :attr:`time` and :meth:`message`.

    Examples
    --------
    >>> mon = DivergenceMonitor(e_limit=1.0, hold_samples=2, fs=10.0)
    >>> [mon.update(e, 0.0) for e in (2.0, 0.5, 2.0, 2.0)]
    [False, False, False, True]
    >>> mon.sample, mon.signal, mon.time
    (3, 'e', 0.3)

    """

    def __init__(self, e_limit: float = 1e-3, u_limit: float = U_LIMIT_DEFAULT,
                 hold_samples: int = 100, fs: float | None = None):
        self.e_limit = _positive(e_limit, 'e_limit', 'm')
        self.u_limit = _positive(u_limit, 'u_limit', 'V')
        if isinstance(hold_samples, bool) or int(hold_samples) != hold_samples \
                or hold_samples < 1:
            raise ParameterError(f'hold_samples must be an integer >= 1, got {hold_samples!r}')
        self.hold_samples = int(hold_samples)
        self.fs = None if fs is None else _positive(fs, 'fs', 'Hz')
        self.reset()

    def reset(self) -> None:
        """Forget the history (sample counter back to 0)."""
        self._counts = np.zeros(2)
        self._k = 0
        self.sample: int | None = None
        self.signal: str | None = None

    @property
    def diverged(self) -> bool:
        return self.sample is not None

    @property
    def onset_sample(self) -> int | None:
        """First sample of the run that tripped the monitor."""
        return None if self.sample is None else self.sample - self.hold_samples + 1

    @property
    def time(self) -> float | None:
        """Return the detection time ``sample / fs``, s (None before divergence or without fs)."""
        if self.sample is None or self.fs is None:
            return None
        return self.sample / self.fs

    def update(self, e: float, u_unsat: float) -> bool:
        """Feed one sample; True once diverged (and from then on)."""
        if self.sample is not None:
            return True
        code = divergence_update(self._counts, float(e), float(u_unsat), self.e_limit,
                                 self.u_limit, float(self.hold_samples))
        if code:
            self.sample = self._k
            self.signal = SIGNALS[code]
        self._k += 1
        return self.sample is not None

    def message(self) -> str:
        """``'diverged at t = ... s (|e| > ... m for ... samples)'`` or ``'ok'``."""
        if self.sample is None:
            return 'ok'
        return divergence_message(self.sample, self.signal, self.fs, self.e_limit,
                                  self.u_limit, self.hold_samples)


def divergence_message(sample: int, signal: str, fs, e_limit: float, u_limit: float,
                       hold: int) -> str:
    where = f't = {sample / fs:.4f} s' if fs else f'sample {sample}'
    what = (f'|e| > {e_limit:g} m' if signal == 'e' else f'|u_unsat| > {u_limit:g} V')
    return f'diverged at {where} (sample {sample}: {what} for {hold} samples)'
