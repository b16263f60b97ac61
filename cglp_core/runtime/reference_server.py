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
The trajectory's side of the sample protocol without ROS: stage clock in, reference ranges out.

:class:`ReferenceServer` decides which references r_k the ``trajectory`` node
publishes; the node decodes ``cglp/clock`` and publishes the samples of the
range it returns.  The reference r_k is a function of k alone
(:class:`cglp_core.sim.reference_stream.ReferenceStream`), so any range can be
served again at any time.

Rules (``doc/lockstep.md``), with P = ``preview``:

* *start*: P samples from the newest clock sample seen (0 if none);
* *pacing*: a clock k that advances publishes up to k + P once at least
  ``burst`` (P/2) new samples are due;
* *served again*: a clock k equal to the newest one (the lockstep stage sends
  y_k and clock k again while u_k does not come) publishes r_k ..
  r_{k+RESEND-1} again -- whoever waits (a restarted or reconfigured
  controller, a lost reference) gets them, and the pacing follows as the
  clock advances; a clock that goes back (a new stage run) or past what was
  published (a restarted trajectory) publishes the whole preview from k.

Examples
--------
>>> s = ReferenceServer(preview=10)
>>> s.start(), s.on_clock(0), s.on_clock(1), s.on_clock(5)
((0, 10), None, None, (10, 15))
>>> s.on_clock(5)                      # the stage waits at 5: served again
(5, 13)

"""
from __future__ import annotations

__all__ = ['ReferenceServer', 'RESEND']

#: References served again when the clock repeats its sample.
RESEND = 8


class ReferenceServer:
    """
    Which references to publish for the stage clock (see the module notes).

    Parameters
    ----------
    preview : int
        P: samples published ahead of the clock, >= 1.

    Attributes
    ----------
    next_k : int
        First sample not published yet (since the last range served again).
    clock_k : int
        Newest clock sample (0 before the first).
    clock_seen, started : bool
    resends : int
        Clock samples that asked for their references again.

    """

    def __init__(self, preview: int):
        from cglp_core.errors import ParameterError
        if isinstance(preview, bool) or not isinstance(preview, int) or preview < 1:
            raise ParameterError(f'preview must be an integer >= 1, got {preview!r}')
        self.preview = preview
        self.burst = max(1, preview // 2)
        self.next_k = 0
        self.clock_k = 0
        self.clock_seen = False
        self.started = False
        self.resends = 0

    def _serve(self, k0: int, k1: int) -> tuple[int, int]:
        self.next_k = k1
        return k0, k1

    def start(self) -> tuple[int, int] | None:
        """Start serving: the first range (None if started already)."""
        if self.started:
            return None
        self.started = True
        return self._serve(self.clock_k, self.clock_k + self.preview)

    def on_clock(self, k: int) -> tuple[int, int] | None:
        """Clock sample ``k`` arrived: the range ``[k0, k1)`` to publish, or None."""
        if k < 0:
            return None
        repeat = self.clock_seen and k == self.clock_k     # the stage sent it again
        back = self.clock_seen and k < self.clock_k        # a new stage run
        self.clock_k = k
        self.clock_seen = True
        if not self.started:
            return None
        if repeat or back or k > self.next_k:
            self.resends += repeat or back
            return self._serve(k, k + (min(self.preview, RESEND) if repeat else self.preview))
        if k + self.preview - self.next_k >= self.burst:
            return self._serve(self.next_k, k + self.preview)
        return None
