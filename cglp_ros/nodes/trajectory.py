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
reference has ``wait_for_subscribers`` matched subscribers, from the newest
clock sample it has seen.

Serving, not a one-shot preview (:class:`cglp_core.runtime.reference_server.ReferenceServer`):
a clock sample k that does not advance (the lockstep stage sends y_k and
clock k again while it waits for u_k) asks for r_k .. again, one that goes
back (a restarted stage) or past what was published (a restarted trajectory)
for the whole preview from k.  So a restarted or reconfigured controller, a
lost message or a start in any order all get their references
(``doc/lockstep.md``).

Memory: the samples come from :class:`cglp_core.sim.reference_stream.ReferenceStream`,
two blocks at a time, so it does not grow with ``duration``.

Status: OK while the clock advances; WARN when it stood still since the last
periodic status (naming why: no clock at all = the stage is missing or
paused; a clock sent again = the stage waits for the controller).
"""
from __future__ import annotations

import sys
import time

from cglp_ros import params as P
from cglp_ros.nodes import qos as Q
from cglp_ros.nodes.common import (
    checked_parameters_callback,
    diagnostic_array,
    node_main,
    OK,
    raw_publisher,
    StartGate,
    WARN,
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
        from cglp_core.sim.reference_stream import ReferenceStream
        self.source = ReferenceStream(experiment_config(v))
        self.n = self.source.n
        self.preview = int(v['preview_samples'])
        from cglp_core.runtime.reference_server import ReferenceServer
        self.server = ReferenceServer(self.preview)
        self._t_clock = None            # arrival of the newest clock message
        self._k_reported = -1           # clock sample at the last periodic status
        self._enc = joint_encoder((1, 1, 1))
        qos = T.data_qos()
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock as ClockMsg
        from sensor_msgs.msg import JointState
        lossless = v['mode'] == 'lockstep'   # the qos_overrides a lockstep loop refuses
        self.reference_pub = Q.create_publisher(self, JointState, T.REFERENCE, qos,
                                                lossless=lossless)
        self.diag_pub = Q.create_publisher(self, DiagnosticArray, T.DIAGNOSTICS, 10)
        self.clock_sub = Q.create_subscription(self, ClockMsg, T.CLOCK, self._on_clock, qos,
                                               raw=True, lossless=lossless)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        StartGate(self, self._peers_listen, lambda: self.params['start_settle_s'], self.start,
                  steady)
        self._diag_period = v['diagnostics_period_s']
        self._diag_timer = self.create_timer(self._diag_period, self.publish_diagnostics,
                                             clock=steady)
        self.get_logger().info(f'trajectory: {v["test"]}, {self.n} samples, preview '
                               f'{self.preview}')

    def _peers_listen(self) -> bool:
        need = self.params['wait_for_subscribers']
        return need == 0 or self.reference_pub.get_subscription_count() >= need

    # the server's state (diagnostics, tests)
    next_k = property(lambda self: self.server.next_k, doc='First sample not published yet.')
    clock_k = property(lambda self: self.server.clock_k, doc='Newest cglp/clock sample.')
    clock_seen = property(lambda self: self.server.clock_seen)
    started = property(lambda self: self.server.started)
    resends = property(lambda self: self.server.resends,
                       doc='Clock samples that asked for their references again.')

    def start(self) -> None:
        """Publish ``preview_samples`` samples from the clock's, then follow cglp/clock."""
        self._publish(self.server.start())

    def _on_clock(self, raw: bytes) -> None:
        try:
            sec, nsec = decode_clock(raw)
        except ValueError:
            return
        self._t_clock = time.monotonic()
        self._publish(self.server.on_clock(sample_of(sec, nsec, self.fs)))

    def _publish(self, span) -> None:
        """Publish samples ``k0 .. k1 - 1`` of ``span = (k0, k1)`` (None: nothing)."""
        if span is None:
            return
        enc, pub, fs, source = self._enc, raw_publisher(self.reference_pub), self.fs, self.source
        for k in range(*span):
            sec, nsec = split_stamp(stamp_ns(k, fs))
            pub(enc(sec, nsec, *source[k]))

    def publish_diagnostics(self):
        values = {'test': self.params['test'], 'samples': self.n, 'published': self.next_k,
                  'clock_sample': self.clock_k, 'started': self.started,
                  'holding': self.next_k > self.n, 'resends': self.resends}
        lockstep = self.params['mode'] == 'lockstep'
        level, message = self._periodic_status()
        self.diag_pub.publish(diagnostic_array(
            self, DIAG_TASK, level, message, values,
            split_stamp(stamp_ns(self.clock_k, self.fs)) if lockstep else None))

    def _periodic_status(self) -> tuple[bytes, str]:
        """Level and message: never OK while the loop it serves stands."""
        k, self._k_reported = self._k_reported, self.clock_k
        if not self.started:
            return WARN, 'waiting for subscribers'
        if self.clock_seen and self.clock_k >= self.n - 1:
            return OK, 'publishing (run finished: holding the last value)'
        if self.clock_seen and k != self.clock_k:
            return OK, 'publishing'
        since = (f'for {time.monotonic() - self._t_clock:.3g} s' if self._t_clock is not None
                 else 'yet')
        if self._t_clock is None or time.monotonic() - self._t_clock > self._diag_period:
            return WARN, (f'no {T.CLOCK} {since}: the stage is missing or paused '
                          f'(references up to sample {self.next_k - 1} published)')
        return WARN, (f'the stage clock stands at sample {self.clock_k}: the stage waits for '
                      'the controller (references served again)')

    def close(self) -> None:
        pass


def main(argv=None) -> int:
    return node_main('trajectory', 'Publishes cglp/reference (fourth-order triangle or zero) '
                     'with its feedforward, ahead of the stage cglp/clock.', P.TRAJECTORY,
                     lambda args, context: TrajectoryNode(context=context), argv)


if __name__ == '__main__':
    sys.exit(main())
