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
Sustained rate of the separate ``recorder`` process against N topics at F Hz.

This process publishes ``--topics`` one-joint JointState topics, each stamped
with its sample index k (stamp = k/fs), paced by the wall clock at
``--rate-hz`` samples per second per topic, for ``--seconds``.  The recorder
runs in its own process (``python -m cglp_ros.nodes.recorder``), as ``ros2
launch`` starts it.  Afterwards the bag is read back and, per topic, the
recorded messages and the holes in k are counted; the recorder's own loss
report (metadata ``cglp.recorder.lost``, if it writes one) is printed
beside it.

Usage::

    .venv/bin/python scripts/recorder_throughput.py --rate-hz 10000 --topics 5 --seconds 20

Prints one JSON object: offered and recorded rates (messages per second,
all topics), the fraction recorded, and the holes per topic.  DDS stays on
this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``); the domain is
``--domain`` (default 77).
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

FS = 10_000                   # the stamps' sample rate (k/FS); pacing is --rate-hz


def _topics(n: int) -> list[str]:
    from cglp_ros.wire import topics as T
    base = [T.ERROR, T.REFERENCE, T.ENCODER, T.COMMAND]
    return (base + [f'cglp/bench_{i}' for i in range(max(0, n - len(base)))])[:n]


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux /proc), start-up included."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rate-hz', type=float, default=10_000.0,
                        help='samples per second per topic (default 10000)')
    parser.add_argument('--topics', type=int, default=5, help='topics (default 5)')
    parser.add_argument('--seconds', type=float, default=20.0, help='publishing time')
    parser.add_argument('--domain', type=int, default=77, help='ROS_DOMAIN_ID')
    parser.add_argument('--executor', choices=('events', 'single'), default='events')
    parser.add_argument('--keep', action='store_true', help='keep the bag (path printed)')
    parser.add_argument('--publisher-qos', choices=('data', 'keep-all'), default='data',
                        help="the publishers' QoS: data = the nodes' (reliable keep last "
                             "QOS_DEPTH), keep-all = reliable keep all")
    parser.add_argument('--recorder-root', type=Path, default=ROOT,
                        help='checkout whose recorder runs (default this one; an export of '
                             'another commit compares before/after)')
    args = parser.parse_args(argv)

    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ['ROS_DOMAIN_ID'] = str(args.domain)
    import rclpy
    from rclpy.duration import Duration
    from sensor_msgs.msg import JointState

    from cglp_ros.bag.writer import joint_state_cdr
    from cglp_ros.nodes.common import raw_publisher
    from cglp_ros.wire import topics as T

    topics = _topics(args.topics)
    tmp = Path(tempfile.mkdtemp(prefix='cglp_recorder_bench_'))
    bag = tmp / 'bag'
    spec = [t if t in T.KNOWN_TYPES else f'{t}={T.JOINT_STATE}' for t in topics]
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE='1', PYTHONPATH=os.pathsep.join(
        [str(args.recorder_root), os.environ.get('PYTHONPATH', '')]))
    rec = subprocess.Popen(
        [sys.executable, '-m', 'cglp_ros.nodes.recorder', '--executor', args.executor,
         '--ros-args', '-p', f'bag_path:={bag}', '-p', f'topics:={json.dumps(spec)}',
         '-p', 'stamp_source:=header', '--log-level', 'info'],
        env=env, cwd=args.recorder_root, stderr=subprocess.PIPE, text=True)

    rclpy.init()
    node = rclpy.create_node('recorder_bench')
    qos = T.data_qos()
    if args.publisher_qos == 'keep-all':
        from rclpy.qos import HistoryPolicy
        qos.history = HistoryPolicy.KEEP_ALL
    pubs = [node.create_publisher(JointState, t, qos) for t in topics]
    raws = [raw_publisher(p) for p in pubs]
    deadline = time.monotonic() + 30
    while any(p.get_subscription_count() < 1 for p in pubs):
        if time.monotonic() > deadline or rec.poll() is not None:
            print('recorder did not subscribe:', rec.stderr.read() if rec.poll() is not None
                  else '', file=sys.stderr)
            rec.kill()
            return 1
        time.sleep(0.05)
    time.sleep(1.0)                    # discovery settles on the recorder's side too

    n_total = int(args.rate_hz * args.seconds)
    # pre-encode: this process must not be the bottleneck it measures
    payloads = [joint_state_cdr(k * 1_000_000_000 // FS, (float(k),)) for k in range(n_total)]
    cpu_start_s = _cpu_seconds(rec.pid)          # start-up (imports) left out
    t0 = time.monotonic()
    k = 0
    while k < n_total:
        due = min(n_total, int((time.monotonic() - t0) * args.rate_hz) + 1)
        while k < due:
            raw = payloads[k]
            for pub in raws:
                pub(raw)
            k += 1
        time.sleep(0.0005)
    publish_s = time.monotonic() - t0
    for p in pubs:
        p.wait_for_all_acked(Duration(seconds=30))
    acked_s = time.monotonic() - t0
    cpu_s = _cpu_seconds(rec.pid) - cpu_start_s
    rec.send_signal(signal.SIGINT)
    try:
        _, err = rec.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        rec.kill()
        _, err = rec.communicate()
    node.destroy_node()
    rclpy.shutdown()

    import numpy as np
    from rosbags.rosbag2 import Reader
    from cglp_ros.wire.codec import decode_stamp
    ks = {('/' + t): [] for t in topics}
    with Reader(bag) as reader:
        for conn, _, raw in reader.messages():
            sec, nsec = decode_stamp(raw)
            ks[conn.topic].append((sec * 1_000_000_000 + nsec) * FS // 1_000_000_000)
    per_topic = {}
    recorded = 0
    for t, kk in ks.items():
        kk = np.sort(np.asarray(kk, np.int64))
        recorded += len(kk)
        steps = np.diff(kk)
        per_topic[t] = {'recorded': int(len(kk)), 'missing': int(n_total - len(kk)),
                        'holes': int((steps > 1).sum()),
                        'largest_hole': int(steps.max(initial=1) - 1)}
    import yaml
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    custom = meta.get('custom_data') or {}
    offered = n_total * len(topics)
    out = {'rate_hz_per_topic': args.rate_hz, 'topics': len(topics), 'seconds': args.seconds,
           'executor': args.executor, 'publisher_qos': args.publisher_qos,
           'offered_msgs_per_s': round(offered / publish_s),
           'publish_s': round(publish_s, 2), 'all_acked_s': round(acked_s, 2),
           'recorded_msgs': recorded, 'offered_msgs': offered,
           'recorded_fraction': round(recorded / offered, 5),
           'recorded_msgs_per_s_over_publish_time': round(recorded / publish_s),
           'recorder_cpu_s': round(cpu_s, 2),
           'recorder_cpu_us_per_recorded_msg': round(1e6 * cpu_s / max(recorded, 1), 2),
           'recorder_reported': {k: v for k, v in custom.items() if 'lost' in k},
           'per_topic': per_topic, 'recorder_exit': rec.returncode,
           'recorder_warnings': [ln for ln in err.splitlines() if ln.strip()][-5:]}
    print(json.dumps(out, indent=1))
    if args.keep:
        print(f'bag: {bag}', file=sys.stderr)
    else:
        import shutil
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
