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
The sample protocol shared by the cglp nodes, and a fast codec for its messages.

Lockstep protocol (deterministic, nothing dropped)
---------------------------------------------------
Every message is stamped with the sample time ``k / fs`` (``stamp_ns(k, fs)``),
so the sample index of a message is ``sample_of(sec, nanosec, fs)``.

1. ``stage_sim`` waits until its encoder publisher has ``wait_for_subscribers``
   matched subscriptions and its command subscription a matched publisher (then
   ``start_settle_s`` more), publishes ``cglp/clock`` = 0 and ``cglp/encoder`` y_0.
2. ``trajectory`` publishes the reference (and feedforward) for samples up to
   ``P`` (``preview_samples``) ahead of the last ``cglp/clock`` it saw; bursts of at
   least ``P/2`` keep its per-sample cost low.
3. ``controller`` buffers references by sample index.  It computes u_k only
   when it holds y_k *and* r_k, then publishes ``cglp/command`` u_k and
   ``cglp/error`` e_k (both stamped k).
4. ``stage_sim`` applies u_k only if it is stamped with its current sample k
   (anything else is counted as late/duplicate and ignored), advances one
   sample, publishes ``cglp/clock`` = k+1 and y_{k+1}.  After ``duration`` seconds
   (``N = round(duration fs)`` samples) it stops and reports ``finished``.
5. Recovery: while u_k does not come, the stage sends y_k and clock k again
   every ``resend_period_s``; the controller answers a y_k it closed already
   with u_k again, and the trajectory answers a clock that stands with r_k..
   again.  The encoder samples and commands carry the stage's run id in
   ``header.frame_id``; the controller takes a sample of another run only when
   that run sends again, so a stray is never waited for.  The state machines,
   every fault and the recovery bound: ``doc/lockstep.md``.

All topics are reliable keep-last ``QOS_DEPTH``: the preview ``P`` must stay
well below that depth.  Real-time mode uses the same messages; the stage then
steps on a wall-clock timer holding the last command (see ``cglp_ros.nodes.stage``).

