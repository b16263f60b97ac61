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
The ``rt_controller`` lifecycle node: ROS supervises a real-time runner; it is not in the loop.

The sample loop runs in :class:`cglp_core.runtime.rt_runner.RealtimeRunner` next to
the hardware (by default the stage emulator, :class:`stage_sim.hardware.EmulatedStage`,
with the runner's GIL-free numba loop).  The node configures it, changes its
parameters, reports on it and publishes what it did; nothing it does (or
fails to do) delays a sample.

Lifecycle
    configure: open the hardware (0 V; the emulator, or a driver class named by
    the ``hardware`` parameter) and design the controller from the
    parameters (the ``controller`` node's own design path,
    :func:`cglp_ros.nodes.controller.build_runtime`); activate: a fresh
    controller state and runner, the loop starts (the emulator restarts at
    rest at the reference's first position, the reference at its first
    sample); deactivate: the loop stops and writes 0 V, the telemetry is
    flushed; cleanup/shutdown: close the hardware (0 V).  With ``autostart``
    (default) the node configures and activates itself.  A transition the
    current state does not offer is refused with a logged reason
    (:class:`cglp_ros.nodes.common.TransitionGuard`).

Parameters
----------
    the design parameters of :data:`cglp_ros.params.CONTROLLER` (``element``,
    ``gamma``, ``wc_hz``, ... ``u_min``, ``u_max``, ``noise_amplitude``) and
    :data:`RT_PARAMS`.  All but ``autostart`` and ``gamma`` are read at configure:
    they may be set while the node is unconfigured or inactive and take effect
    at the next configure (cleanup, set, configure); a set while active is
    refused with the reason.  ``gamma`` may be set while active: the node redesigns
    in the parameter callback (milliseconds, off the loop) and the loop
    switches bumplessly at the next sample boundary; a rejected value answers
    ``successful=False`` with the reason and changes nothing.  No ``/clock``:
    stamps are the node's clock.

Topics
    ``cglp/rt/telemetry`` (``std_msgs/Float64MultiArray``): every sample the
    loop ran, exactly once, in batches of ``batch_samples`` (the last batch
    of an activation may be shorter).  Layout (:data:`TELEMETRY_LAYOUT`):
    ``layout.dim[0]`` = the fields, label
    ``"k,t,r,y,e,u,flags"``, size 7, stride ``7 n``; ``layout.dim[1]`` =
    the samples, label ``"sample"``, size ``n``, stride ``n``;
    ``data[i * n + j]`` is field ``i`` of sample ``j``:

    =====  ===========================================================
    k      sample index since activation (gaps: skipped deadlines)
    t      read time of the sample, node clock, s since the epoch
           (float64: about 0.25 us resolution)
    r      reference, m
    y      encoder reading, m
    e      r - y, m (without injected noise)
    u      command written, V
    flags  bit 0 fault (0 V commanded), 1 late start, 2 missed deadline,
           3 gamma switched at this sample, 4 saturated
    =====  ===========================================================

    ``cglp/rt/live`` (``sensor_msgs/JointState``, optional): every
    ``live_decimation``-th sample, position y, effort u, stamped t.
    ``/diagnostics``: status ``<node>: rt loop``, every
    ``diagnostics_period_s``: the runner's accounting
    (:meth:`~cglp_core.runtime.rt_runner.RealtimeRunner.status`: ticks, scheduled,
    missed, skipped, late, jitter p50/p99/p99.9/max in us, faults, CPU share,
    telemetry published/dropped); ERROR while a fault is active or when the
    loop stopped by itself, WARN when deadlines were missed since the last
    report.

Faults
    the runner's (a failing read: 0 V and recovery; see
    :mod:`cglp_core.runtime.rt_runner`).  Divergence (``e_limit``, ``u_limit``,
    ``divergence_hold_samples``, as in the ``controller`` node and the
    offline simulator): the loop writes 0 V and stops, the node reports ERROR
    and goes inactive.  The loop is supervised both ways: its
    watchdog writes 0 V when the loop stops writing, and it stops itself at
    0 V when this node stops kicking it for ``supervisor_timeout_s`` (a hung
    executor).  ``close()`` (called by ``node_main`` on any exit) stops the
    loop at 0 V.

