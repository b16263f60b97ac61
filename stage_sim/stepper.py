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
The stage's side of the sample protocol without ROS: commands in, samples out.

:class:`StageStepper` drives a :class:`stage_sim.physics.Stage` by the rules
of the ``stage_sim`` node, as plain method calls (times are arguments, so
tests decide when a stall happens); the node only decodes ``cglp/command``,
calls the stepper and publishes the :class:`Sample` it returns on
``cglp/encoder`` (stamped k).

Modes
    *lockstep*: :meth:`~StageStepper.start` gives y_0; a command stamped with
    the current sample k advances the physics one sample and gives y_{k+1}.
    A command for an earlier sample is a *duplicate*, for a later one
    *early*; both are counted and ignored.  Nothing is dropped: the run is
    deterministic and equals the offline simulator.

    Lockstep state machine (the whole protocol: ``doc/lockstep.md``)::

        start --> WAITING(0): y_0 sent
        WAITING(k) --u_k of this run (or untagged)--> step --> WAITING(k+1): y_{k+1}
        WAITING(k) --every resend_period_s without u_k--> y_k (and clock k) again
        WAITING(k) --lockstep_stall_timeout_s without u_k--> ERROR "controller stalled"
                   (before the run's first command: WARN "waiting for the first
                   command", and the ERROR only after STARTUP_GRACE_S)
        WAITING(k) --u_j, j != k, or of another run--> counted, ignored
        WAITING(n_samples) = FINISHED

    With ``recorder_window`` W > 0 the recorder paces the loop: after the step
    to k, y_k waits (HELD(k), nothing sent, no resends) while k is more than W
    samples ahead of the recorder's progress (:meth:`~StageStepper.on_recorded`,
    the newest sample it wrote on every topic it records), so a recorder slower
    than the loop slows the loop instead of losing samples::

        step to k, k - recorded > W --> HELD(k)
        HELD(k) --progress >= k - W--> WAITING(k): y_k sent
        HELD(k) --lockstep_stall_timeout_s without progress--> ERROR "recorder stalled"

    :meth:`~StageStepper.check` (called periodically) gives the sample to
    send again: whoever missed y_k -- a restarted or reconfigured controller,
    a lost message, a trajectory waiting for the clock -- gets it, and the
    controller answers a y_k it closed already with u_k again.  ``run`` (the
    node draws one per start) tags the samples, so a controller can tell this
    run from a stray or from an earlier run, and commands tagged with another
    run are ``foreign_commands``.  A call of :meth:`~StageStepper.check` long
    after the previous one (``max_gap``: this process was paused) starts the
    wait afresh, so a paused stage does not blame the controller.

    *realtime*: :meth:`~StageStepper.tick` (called on a timer) advances to
    ``floor((t - t0) fs)`` holding the latest command (several steps when the
    timer was late: the extra ones are *missed ticks*) and gives the newest
    y_k.  A command for an older sample than the newest one given is *late*
    (applied), one older than a command applied already a *duplicate*, one
    for a sample not given yet *early* (both ignored).  No command for
    ``stall_timeout_s``: hold 0 V and report (``command_stalls``); before
    the first command of the run it holds 0 V and reports only after
    ``STARTUP_GRACE_S``.

Either mode: a non-finite command is applied as 0 V (``nonfinite_commands``,
an ERROR event; the next good one is an OK event); commands before the start
or after the end, or undecodable, are ``ignored_commands``.  End-stop hits
and the end of the run (``n_samples``) are events too.

Examples
--------
>>> from stage_sim.physics import make_stage
>>> st = StageStepper(make_stage('nominal', 10e3), StepperConfig(fs=10e3, n_samples=2))
>>> st.start(t=0.0).k
0
>>> st.on_command(0, 1.0, t=0.0).k            # u_0 -> y_1
1
>>> st.on_command(0, 1.0, t=0.0) is None      # a duplicate: ignored
True
>>> st.on_command(1, 1.0, t=0.0) is None, st.finished
(True, True)

