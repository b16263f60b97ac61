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
Namespaces separate axes: two lockstep bringups at once, each on its own topics.

``/axis1`` and ``/axis2`` run in one ROS domain at the same time with
different gammas.  Each run must be the offline simulation of its own gamma,
bit for bit, with exactly its own samples: had the topics been shared, each
controller would see the other stage's encoder and each monitor/recorder twice
the samples (and the two e_RMS would not be the two offline ones).
"""
from __future__ import annotations

from pathlib import Path
import threading
import time

from cglp_core.design import design_from_params
from cglp_core.sim.experiment import ExperimentConfig
from cglp_ros.bringup import read_bag_signal, run_lockstep
from cglp_ros.lab.experiments import run_experiment
import numpy as np
import pytest

pytest.importorskip('rclpy')

pytestmark = pytest.mark.timeout(300)
ROOT = Path(__file__).resolve().parents[2]

ELEMENT, TEST, STAGE, DURATION = 'cglp-gfore', 'tracking', 'spyder', 0.3
AXES = {'/axis1': 0.3, '/axis2': 0.7}


def _rms(e) -> float:
    return float(np.sqrt(np.mean(np.square(e))))


def _run_axes_at_once(domain_id, tmp_path) -> dict:
    """Run one lockstep bringup per axis, each in its own thread, all at once."""
    results, errors = {}, {}
    start = threading.Barrier(len(AXES))

    def run(namespace, gamma):
        try:
            start.wait()
            t0 = time.monotonic()
            res = run_lockstep(ELEMENT, gamma, TEST, DURATION, stage=STAGE,
                               bag_path=tmp_path / namespace.strip('/'), domain_id=domain_id,
                               namespace=namespace, timeout_s=240.0)
            results[namespace] = (res, t0, time.monotonic())
        except BaseException as exc:  # noqa: BLE001 - reported by the test thread
            errors[namespace] = exc

    threads = [threading.Thread(target=run, args=item) for item in AXES.items()]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    return results


def test_two_axes_at_once_each_get_exactly_their_own_run(ros_domain_id, tmp_path):
    from cglp_ros.bag import analyze_bag, open_bag
    n = int(round(DURATION * 10e3))
    results = _run_axes_at_once(ros_domain_id, tmp_path)
    # at the same time: each run started before the other ended
    assert max(t0 for _, t0, _ in results.values()) < min(t1 for _, _, t1 in results.values())
    offline = {ns: run_experiment(design_from_params(ELEMENT, gamma),
                                  ExperimentConfig(test=TEST, duration=DURATION, stage=STAGE))
               for ns, gamma in AXES.items()}
    # the two gammas give different errors, so a mix-up could not pass unnoticed
    assert abs(_rms(offline['/axis1'].e) - _rms(offline['/axis2'].e)) > \
        0.01 * _rms(offline['/axis1'].e)
    for ns, (res, t0, t1) in results.items():
        ref = offline[ns]
        other = next(o for o in AXES if o != ns)
        assert ref.samples == n and res.samples == n, (ns, res.samples)   # no duplicates
        assert res.controller_state == 'active'
        np.testing.assert_array_equal(res.e, ref.e)         # the same operations: bit for bit
        np.testing.assert_array_equal(res.u, ref.u)
        assert all(name.startswith(ns + '/') for name in res.diagnostics), res.diagnostics
        assert res.diagnostics[f'{ns}/controller: control loop'][2]['gamma'] == \
            f'{AXES[ns]:g}'
        # the recorder of the axis: its own fully qualified topics, each sample once
        bag = tmp_path / ns.strip('/')
        topics = open_bag(bag).topics()
        assert f'{ns}/cglp/error' in topics and not any(t.startswith(other) for t in topics)
        k, e_bag = read_bag_signal(bag)                     # relative default, found by suffix
        np.testing.assert_array_equal(k, np.arange(n))
        np.testing.assert_array_equal(e_bag, ref.e)
        a = analyze_bag(bag)
        assert a.topics_used == [f'{ns}/cglp/error'] and a.samples == n
        assert a.duplicates == 0 and a.missing_samples == 0
        assert a.e_rms_nm == pytest.approx(_rms(ref.e) * 1e9, rel=1e-9)
        # /diagnostics is shared; the analysis counts this axis's nodes only
        names = {entry['name'] for entry in a.diagnostics['entries']}
        assert names and all(name.startswith(ns + '/') for name in names), names
        # ... and the axis's recorder kept its own namespace's statuses only
        recorded = _recorded_status_names(bag)
        assert recorded and all(name.startswith(ns + '/') for name in recorded), recorded
        print(f'{ns}: gamma {AXES[ns]:g}, e_RMS {a.e_rms_nm:.4f} nm (offline '
              f'{_rms(ref.e) * 1e9:.4f} nm), {res.samples} samples, loop {res.wall_s:.2f} s, '
              f'run_lockstep {t1 - t0:.2f} s wall')


def _recorded_status_names(bag) -> set[str]:
    """Return the status names of every /diagnostics message in the bag (rosbags reads it)."""
    from cglp_ros.bag.msgtypes import jazzy_typestore
    from rosbags.rosbag2 import Reader
    store = jazzy_typestore()
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == '/diagnostics']
        return {st.name for c, _, raw in reader.messages(connections=conns)
                for st in store.deserialize_cdr(raw, c.msgtype).status}


def test_a_bad_namespace_is_one_clear_error_before_ros_starts():
    from cglp_core.errors import ParameterError
    for bad in ('/axis 1', '/1axis', 'a//b', 7):
        with pytest.raises(ParameterError, match='namespace'):
            run_lockstep(ELEMENT, 0.5, TEST, 0.01, namespace=bad)


def _launch_overrides(monkeypatch, namespace, duration):
    """Return the launch file's per-node parameters, as the files launch_ros would write."""
    import importlib.util
    # the launch test's stand-ins for launch/launch_ros (loaded from its file)
    spec = importlib.util.spec_from_file_location('launch_test',
                                                  ROOT / 'test' / 'ros' / 'test_launch_params.py')
    launch_test = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(launch_test)
    module = launch_test._launch_module(monkeypatch)
    actions = module._nodes(launch_test._context(namespace=namespace, duration=str(duration)))
    out = {}
    for action in actions:
        if action.kind in ('Node', 'LifecycleNode'):
            _file, _launch_values, extra = action.kwargs['parameters']
            name = action.kwargs['name']
            key = f'{action.kwargs["namespace"].rstrip("/")}/{name}'    # the full node name
            out[name] = {key: {'ros__parameters': {
                'mode': 'lockstep', 'duration': float(duration), 'use_sim_time': False,
                **extra}}}
    return out


