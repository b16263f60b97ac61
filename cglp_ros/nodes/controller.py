"""The ``controller`` lifecycle node: a thin ROS adapter around ``cglp_core``.

Lifecycle
    configure: design the controller from the parameters
    (:meth:`cglp_core.runtime.controller.RuntimeController.from_params`) and create the
    topics; activate: close the loop; deactivate: command 0 V.  With
    ``autostart`` (default) the node configures and activates itself.

Per sample (event-driven, no timer)
    On y_k (``/cglp/encoder``) and r_k, u_ff,k (``/cglp/reference``, buffered
    by sample index) the node computes::

        y_fb = y_k + n_k              (n_k: injected precision-test noise)
        u_k  = ctrl.step(r_k - y_fb, u_ff,k)
        e_k  = r_k - y_k

    and publishes ``/cglp/command`` u_k and ``/cglp/error`` e_k stamped k -- the
    loop order of the offline simulator, so a lockstep run reproduces it.
    Lockstep mode waits for r_k; realtime mode uses r_k if it is there and
    otherwise holds the newest earlier reference (a *late* reference).

Faults
    non-finite y_k, r_k or u_ff,k: u_k = 0 V, the controller state is not
    touched, an ERROR diagnostic; recovery at the next good sample.  With
    injected noise, a sample index outside [0, 1e12] (a driver stamping with
    wall time) is treated the same way.  A non-finite controller output resets
    the controller state (0 V, ERROR).
    Stamps not after the last sample closed: ignored and counted (duplicate /
    out of order); gaps: counted as missed samples.  Stalled input (no sample
    for ``stall_timeout_factor`` sample periods in realtime mode,
    ``lockstep_stall_timeout_s`` in lockstep mode): 0 V for the waiting sample
    and an ERROR diagnostic.  A faulted sample (non-finite input, stall, or the
    sample waiting when the node is deactivated) gets its 0 V command and no
    ``/cglp/error``; the status value ``faulted_samples`` counts them (like every
    counter, since the last activation), so a short error record is told apart
    from a divergence.  Divergence
    (``cglp_core.runtime.divergence``): 0 V, ERROR diagnostic with the reason, lifecycle
    transition to *inactive*.

Deactivate / activate
    While inactive the node keeps the references (bounded: the newest
    ``QOS_DEPTH`` by index once ``2 QOS_DEPTH`` are buffered) and the newest
    encoder sample; activating resets the controller state and continues from
    that sample, so a lockstep stage waiting for its command resumes (also after
    a divergence).  A transition that raises is logged with its traceback and
    reported on /diagnostics; the error transition destroys the topics and the
    controller, so a later configure starts clean.

Parameters: :data:`cglp_ros.params.CONTROLLER`.  ``gamma`` may be set while
running (redesign, bumpless switch at the next sample); a rejected set answers
``successful=False`` with the reason and leaves the running controller as it was.
Lockstep mode redesigns inside the parameter callback (deterministic: the stage
waits).  Realtime mode checks the value there and redesigns in a worker thread
(the executor keeps closing the loop meanwhile); the executor arms the switch
when the result is in.  A redesign that fails there is an ERROR diagnostic, the
running controller stays and the parameter is set back to its gamma.
"""
from __future__ import annotations

import math
import queue
import sys
import threading
import time
import traceback

from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn

from cglp_ros import params as P
from cglp_ros.wire import topics as T
from cglp_ros.nodes.common import (ERROR, OK, WARN, LatencyStats, diagnostic_array, node_main, raw_publisher)
from cglp_ros.wire.codec import joint_decoder, joint_encoder
from cglp_ros.wire.stamps import split_stamp, stamp_ns
from cglp_core.errors import ParameterError

__all__ = ['ControllerNode', 'build_runtime', 'main']

DIAG_NAME = 'cglp controller'
NS = 1_000_000_000


