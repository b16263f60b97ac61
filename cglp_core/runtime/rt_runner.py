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
The real-time loop runner (ROS-free): it owns the sample clock and closes the loop.

Each tick ``k`` (deadline ``t0 + k/fs``, absolute, so lateness never accumulates)::

    wait until the deadline      sleep until sleep_margin before it, then spin
    y_k, t = hardware.read()     a raise or a non-finite y_k: 0 V for this tick
    [switch]                     a pending gamma change, bumpless, at this sample
    u_k = controller_step(M, p, s, r_k - (y_k + n_k), u_ff,k)
    hardware.write(u_k)          clamped to the hardware limits
    telemetry row (k, t, r_k, y_k, e_k = r_k - y_k, u_k, flags)

-- the loop order of the offline simulator (:func:`cglp_core.sim.simulate.simulate`),
with the packed controller kernel of :mod:`cglp_core.runtime.controller` called directly.
Against :class:`stage_sim.hardware.EmulatedStage` on a :class:`SimulatedClock`
(no sleeping: every tick runs at its deadline) a run equals the offline
simulator to rounding.

Engines
-------
``'numba'`` (default when the hardware is a
:class:`~cglp_core.runtime.hardware.KernelHardware`, e.g. the emulator)
    The whole tick loop -- waiting (``clock_nanosleep``/``clock_gettime`` on
    ``CLOCK_MONOTONIC``), the controller, the emulator step, the accounting
    and the telemetry ring -- is one ``@njit(nogil=True)`` function run from a
    thread.  It never takes the GIL, so the ROS executor (or any Python work)
    cannot delay it; parameters and telemetry cross through numpy arrays.
``'python'``
    A Python thread calling ``hardware.read()``/``write()`` and the compiled
    controller kernel; for drivers written in Python.  It shares the GIL with
    the process (``sys.setswitchinterval`` bounds how long another thread
    keeps it).
A third option, the Python engine in a separate process with the accounting
and the telemetry ring on ``multiprocessing.shared_memory`` (the ``shared``
argument), is what ``cglp bench --only realtime`` measures next to these two,
under the same load (a Python thread doing executor-like work), one after the
other in one run.

Without SCHED_FIFO all three are at the mercy of the OS scheduler.  With it,
the GIL is what separates them: the Python thread still waits for the GIL
whenever a SCHED_OTHER thread of the process holds it (priority inversion),
while the numba loop never takes it, misses the fewest deadlines and uses the
least CPU (the process option pays a Python tick).  Hence the default: the
numba loop, SCHED_FIFO where permitted.  ``cglp bench --only realtime``
measures the options side by side on the machine at hand.

