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
A long lockstep run, each node in its own process as ``ros2 launch`` starts them, recorded.

stage_sim, controller, trajectory and recorder run as separate processes
(``python -m cglp_ros.nodes.<node>``) with the launch file's wiring (the
stage and the trajectory wait for the controller and the recorder; the
controller exits when the run is finished).  The run lasts ``--duration``
seconds of sample time, or until ``--wall-minutes`` of wall time have passed
(then the stage is stopped and the bag holds what ran).  Afterwards the
recorder is stopped with SIGINT and the bag is checked: every sample k of
every JointState topic from 0 to the last one, and ``cglp analyze`` calling
it complete.

Usage::

    .venv/bin/python scripts/lockstep_recorded_run.py --wall-minutes 10

Prints one JSON object: samples per topic, holes, the recorder's own loss
record, ``cglp analyze``'s verdict, wall time and samples per second.  DDS
stays on this machine; the domain is ``--domain`` (default 78).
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
FS = 10_000

from cglp_ros.wire.topics import LOCKSTEP_RECORDER_WINDOW  # noqa: E402 - after the path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration', type=float, default=90.0,
                        help='sample time of the run, s (default 90: about 10 minutes here)')
    parser.add_argument('--wall-minutes', type=float, default=10.0, help='wall-time limit')
    parser.add_argument('--domain', type=int, default=78, help='ROS_DOMAIN_ID')
    parser.add_argument('--out', type=Path, help='bag directory (default a temporary one)')
    parser.add_argument('--recorder-window', type=int, default=LOCKSTEP_RECORDER_WINDOW,
                        help='the stage\'s recorder_window, samples (default the launch '
                        f'file\'s, {LOCKSTEP_RECORDER_WINDOW}; 0: the recorder does not '
                        'pace the loop)')
    args = parser.parse_args(argv)

    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=str(args.domain),
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get('PYTHONPATH', '')]))
    tmp = Path(tempfile.mkdtemp(prefix='cglp_lockstep_run_'))
    bag = args.out or tmp / 'bag'
    log = open(tmp / 'nodes.log', 'w')
    common = [f'duration:={args.duration}', 'mode:=lockstep', f'sample_rate_hz:={FS:.1f}']

    def start(module, *params):
        cmd = [sys.executable, '-m', f'cglp_ros.nodes.{module}', '--ros-args']
        for p in params:
            cmd += ['-p', p]
        return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)

    recorder = start('recorder', f'bag_path:={bag}', 'stamp_source:=header')
    controller = start('controller', 'element:=cglp-gsore', 'gamma:=0.4',
                       'amplifier_limit:=60.0', 'exit_when_finished:=true', *common)
    trajectory = start('trajectory', 'test:=tracking', 'wait_for_subscribers:=2', *common)
    # the launch file's pacing: the stage holds y_k while the recorder is more than
    # recorder_window samples behind (--recorder-window 0: unpaced, as before)
    stage = start('stage', 'preset:=spyder', 'wait_for_subscribers:=2',
                  f'recorder_window:={args.recorder_window}', *common)
    t0 = time.monotonic()
    limit = 60.0 * args.wall_minutes
    why = 'finished'
    try:
        while controller.poll() is None:
            if time.monotonic() - t0 > limit:
                why = 'wall-time limit'
                break
            if any(p.poll() is not None for p in (stage, trajectory, recorder)):
                why = 'a node exited'
                break
            time.sleep(0.5)
    finally:
        wall = time.monotonic() - t0
        for p in (stage, trajectory, controller):         # the loop first, then the recorder
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in (stage, trajectory, controller):
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
        recorder.send_signal(signal.SIGINT)
        try:
            recorder.wait(120)
        except subprocess.TimeoutExpired:
            recorder.kill()
        log.close()

    import numpy as np
    from rosbags.rosbag2 import Reader
    import yaml

    from cglp_ros.bag import analyze_bag
    from cglp_ros.wire.codec import decode_stamp
    ks: dict[str, list[int]] = {}
    with Reader(bag) as reader:
        for conn, _, raw in reader.messages():
            if conn.msgtype != 'sensor_msgs/msg/JointState':
                continue
            sec, nsec = decode_stamp(raw)
            ks.setdefault(conn.topic, []).append((sec * 10**9 + nsec) * FS // 10**9)
    topics = {}
    for t, v in sorted(ks.items()):
        u = np.unique(np.asarray(v, np.int64))
        topics[t] = {'messages': len(v), 'distinct_k': int(len(u)), 'first_k': int(u[0]),
                     'last_k': int(u[-1]), 'missing_k': int(u[-1] - u[0] + 1 - len(u))}
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    a = analyze_bag(bag, recover=True)
    samples = topics.get('/cglp/error', {}).get('distinct_k', 0)
    out = {'ended': why, 'recorder_window': args.recorder_window,
           'wall_s': round(wall, 1), 'samples': samples,
           'samples_per_s': round(samples / wall), 'topics': topics,
           'recorder_custom_data': {k: v for k, v in (meta.get('custom_data') or {}).items()
                                    if 'lost' in k or 'dropped' in k or 'failed' in k},
           'analyze': {'complete': a.complete, 'samples': a.samples,
                       'expected_samples': a.expected_samples, 'gaps': a.gaps,
                       'notes': a.notes},
           'recorder_exit': recorder.returncode, 'bag': str(bag), 'log': str(tmp / 'nodes.log')}
    print(json.dumps(out, indent=1))
    return 0 if a.complete and all(t['missing_k'] == 0 for t in topics.values()) else 1


if __name__ == '__main__':
    sys.exit(main())
