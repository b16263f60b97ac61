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
The ``stage_sim`` node: the stage emulator (:mod:`stage_sim.physics`) on ROS topics.

The stepping rules (lockstep and realtime, late / duplicate / early commands,
stall, end stops, the end of the run) are :class:`stage_sim.stepper.StageStepper`;
this node decodes commands, runs its timers and publishes what the stepper returns.

Publishes ``cglp/encoder`` (y_k, stamped k/fs) and its sample clock
``cglp/clock`` (relative names: the node's namespace is the axis; with
``publish_sim_clock``, lockstep only, also the absolute ``/clock`` that
``use_sim_time`` nodes follow); subscribes to ``cglp/command`` (u_k).
Parameters: :data:`cglp_ros.params.STAGE` (``preset`` and every
:class:`~stage_sim.physics.StageConfig` effect; each effect defaults to the
preset's value).

Modes
    ``lockstep``: publish y_k, wait for u_k (stamped k), step, publish y_{k+1}.
    Commands stamped with another sample are counted and ignored.  Nothing is
    dropped and the run is deterministic (see :mod:`cglp_ros.nodes.common`).
    Every encoder sample carries this run's id in ``header.frame_id`` (drawn
    at start-up); a command tagged with another run is ignored.  While u_k
    does not come, y_k and cglp/clock k go out again every
    ``resend_period_s``, and after ``lockstep_stall_timeout_s`` an ERROR names
    the controller (``doc/lockstep.md``).

    ``realtime``: a steady-clock timer at ``sample_rate_hz`` advances the
    physics to ``floor((now - t0) fs)`` holding the latest command (several
    steps if the timer was late: *missed* ticks, seen by the controller as gaps
    in the encoder stamps) and publishes the newest y_k.  A command for an
    older sample than the newest published one is *late*.  The loop latency is
    the wall time from publishing y_k to receiving u_k.  No command for
    ``stall_timeout_factor`` sample periods: hold 0 V (watchdog) and report.

