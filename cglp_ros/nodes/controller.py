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
The ``controller`` lifecycle node: ROS topics around a :class:`SampleLoop`.

The sample protocol -- the reference buffer, stamps to samples, the
duplicate / out-of-order / out-of-window / missed counters, stage restarts,
stall, fault and recovery, divergence, the injected noise and the 0 V rules
-- is :class:`cglp_core.runtime.sample_loop.SampleLoop` (its module notes
are the specification).  This node decodes ``cglp/encoder`` y_k and
``cglp/reference`` r_k, u_ff,k, hands them to the loop with their arrival
time, and publishes the :class:`~cglp_core.runtime.sample_loop.Command` it
returns on ``cglp/command`` (u_k) and ``cglp/error`` (e_k, not for a
faulted sample), both stamped k.  The names are relative: the node's
namespace is the axis.  The loop's events go to the log (throttled per
fault kind) and to ``/diagnostics`` (status ``<node>: control loop``;
stamped with the sample time in lockstep mode, the node clock in realtime).

One controller per axis
    Activation is refused (FAILURE: the node stays inactive) when another
    node already publishes this node's fully qualified command topic, seen in
    the ROS graph; while configured the check repeats every
    ``diagnostics_period_s``.  A collision is an ERROR status
    ``<node>: command topic`` and a log line naming the other publishers.  The
    running controller keeps running (stopping the axis would not help).  Two
    controllers that activate within the discovery time of each other both
    start; the periodic check then reports them.

With ``exit_when_finished`` the process ends once the run is finished
(``duration`` > 0; :meth:`cglp_core.runtime.sample_loop.SampleLoop.check_stall`
reports it a stall timeout after the last sample), so a launch can end with it.

Lifecycle
    configure: design the controller from the parameters
    (:meth:`cglp_core.runtime.controller.RuntimeController.from_params`), build
    the loop and create the topics; activate: close the loop (from the newest
    sample received while inactive, so a waiting lockstep stage resumes);
    deactivate: command 0 V.  A divergence deactivates the node.  With
    ``autostart`` (default) the node configures and activates itself.  A
    transition that raises is logged with its traceback and reported on
    /diagnostics; the error transition destroys the topics and the loop, so a
    later configure starts clean.  A transition the current state does not
    offer (deactivate while unconfigured, cleanup while active) is refused
    with a logged reason (:class:`cglp_ros.nodes.common.TransitionGuard`).

Parameters: :data:`cglp_ros.params.CONTROLLER`, read as a frozen snapshot
(:func:`cglp_ros.params.snapshot`).  Reconfiguration is the lifecycle's
cleanup, set, configure: every ``configure`` parameter (``sample_rate_hz``,
``mode``, ``duration``, ``element``, the design targets ``wc_hz``, ``pm_deg``,
..., the limits, the noise) is read in ``on_configure`` only; it may be set
while the node is unconfigured or inactive (it takes effect at the next
configure) and a set while active is refused with the reason.  ``autostart``
alone is read-only (it acts once, at start-up).  ``gamma`` may be set while running
(redesign, bumpless switch at the next sample); a rejected set answers
``successful=False`` with the reason and leaves the running controller as it
was.  Lockstep mode redesigns inside the parameter callback (deterministic:
the stage waits).  Realtime mode checks the value there and redesigns in a
worker thread (the executor keeps closing the loop meanwhile); the executor
arms the switch when the result is in.  A redesign that fails there is an
ERROR diagnostic, the running controller stays and the parameter is set back
to its gamma.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import time
import traceback

from cglp_core.runtime.sample_loop import (
    BackgroundRedesign,
    Command,
    Event,
    LoopConfig,
    SampleLoop,
)
from cglp_core.runtime.sample_loop import ERROR as LOOP_ERROR
from cglp_ros import params as P
from cglp_ros.nodes import qos as Q
from cglp_ros.nodes.common import (
    diagnostic_array,
    ERROR,
    LatencyStats,
    log_safety_change,
    node_main,
    OK,
    raw_publisher,
    recorder_in_context,
    TransitionGuard,
    WARN,
)
from cglp_ros.wire import topics as T
from cglp_ros.wire.codec import joint_decoder, joint_encoder, tagged_joint_decoder
from cglp_ros.wire.codec import tagged_joint_encoder
from cglp_ros.wire.stamps import RUN_ID_LEN, sample_of, split_stamp, stamp_ns
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn

__all__ = ['ControllerNode', 'build_runtime', 'loop_config', 'main']

