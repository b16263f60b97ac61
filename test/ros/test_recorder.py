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

"""The recorder as a real subprocess over localhost DDS, stopped by real signals."""
from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from cglp_ros import cli
from cglp_ros.bag.writer import ros_distro
from cglp_ros.wire import topics as T
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[1]))   # test/: the shared helpers
from recorder_process import _wait, HANG_S, Recorder  # noqa: E402

pytest.importorskip('rclpy')
pytestmark = pytest.mark.timeout(60)

ROOT = Path(__file__).resolve().parents[2]
FS = 10_000
JS_TOPICS = (T.ERROR, T.REFERENCE, T.ENCODER, T.COMMAND)


@pytest.fixture
def publisher(ros_context):
    """Make a node in the test process with publishers for the recorded topics."""
    from diagnostic_msgs.msg import DiagnosticArray
    import rclpy
    from sensor_msgs.msg import JointState
    node = rclpy.create_node('test_publisher', context=ros_context)
    pubs = {t: node.create_publisher(JointState, t, T.data_qos()) for t in JS_TOPICS}
    pubs[T.DIAGNOSTICS] = node.create_publisher(DiagnosticArray, T.DIAGNOSTICS, T.data_qos())
    yield node, pubs
    node.destroy_node()


def _joint_state(k: int, value: float, effort=False):
    from sensor_msgs.msg import JointState
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * 1_000_000_000 // FS, 1_000_000_000)
    m.name = [T.AXIS]
    if effort:
        m.effort = [value]
    else:
        m.position = [value]
    return m


def _diagnostic(i: int):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    level = DiagnosticStatus.WARN if i % 2 else DiagnosticStatus.OK
    return DiagnosticArray(status=[DiagnosticStatus(level=level, name='controller',
                                                    message='saturated' if i % 2 else 'ok')])


# the analysis computes this RMS formula on the samples read back (published and
# stored as exact doubles): numpy's pairwise mean of n <= 1e5 squares rounds <= 35
# times, the sqrt halves that, plus the sqrt and the nm scaling: <= 21 eps a side,
# 64 eps for the two (measured 0: the same code on the same array)
RMS_REL = 64 * np.finfo(float).eps


def _values(n: int):
    k = np.arange(n)
    e = 1e-9 * np.sin(0.37 * k) + 1e-10 * k
    r = 1e-3 * np.cos(0.01 * k)
    return e, r


def _publish_all(pubs, n: int, n_diag: int):
    """N messages on every JointState topic and n_diag on /diagnostics; wait for the acks."""
    from rclpy.duration import Duration
    e, r = _values(n)
    for k in range(n):
        pubs[T.ERROR].publish(_joint_state(k, float(e[k])))
        pubs[T.REFERENCE].publish(_joint_state(k, float(r[k])))
        pubs[T.ENCODER].publish(_joint_state(k, float(r[k] - e[k])))
        pubs[T.COMMAND].publish(_joint_state(k, 0.5, effort=True))
    for i in range(n_diag):
        pubs[T.DIAGNOSTICS].publish(_diagnostic(i))
    for p in pubs.values():
        assert p.wait_for_all_acked(Duration(seconds=20))


def _suffix(storage: str) -> str:
    return 'mcap' if storage == 'mcap' else 'db3'


def _offered_qos_of(node, topic: str) -> list[dict]:
    """
    Describe the publishers of ``topic`` as rosbag2 Jazzy does (metadata version 9).

    Policies by their rmw names (``rmw_qos_*_policy_to_str``; discovery reports
    the history as unknown), durations as ``{sec, nsec}``, "no limit" as
    RMW_DURATION_INFINITE.
    """
    inf = {'sec': 9223372036, 'nsec': 854775807}

    def duration(d):
        ns = d.nanoseconds
        if ns <= 0 or ns >= 2**31 * 10**9:
            return inf
        return dict(zip(('sec', 'nsec'), divmod(ns, 10**9)))
    return [{'history': q.history.name.lower(), 'depth': q.depth,
             'reliability': q.reliability.name.lower(),
             'durability': q.durability.name.lower(), 'deadline': duration(q.deadline),
             'lifespan': duration(q.lifespan), 'liveliness': q.liveliness.name.lower(),
             'liveliness_lease_duration': duration(q.liveliness_lease_duration),
             'avoid_ros_namespace_conventions': False}
            for q in (info.qos_profile for info in node.get_publishers_info_by_topic(topic))]


