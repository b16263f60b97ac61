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
The recorder as a subprocess meeting faults: paused, disk full, read-only path, two on one path.

Every loss is checked against independent truth: the sample indices k this
process published, and those the bag holds (read back with rosbags).
"""
from __future__ import annotations

import contextlib
import os
from pathlib import Path
import resource
import signal
import subprocess
import sys
import time

from cglp_ros.wire import topics as T
import numpy as np
import pytest

pytest.importorskip('rclpy')
pytestmark = pytest.mark.timeout(120)

sys.path.insert(0, str(Path(__file__).parents[1]))   # test/: the shared helpers
from recorder_process import _wait, HANG_S, Recorder  # noqa: E402

FS = 10_000


def _joint_state(k: int, value: float):
    from sensor_msgs.msg import JointState
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * 1_000_000_000 // FS, 1_000_000_000)
    m.name = [T.AXIS]
    m.position = [value]
    return m


def cli_json(bag, *flags):
    """Return ``cglp analyze BAG --json FLAGS``'s analysis of the bag (exit status 0)."""
    import contextlib
    import io
    import json

    from cglp_ros import cli
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(['analyze', str(bag), '--json', *flags])
    assert code == 0, err.getvalue()
    return json.loads(out.getvalue())['bags'][0]


TOPICS = (T.ERROR, T.REFERENCE, T.ENCODER, T.COMMAND)
OK, WARN, ERROR = b'\x00', b'\x01', b'\x02'      # DiagnosticStatus levels