The stage starts at rest at ``initial_position`` once the encoder has
``wait_for_subscribers`` matched subscriptions and the command a publisher
(plus ``start_settle_s``), or when an in-process owner calls :meth:`start`.
End-stop hits, amplifier saturation, non-finite commands, late commands and
latency percentiles go to ``/diagnostics`` (status ``<node>: stage``; stamped
with the sample time in lockstep mode, the node clock in realtime mode).
"""
from __future__ import annotations

import dataclasses
import math
import sys
import time

from cglp_ros import params as P
from cglp_ros.nodes import qos as Q
from cglp_ros.nodes.common import (
    diagnostic_array,
    ERROR,
    LatencyStats,
    node_main,
    OK,
    raw_publisher,
    StartGate,
    WARN,
)
from cglp_ros.wire import topics as T
from cglp_ros.wire.codec import (decode_clock, encode_clock, tagged_joint_decoder,
                                 tagged_joint_encoder)
from cglp_ros.wire.stamps import new_run_id, RUN_ID_LEN, sample_of, split_stamp, stamp_ns
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from stage_sim.stepper import OK as OK_LEVEL
from stage_sim.stepper import Sample, StageEvent, StageStepper, StepperConfig

__all__ = ['StageNode', 'main']

#: The task of the node's /diagnostics status (``<node name>: stage``).
DIAG_TASK = 'stage'
_LEVELS = {0: OK, 1: WARN, 2: ERROR}
#: Minimum time between two log lines of the same fault kind, s (diagnostics are not throttled).
LOG_THROTTLE_S = 1.0


class StageNode(Node):
    """The emulator node (see the module docstring)."""

    def __init__(self, node_name: str = 'stage_sim', **kwargs):
        super().__init__(node_name, **kwargs)
        table = P.STAGE
        preset_p = P.by_name(table)['preset']
        self.declare_parameter('preset', preset_p.default, preset_p.descriptor())
        preset = self.get_parameter('preset').value
        reason = P.check_value(preset_p, preset)
        if reason:
            raise P.ParamError(reason)
        self.p = P.snapshot(table, P.declare_all(self, table, P.preset_defaults(preset)))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        p = self.p
        self.fs = p.sample_rate_hz
        self.mode = p.mode
        self.realtime = self.mode == 'realtime'
        self.n_samples = int(round(p.duration * self.fs))
        self.stage = P.stage_from_params(p.as_dict())
        #: This run's id (lockstep): in header.frame_id of every encoder sample.
        self.run_id = '' if self.realtime else new_run_id()
        self.stepper = StageStepper(self.stage, StepperConfig(
            fs=self.fs, realtime=self.realtime, n_samples=self.n_samples,
            stall_timeout_s=p.stall_timeout_factor / self.fs,
            initial_position=p.initial_position, resend_period_s=p.resend_period_s,
            lockstep_stall_timeout_s=p.lockstep_stall_timeout_s,
            recorder_window=int(p.recorder_window)), self._on_event, run=self.run_id)

        qos = T.data_qos()
        self._enc = tagged_joint_encoder((1, 0, 0), self.run_id)
        lossless = not self.realtime        # the qos_overrides a lockstep loop refuses
        self.encoder_pub = Q.create_publisher(self, _msg('JointState'), T.ENCODER, qos,
                                              lossless=lossless)
        self.clock_pub = (Q.create_publisher(self, _msg('Clock'), T.CLOCK, qos,
                                             lossless=lossless)
                          if p.publish_clock else None)
        # /clock is absolute (rclpy's TimeSource): only when asked, never in realtime mode
        self.sim_clock_pub = (Q.create_publisher(self, _msg('Clock'), T.SIM_CLOCK, qos)
                              if p.publish_sim_clock and not self.realtime else None)
        self.diag_pub = Q.create_publisher(self, _msg('DiagnosticArray'), T.DIAGNOSTICS, 10)
        self._pub_encoder = raw_publisher(self.encoder_pub)
        self._pub_clock = raw_publisher(self.clock_pub) if self.clock_pub is not None else None
        self._pub_sim_clock = (raw_publisher(self.sim_clock_pub)
                               if self.sim_clock_pub is not None else None)
        self._dec = tagged_joint_decoder((0, 0, 1), RUN_ID_LEN)
        self._clock_every = int(p.clock_every)
        self.command_sub = Q.create_subscription(self, _msg('JointState'), T.COMMAND,
                                                 self._on_command, qos, raw=True,
                                                 lossless=lossless)
        self.progress_sub = None
        if p.recorder_window > 0 and not self.realtime:
            self.progress_sub = Q.create_subscription(
                self, _msg('Clock'), T.RECORDER_PROGRESS, self._on_progress, T.progress_qos(),
                raw=True)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._diag_timer = self.create_timer(p.diagnostics_period_s, self.publish_diagnostics,
                                             clock=steady)
        self._tick_timer = None
        self._check_timer = None
        if not self.realtime:                  # resend y_k, report a missing controller
            self._start_check_timer()
        self._k_reported = -1                  # the sample at the last periodic status
        self.latency = LatencyStats()
        self._logged: dict[str, float] = {}    # fault kind -> time of its last log line
        if p.autostart:
            # started meanwhile (the lockstep loop's first command): nothing left to wait for
            StartGate(self, lambda: self.started or self.ready(), lambda: self.p.start_settle_s,
                      self.start, steady)
        self.get_logger().info(
            f'stage_sim: preset {preset}, {self.mode}, fs {self.fs:g} Hz, start at '
            f'{p.initial_position:g} m, {self.n_samples or "unlimited"} samples')

    # ---------------------------------------------------------------- the stepper's state
    @property
    def k(self) -> int:
        """Return the current sample (the newest y_k published)."""
        return self.stepper.k

    @property
    def started(self) -> bool:
        return self.stepper.started

    @property
    def finished(self) -> bool:
        return self.stepper.finished

    @property
    def y(self) -> float:
        return self.stepper.y

    @property
    def counts(self) -> dict:
        return self.stepper.counts

    # ---------------------------------------------------------------- parameters
    def _on_set_parameters(self, parameters):
        from rcl_interfaces.msg import SetParametersResult
        if Q.only_overrides(parameters):
            return SetParametersResult(successful=True)
        new, reason = P.check_update(P.STAGE, self.p.as_dict(), parameters)
        if reason:
            return SetParametersResult(successful=False, reason=reason)
        snap = P.snapshot(P.STAGE, new)
        self.stepper.set_stall_timeout(snap.stall_timeout_factor / self.fs)
        self.stepper.config = dataclasses.replace(
            self.stepper.config, resend_period_s=snap.resend_period_s,
            lockstep_stall_timeout_s=snap.lockstep_stall_timeout_s)
        self.p = snap
        if self._check_timer is not None:
            self._start_check_timer()
        return SetParametersResult(successful=True)

    def _start_check_timer(self) -> None:
        if self._check_timer is not None:
            self.destroy_timer(self._check_timer)
        c = self.stepper.config
        self._check_period = min(c.resend_period_s, c.lockstep_stall_timeout_s) / 2
        self._check_timer = self.create_timer(self._check_period, self._check,
                                              clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _check(self) -> None:
        """Lockstep: send y_k (and cglp/clock k) again while u_k does not come."""
        stepper = self.stepper
        sample = stepper.check(time.monotonic(), self.command_sub.get_publisher_count() > 0,
                               max_gap=1.5 * self._check_period)
        if sample is not None:
            self._publish(sample, resend=True)

    # ---------------------------------------------------------------- start
    def ready(self) -> bool:
        """
        Check the start condition.

        Enough encoder subscribers, a command publisher and (with ``publish_clock``)
        a cglp/clock subscriber -- the trajectory paces its preview on it.
        """
        need = self.p.wait_for_subscribers
        if need == 0:
            return True
        return (self.encoder_pub.get_subscription_count() >= need
                and self.command_sub.get_publisher_count() >= 1
                and (self.clock_pub is None or self.clock_pub.get_subscription_count() >= 1))

    def start(self) -> None:
        """Publish y_0 (and, in realtime mode, start the sample timer)."""
        sample = self.stepper.start(time.monotonic())
        if sample is None:
            return
        self.get_logger().info(f'stage_sim: started ({self.mode})')
        self._publish(sample)
        if self.realtime:
            self._tick_timer = self.create_timer(1.0 / self.fs, self._tick,
                                                 clock=Clock(clock_type=ClockType.STEADY_TIME))

    # ---------------------------------------------------------------- samples
    def _publish(self, sample: Sample, resend: bool = False) -> None:
        sec, nsec = split_stamp(stamp_ns(sample.k, self.fs))
        if not resend:                        # the latency runs from the first sending
            self.stepper.published(time.monotonic())
        self._pub_encoder(self._enc(sec, nsec, sample.y))     # first: it is on the loop's path
        if resend:                            # the trajectory serves r_k.. again on it
            if self._pub_clock is not None:
                self._pub_clock(encode_clock(sec, nsec))
        elif sample.k % self._clock_every == 0:
            if self._pub_clock is not None:
                self._pub_clock(encode_clock(sec, nsec))
            if self._pub_sim_clock is not None:
                self._pub_sim_clock(encode_clock(sec, nsec))

    def _on_command(self, raw: bytes) -> None:
        stepper = self.stepper
        try:
            sec, nsec, run, _, _, eff = self._dec(raw)
        except ValueError:
            stepper.on_garbage()
            return
        sample = stepper.on_command(sample_of(sec, nsec, self.fs), eff[0] if eff else math.nan,
                                    time.monotonic(), run)
        if stepper.last_latency is not None:
            self.latency.add(stepper.last_latency)
        if sample is not None:
            self._publish(sample)

    def _on_progress(self, raw: bytes) -> None:
        """Take the recorder's progress: a held y_k goes out once the recorder is close enough."""
        try:
            sec, nsec = decode_clock(raw)
        except ValueError:
            return
        sample = self.stepper.on_recorded(sample_of(sec, nsec, self.fs), time.monotonic())
        if sample is not None:
            self._publish(sample)

    def _tick(self) -> None:
        sample = self.stepper.tick(time.monotonic())
        if sample is not None:
            self._publish(sample)

    # ---------------------------------------------------------------- diagnostics
    def _on_event(self, event: StageEvent) -> None:
        """Report a stepper event: the log (throttled per fault kind) and /diagnostics at once."""
        if event.level != OK_LEVEL:
            now = time.monotonic()
            if now - self._logged.get(event.kind, -math.inf) >= LOG_THROTTLE_S:
                self._logged[event.kind] = now
                self.get_logger().warning(event.message)
        elif event.kind == 'finished':
            self.close()                                   # no more ticks
            self.get_logger().info(event.message)
        self.publish_diagnostics(_LEVELS[event.level], event.message)

    def status_values(self) -> dict:
        p50, p99 = self.latency.percentiles_us()
        vals = {'mode': self.mode}
        vals.update(self.stepper.status())
        if self.stepper.config.recorder_window:
            vals.update(recorder_window=self.stepper.config.recorder_window,
                        recorded_sample=self.stepper.recorded_k, held=self.stepper.held)
        vals.update(latency_p50_us=p50, latency_p99_us=p99)
        return vals

    def publish_diagnostics(self, level: bytes | None = None, message: str | None = None):
        if level is None:
            level, message = self._periodic_status()
        stamp = None if self.realtime else split_stamp(stamp_ns(self.k, self.fs))
        self.diag_pub.publish(diagnostic_array(self, DIAG_TASK, level, message,
                                               self.status_values(), stamp))

    def _periodic_status(self) -> tuple[bytes, str]:
        """
        Level and message of the periodic status: never OK while the loop stands.

        ERROR for a fault (a controller stall among them); WARN while waiting
        to start (naming what is missing) or, lockstep, when no sample
        advanced since the last periodic status.
        """
        fault = self.stepper.fault
        k, self._k_reported = self._k_reported, self.k
        if fault:
            return ERROR, fault
        if self.finished:
            return OK, 'finished'
        if not self.started:
            return WARN, f'waiting for subscribers: {self.missing_peers() or "settling"}'
        if not self.realtime and k == self.k:
            if self.stepper.held:
                return WARN, (f'holding y_{self.k} for the recorder (it wrote up to sample '
                              f'{self.stepper.recorded_k}; recorder_window '
                              f'{self.stepper.config.recorder_window})')
            return WARN, f'waiting for the command of sample {self.k} (controller)'
        return OK, 'running'

    def missing_peers(self) -> str:
        """Name the start condition's missing peers ('' when none is missing)."""
        missing = []
        need = self.p.wait_for_subscribers
        if self.encoder_pub.get_subscription_count() < need:
            missing.append(f'{T.ENCODER} has {self.encoder_pub.get_subscription_count()} of '
                           f'{need} subscribers')
        if need and self.command_sub.get_publisher_count() < 1:
            missing.append(f'no {T.COMMAND} publisher (controller)')
        if need and self.clock_pub is not None and self.clock_pub.get_subscription_count() < 1:
            missing.append(f'no {T.CLOCK} subscriber (trajectory)')
        return ', '.join(missing)

    def close(self) -> None:
        """Stop stepping (realtime timer) and sending again (lockstep)."""
        if self._tick_timer is not None:
            self.destroy_timer(self._tick_timer)
            self._tick_timer = None
        if self._check_timer is not None:
            self.destroy_timer(self._check_timer)
            self._check_timer = None


def _msg(name: str):
    if name == 'JointState':
        from sensor_msgs.msg import JointState
        return JointState
    if name == 'Clock':
        from rosgraph_msgs.msg import Clock as ClockMsg
        return ClockMsg
    from diagnostic_msgs.msg import DiagnosticArray
    return DiagnosticArray


def main(argv=None) -> int:
    return node_main('stage_sim', 'Stage emulator: publishes cglp/encoder and cglp/clock, '
                     'applies cglp/command (lockstep or real-time).', P.STAGE,
                     lambda args, context: StageNode(context=context), argv)


if __name__ == '__main__':
    sys.exit(main())
