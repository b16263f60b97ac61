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
    ros2 launch cglp_ros cglp_stage.launch.py namespace:=/axis1 bag_path:=runs/axis1
    ros2 launch cglp_ros cglp_stage.launch.py identify:=true bag_path:=runs/frf  # then
    cglp identify --from-bag runs/frf

Arguments: ``params_file``, ``mode``, ``duration``, ``preset``,
``amplifier_limit`` (below), ``namespace`` (default the root: every node and
so every cglp topic under it, ``/axis1/cglp/encoder``; one namespace per
axis), ``use_sim_time`` (default false; lockstep only: the stage then also
publishes the absolute ``/clock`` and every node follows it -- one axis per
ROS graph may do so) and ``use_emulator`` (default true; false: no
``stage_sim`` node, a hardware driver publishes ``cglp/encoder`` and
``cglp/clock`` and subscribes to ``cglp/command`` in the same namespace, see
cglp_ros.wire.topics), ``bag_path`` (default '': the recorder's own
``cglp_bag_<date>``; give one per axis when several are launched at once) and
``identify`` (below), ``discovery_range`` (below).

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

DDS discovery stays on this machine: every node gets
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the user asks otherwise,
with ``discovery_range:=SUBNET`` (or OFF, SYSTEM_DEFAULT) or by exporting
``ROS_AUTOMATIC_DISCOVERY_RANGE`` before the launch.  A peer that discovers
the nodes can set their parameters and drive their lifecycle (doc/security.md).