The messages are packed by :mod:`cglp_ros.wire.codec` and stamped by
:mod:`cglp_ros.wire.stamps`.
"""
from __future__ import annotations

import contextlib
import math
import signal
import sys
import time
import weakref

from cglp_core.errors import ParameterError
from cglp_ros.nodes import qos as Q
import numpy as np

__all__ = ['strip_ros_args', 'raw_publisher', 'LatencyStats', 'diagnostic_array',
           'status_name', 'hardware_id', 'make_executor',
           'StopFlag', 'ros_process', 'spin_until', 'one_line_error', 'node_main',
           'stop_processes', 'first', 'TransitionGuard', 'StartGate',
           'checked_parameters_callback', 'recording_status_publisher', 'forget_recorder',
           'recorder_in_context', 'discovery_warning',
           'warn_if_discovery_open', 'parameter_callers', 'log_safety_change', 'SECURITY_DOC']


def raw_publisher(publisher):
    """
    ``publish(raw_bytes)`` bound to the rclpy C publisher (skips ~1.5 us of Python checks).

    Falls back to ``publisher.publish`` when rclpy's internals differ.
    """
    inner = getattr(publisher, '_Publisher__publisher', None)
    fn = getattr(inner, 'publish_raw', None)
    return fn if callable(fn) else publisher.publish


def first(values, default=math.nan) -> float:
    """``values[0]`` or ``default`` for an empty array."""
    return values[0] if values else default


# --------------------------------------------------------------------------- stats

class LatencyStats:
    """A ring of the last ``size`` latencies (seconds) with percentiles in microseconds."""

    def __init__(self, size: int = 10_000):
        self._buf = np.zeros(int(size))
        self._n = 0

    def add(self, seconds: float) -> None:
        self._buf[self._n % self._buf.size] = seconds
        self._n += 1

    @property
    def count(self) -> int:
        return self._n

    def percentiles_us(self, qs=(50.0, 99.0)) -> list[float]:
        n = min(self._n, self._buf.size)
        if n == 0:
            return [math.nan for _ in qs]
        return [float(v) * 1e6 for v in np.percentile(self._buf[:n], qs)]


# --------------------------------------------------------------------------- node plumbing

OK, WARN, ERROR = b'\x00', b'\x01', b'\x02'


def status_name(node, task: str) -> str:
    """
    Name a diagnostic status ``"<node>: <task>"``, as diagnostic_updater does.

    ``<node>`` is the fully qualified node name, or with the node's parameter
    ``diagnostic_use_fqn`` false the plain node name (diagnostic_updater's
    default, ``use_fqn: false``).

    >>> class N:
    ...     def get_fully_qualified_name(self):
    ...         return '/axis1/controller'
    ...     def has_parameter(self, name):
    ...         return False
    >>> status_name(N(), 'control loop')
    '/axis1/controller: control loop'
    """
    if node.has_parameter('diagnostic_use_fqn') and \
            not node.get_parameter('diagnostic_use_fqn').value:
        return f'{node.get_name()}: {task}'
    return f'{node.get_fully_qualified_name()}: {task}'


def hardware_id(node) -> str:
    """
    Return the ``hardware_id`` of the node's statuses: its parameter, else the namespace.

    ``""`` (the default) means the namespace without its leading slash
    (``axis1`` for ``/axis1``), or the node name in the root namespace.
    """
    given = ''
    if node.has_parameter('hardware_id'):
        given = str(node.get_parameter('hardware_id').value or '')
    if given:
        return given
    namespace = node.get_namespace().strip('/')
    return namespace or node.get_name()


def diagnostic_array(node, task: str, level: bytes, message: str, values: dict,
                     stamp: tuple[int, int] | None = None):
    """
    Build a ``diagnostic_msgs/DiagnosticArray`` with one status of ``node`` for ``task``.

    Parameters
    ----------
    node : rclpy.node.Node
        The reporting node: it gives the status name (:func:`status_name`) and
        the ``hardware_id`` (:func:`hardware_id`).
    task : str
        What the status is about (diagnostic_updater's task name).
    level : bytes
        ``OK``, ``WARN`` or ``ERROR``.
    message : str
        The one-line summary.
    values : dict
        Key/value pairs (values rendered with str, floats with 6 digits).
    stamp : (sec, nanosec) or None
        The header stamp: lockstep nodes pass the sample time k/fs; None takes
        the node clock's now (realtime mode: wall time, or /clock with
        ``use_sim_time``).

    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    arr = DiagnosticArray()
    if stamp is None:
        arr.header.stamp = node.get_clock().now().to_msg()
    else:
        arr.header.stamp.sec, arr.header.stamp.nanosec = stamp
    status = DiagnosticStatus(level=level, name=status_name(node, task), message=message,
                              hardware_id=hardware_id(node))
    status.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
    arr.status = [status]
    return arr


def _fmt(v) -> str:
    if isinstance(v, float):
        return f'{v:.6g}'
    return str(v)


#: The nodes of this process that publish cglp/recording (recorders), until destroyed.
_RECORDERS_HERE: weakref.WeakSet = weakref.WeakSet()


def recording_status_publisher(node):
    """
    Create the recorder's ``cglp/recording`` publisher (QoS: ``topics.recording_qos``).

    ``node`` counts for :func:`recorder_in_context` until :func:`forget_recorder`.
    """
    from diagnostic_msgs.msg import DiagnosticStatus

    from cglp_ros.wire import topics as T
    pub = Q.create_publisher(node, DiagnosticStatus, T.RECORDING, T.recording_qos())
    _RECORDERS_HERE.add(node)
    return pub


def forget_recorder(node) -> None:
    """Say that ``node`` publishes cglp/recording no more (it is being destroyed)."""
    _RECORDERS_HERE.discard(node)


def recorder_in_context(context) -> bool:
    """
    Tell if a recorder of this process runs in ``context``, i.e. in its DDS participant.

    One rclpy context is one DDS participant; known here, not looked up in the
    ROS graph, whose discovery of one's own endpoints lags on a loaded machine.
    """
    return any(n.context is context for n in list(_RECORDERS_HERE))


#: Where the docs explain what a peer on the ROS domain can do and how SROS2 stops it.
SECURITY_DOC = 'doc/security.md'