"""
from __future__ import annotations

import array
import dataclasses
import math
import sys
import time
import traceback

from cglp_core.runtime.rt_runner import ENGINES
from cglp_ros import params as P
from cglp_ros.nodes import qos as Q
from cglp_ros.nodes.common import (
    diagnostic_array,
    ERROR,
    log_safety_change,
    node_main,
    OK,
    TransitionGuard,
    WARN,
)
from cglp_ros.wire import topics as T
from cglp_ros.wire.stamps import split_stamp
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn

__all__ = ['RtControllerNode', 'RT_PARAMS', 'TELEMETRY_LAYOUT', 'TELEMETRY_TOPIC',
           'LIVE_TOPIC', 'DIAG_TASK', 'main']

#: The entry-point group of the hardware drivers the ``hardware`` parameter may name.
HARDWARE_GROUP = 'cglp_ros.hardware'
#: The built-in stage emulator (also registered in the group).
EMULATOR = 'emulator'

#: The task of the node's /diagnostics status (``<node name>: rt loop``).
DIAG_TASK = 'rt loop'
TELEMETRY_TOPIC = T.RT_TELEMETRY
LIVE_TOPIC = T.RT_LIVE
#: ``layout.dim[0].label`` of the telemetry batches: the rows, in order.
TELEMETRY_LAYOUT = T.RT_TELEMETRY_LAYOUT

#: The design parameters shared with the ``controller`` node (same meaning, same ranges).
_DESIGN = ('sample_rate_hz', 'diagnostics_period_s', 'autostart', 'element', 'gamma', 'beta',
           'wc_hz', 'pm_deg', 'ref_scale', 'wr_ratio', 'wf_ratio', 'goal', 'discretization',
           'prewarp', 'backend', 'scale_rule', 'amplifier_limit', 'u_min', 'u_max', 'anti_windup',
           'aw_gain', 'reset_band', 'reset_min_interval', 'reset_filter_hz', 'noise_amplitude',
           'noise_seed', 'design_file', 'hardware_id')

#: Everything but ``autostart`` and ``gamma`` is read at configure (cleanup, set,
#: configure, as in the controller node).
_CFG = {'change': P.CONFIGURE}

#: The controller node's divergence limits; here the loop takes them at configure (they
#: may change while the controller node runs).
_LIMITS = ('e_limit', 'u_limit', 'divergence_hold_samples')

RT_PARAMS = tuple(p for p in P.CONTROLLER if p.name in _DESIGN) + tuple(
    dataclasses.replace(p, **_CFG) for p in P.CONTROLLER if p.name in _LIMITS) + (
    P.Param('test', 'tracking', 'reference: tracking = fourth-order triangle with model '
            'feedforward; precision = zero reference (with noise_amplitude)',
            choices=P.TESTS, **_CFG),
    P.Param('duration', 10.0, 'length of the reference; afterwards its last value is held '
            'and the loop runs on until deactivated', 0.0, 3600.0, lo_open=True,
            **_CFG, unit='s'),
    P.Param('hardware', 'emulator', "the hardware behind the loop: 'emulator' (stage_sim) or "
            f'the name of a driver registered under the entry-point group {HARDWARE_GROUP} (a '
            'cglp_core.runtime.hardware.Hardware built without arguments, see '
            'cglp_core.runtime.hardware.DriverTemplate); never a module path', **_CFG,
            check=lambda v: hardware_problem(v)),
    P.Param('preset', 'spyder', 'stage emulator preset', choices=P.PRESETS, **_CFG),
    P.Param('engine', 'auto', 'runner engine: numba = the whole tick loop in one GIL-free '
            'compiled function (needs the emulator); python = a Python thread; auto = numba '
            'when possible', choices=ENGINES, **_CFG),
    P.Param('cpu', -1, 'pin the loop thread to this CPU; -1 = no affinity', -1, 1023,
            **_CFG),
    P.Param('fifo_priority', 50, 'SCHED_FIFO priority of the loop thread, tried at activation '
            '(without permission: one log line and SCHED_OTHER, best effort); 0 = do not try',
            0, 99, **_CFG),
    P.Param('sleep_margin_s', 50e-6, 'the loop sleeps until this long before a deadline, '
            'then spins', 0.0, 0.1, **_CFG, unit='s'),
    P.Param('watchdog_timeout_s', 0.02, 'no command written for this long: the watchdog '
            'commands 0 V', 0.0, 60.0, lo_open=True, **_CFG, unit='s'),
    P.Param('supervisor_timeout_s', 1.0, 'this node not heard from for this long: the loop '
            'stops itself at 0 V', 0.0, 3600.0, lo_open=True, **_CFG,
            unit='s'),
    P.Param('batch_samples', 1000, 'samples per cglp/rt/telemetry message', 1, 1_000_000,
            **_CFG, unit='samples'),
    P.Param('live_decimation', 100, 'cglp/rt/live every this many samples; 0 = off', 0,
            1_000_000, **_CFG, unit='samples'),
    P.Param('publish_period_s', 0.02, 'how often the node drains the telemetry ring', 0.001,
            1.0, **_CFG, unit='s'),
    P.Param('telemetry_capacity', 1 << 17, 'telemetry ring rows (a consumer this far '
            'behind drops rows, counted)', 16, 1 << 26, **_CFG,
            unit='samples'),
)


def hardware_drivers() -> dict:
    """Return name -> entry point of the drivers registered under :data:`HARDWARE_GROUP`."""
    from importlib.metadata import entry_points
    return {ep.name: ep for ep in entry_points(group=HARDWARE_GROUP)}


def hardware_problem(value) -> str | None:
    """Say why ``value`` is not a hardware name this node may load (None if it is)."""
    if value == EMULATOR:
        return None
    names = sorted({EMULATOR, *hardware_drivers()})
    if not isinstance(value, str) or value not in names:
        return (f'hardware must be one of the registered drivers ({", ".join(names)}; entry '
                f'points of the group {HARDWARE_GROUP}), got {value!r}: a module path is not '
                'loaded, so that no peer can make this node run code')
    return None


def _msgs():
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    return DiagnosticArray, JointState, Float64MultiArray, MultiArrayDimension


class RtControllerNode(TransitionGuard, LifecycleNode):
    """The supervisor of the real-time runner (see the module docstring)."""

    def __init__(self, node_name: str = 'rt_controller', **kwargs):
        super().__init__(node_name, **kwargs)
        self.params = P.declare_all(self, RT_PARAMS)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        v = self.params
        #: The parameters of the configuration (None while unconfigured); ``params``
        #: holds what the next configure will read.
        self.configured = None
        DiagnosticArray, _, _, _ = _msgs()
        self.diag_pub = Q.create_publisher(self, DiagnosticArray, T.DIAGNOSTICS, 10)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._diag_period = v['diagnostics_period_s']
        self._diag_timer = self.create_timer(v['diagnostics_period_s'], self.publish_diagnostics,
                                             clock=self._steady)
        self.hardware = None
        self.ctrl = None
        self.runner = None
        self.signals = None
        self.telemetry_pub = self.live_pub = None
        self._drain_timer = None
        self._pending_rows = []             # drained rows not yet published (< one batch)
        self._pending_count = 0
        self.published_samples = 0
        self.published_batches = 0
        self.switches = []                  # (sample, gamma) of every switch the loop made
        self.fault = ''
        self.state_label = 'unconfigured'
        self._reported = {}
        self._t_offset_ns = 0
        if v['autostart']:
            if self.trigger_configure() == TransitionCallbackReturn.SUCCESS:
                self.trigger_activate()

    @property
    def fs(self) -> float:
        """Sample rate of the configuration (before the first: the parameter's)."""
        return float((self.configured or self.params)['sample_rate_hz'])

    # ---------------------------------------------------------------- lifecycle
    def _failed(self, what: str, exc: BaseException) -> None:
        self.fault = f'{what} failed: {type(exc).__name__}: {exc}'
        detail = '' if isinstance(exc, ValueError) else '\n' + traceback.format_exc()
        self.get_logger().error(self.fault + detail)
        self.publish_diagnostics(ERROR, self.fault)

    def on_configure(self, state) -> TransitionCallbackReturn:
        v = self.configured = dict(self.params)     # every parameter but gamma is read here
        try:
            if v['diagnostics_period_s'] != self._diag_period:
                self.destroy_timer(self._diag_timer)
                self._diag_period = v['diagnostics_period_s']
                self._diag_timer = self.create_timer(self._diag_period, self.publish_diagnostics,
                                                     clock=self._steady)
            from cglp_core.sim.experiment import experiment_signals, ExperimentConfig
            from stage_sim.hardware import EmulatedStage
            self.ctrl = self._runtime()
            config = ExperimentConfig(test=v['test'], duration=v['duration'], fs=self.fs,
                                      seed=v['noise_seed'], noise_amplitude=v['noise_amplitude'],
                                      stage=v['preset'], skip_s=0.0)
            self.signals = experiment_signals(config)
            if v['hardware'] == 'emulator':
                self.hardware = EmulatedStage(preset=v['preset'], fs=self.fs,
                                              initial_position=float(self.signals[0][0]))
            else:
                self.hardware = _driver(v['hardware'])
            self.hardware.open()                                   # 0 V held
            _, JointState, Float64MultiArray, _ = _msgs()
            self.telemetry_pub = Q.create_publisher(self, Float64MultiArray, TELEMETRY_TOPIC,
                                                    T.data_qos())
            if v['live_decimation'] > 0:
                self.live_pub = Q.create_publisher(self, JointState, LIVE_TOPIC, 10)
        except Exception as exc:  # noqa: BLE001 - reported, then undone
            self._failed('configure', exc)
            self._teardown()
            return TransitionCallbackReturn.FAILURE
        self.fault = ''
        self.state_label = 'inactive'
        self.get_logger().info(f'configured: {self.ctrl!r} on {self.hardware!r}')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        try:
            self._start()
        except Exception as exc:  # noqa: BLE001 - reported; the loop is not running
            self._stop_runner()
            self._failed('activate', exc)
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def _runtime(self):
        """
        Build the runtime controller for the current parameters.

        As the controller node builds it.
        """
        from cglp_ros.nodes.controller import build_runtime
        from stage_sim.presets import amplifier_limit
        v = dict(self.configured, gamma=self.params['gamma'])     # gamma: the newest set
        if v['hardware'] == 'emulator' and not v['amplifier_limit']:
            # the command limits belong to the stage: here the emulator's amplifier
            limit = amplifier_limit(v['preset'])
            v = dict(v, amplifier_limit=limit if math.isfinite(limit) else 0.0)
        return build_runtime(P.snapshot(RT_PARAMS, v, 'RtControllerParams'))

    def _start(self) -> None:
        from cglp_core.runtime.rt_runner import RealtimeRunner
        v = self.configured
        self.ctrl = self._runtime()                  # at the current gamma, zero state
        if v['hardware'] == 'emulator':
            self.hardware.open()                     # the emulator: at rest at r[0] again
        from cglp_core.runtime.divergence import DivergenceMonitor
        r, u_ff, noise = self.signals
        divergence = DivergenceMonitor(v['e_limit'], v['u_limit'], v['divergence_hold_samples'],
                                       fs=self.fs)
        self.runner = RealtimeRunner(
            self.ctrl, self.hardware, r, u_ff, noise, engine=v['engine'],
            sleep_margin_s=v['sleep_margin_s'], watchdog_timeout_s=v['watchdog_timeout_s'],
            supervisor_timeout_s=v['supervisor_timeout_s'], divergence=divergence,
            telemetry_capacity=v['telemetry_capacity'],
            cpu=None if v['cpu'] < 0 else v['cpu'],
            fifo_priority=v['fifo_priority'] or None, logger=_RclpyLog(self.get_logger()))
        self.runner.opened = True
        self._pending_rows, self._pending_count = [], 0
        self.published_samples = self.published_batches = 0
        self.switches = []
        self._reported = {}
        self.runner.start()
        # node clock = monotonic + offset (t column of the telemetry)
        from cglp_core.runtime.rt_runner import C_T0_NS
        self._t_offset_ns = self.get_clock().now().nanoseconds - time.monotonic_ns() \
            + int(self.runner.ctl[C_T0_NS])
        self._drain_timer = self.create_timer(v['publish_period_s'], self._drain,
                                              clock=self._steady)
        self.fault = ''
        self.state_label = 'active'
        self.get_logger().info(f'active: {self.runner.engine} loop at {self.fs:g} Hz '
                               f'(policy {self.runner.policy or "default"})')
        self.publish_diagnostics(OK, 'active')

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        try:
            self._stop_runner()
        except Exception as exc:  # noqa: BLE001
            self._failed('deactivate', exc)
            return TransitionCallbackReturn.FAILURE
        self.state_label = 'inactive'
        self.publish_diagnostics()
        return TransitionCallbackReturn.SUCCESS

    def _stop_runner(self) -> None:
        """Stop the loop (0 V), then publish every sample still in the ring."""
        if self._drain_timer is not None:
            self.destroy_timer(self._drain_timer)
            self._drain_timer = None
        runner = self.runner
        if runner is None:
            return
        runner.stop()
        if self.hardware is not None:
            self.hardware.safe_output()              # belt and braces: 0 V held
        self._drain(final=True)

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self._teardown()
        self.state_label = 'unconfigured'
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        self._teardown()
        self.state_label = 'finalized'
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state) -> TransitionCallbackReturn:
        self._teardown()
        self.state_label = 'unconfigured'
        return TransitionCallbackReturn.SUCCESS

    def _teardown(self) -> None:
        try:
            self._stop_runner()
        finally:
            hw, self.hardware = self.hardware, None
            if hw is not None:
                try:
                    hw.close()                       # 0 V
                except Exception as exc:  # noqa: BLE001 - a driver that cannot close
                    self.get_logger().error(f'hardware close() failed: '
                                            f'{type(exc).__name__}: {exc}')
            self.runner = None
            self.configured = None
            for attr in ('telemetry_pub', 'live_pub'):
                pub = getattr(self, attr)
                if pub is not None:
                    setattr(self, attr, None)
                    self.destroy_publisher(pub)

    def close(self) -> None:
        """On any exit of the process's spin loop: stop the loop, 0 V."""
        if self.runner is not None:
            self.runner.stop()
        if self.hardware is not None:
            self.hardware.safe_output()

    # ---------------------------------------------------------------- parameters
    def _on_set_parameters(self, parameters):
        from lifecycle_msgs.msg import State
        from rcl_interfaces.msg import SetParametersResult
        if Q.only_overrides(parameters):
            return SetParametersResult(successful=True)
        configurable = self._state_machine.current_state[0] in (
            State.PRIMARY_STATE_UNCONFIGURED, State.PRIMARY_STATE_INACTIVE)
        new, reason = P.check_update(
            RT_PARAMS, self.params, parameters, configurable=configurable,
            unconfigured=self._state_machine.current_state[0] == State.PRIMARY_STATE_UNCONFIGURED)
        if reason:
            self.get_logger().warning(f'parameter set refused: {reason}')
            return SetParametersResult(successful=False, reason=reason)
        log_safety_change(self, self.params, new)
        runner = self.runner
        running = runner is not None and runner.running
        # while inactive, a linear configuration's next configure may have a reset element
        if new['gamma'] != self.params['gamma'] and self.configured is not None and \
                self.ctrl is not None and (running or self.configured['element'] != 'linear'):
            if self.configured['element'] == 'linear':
                return SetParametersResult(successful=False, reason='gamma cannot change for '
                                           "element 'linear' (it has no reset element)")
            try:
                if running:
                    runner.request_gamma(new['gamma'])       # switch at the next sample
                else:
                    self.ctrl.check_gamma(new['gamma'])      # used at the next activation
            except ValueError as exc:
                return SetParametersResult(successful=False,
                                           reason=f'gamma = {new["gamma"]:g} rejected: {exc}')
            self.get_logger().info(f'gamma -> {new["gamma"]:g}')
        self.params = new
        return SetParametersResult(successful=True)

    # ---------------------------------------------------------------- telemetry
    def _drain(self, final: bool = False) -> None:
        runner = self.runner
        if runner is None:
            return
        runner.kick()
        runner.poll_switch()
        for switch in runner.switch_log[len(self.switches):]:
            self.switches.append(switch)
            self.get_logger().info(f'gamma {switch[1]:g} in effect from sample {switch[0]}')
        rows = runner.ring.drain()
        if rows.shape[0]:
            rows[:, 1] = (rows[:, 1] * 1e9 + self._t_offset_ns) * 1e-9     # node clock, s
            self._live(rows)
            self._pending_rows.append(rows)
            self._pending_count += rows.shape[0]
        n = self.configured['batch_samples']
        if self._pending_count >= n or (final and self._pending_count):
            import numpy as np
            block = np.concatenate(self._pending_rows) if len(self._pending_rows) > 1 \
                else self._pending_rows[0]
            full = block.shape[0] if final else (block.shape[0] // n) * n
            for i in range(0, full, n):
                self._publish_batch(block[i:i + n])
            rest = block[full:]
            self._pending_rows = [rest] if rest.shape[0] else []
            self._pending_count = rest.shape[0]
        if not runner.running and not final and self.state_label == 'active':
            self._loop_ended()

    def _publish_batch(self, rows) -> None:
        _, _, Float64MultiArray, MultiArrayDimension = _msgs()
        n = rows.shape[0]
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=TELEMETRY_LAYOUT, size=7, stride=7 * n),
                          MultiArrayDimension(label='sample', size=n, stride=n)]
        data = array.array('d')
        data.frombytes(rows.T.tobytes())          # field-major: data[i * n + j]
        msg.data = data
        if self.telemetry_pub is not None:
            self.telemetry_pub.publish(msg)
        self.published_samples += n
        self.published_batches += 1

    def _live(self, rows) -> None:
        if self.live_pub is None or self.configured['live_decimation'] <= 0:
            return
        dec = self.configured['live_decimation']
        from cglp_ros.wire.topics import AXIS
        _, JointState, _, _ = _msgs()
        k = rows[:, 0].astype(int)
        for row in rows[k % dec == 0]:
            msg = JointState()
            sec, nsec = split_stamp(int(round(row[1] * 1e9)))
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
            msg.name = [AXIS]
            msg.position = [float(row[3])]
            msg.effort = [float(row[5])]
            self.live_pub.publish(msg)

    def _loop_ended(self) -> None:
        """
        Handle the loop stopping by itself: report, go inactive.

        It stops when the supervisor is lost or on an exception.
        """
        st = self.runner.status()
        err = self.runner.error
        if st['diverged']:
            why = self.runner.divergence_message()
        elif err is not None:
            why = f'{type(err).__name__}: {err}'
        else:
            why = 'supervisor timeout' if st['supervisor_lost'] else 'ended'
        self.fault = f'loop stopped: {why}'
        self.get_logger().error(self.fault + ': 0 V held')
        self.publish_diagnostics(ERROR, self.fault)
        self.trigger_deactivate()

    # ---------------------------------------------------------------- diagnostics
    def status_values(self) -> dict:
        vals = {'state': self.state_label,
                'element': (self.configured or self.params)['element'],
                'gamma': self.params['gamma'], 'published_samples': self.published_samples,
                'published_batches': self.published_batches}
        runner = self.runner
        if runner is not None:
            st = runner.status()
            st['gamma'] = runner.gamma
            st['cpu_share'] = runner.cpu_share()
            st['sched_fifo_priority'] = runner.policy.get('fifo_priority') or 0
            st['cpu_affinity'] = -1 if runner.policy.get('cpu') is None else runner.policy['cpu']
            st['output_v'] = float(self.hardware.output_v) if self.hardware is not None \
                else math.nan
            vals.update(st)
        return vals

    def publish_diagnostics(self, level: bytes | None = None, message: str | None = None):
        vals = self.status_values()
        if level is None:
            prev = self._reported
            level, message = OK, self.state_label
            if self.fault:
                level, message = ERROR, self.fault
            elif vals.get('fault_active'):
                level = ERROR
                message = f'faulted: {self.runner.last_fault}' if self.runner else 'faulted'
            elif vals.get('faulted', 0) > prev.get('faulted', 0):
                level, message = ERROR, f'faults since the last report ({self.runner.last_fault})'
            elif vals.get('missed', 0) > prev.get('missed', 0):
                level = WARN
                message = (f'{vals["missed"] - prev.get("missed", 0)} missed deadlines since '
                           f'the last report')
            self._reported = {k: vals.get(k, 0) for k in ('faulted', 'missed')}
        # realtime: the node clock's stamp (diagnostic_array's default)
        self.diag_pub.publish(diagnostic_array(self, DIAG_TASK, level, message, vals))


