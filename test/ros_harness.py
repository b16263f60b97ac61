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
Test helper: the controller node driven sample by sample by a test-side stage.

Not a test module (no ``test_`` prefix).  The harness plays stage and
trajectory over real DDS topics: it publishes r_k then y_k, waits for u_k and
steps a ``stage_sim`` physics model with it, so the test decides exactly when a
parameter change or a fault happens, and can replay the same loop offline.
"""
from __future__ import annotations

import time


class Harness:

    def __init__(self, context, params: dict | None = None, fs: float = 10e3):
        from cglp_ros.nodes.common import make_executor
        from cglp_ros.nodes.controller import ControllerNode
        from cglp_ros.wire import topics as T
        from cglp_ros.wire.codec import joint_decoder, joint_encoder
        from cglp_ros.wire.stamps import sample_of, split_stamp, stamp_ns
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient
        from sensor_msgs.msg import JointState
        self.fs = fs
        overrides = dict(params or {})
        self.ctrl = ControllerNode(context=context, parameter_overrides=[
            Parameter(k, value=v) for k, v in overrides.items()])
        self.node = Node('harness', context=context)
        qos = T.data_qos()
        self.enc_pub = self.node.create_publisher(JointState, T.ENCODER, qos)
        self.ref_pub = self.node.create_publisher(JointState, T.REFERENCE, qos)
        self.u: dict[int, float] = {}
        self.e: dict[int, float] = {}
        self.diags: list[tuple[int, str, dict]] = []
        dec_u, dec_e = joint_decoder((0, 0, 1)), joint_decoder((1, 0, 0))
        self._stamp = lambda k: split_stamp(stamp_ns(k, fs))
        self._enc_y = joint_encoder((1, 0, 0))
        self._enc_r = joint_encoder((1, 1, 1))

        def on_u(raw):
            sec, nsec, _, _, eff = dec_u(raw)
            self.u.setdefault(sample_of(sec, nsec, fs), eff[0])

        def on_e(raw):
            sec, nsec, pos, _, _ = dec_e(raw)
            self.e[sample_of(sec, nsec, fs)] = pos[0]

        def on_diag(msg):
            for st in msg.status:
                if st.name == '/controller: control loop':
                    self.diags.append((st.level[0] if isinstance(st.level, bytes)
                                       else int(st.level), st.message,
                                       {kv.key: kv.value for kv in st.values}))

        self.u_sub = self.node.create_subscription(JointState, T.COMMAND, on_u, qos, raw=True)
        self.e_sub = self.node.create_subscription(JointState, T.ERROR, on_e, qos, raw=True)
        self.node.create_subscription(DiagnosticArray, T.DIAGNOSTICS, on_diag, 100)
        self.params = AsyncParameterClient(self.node, 'controller')
        self.executor = make_executor(context)
        self.executor.add_node(self.ctrl)
        self.executor.add_node(self.node)
        self.wait(lambda: self.enc_pub.get_subscription_count() >= 1
                  and self.ref_pub.get_subscription_count() >= 1
                  and self.ctrl.command_pub is not None
                  and self.ctrl.command_pub.get_subscription_count() >= 1
                  and self.ctrl.error_pub.get_subscription_count() >= 1, 10.0)
        assert self.params.wait_for_services(10.0)

    # ------------------------------------------------------------ spinning
    def wait(self, cond, timeout: float = 5.0) -> bool:
        deadline = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def call(self, future, timeout: float = 10.0):
        assert self.wait(future.done, timeout), 'service call timed out'
        return future.result()

    def set_params(self, **values):
        """Call the SetParameters service; return the list of SetParametersResult."""
        from rclpy.parameter import Parameter
        resp = self.call(self.params.set_parameters(
            [Parameter(k, value=v) for k, v in values.items()]))
        return list(resp.results)

    # ------------------------------------------------------------ samples
    def send_reference(self, k: int, r: float, ff: float = 0.0) -> None:
        sec, nsec = self._stamp(k)
        self.ref_pub.publish(self._enc_r(sec, nsec, r, 0.0, ff))

    def send_encoder(self, k: int, y: float) -> None:
        sec, nsec = self._stamp(k)
        self.enc_pub.publish(self._enc_y(sec, nsec, y))

    def step(self, k: int, y: float, r: float, ff: float = 0.0, timeout: float = 5.0):
        """Publish r_k and y_k, return u_k (None if none came)."""
        self.send_reference(k, r, ff)
        self.send_encoder(k, y)
        if not self.wait(lambda: k in self.u, timeout):
            return None
        return self.u[k]

    def close(self) -> None:
        self.executor.remove_node(self.ctrl)
        self.executor.remove_node(self.node)
        self.ctrl.destroy_node()
        self.node.destroy_node()
        self.executor.shutdown(timeout_sec=1.0)


def tracking_signals(n: int, fs: float = 10e3):
    """Return the tracking reference and feedforward of the experiment (first n samples)."""
    from cglp_core.sim.experiment import experiment_signals, ExperimentConfig
    r, u_ff, _ = experiment_signals(ExperimentConfig(test='tracking', duration=n / fs, fs=fs,
                                                     skip_s=0.0))
    return r, u_ff


def offline_controller(element='cglp-gfore', gamma=0.5, fs=10e3):
    from cglp_core.runtime.controller import RuntimeController
    return RuntimeController.from_params(element, gamma, fs=fs)


def make_plant(position: float, fs: float = 10e3):
    from stage_sim.physics import make_stage
    st = make_stage('nominal', fs)
    st.reset(position)
    return st


__all__ = ['Harness', 'tracking_signals', 'offline_controller', 'make_plant']