#: The task of the node's /diagnostics status (``<node name>: control loop``).
DIAG_TASK = 'control loop'
#: The task of the status about other publishers of the command topic.
COLLISION_TASK = 'command topic'
#: Time between the end of the run and the exit (exit_when_finished): the last
#: /diagnostics and messages in flight reach the recorder first.
EXIT_LINGER_S = 0.5
#: The node name rmw gives an endpoint whose node it has not discovered yet.
UNKNOWN_NODE_NAME = '_NODE_NAME_UNKNOWN_'
_LEVELS = {0: OK, 1: WARN, 2: ERROR}
#: Minimum time between two log lines of the same fault kind, s (diagnostics are not throttled).
LOG_THROTTLE_S = 1.0


def build_runtime(p):
    """
    Build the :class:`~cglp_core.runtime.controller.RuntimeController` for parameters ``p``.

    ``p``: this node's parameter snapshot, or a dict of the same values (the
    ``rt_controller`` node shares the design parameters and passes its dict).
    """
    from cglp_core.runtime.controller import RuntimeController
    v = p if isinstance(p, dict) else p.as_dict()
    if v['design_file']:    # a tuned design's numbers, not a design from the parameters
        from cglp_ros.lab.design_runtime import runtime_from_design_file
        return runtime_from_design_file(v['design_file'], v)
    u_min, u_max = P.command_limits(v)
    return RuntimeController.from_params(
        v['element'], None if v['element'] == 'linear' else v['gamma'], beta=v['beta'],
        wc_hz=v['wc_hz'], pm_deg=v['pm_deg'] or None, ref_scale=v['ref_scale'],
        wr_ratio=v['wr_ratio'], wf_ratio=v['wf_ratio'], goal=v['goal'],
        scale_rule=v['scale_rule'], fs=v['sample_rate_hz'], method=v['discretization'],
        prewarp=v['prewarp'], u_min=u_min, u_max=u_max, anti_windup=v['anti_windup'],
        aw_gain=v['aw_gain'] or None, backend=v['backend'], reset_band=v['reset_band'],
        reset_min_interval=v['reset_min_interval'], reset_filter_hz=v['reset_filter_hz'])


def loop_config(p) -> LoopConfig:
    """
    Build the :class:`~cglp_core.runtime.sample_loop.LoopConfig` for a parameter snapshot.

    ``p`` is the snapshot.
    """
    lockstep = p.mode == 'lockstep'
    return LoopConfig(
        fs=p.sample_rate_hz, lockstep=lockstep,
        n_samples=int(round(p.duration * p.sample_rate_hz)),
        stall_timeout_s=_stall_timeout(p), stall_samples=p.stall_timeout_factor,
        e_limit=p.e_limit, u_limit=p.u_limit, hold_samples=p.divergence_hold_samples,
        noise_amplitude=p.noise_amplitude, noise_seed=p.noise_seed,
        reference_capacity=T.QOS_DEPTH)


def _stall_timeout(p) -> float:
    # lockstep: sample time stands still while the loop waits, so the limit is wall time
    if p.mode == 'lockstep':
        return p.lockstep_stall_timeout_s
    return p.stall_timeout_factor / p.sample_rate_hz