def discovery_warning(environ=None) -> str:
    """
    Say why this process's DDS discovery reaches beyond this machine, or '' if it does not.

    ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` keeps discovery on this
    machine; unset means SUBNET.  SROS2 in enforce mode
    (``ROS_SECURITY_ENABLE=true``, ``ROS_SECURITY_STRATEGY=Enforce``) keeps
    peers without this keystore's certificates out, so it needs no warning.

    >>> discovery_warning({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'})
    ''
    >>> discovery_warning({})[:62]
    'DDS discovery is not limited to this machine (ROS_AUTOMATIC_DI'
    """
    import os
    env = os.environ if environ is None else environ
    value = env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '')
    if value.strip().upper() == 'LOCALHOST':
        return ''
    if env.get('ROS_SECURITY_ENABLE', '').lower() == 'true' and \
            env.get('ROS_SECURITY_STRATEGY', '').lower() == 'enforce':
        return ''
    shown = f'={value}' if value else ' unset, so SUBNET'
    return (f'DDS discovery is not limited to this machine (ROS_AUTOMATIC_DISCOVERY_RANGE'
            f'{shown}; ROS_DOMAIN_ID={env.get("ROS_DOMAIN_ID", "0") or "0"}): any peer on the '
            'network in this domain can set parameters (gamma, u_max, e_limit), drive the '
            'lifecycle transitions and publish commands to the stage. Set '
            'ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, or use SROS2 (see '
            f'{SECURITY_DOC})')


def warn_if_discovery_open(logger, environ=None) -> bool:
    """Log :func:`discovery_warning` as a WARNING on ``logger`` if there is one; tell if so."""
    text = discovery_warning(environ)
    if text:
        logger.warning(text)
    return bool(text)


def parameter_callers(node) -> list[str]:
    """
    Name the other nodes that have a client on ``node``'s ``~/set_parameters`` service.

    rclpy does not tell a set-parameters callback who called; the ROS graph
    tells who could have: the nodes with a request writer on the service's
    request topic.
    """
    topic = f'rq{node.get_fully_qualified_name()}/set_parametersRequest'
    me = (node.get_name(), node.get_namespace())
    try:
        infos = node.get_publishers_info_by_topic(topic, no_mangle=True)
    except Exception:  # noqa: BLE001 - a graph query that fails names nobody
        return []
    names = {f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in infos
             if (i.node_name, i.node_namespace) != me}
    return sorted(names)


def log_safety_change(node, before: dict, after: dict) -> None:
    """Log a WARNING for a change of a safety limit (:data:`cglp_ros.params.SAFETY_LIMITS`)."""
    from cglp_ros import params as P
    changes = [f'{n} {before[n]!r} -> {after[n]!r}' for n in P.SAFETY_LIMITS
               if n in before and before[n] != after[n]]
    if not changes:
        return
    callers = parameter_callers(node)
    who = (f'set through ~/set_parameters; nodes with a client on it: {", ".join(callers)}'
           if callers else 'set through ~/set_parameters by an unnamed caller')
    node.get_logger().warning(f'safety limit changed from outside: {", ".join(changes)} '
                              f'({who})')


def checked_parameters_callback(node, table):
    """
    Return the set-parameters callback of a plain node whose values are ``node.params``.

    A set is checked against the schema ``table`` (:func:`cglp_ros.params.check_update`);
    refused, it changes nothing and says why.
    """
    from cglp_ros import params as P

    def on_set_parameters(parameters):
        from rcl_interfaces.msg import SetParametersResult
        if Q.only_overrides(parameters):
            return SetParametersResult(successful=True)
        new, reason = P.check_update(table, node.params, parameters)
        if reason:
            return SetParametersResult(successful=False, reason=reason)
        node.params = new
        return SetParametersResult(successful=True)
    return on_set_parameters


