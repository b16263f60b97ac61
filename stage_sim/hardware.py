"""The stage emulator as a :class:`cglp_core.runtime.hardware.Hardware` (and its compiled fast path).

:class:`EmulatedStage` wraps a :class:`stage_sim.physics.Stage` as a
*sample-clocked* device: its physics advances one sample per sample period of
a clock, holding the last written command (ZOH), like a DAQ whose ADC and DAC
run on their own sample clock.  A read or a write at time ``t`` first advances
the stage to the sample whose period contains ``t``.  So a command written in
time (before the next sample boundary) acts from the next sample on, exactly
as in the offline simulator (:func:`cglp_core.sim.simulate.simulate`), and a late
command acts one (or more) samples later -- the effect a missed deadline has
on a real rig.  With :class:`cglp_core.runtime.rt_runner.SimulatedClock` the device
is deterministic.

Every per-sample quantity lives in the stage's ``state`` array and a small
``io`` array (:data:`cglp_core.runtime.hardware.IO_SIZE`: held command, sample index,
newest reading, sample-clock origin), which the Python methods here, the
runner's compiled loop (:meth:`EmulatedStage.loop_kernel`) and the watchdog
(:meth:`EmulatedStage.safe_output`) share.
"""
from __future__ import annotations

import math

import numpy as np

from cglp_core._jit import jit, kernel
from cglp_core.runtime.hardware import (IO_COMMAND, IO_MEASUREMENT, IO_SAMPLE, IO_SIZE, IO_T0_NS,
                                HardwareLimits)

from stage_sim.physics import Stage, make_stage, stage_step

__all__ = ['EmulatedStage', 'advance_to']


def _tick_index(t0, t, period_ns):
    from cglp_core.runtime.rt_runner import tick_index
    return tick_index(t0, t, period_ns)


@kernel
def advance_to(state, params, io, k_target):
    """Step the stage up to sample ``k_target`` holding ``io[IO_COMMAND]``; returns the reading."""
    k = io[IO_SAMPLE]
    y = io[IO_MEASUREMENT]
    u = io[IO_COMMAND]
    while k < k_target:
        y = stage_step(state, params, u)
        k += 1.0
    io[IO_SAMPLE] = k
    io[IO_MEASUREMENT] = y
    return y


class EmulatedStage:
    """The stage emulator behind the runner's hardware interface.

    Parameters
    ----------
    stage : Stage, optional
        The emulated axis; default ``make_stage(preset, fs, **overrides)``.
    preset : {'nominal', 'spyder'}
    fs : float
        Sample rate, Hz (ignored when ``stage`` is given).
    initial_position : float
        :meth:`open` puts the stage at rest here, m.
    clock : object, optional
        ``now_ns()`` source of the sample clock (default
        :class:`cglp_core.runtime.rt_runner.MonotonicClock`); the runner replaces it
        with its own by :meth:`sync_clock`.
    **overrides
        :class:`stage_sim.physics.StageConfig` fields.

    Notes
    -----
    ``limits``: the amplifier range is the stage's ``saturation`` (infinite
    for the nominal preset), the end stops its ``end_stop``.
    """

    def __init__(self, stage: Stage | None = None, preset: str = 'nominal', fs: float = 10e3,
                 initial_position: float = 0.0, clock=None, **overrides):
        if stage is None:
            stage = make_stage(preset, fs, **overrides)
        elif overrides:
            raise ValueError(f'stage options {sorted(overrides)} need preset=, not a Stage')
        if not isinstance(stage, Stage):
            raise ValueError(f'stage must be a stage_sim.physics.Stage, got {type(stage).__name__}')
        self.stage = stage
        x0 = float(initial_position)
        lim = stage.config.end_stop
        if not math.isfinite(x0) or abs(x0) > lim:
            raise ValueError(f'initial_position must lie in [-{lim:g}, {lim:g}] m (end stops), '
                             f'got {initial_position!r}')
        self.initial_position = x0
        sat = stage.config.saturation
        self.limits = HardwareLimits(-sat, sat, -lim, lim)
        self.fs = stage.fs
        self.io = np.zeros(IO_SIZE)
        if clock is None:
            from cglp_core.runtime.rt_runner import MonotonicClock
            clock = MonotonicClock()
        self._clock = clock
        self._period_ns = 1e9 / self.fs
        self._advance = jit(advance_to)
        self.is_open = False

    # ------------------------------------------------------------ Hardware
    def open(self) -> None:
        """At rest at ``initial_position``, 0 V held, sample 0 now."""
        self.stage.reset(self.initial_position)
        io = self.io
        io[IO_COMMAND] = 0.0
        io[IO_SAMPLE] = 0.0
        io[IO_MEASUREMENT] = self.stage.measure()
        io[IO_T0_NS] = float(self._clock.now_ns())
        self.is_open = True

    def sync_clock(self, clock, t0_ns: int) -> None:
        """Run the sample clock on ``clock`` with sample 0 at ``t0_ns`` (the runner's start).

        The physical state carries on; only the sample count restarts at 0.
        """
        self._clock = clock
        self.io[IO_SAMPLE] = 0.0
        self.io[IO_T0_NS] = float(t0_ns)

    def _sample_now(self) -> int:
        return _tick_index(int(self.io[IO_T0_NS]), self._clock.now_ns(), self._period_ns)

    def read(self) -> tuple[float, float]:
        """``(reading_m, t_s)``: the encoder at the current sample, ``t = k / fs``."""
        if not self.is_open:
            raise RuntimeError('EmulatedStage.read before open()')
        y = self._advance(self.stage._state, self.stage._params, self.io,
                          float(self._sample_now()))
        return float(y), self.io[IO_SAMPLE] / self.fs

    def write(self, command_v: float) -> None:
        """Hold ``command_v`` from the next sample boundary on (saturation is the stage's)."""
        if not self.is_open:
            raise RuntimeError('EmulatedStage.write before open()')
        u = float(command_v)
        if u - u != 0.0:
            raise ValueError(f'command_v must be a finite number (V), got {command_v!r}')
        self._advance(self.stage._state, self.stage._params, self.io, float(self._sample_now()))
        self.io[IO_COMMAND] = u

    def safe_output(self) -> None:
        """0 V held from now on (thread-safe: one float store)."""
        self.io[IO_COMMAND] = 0.0

    def close(self) -> None:
        self.io[IO_COMMAND] = 0.0
        self.is_open = False

    # ------------------------------------------------------------ fast path
    def loop_kernel(self):
        """``(step_fn, state, params, io)`` for the runner's compiled loop (KernelHardware)."""
        return jit(stage_step), self.stage._state, self.stage._params, self.io

    # ------------------------------------------------------------ inspection
    @property
    def output_v(self) -> float:
        """The command the amplifier holds now, V."""
        return float(self.io[IO_COMMAND])

    @property
    def sample(self) -> int:
        """The device's sample index."""
        return int(self.io[IO_SAMPLE])

    def __repr__(self) -> str:
        return f'EmulatedStage({self.stage!r}, fs={self.fs:g} Hz)'