Gamma changes use :meth:`RuntimeController.prepare_gamma` (the redesign, in
the caller's thread) and then the switch of
:meth:`RuntimeController.set_pending` -- the old controller's reset decision,
then :func:`cglp_core.runtime.controller.bumpless_state` -- done by the loop on its own
packed arrays, in place (:func:`apply_switch`): ``set_pending`` itself
re-packs into new arrays at the next ``step``, which a compiled loop holding
the old ones would never see.  The owner fills a second buffer and raises a
flag; the loop copies at a sample boundary and clears it.  Visibility across
threads relies on x86-64's store order and on the opaque libc calls in every
tick (a port to a weakly ordered CPU needs acquire/release atomics there).

Accounting (:meth:`RealtimeRunner.status`)
------------------------------------------
``scheduled`` deadlines so far = ``ticks`` run + ``skipped``.  A tick is
*late* when it starts more than ``late_threshold_s`` after its deadline (the
jitter histogram holds every tick's start lateness, 1 us bins).  A deadline is
*missed* when its command is not written before the next deadline: a tick
whose write comes after the next deadline, or a tick that is skipped because
the loop woke after the next deadline (the loop resumes at the tick whose
period contains the current time, so it never runs a backlog of stale
samples).  So ``missed = late_writes + skipped``.

Faults
------
A ``read()`` that raises or returns a non-finite position: 0 V for that tick,
the controller state untouched, ``faulted`` and ``read_errors`` /
``nonfinite_reads`` counted, the fault flag set until a good sample returns
(``recoveries``).  A non-finite controller output: state zeroed, 0 V
(``nonfinite_commands``).  A ``write()`` longer than one period
(``slow_writes``) or raising (``write_errors``); a clock that stops
advancing while the loop waits (``clock_stuck``: the tick runs anyway, so the
loop cannot hang on it); a read timestamp not after the previous one
(``stale_reads``).  Stopping the runner writes 0 V; the :class:`Watchdog`
writes 0 V when the loop stops writing for ``watchdog_timeout_s`` (a hung or
dead loop thread).  The other way round, with ``supervisor_timeout_s`` the
loop stops itself (0 V) when its owner -- the ROS node -- stops calling
:meth:`RealtimeRunner.kick` (a hung or crashed executor).
"""
from __future__ import annotations

import logging
import math
import os
import threading
import time

from cglp_core._jit import jit, kernel, numba_available
from cglp_core.runtime.controller import controller_step, P_D, reset_rule, RuntimeController
from cglp_core.runtime.divergence import divergence_update, DivergenceMonitor
from cglp_core.runtime.hardware import (
    HardwareLimits,
    IO_COMMAND,
    IO_MEASUREMENT,
    IO_SAMPLE,
    Watchdog,
)
import numpy as np

__all__ = ['RealtimeRunner', 'MonotonicClock', 'SimulatedClock', 'TelemetryRing',
           'TELEMETRY_FIELDS', 'ENGINES', 'deadline_ns', 'tick_index', 'apply_realtime_policy',
           'hist_percentile_us']

log = logging.getLogger('cglp.rt')

ENGINES = ('auto', 'numba', 'python')
NS = 1_000_000_000

#: Telemetry columns (one row per tick run), SI units.
TELEMETRY_FIELDS = ('k', 't_s', 'r_m', 'y_m', 'e_m', 'u_v', 'flags')
#: Bits of the ``flags`` column.
FLAG_FAULT, FLAG_LATE, FLAG_MISSED, FLAG_SWITCH, FLAG_SATURATED = 1, 2, 4, 8, 16

# ``ctl`` (int64): written by the owner, read by the loop (and the reverse for the last two)
C_STOP, C_PENDING, C_LAST_WRITE_NS, C_RUNNING, C_T0_NS, C_KICK_NS = range(6)
N_CTL = 6
# ``stats`` (int64): written by the loop only
(S_TICKS, S_SCHEDULED, S_LATE, S_MISSED, S_SKIPPED, S_LATE_WRITES, S_MAX_LATE_NS, S_FAULTED,
 S_READ_ERRORS, S_NONFINITE_READS, S_NONFINITE_U, S_RECOVERIES, S_FAULT_ACTIVE, S_CLOCK_STUCK,
 S_STALE_READS, S_SLOW_WRITES, S_WRITE_ERRORS, S_SWITCHES, S_SWITCH_TICK, S_SATURATED,
 S_BUSY_NS, S_LAST_K, S_SUPERVISOR_LOST, S_DIVERGED, S_DIVERGED_TICK) = range(25)
N_STATS = 25
STAT_NAMES = ('ticks', 'scheduled', 'late', 'missed', 'skipped', 'late_writes', 'max_late_ns',
              'faulted', 'read_errors', 'nonfinite_reads', 'nonfinite_commands', 'recoveries',
              'fault_active', 'clock_stuck', 'stale_reads', 'slow_writes', 'write_errors',
              'switches', 'switch_tick', 'saturated', 'busy_ns', 'last_k', 'supervisor_lost',
              'diverged', 'diverged_tick')
# ``cfg`` (float64): run constants
(F_PERIOD_NS, F_N_TICKS, F_SIMULATED, F_LATE_NS, F_MARGIN_NS, F_STUCK_POLLS, F_CMD_MIN,
 F_CMD_MAX, F_SUPERVISOR_NS, F_E_LIMIT, F_U_LIMIT, F_HOLD) = range(12)
N_CFG = 12
HIST_BINS = 2001          # 1 us bins of start lateness; the last one is >= 2 ms
STUCK_POLLS = 100_000     # equal clock readings in a row that make a clock "stuck"
# ring indices (int64): rows written, rows read, rows dropped (consumer too slow)
R_WRITTEN, R_READ, R_DROPPED = range(3)


# ---------------------------------------------------------------- clocks
class MonotonicClock:
    """``CLOCK_MONOTONIC`` in ns (the clock the compiled loop reads too)."""

    simulated = False

    @staticmethod
    def now_ns() -> int:
        return time.monotonic_ns()

    @staticmethod
    def sleep_ns(ns: int) -> None:
        time.sleep(ns * 1e-9)


class SimulatedClock:
    """
    A clock that moves only when slept on: each tick runs at its deadline.

    ``advance(ns)`` lets a test model a slow call exactly (instead of sleeping).
    """

    simulated = True

    def __init__(self, t0_ns: int = 0):
        self.t = int(t0_ns)

    def now_ns(self) -> int:
        return self.t

    def sleep_ns(self, ns: int) -> None:
        self.t += max(0, int(ns))

    advance = sleep_ns


# ---------------------------------------------------------------- kernels (both engines)
@kernel
def deadline_ns(t0, k, period_ns):
    """Deadline of tick ``k``: ``t0 + round(k period)``, integer ns."""
    return t0 + int(math.floor(k * period_ns + 0.5))


@kernel
def tick_index(t0, t, period_ns):
    """Return the tick whose period contains ``t``: the largest k >= 0 with deadline(k) <= t."""
    k = int(math.floor((t - t0) / period_ns))
    if k < 0:
        return 0
    while deadline_ns(t0, k + 1, period_ns) <= t:
        k += 1
    while k > 0 and deadline_ns(t0, k, period_ns) > t:
        k -= 1
    return k


@kernel
def record_lateness(hist, stats, late_ns, threshold_ns):
    """Histogram bin and counters for a tick that started ``late_ns`` after its deadline."""
    b = late_ns // 1000 if late_ns > 0 else 0
    if b >= hist.size:
        b = hist.size - 1
    hist[b] += 1
    if late_ns > stats[S_MAX_LATE_NS]:
        stats[S_MAX_LATE_NS] = late_ns
    if late_ns > threshold_ns:
        stats[S_LATE] += 1
        return True
    return False


@kernel
def ring_push(ring, ridx, k, t, r, y, e, u, flags):
    """Append one telemetry row; a full ring drops the row and counts it (never blocks)."""
    w = ridx[R_WRITTEN]
    cap = ring.shape[0]
    if w - ridx[R_READ] >= cap:
        ridx[R_DROPPED] += 1
        return
    row = w % cap
    ring[row, 0] = k
    ring[row, 1] = t
    ring[row, 2] = r
    ring[row, 3] = y
    ring[row, 4] = e
    ring[row, 5] = u
    ring[row, 6] = flags
    ridx[R_WRITTEN] = w + 1          # after the row: the consumer reads rows below it


@kernel
def apply_switch(M, p, s, Mb, pb, bump, e):
    """
    Bumpless switch to the controller ``(Mb, pb)`` at a sample with input ``e``.

    :meth:`cglp_core.runtime.controller.RuntimeController.set_gamma` on packed arrays: the
    old controller's reset decision, then :func:`cglp_core.runtime.controller.bumpless_state`
    (``bump = [1, i, C'_i]``: the integrator state ``i`` absorbs the output
    difference; ``[2, |c|^2, c...]``: spread over ``c``, least norm), then
    ``Mb``/``pb`` copied into the live arrays.
    """
    n = M.shape[1]
    reset_rule(M, p, s, e, n)      # marks the sample decided: the step after it does not
    u_old = 0.0
    u_new = 0.0
    for i in range(n):
        u_old += M[n + 1, i] * s[i]
        u_new += Mb[n + 1, i] * s[i]
    u_old += p[P_D] * e
    u_new += pb[P_D] * e
    if bump[0] == 1.0:
        ii = int(bump[1])
        s[ii] += (u_old - u_new) / bump[2]
    elif bump[0] == 2.0:
        f = (u_old - u_new) / bump[1]
        for i in range(n):
            s[i] += bump[2 + i] * f
    for i in range(M.shape[0]):
        for j in range(n):
            M[i, j] = Mb[i, j]
    for i in range(p.size):
        p[i] = pb[i]


def hist_percentile_us(hist: np.ndarray, q: float) -> float:
    """Upper edge (us) of the histogram bin holding quantile ``q`` in [0, 1] (NaN if empty)."""
    total = int(hist.sum())
    if total == 0:
        return math.nan
    idx = int(np.searchsorted(np.cumsum(hist), math.ceil(q * total)))
    return float(min(idx, hist.size - 1) + 1)


# ---------------------------------------------------------------- the compiled loop
_NUMBA_GLOBALS = {}


def _numba_loop():
    """Return the compiled tick loop (engine ``'numba'``); build the libc bindings first."""
    if 'loop' in _NUMBA_GLOBALS:
        return _NUMBA_GLOBALS['loop']
    from numba import types
    i32, vp = types.int32, types.voidptr
    # resolved by symbol name at link time, so the loop stays cacheable on disk
    g = globals()
    g['_clock_gettime'] = types.ExternalFunction('clock_gettime', i32(i32, vp))
    g['_clock_nanosleep'] = types.ExternalFunction('clock_nanosleep', i32(i32, i32, vp, vp))
    _NUMBA_GLOBALS['loop'] = jit(rt_loop)
    return _NUMBA_GLOBALS['loop']


def _loop_signature():
    from numba import types
    f8, i8 = types.float64, types.int64
    plant_fn = types.FunctionType(f8(f8[::1], f8[::1], f8))
    v, iv = f8[::1], i8[::1]
    return i8(plant_fn, v, v, v, f8[:, ::1], v, v, f8[:, ::1], v, v, v, v, v, v, iv, iv, iv,
              f8[:, ::1], iv, v, iv)


@kernel
def _now(tb):
    _clock_gettime(1, tb.ctypes)                      # noqa: F821 - set by _numba_loop
    return tb[0] * 1000000000 + tb[1]


@kernel
def _sleep_until(tb, t):
    tb[2] = t // 1000000000
    tb[3] = t % 1000000000
    _clock_nanosleep(1, 1, tb[2:].ctypes, tb[4:].ctypes)  # noqa: F821 - CLOCK_MONOTONIC, ABSTIME


@kernel
def _wait(tb, target, margin, stuck_polls, stats):
    """Hybrid wait: sleep until ``margin`` ns before ``target``, then spin; returns now."""
    last = -1
    same = 0
    while True:
        now = _now(tb)
        if now >= target:
            return now
        if now == last:
            same += 1
            if same >= stuck_polls:
                stats[S_CLOCK_STUCK] += 1
                return now
        else:
            same = 0
            last = now
        if target - now > margin:
            _sleep_until(tb, target - margin)


@kernel(signature=_loop_signature)
def rt_loop(plant_fn, pstate, pparams, io, M, p, s, Mb, pb, bump, r, uff, noise, cfg, ctl,
            stats, hist, ring, ridx, div, tb):
    """
    Run the tick loop of the module notes, emulator inline; return the ticks run.

    Runs until ``ctl[C_STOP]`` is set or ``cfg[F_N_TICKS]`` ticks (< 0:
    unlimited) are scheduled; a set ``ctl[C_PENDING]`` switches to ``(Mb, pb)``
    at the next tick.  ``div``: the run lengths of
    :func:`cglp_core.runtime.divergence.divergence_update` (``cfg[F_HOLD] > 0``: on).
    ``tb``: 6 int64 of scratch for the libc calls.
    """
    period = cfg[F_PERIOD_NS]
    n_ticks = int(cfg[F_N_TICKS])
    simulated = cfg[F_SIMULATED] != 0.0
    late_ns = int(cfg[F_LATE_NS])
    margin = int(cfg[F_MARGIN_NS])
    stuck_polls = int(cfg[F_STUCK_POLLS])
    cmd_min = cfg[F_CMD_MIN]
    cmd_max = cfg[F_CMD_MAX]
    supervisor = int(cfg[F_SUPERVISOR_NS])
    e_limit = cfg[F_E_LIMIT]
    u_limit = cfg[F_U_LIMIT]
    hold = cfg[F_HOLD]
    diverged = False
    n_sig = r.size
    n = M.shape[1]
    t0 = ctl[C_T0_NS]
    k = stats[S_SCHEDULED]
    run = 0
    while ctl[C_STOP] == 0 and (n_ticks < 0 or k < n_ticks):
        target = deadline_ns(t0, k, period)
        if simulated:
            now = target
        else:
            now = _wait(tb, target, margin, stuck_polls, stats)
            if supervisor > 0 and now - ctl[C_KICK_NS] > supervisor:
                stats[S_SUPERVISOR_LOST] += 1      # the owner stopped kicking: stop, 0 V
                break
        flags = 0.0
        if record_lateness(hist, stats, now - target, late_ns):
            flags += FLAG_LATE
        kn = tick_index(t0, now, period)
        if kn > k:                                 # woke after the next deadline: skip
            if n_ticks >= 0 and kn > n_ticks:
                kn = n_ticks                       # deadlines after the run are not counted
            stats[S_SKIPPED] += kn - k
            stats[S_MISSED] += kn - k
            k = kn
            if n_ticks >= 0 and k >= n_ticks:
                stats[S_SCHEDULED] = k
                break
        # ---- read: the sample-clocked emulator advances to this tick
        ke = tick_index(t0, now, period) if not simulated else k
        y = io[IO_MEASUREMENT]
        u_held = io[IO_COMMAND]
        kd = io[IO_SAMPLE]
        while kd < ke:
            y = plant_fn(pstate, pparams, u_held)
            kd += 1.0
        io[IO_SAMPLE] = kd
        io[IO_MEASUREMENT] = y
        i_sig = k if k < n_sig else n_sig - 1
        rk = r[i_sig]
        ffk = uff[i_sig]
        nk = noise[k] if k < n_sig else 0.0
        e = rk - y
        if ctl[C_PENDING] != 0:
            e_sw = rk - (y + nk)
            if e_sw - e_sw == 0.0:
                apply_switch(M, p, s, Mb, pb, bump, e_sw)
                stats[S_SWITCHES] += 1
                stats[S_SWITCH_TICK] = k
                ctl[C_PENDING] = 0
                flags += FLAG_SWITCH
        if y - y != 0.0:
            u = 0.0
            stats[S_NONFINITE_READS] += 1
            stats[S_FAULTED] += 1
            stats[S_FAULT_ACTIVE] = 1
            flags += FLAG_FAULT
        else:
            u = controller_step(M, p, s, rk - (y + nk), ffk)
            if u - u != 0.0:
                for i in range(s.size):
                    s[i] = 0.0
                u = 0.0
                stats[S_NONFINITE_U] += 1
                stats[S_FAULTED] += 1
                stats[S_FAULT_ACTIVE] = 1
                flags += FLAG_FAULT
            else:
                if stats[S_FAULT_ACTIVE] != 0:
                    stats[S_FAULT_ACTIVE] = 0
                    stats[S_RECOVERIES] += 1
                if s[n + 3] != 0.0:
                    stats[S_SATURATED] += 1
                    flags += FLAG_SATURATED
                if hold > 0.0:
                    code = divergence_update(div, e, s[n + 2], e_limit, u_limit, hold)
                    if code != 0:                  # 0 V now, then the loop stops
                        stats[S_DIVERGED] = code
                        stats[S_DIVERGED_TICK] = k
                        u = 0.0
                        flags += FLAG_FAULT
                        diverged = True
        if u > cmd_max:
            u = cmd_max
        elif u < cmd_min:
            u = cmd_min
        # ---- write: a late write reaches the emulator after the samples it missed
        t_w = now if simulated else _now(tb)
        if not simulated:
            kw = tick_index(t0, t_w, period)
            while kd < kw:
                y_late = plant_fn(pstate, pparams, u_held)
                kd += 1.0
                io[IO_MEASUREMENT] = y_late
            io[IO_SAMPLE] = kd
        io[IO_COMMAND] = u
        ctl[C_LAST_WRITE_NS] = t_w
        stats[S_BUSY_NS] += t_w - now
        if t_w >= deadline_ns(t0, k + 1, period):
            stats[S_LATE_WRITES] += 1
            stats[S_MISSED] += 1
            flags += FLAG_MISSED
        ring_push(ring, ridx, float(k), (now - t0) * 1e-9, rk, y, e, u, flags)
        stats[S_TICKS] += 1
        stats[S_LAST_K] = k
        run += 1
        k += 1
        stats[S_SCHEDULED] = k
        if diverged:
            break
    return run


# ---------------------------------------------------------------- telemetry
class TelemetryRing:
    """
    Preallocated ring of telemetry rows (:data:`TELEMETRY_FIELDS`), one producer, one consumer.

    The loop appends (:func:`ring_push`, never blocking: when the consumer is
    ``capacity`` rows behind, new rows are dropped and counted in
    :attr:`dropped`); the consumer takes everything new with :meth:`drain`.

    Parameters
    ----------
    capacity : int
        Rows, >= 2 (about 6.5 s at 10 kHz by default).
    data, index : ndarray, optional
        Backing arrays (e.g. on shared memory): float64 ``(capacity, 7)`` and
        int64 ``(3,)``; fresh zeros by default.

    """

    def __init__(self, capacity: int = 1 << 16, data=None, index=None):
        if isinstance(capacity, bool) or not isinstance(capacity, (int, np.integer)) \
                or capacity < 2:
            raise ValueError(f'capacity must be an integer >= 2 (rows), got {capacity!r}')
        width = len(TELEMETRY_FIELDS)
        self.data = np.zeros((int(capacity), width)) if data is None else data
        self.index = np.zeros(3, dtype=np.int64) if index is None else index
        if self.data.shape != (capacity, width) or self.index.shape != (3,):
            raise ValueError(f'data must have shape ({capacity}, {width}) and index (3,)')

    @property
    def capacity(self) -> int:
        return self.data.shape[0]

    @property
    def written(self) -> int:
        return int(self.index[R_WRITTEN])

    @property
    def dropped(self) -> int:
        return int(self.index[R_DROPPED])

    def pending(self) -> int:
        return int(self.index[R_WRITTEN] - self.index[R_READ])

    def drain(self, max_rows: int | None = None) -> np.ndarray:
        """Return a copy of the unread rows (oldest first, at most ``max_rows``), marked read."""
        r = int(self.index[R_READ])
        w = int(self.index[R_WRITTEN])
        if max_rows is not None:
            w = min(w, r + int(max_rows))
        cap = self.capacity
        a, b = r % cap, w % cap
        if w - r == 0:
            out = self.data[:0].copy()
        elif a < b:
            out = self.data[a:b].copy()
        else:
            out = np.concatenate([self.data[a:], self.data[:b]])
        self.index[R_READ] = w
        return out

    def push(self, *row) -> None:
        ring_push(self.data, self.index, *row)


# ---------------------------------------------------------------- scheduling policy
def _set_timer_slack(ns: int) -> bool:
    """``prctl(PR_SET_TIMERSLACK)`` for the calling thread (Linux); False where unavailable."""
    try:
        import ctypes
        return ctypes.CDLL(None, use_errno=True).prctl(29, int(ns), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def apply_realtime_policy(cpu: int | None = None, fifo_priority: int | None = None,
                          logger=None) -> dict:
    """
    Pin the calling thread to ``cpu`` and/or give it ``SCHED_FIFO`` at ``fifo_priority``.

    Always sets the thread's timer slack to 1 ns (the default 50 us is added
    to every sleep: half a 10 kHz period).  Each is best effort: without
    permission (no ``CAP_SYS_NICE`` / rtprio limit, or a CPU outside the
    process's set) one log line says so and the thread keeps running with the
    default policy.  Returns what was applied.
    """
    logger = logger or log
    done = {'cpu': None, 'fifo_priority': None,
            'timer_slack_ns': 1 if _set_timer_slack(1) else None}
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {int(cpu)})     # 0: the calling thread (Linux)
            done['cpu'] = int(cpu)
        except (OSError, ValueError, AttributeError) as exc:
            logger.warning(f'rt runner: CPU affinity {cpu} not applied ({exc}); running on '
                           'any CPU (best effort)')
    if fifo_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(fifo_priority)))
            done['fifo_priority'] = int(fifo_priority)
        except (OSError, ValueError, AttributeError) as exc:
            logger.warning(f'rt runner: SCHED_FIFO priority {fifo_priority} not permitted '
                           f'({exc}); running SCHED_OTHER, best effort (grant CAP_SYS_NICE or '
                           'an rtprio limit in /etc/security/limits.conf)')
    return done


# ---------------------------------------------------------------- the runner
def _index(value, name: str, lo: int, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo \
            or (hi is not None and value > hi):
        rng = f'[{lo}, {hi}]' if hi is not None else f'>= {lo}'
        raise ValueError(f'{name} must be an integer {rng}, got {value!r}')
    return int(value)


def _seconds(value, name: str, lo: float, hi: float, lo_open: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi):
        raise ValueError(f'{name} must lie in {"(" if lo_open else "["}{lo:g}, {hi:g}] s, '
                         f'got {value!r}')
    return v


class RealtimeRunner:
    """
    Closes the loop at ``fs`` between a controller and a hardware axis.

    The hardware is a :class:`~cglp_core.runtime.hardware.Hardware`.

    Parameters
    ----------
    controller : RuntimeController
        The designed controller; its packed arrays are run (and advanced) in
        place.  Do not step it from elsewhere while the runner runs.
    hardware : Hardware
        E.g. :class:`stage_sim.hardware.EmulatedStage`.
    r, u_ff, noise : array_like, optional
        Reference (m), feedforward (V) and measurement noise added to the fed
        back position (m), one entry per tick; after the end the last ``r`` and
        ``u_ff`` are held and the noise is 0.  Default zeros (regulation at 0).
    engine : {'auto', 'numba', 'python'}
        See the module notes; ``'auto'``: numba when the hardware is a
        KernelHardware and numba is installed, else python.
    clock : MonotonicClock or SimulatedClock, optional
        Default the monotonic clock.  The numba engine runs either (with a
        simulated clock: every tick at its deadline, no waiting).
    n_ticks : int, optional
        Stop after this many deadlines (default: until :meth:`stop`).
    late_threshold_s : float, optional
        Start lateness above which a tick counts as late, s (default half a
        period).
    sleep_margin_s : float
        Sleep until this long before a deadline, then spin, s, [0, 1].  With
        the 1 ns timer slack the loop thread sets, a sleep overshoots by some
        tens of microseconds, so the default 50 us sleeps about half of a
        10 kHz period: the thread stays an "interactive" one for the
        scheduler (woken ahead of CPU hogs) and uses half a CPU, not a whole
        one.  0: never spin.
    watchdog_timeout_s : float or None
        Silence of the writes that makes the watchdog command 0 V, s, (0, 60]
        (default ``max(100 periods, 20 ms)``: a shared machine preempts the
        loop for several ms); None: no watchdog.  Off with a simulated clock
        (its time is not wall time).
    telemetry_capacity : int
        Ring rows (default 2**16).
    cpu, fifo_priority : int, optional
        CPU affinity and SCHED_FIFO priority (1-99) of the loop thread
        (:func:`apply_realtime_policy`; best effort).
    supervisor_timeout_s : float, optional
        The loop stops itself (0 V, ``supervisor_lost`` counted) when the owner
        has not called :meth:`kick` for this long, s, (0, 3600]: a hung or
        crashed supervisor (ROS executor) does not leave the loop running
        unsupervised.  Default: no supervision.  Off with a simulated clock.
    divergence : DivergenceMonitor, optional
        Its limits stop the loop the way they stop the offline simulator: at
        the detection tick the runner writes 0 V and stops (``diverged`` =
        1 for the error, 2 for the command, ``diverged_tick``).  Default off.
    shared : dict, optional
        Backing arrays ``ctl``, ``stats``, ``hist``, ``ring``, ``ring_index``
        (e.g. on ``multiprocessing.shared_memory``), so another process can
        read the accounting and the telemetry.

    Raises
    ------
    ValueError
        Any parameter out of range (named in the message).

    """

    def __init__(self, controller, hardware, r=None, u_ff=None, noise=None,
                 engine: str = 'auto', clock=None, n_ticks: int | None = None,
                 late_threshold_s: float | None = None, sleep_margin_s: float = 50e-6,
                 watchdog_timeout_s: float | None = -1.0, telemetry_capacity: int = 1 << 16,
                 cpu: int | None = None, fifo_priority: int | None = None,
                 supervisor_timeout_s: float | None = None, divergence=None, shared=None,
                 logger=None):
        if not isinstance(controller, RuntimeController):
            raise ValueError(f'controller must be a RuntimeController, '
                             f'got {type(controller).__name__}')
        for name in ('open', 'read', 'write', 'close', 'safe_output'):
            if not callable(getattr(hardware, name, None)):
                raise ValueError(f'hardware must implement the Hardware protocol '
                                 f'(cglp_core.runtime.hardware); {type(hardware).__name__} has no '
                                 f'{name}()')
        if engine not in ENGINES:
            raise ValueError(f'engine must be one of {", ".join(ENGINES)}; got {engine!r}')
        kernel_hw = callable(getattr(hardware, 'loop_kernel', None))
        if engine == 'numba' and not (kernel_hw and numba_available()):
            raise ValueError("engine='numba' needs numba and hardware with loop_kernel() "
                             '(a KernelHardware, e.g. stage_sim.hardware.EmulatedStage)')
        if engine == 'auto':
            engine = 'numba' if kernel_hw and numba_available() \
                and controller.backend == 'numba' else 'python'
        self.engine = engine
        self.controller = controller
        self.hardware = hardware
        self.fs = controller.fs
        hw_fs = getattr(hardware, 'fs', self.fs)
        if abs(hw_fs - self.fs) > 1e-9 * self.fs:
            raise ValueError(f'the hardware samples at {hw_fs:g} Hz, the controller at '
                             f'{self.fs:g} Hz')
        self.period_ns = 1e9 / self.fs
        self.clock = MonotonicClock() if clock is None else clock
        if not callable(getattr(self.clock, 'now_ns', None)):
            raise ValueError('clock must have now_ns() and sleep_ns() (MonotonicClock, '
                             'SimulatedClock)')
        self.simulated = bool(getattr(self.clock, 'simulated', False))
        self.limits = getattr(hardware, 'limits', HardwareLimits(-math.inf, math.inf))
        self.n_ticks = -1 if n_ticks is None else _index(n_ticks, 'n_ticks', 1)
        period_s = 1.0 / self.fs
        late = period_s / 2 if late_threshold_s is None else _seconds(
            late_threshold_s, 'late_threshold_s', 0.0, 1.0)
        margin = _seconds(sleep_margin_s, 'sleep_margin_s', 0.0, 1.0)
        if watchdog_timeout_s is not None and watchdog_timeout_s == -1.0:
            watchdog_timeout_s = max(100 * period_s, 20e-3)
        if watchdog_timeout_s is not None:
            _seconds(watchdog_timeout_s, 'watchdog_timeout_s', 0.0, 60.0, lo_open=True)
        self.watchdog_timeout_s = watchdog_timeout_s
        if supervisor_timeout_s is not None:
            _seconds(supervisor_timeout_s, 'supervisor_timeout_s', 0.0, 3600.0, lo_open=True)
        self.supervisor_timeout_s = supervisor_timeout_s
        if divergence is not None and not isinstance(divergence, DivergenceMonitor):
            raise ValueError('divergence must be a cglp_core.runtime.divergence.DivergenceMonitor'
                             f' or None, got {type(divergence).__name__}')
        self.divergence = divergence
        self._div = np.zeros(2)
        self.cpu = None if cpu is None else _index(cpu, 'cpu', 0, (os.cpu_count() or 1) - 1)
        self.fifo_priority = None if fifo_priority is None else _index(
            fifo_priority, 'fifo_priority', 1, 99)
        self.log = logger or log
        n_sig = None
        sig = []
        for name, x in (('r', r), ('u_ff', u_ff), ('noise', noise)):
            if x is None:
                sig.append(None)
                continue
            a = np.ascontiguousarray(x, dtype=float)
            if a.ndim != 1 or a.size == 0 or not np.all(np.isfinite(a)):
                raise ValueError(f'{name} must be a non-empty one-dimensional finite array')
            if n_sig is not None and a.size != n_sig:
                raise ValueError(f'{name} must have the length of the other signals ({n_sig}), '
                                 f'got {a.size}')
            n_sig = a.size
            sig.append(a)
        n_sig = n_sig or 1
        self.r, self.u_ff, self.noise = (np.zeros(n_sig) if a is None else a for a in sig)
        shared = shared or {}
        self.ctl = shared.get('ctl', np.zeros(N_CTL, dtype=np.int64))
        self.stats = shared.get('stats', np.zeros(N_STATS, dtype=np.int64))
        self.hist = shared.get('hist', np.zeros(HIST_BINS, dtype=np.int64))
        ring = shared.get('ring')
        self.ring = TelemetryRing(telemetry_capacity if ring is None else ring.shape[0], ring,
                                  shared.get('ring_index'))
        self.cfg = np.array([self.period_ns, float(self.n_ticks), float(self.simulated),
                             late * 1e9, margin * 1e9, float(STUCK_POLLS),
                             self.limits.command_min_v, self.limits.command_max_v,
                             0.0 if supervisor_timeout_s is None or self.simulated
                             else supervisor_timeout_s * 1e9,
                             divergence.e_limit if divergence else math.inf,
                             divergence.u_limit if divergence else math.inf,
                             float(divergence.hold_samples) if divergence else 0.0])
        M, p, s = controller.packed
        self._M, self._p, self._s = M, p, s
        self._Mb, self._pb = M.copy(), p.copy()
        self._bump = np.zeros(2 + controller.n_states)
        self._tb = np.zeros(6, dtype=np.int64)
        self.gamma = controller.gamma
        self._pending_gamma = None
        self._switches_seen = 0
        self._gamma_lock = threading.Lock()
        self.switch_log = []               # (tick, gamma) of every switch made
        self.last_fault = ''
        self.watchdog = None
        self.policy = {}
        self._thread = None
        self._error = None
        self._cpu_ns = 0
        self._wall_ns = 0
        self._t_start_ns = 0
        self.opened = False

    # ------------------------------------------------------------ lifecycle
    def open(self) -> None:  # noqa: A003 (public runner API, mirrors Hardware.open)
        """Open the hardware (0 V held).  :meth:`start`/:meth:`run` call it if needed."""
        if not self.opened:
            self.hardware.open()
            self.opened = True

    def _prepare_start(self) -> None:
        self.open()
        if self.engine == 'numba':
            _numba_loop()                    # compile/load before the clock starts
        else:
            self._python_kernels()
        if self.ctl[C_RUNNING]:
            raise RuntimeError('the runner is already running')
        if self.stats[S_SCHEDULED]:
            # its deadlines are absolute from the first start: a restart would skip them all
            raise RuntimeError('a RealtimeRunner runs once; build a new one to run again')
        self.ctl[C_STOP] = 0
        self.ctl[C_RUNNING] = 1
        t0 = int(self.clock.now_ns())
        if not self.simulated:
            t0 += int(2 * self.period_ns)       # first deadline a little ahead
        self.ctl[C_T0_NS] = t0
        sync = getattr(self.hardware, 'sync_clock', None)
        if callable(sync):
            sync(self.clock, t0)
        self.ctl[C_LAST_WRITE_NS] = 0
        self.kick()
        if self.watchdog_timeout_s is not None and not self.simulated:
            self.watchdog = Watchdog(self.watchdog_timeout_s, lambda: self.ctl[C_LAST_WRITE_NS],
                                     self.hardware.safe_output, self._on_watchdog)
            self.watchdog.start()

    def _on_watchdog(self, silence_s: float) -> None:
        self.log.error(f'rt runner watchdog: no command written for {1e3 * silence_s:.3g} ms: '
                       'commanded 0 V')

    def run(self) -> int:
        """Run the loop in the calling thread until stopped or ``n_ticks``; returns ticks run."""
        self._prepare_start()
        return self._body()

    def start(self) -> None:
        """Run the loop in a new thread (see :meth:`stop`, :meth:`join`)."""
        self._prepare_start()
        self._thread = threading.Thread(target=self._body, name='cglp rt runner', daemon=True)
        self._thread.start()

    def _body(self) -> int:
        self._error = None
        try:
            self.policy = apply_realtime_policy(self.cpu, self.fifo_priority, self.log)
        except Exception as exc:  # noqa: BLE001 - the policy is best effort
            self.log.warning(f'rt runner: scheduling policy failed ({exc}); best effort')
        cpu0 = time.clock_gettime_ns(time.CLOCK_THREAD_CPUTIME_ID)
        wall0 = time.monotonic_ns()
        self._t_start_ns = wall0
        done = 0
        try:
            done = self._run_numba() if self.engine == 'numba' else self._run_python()
        except BaseException as exc:
            self._error = exc
            self.log.error(f'rt runner: loop stopped by {type(exc).__name__}: {exc}')
            raise
        finally:
            self._cpu_ns += time.clock_gettime_ns(time.CLOCK_THREAD_CPUTIME_ID) - cpu0
            self._wall_ns += time.monotonic_ns() - wall0
            self._zero_output()
            self.ctl[C_RUNNING] = 0
            watchdog = self.watchdog
            if watchdog is not None:          # the loop ended cleanly: 0 V is written
                watchdog.stop()
        return done

    def _zero_output(self) -> None:
        try:
            self.hardware.write(0.0)
        except Exception as exc:  # noqa: BLE001 - the safe output is the fallback
            self.log.error(f'rt runner: write(0 V) on stop failed ({exc}); forcing safe_output')
            self.hardware.safe_output()

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the loop (0 V is written as it ends) and the watchdog."""
        self.ctl[C_STOP] = 1
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout_s)
            if thread.is_alive():
                self.log.error('rt runner: loop thread did not stop; forcing 0 V')
                self.hardware.safe_output()
            else:
                self._thread = None
        if self.watchdog is not None:
            self.watchdog.stop()
            self.watchdog = None

    def join(self, timeout_s: float | None = None) -> bool:
        """Wait for the loop thread to end (``n_ticks`` reached); True if it did."""
        thread = self._thread
        if thread is None:
            return True
        thread.join(timeout_s)
        return not thread.is_alive()

    def close(self) -> None:
        """Stop, then close the hardware (0 V)."""
        self.stop()
        if self.opened:
            self.hardware.close()
            self.opened = False

    def kick(self) -> None:
        """
        Signal that the owner is alive.

        With ``supervisor_timeout_s``: call more often than that.
        """
        self.ctl[C_KICK_NS] = time.monotonic_ns()

    @property
    def running(self) -> bool:
        return bool(self.ctl[C_RUNNING])

    # ------------------------------------------------------------ gamma
    def request_gamma(self, gamma: float) -> None:
        """
        Redesign at ``gamma`` (in the caller's thread) and switch bumplessly at the next tick.

        A switch still waiting is replaced.  The loop is never blocked: the
        redesign is :meth:`RuntimeController.prepare_gamma` (milliseconds), the
        loop then copies the packed arrays at a sample boundary.

        Raises
        ------
        ValueError
            As :meth:`RuntimeController.prepare_gamma` (gamma outside [-1, 1],
            a linear design, a failed redesign); nothing changes.

        """
        prepared = self.controller.prepare_gamma(gamma)
        dc = prepared.discrete
        # the controller's own packing options: limits, anti-windup, reset variant
        M, p, _ = self.controller.pack(prepared.design, dc)
        if M.shape != self._M.shape or p.shape != self._p.shape:
            raise ValueError('the redesigned controller has another structure; cannot switch')
        bump = np.zeros_like(self._bump)
        ii = dc.integrator_index
        if ii is not None and dc.C[ii] != 0.0:
            bump[:3] = 1.0, float(ii), float(dc.C[ii])
        else:
            c = dc.C.copy()
            c[:dc.n_reset] = 0.0
            norm = float(c @ c)
            if norm > 0.0:
                bump[0], bump[1] = 2.0, norm
                bump[2:] = c
        # The loop reads the buffers while it switches and clears the flag only after the
        # copy: a switch still waiting is taken back only when the loop is not running,
        # else it is let through first (one tick, about 100 us).  Wait outside the lock:
        # the Python engine takes it to switch.
        deadline = time.monotonic() + 1.0
        while self.ctl[C_PENDING] and self.running and time.monotonic() < deadline:
            time.sleep(1e-4)
        with self._gamma_lock:
            if self.ctl[C_PENDING] and self.running:
                raise ValueError('the previous gamma switch was not taken by the loop within '
                                 '1 s (is it stalled?); nothing changed')
            self._poll_switch_locked()
            self.ctl[C_PENDING] = 0
            self._Mb[:] = M
            self._pb[:] = p
            self._bump[:] = bump
            self._pending_gamma = prepared.gamma
            self._switches_seen = int(self.stats[S_SWITCHES])
            self.ctl[C_PENDING] = 1

    def poll_switch(self) -> tuple[int, float] | None:
        """
        ``(tick, gamma)`` of a switch the loop made since the last poll (None if none).

        Also updates :attr:`gamma` (the gamma in effect) and :attr:`switch_log`;
        :meth:`status` polls too.  (The :class:`RuntimeController` keeps
        describing the design it was built with: the runner switches its packed
        arrays in place.)
        """
        with self._gamma_lock:
            return self._poll_switch_locked()

    def _poll_switch_locked(self):
        """:meth:`poll_switch` with ``_gamma_lock`` held."""
        if self._pending_gamma is None or self.ctl[C_PENDING]:
            return None
        if int(self.stats[S_SWITCHES]) == self._switches_seen:
            return None
        g, self._pending_gamma = self._pending_gamma, None
        self.gamma = g
        item = (int(self.stats[S_SWITCH_TICK]), g)
        self.switch_log.append(item)
        return item

    # ------------------------------------------------------------ engines
    def _run_numba(self) -> int:
        loop = _numba_loop()
        step_fn, pstate, pparams, io = self.hardware.loop_kernel()
        done = int(loop(step_fn, pstate, pparams, io, self._M, self._p, self._s, self._Mb,
                        self._pb, self._bump, self.r, self.u_ff, self.noise, self.cfg, self.ctl,
                        self.stats, self.hist, self.ring.data, self.ring.index, self._div,
                        self._tb))
        if self.stats[S_DIVERGED]:
            self.log.error(f'rt runner: {self.divergence_message()}: 0 V, loop stopped')
        if self.simulated:
            self.clock.t = deadline_ns(int(self.ctl[C_T0_NS]), int(self.stats[S_SCHEDULED]),
                                       self.period_ns)
        return done

    def _wait(self, target: int) -> int:
        clock = self.clock
        if self.simulated:
            now = clock.now_ns()
            if now < target:
                clock.sleep_ns(target - now)
            return clock.now_ns()
        margin = int(self.cfg[F_MARGIN_NS])
        last, same = -1, 0
        while True:
            now = clock.now_ns()
            if now >= target:
                return now
            if now == last:
                same += 1
                if same >= STUCK_POLLS:
                    self.stats[S_CLOCK_STUCK] += 1
                    return now
            else:
                last, same = now, 0
            if target - now > margin:
                clock.sleep_ns(target - now - margin)

    def _fault(self, stat: int, message: str) -> None:
        st = self.stats
        st[stat] += 1
        st[S_FAULTED] += 1
        if not st[S_FAULT_ACTIVE]:
            self.log.error(f'rt runner: {message}: commanding 0 V until good samples return')
        st[S_FAULT_ACTIVE] = 1
        self.last_fault = message

    def _python_kernels(self):
        """Return the kernels the Python engine calls: compiled with the numba backend."""
        if self.controller.backend == 'numba':
            jit(divergence_update)
            return jit(controller_step), jit(apply_switch), jit(ring_push)
        return controller_step, apply_switch, ring_push

    def _run_python(self) -> int:
        hw, clock, st, ctl = self.hardware, self.clock, self.stats, self.ctl
        step, switch, push = self._python_kernels()
        M, p, s, Mb, pb, bump = self._M, self._p, self._s, self._Mb, self._pb, self._bump
        ring, ridx, hist = self.ring.data, self.ring.index, self.hist
        r, uff, noise = self.r, self.u_ff, self.noise
        n_sig = r.size
        n = M.shape[1]
        period = self.period_ns
        late_ns = int(self.cfg[F_LATE_NS])
        cmd_min, cmd_max = self.limits.command_min_v, self.limits.command_max_v
        n_ticks = self.n_ticks
        supervisor = 0 if self.simulated else int(self.cfg[F_SUPERVISOR_NS])
        e_limit, u_limit, hold = (float(self.cfg[i]) for i in (F_E_LIMIT, F_U_LIMIT, F_HOLD))
        div = self._div
        div_update = jit(divergence_update) if self.controller.backend == 'numba' \
            else divergence_update
        diverged = False
        t0 = int(ctl[C_T0_NS])
        k = int(st[S_SCHEDULED])
        t_prev = -math.inf
        run = 0
        while ctl[C_STOP] == 0 and (n_ticks < 0 or k < n_ticks):
            target = deadline_ns(t0, k, period)
            now = self._wait(target)
            if supervisor > 0 and now - ctl[C_KICK_NS] > supervisor:
                st[S_SUPERVISOR_LOST] += 1
                break
            flags = 0
            if record_lateness(hist, st, now - target, late_ns):
                flags |= FLAG_LATE
            kn = tick_index(t0, now, period)
            if kn > k:                             # woke after the next deadline: skip
                if 0 <= n_ticks < kn:
                    kn = n_ticks                   # deadlines after the run are not counted
                st[S_SKIPPED] += kn - k
                st[S_MISSED] += kn - k
                k = kn
                if 0 <= n_ticks <= k:
                    st[S_SCHEDULED] = k
                    break
            i_sig = k if k < n_sig else n_sig - 1
            rk, ffk = float(r[i_sig]), float(uff[i_sig])
            nk = float(noise[k]) if k < n_sig else 0.0
            good = False
            try:
                y, t_hw = hw.read()
                y, t_hw = float(y), float(t_hw)
                if y - y != 0.0:
                    self._fault(S_NONFINITE_READS, f'read() returned y = {y!r} at tick {k}')
                else:
                    good = True
                    if t_hw <= t_prev:
                        st[S_STALE_READS] += 1
                    t_prev = t_hw
            except Exception as exc:  # noqa: BLE001 - any driver error is a faulted tick
                y = math.nan
                self._fault(S_READ_ERRORS, f'read() raised {type(exc).__name__}: {exc} '
                            f'at tick {k}')
            e = rk - y
            if ctl[C_PENDING] != 0 and good:
                with self._gamma_lock:
                    if ctl[C_PENDING] != 0:
                        switch(M, p, s, Mb, pb, bump, rk - (y + nk))
                        st[S_SWITCHES] += 1
                        st[S_SWITCH_TICK] = k
                        ctl[C_PENDING] = 0
                        flags |= FLAG_SWITCH
            if good:
                u = step(M, p, s, rk - (y + nk), ffk)
                if u - u != 0.0:
                    s[:] = 0.0
                    u = 0.0
                    self._fault(S_NONFINITE_U, f'non-finite controller output at tick {k} '
                                '(state zeroed)')
                    flags |= FLAG_FAULT
                else:
                    if st[S_FAULT_ACTIVE]:
                        st[S_FAULT_ACTIVE] = 0
                        st[S_RECOVERIES] += 1
                        self.log.info(f'rt runner: recovered at tick {k} ({self.last_fault})')
                    if s[n + 3] != 0.0:
                        st[S_SATURATED] += 1
                        flags |= FLAG_SATURATED
                    if hold > 0.0:
                        code = div_update(div, e, s[n + 2], e_limit, u_limit, hold)
                        if code:                   # 0 V now, then the loop stops
                            st[S_DIVERGED] = code
                            st[S_DIVERGED_TICK] = k
                            u = 0.0
                            flags |= FLAG_FAULT
                            diverged = True
            else:
                u = 0.0
                flags |= FLAG_FAULT
            u = min(max(u, cmd_min), cmd_max)
            t_before = clock.now_ns()
            try:
                hw.write(u)
            except Exception as exc:  # noqa: BLE001 - counted; the watchdog backs it up
                st[S_WRITE_ERRORS] += 1
                flags |= FLAG_FAULT
                self.last_fault = f'write() raised {type(exc).__name__}: {exc} at tick {k}'
            t_w = clock.now_ns()
            if t_w - t_before > period:
                st[S_SLOW_WRITES] += 1
            ctl[C_LAST_WRITE_NS] = t_w
            st[S_BUSY_NS] += t_w - now
            if t_w >= deadline_ns(t0, k + 1, period):
                st[S_LATE_WRITES] += 1
                st[S_MISSED] += 1
                flags |= FLAG_MISSED
            push(ring, ridx, float(k), (now - t0) * 1e-9, rk, y, e, u, float(flags))
            st[S_TICKS] += 1
            st[S_LAST_K] = k
            run += 1
            k += 1
            st[S_SCHEDULED] = k
            if diverged:
                self.log.error(f'rt runner: {self.divergence_message()}: 0 V, loop stopped')
                break
        return run

    # ------------------------------------------------------------ figures
    def cpu_share(self) -> float:
        """CPU time of the loop thread over its wall time (1.0 = one whole CPU)."""
        cpu, wall = self._cpu_ns, self._wall_ns
        thread = self._thread
        if thread is not None and thread.is_alive() and self._t_start_ns:
            try:
                cid = time.pthread_getcpuclockid(thread.ident)
                cpu += time.clock_gettime_ns(cid)
                wall += time.monotonic_ns() - self._t_start_ns
            except (OSError, AttributeError):
                pass
        return cpu / wall if wall > 0 else math.nan

    def status(self) -> dict:
        """Return the accounting (see the module notes) and the jitter percentiles."""
        self.poll_switch()
        st = {name: int(v) for name, v in zip(STAT_NAMES, self.stats)}
        hist = self.hist.copy()
        sched = st['scheduled']
        st.update(
            missed_fraction=st['missed'] / sched if sched else 0.0,
            late_fraction=st['late'] / sched if sched else 0.0,
            jitter_p50_us=hist_percentile_us(hist, 0.50),
            jitter_p99_us=hist_percentile_us(hist, 0.99),
            jitter_p999_us=hist_percentile_us(hist, 0.999),
            jitter_max_us=st['max_late_ns'] * 1e-3,
            busy_fraction=(st['busy_ns'] / (st['ticks'] * self.period_ns)
                           if st['ticks'] else 0.0),
            telemetry_written=self.ring.written, telemetry_dropped=self.ring.dropped,
            watchdog_trips=self.watchdog.trips if self.watchdog is not None else 0,
            gamma=self.gamma, engine=self.engine, running=self.running)
        return st

    def divergence_message(self) -> str:
        """
        Return ``'diverged at t = ... s (...)'``.

        The message of :func:`cglp_core.runtime.divergence.divergence_message`.
        """
        from cglp_core.runtime.divergence import divergence_message, SIGNALS
        code = int(self.stats[S_DIVERGED])
        if not code or self.divergence is None:
            return 'ok'
        d = self.divergence
        return divergence_message(int(self.stats[S_DIVERGED_TICK]), SIGNALS[code], self.fs,
                                  d.e_limit, d.u_limit, d.hold_samples)

    @property
    def error(self):
        """Return the exception that ended the loop thread, if any."""
        return self._error
