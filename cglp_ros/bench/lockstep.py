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
``cglp bench --only lockstep``: the ROS loop rate and the real-time loop latency.

Figures (wall-clock, noisy on a shared 2-core machine; each rate is the best of
``REPEAT`` runs of a 2 s, 10 kHz tracking experiment on the spyder stage):

``lockstep_inprocess_per_s``
    samples per wall second, controller + stage_sim + trajectory + an in-process
    error collector in one process on one EventsExecutor (``run_lockstep``).
``lockstep_inprocess_recorded_per_s``
    the same with the recorder node writing the bag (the full ``bringup``).
``lockstep_multiprocess_per_s``
    stage_sim, controller and trajectory as three processes (``python -m``),
    errors collected here.
``lockstep_multiprocess_clock20_per_s``
    the same with cglp/clock every 20 samples (``clock_every``): the trajectory
    process wakes 20x less often, leaving the two cores to the stage/controller.
``latency_p50_us``, ``latency_p99_us``
    real-time mode (in process, stage on a 10 kHz steady timer): wall time from
    the stage publishing y_k to receiving u_k -- the loop delay the plant sees.
``controller_compute_p50_us``, ``controller_compute_p99_us``
    the controller's own part of it: encoder callback entry to command published.
``realtime_missed_fraction``
    share of the stage's 10 kHz ticks that came too late (steps taken in a
    batch), i.e. how far Python on this machine is from real time.
"""
from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

REPEAT = 2
DURATION = 2.0


def _domain() -> int:
    return int(os.environ.get('ROS_DOMAIN_ID', str(1 + os.getpid() % 90)))


def inprocess(bag: bool = False) -> float:
    from cglp_ros.bringup import run_lockstep
    best = 0.0
    run_lockstep('cglp-gfore', 0.5, 'tracking', 0.1, domain_id=_domain(), collect_u=False)
    for _ in range(REPEAT):
        with tempfile.TemporaryDirectory() as tmp:
            res = run_lockstep('cglp-gfore', 0.5, 'tracking', DURATION, stage='spyder',
                               bag_path=Path(tmp) / 'bag' if bag else None,
                               domain_id=_domain(), collect_u=False)
        best = max(best, res.samples_per_s)
    return best


def multiprocess(duration: float = DURATION, params: tuple = ()) -> float:
    """Three node processes; returns samples per wall second of the loop."""
    from cglp_ros.bringup import _Monitor
    from cglp_ros.nodes.common import make_executor, stop_processes
    import rclpy
    from rclpy.node import Node
    root = Path(__file__).resolve().parents[2]
    n = int(round(duration * 1e4))
    domain = _domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    common = ['-p', f'duration:={duration}', '-p', 'mode:=lockstep']
    for p in params:
        common += ['-p', p]
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=domain)
    node = Node('bench_monitor', context=context)
    mon = _Monitor(node, 1e4, n, collect_u=False)
    executor = make_executor(context)
    executor.add_node(node)
    procs = []
    try:
        for module, extra in (('cglp_ros.nodes.stage', ['-p', 'start_settle_s:=1.0']),
                              ('cglp_ros.nodes.controller', []),
                              ('cglp_ros.nodes.trajectory', [])):
            procs.append(subprocess.Popen([sys.executable, '-m', module, '--ros-args'] + extra
                                          + common, cwd=root, env=env,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        deadline = time.monotonic() + 120
        t_first = None
        while mon.count < n and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            if t_first is None and mon.count:
                t_first, c_first = time.monotonic(), mon.count
            if mon.count and time.monotonic() - mon.t_last > 10:
                break
        if t_first is None or mon.count <= c_first:
            return float('nan')
        return (mon.count - c_first) / (mon.t_last - t_first)
    finally:
        stop_processes(procs)
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.shutdown(context=context)


def realtime(duration: float = 1.0) -> dict:
    from cglp_ros.bringup import run_lockstep
    res = run_lockstep('cglp-gfore', 0.5, 'tracking', duration, stage='spyder', mode='realtime',
                       domain_id=_domain(), collect_u=False, timeout_s=60.0)
    stage = res.diagnostics['/stage_sim: stage'][2]
    ctrl = res.diagnostics['/controller: control loop'][2]
    ticks = int(stage['sample'])
    return {'latency_p50_us': float(stage['latency_p50_us']),
            'latency_p99_us': float(stage['latency_p99_us']),
            'controller_compute_p50_us': float(ctrl['latency_p50_us']),
            'controller_compute_p99_us': float(ctrl['latency_p99_us']),
            'realtime_missed_fraction': int(stage['missed_ticks']) / max(ticks, 1)}


def run() -> dict:
    out = {'lockstep_inprocess_per_s': inprocess(False),
           'lockstep_inprocess_recorded_per_s': inprocess(True),
           'lockstep_multiprocess_per_s': max(multiprocess() for _ in range(REPEAT)),
           'lockstep_multiprocess_clock20_per_s': multiprocess(params=('clock_every:=20',))}
    out.update(realtime())
    return out


if __name__ == '__main__':
    import json
    print(json.dumps(run(), indent=1))