def test_launched_processes_of_an_axis_end_with_the_run(monkeypatch, ros_context, tmp_path):
    """
    The processes a launch under /axis1 starts, with its parameters: the controller exits.

    Each node runs as ``python -m`` with the installed-style parameter file and a
    second file keyed by its full name holding what the launch file sets
    (launch_ros writes exactly that for a node with a name and a namespace).
    Its exit is what the launch file's OnProcessExit turns into a Shutdown.
    """
    import os
    import subprocess
    import sys

    from cglp_ros.bringup import _Monitor
    from cglp_ros.nodes.common import make_executor, stop_processes
    from cglp_ros.wire import topics as T
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    import yaml

    namespace, duration, n = '/axis1', 0.2, 2000
    overrides = _launch_overrides(monkeypatch, namespace, duration)
    # the monitor must be matched by the controller before the first sample (loaded VM)
    overrides['stage_sim'][f'{namespace}/stage_sim']['ros__parameters']['start_settle_s'] = 2.0
    modules = {'controller': 'cglp_ros.nodes.controller', 'stage_sim': 'cglp_ros.nodes.stage',
               'trajectory': 'cglp_ros.nodes.trajectory'}
    node = Node('launch_test_monitor', namespace=namespace, context=ros_context)
    mon = _Monitor(node, 1e4, n, collect_u=True)
    # stands in for the recorder the launch also starts (stage and trajectory wait for 2),
    # and, as it does, reports its progress to the stage the launch paces by it
    from rosgraph_msgs.msg import Clock
    progress = node.create_publisher(Clock, T.RECORDER_PROGRESS, T.progress_qos())
    node.create_subscription(JointState, T.ENCODER,
                             lambda m: progress.publish(Clock(clock=m.header.stamp)),
                             T.data_qos())
    node.create_subscription(JointState, T.REFERENCE, lambda m: None, T.data_qos())
    executor = make_executor(ros_context)
    executor.add_node(node)
    log = open(tmp_path / 'nodes.log', 'w')
    procs = {}

    def start(name):
        extra = tmp_path / f'{name}.yaml'
        extra.write_text(yaml.safe_dump(overrides[name]))
        procs[name] = subprocess.Popen(
            [sys.executable, '-m', modules[name], '--ros-args', '-r', f'__ns:={namespace}',
             '--params-file', str(ROOT / 'config' / 'cglp.yaml'), '--params-file',
             str(extra)], cwd=ROOT, env=dict(os.environ), stdout=log,
            stderr=subprocess.STDOUT)

    def controller_reaches_the_monitor() -> bool:
        # the controller's own view of its outputs' subscriptions (its
        # diagnostics): seeing its publishers from here is one-sided, and a first
        # error published before the controller has matched this monitor is lost
        values = mon.diagnostics.get(f'{namespace}/controller: control loop', (0, '', {}))[2]
        return min(int(values.get('error_subscribers', 0)),
                   int(values.get('command_subscribers', 0))) >= 1

    try:
        start('controller')
        start('trajectory')
        deadline = time.monotonic() + 120
        while not controller_reaches_the_monitor() and time.monotonic() < deadline:
            assert procs['controller'].poll() is None, (tmp_path / 'nodes.log').read_text()
            executor.spin_once(timeout_sec=0.1)
        assert controller_reaches_the_monitor(), (tmp_path / 'nodes.log').read_text()[-3000:]
        start('stage_sim')
        deadline = time.monotonic() + 180
        while procs['controller'].poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        text = (tmp_path / 'nodes.log').read_text()
        assert procs['controller'].poll() == 0, text[-3000:]            # by itself, cleanly
        assert 'exit_when_finished' in text
        assert procs['stage_sim'].poll() is None and procs['trajectory'].poll() is None
        assert mon.count == n, text[-3000:]
        # a nominal start, even on a loaded machine, is no error: no stall check
        # fires before the first sample was exchanged (the flake hunt runs this
        # beside 2 busy processes)
        assert '[ERROR]' not in text, text[-3000:]
        assert mon.errors == [], mon.errors
    finally:
        stop_processes(list(procs.values()))
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        log.close()
    ref = run_experiment(design_from_params('cglp-gfore', 0.5),
                         ExperimentConfig(test='tracking', duration=duration, stage='spyder'))
    np.testing.assert_array_equal(mon.e, ref.e)             # the same operations: bit for bit
