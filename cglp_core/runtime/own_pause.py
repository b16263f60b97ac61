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
A stall wait that does not blame a peer for this process's own pause.

The controller (:class:`~cglp_core.runtime.sample_loop.SampleLoop`) and the
stage (:class:`~stage_sim.stepper.StageStepper`) each wait for the other's
message and report a stall after a time limit.  Both share this rule: a check
that comes more than ``max_gap`` after the previous one means this process
did not run (SIGSTOP, a starved CPU).  The wait then starts afresh at the
resume, and, until the next progress, it gets ``repair_s`` more than the
limit.  Why more: whatever the peer sent while this reader stood overflowed
its queues (the Fast DDS shared-memory port holds 512 messages), which
leaves a gap in the reliable topic's sequence numbers; the peer's later
resends are held back in order until the writer's next heartbeat repairs the
gap.  Fast DDS sends one every 3 s by default
(``eprosima::fastdds::rtps::WriterTimes::heartbeat_period = {3, 0}``), so a
resumed process may see nothing for up to 3 s while every peer is well.
"""

#: The longest a reliable DDS topic may hold back messages after a reader's
#: queue overflowed: Fast DDS' default writer heartbeat period, s.
TRANSPORT_REPAIR_S = 3.0


class OwnPause:
    """
    Tell a stall from this process's own pause.

    Parameters
    ----------
    repair_s : float
        Extra wait after an own pause, s (module notes).

    """

    def __init__(self, repair_s: float = TRANSPORT_REPAIR_S):
        self.repair_s = float(repair_s)
        self._t_check: float | None = None      # the previous check
        self._t_resume: float | None = None     # the latest own resume

    def reset(self) -> None:
        """Forget the previous check (a new activation starts its own timing)."""
        self._t_check = None
        self._t_resume = None

    def check(self, t: float, max_gap: float | None, t_progress: float) -> tuple[float, float]:
        """
        Account for a pause before the check at ``t``.

        Parameters
        ----------
        t : float
            Now, s.
        max_gap : float or None
            The longest normal time between two checks, s; None: never paused.
        t_progress : float
            When the caller's wait started (its last progress), s.

        Returns
        -------
        t_progress : float
            The start of the wait: the resume, if this process paused since.
        allowance : float
            ``repair_s`` while no progress came since an own resume, else 0.

        """
        last, self._t_check = self._t_check, t
        if max_gap is not None and last is not None and t - last > max_gap:
            self._t_resume = t
            t_progress = max(t_progress, t)
        resumed = self._t_resume is not None and t_progress <= self._t_resume
        return t_progress, (self.repair_s if resumed else 0.0)
