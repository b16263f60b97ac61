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
Topic names, message types and QoS shared by every node, the recorder and the analysis.

All messages are common_interfaces types in SI units, stamped with the sample
time ``k / fs`` (so the sample index is ``round(stamp * fs)``).  Each scalar
signal is a one-joint ``sensor_msgs/JointState`` with joint name ``AXIS``:

==================  ==========================  =========================================
topic               field                       meaning
==================  ==========================  =========================================
/cglp/encoder       position[0]                 encoder reading y_k [m]
/cglp/reference     position[0]                 reference r_k [m]
                    velocity[0]                 reference velocity [m/s]
                    effort[0]                   feedforward command u_ff,k [V]
/cglp/command       effort[0]                   actuator command u_k after saturation [V]
/cglp/error         position[0]                 e_k = r_k - y_k [m], y_k without injected noise
/cglp/rt/telemetry  std_msgs/Float64MultiArray  rt_controller: every sample, in batches of
                                                n samples, field-major (no header: each
                                                sample carries its own stamp t)
/diagnostics        diagnostic_msgs/DiagnosticArray
/clock              rosgraph_msgs/Clock (lockstep: sample time of the stage)
==================  ==========================  =========================================
"""
from __future__ import annotations

AXIS = 'x'

ENCODER = '/cglp/encoder'
REFERENCE = '/cglp/reference'
COMMAND = '/cglp/command'
ERROR = '/cglp/error'
DIAGNOSTICS = '/diagnostics'
CLOCK = '/clock'
RT_TELEMETRY = '/cglp/rt/telemetry'

JOINT_STATE = 'sensor_msgs/msg/JointState'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'
FLOAT64_MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'

#: ``layout.dim[0].label`` of the telemetry batches: the fields, in order.
RT_TELEMETRY_LAYOUT = 'k,t,r,y,e,u,flags'
RT_TELEMETRY_FIELDS = tuple(RT_TELEMETRY_LAYOUT.split(','))
#: ``layout.dim[1].label`` of the telemetry batches.
RT_TELEMETRY_SAMPLE_LABEL = 'sample'
#: Bits of the telemetry ``flags`` field (as cglp_core.runtime.rt_runner sets them).
RT_FLAG_FAULT, RT_FLAG_LATE, RT_FLAG_MISSED, RT_FLAG_SWITCH, RT_FLAG_SATURATED = 1, 2, 4, 8, 16

# Topics the recorder writes by default, with their types.
RECORDED = {
    ERROR: JOINT_STATE,
    REFERENCE: JOINT_STATE,
    ENCODER: JOINT_STATE,
    COMMAND: JOINT_STATE,
    DIAGNOSTICS: DIAGNOSTIC_ARRAY,
}

# Topics the recorder knows the type of: TOPIC alone suffices in its topic list.
KNOWN_TYPES = {**RECORDED, RT_TELEMETRY: FLOAT64_MULTI_ARRAY}

# Reliable, keep-last: lockstep relies on every sample arriving; the depth
# covers a preview buffer and bursts in real-time mode.
QOS_DEPTH = 1000


def data_qos():
    """Get the QoS profile of the sample topics (reliable, volatile, keep last QOS_DEPTH)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=QOS_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