def _driver(spec: str):
    """Build the registered driver ``spec`` (an entry point of :data:`HARDWARE_GROUP`)."""
    problem = hardware_problem(spec)
    if problem:
        raise ValueError(problem)
    try:
        cls = hardware_drivers()[spec].load()
    except Exception as exc:  # noqa: BLE001 - ImportError, AttributeError of the driver
        raise ValueError(f'hardware = {spec!r}: cannot load its entry point ({exc})') from None
    hw = cls()
    missing = [m for m in ('open', 'read', 'write', 'close', 'safe_output')
               if not callable(getattr(hw, m, None))]
    if missing or not hasattr(hw, 'limits'):
        raise ValueError(f'hardware = {spec!r} is not a cglp_core.runtime.hardware.Hardware '
                         f'(missing: {", ".join(missing) or "limits"})')
    return hw


class _RclpyLog:
    """``logging``-style adapter for the runner (warning/error/info) onto the node's logger."""

    def __init__(self, logger):
        self._logger = logger

    def info(self, msg):
        self._logger.info(msg)

    def warning(self, msg):
        self._logger.warning(msg)

    def error(self, msg):
        self._logger.error(msg, throttle_duration_sec=1.0)


def main(argv=None) -> int:
    return node_main('rt_controller', 'CgLp / reset control in a real-time loop runner next to '
                     'the hardware (the stage emulator), supervised by ROS: cglp/rt/telemetry '
                     '(every sample, batched), cglp/rt/live, /diagnostics.', RT_PARAMS,
                     lambda args, context: RtControllerNode(context=context), argv)


if __name__ == '__main__':
    sys.exit(main())
