"""The ``stage_sim`` node: the stage emulator (:mod:`stage_sim.physics`) on ROS topics.

Publishes ``/cglp/encoder`` (y_k, stamped k/fs) and ``/clock``; subscribes to
``/cglp/command`` (u_k).  Parameters: :data:`cglp_ros.params.STAGE` (``preset``
and every :class:`~stage_sim.physics.StageConfig` effect; each effect defaults
to the preset's value).

Modes
    ``lockstep``: publish y_k, wait for u_k (stamped k), step, publish y_{k+1}.
    Commands stamped with another sample are counted and ignored.  Nothing is
    dropped and the run is deterministic (see :mod:`cglp_ros.nodes.common`).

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
latency percentiles go to ``/diagnostics`` (name ``cglp stage_sim``).
"""
from __future__ import annotations

import math
import sys
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from cglp_ros import params as P
from cglp_ros.wire import topics as T
from cglp_ros.nodes.common import (ERROR, OK, LatencyStats, diagnostic_array, node_main, raw_publisher)
from cglp_ros.wire.codec import encode_clock, joint_decoder, joint_encoder
from cglp_ros.wire.stamps import split_stamp, stamp_ns

__all__ = ['StageNode', 'main']

DIAG_NAME = 'cglp stage_sim'
_RING = 4096

