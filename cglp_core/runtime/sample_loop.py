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
The controller's sample protocol without ROS: stamps in, commands out.

:class:`SampleLoop` is everything the ``controller`` node does per message,
as plain method calls, so every rule runs (and is tested) without DDS and a
real-time runner can reuse it.  The node only decodes messages, calls
:meth:`SampleLoop.on_measurement` / :meth:`SampleLoop.on_reference` /
:meth:`SampleLoop.check_stall` and publishes the :class:`Command` they return.
Times are arguments (seconds on any monotonic clock): nothing here reads a
clock, so a test decides exactly when a stall happens.

Per sample (the loop order of :func:`cglp_core.sim.simulate.simulate`, so a
lockstep run reproduces the offline simulation to the bit)::

    y_fb = y_k + n_k              (n_k: injected precision-test noise)
    u_k  = ctrl.step(r_k - y_fb, u_ff,k)
    e_k  = r_k - y_k

Lockstep state machine (the whole protocol, with the stage's and the
trajectory's sides: ``doc/lockstep.md``)::

    NO RUN --(a run's sample seen twice; an untagged one at once)--> CLOSED(k-1)
    CLOSED(k-1) --y_k--> WAITING_REF(k) --r_k--> u_k, e_k --> CLOSED(k)
    CLOSED(k)   --y_k again (the stage did not get u_k)--> u_k again (resent)
    WAITING_REF(k) --no r_k for stall_timeout_s--> ERROR "trajectory stalled", waits on
    CLOSED(k-1) --no y_k for stall_timeout_s--> ERROR "stage stalled", waits on
    any --another run's sample seen twice--> stage restart: CLOSED(-1) of that run

Protocol rules
    *Runs.*  ``on_measurement(..., run)`` takes the stage's run id (the
    encoder's ``header.frame_id``; '' for an untagged publisher).  The loop
    follows one run: a sample of another run is a *candidate* and is taken
    only when that run sends again (the same k, the lockstep stage's resend,
    or a later one within the window), so a one-off stray, stale, future- or
    zero-stamped sample never becomes the sample the loop waits for
    (``foreign_samples``).  Adopting a new run after samples of another is a
    stage restart (below); the old run is retired, and its samples are
    ignored with one ERROR (two stages on one axis).  The first untagged
    sample is adopted at once (stamps alone, as before run ids).

    *Stamps.*  A sample index below 0, beyond the int32 seconds a ROS stamp
    holds, or (with a run length) at or beyond the run is counted
    (``invalid_stamps`` / ``invalid_reference_stamps``) and ignored.

    *Order.*  ``k`` not after the last sample taken: a *duplicate* (the same
    k) or *out of order*, counted and ignored.  Lockstep, tagged run: a
    duplicate of the sample closed last is the stage sending it again because
    u_k did not reach it, so the command goes out again (``resent_commands``,
    :attr:`Command.resent`).  Untagged samples only: a *stage restart* is k
    back to 0 after at least ``restart_gap_s`` without any measurement (or
    after :meth:`SampleLoop.resync`); a tagged stage's restart is a new run.
    Meanwhile references for samples
    already closed are kept (they may be the new run's).  A restart drops the
    references after the old run's last sample (its preview), resets the
    controller and the divergence history (a new run starts from rest, as on
    activation), counts ``restarts`` and reports a WARN; the loop continues
    from sample 0.

    *Window.*  Once a sample was taken, only ``k`` up to ``window`` samples
    after it is accepted; anything further is counted
    (``out_of_window_samples``) and ignored, so one sample stamped far ahead
    can never make the loop discard the real next one.  Lockstep uses a
    window of 1 (the stage publishes y_{k+1} only after u_k).  With
    ``follow_jumps`` (realtime: the stage really can jump when its timer was
    late) ``JUMP_CONFIRM`` consecutive out-of-window samples, each within the
    window of the one before, move the loop there (a WARN).  After
    construction, :meth:`reset`, :meth:`resync` and an activation that has no
    waiting sample the next sample after the last one taken is accepted
    however far ahead (it defines the run; gaps still count as missed).

    *References* are buffered by k (bounded: the newest
    ``reference_capacity`` by index once twice that many are buffered).
    Lockstep waits for r_k; realtime uses r_k if it is there, else the newest
    reference if it is at most ``stall_samples`` samples old (a *late*
    reference), else the trajectory has stalled.

    *Gaps* between samples taken are counted as ``missed_samples`` (realtime:
    also a waiting sample overtaken by a newer one).

Faults
    Non-finite y_k, r_k or u_ff,k: 0 V, the controller state is not touched,
    an ERROR event; recovery (an OK event) at the next good sample.  An index
    the injected noise cannot reach (a driver stamping with wall time): the
    same.  A non-finite controller output resets the controller state (0 V).
    Stall (:meth:`SampleLoop.check_stall`): no progress (a sample taken or
    closed) for ``stall_timeout_s``, one ERROR event per stall naming the
    peer.  Realtime: 0 V for the waiting sample (trajectory stall) or stamped
    with the last sample (stage stall).  Lockstep: no command at all -- the
    stage stands while it waits, a 0 V would change the run, and a 0 V
    stamped k could overtake a resent u_k; the loop waits, and the run goes
    on unchanged when the input comes.  No stall is reported before the first
    sample of the configuration closed, nor for the time the calling process
    itself did not run (``max_gap``) and the transport's repair after it
    (``pause_repair_s``).  A faulted sample gets
    its 0 V command and no error sample (``Command.e is None``); the counter
    ``faulted_samples`` tells a short error record apart from a divergence.
    Divergence (:class:`~cglp_core.runtime.divergence.DivergenceMonitor`):
    0 V, ``Command.diverged`` and an ERROR event; the loop deactivates itself
    (the node then makes the lifecycle transition).

Activation
    While inactive the loop keeps the references and the newest measurement;
    :meth:`SampleLoop.activate` resets the controller and the counters and
    continues from that measurement (a lockstep stage waiting for its command
    resumes).  A measurement that went back while inactive is a stage restart:
    the references after the old run's last sample (its preview) are dropped.
    :meth:`SampleLoop.deactivate` commands 0 V for the waiting sample
    (consumed: a lockstep stage steps on and its next sample waits for the next
    activation).

Examples
--------
>>> from cglp_core.runtime.controller import RuntimeController
>>> loop = SampleLoop(RuntimeController.from_params('linear', backend='python'),
...                   LoopConfig(fs=10e3, lockstep=True))
>>> loop.activate(t=0.0) is None
True
>>> loop.on_measurement(0, 0.0, t=0.0) is None       # waits for r_0
True
>>> cmd = loop.on_reference(0, 1e-6, 0.0, t=0.0)
>>> cmd.k, cmd.e, bool(cmd.u > 0.0)
(0, 1e-06, True)
>>> loop.on_measurement(0, 0.0, t=0.0) is None       # a duplicate: ignored
True
>>> loop.status()['duplicate_samples']
1

"""
from __future__ import annotations

import dataclasses
import math
import queue
import threading
from typing import Callable, NamedTuple

from cglp_core.errors import ParameterError
from cglp_core.runtime.divergence import divergence_message, DivergenceMonitor
from cglp_core.runtime.own_pause import OwnPause, TRANSPORT_REPAIR_S
import numpy as np

__all__ = ['SampleLoop', 'LoopConfig', 'Command', 'Event', 'MeasurementNoise',
           'BackgroundRedesign', 'OK', 'WARN', 'ERROR', 'COUNTERS', 'max_sample_index',
           'JUMP_CONFIRM']

#: Event levels (the values of ``diagnostic_msgs/DiagnosticStatus``).
OK, WARN, ERROR = 0, 1, 2

#: Consecutive in-order out-of-window samples that move a ``follow_jumps`` loop there.
JUMP_CONFIRM = 3

#: Largest seconds value of a ``builtin_interfaces/Time`` stamp (int32).
_INT32_MAX = 2 ** 31 - 1

#: Every counter of :meth:`SampleLoop.status`, zeroed at each activation.
COUNTERS = ('duplicate_samples', 'out_of_order_samples', 'out_of_window_samples',
            'missed_samples', 'invalid_stamps', 'garbage_measurements', 'restarts',
            'foreign_samples', 'resent_commands',
            'late_references', 'duplicate_references', 'invalid_reference_stamps',
            'garbage_references', 'nonfinite_measurements', 'nonfinite_references',
            'nonfinite_commands', 'stalls', 'saturated_samples', 'faulted_samples')


def max_sample_index(fs: float) -> int:
    """
    Return the largest ``k`` whose stamp ``k / fs`` fits the int32 seconds of a ROS stamp.

    Rounding a stamp to nanoseconds never carries it past the next second, so
    ``k / fs < 2**31 - 1`` is safe with a margin of one second.
    """
    return int(math.floor(_INT32_MAX * float(fs))) - 1


class Command(NamedTuple):
    """
    What to publish for sample ``k``.

    Attributes
    ----------
    k : int
        Sample index (stamp ``k / fs``).
    u : float
        Command, V (0.0 for a faulted sample; always finite).
    e : float or None
        The error ``r_k - y_k`` to publish, m; None for a faulted sample
        (no error sample is published for it).
    t_sample : float or None
        Arrival time of y_k (the latency runs from there); None for a 0 V
        command that closes no sample (stage stall, deactivation).
    diverged : bool
        The divergence monitor tripped at this sample (``u`` is 0 V and the
        loop is now inactive).
    resent : bool
        Lockstep: the command of a sample closed already, sent again because
        the stage sent that sample again (it did not get the command).  The
        error sample of a resent command was published the first time.

    """

    k: int
    u: float
    e: float | None
    t_sample: float | None = None
    diverged: bool = False
    resent: bool = False


class Event(NamedTuple):
    """
    A diagnostic: ``level`` (:data:`OK`, :data:`WARN`, :data:`ERROR`), ``kind`` and text.

    ``kind`` names the fault family (``'input'``, ``'index'``, ``'command'``,
    ``'stall'``, ``'divergence'``, ``'restart'``, ``'jump'``, ``'recovered'``,
    ``'finished'``) so a caller can throttle its log per kind.
    """

    level: int
    kind: str
    message: str


def _number(value, name: str, lo: float, hi: float, lo_open: bool = False,
            unit: str = '') -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if isinstance(value, bool) or not (lo < v if lo_open else lo <= v) or not v <= hi:
        rng = f'{"(" if lo_open else "["}{lo:g}, {hi:g}]'
        raise ParameterError(f'{name} must be a number in {rng}{" " + unit if unit else ""}, '
                             f'got {value!r}')
    return v


def _integer(value, name: str, lo: int, hi: float) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) \
            or not lo <= value <= hi:
        raise ParameterError(f'{name} must be an integer in [{lo}, {hi:g}], got {value!r}')
    return int(value)


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """
    The settings of a :class:`SampleLoop` (validated on construction).

    Parameters
    ----------
    fs : float
        Sampling frequency, Hz, in [1, 1e6].
    lockstep : bool
        Lockstep (wait for r_k) or realtime (hold the newest reference).
    n_samples : int
        Run length in samples; 0 = unlimited.  Stamps at or beyond it are
        invalid, and no stage stall is reported after the last sample.
    stall_timeout_s : float
        Time without input that is a stall, s, in (0, 3600].
    stall_samples : float
        Realtime: the newest reference may be this many samples old before
        the trajectory counts as stalled, in [1, 1e6].
    e_limit, u_limit : float
        Divergence limits on ``|e|`` (m) and ``|u_unsat|`` (V), > 0.
    hold_samples : int
        Consecutive samples beyond a limit that are a divergence, >= 1.
    noise_amplitude : float
        Injected measurement noise half-width, m, in [0, 1e-3].
    noise_seed : int
        Its seed, >= 0.
    window : int or None
        Samples after the last one taken that are accepted, >= 1; None: 1 in
        lockstep, ``max(100, 10 stall_samples)`` in realtime.
    follow_jumps : bool or None
        Follow a confirmed jump beyond the window; None: realtime only.
    reference_capacity : int
        References kept when pruning the buffer, >= 1.
    restart_gap_s : float
        Quiet time after which sample 0 is a stage restart, s, in (0, 3600].
    pause_repair_s : float
        After this process's own pause, the stall limit is this much longer
        until input comes, s, in [0, 3600]: the transport's repair of what
        overflowed while paused (:mod:`cglp_core.runtime.own_pause`).

    """

    fs: float = 10e3
    lockstep: bool = True
    n_samples: int = 0
    stall_timeout_s: float = 1.0
    stall_samples: float = 10.0
    e_limit: float = 1e-3
    u_limit: float = 200.0
    hold_samples: int = 100
    noise_amplitude: float = 0.0
    noise_seed: int = 0
    window: int | None = None
    follow_jumps: bool | None = None
    reference_capacity: int = 1000
    restart_gap_s: float = 0.1
    pause_repair_s: float = TRANSPORT_REPAIR_S

    def __post_init__(self):
        put = object.__setattr__
        put(self, 'fs', _number(self.fs, 'fs', 1.0, 1e6, unit='Hz'))
        put(self, 'lockstep', bool(self.lockstep))
        put(self, 'n_samples', _integer(self.n_samples, 'n_samples', 0,
                                        max_sample_index(self.fs) + 1))
        put(self, 'stall_timeout_s', _number(self.stall_timeout_s, 'stall_timeout_s', 0.0,
                                             3600.0, lo_open=True, unit='s'))
        put(self, 'stall_samples', _number(self.stall_samples, 'stall_samples', 1.0, 1e6))
        put(self, 'e_limit', _number(self.e_limit, 'e_limit', 0.0, math.inf, lo_open=True,
                                     unit='m'))
        put(self, 'u_limit', _number(self.u_limit, 'u_limit', 0.0, math.inf, lo_open=True,
                                     unit='V'))
        put(self, 'hold_samples', _integer(self.hold_samples, 'hold_samples', 1, 2 ** 63 - 1))
        put(self, 'noise_amplitude', _number(self.noise_amplitude, 'noise_amplitude', 0.0, 1e-3,
                                             unit='m'))
        put(self, 'noise_seed', _integer(self.noise_seed, 'noise_seed', 0, 2 ** 63 - 1))
        if self.window is None:
            put(self, 'window', 1 if self.lockstep else max(100, int(10 * self.stall_samples)))
        put(self, 'window', _integer(self.window, 'window', 1, 2 ** 63 - 1))
        if self.follow_jumps is None:
            put(self, 'follow_jumps', not self.lockstep)
        put(self, 'follow_jumps', bool(self.follow_jumps))
        put(self, 'reference_capacity', _integer(self.reference_capacity, 'reference_capacity',
                                                 1, 2 ** 31))
        put(self, 'restart_gap_s', _number(self.restart_gap_s, 'restart_gap_s', 0.0, 3600.0,
                                           lo_open=True, unit='s'))
        put(self, 'pause_repair_s', _number(self.pause_repair_s, 'pause_repair_s', 0.0,
                                            3600.0, unit='s'))


class MeasurementNoise:
    """
    ``measurement_noise(n, amplitude, seed)[k]`` for any k, computed by counter.

    :func:`cglp_core.sim.simulate.measurement_noise` is
    ``Generator(PCG64(seed)).uniform(-a, a, n)`` and ``uniform`` takes one
    64-bit draw per double, so chunk ``c`` of ``chunk`` samples is the same
    generator advanced by ``c * chunk`` draws.  Two chunks are cached (the
    current one and the one before), so memory is constant whatever k.

    Raises
    ------
    cglp_core.errors.ParameterError
        On indexing with ``k`` outside ``[0, K_MAX]`` (with a non-zero amplitude).

    """

    K_MAX = 10 ** 12

    def __init__(self, amplitude: float, seed: int, n: int = 4096):
        self.amplitude, self.seed = float(amplitude), int(seed)
        self.chunk = max(1, int(n))
        self._zero = not self.amplitude > 0.0
        self._c0, self._v0 = None, None        # most recently used chunk
        self._c1, self._v1 = None, None        # the one used before

    def _values(self, c: int) -> list:
        bits = np.random.PCG64(self.seed)
        if c:
            bits.advance(c * self.chunk)
        a = self.amplitude
        return np.random.Generator(bits).uniform(-a, a, self.chunk).tolist()

    def __getitem__(self, k: int) -> float:
        if self._zero:
            return 0.0
        c = k // self.chunk
        if c == self._c0:
            return self._v0[k - c * self.chunk]
        return self._miss(k, c)

    def _miss(self, k: int, c: int) -> float:
        if not 0 <= k <= self.K_MAX:
            raise ParameterError(f'sample index {k} is outside [0, {self.K_MAX:.0e}] of the '
                                 'injected noise (are the encoder stamps sample times k/fs?)')
        if c == self._c1:
            values = self._v1
        else:
            values = self._values(c)
        self._c1, self._v1 = self._c0, self._v0
        self._c0, self._v0 = c, values
        return values[k - c * self.chunk]


class _Sample(NamedTuple):
    k: int
    y: float
    t: float
    run: str = ''


def _ignore(event: Event) -> None:
    pass


_new = tuple.__new__           # builds a NamedTuple without its Python-level __new__


class SampleLoop:
    """
    The controller's sample protocol (see the module notes).

    Parameters
    ----------
    ctrl : cglp_core.runtime.controller.RuntimeController
        The controller it runs (owned: the loop resets it on activation).
    config : LoopConfig
    report : callable, optional
        ``report(event)`` for every :class:`Event` (faults, recoveries,
        restarts, divergence); the events are not stored otherwise.

    Attributes
    ----------
    active : bool
    k_done : int
        The last sample closed or consumed by a fault (-1: none).
    refs : dict
        Buffered references ``k -> (r, u_ff)``.
    ref_latest : tuple or None
        ``(k, r, u_ff)`` of the newest reference seen.
    counts : dict
        The counters (:data:`COUNTERS`) since the last activation.
    samples : int
        Samples closed with a controller step since the last activation.
    fault, divergence : str
        The current fault and divergence messages ('' when none).
    gamma_switches : list of int
        Samples at which an armed gamma change took effect.

    """

    def __init__(self, ctrl, config: LoopConfig | None = None,
                 report: Callable[[Event], None] | None = None):
        if not callable(getattr(ctrl, 'step', None)):
            raise ParameterError(f'ctrl must be a RuntimeController, got {type(ctrl).__name__}')
        config = LoopConfig() if config is None else config
        if not isinstance(config, LoopConfig):
            raise ParameterError(f'config must be a LoopConfig, got {type(config).__name__}')
        self.ctrl = ctrl
        self.report = _ignore if report is None else report
        self.active = False
        self.gamma_switches: list[int] = []
        self._gamma_armed = False
        self._apply(config)
        self.reset()
        self._reset_counts()

    # ------------------------------------------------------------ configuration
    def _apply(self, config: LoopConfig) -> None:
        self.config = config
        self.fs = config.fs
        self.lockstep = config.lockstep
        self._window = config.window
        self._prune_at = 2 * config.reference_capacity
        self._restart_gap_s = config.restart_gap_s
        self._own_pause = OwnPause(config.pause_repair_s)
        self._k_max = max_sample_index(config.fs)
        if config.n_samples:
            self._k_max = min(self._k_max, config.n_samples - 1)
        self.monitor = DivergenceMonitor(config.e_limit, config.u_limit, config.hold_samples,
                                         fs=config.fs)
        self.noise = MeasurementNoise(config.noise_amplitude, config.noise_seed)

    def update(self, **changes) -> None:
        """
        Change settings while running.

        The settings: ``stall_timeout_s``, ``stall_samples``, ``e_limit``,
        ``u_limit``, ``hold_samples``.

        New divergence limits restart the divergence history.

        Raises
        ------
        cglp_core.errors.ParameterError
            An unknown name or a value out of range (nothing changes).

        """
        dynamic = {'stall_timeout_s', 'stall_samples', 'e_limit', 'u_limit', 'hold_samples'}
        unknown = set(changes) - dynamic
        if unknown:
            raise ParameterError(f'{", ".join(sorted(unknown))} cannot change while running '
                                 f'(dynamic: {", ".join(sorted(dynamic))})')
        config = dataclasses.replace(self.config, **changes)     # validates
        monitor = self.monitor
        noise = self.noise
        self._apply(config)
        self.noise = noise                                       # keep its cached chunks
        if not changes.keys() & {'e_limit', 'u_limit', 'hold_samples'}:
            self.monitor = monitor

    # ------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget every sample and reference (a new configuration); counters are kept."""
        self.k_done = -1
        self.first_sample = -1                   # the first sample taken since the reset
        self.pending: _Sample | None = None      # a sample waiting for its reference
        self.refs: dict[int, tuple[float, float]] = {}
        self.ref_latest: tuple[int, float, float] | None = None
        self.idle_sample: _Sample | None = None  # newest measurement while inactive
        self._synced = False                     # the next sample defines the run
        self._jump: list[int] = []               # out-of-window samples that agree
        self._t_measured: float | None = None    # last measurement of any kind
        self._restart_armed = False
        #: The stage run the loop follows ('' = untagged samples: stamps alone; None = none yet).
        self.run: str | None = None
        self._candidate: tuple[str, int] | None = None   # (run, k) seen once, unconfirmed
        self._retired: list[str] = []            # runs the loop left (their stage is gone)
        self._last_cmd: Command | None = None     # the command of k_done (lockstep resend)
        self._reported_foreign: set[str] = set()
        # The first exchange is a round trip: a sample closed (u_k sent) and then
        # a later sample from the stage, which stepped on it.  Before that, a
        # slow answer is start-up (discovery of the command topic on a loaded
        # machine, the stage resending y_0), not a stall.
        self._commanded = False                  # a sample closed since the reset
        self._exchanged = False                  # ... and the stage answered it

    def _reset_counts(self) -> None:
        self.counts = dict.fromkeys(COUNTERS, 0)
        self.samples = 0
        self.run_finished = False
        self.fault = ''
        self.divergence = ''
        self._fault_kind = ''
        self._stall_kind = ''

    def activate(self, t: float) -> Command | None:
        """
        Close the loop from now on; returns the command of the waiting sample, if any.

        Zeroes the counters, resets the controller state (an armed gamma
        change happens here) and the divergence history, and continues from
        the newest measurement received while inactive.
        """
        start = self.idle_sample
        self.ctrl.reset()
        self.monitor.reset()
        self._gamma_armed = False
        self.idle_sample = None
        self._reset_counts()
        self.pending = None
        self._jump = []
        self._t_input = t
        self._own_pause.reset()
        if start is not None and start.run and start.k <= self.k_done:
            # a run-tagged stage sent the sample the loop consumed already again (a run
            # switch while inactive was handled when it came): its command was lost
            self.active = True
            self._synced = True
            self._prune()
            cmd = self._last_cmd
            return self._resend(cmd) if cmd is not None and cmd.k == start.k else None
        if start is not None:
            if start.k <= self.k_done:
                # the stage went back while inactive: a restart.  References after the
                # old run's last sample are its preview; the others came since (the
                # old run had closed those indices), so they are the new run's.
                old = self.k_done
                for key in [key for key in self.refs if key > old]:
                    del self.refs[key]
                self.ref_latest = None
                self.counts['restarts'] += 1
                self.report(Event(WARN, 'restart', f'stage restarted while inactive: sample '
                                  f'{start.k} after sample {old}; resynchronised'))
            self.k_done = start.k - 1
            self._synced = True
        else:
            self._synced = False
        self.active = True
        self._prune()
        if start is not None:
            return self._take(start)
        return None

    def carry(self, sample) -> None:
        """
        Start from ``sample``, another loop's :attr:`idle_sample` (a new configuration).

        The sample's run becomes this loop's, so the waiting lockstep stage's
        sample needs no confirmation; activation continues from it.
        """
        self.run = sample.run
        self.idle_sample = sample
        self._t_measured = sample.t

    def deactivate(self) -> Command | None:
        """
        Stop closing the loop; returns the 0 V command (None if it was inactive).

        A sample waiting for its reference is consumed by that command.
        """
        if not self.active:
            return None
        self.active = False
        cmd = self._zero_command()
        if self.pending is not None:
            self.k_done = self.pending.k
            self.pending = None
            self.counts['faulted_samples'] += 1
            self._last_cmd = cmd                 # what the stage was told for that sample
        return cmd

    def resync(self, reason: str = 'new stage publisher') -> None:
        """
        Take the next sample whatever its index (a new stage): a restart if it goes back.

        For untagged samples only: a run-tagged stage that restarts shows up as
        a new run (module notes), so the loop following a tagged run ignores this.
        """
        if self.run:
            return
        self._restart_armed = True
        self._synced = False
        self._jump = []
        self.report(Event(WARN, 'restart', f'{reason}: resynchronising at its next sample'))

    # ------------------------------------------------------------ gamma
    def set_gamma(self, gamma: float) -> None:
        """
        Redesign at ``gamma`` now; the switch happens at the next sample closed.

        Raises
        ------
        cglp_core.errors.ParameterError
            As :meth:`RuntimeController.set_gamma` (nothing changes).

        """
        self.ctrl.set_gamma(gamma)
        self._gamma_armed = True

    def set_prepared(self, prepared) -> None:
        """Arm a :meth:`RuntimeController.prepare_gamma` result for the next sample."""
        self.ctrl.set_pending(prepared)
        self._gamma_armed = True

    # ------------------------------------------------------------ inputs
    def _valid(self, k) -> bool:
        # type(k) is int first: this runs for every message
        return ((type(k) is int or isinstance(k, (int, np.integer)))
                and not isinstance(k, bool) and 0 <= k <= self._k_max)

    def on_garbage(self, topic: str) -> None:
        """Count an undecodable message on ``topic`` (``'measurement'`` or ``'reference'``)."""
        if topic == 'measurement':
            self.counts['garbage_measurements'] += 1
        elif topic == 'reference':
            self.counts['garbage_references'] += 1
        else:
            raise ParameterError(f"topic must be 'measurement' or 'reference', got {topic!r}")

    def on_measurement(self, k: int, y: float, t: float, run: str = '') -> Command | None:
        """
        Take encoder sample ``y_k`` (m) of stage run ``run`` that arrived at ``t`` (s).

        Returns u_k when it closes (or, lockstep, the command of a sample
        closed already that the stage sent again).  ``run`` is the stage's run
        id ('' for an untagged publisher: stamps alone decide).
        """
        if not (type(k) is int and 0 <= k <= self._k_max) and not self._valid(k):
            self.counts['invalid_stamps'] += 1
            return None
        if run != self.run and not self._follow(run, int(k)):
            return None
        quiet = self._t_measured is None or t - self._t_measured >= self._restart_gap_s
        self._t_measured = t
        if not self._exchanged and self._commanded and k > self.k_done:
            self._exchanged = True
        sample = _new(_Sample, (int(k), float(y), t, run))    # (no Python __new__: hot path)
        if not self.active:
            idle = self.idle_sample
            if run:
                if idle is not None and k < idle.k:
                    self.counts['out_of_order_samples'] += 1
                    return None
                cmd = self._last_cmd
                if self.lockstep and k == self.k_done and cmd is not None and cmd.k == k:
                    return self._resend(cmd)     # the command the stage did not get
            self.idle_sample = sample            # activate continues from the newest one
            return None
        if not run and k == 0 and self._last() > 0 and (quiet or self._restart_armed):
            self._restart()
        return self._take(sample)

    def _follow(self, run: str, k: int) -> bool:
        """
        Sample ``k`` of a run the loop does not follow: adopt the run once confirmed.

        Returns True when the sample is to be taken (the run is the loop's now).
        """
        if self.run is None and not run:
            self.run = ''                        # untagged samples: stamps alone
            return True
        if run in self._retired:                 # a stage the loop left is still there
            self.counts['foreign_samples'] += 1
            if run not in self._reported_foreign:
                self._reported_foreign.add(run)
                self.report(Event(ERROR, 'foreign', f'another stage publishes encoder samples '
                                  f'(run {run or "untagged"}, sample {k}) beside run '
                                  f'{self.run or "untagged"} that the loop follows: two stages '
                                  'on one axis? (its samples are ignored)'))
            return False
        cand = self._candidate
        if cand is None or cand[0] != run or not cand[1] <= k <= cand[1] + self._window:
            self._candidate = (run, k)           # seen once: a stray until it comes again
            if self.run is not None:
                self.counts['foreign_samples'] += 1
            return False
        self._candidate = None
        old = self.run
        self.run = run
        if old is not None:
            self._retired = [r for r in self._retired if r != old][-7:] + [old]
            if self.k_done >= 0 or self.pending is not None or self.idle_sample is not None:
                self._restart(f'stage restarted (run {run or "untagged"} after run '
                              f'{old or "untagged"})', k)
        return True

    def _resend(self, cmd: Command) -> Command:
        """Send a closed sample's command again (its error sample went out the first time)."""
        self.counts['resent_commands'] += 1
        return Command(cmd.k, cmd.u, None, None, False, True)

    def _restart_expected(self, t: float) -> bool:
        """Tell whether a stage restart may come: resync() was called, or no measurement lately."""
        if self._candidate is not None:
            return True                          # a new stage run is being confirmed
        if self.run:
            return False                         # tagged: a restart is a new run, not a gap
        return self._restart_armed or (self._t_measured is not None and
                                       t - self._t_measured >= self._restart_gap_s)

    def _last(self) -> int:
        return self.pending.k if self.pending is not None else self.k_done

    def _restart(self, what: str = '', k: int = 0) -> None:
        last = self._last()
        self.counts['restarts'] += 1
        if self.pending is not None:             # the old stage will not take its command
            self.counts['missed_samples'] += 1
        self.pending = None
        self.idle_sample = None
        self.k_done = -1
        # references after the old run's last sample are its preview; the others came
        # since (the old run had closed those indices), so they are the new run's
        for key in [key for key in self.refs if key > last]:
            del self.refs[key]
        self.ref_latest = None
        self.ctrl.reset()                        # a new run starts from rest, as activation
        self.monitor.reset()
        self._synced = False
        self._restart_armed = False
        self._jump = []
        self._last_cmd = None
        what = what or 'stage restarted'
        self.report(Event(WARN, 'restart', f'{what}: sample {k} after sample {last}; '
                          "resynchronised, the old run's preview dropped"))

    def _take(self, sample: _Sample) -> Command | None:
        k = sample.k
        last = self._last()
        if k <= last:
            if k != last:
                self.counts['out_of_order_samples'] += 1
                return None
            self.counts['duplicate_samples'] += 1
            cmd = self._last_cmd
            if sample.run and self.lockstep and self.pending is None and cmd is not None \
                    and cmd.k == k:
                return self._resend(cmd)         # the stage did not get u_k: it sent y_k again
            return None
        if self._synced and k > last + self._window:
            return self._out_of_window(sample, last)
        self._t_input = sample.t                 # progress (a stall is measured from here)
        self._candidate = None                   # the stage followed is alive
        self._synced = True
        self._restart_armed = False
        self._jump = []
        if self.first_sample < 0:
            self.first_sample = k
        if self.pending is not None:
            # realtime: a newer sample overtook the one waiting; lockstep never gets here
            self.counts['missed_samples'] += 1
            self.pending = None
        if last >= 0 and k > last + 1:
            self.counts['missed_samples'] += k - last - 1
        ref = self.refs.pop(k, None)
        if ref is not None:
            return self._close(sample, ref[0], ref[1])
        if self.lockstep:
            self.pending = sample
            return None
        latest = self.ref_latest
        if latest is None or k - latest[0] > self.config.stall_samples:
            return self._stall('trajectory', sample)
        self.counts['late_references'] += 1
        return self._close(sample, latest[1], latest[2])

    def _out_of_window(self, sample: _Sample, last: int) -> Command | None:
        self.counts['out_of_window_samples'] += 1
        if not self.config.follow_jumps:
            return None
        jump = self._jump
        if jump and not jump[-1] < sample.k <= jump[-1] + self.config.window:
            jump.clear()
        jump.append(sample.k)
        if len(jump) < JUMP_CONFIRM:
            return None
        # the stage really moved on: follow it (the confirming samples were counted)
        self.report(Event(WARN, 'jump', f'samples jumped from {last} to {sample.k} '
                          f'({JUMP_CONFIRM} in a row beyond the window of '
                          f'{self.config.window}): following'))
        self._synced = False
        return self._take(sample)

    def on_reference(self, k: int, r: float, u_ff: float, t: float) -> Command | None:
        """Take reference ``r_k`` (m) and feedforward ``u_ff,k`` (V); return u_k when it closes."""
        if not (type(k) is int and 0 <= k <= self._k_max) and not self._valid(k):
            self.counts['invalid_reference_stamps'] += 1
            return None
        k = int(k)
        if k <= self.k_done and self.active and not self._restart_expected(t):
            # (while inactive, resynchronising or quiet the stage may have restarted:
            # the reference may be the new run's; the restart sorts the buffer out)
            self.counts['late_references'] += 1
            return None
        refs = self.refs
        if k in refs:
            self.counts['duplicate_references'] += 1
            return None
        r, u_ff = float(r), float(u_ff)
        latest = self.ref_latest
        if latest is None or k > latest[0]:
            self.ref_latest = (k, r, u_ff)
        pending = self.pending
        if pending is not None and pending.k == k:
            self._t_input = t
            return self._close(pending, r, u_ff)
        refs[k] = (r, u_ff)
        if len(refs) > self._prune_at:
            self._prune()
        return None

    def _prune(self) -> None:
        """
        Drop the references closed already, then all but the newest capacity by index.

        Bounds the buffer while inactive (references keep coming, none is
        used) and in realtime mode (references of missed samples).
        """
        refs = self.refs
        if self.active:
            k = self.k_done
            for key in [key for key in refs if key <= k]:
                del refs[key]
        excess = len(refs) - self.config.reference_capacity
        if excess > 0:
            for key in sorted(refs)[:excess]:
                del refs[key]

    # ------------------------------------------------------------ one sample
    def _close(self, sample: _Sample, r: float, ff: float) -> Command:
        """u_k and e_k for ``sample`` and reference r_k."""
        k, y = sample.k, sample.y
        self.pending = None
        self.k_done = k
        e = r - y
        self._commanded = True
        if e - e != 0.0 or ff - ff != 0.0:          # NaN/inf in y, r or u_ff
            self._nonfinite(k, y, r, ff)
            self.counts['faulted_samples'] += 1
            cmd = self._last_cmd = Command(k, 0.0, None, sample.t)
            return cmd
        try:
            n_k = self.noise[k]
        except ParameterError as exc:                # implausible k (wall-time stamps?)
            self.counts['faulted_samples'] += 1
            if self._fault_kind != 'index':
                self._set_fault('index', f'{exc}: commanding 0 V (controller state untouched)')
            cmd = self._last_cmd = Command(k, 0.0, None, sample.t)
            return cmd
        ctrl = self.ctrl
        if self._gamma_armed:
            self._gamma_armed = False
            self.gamma_switches.append(k)             # RuntimeController switches in this step
        u = ctrl.step(r - (y + n_k), ff)              # the offline order: r - (y + n)
        if u - u != 0.0:
            self.counts['nonfinite_commands'] += 1
            ctrl.reset()
            u = 0.0
            self._set_fault('command', f'non-finite controller output at sample {k}: '
                            'controller state reset, commanding 0 V')
        elif self._fault_kind:
            self._clear_fault(k)
        if self.monitor.update(e, ctrl.last_unsaturated):
            self._diverged(k)
            cmd = self._last_cmd = Command(k, 0.0, e, sample.t, True)
            return cmd
        self.samples += 1
        if ctrl.saturated:
            self.counts['saturated_samples'] += 1
        cmd = self._last_cmd = _new(Command, (k, u, e, sample.t, False, False))
        return cmd

    def _nonfinite(self, k: int, y: float, r: float, ff: float) -> None:
        if y - y != 0.0:
            self.counts['nonfinite_measurements'] += 1
            what = f'measurement y = {y!r}'
        else:
            self.counts['nonfinite_references'] += 1
            what = f'reference r = {r!r}, u_ff = {ff!r}'
        if self._fault_kind != 'input':
            self._set_fault('input', f'non-finite {what} at sample {k}: commanding 0 V '
                            '(controller state untouched)')

    def _set_fault(self, kind: str, message: str) -> None:
        self._fault_kind = kind
        self.fault = message
        self.report(Event(ERROR, kind, message))

    def _clear_fault(self, k: int) -> None:
        message = f'recovered at sample {k} ({self.fault})'
        self._fault_kind = ''
        self._stall_kind = ''
        self.fault = ''
        self.report(Event(OK, 'recovered', message))

    def _zero_command(self) -> Command:
        """0 V now, stamped with the last sample (realtime stages hold it)."""
        return Command(max(self._last(), 0), 0.0, None)

    # ------------------------------------------------------------ stall, divergence
    def check_stall(self, t: float, max_gap: float | None = None) -> Command | None:
        """
        Call periodically with the time ``t``; returns a 0 V command on a stall.

        No stall is reported before the first round trip of the
        configuration: a sample closed and a later one received from the
        stage, which stepped on it (the peers may still be starting, or the
        stage may not have discovered the command topic yet).  A call more than
        ``max_gap`` (s; the caller's period with a margin) after the previous
        one means this process did not run (paused, starved): what came
        meanwhile is still queued or being repaired by the transport, so the
        wait starts afresh, with ``pause_repair_s`` more until input comes,
        and a paused controller does not blame its peers when it resumes
        (:mod:`cglp_core.runtime.own_pause`).  Lockstep: a missing reference is
        reported and waited for (no command: the stage waits too, and the run
        goes on unchanged when the reference comes); realtime: 0 V for that
        sample.
        """
        self._t_input, allowance = self._own_pause.check(t, max_gap, self._t_input)
        if not self.active or not self._exchanged:
            return None
        waited = t - self._t_input
        if waited <= self.config.stall_timeout_s + allowance:
            return None
        if self.pending is not None:
            if self.lockstep:
                self._report_stall('trajectory', self.pending.k, waited)
                return None
            return self._stall('trajectory', self.pending, waited, t)
        n = self.config.n_samples
        if n and self.k_done >= n - 1:
            if not self.run_finished:
                self.run_finished = True
                self.report(Event(OK, 'finished', f'finished {n} samples'))
            return None
        if self._stall_kind != 'stage':
            if self.lockstep:
                # no 0 V: the stage stands (it applies only u_k), and a 0 V stamped k
                # would overtake the real u_k the loop sends again if that was lost
                self._t_input = t
                self._report_stall('stage', self.k_done + 1, waited)
                return None
            return self._stall('stage', None, waited, t)
        return None

    @property
    def waiting_for(self) -> str:
        """Say what the loop waits for now ('' when inactive or finished)."""
        if not self.active or self.run_finished:
            return ''
        if self.pending is not None:
            return f'reference r_{self.pending.k} (trajectory)'
        if self.k_done < 0:
            return 'the first encoder sample (stage)'
        return f'encoder sample y_{self.k_done + 1} (stage)'

    def _stall(self, what: str, sample: _Sample | None, waited: float | None = None,
               t: float | None = None) -> Command:
        """Stalled input: 0 V for the waiting sample (lockstep: the loop goes on at 0 V)."""
        if t is not None:
            self._t_input = t
        self._report_stall(what, sample.k if sample is not None else self.k_done + 1, waited)
        if sample is None:
            return self._zero_command()
        self._commanded = True                   # a 0 V command counts too
        self.pending = None
        self.k_done = sample.k
        self.counts['faulted_samples'] += 1
        cmd = self._last_cmd = Command(sample.k, 0.0, None, sample.t)
        return cmd

    def _report_stall(self, what: str, k: int, waited: float | None) -> None:
        """One ERROR per stall, naming the peer whose input is missing."""
        if self._stall_kind == what:
            return
        self._stall_kind = what
        self.counts['stalls'] += 1
        how = (f'for {1e3 * waited:.4g} ms' if waited is not None else
               f'for more than {self.config.stall_samples:g} sample periods')
        then = ('waiting for it (the stage waits too)'
                if self.lockstep and what == 'trajectory' else 'holding 0 V')
        self._set_fault('stall', f'{what} stalled: no '
                        f'{"reference" if what == "trajectory" else "encoder sample"} '
                        f'for sample {k} {how}; {then}')

    def _diverged(self, k: int) -> None:
        """Sample k was commanded 0 V; report why and go inactive."""
        mon, c = self.monitor, self.config
        reason = divergence_message(k, mon.signal, self.fs, c.e_limit, c.u_limit,
                                    c.hold_samples)
        self.active = False
        self.divergence = reason
        self._set_fault('divergence', f'{reason}: commanded 0 V, controller deactivated '
                        '(activate again to resume from the next sample)')

    # ------------------------------------------------------------ status
    @property
    def seen_measurement(self) -> bool:
        """Tell whether a measurement with a valid stamp arrived (since construction)."""
        return self._t_measured is not None

    @property
    def fault_kind(self) -> str:
        """Return the current fault's kind ('' when none)."""
        return self._fault_kind

    def status(self) -> dict:
        """Counters and state: a fresh dict (see :data:`COUNTERS`)."""
        ctrl = self.ctrl
        out = {'active': self.active, 'sample': self.k_done, 'first_sample': self.first_sample,
               'samples': self.samples,
               'waiting': self.pending.k if self.pending is not None else None,
               'fault': self.fault, 'divergence': self.divergence,
               'run_finished': self.run_finished, 'buffered_references': len(self.refs),
               'resets': ctrl.reset_count, 'gamma': ctrl.gamma}
        out.update(self.counts)
        return out


class BackgroundRedesign:
    """
    Realtime gamma changes: the redesign in a worker thread, the switch in the loop's.

    :meth:`request` runs ``ctrl.prepare_gamma`` (milliseconds) in a daemon
    thread so the thread closing the loop never waits for it; :meth:`drain`,
    called from the loop's thread (cheap when nothing is :attr:`waiting`),
    arms the newest finished redesign with :meth:`SampleLoop.set_prepared`, so
    the switch happens at the next sample closed.  A newer request supersedes
    an older one still running.

    Parameters
    ----------
    loop : SampleLoop

    """

    def __init__(self, loop: SampleLoop):
        self.loop = loop
        self._inbox = queue.SimpleQueue()      # (seq, gamma, prepared, error) from workers
        self._seq = 0
        #: True once a worker queued a result that :meth:`drain` has not seen.
        self.waiting = False
        #: The newest worker thread (None before the first request).
        self.worker: threading.Thread | None = None

    def request(self, gamma: float) -> None:
        """Start redesigning at ``gamma`` (checked already: ``ctrl.check_gamma``)."""
        self._seq += 1
        seq, ctrl, inbox = self._seq, self.loop.ctrl, self._inbox

        def work():
            try:
                item = (seq, gamma, ctrl.prepare_gamma(gamma), None)
            except Exception as exc:  # noqa: BLE001 - reported by drain() in the loop's thread
                item = (seq, gamma, None, exc)
            inbox.put(item)
            self.waiting = True

        self.worker = threading.Thread(target=work, name=f'cglp gamma {gamma:g}', daemon=True)
        self.worker.start()

    def drain(self) -> list:
        """
        Arm the newest finished redesign; returns ``[(gamma, error or None), ...]``.

        One entry per result of the newest request: ``None`` when armed (the
        switch happens at the next sample), else the exception of a redesign
        that failed (the running controller stays).
        """
        self.waiting = False
        outcomes = []
        while True:
            try:
                seq, gamma, prepared, exc = self._inbox.get_nowait()
            except queue.Empty:
                return outcomes
            if seq != self._seq:
                continue                         # superseded by a newer request
            if exc is None:
                try:
                    self.loop.set_prepared(prepared)
                except ValueError as err:
                    exc = err
            outcomes.append((gamma, exc))
