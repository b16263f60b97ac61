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

"""The raw-CDR codec against rclpy, the stamps, and the parameter table (no DDS traffic)."""
from __future__ import annotations

import math
from pathlib import Path
import random

from cglp_ros import params as P
from cglp_ros.wire.codec import (
    decode_clock,
    decode_joint,
    encode_clock,
    encode_joint,
    joint_decoder,
    joint_encoder,
)
from cglp_ros.wire.stamps import sample_of, split_stamp, stamp_ns
import numpy as np
import pytest

pytest.importorskip('rclpy')

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

SHAPES = [(1, 0, 0), (0, 0, 1), (1, 1, 1), (0, 0, 0), (2, 3, 1), (3, 0, 2)]
ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize('shape', SHAPES)
def test_encoder_writes_what_rclpy_reads(shape):
    rng = random.Random(sum(shape))
    vals = [rng.uniform(-1, 1) for _ in range(sum(shape))]
    a, b = shape[0], shape[0] + shape[1]
    raw = encode_joint(7, 123, vals[:a], vals[a:b], vals[b:])
    msg = deserialize_message(raw, JointState)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (7, 123)
    assert list(msg.name) == ['x'] and msg.header.frame_id == ''
    assert list(msg.position) == vals[:a] and list(msg.velocity) == vals[a:b]
    assert list(msg.effort) == vals[b:]
    assert joint_encoder(shape)(7, 123, *vals) == raw


@pytest.mark.parametrize('shape', SHAPES)
@pytest.mark.parametrize('names,frame', [(['x'], ''), (['ab', 'c'], 'frame1'), ([], 'q'),
                                         (['long_joint_name'], '')])
def test_decoders_read_what_rclpy_writes(shape, names, frame):
    rng = random.Random(len(names))
    msg = JointState(name=names)
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = -3, 999_999_999
    msg.position = [rng.random() for _ in range(shape[0])]
    msg.velocity = [rng.random() for _ in range(shape[1])]
    msg.effort = [math.nan, math.inf][:shape[2]] + [1.5] * max(0, shape[2] - 2)
    want = (-3, 999_999_999, tuple(msg.position), tuple(msg.velocity), tuple(msg.effort))
    raw = serialize_message(msg)
    got = decode_joint(raw)
    assert got[:4] == want[:4] and np.array_equal(got[4], want[4], equal_nan=True)
    got = joint_decoder((1, 0, 0))(raw)                    # any shape: fast path or fallback
    assert got[:4] == want[:4] and np.array_equal(got[4], want[4], equal_nan=True)


def test_malformed_buffers_raise_value_error():
    raw = encode_joint(1, 2, [1.0])
    for bad in (raw[:20], b'', raw[:-4]):
        with pytest.raises(ValueError):
            decode_joint(bad)
        with pytest.raises(ValueError):
            joint_decoder((1, 0, 0))(bad)


def test_clock_codec():
    c = Clock()
    c.clock.sec, c.clock.nanosec = 5, 6
    assert serialize_message(c) == encode_clock(5, 6)
    assert decode_clock(serialize_message(c)) == (5, 6)


@pytest.mark.parametrize('fs', [10e3, 1e3, 3e3, 12345.0])
def test_stamps_round_trip(fs):
    for k in (0, 1, 2, 9999, 10000, 123456, 10**7):
        sec, nsec = split_stamp(stamp_ns(k, fs))
        assert 0 <= nsec < 10**9
        assert sample_of(sec, nsec, fs) == k


def test_injected_noise_is_prefix_consistent():
    """The controller indexes measurement_noise by k and grows its buffer on demand."""
    from cglp_core.runtime.sample_loop import MeasurementNoise as _Noise
    from cglp_core.sim.simulate import measurement_noise
    full = measurement_noise(5000, 5e-6, 3)
    noise = _Noise(5e-6, 3, n=100)
    assert [noise[k] for k in range(5000)] == full.tolist()
    assert _Noise(0.0, 3)[10**9] == 0.0


@pytest.mark.parametrize('table', [P.CONTROLLER, P.STAGE, P.TRAJECTORY])
def test_parameter_table_is_consistent(table):
    names = [p.name for p in table]
    assert len(names) == len(set(names))
    for p in table:
        assert P.check_value(p, p.default) is None, p.name
        d = p.descriptor()
        assert d.description and d.name == p.name
        if p.kind in ('double', 'int') and (p.lo is not None or p.hi is not None):
            assert d.floating_point_range or d.integer_range, p.name
    defaults = {p.name: p.default for p in table}
    if table is P.STAGE:
        from cglp_ros.params import preset_defaults
        defaults.update(preset_defaults('spyder'))
    assert P.cross_check(table, defaults) is None


def test_shared_names_mean_the_same_thing():
    """A name in several tables has the same type (one -p for a bringup process)."""
    seen = {}
    for table in (P.CONTROLLER, P.STAGE, P.TRAJECTORY):
        for p in table:
            if p.name in seen:
                assert seen[p.name] == p.kind, p.name
            seen[p.name] = p.kind


def test_check_update_names_parameter_and_range():
    from rclpy.parameter import Parameter
    vals = {p.name: p.default for p in P.CONTROLLER}
    new, reason = P.check_update(P.CONTROLLER, vals, [Parameter('gamma', value=-1.0)])
    assert new is vals and 'gamma' in reason and '(-1, 1]' in reason
    new, reason = P.check_update(P.CONTROLLER, vals, [Parameter('beta', value=0.0)])
    assert 'beta' in reason and '[0.001, 10]' in reason
    new, reason = P.check_update(P.CONTROLLER, vals, [Parameter('gamma', value=0.25)])
    assert reason is None and new['gamma'] == 0.25 and vals['gamma'] == 0.5


def test_config_yaml_is_generated_from_the_table():
    text = (ROOT / 'config' / 'cglp.yaml').read_text()
    assert text == P.yaml_text(), 'regenerate: python -m cglp_ros.params --yaml > config/cglp.yaml'
    import yaml
    data = yaml.safe_load(text)
    assert set(data) == {'/**'} | {f'/**/{node}' for node in P.TABLES}
    for name, table in (('controller', P.CONTROLLER), ('stage_sim', P.STAGE),
                        ('trajectory', P.TRAJECTORY), ('identifier', P.IDENTIFIER)):
        keys = set(data['/**/' + name]['ros__parameters']) | set(data['/**']['ros__parameters'])
        missing = {p.name for p in table} - keys - set(P.STAGE_EFFECTS)
        assert not missing, (name, missing)
        for key, value in data['/**/' + name]['ros__parameters'].items():
            p = P.by_name(table)[key]
            assert P.check_value(p, value) is None, (key, value)


def test_nodes_accept_the_params_file(ros_context):
    import rclpy
    from rclpy.parameter import Parameter  # noqa: F401
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=ros_context.get_domain_id(),
               args=['--ros-args', '--params-file', str(ROOT / 'config' / 'cglp.yaml'),
                     '-p', 'controller:gamma:=0.25', '-p', 'controller:autostart:=false'])
    try:
        from cglp_ros.nodes.controller import ControllerNode
        from cglp_ros.nodes.stage import StageNode
        from cglp_ros.nodes.trajectory import TrajectoryNode
        c = ControllerNode(context=ctx)
        s = StageNode(context=ctx, parameter_overrides=[Parameter('autostart', value=False)])
        t = TrajectoryNode(context=ctx)
        assert c.p.gamma == 0.25 and c.state_label == 'unconfigured'
        assert s.p.hardening == 0.08 and s.p.preset == 'spyder'
        assert t.params['preview_samples'] == 200
        for n in (c, s, t):
            n.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
