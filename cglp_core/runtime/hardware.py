"""The hardware interface of the real-time runner (ROS-free), its watchdog and a driver template.

A :class:`Hardware` is one actuator/sensor axis sampled by
:class:`cglp_core.runtime.rt_runner.RealtimeRunner`:

``open()``
    Acquire the device (map the DAQ, bring the EtherCAT slave to OP, power
    the amplifier at 0 V).  Called once before the first tick.
``read() -> (position_m, t_s)``
    The latest position sample in metres and the time at which the device
    took it, in seconds on the device's (or the host's) clock.  May raise, or
    return a non-finite position: the runner then commands 0 V for that tick,
    counts it and recovers when good samples return.
``write(command_v)``
    Latch the actuator command in volts (held until the next write: ZOH).
    The runner clamps it to :attr:`HardwareLimits.command_min_v`,
    :attr:`~HardwareLimits.command_max_v` first.
``close()``
    Command 0 V and release the device.  Idempotent.
``safe_output()``
    Command 0 V *now*, from any thread (the watchdog calls it while the loop
    thread may be stuck inside ``read``/``write``).  Must not block.
``limits``
    :class:`HardwareLimits`: amplifier range and end stops.

What a driver must provide beyond these calls (the template
:class:`DriverTemplate` says where each goes): a bounded ``read``/``write``
(well under one sample period; a blocking call is counted as a missed
deadline, never waited on forever), timestamps that increase by one period
per sample, and -- for a real amplifier -- a *hardware* watchdog (the DAQ's or
the EtherCAT sync manager's) that drops the output to 0 V when the host stops
writing, because a software :class:`Watchdog` dies with the process that runs
it.

The emulator implementation is :class:`stage_sim.hardware.EmulatedStage`; it
also offers the compiled fast path (:class:`KernelHardware`) with which the
runner runs its whole tick loop in one GIL-free numba function.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

__all__ = ['HardwareLimits', 'Hardware', 'KernelHardware', 'Watchdog', 'DriverTemplate',
           'IO_COMMAND', 'IO_SAMPLE', 'IO_MEASUREMENT', 'IO_T0_NS', 'IO_SIZE']

#: Layout of the float64 ``io`` array of :class:`KernelHardware` (shared by the
#: compiled loop, the Python methods of the emulator and the watchdog).
IO_COMMAND, IO_SAMPLE, IO_MEASUREMENT, IO_T0_NS = range(4)
IO_SIZE = 4


@dataclass(frozen=True)
class HardwareLimits:
    """What the hardware can take and reach (SI units).

    Parameters
    ----------
    command_min_v, command_max_v : float
        Amplifier input range, V; ``command_min_v < 0 < command_max_v``
        (0 V must be a valid command: it is the safe output).  Infinite
        allowed (an emulator without saturation).
    position_min_m, position_max_m : float
        End stops, m; ``position_min_m < position_max_m``, infinite allowed.

    Raises
    ------
    ValueError
        A bound that is NaN, or bounds in the wrong order (named in the message).
    """

    command_min_v: float = -10.0
    command_max_v: float = 10.0
    position_min_m: float = -math.inf
    position_max_m: float = math.inf

    def __post_init__(self):
        for name in ('command_min_v', 'command_max_v', 'position_min_m', 'position_max_m'):
            try:
                value = float(getattr(self, name))
            except (TypeError, ValueError):
                value = math.nan
            if math.isnan(value):
                raise ValueError(f'{name} must be a number, got {getattr(self, name)!r}')
            object.__setattr__(self, name, value)
        if not self.command_min_v < 0.0 < self.command_max_v:
            raise ValueError(f'command_min_v < 0 < command_max_v is required (0 V is the safe '
                             f'output), got [{self.command_min_v:g}, {self.command_max_v:g}] V')
        if not self.position_min_m < self.position_max_m:
            raise ValueError(f'position_min_m must be below position_max_m, got '
                             f'[{self.position_min_m:g}, {self.position_max_m:g}] m')

    def clamp(self, command_v: float) -> float:
        """``command_v`` limited to the amplifier range."""
        return min(max(command_v, self.command_min_v), self.command_max_v)


@runtime_checkable
class Hardware(Protocol):
    """One sampled axis (see the module notes for the contract of each call)."""

    limits: HardwareLimits

    def open(self) -> None: ...

    def read(self) -> tuple[float, float]: ...

    def write(self, command_v: float) -> None: ...

    def close(self) -> None: ...

    def safe_output(self) -> None: ...


@runtime_checkable
class KernelHardware(Hardware, Protocol):
    """Hardware whose read/write are a numba kernel: the runner's GIL-free fast path.

    ``loop_kernel()`` returns ``(step_fn, state, params, io)``: ``step_fn(state,
    params, u) -> y`` advances the device one sample holding ``u`` (signature
    ``float64(float64[::1], float64[::1], float64)``) and ``io`` is the float64
    array of :data:`IO_SIZE` entries shared with the Python methods:
    ``io[IO_COMMAND]`` the held command (V), ``io[IO_SAMPLE]`` the device's
    sample index, ``io[IO_MEASUREMENT]`` its newest reading (m) and
    ``io[IO_T0_NS]`` the monotonic time (ns) of its sample 0.  The device is
    *sample-clocked*: when read or written at time ``t`` it first advances to
    the sample whose period contains ``t`` holding the old command, so a late
    write takes effect from the next sample on, as with a DAC updated on its
    sample clock.  ``sync_clock(clock, t0_ns)`` aligns that sample clock with
    the runner's deadlines.
    """

    def loop_kernel(self): ...

    def sync_clock(self, clock, t0_ns: int) -> None: ...


class Watchdog:
    """Commands 0 V when the loop has not written for longer than ``timeout_s``.

    A daemon thread checks every ``timeout_s / 4`` the time of the last write
    (``last_write_ns()``, monotonic ns, 0 = nothing written yet) and calls
    ``trip()`` (the hardware's :meth:`Hardware.safe_output`) once per
    silence: a later write re-arms it.  It guards against a loop thread that
    hangs or dies; it cannot guard against the death of its own process,
    which is what the device's hardware watchdog is for.

    Parameters
    ----------
    timeout_s : float
        Silence that trips it, s, in (0, 60].
    last_write_ns : callable
        ``() -> int``, monotonic ns of the newest write.
    trip : callable
        ``() -> None``: command 0 V; must not block.
    on_trip : callable, optional
        ``(silence_s) -> None``, called after ``trip`` (logging, counters).
    """

    def __init__(self, timeout_s: float, last_write_ns, trip, on_trip=None):
        timeout = float(timeout_s) if isinstance(timeout_s, (int, float)) else math.nan
        if not 0.0 < timeout <= 60.0:
            raise ValueError(f'timeout_s must lie in (0, 60] s, got {timeout_s!r}')
        self.timeout_s = timeout
        self._last_write_ns = last_write_ns
        self._trip = trip
        self._on_trip = on_trip
        self.trips = 0
        self._tripped_at = None            # the last_write_ns value of the silence that tripped
        self._stop = threading.Event()
        self._thread = None

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name='cglp watchdog', daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop watching (the output is left as it is)."""
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join()

    def check(self, now_ns: int | None = None) -> bool:
        """One check (the thread's body); True if it tripped now."""
        last = int(self._last_write_ns())
        if last <= 0 or last == self._tripped_at:
            return False
        now = time.monotonic_ns() if now_ns is None else int(now_ns)
        silence = (now - last) * 1e-9
        if silence <= self.timeout_s:
            return False
        self._trip()
        self._tripped_at = last
        self.trips += 1
        if self._on_trip is not None:
            self._on_trip(silence)
        return True

    def _run(self) -> None:
        period = self.timeout_s / 4.0
        while not self._stop.wait(period):
            self.check()


class DriverTemplate:
    """Where a real DAQ or EtherCAT driver plugs in (a template: every call raises).

    Copy this class, keep the signatures and fill in each method; the runner
    needs nothing else.  Each method says what it must do and how long it may
    take (at 10 kHz the whole tick -- read, controller, write -- has 100 us,
    and the controller takes about 1 us).

    Parameters
    ----------
    limits : HardwareLimits
        The amplifier range and the end stops of the rig.
    """

    def __init__(self, limits: HardwareLimits = HardwareLimits()):
        self.limits = limits

    def open(self) -> None:
        """Acquire the device and leave its output at 0 V.

        E.g. a DAQ: open the card, configure one analog input (encoder
        counter) and one analog output, set the output to 0 V, and arm the
        card's *hardware* watchdog (output to 0 V if not written for a few
        periods).  EtherCAT (SOEM/IgH): bring the slaves to OP with the
        distributed clock at ``fs`` and enable the sync-manager watchdog.
        """
        raise NotImplementedError('DriverTemplate.open: acquire the device, output 0 V, arm '
                                  'the hardware watchdog (see the docstring)')

    def read(self) -> tuple[float, float]:
        """The newest position (m, converted from counts) and its device timestamp (s).

        Bounded time (a few microseconds: a register read, or the process
        image of the last EtherCAT frame).  Raise on a device error; return
        NaN for an invalid sample (encoder error bit): the runner commands
        0 V for it and recovers when valid samples return.
        """
        raise NotImplementedError('DriverTemplate.read: return (position_m, t_s) of the newest '
                                  'sample, bounded in time')

    def write(self, command_v: float) -> None:
        """Latch ``command_v`` (V, already within ``limits``) on the amplifier output.

        Bounded time; the output must hold until the next write.  This also
        feeds the hardware watchdog.
        """
        raise NotImplementedError('DriverTemplate.write: latch the command on the output, '
                                  'feed the hardware watchdog')

    def safe_output(self) -> None:
        """0 V now, callable from another thread while read/write may be blocked."""
        raise NotImplementedError('DriverTemplate.safe_output: force the output to 0 V '
                                  '(non-blocking, thread-safe)')

    def close(self) -> None:
        """0 V, disable the amplifier, release the device (idempotent)."""
        raise NotImplementedError('DriverTemplate.close: 0 V and release the device')
