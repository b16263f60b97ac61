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
The experiment reference in blocks: r_k, dr/dt and u_ff,k for any k in bounded memory.

:func:`cglp_core.sim.experiment.experiment_signals` builds the whole run at
once (what the offline simulation needs); :class:`ReferenceStream` gives the
same numbers block by block, so a reference of any ``duration`` takes the
memory of two blocks plus one triangle period:

* the position is periodic: r_k is one period's samples indexed by
  ``k mod period`` (then the final rest position), the values
  :func:`cglp_core.sim.trajectory.triangle` copies into every period;
* the feedforward :func:`cglp_core.sim.feedforward.inverse_model_feedforward`
  is an IIR filter: each block continues from the filter state the previous
  block ended in (``scipy.signal.lfilter`` with ``zi``), the same operations
  in the same order as one call over the whole run;
* the velocity is ``numpy.gradient(r) fs`` (central differences, one-sided
  at the two ends), from r_{k-1} and r_{k+1}.

So every value equals the one-shot arrays to the bit.  Blocks are made on
demand: going forward continues the filter; a block behind the two cached
ones (a stage restart back to sample 0, say) runs the filter again from the
start, block by block (time, not memory).  After the run the last position
and feedforward are held, velocity 0.
"""
from __future__ import annotations

import numpy as np

__all__ = ['ReferenceStream', 'DEFAULT_BLOCK']

#: Samples per block (0.8 s at 10 kHz).
DEFAULT_BLOCK = 8192


class ReferenceStream:
    """
    ``(r, v, u_ff)`` of sample k of an experiment, computed in blocks.

    Parameters
    ----------
    config : cglp_core.sim.experiment.ExperimentConfig
        The experiment (``test``, ``duration``, ``fs``, ``amplitude_pp``, ``period``).
    block : int
        Samples per block, >= 2.

    Attributes
    ----------
    n : int
        Samples of the run (``config.samples``).

    Examples
    --------
    >>> from cglp_core.sim.experiment import ExperimentConfig, experiment_signals
    >>> cfg = ExperimentConfig(test='tracking', duration=0.5, fs=10e3, skip_s=0.0)
    >>> s = ReferenceStream(cfg, block=1000)
    >>> r, u_ff, _ = experiment_signals(cfg)
    >>> bool(s[4321][0] == r[4321] and s[4321][2] == u_ff[4321])
    True

    """

    def __init__(self, config, block: int = DEFAULT_BLOCK):
        from cglp_core.errors import ParameterError
        if isinstance(block, bool) or not isinstance(block, (int, np.integer)) or block < 2:
            raise ParameterError(f'block must be an integer >= 2, got {block!r}')
        self.block = int(block)
        self.fs = float(config.fs)
        self.n = int(config.samples)
        self.zero = config.test == 'precision'
        self._cache: dict[int, tuple[list, list, list]] = {}    # the two newest blocks
        self._order: list[int] = []
        self._held: tuple[float, float, float] | None = None
        if self.zero:
            return
        import scipy.signal

        from cglp_core.sim.feedforward import feedforward_filter
        from cglp_core.sim.trajectory import triangle
        one = triangle(config.amplitude_pp, period=config.period, fs=config.fs)
        per = len(one)                          # one period and its closing sample
        self._period = per - 1
        self._pattern = np.ascontiguousarray(one.pos[:self._period], dtype=float)
        periods = max(1, -(-self.n // per))
        # experiment_signals: `periods` periods and their closing sample, then the final
        # rest position (the closing sample's value) up to n
        self._periodic_end = periods * self._period + 1
        Fd = feedforward_filter(config.fs)
        self._b = np.asarray(Fd.num[0][0], dtype=float)
        self._a = np.asarray(Fd.den[0][0], dtype=float)
        self._lfilter = scipy.signal.lfilter
        self._z0 = scipy.signal.lfilter_zi(self._b, self._a) * self._pattern[0]
        self._seq = 0                           # the block the filter state is at the start of
        self._z = self._z0

    # ------------------------------------------------------------ positions
    def positions(self, k0: int, k1: int) -> np.ndarray:
        """r_k for ``k0 <= k < k1`` (0 <= k0 <= k1 <= n), m."""
        if self.zero:
            return np.zeros(k1 - k0)
        k = np.arange(k0, k1)
        phase = np.where(k < self._periodic_end, k % self._period, 0)
        return self._pattern[phase]

    # ------------------------------------------------------------ blocks
    def _filter_to(self, c: int) -> None:
        """Advance the feedforward state to the start of block ``c``."""
        if c < self._seq:                        # behind: from the start again
            self._seq, self._z = 0, self._z0
        B, lf, b, a = self.block, self._lfilter, self._b, self._a
        while self._seq < c:
            k0 = self._seq * B
            _, self._z = lf(b, a, self.positions(k0, min(k0 + B, self.n)), zi=self._z)
            self._seq += 1

    def arrays(self, c: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Compute ``(r, v, u_ff)`` of block ``c`` (samples ``c block`` .. on, within the run).

        Cheapest in order (the filter continues); a block behind the last one
        computed runs the filter from the start again.
        """
        B, n, fs = self.block, self.n, self.fs
        k0, k1 = c * B, min(c * B + B, n)
        if self.zero:
            zeros = np.zeros(k1 - k0)
            return zeros, zeros, zeros
        # r with one neighbour each side (where the run has one) for the central differences
        lo, hi = max(k0 - 1, 0), min(k1 + 1, n)
        rr = self.positions(lo, hi)
        r = rr[k0 - lo:k0 - lo + (k1 - k0)]
        v = np.empty(k1 - k0)
        if n > 1:
            # numpy.gradient: (f[k+1] - f[k-1]) / 2.0 inside, (f[1] - f[0]) / 1.0 and
            # (f[n-1] - f[n-2]) / 1.0 at the ends; then times fs (as the one-shot array)
            i = np.arange(k0, k1)
            nxt = rr[np.minimum(i + 1, n - 1) - lo]
            prv = rr[np.maximum(i - 1, 0) - lo]
            inner = (i > 0) & (i < n - 1)
            v[:] = np.where(inner, (nxt - prv) / 2.0, (nxt - prv) / 1.0) * fs
        else:
            v[:] = 0.0
        self._filter_to(c)
        ff, self._z = self._lfilter(self._b, self._a, r, zi=self._z)
        self._seq = c + 1
        return r, v, ff

    def block_values(self, c: int) -> tuple[list, list, list]:
        """``(r, v, u_ff)`` lists of block ``c`` (samples ``c block`` .. on, within the run)."""
        got = self._cache.get(c)
        if got is None:
            got = tuple(a.tolist() for a in self.arrays(c))     # fast scalar access
            self._cache[c] = got
            self._order.append(c)
            if len(self._order) > 2:
                del self._cache[self._order.pop(0)]
        return got

    def __getitem__(self, k: int) -> tuple[float, float, float]:
        """``(r_k, dr/dt_k, u_ff,k)``; after the run the last r and u_ff, velocity 0."""
        if k >= self.n:
            if self._held is None:
                r, _, ff = self.block_values((self.n - 1) // self.block)
                self._held = (r[-1], 0.0, ff[-1])
            return self._held
        c = k // self.block
        r, v, ff = self.block_values(c)
        i = k - c * self.block
        return r[i], v[i], ff[i]