class StartGate:
    """
    Call ``start`` once ``ready()`` holds and ``settle_s()`` more seconds have passed.

    The plain nodes (stage_sim, trajectory, identifier) start when their peers
    listen (``wait_for_subscribers``), then wait a settle time, because a
    subscription count seen on one side does not mean that discovery has
    finished on the other.  Polled on the steady clock, so that a lockstep sim
    clock which does not run yet cannot hold it up.  ``settle_s`` is a callable
    so that a parameter set meanwhile applies.
    """

    POLL_S = 0.01

    def __init__(self, node, ready, settle_s, start, clock):
        self._node, self._ready, self._settle_s, self._start = node, ready, settle_s, start
        self._settle_until = None
        self._timer = node.create_timer(self.POLL_S, self._poll, clock=clock)

    def _poll(self) -> None:
        now = time.monotonic()
        if self._settle_until is None:
            if self._ready():
                self._settle_until = now + self._settle_s()
            return
        if now >= self._settle_until:
            self.cancel()
            self._start()

    def cancel(self) -> None:
        """Stop polling (``start`` is then never called by the gate)."""
        if self._timer is not None:
            self._node.destroy_timer(self._timer)
            self._timer = None


class TransitionGuard:
    """
    Refuse lifecycle transitions the current state does not offer, before rclpy sees them.

    rclpy 7.1.x (Jazzy) raises ``RCLError: Transition is not registered`` out
    of the executor for such a request (ros2/rclpy#1209, fixed upstream in
    ros2/rclpy#1319), which kills the node's process.  Mix this class in
    before ``LifecycleNode`` (``class MyNode(TransitionGuard, LifecycleNode)``):
    a ``~/change_state`` request or a ``trigger_*()`` call that does not apply
    is answered ``success=False`` (``TransitionCallbackReturn.FAILURE``) with a
    warning naming the transition and the state, and the node stays where it
    was.  Valid transitions go to rclpy unchanged.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # rclpy (7.1.x) keeps the service and the state machine in private
        # attributes; no public hook reaches the request before it raises.
        service = getattr(self, '_service_change_state', None)
        if service is not None:
            # rclpy bound its own handler at construction; wrap it in place, so
            # the service keeps its QoS, callback group and executor wiring.
            service.callback = self._guarded_change_state(service.callback)
        elif kwargs.get('enable_communication_interface', True):
            self.get_logger().warning(
                'cannot guard ~/change_state: this rclpy has no _service_change_state; '
                'an invalid transition requested there may still raise')

    def transition_refusal(self, transition_id: int = 0, label: str = '') -> str:
        """
        Say why a transition cannot start from the current state, or '' when it can.

        Parameters
        ----------
        transition_id : int
            A ``lifecycle_msgs/msg/Transition`` id; ignored when ``label`` is given.
        label : str
            A transition label (``'configure'``, ``'shutdown'``, ...); like
            rclpy, a non-empty label takes precedence over the id.

        Returns
        -------
        str
            The reason, naming the transition and the state; '' if it is valid.

        """
        from lifecycle_msgs.msg import State
        # a transition may start only from a primary state; the others mean
        # one is under way (its callback is running)
        primary = (State.PRIMARY_STATE_UNCONFIGURED, State.PRIMARY_STATE_INACTIVE,
                   State.PRIMARY_STATE_ACTIVE, State.PRIMARY_STATE_FINALIZED)
        state_id, state_label = self._state_machine.current_state
        offered = self._state_machine.available_transitions    # (id, label, start.., goal..)
        if label:
            name = label
            valid = any(t[1] == label for t in offered)
        else:
            name = next((t[1] for t in self._state_machine.transition_graph
                         if t[0] == transition_id), f'id {transition_id}')
            valid = any(t[0] == transition_id for t in offered)
        if state_id not in primary:
            why = 'another transition is under way'
        elif not valid:
            names = ', '.join(sorted({t[1] for t in offered})) or 'none'
            why = f'not available from this state (available: {names})'
        else:
            return ''
        return f"refused lifecycle transition '{name}' in state '{state_label}': {why}"

    def _refuse(self, transition_id: int = 0, label: str = '') -> bool:
        """Log and return True when the transition must not reach rclpy."""
        reason = self.transition_refusal(transition_id, label)
        if reason:
            self.get_logger().warning(reason)
        return bool(reason)

    def _guarded_change_state(self, rclpy_handler):
        """Wrap rclpy's ``~/change_state`` handler with the refusal check."""
        def on_change_state(request, response):
            if self._refuse(request.transition.id, request.transition.label):
                response.success = False
                return response
            return rclpy_handler(request, response)
        return on_change_state

    # The node's own triggers (autostart, deactivate on a divergence) pass the
    # same check: they run inside executor callbacks, where a raise is as fatal.
    def trigger_configure(self):
        """Configure, or refuse (FAILURE, logged) when the state does not allow it."""
        return self._triggered('TRANSITION_CONFIGURE', super().trigger_configure)

    def trigger_cleanup(self):
        """Clean up, or refuse (FAILURE, logged) when the state does not allow it."""
        return self._triggered('TRANSITION_CLEANUP', super().trigger_cleanup)

    def trigger_activate(self):
        """Activate, or refuse (FAILURE, logged) when the state does not allow it."""
        return self._triggered('TRANSITION_ACTIVATE', super().trigger_activate)

    def trigger_deactivate(self):
        """Deactivate, or refuse (FAILURE, logged) when the state does not allow it."""
        return self._triggered('TRANSITION_DEACTIVATE', super().trigger_deactivate)

    def trigger_shutdown(self):
        """Shut down, or refuse (FAILURE, logged) when the state does not allow it."""
        # the shutdown id depends on the state (5, 6 or 7); its label does not
        return self._triggered('', super().trigger_shutdown, label='shutdown')

    def _triggered(self, transition_name: str, trigger, label: str = ''):
        """Call ``trigger()`` unless the ``Transition.<transition_name>`` is refused."""
        from lifecycle_msgs.msg import Transition
        from rclpy.lifecycle import TransitionCallbackReturn
        transition_id = getattr(Transition, transition_name) if transition_name else 0
        if self._refuse(transition_id, label):
            return TransitionCallbackReturn.FAILURE
        return trigger()


