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
The lab-PC launch file: its per-node overrides win over config/cglp.yaml, in any namespace.

launch_ros cannot run here; this checks the rcl rule the launch file relies
on, with the files launch_ros would pass: the installed parameter file (keyed
``/**/stage_sim``), then a file keyed by the node's full name (what launch_ros
writes for a node whose name and namespace are both given; launch_ros jazzy,
``Node._create_params_file_from_dict``).  The launch file's own logic runs
with launch/launch_ros stood in by recorders of the actions it builds, under
the names and keywords of the Jazzy sources (``LifecycleNode(*, name,
namespace, **kwargs)``, ``OnProcessExit(*, target_action, on_exit)``,
``EmitEvent(*, event)``, ``Shutdown(*, reason)``).
"""
from __future__ import annotations

import ast
from pathlib import Path

from cglp_ros import params as P
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]


def _read_back(tmp_path, ros_domain_id, override_key, namespace='/'):
    rclpy = pytest.importorskip('rclpy')
    extra = tmp_path / 'extra.yaml'
    extra.write_text(yaml.safe_dump({override_key: {'ros__parameters': {
        'wait_for_subscribers': 2, 'duration': 5.0}}}))
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=ros_domain_id,
               args=['--ros-args', '--params-file', str(ROOT / 'config' / 'cglp.yaml'),
                     '--params-file', str(extra)])
    try:
        node = rclpy.create_node('stage_sim', namespace=namespace, context=context,
                                 automatically_declare_parameters_from_overrides=True)
        values = (node.get_parameter('wait_for_subscribers').value,
                  node.get_parameter('duration').value,
                  node.get_parameter('clock_every').value)
        node.destroy_node()
        return values
    finally:
        rclpy.shutdown(context=context)


@pytest.mark.parametrize('namespace', ['/', '/axis1', '/lab/axis2'])
def test_full_name_key_overrides_the_params_file(tmp_path, ros_domain_id, namespace):
    key = namespace.rstrip('/') + '/stage_sim'
    # the file's /**/stage_sim section reaches the node in every namespace (clock_every
    # is only there), and the full-name key wins over it
    assert _read_back(tmp_path, ros_domain_id, key, namespace) == (2, 5.0, 1)


def test_wildcard_key_would_lose_to_the_params_file(tmp_path, ros_domain_id):
    # Why the launch file names the node and its namespace: without, launch_ros writes "/**".
    waits, _, _ = _read_back(tmp_path, ros_domain_id, '/**', '/axis1')
    assert waits == 1


def test_params_file_keys_reach_namespaced_nodes():
    data = yaml.safe_load((ROOT / 'config' / 'cglp.yaml').read_text())
    assert set(data) == {'/**'} | {f'/**/{node}' for node in P.TABLES}


def test_launch_file_types_duration():
    text = (ROOT / 'launch' / 'cglp_stage.launch.py').read_text()
    assert "ParameterValue(LaunchConfiguration('duration'), value_type=float)" in text
    tree = ast.parse(text)
    declared = {n.args[0].value for n in ast.walk(tree) if isinstance(n, ast.Call)
                and getattr(n.func, 'id', None) == 'DeclareLaunchArgument'}
    assert {'namespace', 'use_sim_time', 'use_emulator', 'duration', 'mode'} <= declared


class _Action:
    """What a stood-in launch class was called with."""

    def __init__(self, kind, *args, **kwargs):
        self.kind, self.args, self.kwargs = kind, args, kwargs


_STOOD_IN = ('LaunchDescription', 'DeclareLaunchArgument', 'OpaqueFunction', 'EmitEvent',
             'RegisterEventHandler', 'OnProcessExit', 'Shutdown', 'LaunchConfiguration',
             'Node', 'LifecycleNode', 'ParameterValue')


def _launch_module(monkeypatch):
    """
    Load the launch file's module with launch/launch_ros stood in (not installed here).

    Only the file's own logic runs: which actions, with which arguments.
    """
    import importlib.util
    import sys
    import types
    for name in ('launch', 'launch.actions', 'launch.substitutions', 'launch.event_handlers',
                 'launch.events', 'launch_ros', 'launch_ros.actions',
                 'launch_ros.parameter_descriptions', 'ament_index_python',
                 'ament_index_python.packages'):
        module = types.ModuleType(name)
        for attr in _STOOD_IN:
            setattr(module, attr, lambda *a, _kind=attr, **k: _Action(_kind, *a, **k))
        module.get_package_share_directory = lambda package: '/share/' + package
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location('cglp_launch',
                                                  ROOT / 'launch' / 'cglp_stage.launch.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _context(**args):
    import types
    base = {'preset': 'spyder', 'mode': 'lockstep', 'duration': '2.0'}
    return types.SimpleNamespace(launch_configurations={**base, **args})


@pytest.mark.parametrize('args, limit', [
    ({'preset': 'spyder'}, 60.0), ({'preset': 'nominal'}, 0.0),
    ({'preset': 'spyder', 'amplifier_limit': '12.5'}, 12.5),
    ({'preset': 'nominal', 'amplifier_limit': ''}, 0.0)])
def test_launch_gives_the_controller_the_stage_amplifier_limit(monkeypatch, args, limit):
    module = _launch_module(monkeypatch)
    context = _context(**args)
    assert module._amplifier_limit(context) == limit
    nodes = [a for a in module._nodes(context) if a.kind in ('Node', 'LifecycleNode')]
    by_name = {a.kwargs['name']: a.kwargs for a in nodes}
    assert by_name['controller']['parameters'][2]['amplifier_limit'] == limit
    assert by_name['stage_sim']['parameters'][2]['preset'] == args['preset']


@pytest.mark.parametrize('namespace, expected', [('', '/'), ('/', '/'), ('/axis1', '/axis1'),
                                                 ('axis2', 'axis2'), ('/lab/axis3', '/lab/axis3')])
def test_launch_namespaces_every_node_and_starts_the_controller_as_lifecycle_node(
        monkeypatch, namespace, expected):
    module = _launch_module(monkeypatch)
    actions = module._nodes(_context(namespace=namespace))
    nodes = {a.kwargs['name']: a for a in actions if a.kind in ('Node', 'LifecycleNode')}
    assert list(nodes) == ['controller', 'stage_sim', 'trajectory', 'recorder']
    # the lifecycle nodes of the package get launch_ros' LifecycleNode
    from cglp_ros.nodes.controller import ControllerNode
    from rclpy.lifecycle import LifecycleNode
    assert issubclass(ControllerNode, LifecycleNode)
    assert {n: a.kind for n, a in nodes.items()} == {
        'controller': 'LifecycleNode', 'stage_sim': 'Node', 'trajectory': 'Node',
        'recorder': 'Node'}
    # name and namespace both given: launch_ros keys the override dicts by the full name
    assert all(a.kwargs['namespace'] == expected for a in nodes.values())


def test_launch_ends_with_the_run_only_when_it_has_a_length(monkeypatch):
    module = _launch_module(monkeypatch)
    actions = module._nodes(_context(duration='1.5'))
    handlers = [a for a in actions if a.kind == 'RegisterEventHandler']
    assert len(handlers) == 1
    on_exit = handlers[0].args[0]
    assert on_exit.kind == 'OnProcessExit'
    controller = next(a for a in actions if a.kind == 'LifecycleNode')
    assert on_exit.kwargs['target_action'] is controller
    (emit,) = on_exit.kwargs['on_exit']
    assert emit.kind == 'EmitEvent' and emit.kwargs['event'].kind == 'Shutdown'
    # the controller is told to exit when the run is finished, so that exit comes
    assert controller.kwargs['parameters'][2]['exit_when_finished'] is True
    unlimited = module._nodes(_context(duration='0'))
    assert not [a for a in unlimited if a.kind == 'RegisterEventHandler']
    controller = next(a for a in unlimited if a.kind == 'LifecycleNode')
    assert controller.kwargs['parameters'][2]['exit_when_finished'] is False


def test_launch_without_the_emulator_and_with_sim_time(monkeypatch):
    module = _launch_module(monkeypatch)
    hardware = module._nodes(_context(use_emulator='false', namespace='/axis1'))
    names = [a.kwargs['name'] for a in hardware if a.kind in ('Node', 'LifecycleNode')]
    assert names == ['controller', 'trajectory', 'recorder']        # no stage_sim
    sim = module._nodes(_context(use_sim_time='true'))
    nodes = {a.kwargs['name']: a.kwargs for a in sim if a.kind in ('Node', 'LifecycleNode')}
    assert all(kw['parameters'][1]['use_sim_time'] is True for kw in nodes.values())
    assert nodes['stage_sim']['parameters'][2]['publish_sim_clock'] is True
    plain = module._nodes(_context())
    stage = next(a for a in plain if a.kwargs.get('name') == 'stage_sim')
    assert stage.kwargs['parameters'][2]['publish_sim_clock'] is False
    assert stage.kwargs['parameters'][1]['use_sim_time'] is False


@pytest.mark.parametrize('args, match', [
    ({'use_sim_time': 'true', 'mode': 'realtime'}, 'use_sim_time:=true needs mode:=lockstep'),
    ({'use_sim_time': 'maybe'}, "use_sim_time:='maybe' must be true or false"),
    ({'use_emulator': '2'}, "use_emulator:='2' must be true or false"),
    ({'namespace': '/axis 1'}, "namespace:='/axis 1' is not a ROS namespace"),
    ({'namespace': '/1axis'}, 'is not a ROS namespace'),
    ({'namespace': '/a//b'}, 'is not a ROS namespace'),
    ({'duration': '-1'}, "duration:='-1' must be a number of seconds >= 0"),
    ({'duration': 'long'}, 'must be a number of seconds'),
    ({'amplifier_limit': 'abc'}, "amplifier_limit:='abc' must be a number of volts"),
    ({'amplifier_limit': '-5'}, "amplifier_limit:='-5' must be a number of volts"),
    ({'preset': 'bogus'}, "launch argument preset:='bogus': preset must be one of")])
def test_launch_refuses_bad_arguments_naming_them(monkeypatch, args, match):
    module = _launch_module(monkeypatch)
    with pytest.raises(ValueError, match=match):
        module._nodes(_context(**args))


def _by_name(actions) -> dict:
    return {a.kwargs['name']: a for a in actions if a.kind in ('Node', 'LifecycleNode')}


def test_launch_gives_the_recorder_its_bag_path(monkeypatch):
    module = _launch_module(monkeypatch)
    for args, expected in (({'bag_path': 'runs/axis1', 'namespace': '/axis1'}, 'runs/axis1'),
                           ({}, '')):                   # '' = the recorder's own default
        recorder = _by_name(module._nodes(_context(**args)))['recorder']
        assert recorder.kwargs['parameters'][2] == {'bag_path': expected}
        # '' is the parameter's default, so an unset bag_path changes nothing
        assert expected or P.by_name(P.RECORDER)['bag_path'].default == ''


@pytest.mark.parametrize('args', [{}, {'identify': 'true'},
                                  {'identify': 'true', 'identify_closed_loop': 'true'}])
def test_launch_gives_each_node_only_its_own_parameters(monkeypatch, args):
    # a name a node does not have is an unknown-parameter warning at its start
    module = _launch_module(monkeypatch)
    for name, action in _by_name(module._nodes(_context(**args))).items():
        known = set(P.by_name(P.TABLES[name])) | {'use_sim_time'}
        for given in action.kwargs['parameters'][1:]:
            assert set(given) <= known, (name, sorted(set(given) - known))


def test_launch_identify_open_loop_runs_the_identifier_without_a_controller(monkeypatch):
    module = _launch_module(monkeypatch)
    actions = module._nodes(_context(identify='true', namespace='/axis1', preset='nominal',
                                     bag_path='runs/frf'))
    nodes = _by_name(actions)
    # no second publisher of cglp/command: the identifier publishes it
    assert list(nodes) == ['stage_sim', 'identifier', 'recorder']
    assert all(a.kind == 'Node' and a.kwargs['namespace'] == '/axis1' for a in nodes.values())
    ident = nodes['identifier'].kwargs['parameters']
    assert ident[0].kind == 'LaunchConfiguration' and ident[0].args == ('params_file',)
    assert 'duration' not in ident[1]      # the record length is its own, from the file
    assert ident[2] == {'closed_loop': False, 'wait_for_subscribers': 1,
                        'stage_preset': 'nominal', 'amplifier_limit': 0.0,
                        'exit_when_finished': True, 'initial_position': 0.0}
    assert set(ident[2]) <= set(P.by_name(P.IDENTIFIER))
    # as run_identification: the encoder reaches the identifier and the recorder
    stage = nodes['stage_sim'].kwargs['parameters']
    assert stage[1]['duration'] == 0.0 and stage[2]['wait_for_subscribers'] == 2
    assert stage[2]['initial_position'] == 0.0
    assert nodes['recorder'].kwargs['parameters'][2] == {'bag_path': 'runs/frf'}
    # the recorder's default topics hold what cglp identify --from-bag reads
    from cglp_ros.wire import topics as T
    assert {T.COMMAND, T.ENCODER, T.REFERENCE, T.DIAGNOSTICS} <= set(
        P.by_name(P.RECORDER)['topics'].default)
    # the identifier's exit ends the launch
    (handler,) = [a for a in actions if a.kind == 'RegisterEventHandler']
    on_exit = handler.args[0]
    assert on_exit.kind == 'OnProcessExit' and on_exit.kwargs['target_action'] is \
        nodes['identifier']
    (emit,) = on_exit.kwargs['on_exit']
    assert emit.kind == 'EmitEvent' and emit.kwargs['event'].kind == 'Shutdown'


def test_launch_identify_closed_loop_runs_the_linear_controller(monkeypatch):
    module = _launch_module(monkeypatch)
    actions = module._nodes(_context(identify='true', identify_closed_loop='true'))
    nodes = _by_name(actions)
    assert list(nodes) == ['controller', 'stage_sim', 'identifier', 'recorder']
    controller = nodes['controller'].kwargs['parameters']
    assert nodes['controller'].kind == 'LifecycleNode'
    assert controller[2] == {'amplifier_limit': 60.0, 'exit_when_finished': False,
                             'element': 'linear'}
    assert controller[1]['duration'] == 0.0    # regulates until the identifier's exit
    ident = nodes['identifier'].kwargs['parameters'][2]
    assert ident['closed_loop'] is True and ident['wait_for_subscribers'] == 2
    assert ident['stage_preset'] == 'spyder' and ident['amplifier_limit'] == 60.0
    # the encoder reaches the identifier, the controller and the recorder
    assert nodes['stage_sim'].kwargs['parameters'][2]['wait_for_subscribers'] == 3
    (handler,) = [a for a in actions if a.kind == 'RegisterEventHandler']
    assert handler.args[0].kwargs['target_action'] is nodes['identifier']


@pytest.mark.parametrize('args, match', [
    ({'identify': 'maybe'}, "identify:='maybe' must be true or false"),
    ({'identify': 'true', 'identify_closed_loop': 'sometimes'},
     "identify_closed_loop:='sometimes' must be true or false")])
def test_launch_refuses_bad_identify_arguments_naming_them(monkeypatch, args, match):
    module = _launch_module(monkeypatch)
    with pytest.raises(ValueError, match=match):
        module._nodes(_context(**args))


def test_launch_file_declares_the_identify_arguments():
    tree = ast.parse((ROOT / 'launch' / 'cglp_stage.launch.py').read_text())
    declared = {n.args[0].value for n in ast.walk(tree) if isinstance(n, ast.Call)
                and getattr(n.func, 'id', None) == 'DeclareLaunchArgument'}
    assert {'bag_path', 'identify', 'identify_closed_loop'} <= declared


def test_launched_identification_ends_with_its_record_and_is_the_offline_one(
        monkeypatch, ros_domain_id, tmp_path, capsys):
    """
    The processes ``identify:=true namespace:=/axis1 preset:=nominal`` starts, as the launch would.

    Each node runs as ``python -m`` with the launch's parameter file (the
    installed one with a short record) and a second file keyed by its full name
    holding what the launch file sets.  The identifier exits by itself (what the
    OnProcessExit turns into a Shutdown, whose SIGINT closes the bag), and
    ``cglp identify --from-bag`` on the bag is the offline identification.
    """
    import os
    import signal
    import subprocess
    import sys
    import time

    from cglp_ros.cli import main
    from cglp_ros.lab.identify import identify
    from cglp_ros.lab.identify_ros import identify_from_bag
    from cglp_ros.nodes.common import stop_processes
    import numpy as np
    from stage_sim.physics import make_stage

    pytest.importorskip('rclpy')
    namespace, bag = '/axis1', tmp_path / 'bag'
    params = yaml.safe_load((ROOT / 'config' / 'cglp.yaml').read_text())
    record = {'amplitude': 1.0, 'f_min_hz': 20.0, 'duration': 0.7}     # 7000 samples
    params[P.NODE_KEY_PREFIX + 'identifier']['ros__parameters'].update(record)
    params_file = tmp_path / 'params.yaml'
    params_file.write_text(yaml.safe_dump(params))
    module = _launch_module(monkeypatch)
    actions = module._nodes(_context(identify='true', namespace=namespace, preset='nominal',
                                     bag_path=str(bag)))
    nodes = _by_name(actions)
    assert list(nodes) == ['stage_sim', 'identifier', 'recorder']
    log = open(tmp_path / 'nodes.log', 'w')
    procs = {}
    try:
        for name in ('recorder', 'identifier', 'stage_sim'):
            _file, launch_values, extra = nodes[name].kwargs['parameters']
            values = {k: v for k, v in launch_values.items() if k != 'duration'}
            values['mode'] = 'lockstep'                        # LaunchConfiguration('mode')
            if 'duration' in launch_values:
                values['duration'] = float(launch_values['duration'])
            own = tmp_path / f'{name}.yaml'
            own.write_text(yaml.safe_dump({f'{namespace}/{name}': {
                'ros__parameters': {**values, **extra}}}))
            module_name = 'stage' if name == 'stage_sim' else name
            procs[name] = subprocess.Popen(
                [sys.executable, '-m', f'cglp_ros.nodes.{module_name}', '--ros-args', '-r',
                 f'__ns:={namespace}', '--params-file', str(params_file), '--params-file',
                 str(own)], cwd=ROOT, env=dict(os.environ), stdout=log,
                stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 180
        while procs['identifier'].poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        text = (tmp_path / 'nodes.log').read_text()
        assert procs['identifier'].poll() == 0, text[-3000:]            # by itself, cleanly
        assert 'exit_when_finished' in text
        assert procs['stage_sim'].poll() is None and procs['recorder'].poll() is None
        procs['recorder'].send_signal(signal.SIGINT)       # the launch's Shutdown
        assert procs['recorder'].wait(timeout=60) == 0, text[-3000:]
    finally:
        stop_processes(list(procs.values()))
        log.close()
    capsys.readouterr()
    assert main(['identify', '--from-bag', str(bag), '--json']) == 0, capsys.readouterr().err
    frf = identify_from_bag(bag)
    offline = identify(make_stage('nominal', 10e3), 'multisine', amplitude=1.0,
                       w_min=2 * np.pi * 20.0, duration=0.7)
    np.testing.assert_array_equal(frf.omega, offline.omega)
    # the stage node steps the offline stage model with the plan's samples in lockstep,
    # and the bag stores them as exact doubles: estimate_record runs on the same samples
    # as offline, on this machine in this run: the same bits
    np.testing.assert_array_equal(frf.response, offline.response)
    np.testing.assert_array_equal(frf.coherence, offline.coherence)


@pytest.mark.parametrize('env, arg, expected', [
    (None, '', 'LOCALHOST'), ('SUBNET', '', 'SUBNET'), (None, 'subnet', 'SUBNET'),
    ('SUBNET', 'LOCALHOST', 'LOCALHOST')])
def test_launch_keeps_discovery_on_this_machine_unless_asked(monkeypatch, env, arg, expected):
    """Every node gets LOCALHOST, unless the environment or discovery_range says otherwise."""
    module = _launch_module(monkeypatch)
    if env is None:
        monkeypatch.delenv('ROS_AUTOMATIC_DISCOVERY_RANGE', raising=False)
    else:
        monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', env)
    nodes = [a for a in module._nodes(_context(discovery_range=arg))
             if a.kind in ('Node', 'LifecycleNode')]
    assert len(nodes) == 4 and all(
        a.kwargs['additional_env'] == {'ROS_AUTOMATIC_DISCOVERY_RANGE': expected} for a in nodes)
    with pytest.raises(ValueError, match='discovery_range'):
        module._nodes(_context(discovery_range='everywhere'))
