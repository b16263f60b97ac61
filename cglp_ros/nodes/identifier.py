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
The ``identifier`` node: excites any stage that publishes the stage topics.

It plans the excitation from its parameters (:data:`cglp_ros.params.IDENTIFIER`)
with the offline planner and limit check
(:func:`cglp_ros.lab.identify_ros.setup_from_params`): a plan that would
exceed the amplifier limit or the end stops is refused at start-up, the
parameter error naming the limit (exit 2 from ``ros2 run``).  Then:

open loop (``closed_loop: false``, an open-loop stable stage, no controller)
    on each encoder sample ``y_k`` it publishes the command ``u_k = d_{k-k0}``
    (stamped k; ``k0`` the first sample it saw), 0 V after the record.  In
    lockstep the stage waits for it, so the run is the offline
    :func:`cglp_ros.lab.identify.run_open_loop`, sample for sample.
closed loop (``closed_loop: true``, with the ``controller`` node)
    it publishes the reference ``r_k = initial_position``, velocity 0 and the
    feedforward ``u_ff,k = d_{k-k0}`` ahead of the stage ``cglp/clock`` as the
    ``trajectory`` node does; the controller adds ``u_ff`` to its output, so
    the excitation enters at the plant input (the stabilising controller is
    expected to be the reference linear PID, ``element: linear``: the limit
    check predicts the loop with it).

The first encoder reading is checked once more against the end stops (the
stage may not rest at ``initial_position``); if the plan does not fit there
the node excites nothing more (0 V, or a zero feedforward; in closed loop the
preview already sent lies in the fade-in, a few microvolts) and reports ERROR.