def make_executor(context=None, kind: str = 'events'):
    """
    ``EventsExecutor`` (default: ~3x the callback rate) or ``SingleThreadedExecutor``.

    ``'events'`` falls back to the ``SingleThreadedExecutor`` with a
    ``RuntimeWarning`` when rclpy has no ``rclpy.experimental.EventsExecutor``
    (Jazzy rclpy before 7.1.4).
    """
    from rclpy.executors import SingleThreadedExecutor
    if kind == 'events':
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError as exc:
            import warnings
            warnings.warn(f'rclpy.experimental.EventsExecutor is not available ({exc}); '
                          'using the SingleThreadedExecutor (about 3x slower)', RuntimeWarning,
                          stacklevel=2)
            return SingleThreadedExecutor(context=context)
        return EventsExecutor(context=context)
    if kind == 'single':
        return SingleThreadedExecutor(context=context)
    raise ParameterError(f"executor must be 'events' or 'single', got {kind!r}")


class StopFlag:
    """
    Set by the signal handlers of :func:`ros_process`; the spin loops poll it.

    Attributes
    ----------
    signum : int or None
        The first signal received.
    count : int
        How many signals arrived (a second one may cut a drain short).

    """

    def __init__(self):
        self.signum = None
        self.count = 0

    def __call__(self, signum, frame=None):  # noqa: ARG002 - signal handler signature
        if self.signum is None:
            self.signum = signum
        self.count += 1

    def __bool__(self) -> bool:
        return self.signum is not None


