"""The lab-PC launch file's per-node overrides win over config/cglp.yaml.

launch_ros cannot run here; this checks the rcl rule the launch file relies
on, with the files launch_ros would pass: the installed parameter file, then
a file keyed by the node's full name (what ``namespace='/'`` produces).
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]


def _read_back(tmp_path, ros_domain_id, override_key):
    rclpy = pytest.importorskip('rclpy')
    extra = tmp_path / 'extra.yaml'
    extra.write_text(yaml.safe_dump({override_key: {'ros__parameters': {
        'wait_for_subscribers': 2, 'duration': 5.0}}}))
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=ros_domain_id,
               args=['--ros-args', '--params-file', str(ROOT / 'config' / 'cglp.yaml'),
                     '--params-file', str(extra)])
    try:
        node = rclpy.create_node('stage_sim', context=context,
                                 automatically_declare_parameters_from_overrides=True)
        values = (node.get_parameter('wait_for_subscribers').value,
                  node.get_parameter('duration').value)
        node.destroy_node()
        return values
    finally:
        rclpy.shutdown(context=context)


def test_full_name_key_overrides_the_params_file(tmp_path, ros_domain_id):
    assert _read_back(tmp_path, ros_domain_id, '/stage_sim') == (2, 5.0)


def test_wildcard_key_would_lose_to_the_params_file(tmp_path, ros_domain_id):
    # Why the launch file sets namespace='/': without it launch_ros writes "/**".
    waits, _ = _read_back(tmp_path, ros_domain_id, '/**')
    assert waits == 1


def test_launch_file_keys_overrides_by_full_name_and_types_duration():
    tree = ast.parse((ROOT / 'launch' / 'cglp_stage.launch.py').read_text())
    node_calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
                  and getattr(n.func, 'id', None) == 'Node']
    assert node_calls
    for call in node_calls:
        kw = {k.arg: k.value for k in call.keywords}
        assert isinstance(kw.get('namespace'), ast.Constant) and kw['namespace'].value == '/'
    assert 'ParameterValue(LaunchConfiguration(\'duration\'), value_type=float)' in \
        (ROOT / 'launch' / 'cglp_stage.launch.py').read_text()


def _launch_module(monkeypatch):
    """The launch file's module with launch/launch_ros stood in (they are not installed here).

    Only the file's own logic runs: which amplifier limit the controller gets.
    """
    import importlib.util
    import sys
    import types
    for name in ('launch', 'launch.actions', 'launch.substitutions', 'launch_ros',
                 'launch_ros.actions', 'launch_ros.parameter_descriptions',
                 'ament_index_python', 'ament_index_python.packages'):
        module = types.ModuleType(name)
        for attr in ('LaunchDescription', 'DeclareLaunchArgument', 'OpaqueFunction',
                     'LaunchConfiguration', 'Node', 'ParameterValue',
                     'get_package_share_directory'):
            setattr(module, attr, lambda *a, **k: (a, k))
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location('cglp_launch',
                                                  ROOT / 'launch' / 'cglp_stage.launch.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize('args, limit', [
    ({'preset': 'spyder'}, 60.0), ({'preset': 'nominal'}, 0.0),
    ({'preset': 'spyder', 'amplifier_limit': '12.5'}, 12.5),
    ({'preset': 'nominal', 'amplifier_limit': ''}, 0.0)])
def test_launch_gives_the_controller_the_stage_amplifier_limit(monkeypatch, args, limit):
    import types
    module = _launch_module(monkeypatch)
    context = types.SimpleNamespace(launch_configurations=args)
    assert module._amplifier_limit(context) == limit
    nodes = module._nodes(context)
    by_name = {k['name']: k for _a, k in nodes}
    assert by_name['controller']['parameters'][2] == {'amplifier_limit': limit}
    assert by_name['stage_sim']['parameters'][2]['preset'] == args['preset']
