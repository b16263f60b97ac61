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
Bench group ``analyze``: read speed of ``analyze_bag`` on a 60 s, 10 kHz bag.

The bag (error, reference, encoder and command topics, 2.4 M messages, mcap)
is written with :class:`cglp_ros.bag.BagWriter` (rosbags, chunk CRCs)
into a temporary directory.  Figures:

* ``analyze_msgs_per_s``: bag messages (all topics) per second of ``analyze_bag``
  (error topic decoded; the other topics are skipped via the chunk indexes);
* ``analyze_decoded_msgs_per_s``: error samples decoded per second (same run);
* ``analyze_ry_msgs_per_s``: bag messages per second for e = r - y (two topics decoded);
* ``analyze_rosbags_msgs_per_s``: the same as the first through ``rosbags.rosbag2.Reader``
  (``engine='rosbags'``), for comparison;
* ``analyze_sqlite3_msgs_per_s``: first figure on a 10 s sqlite3 copy;
* ``recorder_write_msgs_per_s``: the recorder's subscription callback (rosbags
  mcap writer, no DDS) called in-process.
"""
from __future__ import annotations

import os
from pathlib import Path
import tempfile
import time

from cglp_ros.wire import topics as T
import numpy as np

FS = 10_000
SECONDS = 60


def _signals(seconds: float):
    k = np.arange(int(seconds * FS), dtype=np.int64)
    stamps = (k * 1_000_000_000) // FS
    e = 5e-9 * np.sin(2 * np.pi * 37.0 * k / FS) + 1e-9 * np.cos(2 * np.pi * 1234.0 * k / FS)
    r = 1e-3 * np.sin(2 * np.pi * 0.5 * k / FS)
    return {T.ERROR: (stamps, e), T.REFERENCE: (stamps, r), T.ENCODER: (stamps, r - e),
            T.COMMAND: (stamps, 0.1 * r)}


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def _recorder_write_rate(tmp: Path, n: int = 50_000) -> float:
    from cglp_ros.bag import joint_state_cdr
    from cglp_ros.nodes.recorder import BagRecorder
    import rclpy
    from rclpy.context import Context
    context = Context()
    rclpy.init(context=context, domain_id=int(os.environ.get('ROS_DOMAIN_ID', '0') or 0))
    try:
        node = rclpy.create_node('bench_recorder', context=context)
        rec = BagRecorder(node, tmp / 'rec', [T.ERROR, T.REFERENCE, T.ENCODER, T.COMMAND],
                          max_bag_duration=0)
        callbacks = [rec._make_callback(i) for i in range(4)]
        raw = joint_state_cdr(0, (1e-9,))
        t0 = time.perf_counter()
        for _ in range(n):
            for cb in callbacks:
                cb(raw)
        rec.close()
        dt = time.perf_counter() - t0
        rec.destroy()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    return 4 * n / dt


def run() -> dict:
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    from cglp_ros.bag import analyze_bag, write_signal_bag
    figures: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix='cglp-bench-analyze-') as tmp:
        tmp = Path(tmp)
        bag = tmp / 'bag60'
        n, dt = _timed(lambda: write_signal_bag(bag, _signals(SECONDS), command_topic=T.COMMAND))
        figures['analyze_bag_write_msgs_per_s'] = n / dt
        a, dt = _timed(lambda: analyze_bag(bag))
        figures['analyze_msgs_per_s'] = a.bag_messages / dt
        figures['analyze_decoded_msgs_per_s'] = a.samples / dt
        a, dt = _timed(lambda: analyze_bag(bag, source='reference-position'))
        figures['analyze_ry_msgs_per_s'] = a.bag_messages / dt
        a, dt = _timed(lambda: analyze_bag(bag, engine='rosbags'))
        figures['analyze_rosbags_msgs_per_s'] = a.bag_messages / dt
        sq = tmp / 'bag10_sqlite3'
        write_signal_bag(sq, _signals(10), storage='sqlite3', command_topic=T.COMMAND)
        a, dt = _timed(lambda: analyze_bag(sq))
        figures['analyze_sqlite3_msgs_per_s'] = a.bag_messages / dt
        try:
            figures['recorder_write_msgs_per_s'] = _recorder_write_rate(tmp)
        except ImportError:   # no rclpy: analysis figures only
            pass
    return figures