def build_runtime(v: dict):
    """The :class:`~cglp_core.runtime.controller.RuntimeController` for parameter values ``v``."""
    from cglp_core.runtime.controller import RuntimeController
    if v['design_file']:    # a tuned design's numbers, not a design from the parameters
        from cglp_ros.lab.design_runtime import runtime_from_design_file
        return runtime_from_design_file(v['design_file'], v)
    u_min, u_max = P.command_limits(v)
    return RuntimeController.from_params(
        v['element'], None if v['element'] == 'linear' else v['gamma'], beta=v['beta'],
        wc_hz=v['wc_hz'], pm_deg=v['pm_deg'] or None, ref_scale=v['ref_scale'],
        wr_ratio=v['wr_ratio'], wf_ratio=v['wf_ratio'], goal=v['goal'],
        scale_rule=v['scale_rule'],
        fs=v['sample_rate_hz'], method=v['discretization'], prewarp=v['prewarp'],
        u_min=u_min, u_max=u_max, anti_windup=v['anti_windup'],
        aw_gain=v['aw_gain'] or None, backend=v['backend'])


class _Noise:
    """``measurement_noise(n, amplitude, seed)[k]`` for any k, computed by counter.

    ``measurement_noise`` is ``Generator(PCG64(seed)).uniform(-a, a, n)`` and
    ``uniform`` takes one 64-bit draw per double, so chunk ``c`` of ``chunk``
    samples is the same generator advanced by ``c * chunk`` draws.  Two chunks
    are cached (the current one and the one before), so memory is constant.
    An index outside ``[0, K_MAX]`` raises ``ValueError``.
    """

    K_MAX = 10 ** 12

    def __init__(self, amplitude: float, seed: int, n: int = 4096):
        self.amplitude, self.seed = float(amplitude), int(seed)
        self.chunk = max(1, int(n))
        self._zero = not self.amplitude > 0.0
        self._c0, self._v0 = None, None        # most recently used chunk
        self._c1, self._v1 = None, None        # the one used before

    def _values(self, c: int) -> list:
        import numpy as np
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


