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
All four nodes in one process on one executor, and :func:`run_lockstep` for scripts.

``bringup`` (console script) starts ``controller``, ``stage_sim``,
``trajectory`` and ``recorder`` in one process, one rclpy context and one
``rclpy.experimental.EventsExecutor`` (``--executor single`` falls back to the
``SingleThreadedExecutor``, ~3x slower here; the EventsExecutor behaved in
every test: lifecycle services, parameter services, steady timers, raw
subscriptions).  It waits until every topic is matched, starts the stage and
spins until the stage has run ``duration`` (lockstep) or SIGINT/SIGTERM.
Parameters: ``--ros-args --params-file config/cglp.yaml -p NAME:=VALUE`` as
for the single nodes (per-node keys ``/**/controller:``, ``/**/stage_sim:``,
``/**/trajectory:``, ``/**/recorder:`` or ``/**:``).  ``--ros-args -r
__ns:=/axis1`` puts all four nodes, and so their topics, in the namespace of
one axis.

:func:`run_lockstep` is the Python API of the experiment runner: one lockstep
run in a fresh context (own participant and nodes, destroyed afterwards), so
it can be called many times in one process; ``namespace='/axis1'`` runs it as
one axis among others (two runs under different namespaces, at the same time,
do not see each other's samples).
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import math
import os
from pathlib import Path
import signal
import sys
import time

from cglp_core.errors import ParameterError
from cglp_ros import params as P
from cglp_ros.wire import topics as T
from cglp_ros.wire.stamps import sample_of
import numpy as np

__all__ = ['LockstepResult', 'Bringup', 'run_lockstep', 'experiment_overrides',
           'IdentificationRun', 'run_identification', 'read_bag_signal', 'check_namespace',
           'main']

NODE_TABLES = P.TABLES


@dataclass
class LockstepResult:
    """
    Outcome of :func:`run_lockstep`.

    Attributes
    ----------
    samples : int
        Samples closed by the controller (errors received).
    e : ndarray
        Error e_k = r_k - y_k (m) from ``cglp/error``, indexed by the sample
        index k, for k = 0 up to the newest k received: k = 0 .. samples-1 in
        lockstep; in realtime mode NaN where no error arrived for k (the
        samples before the controller's first, and the ones it missed).
    wall_s : float
        Wall time of the loop (stage start to last error), s.
    bag : Path or None
        The recorder's bag directory.
    u : ndarray
        Command u_k (V) from ``cglp/command`` (the command actually sent).
    controller_state : str
        Lifecycle state at the end (``inactive`` after a divergence).
    diagnostics : dict
        Last ``/diagnostics`` status of each node of this run's namespace:
        ``{name: (level, message, values)}``, ``name`` as
        :func:`cglp_ros.nodes.common.status_name` (``'/axis1/controller: control loop'``).
    messages : list
        Every non-OK diagnostic message of this run's nodes seen, in order.
    final_status : dict
        The nodes' own counters when the run ended, read in process (not the
        last ``/diagnostics``, which may be a period old): ``'controller'``
        (its sample loop's :meth:`~cglp_core.runtime.sample_loop.SampleLoop.status`)
        and ``'stage'`` (the stepper's status).
    recording_failed : str
        Why the recorder stopped writing the bag ('' if it did not): the bag
        then ends early, and the controller stopped the loop at 0 V if its
        ``stop_on_recording_failure`` is set.

    """

    samples: int
    e: np.ndarray
    wall_s: float
    bag: Path | None
    u: np.ndarray = field(default_factory=lambda: np.zeros(0))
    controller_state: str = ''
    diagnostics: dict = field(default_factory=dict)
    messages: list = field(default_factory=list)
    final_status: dict = field(default_factory=dict)
    recording_failed: str = ''

    @property
    def samples_per_s(self) -> float:
        return self.samples / self.wall_s if self.wall_s > 0 else math.nan


def _coerce(name: str, value, tables):
    """Value of the type the parameter is declared with (int -> float for doubles)."""
    for table in tables:
        p = P.by_name(table).get(name)
        if p is not None:
            if p.kind == 'double' and isinstance(value, (int, np.integer)) \
                    and not isinstance(value, bool):
                return float(value)
            if p.kind == 'double' and isinstance(value, np.floating):
                return float(value)
            if p.kind == 'int' and isinstance(value, np.integer):
                return int(value)
            return value
    return value


def _split_params(params: dict | None) -> dict[str, dict]:
    """``{'gamma': 0.3, 'stage_sim.preset': 'nominal'}`` -> per-node override dicts."""
    out: dict[str, dict] = {n: {} for n in ('controller', 'stage_sim', 'trajectory',
                                            'recorder', 'monitor', 'identifier')}
    for key, value in (params or {}).items():
        node, sep, name = key.partition('.')
        if sep and node in out:
            tables = [NODE_TABLES.get(node, ())]
            out[node][name] = _coerce(name, value, tables)
        else:
            for n in out:
                out[n][key] = _coerce(key, value, NODE_TABLES.values())
    return out


def experiment_overrides(test: str, duration: float, stage: str, fs: float = 10e3,
                         seed: int = 0, noise_amplitude: float | None = None) -> dict:
    """
    Parameters that make a ROS run the offline ``run_experiment`` of the same config.

    The trajectory gets ``test``/``duration``; the stage the preset and the
    trajectory's first position; the controller the injected noise of the
    precision test (``ExperimentConfig.noise_amplitude``, ``seed``).
    """
    from cglp_core.sim.experiment import experiment_signals, ExperimentConfig
    kw = {'test': test, 'duration': float(duration), 'fs': float(fs), 'seed': int(seed),
          'stage': stage, 'skip_s': 0.0}
    if noise_amplitude is not None:
        kw['noise_amplitude'] = float(noise_amplitude)
    config = ExperimentConfig(**kw)
    r, _u_ff, noise = experiment_signals(config)
    noisy = bool(np.any(np.asarray(noise) != 0.0))
    return {
        'sample_rate_hz': float(fs), 'mode': 'lockstep', 'duration': float(duration),
        'trajectory.test': test, 'stage_sim.preset': stage,
        'stage_sim.initial_position': float(r[0]),
        'controller.noise_amplitude': float(config.noise_amplitude) if noisy else 0.0,
        'controller.noise_seed': int(config.seed),
    }


def check_namespace(namespace: str) -> str:
    """
    Return ``namespace`` as a node namespace ('' or '/axis1'), or raise ParameterError.

    ``'axis1'`` becomes ``'/axis1'``; ``''`` and ``'/'`` are the root namespace.
    """
    if not isinstance(namespace, str):
        raise ParameterError(f'namespace must be a string such as /axis1, got {namespace!r}')
    text = namespace.strip()
    if text in ('', '/'):
        return ''
    if not text.startswith('/'):
        text = '/' + text
    from rclpy.validate_namespace import validate_namespace
    try:
        validate_namespace(text)
    except Exception as exc:  # noqa: BLE001 - rclpy's InvalidNamespaceException
        raise ParameterError(f'namespace {namespace!r} is not a ROS namespace (letters, digits '
                             'and _ in /-separated tokens not starting with a digit, e.g. '
                             f'/axis1): {" ".join(str(exc).split())}') from None
    return text


class _Monitor:
    """Collects cglp/error, cglp/command and /diagnostics in-process (raw, cheap)."""

    def __init__(self, node, fs: float, n: int, collect_u: bool = True):
        from cglp_ros.wire.codec import joint_decoder
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        dec_e, dec_u = joint_decoder((1, 0, 0)), joint_decoder((0, 0, 1))
        self.fs = fs
        self.e = np.full(max(n, 1), np.nan)
        self.u = np.full(max(n, 1), np.nan)
        self.count = 0
        self.last_k = -1
        self.k_max = -1                  # newest index received (realtime may skip some)
        self.t_last = time.monotonic()
        self.diagnostics: dict = {}
        self.messages: list = []
        self.errors: list = []           # every distinct ERROR status (name, message)
        e, u = self.e, self.u

        def on_error(raw):
            sec, nsec, pos, _, _ = dec_e(raw)
            k = sample_of(sec, nsec, fs)
            if 0 <= k < e.size:
                e[k] = pos[0]
            self.count += 1
            self.last_k = k
            if k > self.k_max:
                self.k_max = k
            self.t_last = time.monotonic()

        def on_command(raw):
            sec, nsec, _, _, eff = dec_u(raw)
            k = sample_of(sec, nsec, fs)
            if 0 <= k < u.size:
                u[k] = eff[0]

        # /diagnostics is shared by every axis: keep this namespace's nodes only
        prefix = node.get_namespace().rstrip('/') + '/'

        def on_diag(msg):
            for s in msg.status:
                if not s.name.startswith(prefix) or '/' in s.name[len(prefix):].split(':')[0]:
                    continue
                level = int.from_bytes(s.level, 'little') if isinstance(s.level, bytes) \
                    else int(s.level)
                self.diagnostics[s.name] = (level, s.message,
                                            {kv.key: kv.value for kv in s.values})
                if level and (not self.messages or self.messages[-1] != (s.name, s.message)):
                    self.messages.append((s.name, s.message))
                if level >= 2 and (s.name, s.message) not in self.errors:
                    self.errors.append((s.name, s.message))

        qos = T.data_qos()
        self.subs = [node.create_subscription(JointState, T.ERROR, on_error, qos, raw=True),
                     node.create_subscription(DiagnosticArray, T.DIAGNOSTICS, on_diag, 100)]
        if collect_u:
            self.subs.append(node.create_subscription(JointState, T.COMMAND, on_command, qos,
                                                      raw=True))


class Bringup:
    """
    The four nodes (and an optional in-process monitor) in one context and executor.

    ``overrides`` maps node name to a parameter dict (see :func:`_split_params`);
    ``namespace`` (e.g. ``'/axis1'``; '' = as the context's ``__ns`` says) is
    every node's.
    """

    def __init__(self, context, overrides: dict[str, dict], *, record: bool = True,
                 monitor_samples: int | None = None, executor: str = 'events',
                 collect_u: bool = True, namespace: str = ''):
        from cglp_ros.nodes.common import make_executor
        from cglp_ros.nodes.controller import ControllerNode
        from cglp_ros.nodes.stage import StageNode
        from cglp_ros.nodes.trajectory import TrajectoryNode
        from rclpy.node import Node
        from rclpy.parameter import Parameter

        def plist(d):
            return [Parameter(k, value=v) for k, v in d.items()]

        self.context = context
        self.collect_u = collect_u
        ns = {'namespace': check_namespace(namespace)} if namespace else {}
        self.nodes = []
        self.recorder = None
        self.monitor = None
        try:
            stage_over = dict(overrides.get('stage_sim', {}), autostart=False)
            self.stage = StageNode(context=context, parameter_overrides=plist(stage_over), **ns)
            self.nodes.append(self.stage)
            # The command limits belong to the stage: the controller saturates where the
            # amplifier does, unless its own u_min/u_max (or amplifier_limit) are given.
            ctrl_over = {'amplifier_limit': float(self.stage.get_parameter('saturation').value),
                         **overrides.get('controller', {})}
            self.controller = ControllerNode(context=context,
                                             parameter_overrides=plist(ctrl_over), **ns)
            self.nodes.append(self.controller)
            n_ref_subs = 1 + int(record)
            traj_over = dict(overrides.get('trajectory', {}), wait_for_subscribers=n_ref_subs,
                             start_settle_s=0.0)
            self.trajectory = TrajectoryNode(context=context,
                                             parameter_overrides=plist(traj_over), **ns)
            self.nodes.append(self.trajectory)
            if record:
                from cglp_ros.nodes.recorder import RecorderNode
                self.recorder = RecorderNode(
                    context=context, parameter_overrides=plist(overrides.get('recorder', {})),
                    **ns)
                self.nodes.append(self.recorder)
            if monitor_samples is not None:
                mnode = Node('lockstep_monitor', context=context, **ns)
                self.nodes.append(mnode)
                self.monitor = _Monitor(mnode, self.stage.fs, monitor_samples, collect_u)
            self.executor = make_executor(context, executor)
            for node in self.nodes:
                self.executor.add_node(node)
        except BaseException:
            self.destroy()
            raise

    def expected_matches(self) -> list[tuple[object, int, str]]:
        """List (publisher, matched subscriptions needed, label) for every data topic."""
        rec = int(self.recorder is not None)
        mon = int(self.monitor is not None)
        c = self.controller
        out = [(self.stage.encoder_pub, 1 + rec, T.ENCODER),
               (self.trajectory.reference_pub, 1 + rec, T.REFERENCE)]
        if c.command_pub is not None:
            out += [(c.command_pub, 1 + rec + mon * int(self.collect_u), T.COMMAND),
                    (c.error_pub, rec + mon, T.ERROR)]
        if self.stage.clock_pub is not None:
            out.append((self.stage.clock_pub, 1, T.CLOCK))
        return out

    def wait_matched(self, timeout_s: float = 20.0, stop=None) -> bool:
        """
        Spin until every data topic has its subscriptions (:meth:`expected_matches`).

        Returns True when matched, False when ``stop()`` became true first (a
        signal: the caller returns cleanly).

        Raises
        ------
        TimeoutError
            Not matched within ``timeout_s`` (the message names what is missing).

        """
        deadline = time.monotonic() + timeout_s
        while True:
            missing = [f'{label} ({pub.get_subscription_count()}/{n})'
                       for pub, n, label in self.expected_matches()
                       if pub.get_subscription_count() < n]
            if not missing:
                return True
            if stop is not None and stop():
                return False
            if time.monotonic() > deadline:
                raise TimeoutError('topics not matched in time: ' + ', '.join(missing))
            self.executor.spin_once(timeout_sec=0.01)

    def start(self) -> None:
        """Publish the first preview of the reference, then y_0."""
        self.trajectory.start()
        self.stage.start()

    def spin_until_done(self, timeout_s: float | None = None, idle_s: float = 2.0,
                        stop=None) -> str:
        """
        Spin until the stage finished and the last error arrived, or the loop stopped.

        Returns ``'finished'``, ``'stopped'`` (controller inactive / no progress
        for ``idle_s``), ``'timeout'`` or ``'signal'``.
        """
        from rclpy.task import Future
        done = Future()
        stage, ctrl, mon = self.stage, self.controller, self.monitor
        state = {'k': -1, 't': time.monotonic(), 'why': ''}
        t_start = time.monotonic()

        def check():
            now = time.monotonic()
            if stop is not None and stop():
                state['why'] = 'signal'
            elif stage.finished and (mon is None or mon.last_k >= stage.k - 1
                                     or ctrl.k_done < stage.k - 1):
                state['why'] = 'finished'
            elif timeout_s is not None and now - t_start > timeout_s:
                state['why'] = 'timeout'
            elif stage.k != state['k']:
                state['k'], state['t'] = stage.k, now
            elif now - state['t'] > (0.2 if not ctrl.active else idle_s):
                state['why'] = 'stopped'
            if state['why'] and not done.done():
                done.set_result(state['why'])

        from rclpy.clock import Clock, ClockType
        timer = self.controller.create_timer(0.02, check,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))
        try:
            while not done.done():
                self.executor.spin_until_future_complete(done, timeout_sec=0.5)
                check()
        finally:
            self.controller.destroy_timer(timer)
        # a final status from every node, then drain what is in flight (recorder, monitor)
        for node in (self.stage, self.controller, self.trajectory):
            node.publish_diagnostics()
        deadline = time.monotonic() + 0.3
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
        return done.result()

    def destroy(self) -> None:
        executor = getattr(self, 'executor', None)
        for node in reversed(self.nodes):
            try:
                if hasattr(node, 'close'):
                    node.close()
                if executor is not None:
                    executor.remove_node(node)
                node.destroy_node()
            except Exception:  # noqa: BLE001 - tearing down
                pass
        self.nodes = []
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
            self.executor = None


def run_lockstep(element: str = 'cglp-gfore', gamma: float = 0.5, test: str = 'tracking',
                 duration: float = 2.0, stage: str = 'spyder', bag_path=None,
                 params: dict | None = None, *, seed: int = 0, fs: float = 10e3,
                 noise_amplitude: float | None = None, domain_id: int | None = None,
                 executor: str = 'events', timeout_s: float | None = None,
                 collect_u: bool = True, mode: str = 'lockstep',
                 namespace: str = '') -> LockstepResult:
    """
    One deterministic lockstep run of the four nodes in this process.

    ``mode='realtime'`` runs the same nodes with the stage on its wall-clock
    timer instead (not deterministic; the diagnostics carry the timing).

    The configuration is the offline ``run_experiment``'s for
    ``ExperimentConfig(test, duration, fs, seed, noise_amplitude, stage)``
    (:func:`experiment_overrides`), with the controller designed from
    ``element``/``gamma`` and the parameter defaults.  ``params`` overrides any
    parameter: ``'name'`` for every node that has it, ``'node.name'`` for one
    (``controller``, ``stage_sim``, ``trajectory``, ``recorder``).
    ``bag_path`` records with the recorder node (else no bag).  A fresh rclpy
    context on ``domain_id`` (default ``$ROS_DOMAIN_ID``) is created and shut
    down, so the function can be called repeatedly.  ``namespace`` (e.g.
    ``'/axis1'``) is every node's: the topics become ``/axis1/cglp/...``;
    runs under different namespaces may share one ROS domain at the same time
    (``run_lockstep`` off the main thread installs no signal handlers).

    Raises
    ------
    ParameterError
        ``namespace`` is not a ROS namespace (checked before ROS starts).

    Returns
    -------
    LockstepResult

    """
    import threading

    from cglp_ros.nodes.common import ros_process
    namespace = check_namespace(namespace)
    base = experiment_overrides(test, duration, stage, fs, seed, noise_amplitude)
    base.update({'controller.element': element, 'controller.gamma': float(gamma),
                 'mode': mode})
    if bag_path is not None:
        base['recorder.bag_path'] = str(bag_path)
    base.update(params or {})
    overrides = _split_params(base)
    n = int(round(float(duration) * float(fs)))
    if domain_id is None:
        domain_id = int(os.environ.get('ROS_DOMAIN_ID', '0'))
    # Ctrl-C must stop the run, not vanish inside an executor callback: our handlers
    # only set a flag that the spin loops check (main thread only; Python's rule).
    signals = (signal.SIGINT, signal.SIGTERM) \
        if threading.current_thread() is threading.main_thread() else ()
    with ros_process(None, signals, domain_id=domain_id) as (context, stop):
        return _run_lockstep(context, stop, overrides, n, bag_path, executor, collect_u,
                             timeout_s, namespace)


def _run_lockstep(context, stop, overrides, n, bag_path, executor, collect_u,
                  timeout_s, namespace='') -> LockstepResult:
    """Run :func:`run_lockstep` in an initialised context; a signal: KeyboardInterrupt."""
    bring = None
    try:
        bring = Bringup(context, overrides, record=bag_path is not None, monitor_samples=n,
                        executor=executor, collect_u=collect_u, namespace=namespace)
        if bring.controller.state_label != 'active':
            raise ParameterError(f'controller did not activate: {bring.controller.fault}')
        if not bring.wait_matched(stop=lambda: bool(stop)):
            raise KeyboardInterrupt
        t0 = time.monotonic()
        bring.start()
        if bring.spin_until_done(timeout_s, stop=lambda: bool(stop)) == 'signal':
            raise KeyboardInterrupt      # after the teardown below: the bag is closed
        mon = bring.monitor
        wall = max(mon.t_last - t0, 1e-9) if mon.count else 0.0
        samples = mon.count
        failed = ''
        if bring.recorder is not None:
            bring.recorder.recorder.close()
            failed = bring.recorder.recorder.failed
        # by index up to the newest k: in realtime mode the closed samples need
        # not start at 0 nor be contiguous, so the first `samples` entries would
        # miss them
        n_k = min(max(mon.k_max + 1, samples), mon.e.size)
        return LockstepResult(samples=samples, e=mon.e[:n_k].copy(), wall_s=wall,
                              bag=Path(bag_path) if bag_path is not None else None,
                              u=mon.u[:n_k].copy(),
                              controller_state=bring.controller.state_label,
                              diagnostics=dict(mon.diagnostics), messages=list(mon.messages),
                              final_status=_final_status(bring), recording_failed=failed)
    finally:
        if bring is not None:
            bring.destroy()


@dataclass
class IdentificationRun:
    """
    Outcome of :func:`run_identification`.

    Attributes
    ----------
    bag : Path
        The recorder's bag (``cglp identify --from-bag`` reads it).
    why : str
        How the run ended: ``'finished'``, ``'stopped'`` (no progress) or ``'timeout'``.
    samples : int
        Samples of the identification record.
    identifier_status, stage_status : dict
        The identifier's diagnostics values and the stage stepper's status at the end.
    wall_s : float
        Wall time from the stage's start to the end, s.

    """

    bag: Path
    why: str
    samples: int
    identifier_status: dict
    stage_status: dict
    wall_s: float


def run_identification(stage: str = 'nominal', bag_path=None, *, excitation: str = 'multisine',
                       amplitude: float = 0.0, f_min_hz: float = 1.0, f_max_hz: float = 4000.0,
                       duration: float = 10.0, points: int = 200, seed: int = 0,
                       closed_loop: bool = False, fs: float = 10e3, mode: str = 'lockstep',
                       params: dict | None = None, domain_id: int | None = None,
                       timeout_s: float | None = None, idle_s: float = 5.0) -> IdentificationRun:
    """
    Identify ``stage_sim``'s ``stage`` preset over ROS, recorded by the recorder node.

    One process, one context: ``stage_sim`` (at rest at 0), the ``identifier``
    (its parameters from the arguments, ``amplitude = 0`` automatic), in
    closed loop the ``controller`` with the reference linear PID
    (``element: linear``, limited to the stage's saturation), and the
    ``recorder`` writing ``bag_path``.  The stage runs the identifier's record
    plus two samples.  ``params`` overrides any parameter as for
    :func:`run_lockstep` (``'identifier.name'`` for the identifier).  A plan
    beyond the preset's limits raises the identifier's
    :class:`~cglp_ros.params.ParamError` before anything moves.

    Returns
    -------
    IdentificationRun

    """
    import threading

    from cglp_ros.nodes.common import make_executor, ros_process
    from rclpy.exceptions import ParameterException
    from rclpy.parameter import Parameter
    if bag_path is None:
        raise ParameterError('bag_path: the identification is estimated from its bag; give one')
    base = {'sample_rate_hz': float(fs), 'mode': mode, 'stage_sim.preset': stage,
            'stage_sim.initial_position': 0.0, 'identifier.initial_position': 0.0,
            'identifier.stage_preset': stage, 'identifier.excitation': excitation,
            'identifier.amplitude': float(amplitude), 'identifier.f_min_hz': float(f_min_hz),
            'identifier.f_max_hz': float(f_max_hz), 'identifier.duration': float(duration),
            'identifier.points': int(points), 'identifier.seed': int(seed),
            'identifier.closed_loop': bool(closed_loop), 'controller.element': 'linear',
            'recorder.bag_path': str(bag_path)}
    base.update(params or {})
    over = _split_params(base)
    if domain_id is None:
        domain_id = int(os.environ.get('ROS_DOMAIN_ID', '0'))
    signals = (signal.SIGINT, signal.SIGTERM) \
        if threading.current_thread() is threading.main_thread() else ()

    def plist(d):
        return [Parameter(k, value=v) for k, v in d.items()]

    with ros_process(None, signals, domain_id=domain_id) as (context, stop):
        from cglp_ros.nodes.controller import ControllerNode
        from cglp_ros.nodes.identifier import IdentifierNode
        from cglp_ros.nodes.recorder import RecorderNode
        from cglp_ros.nodes.stage import StageNode
        nodes, executor = [], None
        try:
            need = 2 if closed_loop else 1          # the controller/stage and the recorder
            try:
                ident = IdentifierNode(context=context, parameter_overrides=plist(
                    dict(over['identifier'], wait_for_subscribers=need, start_settle_s=0.0)))
            except ParameterException as exc:   # rclpy's range check: one line, our error
                raise ParameterError(' '.join(str(exc).split())) from None
            nodes.append(ident)
            run_s = (ident.n + 2) / float(fs)
            stage_node = StageNode(context=context, parameter_overrides=plist(
                dict(over['stage_sim'], autostart=False, duration=run_s)))
            nodes.append(stage_node)
            ctrl = None
            if closed_loop:
                ctrl_over = {'amplifier_limit':
                             float(stage_node.get_parameter('saturation').value),
                             **over['controller'], 'duration': run_s}
                ctrl = ControllerNode(context=context, parameter_overrides=plist(ctrl_over))
                nodes.append(ctrl)
                if ctrl.state_label != 'active':
                    raise ParameterError(f'controller did not activate: {ctrl.fault}')
            rec = RecorderNode(context=context, parameter_overrides=plist(over['recorder']))
            nodes.append(rec)
            executor = make_executor(context, 'events')
            for node in nodes:
                executor.add_node(node)
            wanted = [(stage_node.encoder_pub, 2 + int(closed_loop), T.ENCODER),
                      (ident.out_pub, 2, ident.out_pub.topic_name),
                      (ident.diag_pub, 1, T.DIAGNOSTICS)]
            if stage_node.clock_pub is not None:
                wanted.append((stage_node.clock_pub, 1, T.CLOCK))
            if ctrl is not None:
                wanted.append((ctrl.command_pub, 2, T.COMMAND))
            deadline = time.monotonic() + 20.0
            while True:
                missing = [f'{label} ({pub.get_subscription_count()}/{n})'
                           for pub, n, label in wanted if pub.get_subscription_count() < n]
                if not missing:
                    break
                if stop:
                    raise KeyboardInterrupt
                if time.monotonic() > deadline:
                    raise TimeoutError('topics not matched in time: ' + ', '.join(missing))
                executor.spin_once(timeout_sec=0.01)
            t0 = time.monotonic()
            ident.start()
            stage_node.start()
            why, last = '', (-1, t0)
            while not why:
                executor.spin_once(timeout_sec=0.05)
                now = time.monotonic()
                if stop:
                    raise KeyboardInterrupt
                if stage_node.finished and ident.finished:
                    why = 'finished'
                elif timeout_s is not None and now - t0 > timeout_s:
                    why = 'timeout'
                elif stage_node.k != last[0]:
                    last = (stage_node.k, now)
                elif now - last[1] > idle_s:
                    why = 'stopped'
            wall = time.monotonic() - t0
            for node in (ident, stage_node) + ((ctrl,) if ctrl is not None else ()):
                node.publish_diagnostics()
            drain = time.monotonic() + 0.3
            while time.monotonic() < drain:
                executor.spin_once(timeout_sec=0.02)
            rec.recorder.close()
            return IdentificationRun(bag=Path(bag_path), why=why, samples=ident.n,
                                     identifier_status=ident.status_values(),
                                     stage_status=stage_node.stepper.status(), wall_s=wall)
        finally:
            for node in reversed(nodes):
                try:
                    node.close()
                    if executor is not None:
                        executor.remove_node(node)
                    node.destroy_node()
                except Exception:  # noqa: BLE001 - tearing down
                    pass
            if executor is not None:
                executor.shutdown(timeout_sec=1.0)


def _final_status(bring) -> dict:
    """Read the controller's and the stage's counters in process, at the end of a run."""
    loop = bring.controller.loop
    return {'controller': loop.status() if loop is not None else {},
            'stage': bring.stage.stepper.status()}


def quiet_node_logs() -> None:
    """Only warnings and errors from the nodes (a sweep of many runs would drown in info)."""
    import rclpy.logging
    for name in ('recorder', 'controller', 'stage_sim', 'trajectory', 'identifier'):
        rclpy.logging.get_logger(name).set_level(rclpy.logging.LoggingSeverity.WARN)


def read_bag_signal(bag_path, topic: str = T.ERROR, field: str = 'position',
                    fs: float = 10e3) -> tuple[np.ndarray, np.ndarray]:
    """
    ``(k, values)``: sample index and ``field[0]`` of a JointState topic in a recorder bag.

    Reads the recorder's bag (every storage file it lists, or the splits
    ``bag_path/split_NNNN`` of an older recording) through
    :func:`cglp_ros.bag.open_bag`; sorted by stamp.
    """
    from cglp_ros.bag import open_bag
    signal = open_bag(bag_path).signal(topic, f'{field}[0]')
    return signal.samples(fs), signal.values


# --------------------------------------------------------------------------- main

def main(argv=None) -> int:
    argv = list(sys.argv if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog='bringup', formatter_class=argparse.RawDescriptionHelpFormatter,
        description='controller + stage_sim + trajectory + recorder in one process on one '
        'executor; waits for the topics to match, starts the stage, runs until the stage '
        'finished (duration > 0) or SIGINT/SIGTERM.',
        epilog='Parameters: --ros-args --params-file config/cglp.yaml -p NAME:=VALUE (per '
        "node: controller, stage_sim, trajectory, recorder; see each node's --help).")
    parser.add_argument('--no-record', action='store_true', help='run without the recorder')
    parser.add_argument('--executor', choices=('events', 'single'), default='events',
                        help='rclpy executor (default events)')
    parser.add_argument('--timeout', type=float, default=None, metavar='S',
                        help='stop after S wall seconds')
    from cglp_ros.nodes.common import one_line_error, ros_process, strip_ros_args
    args = parser.parse_args(strip_ros_args(argv[1:]))
    # the params files, for each node, before rcl reads them (one line naming file and key)
    from cglp_ros.nodes.params_file import check_nodes_params_files
    try:
        check_nodes_params_files(argv, 'bringup', [
            (name, table) for name, table in P.TABLES.items()
            if name != 'recorder' or not args.no_record])
    except ParameterError as exc:
        return one_line_error('bringup', exc)

    from rclpy.exceptions import ParameterException
    bring = None
    try:
        with ros_process(argv) as (context, stop):
            try:
                try:
                    bring = Bringup(context, {}, record=not args.no_record,
                                    monitor_samples=None, executor=args.executor)
                except (ValueError, TypeError, ParameterException) as exc:
                    return one_line_error('bringup', exc)
                from cglp_ros.nodes.common import warn_if_discovery_open
                import rclpy.logging
                warn_if_discovery_open(rclpy.logging.get_logger('bringup'))
                return _run(bring, args.timeout, stop)
            finally:
                if bring is not None:
                    bring.destroy()
    except ParameterError as exc:        # unparsable --ros-args
        return one_line_error('bringup', exc)


def _run(bring: Bringup, timeout: float | None, stop) -> int:
    """Wait for the topics, start the stage, spin until done: bringup's exit status."""
    log = bring.stage.get_logger()
    try:
        matched = bring.wait_matched(stop=lambda: bool(stop))
    except TimeoutError as exc:
        print(f'bringup: error: {exc}', file=sys.stderr)
        return 1
    if not matched:
        log.info('bringup: stopped by a signal while waiting for the topics')
        return 0
    t0 = time.monotonic()
    bring.start()
    why = bring.spin_until_done(timeout, idle_s=math.inf if bring.stage.n_samples == 0
                                else 2.0, stop=lambda: bool(stop))
    wall = time.monotonic() - t0
    log.info(f'bringup: {why} after {bring.stage.k} samples in {wall:.3f} s '
             f'({bring.stage.k / max(wall, 1e-9):.0f} samples/s)')
    failed = bring.recorder.recorder.failed if bring.recorder is not None else ''
    if failed:
        log.error(f'bringup: recording failed: {failed}; the run was not recorded to the end')
        return 1
    return 0 if why in ('finished', 'signal') else 1


if __name__ == '__main__':
    sys.exit(main())