"""
from __future__ import annotations

import dataclasses
import math
from typing import Callable, NamedTuple

from cglp_core.errors import ParameterError
from cglp_core.runtime.own_pause import OwnPause, TRANSPORT_REPAIR_S

__all__ = ['StageStepper', 'StepperConfig', 'Sample', 'StageEvent', 'COUNTERS', 'OK', 'WARN',
           'ERROR', 'STARTUP_GRACE_S']

OK, WARN, ERROR = 0, 1, 2

#: Every counter of :meth:`StageStepper.status`.
COUNTERS = ('duplicate_commands', 'early_commands', 'late_commands', 'nonfinite_commands',
            'missed_ticks', 'saturated_samples', 'command_stalls', 'ignored_commands',
            'foreign_commands', 'resent_samples', 'recorder_holds', 'recorder_stalls')

#: Publication times kept for the latency of late commands.
_RING = 4096


class Sample(NamedTuple):
    """A measurement to publish: ``y`` (m) of sample ``k``."""

    k: int
    y: float


class StageEvent(NamedTuple):
    """
    A diagnostic: ``level`` (:data:`OK` or :data:`ERROR`), ``kind`` and its text.

    ``kind`` (``'end_stop'``, ``'command'``, ``'stall'``, ``'recovered'``,
    ``'finished'``) lets a caller throttle its log per fault kind.
    """

    level: int
    kind: str
    message: str


#: Before the first command of a run, a missing command is an ERROR only
#: after this long (s; and never sooner than the stall timeout): until then a
#: controller that is still starting, configuring or being discovered on a
#: loaded machine is not a fault, and the stage says it is waiting (WARN).
STARTUP_GRACE_S = 10.0

#: The largest ``recorder_window``, samples: 10 s of a 10 kHz loop.
MAX_RECORDER_WINDOW = 100_000


@dataclasses.dataclass(frozen=True)
class StepperConfig:
    """
    Settings of a :class:`StageStepper` (validated on construction).

    Parameters
    ----------
    fs : float
        Sampling frequency, Hz, in [1, 1e6].
    realtime : bool
        Step on :meth:`StageStepper.tick` (True) or on each command (lockstep).
    n_samples : int
        Stop after this many samples; 0 = run until stopped.
    stall_timeout_s : float
        Realtime: no command for this long holds 0 V, s, > 0.
    initial_position : float
        Start at rest here, m (finite).
    resend_period_s : float
        Lockstep: y_k is sent again after this long without u_k, s, in (0, 60].
    lockstep_stall_timeout_s : float
        Lockstep: no u_k for this long is a controller stall (an ERROR), s, in (0, 3600].
    pause_repair_s : float
        Lockstep: after this process's own pause, the stall limit is this much
        longer until a command comes, s, in [0, 3600]
        (:mod:`cglp_core.runtime.own_pause`).
    recorder_window : int
        Lockstep: y_k waits while k is more than this many samples ahead of the
        recorder's progress, in [0, 100000]; 0 = the recorder does not pace
        the loop.  Keep it below the history the publishers keep for a
        reader that does not acknowledge (a paused recorder process): the
        ROS nodes' 1000 messages a topic (``cglp_ros.wire.topics.QOS_DEPTH``).

    """

    fs: float = 10e3
    realtime: bool = False
    n_samples: int = 0
    stall_timeout_s: float = 1e-3
    initial_position: float = 0.0
    resend_period_s: float = 0.1
    lockstep_stall_timeout_s: float = 1.0
    pause_repair_s: float = TRANSPORT_REPAIR_S
    recorder_window: int = 0

    def __post_init__(self):
        fs = self.fs
        if isinstance(fs, bool) or not isinstance(fs, (int, float)) or not 1.0 <= fs <= 1e6:
            raise ParameterError(f'fs must be a number in [1, 1e6] Hz, got {fs!r}')
        n = self.n_samples
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise ParameterError(f'n_samples must be an integer >= 0, got {n!r}')
        s = self.stall_timeout_s
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not 0.0 < s < math.inf:
            raise ParameterError(f'stall_timeout_s must be a number in (0, inf) s, got {s!r}')
        x = self.initial_position
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise ParameterError(f'initial_position must be a finite number (m), got {x!r}')
        for name, hi in (('resend_period_s', 60.0), ('lockstep_stall_timeout_s', 3600.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 < v <= hi:
                raise ParameterError(f'{name} must be a number in (0, {hi:g}] s, got {v!r}')
        v = self.pause_repair_s
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v <= 3600.0:
            raise ParameterError(f'pause_repair_s must be a number in [0, 3600] s, got {v!r}')
        w = self.recorder_window
        if isinstance(w, bool) or not isinstance(w, int) or not 0 <= w <= MAX_RECORDER_WINDOW:
            raise ParameterError(f'recorder_window must be an integer in [0, '
                                 f'{MAX_RECORDER_WINDOW}] samples, got {w!r}')
        object.__setattr__(self, 'fs', float(fs))
        object.__setattr__(self, 'realtime', bool(self.realtime))


def _ignore(event: StageEvent) -> None:
    pass


class StageStepper:
    """
    The stage's sample protocol on a :class:`~stage_sim.physics.Stage` (module notes).

    Parameters
    ----------
    stage : stage_sim.physics.Stage
        The physics (owned: reset to ``initial_position`` here).
    config : StepperConfig
    report : callable, optional
        ``report(event)`` for every :class:`StageEvent`.
    run : str
        This run's id (lockstep: the node draws one per start,
        :func:`cglp_ros.wire.stamps.new_run_id`); '' = untagged.

    Attributes
    ----------
    k : int
        The current sample (the newest measurement given is y_k).
    started, finished : bool
    y : float
        The newest measurement, m.
    counts : dict
        The counters (:data:`COUNTERS`).
    fault : str
        The current fault ('' when none).

    """

    def __init__(self, stage, config: StepperConfig | None = None,
                 report: Callable[[StageEvent], None] | None = None, run: str = ''):
        config = StepperConfig() if config is None else config
        if not isinstance(config, StepperConfig):
            raise ParameterError(f'config must be a StepperConfig, got {type(config).__name__}')
        if not callable(getattr(stage, 'kernel', None)):
            raise ParameterError(f'stage must be a stage_sim.physics.Stage, '
                                 f'got {type(stage).__name__}')
        self.stage = stage
        self.config = config
        self.report = _ignore if report is None else report
        self.fs = config.fs
        self.realtime = config.realtime
        self.n_samples = config.n_samples
        self.stall_timeout_s = config.stall_timeout_s
        self._step_fn, self._state, self._kparams = stage.kernel()
        self.k = 0
        self.started = False
        self.finished = False
        self.u_held = 0.0
        self.t0 = 0.0
        self._pub_time = [0.0] * _RING
        self._last_cmd_time = 0.0
        self._last_cmd_k = -1
        self.counts = dict.fromkeys(COUNTERS, 0)
        self._hits_reported = 0
        self.fault = ''
        self._stalled = False
        self._exchanged = False                 # a command of this run was applied
        self._waiting_reported = False          # the start-up WARN went out
        self.last_latency: float | None = None  # of the last command applied, s
        self.run = str(run)
        self._t_wait = 0.0                      # lockstep: y_k went out (first time)
        self._t_sent = 0.0                      # lockstep: y_k went out (last time)
        self._own_pause = OwnPause(config.pause_repair_s)
        self.recorded_k = -1                    # the recorder's progress (-1: none yet)
        self.held = False                       # y_k waits for the recorder
        self._t_held = 0.0
        self._recorder_stalled = False
        stage.reset(config.initial_position)
        self.y = stage.measure()

    def set_stall_timeout(self, seconds: float) -> None:
        """
        Change the realtime command stall timeout, s (> 0).

        Raises
        ------
        cglp_core.errors.ParameterError
            Not a positive finite number (nothing changes).

        """
        self.config = dataclasses.replace(self.config, stall_timeout_s=seconds)
        self.stall_timeout_s = self.config.stall_timeout_s

    # ------------------------------------------------------------ events
    def _report(self, level: int, kind: str, message: str) -> None:
        if level != WARN:                # a WARN (waiting) is news, not a fault
            self.fault = '' if level == OK else message
        self.report(StageEvent(level, kind, message))

    # ------------------------------------------------------------ samples
    def start(self, t: float) -> Sample | None:
        """Start the run at time ``t``; returns y_0 (None if started already)."""
        if self.started:
            return None
        self.started = True
        self.t0 = t
        self._last_cmd_time = t
        self._t_wait = self._t_sent = t
        return self._sample(t)

    def _sample(self, t: float) -> Sample:
        self._pub_time[self.k % _RING] = t
        return Sample(self.k, self.y)

    def published(self, t: float) -> None:
        """Record that the newest sample went out at ``t`` (the command latency starts there)."""
        self._pub_time[self.k % _RING] = t

    def _advance(self, u: float) -> None:
        """One physics sample with ``u`` held (the numba kernel of Stage.step)."""
        self.y = self._step_fn(self._state, self._kparams, u)
        self.k += 1
        st = self.stage
        if st.saturated:
            self.counts['saturated_samples'] += 1
        if st.end_stop_hits != self._hits_reported:
            self._hits_reported = st.end_stop_hits
            limit = getattr(getattr(st, 'config', None), 'end_stop', math.nan)
            self._report(ERROR, 'end_stop', f'end stop hit at sample {self.k} (position '
                         f'{st.position():.6g} m, limit +/-{limit:g} m); '
                         f'{self._hits_reported} hit(s)')
        if self.n_samples and self.k >= self.n_samples:
            self.finished = True
            self._report(OK, 'finished', f'finished {self.k} samples')

    def on_garbage(self) -> None:
        """Count an undecodable command as ignored."""
        self.counts['ignored_commands'] += 1

    def on_command(self, j: int, u: float, t: float, run: str = '') -> Sample | None:
        """
        Command ``u`` (V) stamped with sample ``j`` of run ``run`` arrived at ``t``.

        Returns the next measurement to publish (lockstep), else None.  A
        command tagged with another run than this one is ignored
        (``foreign_commands``); an untagged one ('') is taken.
        """
        self.last_latency = None
        if not self.started or self.finished:
            self.counts['ignored_commands'] += 1
            return None
        if run and run != self.run:                     # for another run of the stage
            self.counts['foreign_commands'] += 1
            return None
        if u - u != 0.0:                                # NaN or inf: 0 V
            self.counts['nonfinite_commands'] += 1
            self._report(ERROR, 'command',
                         f'non-finite command {u!r} for sample {j}: applying 0 V')
            u = 0.0
        elif self.fault.startswith('non-finite'):
            self._report(OK, 'recovered', f'good command again at sample {j}')
        if self.realtime:
            self._command_realtime(j, u, t)
            return None
        k = self.k
        self.last_latency = None
        if j != k:
            self.counts['duplicate_commands' if j < k else 'early_commands'] += 1
            return None
        self.last_latency = t - self._pub_time[k % _RING]
        self._advance(u)
        self._exchanged = True
        self._t_wait = self._t_sent = t
        if self._stalled:
            self._stalled = False
            self._report(OK, 'recovered', f'commands again at sample {k}')
        if self.finished:
            return None
        if self._ahead_of_recorder():
            self.held = True
            self._t_held = t
            self.counts['recorder_holds'] += 1
            return None
        return self._sample(t)

    def _ahead_of_recorder(self) -> bool:
        w = self.config.recorder_window
        return w > 0 and not self.realtime and self.k - self.recorded_k > w

    def on_recorded(self, j: int, t: float) -> Sample | None:
        """
        Take the recorder's progress at ``t``: it has written every sample up to ``j``.

        Returns the held measurement to publish now, if the loop waited for
        the recorder and may go on, else None.  The newest progress counts, even
        an older one: after a restart of this stage the recorder's newest
        samples are of the new run.
        """
        self.recorded_k = j
        if not self.held or self._ahead_of_recorder():
            return None
        self.held = False
        self._t_wait = self._t_sent = t
        if self._recorder_stalled:
            self._recorder_stalled = False
            self._report(OK, 'recovered', f'the recorder caught up: sample {self.k} goes out')
        return self._sample(t)

    def check(self, t: float, controller_present: bool = True,
              max_gap: float | None = None) -> Sample | None:
        """
        Lockstep, called periodically: the sample to send again, if it is time.

        y_k goes out again every ``resend_period_s`` while u_k has not come
        (whoever missed it -- a restarted controller or trajectory, a lost
        message -- gets it now).  No u_k for ``lockstep_stall_timeout_s`` is a
        controller stall: one ERROR naming the controller (``controller_present``:
        whether anything publishes commands), an OK when commands come again.
        A call more than ``max_gap`` s after the previous one means this
        process did not run (paused, starved): the wait starts afresh, with
        ``pause_repair_s`` more until a command comes
        (:mod:`cglp_core.runtime.own_pause`), so a paused stage does not
        blame the controller when it resumes.
        """
        if self.realtime or not self.started or self.finished:
            self._own_pause.check(t, max_gap, self._t_wait)
            return None
        if self.held:
            return self._check_held(t, max_gap)
        self._t_wait, allowance = self._own_pause.check(t, max_gap, self._t_wait)
        waited = t - self._t_wait
        c = self.config
        limit = c.lockstep_stall_timeout_s + allowance
        if not self._exchanged:
            if waited > limit and not self._waiting_reported:
                self._waiting_reported = True
                self._report(WARN, 'waiting', f'waiting for the first command (sample '
                             f'{self.k}) for {waited:.3g} s; y_{self.k} sent again every '
                             f'{c.resend_period_s:g} s')
            limit = max(limit, STARTUP_GRACE_S)
        if waited > limit and not self._stalled:
            self._stalled = True
            self.counts['command_stalls'] += 1
            who = ('the controller does not answer (inactive, paused, or waiting for its '
                   'reference)' if controller_present else
                   'no controller: nothing publishes commands')
            self._report(ERROR, 'stall', f'controller stalled: no command for sample '
                         f'{self.k} for {waited:.3g} s: {who}; waiting (y_{self.k} sent '
                         f'again every {c.resend_period_s:g} s)')
        if t - self._t_sent < c.resend_period_s:
            return None
        self._t_sent = t
        self.counts['resent_samples'] += 1
        return Sample(self.k, self.y)

    def _check_held(self, t: float, max_gap: float | None) -> None:
        """HELD(k): y_k has not gone out, so nothing is resent; a stall names the recorder."""
        self._t_held, allowance = self._own_pause.check(t, max_gap, self._t_held)
        waited = t - self._t_held
        if waited > self.config.lockstep_stall_timeout_s + allowance \
                and not self._recorder_stalled:
            self._recorder_stalled = True
            self.counts['recorder_stalls'] += 1
            progress = ('no progress from the recorder yet' if self.recorded_k < 0 else
                        f'the recorder wrote up to sample {self.recorded_k}')
            self._report(ERROR, 'recorder', f'recorder stalled: {progress}; the loop holds '
                         f'y_{self.k} for {waited:.3g} s until it is within recorder_window '
                         f'{self.config.recorder_window} (killed, paused, or its disk is '
                         f'slow)')
        return None

    def _command_realtime(self, j: int, u: float, t: float) -> None:
        self.last_latency = None
        if j < self._last_cmd_k:                        # older than one applied already
            self.counts['duplicate_commands'] += 1
            return
        if j > self.k:
            self.counts['early_commands'] += 1
            return
        if j < self.k:
            self.counts['late_commands'] += 1
        if self.k - j < _RING:
            self.last_latency = t - self._pub_time[j % _RING]
        self._last_cmd_k = j
        self._last_cmd_time = t
        self._exchanged = True
        self.u_held = u
        if self._stalled:
            self._stalled = False
            self._report(OK, 'recovered', f'commands again at sample {self.k}')

    def tick(self, t: float) -> Sample | None:
        """Realtime: advance to ``floor((t - t0) fs)``; returns the newest sample, if any."""
        if self.finished or not self.started:
            return None
        target = int((t - self.t0) * self.fs)
        n = target - self.k
        if n <= 0:
            return None
        if self.n_samples:
            n = min(n, self.n_samples - self.k)      # no ticks are missed after the end
        if n > 1:
            self.counts['missed_ticks'] += n - 1
        limit = self.stall_timeout_s if self._exchanged else \
            max(self.stall_timeout_s, STARTUP_GRACE_S)
        if t - self._last_cmd_time > limit:
            if not self._stalled:
                self._stalled = True
                self.counts['command_stalls'] += 1
                self._report(ERROR, 'stall',
                             f'no command for {1e3 * (t - self._last_cmd_time):.3g} ms '
                             f'(> {self.stall_timeout_s * self.fs:g} sample periods): '
                             'holding 0 V')
            self.u_held = 0.0
        for _ in range(n):
            self._advance(self.u_held)
            if self.finished:
                return None
        return self._sample(t)

    # ------------------------------------------------------------ status
    def status(self) -> dict:
        """State and counters: a fresh dict."""
        st = self.stage
        return dict(sample=self.k, started=self.started, finished=self.finished,
                    position_m=st.position(), measurement_m=self.y,
                    end_stop_hits=st.end_stop_hits, at_end_stop=st.at_end_stop, **self.counts)