class ControllerNode(LifecycleNode):
    """The controller (see the module docstring)."""

    def __init__(self, node_name: str = 'controller', **kwargs):
        super().__init__(node_name, **kwargs)
        self.params = P.declare_all(self, P.CONTROLLER)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        v = self.params
        self.fs = float(v['sample_rate_hz'])
        self.lockstep = v['mode'] == 'lockstep'
        self.n_samples = int(round(v['duration'] * self.fs))
        self.ctrl = None
        self.monitor = None
        self.active = False
        self.exit_requested = False
        self.diag_pub = self.create_publisher(_msg('DiagnosticArray'), T.DIAGNOSTICS, 10)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._diag_timer = self.create_timer(v['diagnostics_period_s'], self.publish_diagnostics,
                                             clock=self._steady)
        self._stall_timer = None
        self.command_pub = self.error_pub = None
        self.encoder_sub = self.reference_sub = None
        self._enc = joint_encoder((0, 0, 1))
        self._enc_err = joint_encoder((1, 0, 0))
        self._dec_enc = joint_decoder((1, 0, 0))
        self._dec_ref = joint_decoder((1, 1, 1))
        self._pub_command = self._pub_error = None
        self.noise = _Noise(0.0, 0)
        self._gamma_pending = False
        self.gamma_switches = []         # samples at which a gamma change took effect
        # realtime gamma changes: worker thread -> (seq, ctrl, gamma, prepared, error) -> here
        self._gamma_inbox = queue.SimpleQueue()
        self._gamma_seq = 0
        self._gamma_waiting = False      # set by a worker after it queued its result
        self._gamma_worker = None
        self._reverting_gamma = False
        self._seen_sample = False        # any encoder sample ever (the stage stall needs one)
        self._clear_inputs()
        self._reset_run()
        self.fault = ''
        self.divergence = ''
        self.state_label = 'unconfigured'
        if v['autostart']:
            if self.trigger_configure() == TransitionCallbackReturn.SUCCESS:
                self.trigger_activate()

    # ---------------------------------------------------------------- run state
    def _clear_inputs(self) -> None:
        """Forget every sample and reference (configure, cleanup, error)."""
        self.k_done = -1                 # last sample closed (or consumed by a fault)
        self.pending = None              # (k, y, sec, nsec, t_arrival) waiting for r_k
        self.refs = {}                   # k -> (r, u_ff)
        self.ref_latest = None           # (k, r, u_ff) newest reference seen
        self._idle_sample = None         # newest encoder sample received while inactive

    def _reset_run(self) -> None:
        """Zero the counters of one activation (the inputs are kept)."""
        self.samples = 0
        self.run_finished = False
        self.t_input = time.monotonic()
        self.latency = LatencyStats()
        self.counts = dict(duplicate_samples=0, out_of_order_samples=0, missed_samples=0,
                           late_references=0, duplicate_references=0,
                           nonfinite_measurements=0, nonfinite_references=0,
                           nonfinite_commands=0, stalls=0, saturated_samples=0,
                           faulted_samples=0)
        self._fault_kind = ''
        self._stall_kind = ''
        self._reset_base = 0
        self._window = (0, 0, 0)          # samples, resets, saturated at the last report

    # ---------------------------------------------------------------- lifecycle
    def _transition_failed(self, what: str, exc: BaseException) -> None:
        """Log (with the traceback unless a ValueError) and report a failed transition."""
        if isinstance(exc, ValueError):
            self.fault = f'{what} failed: {exc}'
            self.get_logger().error(self.fault)
        else:
            self.fault = f'{what} failed: {type(exc).__name__}: {exc}'
            self.get_logger().error(f'{self.fault}\n{traceback.format_exc()}')
        try:
            self.publish_diagnostics(ERROR, self.fault)
        except Exception:  # noqa: BLE001 - the report must not hide the fault
            self.get_logger().error(f'diagnostics failed:\n{traceback.format_exc()}')

    def on_configure(self, state) -> TransitionCallbackReturn:
        v = self.params
        try:
            self.ctrl = build_runtime(v)
            from cglp_core.runtime.divergence import DivergenceMonitor
            self.monitor = DivergenceMonitor(v['e_limit'], v['u_limit'],
                                             v['divergence_hold_samples'], fs=self.fs)
            self.noise = _Noise(v['noise_amplitude'], v['noise_seed'])
            self._clear_inputs()
            qos = T.data_qos()
            JointState = _msg('JointState')
            self.command_pub = self.create_publisher(JointState, T.COMMAND, qos)
            self.error_pub = self.create_publisher(JointState, T.ERROR, qos)
            self.encoder_sub = self.create_subscription(JointState, T.ENCODER,
                                                        self._on_encoder, qos, raw=True)
            self.reference_sub = self.create_subscription(JointState, T.REFERENCE,
                                                          self._on_reference, qos, raw=True)
            self._pub_command = raw_publisher(self.command_pub)
            self._pub_error = raw_publisher(self.error_pub)
        except Exception as exc:  # noqa: BLE001 - every failure is reported, then undone
            self._transition_failed('configure', exc)
            self._teardown()
            return TransitionCallbackReturn.FAILURE
        self.fault = ''
        self.state_label = 'inactive'
        self.get_logger().info(f'configured: {self.ctrl!r}')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        try:
            self._activate()
        except Exception as exc:  # noqa: BLE001 - reported; on_error cleans up
            self.active = False
            self._transition_failed('activate', exc)
            return TransitionCallbackReturn.ERROR
        return TransitionCallbackReturn.SUCCESS

    def _activate(self) -> None:
        start = self._idle_sample
        self._idle_sample = None
        self._reset_run()
        if start is not None:
            # continue from the newest sample received while inactive (a lockstep stage
            # is waiting for its command); keep the references from there on
            self.k_done = start[0] - 1
        self.pending = None
        self._prune()
        self.ctrl.reset()                   # a switch armed while inactive happens here
        self._gamma_pending = False
        self.monitor.reset()
        self.fault = ''
        self.divergence = ''
        self._drain_gamma()
        period = (self.params['lockstep_stall_timeout_s'] if self.lockstep
                  else self.params['stall_timeout_factor'] / self.fs) / 2
        self._stall_timer = self.create_timer(max(period, 2e-4), self._check_stall,
                                              clock=self._steady)
        self.active = True
        self.state_label = 'active'
        self.publish_diagnostics(OK, 'active' if start is None else
                                 f'active, resuming at sample {start[0]}')
        if start is not None:
            k, y, sec, nsec, _ = start
            self._take((k, y, sec, nsec, time.monotonic()))

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        try:
            self._go_inactive()
        except Exception as exc:  # noqa: BLE001 - reported; on_error cleans up
            self._transition_failed('deactivate', exc)
            return TransitionCallbackReturn.ERROR
        return TransitionCallbackReturn.SUCCESS

    def _go_inactive(self) -> None:
        if self.active:
            self._zero_command()
            pending = self.pending
            if pending is not None:              # its 0 V just went out: consumed
                self.pending = None
                self.k_done = pending[0]
                self.counts['faulted_samples'] += 1
        self.active = False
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
        """After a transition raised: 0 V, destroy the topics and the controller."""
        self.get_logger().error(f'error processing: {self.fault}')
        try:
            self._go_inactive()
        except Exception:  # noqa: BLE001 - cleaning up after an error
            self.active = False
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
        """Back to the unconfigured state's resources: no topics, no controller."""
        self._destroy_topics()
        self.ctrl = None
        self.monitor = None
        self._gamma_pending = False
        self._clear_inputs()

    def _destroy_topics(self) -> None:
        for attr, kind in (('command_pub', 'publisher'), ('error_pub', 'publisher'),
                           ('encoder_sub', 'subscription'), ('reference_sub', 'subscription')):
            ent = getattr(self, attr)
            if ent is not None:
                setattr(self, attr, None)
                getattr(self, f'destroy_{kind}')(ent)
        self._pub_command = self._pub_error = None

    # ---------------------------------------------------------------- parameters
    def _on_set_parameters(self, parameters):
        """Validate the whole request; apply it atomically or not at all."""
        from rcl_interfaces.msg import SetParametersResult
        new, reason = P.check_update(P.CONTROLLER, self.params, parameters)
        if reason:
            return SetParametersResult(successful=False, reason=reason)
        changed = {p.name for p in parameters if self.params.get(p.name) != new.get(p.name)}
        if 'gamma' in changed and self.ctrl is not None:
            if self.params['element'] == 'linear':
                return SetParametersResult(
                    successful=False, reason="gamma cannot change for element 'linear' "
                    '(it has no reset element)')
            if self._reverting_gamma:
                pass                                      # back to the running controller's
            elif self.lockstep:
                try:
                    self.ctrl.set_gamma(new['gamma'])    # pending until the next sample
                    self._gamma_pending = True
                except ValueError as exc:
                    return SetParametersResult(
                        successful=False, reason=f'gamma = {new["gamma"]:g} rejected: {exc}')
                self.get_logger().info(f'gamma -> {new["gamma"]:g} (switch at the next sample)')
            else:
                try:
                    self.ctrl.check_gamma(new['gamma'])  # cheap; the redesign runs apart
                except ValueError as exc:
                    return SetParametersResult(
                        successful=False, reason=f'gamma = {new["gamma"]:g} rejected: {exc}')
                self._prepare_gamma_async(new['gamma'])
                self.get_logger().info(f'gamma -> {new["gamma"]:g}: redesigning (switch at '
                                       'the first sample after it is done)')
        if changed & {'e_limit', 'u_limit', 'divergence_hold_samples'} and self.ctrl is not None:
            from cglp_core.runtime.divergence import DivergenceMonitor
            self.monitor = DivergenceMonitor(new['e_limit'], new['u_limit'],
                                             new['divergence_hold_samples'], fs=self.fs)
        self.params = new
        return SetParametersResult(successful=True)

    def _prepare_gamma_async(self, gamma: float) -> None:
        """Realtime: ``prepare_gamma`` in a worker thread; :meth:`_drain_gamma` arms it."""
        self._gamma_seq += 1
        seq, ctrl, inbox = self._gamma_seq, self.ctrl, self._gamma_inbox

        def work():
            try:
                item = (seq, ctrl, gamma, ctrl.prepare_gamma(gamma), None)
            except Exception as exc:  # noqa: BLE001 - reported by the executor thread
                item = (seq, ctrl, gamma, None, exc)
            inbox.put(item)
            self._gamma_waiting = True

        self._gamma_worker = threading.Thread(target=work, name=f'cglp gamma {gamma:g}',
                                              daemon=True)
        self._gamma_worker.start()

    def _drain_gamma(self) -> None:
        """Executor thread: arm the newest finished redesign (older ones are superseded)."""
        self._gamma_waiting = False
        inbox = self._gamma_inbox
        while True:
            try:
                seq, ctrl, gamma, prepared, exc = inbox.get_nowait()
            except queue.Empty:
                return
            if ctrl is not self.ctrl or seq != self._gamma_seq:
                continue                     # a newer request, or the node was reconfigured
            if exc is None:
                try:
                    ctrl.set_pending(prepared)
                except ValueError as err:
                    exc = err
            if exc is None:
                self._gamma_pending = True
                self.get_logger().info(f'gamma -> {gamma:g} ready (switch at the next sample)')
                continue
            running = ctrl.gamma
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
    def _sample_index(self, sec: int, nsec: int) -> int:
        return int(round((sec * NS + nsec) * self.fs * 1e-9))

    def _on_reference(self, raw: bytes) -> None:
        try:
            sec, nsec, pos, _, eff = self._dec_ref(raw)
        except ValueError:
            self.counts['nonfinite_references'] += 1
            return
        k = self._sample_index(sec, nsec)
        r = pos[0] if pos else math.nan
        ff = eff[0] if eff else 0.0
        if k <= self.k_done:
            self.counts['late_references'] += 1
            return
        refs = self.refs
        if k in refs:
            self.counts['duplicate_references'] += 1
            return
        refs[k] = (r, ff)
        latest = self.ref_latest
        if latest is None or k > latest[0]:
            self.ref_latest = (k, r, ff)
        pending = self.pending
        if pending is not None and pending[0] == k:
            self.t_input = time.monotonic()
            del refs[k]
            self._close(pending, r, ff)
        elif len(refs) > 2 * T.QOS_DEPTH:
            self._prune()

    def _prune(self) -> None:
        """Drop the references closed already, then all but the newest QOS_DEPTH by index.

        Bounds the buffer while inactive (references keep coming, none is used)
        and in realtime mode (references of missed samples).
        """
        refs = self.refs
        k = self.k_done
        for key in [key for key in refs if key <= k]:
            del refs[key]
        excess = len(refs) - T.QOS_DEPTH
        if excess > 0:
            for key in sorted(refs)[:excess]:
                del refs[key]

    def _on_encoder(self, raw: bytes) -> None:
        t = time.monotonic()
        try:
            sec, nsec, pos, _, _ = self._dec_enc(raw)
        except ValueError:
            return
        self.t_input = t
        self._seen_sample = True
        if self._gamma_waiting:
            self._drain_gamma()
        sample = (self._sample_index(sec, nsec), pos[0] if pos else math.nan, sec, nsec, t)
        if self.active:
            self._take(sample)
        else:
            self._idle_sample = sample           # activate continues from the newest one

    def _take(self, sample) -> None:
        """An encoder sample ``(k, y, sec, nsec, t_arrival)`` while active."""
        k = sample[0]
        last = self.k_done
        pending = self.pending
        if k <= last or (pending is not None and k <= pending[0]):
            same = k == last or (pending is not None and k == pending[0])
            self.counts['duplicate_samples' if same else 'out_of_order_samples'] += 1
            return
        if pending is not None:
            # realtime: a newer sample overtook the one waiting; lockstep never gets here
            self.counts['missed_samples'] += 1
            self.pending = None
            last = pending[0]
        if last >= 0 and k > last + 1:
            self.counts['missed_samples'] += k - last - 1
        ref = self.refs.pop(k, None)
        if ref is not None:
            self._close(sample, ref[0], ref[1])
        elif self.lockstep:
            self.pending = sample
        else:
            latest = self.ref_latest
            stale = (latest is None or
                     k - latest[0] > self.params['stall_timeout_factor'])
            if stale:
                self._stall('trajectory', k, sample)
            else:
                self.counts['late_references'] += 1
                self._close(sample, latest[1], latest[2])

    # ---------------------------------------------------------------- one sample
    def _close(self, sample, r: float, ff: float) -> None:
        """u_k and e_k for sample ``(k, y, sec, nsec, t_arrival)`` and reference r_k."""
        k, y, sec, nsec, t_arrival = sample
        self.pending = None
        self.k_done = k
        e = r - y
        if e - e != 0.0 or ff - ff != 0.0:          # NaN/inf in y, r or u_ff
            self._nonfinite(k, y, r, ff)
            self.counts['faulted_samples'] += 1
            self._pub_command(self._enc(sec, nsec, 0.0))
            return
        try:
            n_k = self.noise[k]
        except ValueError as exc:                     # implausible k (wall-time stamps?)
            self.counts['faulted_samples'] += 1
            self._pub_command(self._enc(sec, nsec, 0.0))
            if self._fault_kind != 'index':
                self._set_fault('index', ERROR, f'{exc}: commanding 0 V (controller state '
                                'untouched)')
            return
        ctrl = self.ctrl
        if self._gamma_pending:
            self._gamma_pending = False
            self.gamma_switches.append(k)             # RuntimeController switches in this step
        u = ctrl.step(r - (y + n_k), ff)              # the offline order: r - (y + n)
        if u - u != 0.0:
            self.counts['nonfinite_commands'] += 1
            ctrl.reset()
            u = 0.0
            self._set_fault('command', ERROR, f'non-finite controller output at sample {k}: '
                            'controller state reset, commanding 0 V')
        elif self._fault_kind:
            self._clear_fault(k)
        if self.monitor.update(e, ctrl.last_unsaturated):
            self._pub_command(self._enc(sec, nsec, 0.0))
            self._pub_error(self._enc_err(sec, nsec, e))
            self._diverged(k)
            return
        self._pub_command(self._enc(sec, nsec, u))
        self._pub_error(self._enc_err(sec, nsec, e))
        self.samples += 1
        if ctrl.saturated:
            self.counts['saturated_samples'] += 1
        self.latency.add(time.monotonic() - t_arrival)

    def _nonfinite(self, k: int, y: float, r: float, ff: float) -> None:
        if y - y != 0.0:
            self.counts['nonfinite_measurements'] += 1
            what = f'measurement y = {y!r}'
        else:
            self.counts['nonfinite_references'] += 1
            what = f'reference r = {r!r}, u_ff = {ff!r}'
        if self._fault_kind != 'input':
            self._set_fault('input', ERROR, f'non-finite {what} at sample {k}: commanding 0 V '
                            '(controller state untouched)')

    def _set_fault(self, kind: str, level: bytes, message: str) -> None:
        self._fault_kind = kind
        self.fault = message
        self.get_logger().error(message, throttle_duration_sec=1.0)
        self.publish_diagnostics(level, message)

    def _clear_fault(self, k: int) -> None:
        message = f'recovered at sample {k} ({self.fault})'
        self._fault_kind = ''
        self._stall_kind = ''
        self.fault = ''
        self.get_logger().info(message, throttle_duration_sec=1.0)
        self.publish_diagnostics(OK, message)

    def _zero_command(self) -> None:
        """0 V now, stamped with the last sample (realtime stages hold it)."""
        if self.command_pub is None:
            return
        k = max(self.k_done, self.pending[0] if self.pending else -1, 0)
        sec, nsec = split_stamp(stamp_ns(k, self.fs))
        self._pub_command(self._enc(sec, nsec, 0.0))

    # ---------------------------------------------------------------- stall, divergence
    def _check_stall(self) -> None:
        if self._gamma_waiting:
            self._drain_gamma()
        if not self.active:
            return
        timeout = (self.params['lockstep_stall_timeout_s'] if self.lockstep
                   else self.params['stall_timeout_factor'] / self.fs)
        waited = time.monotonic() - self.t_input
        if waited <= timeout:
            return
        if self.pending is not None:
            self._stall('trajectory', self.pending[0], self.pending, waited)
        elif self.n_samples and self.k_done >= self.n_samples - 1:
            if not self.run_finished:
                self.run_finished = True
                self.publish_diagnostics(OK, f'finished {self.n_samples} samples')
        elif self._stall_kind != 'stage' and self._seen_sample:
            self._stall('stage', self.k_done + 1, None, waited)

    def _stall(self, what: str, k: int, sample, waited: float | None = None) -> None:
        """Stalled input: 0 V for the waiting sample (lockstep: the loop goes on at 0 V)."""
        self.t_input = time.monotonic()
        if self._stall_kind != what:
            self._stall_kind = what
            self.counts['stalls'] += 1
            how = (f'for {1e3 * waited:.4g} ms' if waited is not None else
                   f'for more than {self.params["stall_timeout_factor"]:g} sample periods')
            self._set_fault('stall', ERROR, f'{what} stalled: no '
                            f'{"reference" if what == "trajectory" else "encoder sample"} '
                            f'for sample {k} {how}; holding 0 V')
        if sample is not None:
            k, _, sec, nsec, _ = sample
            self.pending = None
            self.k_done = k
            self.counts['faulted_samples'] += 1
            self._pub_command(self._enc(sec, nsec, 0.0))
        else:
            self._zero_command()

    def _diverged(self, k: int) -> None:
        """Sample k was commanded 0 V; report why and go inactive."""
        from cglp_core.runtime.divergence import divergence_message
        mon = self.monitor
        v = self.params
        reason = divergence_message(k, mon.signal, self.fs, v['e_limit'], v['u_limit'],
                                    v['divergence_hold_samples'])
        self.active = False
        self.divergence = reason
        self._set_fault('divergence', ERROR, f'{reason}: commanded 0 V, controller '
                        'deactivated (activate again to resume from the next sample)')
        self.trigger_deactivate()

    # ---------------------------------------------------------------- diagnostics
    def status_values(self) -> dict:
        p50, p99 = self.latency.percentiles_us()
        ctrl = self.ctrl
        resets = ctrl.reset_count if ctrl is not None else 0
        n0, r0, s0 = self._window
        dn = self.samples - n0
        sat = self.counts['saturated_samples']
        vals = dict(state=self.state_label, mode=self.params['mode'],
                    element=self.params['element'], gamma=ctrl.gamma if ctrl else math.nan,
                    sample=self.k_done, samples=self.samples, resets=resets,
                    resets_per_s=(resets - r0) * self.fs / dn if dn > 0 else 0.0,
                    saturation_time_s=sat / self.fs,
                    saturation_fraction=(sat - s0) / dn if dn > 0 else 0.0,
                    latency_p50_us=p50, latency_p99_us=p99, buffered_references=len(self.refs))
        vals.update(self.counts)
        self._window = (self.samples, resets, sat)
        return vals

    def publish_diagnostics(self, level: bytes | None = None, message: str | None = None):
        if level is None:
            if self._gamma_waiting:
                self._drain_gamma()
            level = ERROR if self.fault else OK
            if not self.fault and not self.lockstep and (self.counts['missed_samples']
                                                         or self.counts['late_references']):
                level = WARN
            message = self.fault or ('finished' if self.run_finished else self.state_label)
        k = max(self.k_done, 0)
        self.diag_pub.publish(diagnostic_array(self, DIAG_NAME, level, message,
                                               self.status_values(),
                                               split_stamp(stamp_ns(k, self.fs))))

    def close(self) -> None:
        if self.active:
            self._zero_command()


def _msg(name: str):
    if name == 'JointState':
        from sensor_msgs.msg import JointState
        return JointState
    from diagnostic_msgs.msg import DiagnosticArray
    return DiagnosticArray


def main(argv=None) -> int:
    return node_main('controller', 'CgLp / reset-control lifecycle node: /cglp/encoder + '
                     '/cglp/reference -> /cglp/command, /cglp/error, /diagnostics.',
                     P.CONTROLLER, lambda args, context: ControllerNode(context=context), argv)


if __name__ == '__main__':
    sys.exit(main())
