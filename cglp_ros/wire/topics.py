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

Names are relative, so a node's namespace (``--ros-args -r __ns:=/axis1``, the
launch file's ``namespace`` argument, :func:`cglp_ros.bringup.run_lockstep`'s
``namespace``) separates axes: under ``/axis1`` the controller publishes
``/axis1/cglp/command``.  ``/diagnostics`` stays absolute, the ROS convention
(one aggregator for all axes; each status names its node, see
:func:`cglp_ros.nodes.common.diagnostic_array`).

Clock: the stage's sample clock that paces the trajectory is the relative
``cglp/clock`` (one per axis; every stage publishes it, ``publish_clock``).
rclpy's TimeSource (``use_sim_time``) subscribes to the absolute ``/clock``,
which a namespace cannot separate: a stage publishes it only when asked
(``publish_sim_clock``, lockstep mode only, one stage per ROS graph).  In
realtime mode nobody publishes ``/clock``: the nodes run on wall time.

All messages are common_interfaces types in SI units, stamped with the sample
time ``k / fs`` (so the sample index is ``round(stamp * fs)``).  Each scalar
signal is a one-joint ``sensor_msgs/JointState`` with joint name ``AXIS``:

=================  ===============================  ===========  ==========================  ====
topic              type                             field        meaning                     unit
=================  ===============================  ===========  ==========================  ====
cglp/encoder       sensor_msgs/JointState           position[0]  encoder reading y_k         m
cglp/reference     sensor_msgs/JointState           position[0]  reference r_k               m
                                                    velocity[0]  reference velocity dr/dt    m/s
                                                    effort[0]    feedforward u_ff,k          V
cglp/command       sensor_msgs/JointState           effort[0]    command u_k (saturated)     V
cglp/error         sensor_msgs/JointState           position[0]  e_k = r_k - y_k (y_k        m
                                                                 without injected noise)
cglp/clock         rosgraph_msgs/Clock              clock        stage sample time k/fs      s
cglp/rt/telemetry  std_msgs/Float64MultiArray       data         rt_controller: every        SI
                                                                 sample, batched, field-
                                                                 major (no header: each
                                                                 sample has its stamp t)
/diagnostics       diagnostic_msgs/DiagnosticArray  status       one per node and task
/clock             rosgraph_msgs/Clock              clock        only ``publish_sim_clock``  s
=================  ===============================  ===========  ==========================  ====

Every JointState's ``header.stamp`` is the sample time k/fs.  Two fields depart
from JointState's units on purpose: the command in volts sits in
``effort[0]`` (JointState means N or N m) and the error e_k in metres in
``position[0]`` (it is not a position).  JointState is kept because its header
stamp carries the sample index k that lockstep and stamp validation need
(``std_msgs/Float64MultiArray`` has no header); one message type for every
scalar signal keeps the recorder and the analysis uniform; and custom messages
would need an interface package, which does not build from the PyPI wheels
this package runs on without hand fixes.
"""
from __future__ import annotations

AXIS = 'x'

ENCODER = 'cglp/encoder'
REFERENCE = 'cglp/reference'
COMMAND = 'cglp/command'
ERROR = 'cglp/error'
#: The stage's sample clock the trajectory paces on (per axis).
CLOCK = 'cglp/clock'
RT_TELEMETRY = 'cglp/rt/telemetry'
RT_LIVE = 'cglp/rt/live'
#: The recorder's state (per axis): OK while it records, ERROR with the reason once a
#: write failed.  The controller and the bringup act on it (a recorded run must not go
#: on unrecorded without saying so).
RECORDING = 'cglp/recording'
#: The recorder's progress (per axis, rosgraph_msgs/Clock): stamped with the newest
#: sample it has written on every sample-stamped topic it records.  A lockstep stage
#: with ``recorder_window`` > 0 holds y_k until the recorder is that close.
RECORDER_PROGRESS = 'cglp/recorder/progress'
#: The stage's ``recorder_window`` in a lockstep launch, samples: above the lag of a
#: recorder that keeps up, and half the publishers' history (QOS_DEPTH): a paused
#: recorder process takes nothing, so what it has not acknowledged waits in the
#: writers' history, 1000 messages a topic (2000 lost 981 samples a topic in a test).
LOCKSTEP_RECORDER_WINDOW = 500
#: Absolute on purpose (the ROS convention: one aggregator for every namespace).
DIAGNOSTICS = '/diagnostics'
#: The simulated-time clock of rclpy's TimeSource (``use_sim_time``); absolute in ROS.
SIM_CLOCK = '/clock'

JOINT_STATE = 'sensor_msgs/msg/JointState'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'
DIAGNOSTIC_STATUS = 'diagnostic_msgs/msg/DiagnosticStatus'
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
KNOWN_TYPES = {**RECORDED, RT_TELEMETRY: FLOAT64_MULTI_ARRAY, CLOCK: CLOCK_TYPE,
               SIM_CLOCK: CLOCK_TYPE, RECORDER_PROGRESS: CLOCK_TYPE}

# Reliable, keep-last: lockstep relies on every sample arriving; the depth
# covers a preview buffer and bursts in real-time mode.
QOS_DEPTH = 1000


def data_qos():
    """Get the QoS profile of the sample topics (reliable, volatile, keep last QOS_DEPTH)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=QOS_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def progress_qos():
    """
    Get the QoS of ``cglp/recorder/progress``: reliable, transient local, keep last 1.

    Only the newest progress matters; transient local hands it to a stage that
    (re)starts after the recorder, and the recorder also sends it again
    periodically, so a held loop never waits on a lost message.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


#: The recorder's liveliness lease on ``cglp/recording``, s: a recorder that is
#: killed, paused or hung is noticed by the controller this long after.
RECORDER_LEASE_S = 1.0


def recording_qos():
    """
    Get the QoS of ``cglp/recording``: reliable, transient local, keep last 1 (a latch).

    Liveliness AUTOMATIC with a :data:`RECORDER_LEASE_S` lease: DDS itself
    tells the subscribers when the recorder's process stops answering
    (SIGKILL, SIGSTOP, a hang), which no status message it publishes could.
    Publisher and subscriber must both use this profile (a subscriber's lease
    may not be shorter than the publisher's).
    """
    from rclpy.duration import Duration
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                           ReliabilityPolicy)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL,
                      liveliness=LivelinessPolicy.AUTOMATIC,
                      liveliness_lease_duration=Duration(seconds=RECORDER_LEASE_S))
