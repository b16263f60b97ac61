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
Random faults on a long lockstep run, each node in its own process; how long each recovery takes.

Usage (from the repository)::

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=77 PYTHONPATH=$PWD \\
        python scripts/lockstep_faults.py [--minutes 10] [--seed 0] [--hold-s 2]

Starts stage_sim, controller and trajectory (lockstep, 10 kHz, a run longer
than the session), then, until ``--minutes`` are over, picks a node and a
fault at random: pause (SIGSTOP, held ``--hold-s``, SIGCONT) or kill
(SIGKILL, restart at once).  After each fault it waits for the loop to close
samples again (a command for a sample after the fault's) and records the
wall time from the end of the fault (the SIGCONT, or the restarted process's
first status on /diagnostics) to that command.  The deadline for one
recovery is 60 s; a fault the loop does not recover from ends the run.

Output: one line per fault and a summary (count, median, max per fault kind
and node).  Exit status 1 if any recovery missed its deadline.  The CI suite
(test/ros/test_lockstep_recovery.py) covers each case once; this is the long
run.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import random
import signal
import statistics
import subprocess
import sys
import time

ROOT = Path(__file__).resolve().parents[1]
FS = 10000.0
NODES = {
    'stage_sim': ('cglp_ros.nodes.stage', ['preset:=nominal', 'initial_position:=-0.0005']),
    'controller': ('cglp_ros.nodes.controller', ['element:=cglp-gfore', 'gamma:=0.5',
                                                 'diagnostics_period_s:=0.2']),
    'trajectory': ('cglp_ros.nodes.trajectory', ['test:=tracking']),
}
DEADLINE_S = 60.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--minutes', type=float, default=10.0)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--hold-s', type=float, default=2.0, help='how long a pause lasts')
    ap.add_argument('--log', default='lockstep_faults.log', help='the nodes\' output')
    args = ap.parse_args(argv)
    if os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') != 'LOCALHOST':
        print('lockstep_faults: set ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST', file=sys.stderr)
        return 2
    import rclpy
    from rclpy.node import Node

    from cglp_ros.nodes.common import make_executor, stop_processes
    from cglp_ros.wire import topics as T
    from cglp_ros.wire.codec import decode_stamp
    from cglp_ros.wire.stamps import sample_of
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    rng = random.Random(args.seed)
    log = open(args.log, 'w')
    duration = max(600.0, 4 * 60 * args.minutes)        # sample time never runs out
    common = [f'duration:={duration}', 'mode:=lockstep', f'sample_rate_hz:={FS}']
    procs: dict[str, subprocess.Popen] = {}

    def start(name):
        module, params = NODES[name]
        cmd = [sys.executable, '-m', module, '--ros-args']
        for p in (*common, *params):
            cmd += ['-p', p]
        procs[name] = subprocess.Popen(cmd, cwd=ROOT, env=dict(os.environ), stdout=log,
                                       stderr=subprocess.STDOUT)

    rclpy.init()
    node = Node('lockstep_faults')
    ex = make_executor()
    ex.add_node(node)
    state = {'k': -1, 'commands': 0, 'seen': set()}

    def on_command(raw):
        sec, nsec = decode_stamp(raw)
        state['k'] = sample_of(sec, nsec, FS)
        state['commands'] += 1

    def on_diag(msg):
        for s in msg.status:
            state['seen'].add(s.name.split(':')[0].lstrip('/'))

    node.create_subscription(JointState, T.COMMAND, on_command, T.data_qos(), raw=True)
    node.create_subscription(DiagnosticArray, T.DIAGNOSTICS, on_diag, 100)

    def spin_until(cond, timeout):
        deadline = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > deadline:
                return False
            ex.spin_once(timeout_sec=0.01)
        return True

    results = []
    failed = False
    try:
        for name in NODES:
            start(name)
        if not spin_until(lambda: state['k'] >= 1000, 120):
            print('lockstep_faults: the loop did not start', file=sys.stderr)
            return 1
        t_end = time.monotonic() + 60 * args.minutes
        while time.monotonic() < t_end:
            name = rng.choice(sorted(NODES))
            kind = rng.choice(('pause', 'kill'))
            spin_until(lambda: False, rng.uniform(0.5, 3.0))      # run a while
            if kind == 'pause':
                procs[name].send_signal(signal.SIGSTOP)
                spin_until(lambda: False, args.hold_s)
                k0 = state['k']
                procs[name].send_signal(signal.SIGCONT)
            else:
                procs[name].kill()
                procs[name].wait(30)
                state['seen'].discard(name)
                start(name)
                spin_until(lambda: name in state['seen'], DEADLINE_S)   # it is up
                k0 = state['k']
            t0 = time.monotonic()
            ok = spin_until(lambda: state['k'] > k0 + 10 or state['k'] < k0 - 10, DEADLINE_S)
            took = time.monotonic() - t0
            results.append((kind, name, took, ok))
            print(f'{kind:5s} {name:10s} recovered in {took:6.2f} s' if ok else
                  f'{kind:5s} {name:10s} NOT RECOVERED within {DEADLINE_S:g} s', flush=True)
            if not ok:
                failed = True
                break
    finally:
        for p in procs.values():
            p.send_signal(signal.SIGCONT)
        stop_processes(list(procs.values()))
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.shutdown()
        log.close()
    print('\nfault  node        count  median_s  max_s')
    for kind in ('pause', 'kill'):
        for name in sorted(NODES):
            took = [r[2] for r in results if r[0] == kind and r[1] == name and r[3]]
            if took:
                print(f'{kind:5s}  {name:10s}  {len(took):5d}  {statistics.median(took):8.2f}  '
                      f'{max(took):5.2f}')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
