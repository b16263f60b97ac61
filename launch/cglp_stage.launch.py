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
Lab PC: controller, stage_sim, trajectory and recorder as separate processes.

    ros2 launch cglp_ros cglp_stage.launch.py                      # lockstep emulation
    ros2 launch cglp_ros cglp_stage.launch.py mode:=realtime params_file:=/path/my.yaml
    ros2 launch cglp_ros cglp_stage.launch.py namespace:=/axis1 &  # two axes, one graph
    ros2 launch cglp_ros cglp_stage.launch.py namespace:=/axis2 params_file:=axis2.yaml

Arguments: ``params_file``, ``mode``, ``duration``, ``preset``,
``amplifier_limit`` (below), ``namespace`` (default the root: every node and
so every cglp topic under it, ``/axis1/cglp/encoder``; one namespace per
axis), ``use_sim_time`` (default false; lockstep only: the stage then also
publishes the absolute ``/clock`` and every node follows it -- one axis per
ROS graph may do so) and ``use_emulator`` (default true; false: no
``stage_sim`` node, a hardware driver publishes ``cglp/encoder`` and
``cglp/clock`` and subscribes to ``cglp/command`` in the same namespace, see
cglp_ros.wire.topics).

Every node reads the same parameter file (default: the installed
config/cglp.yaml, keyed ``/**/controller`` etc. so it reaches namespaced
nodes); ``mode``, ``duration`` and ``use_sim_time`` are applied to all nodes
on top.  The controller is a lifecycle node (launch_ros ``LifecycleNode``;
it configures and activates itself, ``autostart``).  With ``duration`` > 0 the
launch ends with the run: the controller exits once the run is finished
(``exit_when_finished``) and that exit shuts the launch down (the recorder
closes its bag on the SIGINT).  The command limits belong to the stage:
``preset`` (default spyder) selects the emulator preset and the controller's
``amplifier_limit`` is that preset's amplifier limit (60 V for spyder, none
for nominal) unless ``amplifier_limit:=V`` says otherwise (give it when the
params file or a real stage has another amplifier; 0 = none).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node
from launch_ros.parameter_descriptions import ParameterValue

#: The nodes, in start order; the lifecycle ones get launch_ros' LifecycleNode action.
NODES = ('controller', 'stage_sim', 'trajectory', 'recorder')
LIFECYCLE_NODES = ('controller',)
_TRUE, _FALSE = ('true', '1', 'yes', 'on'), ('false', '0', 'no', 'off')


def _amplifier_limit(context) -> float:
    """Return the controller's amplifier_limit: the launch argument, else the preset's."""
    from stage_sim.presets import amplifier_limit
    given = context.launch_configurations.get('amplifier_limit', '')
    if given != '':
        return float(given)
    limit = amplifier_limit(context.launch_configurations['preset'])
    return 0.0 if limit == float('inf') else limit   # the parameter's 0 means none


def _flag(context, name: str, default: str) -> bool:
    """Read the boolean launch argument ``name`` (true/false), or raise naming it."""
    text = str(context.launch_configurations.get(name, default)).strip().lower()
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    raise ValueError(f'launch argument {name}:={text!r} must be true or false')


def _namespace(context) -> str:
    """
    Return the nodes' namespace: the argument, '/' for the root, or raise naming it.

    A relative one (``axis1``) stays relative, so an enclosing PushRosNamespace
    prefixes it, as launch_ros does.
    """
    text = str(context.launch_configurations.get('namespace', '')).strip()
    if text in ('', '/'):
        return '/'
    tokens = text.strip('/').split('/')
    if not all(t and (t[0].isalpha() or t[0] == '_') and t.replace('_', 'a').isalnum()
               for t in tokens) or '//' in text or text.endswith('/'):
        raise ValueError(f'launch argument namespace:={text!r} is not a ROS namespace (tokens '
                         'of letters, digits and _ not starting with a digit, e.g. /axis1)')
    return text


def _duration(context) -> float:
    text = str(context.launch_configurations.get('duration', '2.0'))
    try:
        value = float(text)
    except ValueError:
        value = float('nan')
    if not value >= 0.0:
        raise ValueError(f'launch argument duration:={text!r} must be a number of seconds >= 0 '
                         '(0 = run until stopped)')
    return value


def _nodes(context):
    params_file = LaunchConfiguration('params_file')
    mode = context.launch_configurations.get('mode', 'lockstep')
    namespace = _namespace(context)
    use_sim_time = _flag(context, 'use_sim_time', 'false')
    use_emulator = _flag(context, 'use_emulator', 'true')
    duration = _duration(context)
    if use_sim_time and mode != 'lockstep':
        raise ValueError('launch argument use_sim_time:=true needs mode:=lockstep (realtime '
                         'runs on wall time; nobody publishes /clock)')
    # ParameterValue(float): "duration:=5" would otherwise arrive as an integer and
    # the double parameter would refuse it.
    overrides = {'mode': LaunchConfiguration('mode'),
                 'duration': ParameterValue(LaunchConfiguration('duration'), value_type=float),
                 'use_sim_time': use_sim_time}
    # the stage and the trajectory start once the controller and the recorder listen
    extra = {'stage_sim': {'wait_for_subscribers': 2,
                           'preset': context.launch_configurations['preset'],
                           'publish_sim_clock': use_sim_time},
             'trajectory': {'wait_for_subscribers': 2},
             'controller': {'amplifier_limit': _amplifier_limit(context),
                            'exit_when_finished': duration > 0}}
    # name and namespace given: launch_ros then keys these dicts by the node's full
    # name (/axis1/controller), which wins over the params file's /**/controller
    # sections (a "/**" key would lose to them).
    actions = {}
    for name in NODES:
        if name == 'stage_sim' and not use_emulator:
            continue                  # a hardware driver provides the stage topics
        action = LifecycleNode if name in LIFECYCLE_NODES else Node
        actions[name] = action(package='cglp_ros', executable=name, name=name,
                               namespace=namespace, output='screen',
                               parameters=[params_file, overrides, extra.get(name, {})])
    out = list(actions.values())
    if duration > 0:
        # the controller exits when the run is finished: the launch ends with it
        out.append(RegisterEventHandler(OnProcessExit(
            target_action=actions['controller'],
            on_exit=[EmitEvent(event=Shutdown(reason='the cglp run finished'))])))
    return out


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory('cglp_ros'), 'config',
                                  'cglp.yaml')
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='ROS parameter file for every node'),
        DeclareLaunchArgument('mode', default_value='lockstep',
                              description='lockstep (deterministic) or realtime'),
        DeclareLaunchArgument('duration', default_value='2.0',
                              description='run length in seconds (> 0: the trajectory is '
                                          'finite and the launch ends with the run)'),
        DeclareLaunchArgument('preset', default_value='spyder',
                              description='stage_sim preset (nominal | spyder)'),
        DeclareLaunchArgument('amplifier_limit', default_value='',
                              description='controller amplifier_limit in V (default: the '
                                          "preset's; 0 = none)"),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of every node and topic (one per axis, '
                                          'e.g. /axis1); default the root'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='lockstep only: the stage publishes /clock and '
                                          'every node follows it (one axis per graph)'),
        DeclareLaunchArgument('use_emulator', default_value='true',
                              description='start stage_sim; false: a hardware driver '
                                          'provides cglp/encoder, cglp/clock, cglp/command'),
        OpaqueFunction(function=_nodes),
    ])