@contextlib.contextmanager
def ros_process(argv, signals=(signal.SIGINT, signal.SIGTERM), domain_id: int | None = None):
    """
    Rclpy for one process that stops cleanly on a signal: ``with ... as (context, stop)``.

    ``rclpy.init(signal_handler_options=NO)`` in a fresh context: rclpy
    installs no handlers, so neither ``KeyboardInterrupt`` nor
    ``ExternalShutdownException`` can fly out of an executor (or out of a
    ``finally`` that is closing a bag).  Our handlers only set ``stop`` (a
    :class:`StopFlag`); the caller's loop (:func:`spin_until`) sees it and
    returns, and the caller tears its nodes down.  On exit rclpy is shut down
    and the previous handlers are restored.  ``signals=()`` installs none (e.g.
    off the main thread, where Python cannot); ``domain_id`` as for ``rclpy.init``.

    Raises
    ------
    ParameterError
        ``argv`` holds ROS arguments rcl cannot parse.

    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    stop = StopFlag()
    previous = {s: signal.signal(s, stop) for s in signals}
    try:
        context = rclpy.context.Context()
        try:
            rclpy.init(args=argv, context=context, domain_id=domain_id,
                       signal_handler_options=SignalHandlerOptions.NO)
        except Exception as exc:  # noqa: BLE001 - rclpy raises RCLError, not a ValueError
            raise ParameterError(f'bad ROS arguments: {" ".join(str(exc).split())}') from None
        try:
            yield context, stop
        finally:
            if context.ok():
                rclpy.shutdown(context=context)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def spin_until(executor, stop, done=None, period_s: float = 0.1) -> None:
    """
    Spin ``executor`` until ``stop`` (a signal) or ``done()``, checking every ``period_s``.

    The executor runs in its own loop (no return to Python per event) and
    wakes every ``period_s`` to look at the flags.
    """
    from rclpy.task import Future
    never = Future()
    while not stop and not (done is not None and done()):
        executor.spin_until_future_complete(never, timeout_sec=period_s)


def one_line_error(prog: str, exc: BaseException) -> int:
    """Print ``exc`` as one line ``prog: error: ...`` on stderr; return exit status 2."""
    print(f'{prog}: error: {" ".join(str(exc).split())}', file=sys.stderr)
    return 2


def node_main(prog: str, description: str, table, factory, argv=None, extra_args=None,
              epilog_extra: str = '') -> int:
    """
    Run ``main()`` of one node: ``--help`` without ROS, then spin until SIGINT/SIGTERM.

    ``factory(args, context) -> node``; ``extra_args(parser)`` adds non-ROS
    options.  Parameter errors print one line and exit 2.
    """
    import argparse

    from cglp_ros import params as P

    argv = list(sys.argv if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog=prog, description=description, formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=P.help_text(table, 'ROS parameters') + epilog_extra
        + '\n\nExample: %s --ros-args --params-file config/cglp.yaml -p NAME:=VALUE' % prog)
    parser.add_argument('--executor', choices=('events', 'single'), default='events',
                        help='rclpy executor (default events: rclpy.experimental.EventsExecutor)')
    if extra_args is not None:
        extra_args(parser)
    args = parser.parse_args(strip_ros_args(argv[1:]))     # --help exits here, before rclpy
    # before rcl reads them: one line naming the file and the key instead of rcl's error
    from cglp_ros.nodes.params_file import check_nodes_params_files
    try:
        check_nodes_params_files(argv, prog, [(prog, table)])
    except ParameterError as exc:
        return one_line_error(prog, exc)

    from rclpy.exceptions import ParameterException

    node = None
    try:
        with ros_process(argv) as (context, stop):
            import rclpy.logging
            # before the node exists: its start-up may already act on the stage
            warn_if_discovery_open(rclpy.logging.get_logger(prog))
            try:
                try:
                    node = factory(args, context)
                except (ValueError, TypeError, ParameterException) as exc:
                    return one_line_error(prog, exc)
                executor = make_executor(context, args.executor)
                executor.add_node(node)
                spin_until(executor, stop, lambda: not context.ok()
                           or getattr(node, 'exit_requested', False))
                executor.shutdown(timeout_sec=1.0)
            finally:
                if node is not None:
                    try:
                        node.close()
                    except Exception:  # noqa: BLE001 - best effort on the way out
                        pass
                    node.destroy_node()
    except ParameterError as exc:        # unparsable --ros-args
        return one_line_error(prog, exc)
    return 0


def stop_processes(procs, timeout_s: float = 10.0) -> None:
    """
    SIGTERM every node process, wait up to ``timeout_s`` each, SIGKILL what is left.

    All are signalled first, so they close (bags, participants) in parallel.
    """
    import subprocess
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            p.kill()


def strip_ros_args(args: list[str]) -> list[str]:
    """
    Remove ``--ros-args ... [--]`` sections, so argparse sees only the node's own flags.

    Plain list work (rclpy's ``remove_ros_args`` does the same but needs
    rclpy importable): ``--help`` must answer without ROS.
    """
    out, inside = [], False
    for arg in args:
        if arg == '--ros-args':
            inside = True
        elif inside and arg == '--':
            inside = False
        elif not inside:
            out.append(arg)
    return out
