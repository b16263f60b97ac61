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

Every node reads the same parameter file (default: the installed
config/cglp.yaml); ``mode`` and ``duration`` are applied to all nodes on top.
The command limits belong to the stage: ``preset`` (default spyder) selects the
emulator preset and the controller's ``amplifier_limit`` is that preset's
amplifier limit (60 V for spyder, none for nominal) unless ``amplifier_limit:=V``
says otherwise (give it when the params file or a real stage has another
amplifier; 0 = none).
With a real stage, drop the ``stage_sim`` node: the hardware driver then
publishes /cglp/encoder and subscribes to /cglp/command (see cglp_ros.wire.topics).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def _amplifier_limit(context) -> float:
    """Return the controller's amplifier_limit: the launch argument, else the preset's."""
    from stage_sim.presets import amplifier_limit
    given = context.launch_configurations.get('amplifier_limit', '')
    if given != '':
        return float(given)
    limit = amplifier_limit(context.launch_configurations['preset'])
    return 0.0 if limit == float('inf') else limit   # the parameter's 0 means none


def _nodes(context):
    params_file = LaunchConfiguration('params_file')
    # ParameterValue(float): "duration:=5" would otherwise arrive as an integer and
    # the double parameter would refuse it.
    overrides = {'mode': LaunchConfiguration('mode'),
                 'duration': ParameterValue(LaunchConfiguration('duration'), value_type=float)}
    # the stage and the trajectory start once the controller and the recorder listen
    extra = {'stage_sim': {'wait_for_subscribers': 2,
                           'preset': context.launch_configurations['preset']},
             'trajectory': {'wait_for_subscribers': 2},
             'controller': {'amplifier_limit': _amplifier_limit(context)}}
    # namespace='/': launch_ros then keys these dicts by the node's full name, which
    # wins over the params file's per-node sections (a "/**" key would lose to them).
    return [Node(package='cglp_ros', executable=name, name=name, namespace='/',
                 output='screen', parameters=[params_file, overrides, extra.get(name, {})])
            for name in ('controller', 'stage_sim', 'trajectory', 'recorder')]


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
                                          'finite)'),
        DeclareLaunchArgument('preset', default_value='spyder',
                              description='stage_sim preset (nominal | spyder)'),
        DeclareLaunchArgument('amplifier_limit', default_value='',
                              description='controller amplifier_limit in V (default: the '
                                          "preset's; 0 = none)"),
        OpaqueFunction(function=_nodes),
    ])