def _check_complete_bag(bag: Path, n: int, n_diag: int, storage: str, node):
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Reader
    import yaml
    name = f'bag_0.{_suffix(storage)}'
    assert sorted(p.name for p in bag.iterdir()) == [name, 'metadata.yaml']
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == {**dict.fromkeys(['/' + t for t in JS_TOPICS], n), T.DIAGNOSTICS: n_diag}
        assert reader.message_count == 4 * n + n_diag
        for c in reader.connections:      # definitions and hashes, as ros2 bag needs them
            assert c.msgdef.data.startswith('std_msgs/Header header')
            info = node.get_publishers_info_by_topic(c.topic)[0]
            assert c.digest == str(info.topic_type_hash)
        assert reader.ros_distro == ros_distro()          # as rosbag2 names it
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['relative_file_paths'] == [name]
    assert info['files'][0]['path'] == name and info['files'][0]['message_count'] == 4 * n + n_diag
    for t in info['topics_with_message_count']:   # the publisher's offer, not our request
        tm = t['topic_metadata']
        offered = tm['offered_qos_profiles']
        assert offered == _offered_qos_of(node, tm['name']) and len(offered) == 1
        # reliable + volatile as T.data_qos() publishes; not the recorder's own depth 1000
        assert offered[0]['reliability'] == 'reliable' and offered[0]['depth'] != 1000
    # the values, read back by rosbags: what was published
    e, r = _values(n)
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic.lstrip('/') == T.ERROR.lstrip('/')]
        got = [reader.deserialize(raw, c.msgtype).position[0]
               for c, _, raw in reader.messages(connections=conns)]
    assert got == e.tolist()
    a = cli_json(bag)
    e, r = _values(n)
    assert a['samples'] == n and a['gaps'] == 0 and a['complete']
    assert a['e_rms_nm'] == pytest.approx(float(np.sqrt(np.mean(e ** 2))) * 1e9, rel=RMS_REL)
    assert a['diagnostics']['levels'] == {'OK': (n_diag + 1) // 2, 'WARN': n_diag // 2}


def cli_json(bag, *flags, expect=0):
    import contextlib
    import io
    import json
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(['analyze', str(bag), '--json', *flags])
    assert code == expect, err.getvalue()
    return json.loads(out.getvalue())['bags'][0] if code == 0 else err.getvalue()


def test_help_answers_without_ros():
    env = dict(os.environ, PYTHONPATH=str(ROOT), ROS_DOMAIN_ID='0')
    res = subprocess.run([sys.executable, '-m', 'cglp_ros.nodes.recorder', '--help'],
                         capture_output=True, text=True, env=env, timeout=30)
    assert res.returncode == 0
    for word in ('bag_path', 'storage', 'max_bag_duration', 'max_bag_size', 'topics',
                 '--ros-args', 'reindex'):
        assert word in res.stdout
    assert 'rcl' not in res.stderr


@pytest.mark.parametrize('param, reason', [
    ('storage:=tape', "storage: 'tape' is not one of mcap, sqlite3"),
    # below the descriptor's range: rclpy refuses it while declaring, naming it
    ('max_bag_duration:=-2.0', 'Parameter max_bag_duration out of range'),
    # inside the descriptor's range, but not a usable split (the schema's own check)
    ('max_bag_duration:=0.005',
     'max_bag_duration: 0.005 is out of range: 0 (no splitting by duration) or'),
    ('max_bag_size:=100', 'max_bag_size: 100 is out of range: 0 (no splitting by size) or'),
    ('topics:=[/unknown]', "no type known for '/unknown'"),
])
def test_bad_parameter_rejected_with_reason(tmp_path, ros_domain_id, param, reason):
    rec = Recorder(tmp_path / 'bag', ros_domain_id, param)
    assert rec.proc.wait(30) == 2
    rec._reader.join(5)
    assert reason in rec.log and 'Traceback' not in rec.log
    assert not (tmp_path / 'bag').exists()


def test_params_file_and_existing_bag_path(tmp_path, ros_domain_id):
    params = tmp_path / 'p.yaml'
    params.write_text('recorder:\n  ros__parameters:\n    storage: sqlite3\n'
                      '    max_bag_duration: 2\n')
    rec = Recorder(tmp_path / 'bag', ros_domain_id, ros_args=('--params-file', str(params)))
    try:
        _wait(lambda: 'recording 5 topic(s)' in rec.log or rec.proc.poll() is not None, HANG_S,
              'the recorder to start')
        assert '(sqlite3, next file every 2 s)' in rec.log, rec.log
        assert rec.stop(signal.SIGINT) == 0
    finally:
        rec.kill()
    assert not (tmp_path / 'bag').exists() or not any((tmp_path / 'bag').iterdir())
    (tmp_path / 'bag').mkdir(exist_ok=True)
    (tmp_path / 'bag' / 'old').write_text('x')
    rec = Recorder(tmp_path / 'bag', ros_domain_id)
    assert rec.proc.wait(30) == 2
    rec._reader.join(5)
    assert 'exists and is not empty; not overwriting' in rec.log


@pytest.mark.parametrize('sig, storage', [(signal.SIGINT, 'mcap'), (signal.SIGTERM, 'mcap'),
                                          (signal.SIGTERM, 'sqlite3')])
def test_signal_closes_a_complete_bag(tmp_path, ros_domain_id, publisher, sig, storage):
    node, pubs = publisher
    n, n_diag = 400, 7
    rec = Recorder(tmp_path / 'bag', ros_domain_id, f'storage:={storage}',
                   'max_bag_duration:=0.0')
    try:
        rec.wait_matched([*JS_TOPICS, T.DIAGNOSTICS])
        _wait(lambda: all(p.get_subscription_count() for p in pubs.values()), 10,
              'publishers to see the recorder')
        _publish_all(pubs, n, n_diag)
        assert rec.stop(sig) == 0, rec.log
    finally:
        rec.kill()
    assert f'{signal.Signals(sig).name}: draining' in rec.log
    assert f'closed: {4 * n + n_diag} messages in 1 file(s)' in rec.log
    _check_complete_bag(tmp_path / 'bag', n, n_diag, storage, node)


def _listed(bag: Path) -> list[str]:
    """List the files metadata.yaml lists now (none while there is no metadata.yaml)."""
    import yaml
    try:
        info = yaml.safe_load((bag / 'metadata.yaml').read_text())
    except FileNotFoundError:
        return []
    return list(info['rosbag2_bagfile_information']['relative_file_paths'])


def test_sigkill_loses_only_the_open_file(tmp_path, ros_domain_id, publisher):
    from rosbags.highlevel import AnyReader
    node, pubs = publisher
    bag = tmp_path / 'bag'
    rec = Recorder(bag, ros_domain_id, 'max_bag_duration:=0.25', f'topics:=[{T.ERROR}]')
    e, _ = _values(100_000)
    files = lambda: sorted(p.name for p in bag.glob('bag_*.mcap'))  # noqa: E731
    try:
        rec.wait_matched([T.ERROR])
        _wait(lambda: pubs[T.ERROR].get_subscription_count() > 0, 10, 'discovery')
        k = 0
        deadline = time.monotonic() + 30
        # publish at ~2 kHz until three files are closed and a fourth is open, then SIGKILL
        while len(_listed(bag)) < 3 or len(files()) <= len(_listed(bag)):
            assert time.monotonic() < deadline, rec.log
            for _ in range(4):
                pubs[T.ERROR].publish(_joint_state(k, float(e[k])))
                k += 1
            time.sleep(0.002)
        rec.proc.send_signal(signal.SIGKILL)
        assert rec.proc.wait(10) == -signal.SIGKILL
    finally:
        rec.kill()
    done = _listed(bag)
    assert len(done) >= 3 and done == [f'bag_{i}.mcap' for i in range(len(done))]
    # the closed files are one bag for rosbags, its values the start of what was published
    with AnyReader([bag]) as reader:
        got = [reader.deserialize(raw, c.msgtype).position[0] for c, _, raw in reader.messages()]
    in_closed = len(got)
    assert in_closed > 0 and got == e[:in_closed].tolist()
    open_file = [p for p in files() if p not in done]
    if not open_file:   # the split timer won the race against SIGKILL: nothing was open
        a = cli_json(bag)
        assert a['complete'] and a['samples'] == in_closed and a['gaps'] == 0
        return
    assert open_file == [f'bag_{len(done)}.mcap']
    from cglp_ros.bag.reindex import survey_file
    if survey_file(bag / open_file[0]).complete:
        # the kill fell between closing that file (its footer written) and listing it in
        # metadata.yaml: reindex lists it, and the bag is whole again
        assert cli.main(['bag', 'reindex', str(bag)]) == 0
        assert _listed(bag) == [*done, open_file[0]]
        a = cli_json(bag)
        assert a['complete'] and a['gaps'] == 0 and a['samples'] >= in_closed
        return
    msg = cli_json(bag, expect=2)
    assert 'truncated bag' in msg and f'bag_{len(done)}.mcap' in msg
    assert 'not listed in' in msg, msg
    readable = int(msg.split(' messages readable')[0].split()[-1])
    assert readable >= in_closed
    a = cli_json(bag, '--recover')
    assert not a['complete'] and a['samples'] == readable
    assert a['parts'] == len(done) + 1
    # what was read is the start of what was published, without holes
    assert a['gaps'] == 0 and a['t_start_s'] == 0.0
    assert a['e_rms_nm'] == pytest.approx(
        float(np.sqrt(np.mean(e[:readable] ** 2))) * 1e9, rel=RMS_REL)
    # reindex: the killed file is left out (no summary) and reported; the bag is unchanged
    import contextlib
    import io
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert cli.main(['bag', 'reindex', str(bag)]) == 0
    assert f'bag_{len(done)}.mcap' in out.getvalue() and 'skipped' in out.getvalue()
    assert _listed(bag) == done


def test_bag_recorder_in_process(tmp_path, ros_context):
    """Run a BagRecorder on a node of the caller's own process and executor (bringup use)."""
    from cglp_ros.nodes.recorder import BagRecorder
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    node = rclpy.create_node('host', context=ros_context)
    from cglp_ros.nodes.recorder import RecorderError
    with pytest.raises(RecorderError, match='/extra has no header'):
        BagRecorder(node, tmp_path / 'bag', [T.ERROR, '/extra=std_msgs/msg/Float64'],
                    stamp_source='header')
    rec = BagRecorder(node, tmp_path / 'bag', [T.ERROR, '/extra=sensor_msgs/msg/Imu'],
                      stamp_source='header', max_bag_duration=0)
    from sensor_msgs.msg import JointState  # noqa: F401
    pub = node.create_publisher(JointState, T.ERROR, T.data_qos())
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    _wait(lambda: executor.spin_once(timeout_sec=0.01) or rec.matched['/' + T.ERROR] == 1, 10,
          'in-process match')
    e, _ = _values(50)
    for k in range(50):
        pub.publish(_joint_state(k + 10_000, float(e[k])))
    _wait(lambda: executor.spin_once(timeout_sec=0.01) or rec.counts['/' + T.ERROR] == 50, 10,
          'all messages')
    rec.destroy()
    rec.close()                                     # idempotent
    executor.shutdown()
    node.destroy_node()
    from rosbags.rosbag2 import Reader
    with Reader(tmp_path / 'bag') as reader:
        stamps = [t for _, t, _ in reader.messages()]
        assert {c.topic: c.msgcount for c in reader.connections} == {
            '/' + T.ERROR: 50, '/extra': 0}
    # stamp_source=header: bag time is the sample time k/fs
    assert stamps == [(k + 10_000) * 1_000_000_000 // FS for k in range(50)]


def test_a_destroyed_recorder_node_leaves_no_subscription(tmp_path, ros_context):
    """
    destroy_node() removes the recorder's raw rcl subscriptions from the graph.

    A left-over one keeps taking every message published in the process: the
    20 runs of one ``cglp experiment`` slowed from 3000 to 200 samples/s.
    """
    import rclpy
    from rclpy.parameter import Parameter
    from cglp_ros.nodes.recorder import RecorderNode
    probe = rclpy.create_node('probe', context=ros_context)
    rec = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter('bag_path', value=str(tmp_path / 'bag'))])
    topic = '/' + T.ENCODER
    _wait(lambda: probe.count_subscribers(topic) == 1, 10, 'the recorder on the graph')
    rec.destroy_node()
    _wait(lambda: probe.count_subscribers(topic) == 0, 10, 'no subscriber left')
    probe.destroy_node()


def test_types_outside_the_typestore_come_from_installed_msg_files():
    from cglp_ros.nodes.recorder import _register_installed, parse_topics, RecorderError
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.EMPTY)
    _register_installed('trajectory_msgs/msg/JointTrajectory', store)
    assert store.hash_rihs01('trajectory_msgs/msg/JointTrajectory') == \
        get_typestore(Stores.ROS2_JAZZY).hash_rihs01('trajectory_msgs/msg/JointTrajectory')
    with pytest.raises(RecorderError, match='neither in the rosbags Jazzy typestore'):
        _register_installed('nopkg/msg/Nothing', store)
    assert parse_topics(['cglp/error', '/x=std_msgs/Float64']) == [
        (T.ERROR, T.JOINT_STATE), ('/x', 'std_msgs/msg/Float64')]
    for bad, why in [([], 'empty'), (['/a b'], 'invalid topic name'),
                     ([T.ERROR, T.ERROR], 'listed twice'), (['/x=nope'], 'pkg/msg/Type')]:
        with pytest.raises(RecorderError, match=why):
            parse_topics(bad)
