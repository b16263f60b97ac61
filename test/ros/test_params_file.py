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
A malformed ``--params-file``: one line naming the file and the key, exit 2.

The node entry points run in subprocesses as a user starts them.  Which
node keys apply to which node is checked against rclpy itself (the
parameters it hands a node created with that file), so the pre-check reads
files as rcl does.
"""
from __future__ import annotations

from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.timeout(180)
ROOT = Path(__file__).resolve().parents[2]


def _run_controller(path: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'cglp_ros.nodes.controller', '--ros-args',
                           '--params-file', str(path), *extra], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)


BAD = {
    # name: (file text, what the one line must contain besides the file)
    'broken_yaml': ('controller:\n  ros__parameters:\n    gamma: [0.2,\n',
                    'malformed YAML at line 4'),
    'tab_indent': ('controller:\n\tros__parameters:\n', 'malformed YAML at line 2'),
    'wrong_type': ('controller:\n  ros__parameters:\n    gamma: "abc"\n',
                   "controller: gamma: 'abc' is not a number in (-1, 1]"),
    'int_for_double': ('controller:\n  ros__parameters:\n    wc_hz: 150\n',
                       'controller: wc_hz: 150 is an integer and wc_hz a double: write 150.0'),
    'list_for_string': ('controller:\n  ros__parameters:\n    element: [ri, linear]\n',
                        'controller: element:'),
    'out_of_range': ('/**/controller:\n  ros__parameters:\n    sample_rate_hz: 0.5\n',
                     '/**/controller: sample_rate_hz: 0.5 is out of range [1, 1e+06] Hz'),
    'not_a_choice': ('/**:\n  ros__parameters:\n    mode: "fast"\n',
                     "/**: mode: 'fast' is not one of lockstep, realtime"),
    'value_before_ros__parameters': ('controller:\n  gamma: 0.3\n',
                                     'controller: gamma: 0.3 is not under ros__parameters'),
    'ros__parameters_not_a_mapping': ('controller:\n  ros__parameters: 3\n',
                                      'controller: ros__parameters must be a mapping'),
    'bad_node_key': ('/**/ctrl*:\n  ros__parameters:\n    gamma: 0.3\n',
                     "node key '/**/ctrl*'"),
    'mixed_list': ('controller:\n  ros__parameters:\n    x: [1, "a"]\n',
                   'controller: x: the values of a list must all have one type'),
    'no_value': ('controller:\n  ros__parameters:\n    gamma:\n', 'controller: gamma: no value'),
}


#: Run as a user starts the node (a subprocess); the others through the same main() in-process.
IN_SUBPROCESS = ('broken_yaml', 'wrong_type', 'value_before_ros__parameters', 'out_of_range')


@pytest.mark.parametrize('case', sorted(BAD))
def test_a_malformed_params_file_is_one_line_naming_file_and_key(tmp_path, ros_domain_id, case,
                                                                 capfd):
    text, expected = BAD[case]
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    if case in IN_SUBPROCESS:
        out = _run_controller(path)
        returncode, stderr = out.returncode, out.stderr
    else:
        from cglp_ros.nodes.controller import main
        returncode = main(['controller', '--ros-args', '--params-file', str(path)])
        stderr = capfd.readouterr().err
    assert returncode == 2, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr                         # no rcl log line, no traceback
    assert lines[0].startswith(f'controller: error: params file {path}: '), lines[0]
    assert expected in lines[0], lines[0]


def test_the_recorder_checks_its_params_file_too(tmp_path, ros_domain_id, capfd):
    from cglp_ros.nodes.recorder import main
    path = tmp_path / 'bad.yaml'
    path.write_text('/**/recorder:\n  ros__parameters:\n    max_bag_duration: -1.0\n')
    returncode = main(['recorder', '--ros-args', '--params-file', str(path)])
    lines = capfd.readouterr().err.strip().splitlines()
    assert returncode == 2 and len(lines) == 1, lines
    assert lines[0].startswith(f'recorder: error: params file {path}: /**/recorder: '
                               'max_bag_duration: -1'), lines[0]
    assert not (tmp_path / 'bag').exists()


def test_unknown_parameters_are_one_warning_and_the_rest_applies(tmp_path, ros_domain_id):
    path = tmp_path / 'unknown.yaml'
    path.write_text('controller:\n  ros__parameters:\n    gama: 0.1\n    gamma: 0.3\n'
                    '    wc: 150.0\n    diagnostics_period_s: 3600.0\n'
                    '/**:\n  ros__parameters:\n    preset: "nominal"\n'     # the stage's: shared
                    'stage_sim:\n  ros__parameters:\n    bogus: 1\n')     # another node's entry
    proc = subprocess.Popen([sys.executable, '-m', 'cglp_ros.nodes.controller', '--ros-args',
                             '--params-file', str(path)], cwd=ROOT, stderr=subprocess.PIPE,
                            text=True)
    lines = []
    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            line = proc.stderr.readline()
            if not line:
                break
            lines.append(line.rstrip('\n'))
            if 'configured:' in line:
                break
    finally:
        proc.send_signal(signal.SIGINT)
        rest = proc.communicate(timeout=60)[1]
    warnings = [line for line in lines if 'warning' in line]
    assert warnings == [f'controller: warning: params file {path}: ignoring parameter(s) '
                        'gama, wc: not parameters of /controller'], lines
    assert any('configured: RuntimeController(cglp-gfore, gamma=0.3' in line
               for line in lines), lines + [rest]
    assert proc.returncode == 0, rest


def test_the_shipped_params_file_passes_for_every_node():
    from cglp_ros import params as P
    from cglp_ros.nodes.params_file import check_params_files, shared_names
    from cglp_ros.nodes.rt_controller import RT_PARAMS
    argv = ['x', '--ros-args', '--params-file', str(ROOT / 'config' / 'cglp.yaml')]
    for name, table in dict(P.TABLES, rt_controller=RT_PARAMS).items():
        assert check_params_files(argv, name, table, shared_names()) == [], name


def test_another_nodes_bad_value_is_its_own_business(tmp_path):
    from cglp_ros import params as P
    from cglp_ros.nodes.params_file import check_params_files, ParamsFileError
    path = tmp_path / 'p.yaml'
    path.write_text('stage_sim:\n  ros__parameters:\n    preset: 3\n'
                    '/ns/controller:\n  ros__parameters:\n    gamma: 7.0\n')
    argv = ['controller', '--ros-args', '--params-file', str(path)]
    assert check_params_files(argv, 'controller', P.CONTROLLER) == []
    # ... until the node is in /ns: then /ns/controller is its entry
    with pytest.raises(ParamsFileError, match=r'/ns/controller: gamma: 7 is out of range'):
        check_params_files(argv + ['-r', '__ns:=/ns'], 'controller', P.CONTROLLER)
    with pytest.raises(ParamsFileError, match=r'stage_sim: preset: 3 is not a string'):
        check_params_files(argv, 'stage_sim', P.STAGE)


KEYS = ['controller', '/controller', '/**', '/**/controller', '/*/controller', '/ns/controller',
        'ns/controller', '/*', '/ns/*', '/**/*', '/**/ns/controller', '/a/**/controller']


@pytest.mark.parametrize('namespace', ['/', '/ns', '/a/b', '/a/ns'])
def test_node_keys_match_as_rclpy_matches_them(tmp_path, ros_domain_id, namespace):
    rclpy = pytest.importorskip('rclpy')
    from cglp_ros.nodes.params_file import key_matches
    import yaml
    fqn = namespace.rstrip('/') + '/controller'
    path = tmp_path / 'keys.yaml'
    path.write_text(yaml.safe_dump({key: {'ros__parameters': {f'p{i}': i}}
                                    for i, key in enumerate(KEYS)}))
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=ros_domain_id,
               args=['--ros-args', '--params-file', str(path)])
    try:
        node = rclpy.create_node('controller', namespace=namespace, context=context,
                                 automatically_declare_parameters_from_overrides=True)
        applied = {key for i, key in enumerate(KEYS) if node.has_parameter(f'p{i}')}
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    assert {key for key in KEYS if key_matches(key, fqn)} == applied


def test_bringup_checks_the_params_file_for_each_of_its_nodes(tmp_path, capfd):
    from cglp_ros.bringup import main
    path = tmp_path / 'p.yaml'
    path.write_text('/**/stage_sim:\n  ros__parameters:\n    clock_every: 0\n')
    assert main(['bringup', '--ros-args', '--params-file', str(path)]) == 2
    lines = capfd.readouterr().err.strip().splitlines()
    assert lines == [f'bringup: error: params file {path}: /**/stage_sim: clock_every: 0 is '
                     'out of range [1, 100000] samples'], lines