The stage and the controller must run past the record (``duration`` longer
than the identifier's by a sample, or 0): a controller that ends its run
commands 0 V, and that sample would be part of the record.

The recorder records the command, encoder and reference topics and
``/diagnostics``, where this node's status (:data:`DIAG_TASK`) carries the
settings that define the plan; ``cglp identify --from-bag BAG`` estimates the
FRF from that bag (:func:`cglp_ros.lab.identify_ros.identify_from_bag`).

With ``exit_when_finished`` the process ends :data:`EXIT_LINGER_S` after the
record is finished (its last status published first), as the controller's
does after its run: the launch file's ``identify:=true`` ends with that exit.
"""
from __future__ import annotations

import sys

from cglp_ros import params as P
from cglp_ros.lab.identify_ros import DIAG_TASK, plan_values, setup_from_params, stage_limits
from cglp_ros.nodes import qos as Q
from cglp_ros.nodes.common import (
    checked_parameters_callback,
    diagnostic_array,
    ERROR,
    node_main,
    OK,
    raw_publisher,
    StartGate,
)
from cglp_ros.wire import topics as T
from cglp_ros.wire.codec import decode_clock, joint_decoder, joint_encoder
from cglp_ros.wire.stamps import sample_of, split_stamp, stamp_ns
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

__all__ = ['IdentifierNode', 'main']

#: Time between the end of the record and the exit (exit_when_finished): the last
#: /diagnostics and messages in flight reach the recorder first.
EXIT_LINGER_S = 0.5


class IdentifierNode(Node):
    """Excites the stage with a planned, limit-checked record (see the module docstring)."""

    def __init__(self, node_name: str = 'identifier', **kwargs):
        super().__init__(node_name, **kwargs)
        self.params = P.declare_all(self, P.IDENTIFIER)
        v = self.params
        self.add_on_set_parameters_callback(checked_parameters_callback(self, P.IDENTIFIER))
        try:
            self.setup = setup_from_params(v)
        except ValueError as exc:
            raise P.ParamError(f'identifier refuses to start: {exc}') from None
        self.fs = float(v['sample_rate_hz'])
        self.closed_loop = bool(v['closed_loop'])
        self.signal = self.setup.plan.signal.tolist()
        self.n = len(self.signal)
        self.r0 = float(v['initial_position'])
        self.k0 = None                  # first excited sample (stage clock)
        self.next_k = 0                 # closed loop: first reference not yet published
        self.clock_k = 0
        self.last_k = -1                # newest encoder sample seen
        self.started = False
        self.refused = ''
        self._exit_timer = None
        self.exit_requested = False     # node_main ends the process when it turns true
        self._plan_values = plan_values(self.setup, v)
        qos = T.data_qos()
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock as ClockMsg
        from sensor_msgs.msg import JointState
        self.diag_pub = Q.create_publisher(self, DiagnosticArray, T.DIAGNOSTICS, 10)
        lossless = v['mode'] == 'lockstep'   # the qos_overrides a lockstep loop refuses
        self.encoder_sub = Q.create_subscription(self, JointState, T.ENCODER, self._on_encoder,
                                                 qos, raw=True, lossless=lossless)
        self.clock_sub = Q.create_subscription(self, ClockMsg, T.CLOCK, self._on_clock, qos,
                                               raw=True, lossless=lossless)
        self._dec_y = joint_decoder((1, 0, 0))
        if self.closed_loop:
            self.reference_pub = Q.create_publisher(self, JointState, T.REFERENCE, qos,
                                                    lossless=lossless)
            self.command_pub = None
            self._enc = joint_encoder((1, 1, 1))
            self.out_pub = self.reference_pub
        else:
            self.command_pub = Q.create_publisher(self, JointState, T.COMMAND, qos,
                                                  lossless=lossless)
            self.reference_pub = None
            self._enc = joint_encoder((0, 0, 1))
            self.out_pub = self.command_pub
        self._pub = raw_publisher(self.out_pub)
        self.preview = int(v['preview_samples'])
        self.burst = max(1, self.preview // 2)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._steady = steady
        # Open loop answers every encoder sample from the start (a lockstep stage waits for
        # u_0); closed loop waits for its subscribers, as the trajectory does.
        if self.closed_loop:
            StartGate(self, self._peers_listen, lambda: self.params['start_settle_s'],
                      self.start, steady)
        else:
            self.started = True
        self._diag_timer = self.create_timer(v['diagnostics_period_s'], self.publish_diagnostics,
                                             clock=steady)
        plan = self.setup.plan
        self.get_logger().info(
            f'identifier: {"closed" if self.closed_loop else "open"}-loop {plan.kind}, '
            f'{plan.amplitude:g} V{" (automatic)" if self.setup.automatic else ""}, '
            f'{plan.lines_hz[0]:g}-{plan.lines_hz[-1]:g} Hz, {self.n} samples; predicted peak '
            f'{self.setup.predicted["position_m"] * 1e6:.3g} um, '
            f'{self.setup.predicted["command_v"]:.3g} V')

    # ---------------------------------------------------------------- state
    @property
    def finished(self) -> bool:
        """Whether every sample of the record has been excited and its reading seen."""
        return self.k0 is not None and self.last_k >= self.k0 + self.n

    # ---------------------------------------------------------------- start
    def _peers_listen(self) -> bool:
        need = self.params['wait_for_subscribers']
        return need == 0 or self.out_pub.get_subscription_count() >= need

    def start(self) -> None:
        """
        Start exciting; in closed loop publish the first preview.

        Not before the first encoder sample: its position is where the plan is
        checked against the end stops (:meth:`_refuse_at`), and a preview sent
        before that check would already carry the excitation.
        """
        if self.started:
            return
        self.started = True
        if self.closed_loop and self.last_k >= 0:
            self._begin(self.last_k + 1)
        # else the first encoder sample begins the record (_on_encoder)

    def _begin(self, k0: int) -> None:
        """Begin the closed-loop record at sample ``k0``: publish its preview."""
        self.k0 = self.next_k = k0
        self.publish_until(k0 + self.preview)

    def _refuse_at(self, y: float) -> None:
        """Check the plan against the end stops at the measured start ``y``."""
        from cglp_core.model.plant import stage_model
        from cglp_ros.lab.identify import check_limits
        saturation, end_stop = stage_limits(self.params)
        try:
            if abs(y) >= end_stop:
                raise ValueError(f'the stage is at or beyond the end stops +/-{end_stop:g} m')
            check_limits(self.setup.plan, saturation, end_stop - abs(y), stage_model(),
                         self.setup.design)
        except ValueError as exc:
            self.refused = f'not exciting: at the measured start {y:g} m: {exc}'
            self.get_logger().error(self.refused)
            self.publish_diagnostics(ERROR, self.refused)

    def _finished(self) -> None:
        """End the process shortly after the record finished (with exit_when_finished)."""
        if not self.params['exit_when_finished'] or self._exit_timer is not None:
            return
        self.get_logger().info(f'record finished: exiting in {EXIT_LINGER_S:g} s '
                               '(exit_when_finished)')
        if self.closed_loop:            # open loop publishes it with the last command
            self.publish_diagnostics()

        def leave():
            self.destroy_timer(self._exit_timer)
            self.exit_requested = True
        self._exit_timer = self.create_timer(EXIT_LINGER_S, leave, clock=self._steady)

    # ---------------------------------------------------------------- samples
    def _sample(self, k: int) -> float:
        i = k - self.k0
        return self.signal[i] if 0 <= i < self.n and not self.refused else 0.0

    def _on_encoder(self, raw: bytes) -> None:
        try:
            sec, nsec, pos, _, _ = self._dec_y(raw)
        except ValueError:
            return
        k = sample_of(sec, nsec, self.fs)
        first = self.last_k < 0
        if k > self.last_k:
            self.last_k = k
        if first:
            self._refuse_at(pos[0])
            if self.closed_loop and self.started and self.k0 is None:
                self._begin(k)          # checked: the controller waits for r_k to close y_k
        if self.finished:
            self._finished()
        if self.closed_loop or not self.started:
            return
        if self.k0 is None:
            self.k0 = k
        sec, nsec = split_stamp(stamp_ns(k, self.fs))
        self._pub(self._enc(sec, nsec, self._sample(k)))
        if k == self.k0 + self.n:
            self.publish_diagnostics()

    def _on_clock(self, raw: bytes) -> None:
        try:
            sec, nsec = decode_clock(raw)
        except ValueError:
            return
        k = sample_of(sec, nsec, self.fs)
        if k > self.clock_k:
            self.clock_k = k
        if (self.closed_loop and self.k0 is not None
                and k + self.preview - self.next_k >= self.burst):
            self.publish_until(k + self.preview)

    def publish_until(self, k_end: int) -> None:
        """Publish the references of samples ``next_k .. k_end - 1`` (closed loop)."""
        enc, pub, fs, r0 = self._enc, self._pub, self.fs, self.r0
        k = self.next_k
        while k < k_end:
            sec, nsec = split_stamp(stamp_ns(k, fs))
            pub(enc(sec, nsec, r0, 0.0, self._sample(k)))
            k += 1
        self.next_k = k

    # ---------------------------------------------------------------- diagnostics
    def status_values(self) -> dict:
        values = dict(self._plan_values)
        state = ('refused' if self.refused else 'finished' if self.finished
                 else 'exciting' if self.k0 is not None else
                 'started' if self.started else 'waiting for subscribers')
        values.update(state=state, last_sample=self.last_k)
        if self.refused:                # --from-bag says why from the bag alone
            values['refused'] = self.refused
        if self.k0 is not None:
            values['first_sample'] = self.k0
        return values

    def publish_diagnostics(self, level: bytes | None = None, message: str | None = None):
        values = self.status_values()
        if level is None:
            level = ERROR if self.refused else OK
            message = self.refused or values['state']
        k = max(self.last_k, 0)
        self.diag_pub.publish(diagnostic_array(self, DIAG_TASK, level, message, values,
                                               split_stamp(stamp_ns(k, self.fs))))

    def close(self) -> None:
        pass


def main(argv=None) -> int:
    return node_main('identifier', 'Identification excitation: publishes cglp/command (open '
                     'loop) or the cglp/reference feedforward (closed loop, with the controller) '
                     'against the stage topics; refuses a plan beyond the stage limits.',
                     P.IDENTIFIER, lambda args, context: IdentifierNode(context=context), argv)


if __name__ == '__main__':
    sys.exit(main())