@pytest.fixture
def node(ros_context):
    """Make a node of the test process with publishers and a /diagnostics listener."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    import rclpy
    from sensor_msgs.msg import JointState
    n = rclpy.create_node('fault_publisher', context=ros_context)
    n.pubs = {t: n.create_publisher(JointState, t, T.data_qos()) for t in TOPICS}
    n.statuses = []          # the recorder's /diagnostics statuses, in arrival order
    n.recording = []         # cglp/recording

    def on_diag(msg):
        n.statuses.extend(s for s in msg.status if s.name == '/recorder: recording')
    n.create_subscription(DiagnosticArray, T.DIAGNOSTICS, on_diag, 100)
    n.create_subscription(DiagnosticStatus, T.RECORDING, n.recording.append,
                          T.recording_qos())
    executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    executor.add_node(n)
    n.spin = lambda: executor.spin_once(timeout_sec=0.01)
    yield n
    executor.shutdown()
    n.destroy_node()


def _publish(node, ks):
    for k in ks:
        for t in TOPICS:
            node.pubs[t].publish(_joint_state(int(k), 1e-9 * int(k)))


def _acked(node, timeout=30.0):
    from rclpy.duration import Duration
    for p in node.pubs.values():
        assert p.wait_for_all_acked(Duration(seconds=timeout))


def _spin_until(node, cond, timeout, what):
    _wait(lambda: node.spin() or cond(), timeout, what)


def _bag_ks(bag: Path) -> dict[str, np.ndarray]:
    """Sample index of every recorded message, per topic (rosbags, not the cglp reader)."""
    from rosbags.rosbag2 import Reader

    from cglp_ros.wire.codec import decode_stamp
    out: dict[str, list[int]] = {}
    with Reader(bag) as reader:
        for conn, _, raw in reader.messages():
            sec, nsec = decode_stamp(raw)
            out.setdefault(conn.topic, []).append((sec * 10**9 + nsec) * FS // 10**9)
    return {t: np.unique(np.asarray(v)) for t, v in out.items()}


def _value(status, key):
    return next(kv.value for kv in status.values if kv.key == key)


def test_a_paused_recorder_reports_exactly_what_it_lost(tmp_path, ros_domain_id, node):
    """SIGSTOP/SIGCONT: the bag, the log, /diagnostics and ``cglp analyze`` agree on the loss."""
    bag = tmp_path / 'bag'
    rec = Recorder(bag, ros_domain_id, 'max_bag_duration:=0.5')
    before, paused, after = range(0, 2000), range(2000, 14000), range(14000, 16000)
    try:
        rec.wait_matched(TOPICS)
        _spin_until(node, lambda: all(p.get_subscription_count() for p in node.pubs.values()),
                    20, 'the publishers to see the recorder')
        _publish(node, before)
        _acked(node)
        rec.proc.send_signal(signal.SIGSTOP)
        # 12000 samples per topic while it sleeps: far more than the publishers' history
        # (QOS_DEPTH), so the recorder cannot get them all back when it wakes
        _publish(node, paused)
        rec.proc.send_signal(signal.SIGCONT)
        _publish(node, after)
        _acked(node)

        # live: a WARN status with the loss, repeated unchanged once nothing more arrives
        def settled():
            if len(node.statuses) < 2 or node.statuses[-1].level != WARN:
                return False
            a, b = node.statuses[-2:]
            return all(_value(a, k) == _value(b, k) for k in ('lost_samples', 'messages'))
        _spin_until(node, settled, 30, 'a settled WARN status of the recorder')
        live = node.statuses[-1]
        assert rec.stop(signal.SIGINT) == 0, rec.log
    finally:
        if rec.proc.poll() is None:
            rec.proc.send_signal(signal.SIGCONT)
        rec.kill()
    ks = _bag_ks(bag)
    published = set(range(after.stop))
    lost_per_topic = {}
    for t in TOPICS:
        got = ks['/' + t]
        assert set(got) <= published
        assert got[0] == 0 and got[-1] == after.stop - 1, 'first and last sample recorded'
        lost_per_topic['/' + t] = after.stop - len(got)
    truth = sum(lost_per_topic.values())
    assert truth > 0, 'the pause lost nothing: it did not test anything'
    # the recorder's own count, in the bag, in its log and live in /diagnostics
    import yaml
    custom = yaml.safe_load((bag / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']['custom_data']
    assert int(custom['cglp.recorder.lost_samples']) == truth
    assert custom['cglp.recorder.lost_by_topic'] == ','.join(
        f'{t}={n}' for t, n in lost_per_topic.items() if n)
    assert int(_value(live, 'lost_samples')) == truth and live.message.startswith('incomplete')
    assert f'so far {truth} sample(s) lost' in rec.log and '[WARN]' in rec.log
    assert f'INCOMPLETE: {truth} sample(s) lost' in rec.log
    # cglp analyze: incomplete, with the count; the error topic's own holes agree
    a = cli_json(bag)
    assert not a['complete']
    assert any(f'the recorder lost {truth} sample(s)' in n for n in a['notes']), a['notes']
    assert a['missing_samples'] == lost_per_topic['/' + T.ERROR]
    assert a['samples'] == after.stop - lost_per_topic['/' + T.ERROR]


# ------------------------------------------------------------------ write failures

def _small_filesystem(path: Path, size: str):
    """Mount a tmpfs of ``size`` at ``path`` (root), or None where mounting is not allowed."""
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        return None
    res = subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={size}', 'tmpfs', str(path)],
                         capture_output=True, timeout=30)
    return path if res.returncode == 0 else None


@contextlib.contextmanager
def _full_disk(tmp_path: Path):
    """
    Yield ``(directory, preexec_fn)`` where writing a few hundred kB fails.

    A 256 kB tmpfs where this test may mount one (the disk really fills:
    ENOSPC); else the recorder's file size limit (RLIMIT_FSIZE, SIGXFSZ
    ignored: the write fails with EFBIG), which any user may set.
    """
    mnt = _small_filesystem(tmp_path / 'small', '256k')
    if mnt is not None:
        try:
            yield mnt, None
        finally:
            subprocess.run(['umount', '-l', str(mnt)], timeout=30)
        return

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (256 * 1024, 256 * 1024))
    yield tmp_path, limit


def test_a_full_disk_stops_recording_cleanly_and_says_so(tmp_path, ros_domain_id, node):
    """One ERROR line naming the path and the reason; the closed files stay readable."""
    with _full_disk(tmp_path) as (where, preexec):
        bag = where / 'bag'
        rec = Recorder(bag, ros_domain_id, 'max_bag_duration:=0.2', preexec_fn=preexec)
        try:
            rec.wait_matched(TOPICS)
            _spin_until(node, lambda: any(s.level == OK for s in node.recording), HANG_S,
                        'cglp/recording OK')
            k = 0
            deadline = time.monotonic() + 60
            while 'recording failed' not in rec.log:      # ~10 kB/s: full in seconds
                assert time.monotonic() < deadline and rec.proc.poll() is None, rec.log
                _publish(node, range(k, k + 20))
                k += 20
                node.spin()
            _spin_until(node, lambda: any(s.level == ERROR for s in node.recording), HANG_S,
                        'cglp/recording ERROR')
            _spin_until(node, lambda: any(s.level == ERROR for s in node.statuses), HANG_S,
                        'the recorder ERROR status')
            code = rec.stop(signal.SIGINT)
        finally:
            rec.kill()
        errors = [ln for ln in rec.lines if 'recording failed' in ln]
        assert code == 1 and 'Traceback' not in rec.log, rec.log
        reason = 'No space left on device' if preexec is None else 'File too large'
        assert errors and all(str(bag) in ln and reason in ln for ln in errors), rec.log
        assert node.recording[-1].message.endswith('recording stopped')
        # what was written before is a readable bag: its listed files for rosbags, from
        # sample 0 without a hole; cglp analyze --recover also reads the aborted open file
        ks = _bag_ks(bag)['/' + T.ERROR]
        assert len(ks) > 0 and np.array_equal(ks, np.arange(len(ks)))
        a = cli_json(bag, '--recover')
        assert a['samples'] >= len(ks) and not a['complete']


def test_read_only_or_foreign_bag_path_is_one_line(tmp_path, ros_domain_id):
    ro = tmp_path / 'ro'
    mounted = _small_filesystem(ro, '64k')
    try:
        if mounted is not None:
            subprocess.run(['mount', '-o', 'remount,ro', str(ro)], check=True, timeout=30)
        else:
            ro.chmod(0o555)
        (tmp_path / 'file').write_text('not a directory')
        (tmp_path / 'foreign').mkdir()
        (tmp_path / 'foreign' / 'notes.txt').write_text("someone else's")
        for path, reason in ((ro / 'bag', 'Read-only file system' if mounted else
                              'Permission denied'),
                             (tmp_path / 'file', 'exists and is not a directory'),
                             (tmp_path / 'foreign', 'exists and is not empty')):
            rec = Recorder(path, ros_domain_id)
            assert rec.proc.wait(30) == 2
            rec._reader.join(5)
            lines = [ln for ln in rec.lines if ln.strip()]
            assert len(lines) == 1 and str(path) in lines[0] and reason in lines[0], rec.log
        assert (tmp_path / 'foreign' / 'notes.txt').read_text() == "someone else's"
    finally:
        if mounted is not None:
            subprocess.run(['umount', '-l', str(ro)], timeout=30)
        else:
            ro.chmod(0o755)


def test_a_second_recorder_on_the_same_path_refuses(tmp_path, ros_domain_id, node):
    bag = tmp_path / 'bag'
    first = Recorder(bag, ros_domain_id)
    try:
        first.wait_matched(TOPICS)
        second = Recorder(bag, ros_domain_id)
        assert second.proc.wait(30) == 2
        second._reader.join(5)
        lines = [ln for ln in second.lines if ln.strip()]
        assert len(lines) == 1, second.log
        assert f'{bag} is being written by another recorder (pid {first.proc.pid})' in lines[0]
        # the first goes on undisturbed
        _spin_until(node, lambda: all(p.get_subscription_count() for p in node.pubs.values()),
                    20, 'the publishers to see the recorder')
        _publish(node, range(100))
        _acked(node)
        assert first.stop(signal.SIGINT) == 0, first.log
    finally:
        first.kill()
    assert sorted(p.name for p in bag.iterdir()) == ['bag_0.mcap', 'metadata.yaml']
    assert all(len(v) == 100 for v in _bag_ks(bag).values())


@pytest.mark.parametrize('stop', [True, False])
def test_the_controller_and_bringup_see_that_recording_stopped(tmp_path, ros_domain_id,
                                                               monkeypatch, stop):
    """
    A write error in the middle of a lockstep run (injected: ENOSPC from the storage writer).

    stop_on_recording_failure: the controller stops the loop at 0 V and goes inactive;
    without it the run goes on to the end, and the controller's status says it is
    unrecorded.  Either way the run's result names the failure.
    """
    import errno

    from cglp_ros.bag.writer import SplitBagWriter
    from cglp_ros.bringup import run_lockstep
    write = SplitBagWriter.write
    calls = {'n': 0}

    def failing_write(self, index, timestamp, data):
        calls['n'] += 1
        if calls['n'] > 4000:                  # ~1000 samples of 4 topics, then the disk is full
            raise OSError(errno.ENOSPC, 'No space left on device', str(self.open_file))
        return write(self, index, timestamp, data)
    monkeypatch.setattr(SplitBagWriter, 'write', failing_write)
    n = 5000
    res = run_lockstep('linear', 1.0, 'tracking', n / 10e3, stage='nominal',
                       bag_path=tmp_path / 'bag', domain_id=ros_domain_id,
                       params={'controller.stop_on_recording_failure': stop})
    assert 'No space left on device; recording stopped' in res.recording_failed
    assert str(tmp_path / 'bag') in res.recording_failed
    ctrl = [m for name, m in res.messages
            if name.endswith('controller: control loop') and 'recording stopped' in m]
    assert ctrl, res.messages
    level, message, _ = res.diagnostics['/controller: control loop']
    assert level == ERROR[0] and 'recording stopped (/recorder: recording:' in message
    if stop:
        assert res.controller_state == 'inactive' and res.samples < n
        assert res.u[-1] == 0.0
    else:
        assert res.samples == n and res.controller_state == 'active'


def test_the_controller_sees_a_paused_killed_or_stopped_recorder(
        tmp_path, ros_domain_id, ros_context):
    """
    The recorder's liveliness on cglp/recording: a pause or a SIGKILL is an ERROR within a lease.

    A recorder that stops in order (SIGINT) only leaves the graph and raises
    nothing; one that resumes after a pause clears the fault with a WARNING.
    """
    import rclpy
    from rclpy.parameter import Parameter

    from cglp_ros.nodes.controller import ControllerNode
    ctrl = ControllerNode(context=ros_context, parameter_overrides=[
        Parameter('autostart', value=False), Parameter('diagnostics_period_s', value=3600.0)])
    executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    executor.add_node(ctrl)

    def spin_until(cond, what, timeout=HANG_S):
        _wait(lambda: executor.spin_once(timeout_sec=0.01) or cond(), timeout, what)
    recs = []
    try:
        for stop in ('pause', signal.SIGINT, signal.SIGKILL):
            rec = Recorder(tmp_path / f'bag_{len(recs)}', ros_domain_id)
            recs.append(rec)
            # alive, not only matched: a writer never seen alive cannot be lost
            spin_until(lambda: ctrl.recording_sub.get_publisher_count() == 1
                       and ctrl.recorders_alive == 1, 'the recorder alive on cglp/recording')
            outages = ctrl.recorder_outages
            if stop == 'pause':
                rec.proc.send_signal(signal.SIGSTOP)
                spin_until(lambda: 'no sign of life' in ctrl.recording_fault, 'a lost recorder')
                rec.proc.send_signal(signal.SIGCONT)
                spin_until(lambda: not ctrl.recording_fault, 'the recorder back')
                assert ctrl.recorder_outages == outages + 1
                assert rec.stop(signal.SIGINT) == 0, rec.log
            elif stop == signal.SIGKILL:
                rec.kill()
                spin_until(lambda: 'no sign of life' in ctrl.recording_fault, 'a killed recorder')
                assert ctrl.recorder_outages == outages + 1
                break              # DDS forgets a killed process only after its lease (20 s)
            else:
                assert rec.stop(signal.SIGINT) == 0, rec.log
                spin_until(lambda: ctrl.recording_sub.get_publisher_count() == 0,
                           'the recorder gone from the graph')
                # two leases more: nothing may arrive late either
                deadline = time.monotonic() + 2 * T.RECORDER_LEASE_S
                spin_until(lambda: time.monotonic() > deadline, 'two leases')
                assert ctrl.recording_fault == '' and ctrl.recorder_outages == outages
            spin_until(lambda: ctrl.recording_sub.get_publisher_count() == 0,
                       'the recorder gone', timeout=60.0)
    finally:
        for rec in recs:
            if rec.proc.poll() is None:
                rec.proc.send_signal(signal.SIGCONT)
            rec.kill()
        executor.shutdown()
        ctrl.destroy_node()


def test_an_in_process_recorder_is_never_lost(tmp_path, ros_context):
    """
    A recorder in the controller's own process (bringup) raises no liveliness fault.

    Fast DDS expires a same-participant writer one lease after its last message
    (eProsima/Fast-DDS#6306); without the guard every in-process run stopped 1 s in.
    """
    import rclpy
    from rclpy.parameter import Parameter

    from cglp_ros.nodes.controller import ControllerNode
    from cglp_ros.nodes.recorder import RecorderNode
    ctrl = ControllerNode(context=ros_context, parameter_overrides=[
        Parameter('autostart', value=False), Parameter('diagnostics_period_s', value=3600.0)])
    rec = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter('bag_path', value=str(tmp_path / 'bag'))])
    executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    executor.add_node(ctrl)
    executor.add_node(rec)
    try:
        _wait(lambda: executor.spin_once(timeout_sec=0.01) or ctrl.recorders_alive == 1, HANG_S,
              'the in-process recorder alive')
        deadline = time.monotonic() + 3 * T.RECORDER_LEASE_S
        _wait(lambda: executor.spin_once(timeout_sec=0.01) or time.monotonic() > deadline, 10,
              'three leases')
        assert ctrl.recording_fault == '' and ctrl.recorder_outages == 0
    finally:
        executor.shutdown()
        rec.destroy_node()
        ctrl.destroy_node()


def test_a_recorder_that_failed_while_unreachable_stays_failed_when_it_answers(ros_context):
    """
    Lost liveliness, then the recorder's own ERROR, then liveliness back: still a fault.

    On a resume the recorder's ERROR status (e.g. its writer failed meanwhile)
    and DDS's liveliness change arrive in either order; the ERROR must not be
    cleared by the liveliness coming back.  A plain pause (no ERROR) clears.
    The callbacks are driven directly, in the order that lost the ERROR before.
    """
    from types import SimpleNamespace

    from cglp_ros.nodes.common import ERROR, OK
    from cglp_ros.nodes.controller import ControllerNode
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.parameter import Parameter
    ctrl = ControllerNode(context=ros_context, parameter_overrides=[
        Parameter('autostart', value=False), Parameter('diagnostics_period_s', value=3600.0)])
    lost = SimpleNamespace(alive_count=0, not_alive_count_change=1, alive_count_change=0)
    back = SimpleNamespace(alive_count=1, not_alive_count_change=-1, alive_count_change=1)
    try:
        ctrl._on_recorder_liveliness(lost)
        assert 'gave no sign of life' in ctrl.recording_fault and ctrl.recorder_outages == 1
        ctrl._on_recording(DiagnosticStatus(level=ERROR, name='recorder', message='disk full'))
        ctrl._on_recorder_liveliness(back)
        assert ctrl.recording_fault == 'recording stopped (recorder: disk full)'
        # a plain pause: the fault clears when it answers again
        ctrl.recording_fault = ''
        ctrl._on_recording(DiagnosticStatus(level=OK, name='recorder', message='recording'))
        ctrl._on_recorder_liveliness(lost)
        ctrl._on_recorder_liveliness(back)
        assert ctrl.recording_fault == '' and ctrl.recorder_outages == 2
    finally:
        ctrl.destroy_node()