class ControllerNode(TransitionGuard, LifecycleNode):
    """The controller (see the module docstring)."""

    def __init__(self, node_name: str = 'controller', **kwargs):
        super().__init__(node_name, **kwargs)
        self.p = P.snapshot(P.CONTROLLER, P.declare_all(self, P.CONTROLLER))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        p = self.p
        #: The parameters of the running configuration (None while unconfigured);
        #: ``self.p`` holds what the next configure will use.
        self.configured = None
        self.loop: SampleLoop | None = None
        self.exit_requested = False
        self.diag_pub = Q.create_publisher(self, _msg('DiagnosticArray'), T.DIAGNOSTICS, 10)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._diag_period = p.diagnostics_period_s
        self._diag_timer = self.create_timer(p.diagnostics_period_s, self.publish_diagnostics,
                                             clock=self._steady)
        self._stall_timer = None
        self.command_pub = self.error_pub = None
        self.encoder_sub = self.reference_sub = None
        self._enc = joint_encoder((0, 0, 1))
        self._enc_run = ''               # the run id self._enc tags commands with
        self._enc_err = joint_encoder((1, 0, 0))
        self._dec_enc = tagged_joint_decoder((1, 0, 0), RUN_ID_LEN)
        self._samples_reported = -1      # loop.samples at the last periodic status
        self._dec_ref = joint_decoder((1, 1, 1))
        self._pub_command = self._pub_error = None
        self._last_stamp = (-1, 0, 0)    # (k, sec, nsec) of the newest encoder message
        self._encoder_matches = 0        # encoder publishers matched so far (ever)
        self._match_baseline = False     # _encoder_matches counts this run's publishers
        self._carried_sample = None      # the waiting sample across cleanup/configure
        self._logged: dict[str, float] = {}    # fault kind -> time of its last log line
        self._redesign: BackgroundRedesign | None = None     # realtime gamma changes
        self._reverting_gamma = False
        self._transition_fault = ''
        self.latency = LatencyStats()
        self._window = (0, 0, 0)          # samples, resets, saturated at the last report
        self.state_label = 'unconfigured'
        self.command_collision = ''        # other publishers of the command topic, or ''
        self._exit_timer = None
        #: Why recording stopped (the recorder's cglp/recording ERROR, or its
        #: liveliness lost: killed, paused or hung), or ''.
        self.recording_fault = ''
        self._recorder_lost_at = None     # monotonic time the recorder stopped answering
        # what the recorder's own latest cglp/recording status says is wrong ('' = OK):
        # kept apart from recording_fault, which a lost liveliness may have set first
        self._recorder_error = ''
        self.recorder_outages = 0         # times a recorder stopped answering
        self.recorders_alive = 0          # recorders that DDS last saw alive
        from rclpy.event_handler import SubscriptionEventCallbacks
        self.recording_sub = Q.create_subscription(
            self, _msg('DiagnosticStatus'), T.RECORDING, self._on_recording, T.recording_qos(),
            event_callbacks=SubscriptionEventCallbacks(
                liveliness=self._on_recorder_liveliness))
        if p.autostart:
            if self.trigger_configure() == TransitionCallbackReturn.SUCCESS:
                self.trigger_activate()

    # ---------------------------------------------------------------- the loop's state
    @property
    def fs(self) -> float:
        """Sample rate of the running configuration (before the first: the parameter's)."""
        return (self.configured or self.p).sample_rate_hz

    @property
    def lockstep(self) -> bool:
        """Tell if the running configuration is in lockstep mode."""
        return (self.configured or self.p).mode == 'lockstep'

    @property
    def ctrl(self):
        """Get the running :class:`~cglp_core.runtime.controller.RuntimeController` (or None)."""
        return self.loop.ctrl if self.loop is not None else None

    @property
    def active(self) -> bool:
        return self.loop is not None and self.loop.active

    @property
    def fault(self) -> str:
        """Return a failed transition's message, else the loop's current fault, '' when none."""
        return self._transition_fault or (self.loop.fault if self.loop is not None else '')

    @property
    def divergence(self) -> str:
        return self.loop.divergence if self.loop is not None else ''

    @property
    def k_done(self) -> int:
        return self.loop.k_done if self.loop is not None else -1

    @property
    def refs(self) -> dict:
        return self.loop.refs if self.loop is not None else {}

    @property
    def ref_latest(self):
        return self.loop.ref_latest if self.loop is not None else None

    @property
    def counts(self) -> dict:
        return self.loop.counts if self.loop is not None else {}

    @property
    def gamma_switches(self) -> list:
        return self.loop.gamma_switches if self.loop is not None else []

    # ---------------------------------------------------------------- lifecycle
    def _transition_failed(self, what: str, exc: BaseException) -> None:
        """Log (with the traceback unless a ValueError) and report a failed transition."""
        if isinstance(exc, ValueError):
            self._transition_fault = f'{what} failed: {exc}'
            self.get_logger().error(self._transition_fault)
        else:
            self._transition_fault = f'{what} failed: {type(exc).__name__}: {exc}'
            self.get_logger().error(f'{self._transition_fault}\n{traceback.format_exc()}')
        try:
            self.publish_diagnostics(ERROR, self._transition_fault)
        except Exception:  # noqa: BLE001 - the report must not hide the fault
            self.get_logger().error(f'diagnostics failed:\n{traceback.format_exc()}')

    def on_configure(self, state) -> TransitionCallbackReturn:
        p = self.p                  # every configure-time parameter is read here, once
        try:
            self.loop = SampleLoop(build_runtime(p), loop_config(p), self._on_event)
            self.configured = p
            if p.diagnostics_period_s != self._diag_period:
                self.destroy_timer(self._diag_timer)
                self._diag_period = p.diagnostics_period_s
                self._diag_timer = self.create_timer(self._diag_period, self.publish_diagnostics,
                                                     clock=self._steady)
            self._redesign = BackgroundRedesign(self.loop)
            carried, self._carried_sample = self._carried_sample, None
            if carried is not None:              # inactive: it becomes the idle sample
                self.loop.carry(carried)
            qos = T.data_qos()
            JointState = _msg('JointState')
            lossless = self.lockstep           # the qos_overrides a lockstep loop refuses
            self.command_pub = Q.create_publisher(self, JointState, T.COMMAND, qos,
                                                  lossless=lossless)
            self.error_pub = Q.create_publisher(self, JointState, T.ERROR, qos)
            from rclpy.event_handler import SubscriptionEventCallbacks
            self._encoder_matches = 0
            self._match_baseline = False
            self.encoder_sub = Q.create_subscription(
                self, JointState, T.ENCODER, self._on_encoder, qos, raw=True,
                lossless=lossless,
                event_callbacks=SubscriptionEventCallbacks(matched=self._on_encoder_matched))
            self.reference_sub = Q.create_subscription(self, JointState, T.REFERENCE,
                                                       self._on_reference, qos, raw=True,
                                                       lossless=lossless)
            self._pub_command = raw_publisher(self.command_pub)
            self._pub_error = raw_publisher(self.error_pub)
        except Exception as exc:  # noqa: BLE001 - every failure is reported, then undone
            self._transition_failed('configure', exc)
            self._teardown()
            return TransitionCallbackReturn.FAILURE
        self._transition_fault = ''
        self.state_label = 'inactive'
        self.get_logger().info(f'configured: {self.ctrl!r}')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        refusal = self._activation_refusal()
        if refusal:                       # FAILURE: stay inactive, nothing published
            self.get_logger().error(refusal)
            self._transition_fault = refusal
            self.publish_diagnostics(ERROR, refusal)
            return TransitionCallbackReturn.FAILURE
        try:
            self._activate()
        except Exception as exc:  # noqa: BLE001 - reported; on_error cleans up
            if self.loop is not None:
                self.loop.active = False
            self._transition_failed('activate', exc)
            return TransitionCallbackReturn.ERROR
        return TransitionCallbackReturn.SUCCESS

    def _activation_refusal(self) -> str:
        """Say why activation must be refused (another controller on the axis), or ''."""
        others = self.check_command_collision()
        if not others:
            return ''
        return (f'refused to activate: {others} already publish(es) '
                f'{self.command_pub.topic_name}; one controller per axis (give each axis '
                'its own namespace)')

    def _activate(self) -> None:
        loop = self.loop
        start = loop.idle_sample
        self.latency = LatencyStats()
        self._window = (0, 0, 0)
        self._logged.clear()
        self._transition_fault = ''
        self._drain_gamma()
        self._start_stall_timer()
        # the loop resets the controller (an armed gamma switch happens there)
        cmd = loop.activate(time.monotonic())
        self.state_label = 'active'
        self.publish_diagnostics(OK, 'active' if start is None else
                                 f'active, resuming at sample {start.k}')
        if cmd is not None:
            self._publish(cmd)

    def _start_stall_timer(self) -> None:
        if self._stall_timer is not None:
            self.destroy_timer(self._stall_timer)
        period = max(self._stall_limit(self.p) / 2, 2e-4)
        # a call later than this: the process itself did not run (SIGSTOP, starved)
        self._stall_max_gap = 1.5 * period
        self._stall_timer = self.create_timer(period, self._check_stall, clock=self._steady)

    def _stall_limit(self, p) -> float:
        """Return the stall limit of running parameters ``p`` in the configured mode and rate."""
        cfg = self.configured or p
        return _stall_timeout(dataclasses.replace(p, mode=cfg.mode,
                                                  sample_rate_hz=cfg.sample_rate_hz))

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        try:
            self._go_inactive()
        except Exception as exc:  # noqa: BLE001 - reported; on_error cleans up
            self._transition_failed('deactivate', exc)
            return TransitionCallbackReturn.ERROR
        return TransitionCallbackReturn.SUCCESS

    def _go_inactive(self) -> None:
        if self.loop is not None:
            cmd = self.loop.deactivate()
            if cmd is not None:
                self._publish(cmd)
        self.state_label = 'inactive'
        if self._stall_timer is not None:
            self.destroy_timer(self._stall_timer)
            self._stall_timer = None

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        try:
            self._teardown()
        except Exception as exc:  # noqa: BLE001 - reported; on_error cleans up
            self._transition_failed('cleanup', exc)
            return TransitionCallbackReturn.ERROR
        self.state_label = 'unconfigured'
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        try:
            self._go_inactive()
            self._destroy_topics()
        except Exception as exc:  # noqa: BLE001 - reported; on_error cleans up
            self._transition_failed('shutdown', exc)
            return TransitionCallbackReturn.ERROR
        self.state_label = 'finalized'
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state) -> TransitionCallbackReturn:
        """After a transition raised: 0 V, destroy the topics and the loop."""
        self.get_logger().error(f'error processing: {self.fault}')
        try:
            self._go_inactive()
        except Exception:  # noqa: BLE001 - cleaning up after an error
            if self.loop is not None:
                self.loop.active = False
            self.get_logger().error(f'error processing: going inactive failed:\n'
                                    f'{traceback.format_exc()}')
        try:
            self._teardown()
        except Exception:  # noqa: BLE001
            self.get_logger().error(f'error processing: teardown failed:\n'
                                    f'{traceback.format_exc()}')
            return TransitionCallbackReturn.FAILURE          # -> finalized
        self.state_label = 'unconfigured'
        return TransitionCallbackReturn.SUCCESS

    def _teardown(self) -> None:
        """
        Back to the unconfigured state's resources: no topics, no loop.

        The newest measurement received while inactive is kept for the next
        configuration: a lockstep stage waiting for its command sends no other.
        """
        self._destroy_topics()
        if self.loop is not None and self.loop.idle_sample is not None:
            self._carried_sample = self.loop.idle_sample
        self.loop = None
        self.configured = None
        self._redesign = None                    # a late worker result goes nowhere

    def _destroy_topics(self) -> None:
        for attr, kind in (('command_pub', 'publisher'), ('error_pub', 'publisher'),
                           ('encoder_sub', 'subscription'), ('reference_sub', 'subscription')):
            ent = getattr(self, attr)
            if ent is not None:
                setattr(self, attr, None)
                getattr(self, f'destroy_{kind}')(ent)
        self._pub_command = self._pub_error = None

    # ---------------------------------------------------------------- parameters
    def _configurable(self) -> bool:
        """Tell if the configure-time parameters may change: unconfigured or inactive."""
        from lifecycle_msgs.msg import State
        return self._state_machine.current_state[0] in (State.PRIMARY_STATE_UNCONFIGURED,
                                                        State.PRIMARY_STATE_INACTIVE)

    def _on_set_parameters(self, parameters):
        """
        Validate the whole request; apply it atomically or not at all.

        Running parameters act at once; configure-time ones are accepted while
        unconfigured or inactive and used by the next configure, and refused
        while active (:func:`cglp_ros.params.check_update`).
        """
        from rcl_interfaces.msg import SetParametersResult
        from lifecycle_msgs.msg import State
        if Q.only_overrides(parameters):
            return SetParametersResult(successful=True)
        current = self.p.as_dict()
        new, reason = P.check_update(
            P.CONTROLLER, current, parameters, configurable=self._configurable(),
            unconfigured=self._state_machine.current_state[0] == State.PRIMARY_STATE_UNCONFIGURED)
        if reason:
            self.get_logger().warning(f'parameter set refused: {reason}')
            return SetParametersResult(successful=False, reason=reason)
        log_safety_change(self, current, new)
        changed = {name for name in new if current[name] != new[name]}
        loop = self.loop
        # a configured linear controller has no gamma to switch; the next configure uses it
        if 'gamma' in changed and loop is not None and \
                (self.active or self.configured.element != 'linear'):
            reason = self._change_gamma(new['gamma'])
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        snap = P.snapshot(P.CONTROLLER, new)
        if loop is not None and changed & {'e_limit', 'u_limit', 'divergence_hold_samples',
                                           'stall_timeout_factor', 'lockstep_stall_timeout_s'}:
            loop.update(e_limit=snap.e_limit, u_limit=snap.u_limit,
                        hold_samples=snap.divergence_hold_samples,
                        stall_timeout_s=self._stall_limit(snap),
                        stall_samples=snap.stall_timeout_factor)
        self.p = snap
        if self._stall_timer is not None and \
                changed & {'stall_timeout_factor', 'lockstep_stall_timeout_s'}:
            self._start_stall_timer()                     # checked at half the new limit
        pending = sorted(name for name in changed if P.by_name(P.CONTROLLER)[name].change
                         == P.CONFIGURE)
        if pending and loop is not None:
            self.get_logger().info(f'{", ".join(pending)} set: takes effect at the next '
                                   'configure (cleanup, configure)')
        return SetParametersResult(successful=True)

    def _change_gamma(self, gamma: float) -> str | None:
        """Start a gamma change; the reason it is refused, or None."""
        if self.configured.element == 'linear':
            return "gamma cannot change for element 'linear' (it has no reset element)"
        if self._reverting_gamma:
            return None                                   # back to the running controller's
        try:
            if self.lockstep:
                self.loop.set_gamma(gamma)                # switches at the next sample
            else:
                self.ctrl.check_gamma(gamma)              # cheap; the redesign runs apart
        except ValueError as exc:
            return f'gamma = {gamma:g} rejected: {exc}'
        if self.lockstep:
            self.get_logger().info(f'gamma -> {gamma:g} (switch at the next sample)')
        else:
            self._redesign.request(gamma)
            self.get_logger().info(f'gamma -> {gamma:g}: redesigning (switch at the first '
                                   'sample after it is done)')
        return None

    @property
    def _gamma_waiting(self) -> bool:
        return self._redesign is not None and self._redesign.waiting

    @property
    def _gamma_worker(self):
        return self._redesign.worker if self._redesign is not None else None

    def _drain_gamma(self) -> None:
        """Executor thread: arm the newest finished redesign, report one that failed."""
        if self._redesign is None:
            return
        for gamma, exc in self._redesign.drain():
            if exc is None:
                self.get_logger().info(f'gamma -> {gamma:g} ready (switch at the next sample)')
                continue
            running = self.ctrl.gamma
            message = (f'gamma = {gamma:g} rejected: redesign failed: {exc}; keeping '
                       f'gamma = {running:g}')
            self.get_logger().error(message)
            self.publish_diagnostics(ERROR, message)
            self._reverting_gamma = True
            try:
                from rclpy.parameter import Parameter
                self.set_parameters([Parameter('gamma', value=float(running))])
            finally:
                self._reverting_gamma = False

    # ---------------------------------------------------------------- inputs
    def _on_reference(self, raw: bytes) -> None:
        loop = self.loop
        try:
            sec, nsec, pos, _, eff = self._dec_ref(raw)
        except ValueError:
            loop.on_garbage('reference')
            return
        cmd = loop.on_reference(sample_of(sec, nsec, self.fs), pos[0] if pos else math.nan,
                                eff[0] if eff else 0.0, time.monotonic())
        if cmd is not None:
            self._publish(cmd)

    def _on_encoder(self, raw: bytes) -> None:
        t = time.monotonic()
        loop = self.loop
        try:
            sec, nsec, run, pos, _, _ = self._dec_enc(raw)
        except ValueError:
            loop.on_garbage('measurement')
            return
        redesign = self._redesign
        if redesign is not None and redesign.waiting:
            self._drain_gamma()
        k = sample_of(sec, nsec, self.fs)
        self._last_stamp = (k, sec, nsec)
        if not self._match_baseline:
            # the publishers matched now belong to this run (their match events may
            # still be queued): only a later one is a new stage
            self._match_baseline = True
            self._encoder_matches = max(self._encoder_matches,
                                        self.encoder_sub.get_publisher_count())
        cmd = loop.on_measurement(k, pos[0] if pos else math.nan, t, run)
        if cmd is not None:
            self._publish(cmd)

    def _on_encoder_matched(self, status) -> None:
        """Handle a new encoder publisher after samples came: a restarted stage (or driver)."""
        # total_count counts every match ever: the EventsExecutor reports the change
        # fields as 0, and a publisher replaced between two events nets current_count 0
        new = status.total_count > self._encoder_matches
        self._encoder_matches = max(self._encoder_matches, status.total_count)
        loop = self.loop
        if new and loop is not None and loop.seen_measurement:
            loop.resync('new encoder publisher')

    # ---------------------------------------------------------------- outputs
    def _publish(self, cmd: Command) -> None:
        """Publish u_k (and e_k unless the sample faulted), stamped k."""
        if self._pub_command is None:
            return
        k, sec, nsec = self._last_stamp
        if cmd.k != k:                         # echo the encoder's own stamp when it is k's
            sec, nsec = split_stamp(stamp_ns(cmd.k, self.fs))
        run = (self.loop.run if self.loop is not None else '') or ''
        if run != self._enc_run:               # tag u_k and e_k with the stage run they close
            self._enc_run = run
            self._enc = tagged_joint_encoder((0, 0, 1), self._enc_run)
            self._enc_err = tagged_joint_encoder((1, 0, 0), self._enc_run)
        self._pub_command(self._enc(sec, nsec, cmd.u))
        if cmd.e is not None:
            self._pub_error(self._enc_err(sec, nsec, cmd.e))
            if not cmd.diverged:
                self.latency.add(time.monotonic() - cmd.t_sample)
        if cmd.diverged:
            self.state_label = 'inactive'
            self.trigger_deactivate()

    def _on_event(self, event: Event) -> None:
        """Report a loop event: the log (throttled per fault kind) and /diagnostics at once."""
        now = time.monotonic()
        if now - self._logged.get(event.kind, -math.inf) >= LOG_THROTTLE_S:
            self._logged[event.kind] = now
            # one call site per severity: rclpy refuses a severity change at one site
            if event.level == LOOP_ERROR:
                self.get_logger().error(event.message)
            elif event.level:
                self.get_logger().warning(event.message)
            else:
                self.get_logger().info(event.message)
        self.publish_diagnostics(_LEVELS[event.level], event.message)
        if event.kind == 'finished':
            self._finished()

    def _check_stall(self) -> None:
        if self._gamma_waiting:
            self._drain_gamma()
        if self.loop is not None:
            cmd = self.loop.check_stall(time.monotonic(), self._stall_max_gap)
            if cmd is not None:
                self._publish(cmd)

    def _on_recording(self, status) -> None:
        """Take the recorder's state: an ERROR means this run is no longer recorded."""
        self._recorder_error = (f'recording stopped ({status.name}: {status.message})'
                                if status.level == ERROR else '')
        if self._recorder_error and not self.recording_fault:
            self._recording_failed(self._recorder_error)

    def _on_recorder_liveliness(self, info) -> None:
        """
        Take a change of the recorders' liveliness: one stopped answering, or came back.

        DDS reports it one lease (``topics.RECORDER_LEASE_S``) after the last
        sign of life.  A recorder that stops in order only leaves the graph
        (``alive_count`` drops, ``not_alive_count`` does not grow), so the end
        of a launch raises nothing.  One that comes back after a pause records
        again; its bag reports the samples it missed, so the fault clears
        with a WARNING.
        """
        self.recorders_alive = info.alive_count
        if info.not_alive_count_change > 0 and recorder_in_context(self.context):
            # Fast DDS (eProsima/Fast-DDS#6306, open) expires the AUTOMATIC liveliness of
            # a writer in the reader's own participant one lease after its last message,
            # alive or not: an in-process recorder (bringup, cglp experiment) would be
            # "lost" 1 s into every run.  The bringup watches that one directly.  (With
            # a second recorder in another process beside it, that one's loss goes
            # unnoticed here: DDS does not say whose liveliness changed.)
            return
        if info.not_alive_count_change > 0 and not self.recording_fault:
            self._recorder_lost_at = time.monotonic()
            self.recorder_outages += 1
            self._recording_failed(
                f'recording stopped (the recorder gave no sign of life for '
                f'{T.RECORDER_LEASE_S:g} s on {T.RECORDING}: killed, paused or hung)')
        elif info.alive_count_change > 0 and self._recorder_lost_at is not None:
            gone = time.monotonic() - self._recorder_lost_at
            self._recorder_lost_at = None
            # back, but if it said meanwhile that recording failed, that still holds
            self.recording_fault = self._recorder_error
            self.get_logger().warning(
                f'the recorder answers again after {gone:.1f} s; ' + (
                    f'but {self._recorder_error}' if self._recorder_error else
                    'its bag reports the samples it missed'))
            self.publish_diagnostics()

    def _recording_failed(self, why: str) -> None:
        """Report that this run is no longer recorded; stop at 0 V if asked to."""
        self.recording_fault = why
        stop = self.p.stop_on_recording_failure and self.active
        self.get_logger().error(self.recording_fault + (
            '; stopping the loop at 0 V (stop_on_recording_failure)' if stop else
            '; the loop goes on unrecorded (stop_on_recording_failure is off)'))
        if stop:
            self.state_label = 'inactive'
            self.trigger_deactivate()
        self.publish_diagnostics()

    # ---------------------------------------------------------------- one controller per axis
    def check_command_collision(self) -> str:
        """
        Look in the ROS graph for other publishers of this node's command topic.

        Returns
        -------
        str
            The other publishers' fully qualified node names (comma separated),
            '' when there are none or the node is unconfigured.  A change is
            logged and reported as the ``command topic`` status (ERROR while
            there are others, OK once they are gone).

        """
        pub = self.command_pub
        if pub is None:                       # unconfigured: no command topic of its own
            self.command_collision = ''
            return ''
        topic = pub.topic_name
        own = (self.get_name(), self.get_namespace())
        fqn = self.get_fully_qualified_name()
        names, own_participants = set(), set()
        for info in self.get_publishers_info_by_topic(topic):
            if (info.node_name, info.node_namespace) == own:
                # the first 12 bytes of a gid are its DDS participant's GUID prefix
                own_participants.add(bytes(info.endpoint_gid[:12]))
            elif info.node_name == UNKNOWN_NODE_NAME:
                # DDS may announce an endpoint before its participant's node names
                names.add('a node not discovered yet')
            else:
                names.add(f'{info.node_namespace.rstrip("/")}/{info.node_name}')
        # Endpoints of this node's name in this participant are its own: the graph may
        # still list the publisher a cleanup destroyed, and a node of this name destroyed
        # earlier in the process.  Another participant with this very name is another node.
        if len(own_participants) > 1:
            names.add(f'{fqn} (another node of this name)')
        others = ', '.join(sorted(names))
        if others != self.command_collision:
            self.command_collision = others
            if others:
                message = (f'another publisher of {topic}: {others} (two controllers on one '
                           'axis? give each axis its own namespace)')
                self.get_logger().error(message)
                self._publish_status(COLLISION_TASK, ERROR, message, {'topic': topic,
                                                                      'publishers': others})
            else:
                self.get_logger().info(f'{topic}: no other publisher any more')
                self._publish_status(COLLISION_TASK, OK, 'no other publisher',
                                     {'topic': topic, 'publishers': ''})
        elif others:                       # still there: the status again, not the log
            self._publish_status(COLLISION_TASK, ERROR, f'another publisher of {topic}: '
                                 f'{others}', {'topic': topic, 'publishers': others})
        return others

    def _finished(self) -> None:
        """End the process shortly after the run finished (with exit_when_finished)."""
        if not self.p.exit_when_finished or self._exit_timer is not None:
            return
        self.get_logger().info(f'run finished: exiting in {EXIT_LINGER_S:g} s '
                               '(exit_when_finished)')

        def leave():
            self.destroy_timer(self._exit_timer)
            self.exit_requested = True
        self._exit_timer = self.create_timer(EXIT_LINGER_S, leave, clock=self._steady)

    # ---------------------------------------------------------------- diagnostics
    def status_values(self) -> dict:
        p50, p99 = self.latency.percentiles_us()
        loop = self.loop
        if loop is None:
            return {'state': self.state_label, 'mode': self.p.mode, 'element': self.p.element,
                    'gamma': math.nan, 'sample': -1, 'samples': 0}
        st = loop.status()
        resets, samples = st['resets'], st['samples']
        n0, r0, s0 = self._window
        dn = samples - n0
        sat = st['saturated_samples']
        cfg = self.configured
        vals = {'state': self.state_label, 'mode': cfg.mode, 'element': cfg.element,
                'gamma': st['gamma'], 'sample': st['sample'], 'samples': samples, 'resets': resets,
                'resets_per_s': (resets - r0) * self.fs / dn if dn > 0 else 0.0,
                'saturation_time_s': sat / self.fs,
                'saturation_fraction': (sat - s0) / dn if dn > 0 else 0.0,
                'latency_p50_us': p50, 'latency_p99_us': p99,
                'buffered_references': st['buffered_references'],
                # the subscriptions this node's outputs reach, as its own DDS
                # participant sees them (the stage's and a recorder's), so that a
                # peer can tell when the loop's outputs have listeners here
                'command_subscribers': self.command_pub.get_subscription_count(),
                'error_subscribers': self.error_pub.get_subscription_count(),
                'recorder_outages': self.recorder_outages}
        vals.update(loop.counts)
        self._window = (samples, resets, sat)
        return vals

    def publish_diagnostics(self, level: bytes | None = None, message: str | None = None):
        if level is None:
            if self._gamma_waiting:
                self._drain_gamma()
            fault = self.fault
            counts = self.counts
            level = ERROR if fault else OK
            if not fault and not self.lockstep and (counts.get('missed_samples')
                                                    or counts.get('late_references')):
                level = WARN
            finished = self.loop is not None and self.loop.run_finished
            message = fault or ('finished' if finished else self.state_label)
            loop = self.loop
            if loop is not None:
                # never OK while the loop closes no samples: say what it waits for
                samples, self._samples_reported = self._samples_reported, loop.samples
                if not fault and loop.active and loop.waiting_for and samples == loop.samples:
                    level = WARN
                    message = f'active, waiting for {loop.waiting_for}'
            if self.recording_fault:            # a recorded run that is no longer recorded
                level, message = ERROR, f'{message}; {self.recording_fault}'
            self.check_command_collision()          # periodic: a controller that came later
        self._publish_status(DIAG_TASK, level, message, self.status_values())

    def _publish_status(self, task: str, level: bytes, message: str, values: dict) -> None:
        # lockstep: the sample time (as the data); realtime: the node clock
        stamp = split_stamp(stamp_ns(max(self.k_done, 0), self.fs)) if self.lockstep else None
        self.diag_pub.publish(diagnostic_array(self, task, level, message, values, stamp))

    def close(self) -> None:
        if self.active:
            self._go_inactive()


def _msg(name: str):
    if name == 'JointState':
        from sensor_msgs.msg import JointState
        return JointState
    from diagnostic_msgs import msg
    return getattr(msg, name)


def main(argv=None) -> int:
    return node_main('controller', 'CgLp / reset-control lifecycle node: cglp/encoder + '
                     'cglp/reference -> cglp/command, cglp/error, /diagnostics.',
                     P.CONTROLLER, lambda args, context: ControllerNode(context=context), argv)


if __name__ == '__main__':
    sys.exit(main())
