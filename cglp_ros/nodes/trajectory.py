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
The ``trajectory`` node: publishes the experiment reference and its feedforward.

The samples come from :func:`cglp_core.sim.experiment.experiment_signals`, so they
are the offline run's, bit for bit: ``test=tracking`` is the fourth-order
(snap-limited) triangle with the model-inverse feedforward, ``test=precision``
a zero reference.  Each sample k is one ``cglp/reference`` JointState stamped
k/fs: position[0] = r_k [m], velocity[0] = dr/dt [m/s], effort[0] = u_ff,k [V].
After ``duration`` the last position and feedforward are held (velocity 0).

Pacing: the node follows the stage's ``cglp/clock`` and keeps the reference up to
``preview_samples`` (P) samples ahead of it, publishing in bursts of at least
P/2 (the controller buffers references by sample index).  It starts once the
reference has ``wait_for_subscribers`` matched subscribers.
"""
from __future__ import annotations

import sys

from cglp_ros import params as P
from cglp_ros.nodes.common import (
    checked_parameters_callback,
    diagnostic_array,
    node_main,
    OK,
    raw_publisher,
    StartGate,
)
from cglp_ros.wire import topics as T
from cglp_ros.wire.codec import decode_clock, joint_encoder
from cglp_ros.wire.stamps import sample_of, split_stamp, stamp_ns
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

__all__ = ['TrajectoryNode', 'signals_from_params', 'main']

#: The task of the node's /diagnostics status (``<node name>: reference``).
DIAG_TASK = 'reference'


def experiment_config(values: dict):
    """Build the :class:`cglp_core.sim.experiment.ExperimentConfig` for the node's parameters."""
    import dataclasses

    from cglp_core.sim.experiment import ExperimentConfig
    fields = {f.name for f in dataclasses.fields(ExperimentConfig)}
    kw = {'test': values['test'], 'duration': float(values['duration']),
          'fs': float(values['sample_rate_hz']), 'skip_s': 0.0}
    if 'amplitude' in fields:
        kw['amplitude'] = values['amplitude']
    elif 'amplitude_pp' in fields:
        kw['amplitude_pp'] = 2.0 * values['amplitude']
    if values['period'] > 0.0:
        if 'period' not in fields:
            raise P.ParamError('period: this cglp_core version cannot set the triangle period')
        kw['period'] = values['period']
    return ExperimentConfig(**kw)


def signals_from_params(values: dict):
    """``(r, v, u_ff)`` arrays of the experiment (same as the offline run)."""
    from cglp_core.sim.experiment import experiment_signals
    config = experiment_config(values)
    r, u_ff, _noise = experiment_signals(config)
    r = np.ascontiguousarray(r, dtype=float)
    u_ff = np.ascontiguousarray(u_ff, dtype=float)
    v = np.gradient(r) * float(values['sample_rate_hz']) if r.size > 1 else np.zeros_like(r)
    return r, v, u_ff


class TrajectoryNode(Node):
    """Publishes the reference ahead of the stage clock (see the module docstring)."""

    def __init__(self, node_name: str = 'trajectory', **kwargs):
        super().__init__(node_name, **kwargs)
        self.params = P.declare_all(self, P.TRAJECTORY)
        self.add_on_set_parameters_callback(checked_parameters_callback(self, P.TRAJECTORY))
        v = self.params
        self.fs = float(v['sample_rate_hz'])
        r, vel, ff = signals_from_params(v)
        self.r, self.vel, self.ff = r.tolist(), vel.tolist(), ff.tolist()
        self.n = len(self.r)
        self.preview = int(v['preview_samples'])
        self.burst = max(1, self.preview // 2)
        self.next_k = 0                 # first sample not yet published
        self.clock_k = 0
        self.started = False
        self._enc = joint_encoder((1, 1, 1))
        qos = T.data_qos()
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock as ClockMsg
        from sensor_msgs.msg import JointState
        self.reference_pub = self.create_publisher(JointState, T.REFERENCE, qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, T.DIAGNOSTICS, 10)
        self.clock_sub = self.create_subscription(ClockMsg, T.CLOCK, self._on_clock, qos,
                                                  raw=True)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        StartGate(self, self._peers_listen, lambda: self.params['start_settle_s'], self.start,
                  steady)
        self._diag_timer = self.create_timer(v['diagnostics_period_s'], self.publish_diagnostics,
                                             clock=steady)
        self.get_logger().info(f'trajectory: {v["test"]}, {self.n} samples, preview '
                               f'{self.preview}')

    def _peers_listen(self) -> bool:
        need = self.params['wait_for_subscribers']
        return need == 0 or self.reference_pub.get_subscription_count() >= need

    def start(self) -> None:
        """Publish the first ``preview_samples`` samples and follow cglp/clock from then on."""
        if not self.started:
            self.started = True
            self.publish_until(self.clock_k + self.preview)

    def _on_clock(self, raw: bytes) -> None:
        try:
            sec, nsec = decode_clock(raw)
        except ValueError:
            return
        k = sample_of(sec, nsec, self.fs)
        if k > self.clock_k:
            self.clock_k = k
        if self.started and k + self.preview - self.next_k >= self.burst:
            self.publish_until(k + self.preview)

    def publish_until(self, k_end: int) -> None:
        """Publish samples ``next_k .. k_end - 1``."""
        enc, pub, fs = self._enc, raw_publisher(self.reference_pub), self.fs
        r, vel, ff, n = self.r, self.vel, self.ff, self.n
        k = self.next_k
        while k < k_end:
            sec, nsec = split_stamp(stamp_ns(k, fs))
            if k < n:
                pub(enc(sec, nsec, r[k], vel[k], ff[k]))
            else:
                pub(enc(sec, nsec, r[-1], 0.0, ff[-1]))
            k += 1
        self.next_k = k

    def publish_diagnostics(self):
        values = {'test': self.params['test'], 'samples': self.n, 'published': self.next_k,
                  'clock_sample': self.clock_k, 'started': self.started,
                  'holding': self.next_k > self.n}
        lockstep = self.params['mode'] == 'lockstep'
        self.diag_pub.publish(diagnostic_array(
            self, DIAG_TASK, OK, 'publishing' if self.started else 'waiting for subscribers',
            values, split_stamp(stamp_ns(self.clock_k, self.fs)) if lockstep else None))

    def close(self) -> None:
        pass


def main(argv=None) -> int:
    return node_main('trajectory', 'Publishes cglp/reference (fourth-order triangle or zero) '
                     'with its feedforward, ahead of the stage cglp/clock.', P.TRAJECTORY,
                     lambda args, context: TrajectoryNode(context=context), argv)


if __name__ == '__main__':
    sys.exit(main())