``identify:=true`` identifies the stage's FRF instead (the nodes of
cglp_ros.bringup.run_identification): the ``identifier`` node starts in place
of the trajectory (its ``stage_preset`` and ``amplifier_limit`` as above), the
recorder records as usual (command, encoder, reference, /diagnostics: what
``cglp identify --from-bag`` reads), and the launch ends when the identifier
exits after its record (``exit_when_finished``); the emulated stage then
starts at rest at 0 (``initial_position``).  The record length is the
identifier's own ``duration`` from the params file, not the ``duration``
argument; the stage and the controller run until that exit.  Open loop (the
default) starts no controller: the identifier publishes the command itself.
``identify_closed_loop:=true`` sets the identifier's ``closed_loop``: the
controller runs with ``element: linear`` and the identifier publishes the
reference, the excitation in its feedforward.
"""
import os

from ament_index_python.packages import get_package_share_directory
from cglp_ros.wire.topics import LOCKSTEP_RECORDER_WINDOW
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node
from launch_ros.parameter_descriptions import ParameterValue

#: The nodes, in start order; the lifecycle ones get launch_ros' LifecycleNode action.
NODES = ('controller', 'stage_sim', 'trajectory', 'recorder')
#: The nodes of identify:=true (the controller only in closed loop).
IDENTIFY_NODES = ('controller', 'stage_sim', 'identifier', 'recorder')
LIFECYCLE_NODES = ('controller',)
#: The Shutdown reason when the node that ends the launch exits.
_FINISHED = {'controller': 'the cglp run finished',
             'identifier': 'the cglp identification finished'}
_TRUE, _FALSE = ('true', '1', 'yes', 'on'), ('false', '0', 'no', 'off')


def _amplifier_limit(context) -> float:
    """Return the controller's amplifier_limit: the launch argument, else the preset's."""
    from stage_sim.presets import amplifier_limit
    given = context.launch_configurations.get('amplifier_limit', '')
    if given != '':
        try:
            value = float(given)
        except ValueError:
            value = float('nan')
        if not value >= 0.0:
            raise ValueError(f'launch argument amplifier_limit:={given!r} must be a number of '
                             'volts >= 0 (0 = none)')
        return value
    preset = context.launch_configurations['preset']
    try:
        limit = amplifier_limit(preset)
    except ValueError as exc:
        raise ValueError(f'launch argument preset:={preset!r}: {exc}') from None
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


#: The discovery ranges rmw accepts in ROS_AUTOMATIC_DISCOVERY_RANGE.
DISCOVERY_RANGES = ('LOCALHOST', 'SUBNET', 'OFF', 'SYSTEM_DEFAULT')


def _discovery_range(context) -> str:
    """Return the nodes' discovery range: the argument, the environment's, else LOCALHOST."""
    given = context.launch_configurations.get('discovery_range', '').strip().upper()
    if given and given not in DISCOVERY_RANGES:
        raise ValueError(f'launch argument discovery_range:={given!r} must be one of '
                         f'{", ".join(DISCOVERY_RANGES)} (or empty: the environment\'s, else '
                         'LOCALHOST)')
    return given or os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '') or 'LOCALHOST'


def _nodes(context):
    params_file = LaunchConfiguration('params_file')
    discovery = {'ROS_AUTOMATIC_DISCOVERY_RANGE': _discovery_range(context)}
    mode = context.launch_configurations.get('mode', 'lockstep')
    namespace = _namespace(context)
    use_sim_time = _flag(context, 'use_sim_time', 'false')
    use_emulator = _flag(context, 'use_emulator', 'true')
    identify = _flag(context, 'identify', 'false')
    closed_loop = _flag(context, 'identify_closed_loop', 'false')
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
    # lockstep: the recorder paces the stage (recorder_window), so a recorder slower than
    # the loop slows it down and loses nothing
    extra = {'stage_sim': {'wait_for_subscribers': 2,
                           'preset': context.launch_configurations['preset'],
                           'publish_sim_clock': use_sim_time,
                           'recorder_window': LOCKSTEP_RECORDER_WINDOW if mode == 'lockstep'
                           else 0},
             'trajectory': {'wait_for_subscribers': 2},
             'controller': {'amplifier_limit': _amplifier_limit(context),
                            'exit_when_finished': duration > 0},
             'recorder': {'bag_path': context.launch_configurations.get('bag_path', '')}}
    if identify:
        # as cglp_ros.bringup.run_identification: the encoder goes to the identifier,
        # the recorder and (closed loop) the controller; the reference to the controller
        # and the recorder.  The record has its own length; the others run until the
        # identifier's exit ends the launch.
        overrides['duration'] = 0.0
        extra['stage_sim']['wait_for_subscribers'] = 3 if closed_loop else 2
        extra['controller'].update(element='linear', exit_when_finished=False)
        extra['identifier'] = {'closed_loop': closed_loop,
                               'wait_for_subscribers': 2 if closed_loop else 1,
                               'stage_preset': context.launch_configurations['preset'],
                               'amplifier_limit': _amplifier_limit(context),
                               'exit_when_finished': True}
        if use_emulator:              # the emulated stage rests at 0, where the plan is checked
            extra['stage_sim']['initial_position'] = 0.0
            extra['identifier']['initial_position'] = 0.0
    # name and namespace given: launch_ros then keys these dicts by the node's full
    # name (/axis1/controller), which wins over the params file's /**/controller
    # sections (a "/**" key would lose to them).
    actions = {}
    for name in IDENTIFY_NODES if identify else NODES:
        if name == 'stage_sim' and not use_emulator:
            continue                  # a hardware driver provides the stage topics
        if name == 'controller' and identify and not closed_loop:
            continue                  # the identifier publishes the command itself
        node_overrides = overrides
        if name == 'identifier':      # its duration is the record length, from the file
            node_overrides = {k: v for k, v in overrides.items() if k != 'duration'}
        elif name == 'recorder':      # it has no mode or duration (it would warn of them)
            node_overrides = {'use_sim_time': use_sim_time}
        action = LifecycleNode if name in LIFECYCLE_NODES else Node
        actions[name] = action(package='cglp_ros', executable=name, name=name,
                               namespace=namespace, output='screen', additional_env=discovery,
                               parameters=[params_file, node_overrides, extra.get(name, {})])
    out = list(actions.values())
    # the controller exits when the run is finished, the identifier when its record
    # is: the launch ends with it
    last = 'identifier' if identify else 'controller' if duration > 0 else None
    if last is not None:
        out.append(RegisterEventHandler(OnProcessExit(
            target_action=actions[last],
            on_exit=[EmitEvent(event=Shutdown(reason=_FINISHED[last]))])))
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
        DeclareLaunchArgument('bag_path', default_value='',
                              description="recorder bag directory (default '': "
                                          'cglp_bag_<date>; one per axis)'),
        DeclareLaunchArgument('discovery_range', default_value='',
                              description='ROS_AUTOMATIC_DISCOVERY_RANGE of the nodes: '
                                          "LOCALHOST | SUBNET | OFF | SYSTEM_DEFAULT; '' = the "
                                          "environment's, else LOCALHOST"),
        DeclareLaunchArgument('identify', default_value='false',
                              description='identify the FRF: the identifier instead of the '
                                          'trajectory; the launch ends with its record'),
        DeclareLaunchArgument('identify_closed_loop', default_value='false',
                              description="identify:=true: the identifier's closed_loop (the "
                                          'controller with element linear)'),
        OpaqueFunction(function=_nodes),
    ])