# ROS parameter -> StageConfig field; 0 means "none" (inf) for the two limits.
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
        self.params = P.declare_all(self, table, P.preset_defaults(preset))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        v = self.params
        self.fs = float(v['sample_rate_hz'])
        self.mode = v['mode']
        self.realtime = self.mode == 'realtime'
        self.n_samples = int(round(v['duration'] * self.fs))
        self.stage = P.stage_from_params(v)
        self._step_fn, self._state, self._kparams = self.stage.kernel()
        self.stall_timeout = v['stall_timeout_factor'] / self.fs

        qos = T.data_qos()
        self._enc = joint_encoder((1, 0, 0))
        self.encoder_pub = self.create_publisher(_msg('JointState'), T.ENCODER, qos)
        self.clock_pub = (self.create_publisher(_msg('Clock'), T.CLOCK, qos)
                          if v['publish_clock'] else None)
        self.diag_pub = self.create_publisher(_msg('DiagnosticArray'), T.DIAGNOSTICS, 10)
        self._pub_encoder = raw_publisher(self.encoder_pub)
        self._pub_clock = raw_publisher(self.clock_pub) if self.clock_pub is not None else None
        self._dec = joint_decoder((0, 0, 1))
        self._clock_every = int(v['clock_every'])
        self.command_sub = self.create_subscription(_msg('JointState'), T.COMMAND,
                                                    self._on_command, qos, raw=True)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._diag_timer = self.create_timer(v['diagnostics_period_s'], self.publish_diagnostics,
                                             clock=steady)
        self._gate_timer = None
        self._tick_timer = None

        # run state
        self.k = 0
        self.started = False
        self.finished = False
        self.y = math.nan
        self.u_held = 0.0
        self.t0 = 0.0
        self._pub_time = [0.0] * _RING
        self._last_cmd_time = 0.0
        self._last_cmd_k = -1
        self.latency = LatencyStats()
        self.counts = dict(duplicate_commands=0, early_commands=0, late_commands=0,
                           nonfinite_commands=0, missed_ticks=0, saturated_samples=0,
                           command_stalls=0, ignored_commands=0)
        self._hits_reported = 0
        self._fault = ''
        self._stalled = False
        self._settle_until = None
        self.stage.reset(v['initial_position'])
        self.y = self.stage.measure()
        if v['autostart']:
            self._gate_timer = self.create_timer(0.01, self._gate, clock=steady)
        self.get_logger().info(
            f'stage_sim: preset {preset}, {self.mode}, fs {self.fs:g} Hz, start at '
            f'{v["initial_position"]:g} m, {self.n_samples or "unlimited"} samples')

    # ---------------------------------------------------------------- parameters
    def _on_set_parameters(self, parameters):
        from rcl_interfaces.msg import SetParametersResult
        new, reason = P.check_update(P.STAGE, self.params, parameters)
        if reason:
            return SetParametersResult(successful=False, reason=reason)
        self.params = new
        self.stall_timeout = new['stall_timeout_factor'] / self.fs
        return SetParametersResult(successful=True)

    # ---------------------------------------------------------------- start
    def ready(self) -> bool:
        """The start condition: enough encoder subscribers, a command publisher and (with
        ``publish_clock``) a /clock subscriber -- the trajectory paces its preview on it."""
        need = self.params['wait_for_subscribers']
        if need == 0:
            return True
        return (self.encoder_pub.get_subscription_count() >= need
                and self.command_sub.get_publisher_count() >= 1
                and (self.clock_pub is None or self.clock_pub.get_subscription_count() >= 1))

    def _gate(self) -> None:
        if self.started:
            return
        now = time.monotonic()
        if self._settle_until is None:
            if self.ready():
                self._settle_until = now + self.params['start_settle_s']
            return
        if now >= self._settle_until:
            self.destroy_timer(self._gate_timer)
            self._gate_timer = None
            self.start()

    def start(self) -> None:
        """Publish y_0 (and, in realtime mode, start the sample timer)."""
        if self.started:
            return
        self.started = True
        self.t0 = time.monotonic()
        self._last_cmd_time = self.t0
        self.get_logger().info(f'stage_sim: started ({self.mode})')
        self._publish_sample()
        if self.realtime:
            self._tick_timer = self.create_timer(1.0 / self.fs, self._tick,
                                                 clock=Clock(clock_type=ClockType.STEADY_TIME))

    # ---------------------------------------------------------------- samples
    def _publish_sample(self) -> None:
        sec, nsec = split_stamp(stamp_ns(self.k, self.fs))
        self._pub_time[self.k % _RING] = time.monotonic()
        self._pub_encoder(self._enc(sec, nsec, self.y))       # first: it is on the loop's path
        if self._pub_clock is not None and self.k % self._clock_every == 0:
            self._pub_clock(encode_clock(sec, nsec))

    def _advance(self, u: float) -> None:
        """One physics sample with ``u`` held (the numba kernel of Stage.step)."""
        self.y = self._step_fn(self._state, self._kparams, u)
        self.k += 1
        st = self.stage
        if st.saturated:
            self.counts['saturated_samples'] += 1
        if st.end_stop_hits != self._hits_reported:
            self._hits_reported = st.end_stop_hits
            self._report(ERROR, f'end stop hit at sample {self.k} (position '
                         f'{st.position():.6g} m, limit +/-{self.params["end_stop"]:g} m); '
                         f'{self._hits_reported} hit(s)')
        if self.n_samples and self.k >= self.n_samples:
            self.finished = True
            if self._tick_timer is not None:
                self.destroy_timer(self._tick_timer)
                self._tick_timer = None
            self._report(OK, f'finished {self.k} samples')
            self.get_logger().info(f'finished {self.k} samples')

    def _on_command(self, raw: bytes) -> None:
        try:
            sec, nsec, _, _, eff = self._dec(raw)
        except ValueError:
            self.counts['ignored_commands'] += 1
            return
        j = int(round((sec * 1_000_000_000 + nsec) * self.fs * 1e-9))
        u = eff[0] if eff else math.nan
        if not self.started or self.finished:
            self.counts['ignored_commands'] += 1
            return
        if u - u != 0.0:                                # NaN or inf: 0 V
            self.counts['nonfinite_commands'] += 1
            self._report(ERROR, f'non-finite command {u!r} for sample {j}: applying 0 V')
            u = 0.0
        elif self._fault.startswith('non-finite'):
            self._report(OK, f'good command again at sample {j}')
        if self.realtime:
            self._command_realtime(j, u)
            return
        k = self.k
        if j != k:
            self.counts['duplicate_commands' if j < k else 'early_commands'] += 1
            return
        self.latency.add(time.monotonic() - self._pub_time[k % _RING])
        self._advance(u)
        if not self.finished:
            self._publish_sample()

    # ---------------------------------------------------------------- realtime
    def _command_realtime(self, j: int, u: float) -> None:
        now = time.monotonic()
        if j < self._last_cmd_k:                        # older than one applied already
            self.counts['duplicate_commands'] += 1
            return
        if j > self.k:
            self.counts['early_commands'] += 1
            return
        if j < self.k:
            self.counts['late_commands'] += 1
        if self.k - j < _RING:
            self.latency.add(now - self._pub_time[j % _RING])
        self._last_cmd_k = j
        self._last_cmd_time = now
        self.u_held = u
        if self._stalled:
            self._stalled = False
            self._report(OK, f'commands again at sample {self.k}')

    def _tick(self) -> None:
        if self.finished:
            return
        now = time.monotonic()
        target = int((now - self.t0) * self.fs)
        n = target - self.k
        if n <= 0:
            return
        if n > 1:
            self.counts['missed_ticks'] += n - 1
        if now - self._last_cmd_time > self.stall_timeout:
            if not self._stalled:
                self._stalled = True
                self.counts['command_stalls'] += 1
                self._report(ERROR, f'no command for {1e3 * (now - self._last_cmd_time):.3g} ms '
                             f'(> {self.params["stall_timeout_factor"]:g} sample periods): '
                             'holding 0 V')
            self.u_held = 0.0
        if self.n_samples:
            n = min(n, self.n_samples - self.k)
        for _ in range(n):
            self._advance(self.u_held)
            if self.finished:
                return
        self._publish_sample()

    # ---------------------------------------------------------------- diagnostics
    def _report(self, level: bytes, message: str) -> None:
        if level == OK:
            self._fault = ''
        else:
            self._fault = message
            self.get_logger().warning(message, throttle_duration_sec=1.0)
        self.publish_diagnostics(level, message)

    def status_values(self) -> dict:
        p50, p99 = self.latency.percentiles_us()
        st = self.stage
        return dict(mode=self.mode, sample=self.k, started=self.started, finished=self.finished,
                    position_m=st.position(), measurement_m=self.y,
                    end_stop_hits=st.end_stop_hits, at_end_stop=st.at_end_stop,
                    latency_p50_us=p50, latency_p99_us=p99, **self.counts)

    def publish_diagnostics(self, level: bytes | None = None, message: str | None = None):
        if level is None:
            level = ERROR if self._fault else OK
            message = self._fault or ('finished' if self.finished else
                                      'running' if self.started else 'waiting for subscribers')
        stamp = split_stamp(stamp_ns(self.k, self.fs))
        self.diag_pub.publish(diagnostic_array(self, DIAG_NAME, level, message,
                                               self.status_values(), stamp))

    def close(self) -> None:
        """Stop stepping (realtime timer)."""
        if self._tick_timer is not None:
            self.destroy_timer(self._tick_timer)
            self._tick_timer = None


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
    return node_main('stage_sim', 'Stage emulator: publishes /cglp/encoder and /clock, applies '
                     '/cglp/command (lockstep or real-time).', P.STAGE,
                     lambda args, context: StageNode(context=context), argv)


if __name__ == '__main__':
    sys.exit(main())
