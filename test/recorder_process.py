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
Test helper: the recorder as a subprocess, and waiting for a condition with a deadline.

Not a test module (no ``test_`` prefix); test_recorder.py and
test_recorder_faults.py use it.
"""
from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys
import threading
import time

ROOT = Path(__file__).resolve().parents[1]
#: Deadline of a wait for data (a recorder matched, a status received), s.  It
#: only guards against a hang, so a passing run never waits it out: on a 2-core
#: machine under the flake hunt's load plus a second job, starting a recorder
#: process (importing rclpy and rosbags, discovery) took more than 20 s.
HANG_S = 90.0


def _wait(cond, timeout: float, what: str, poll: float = 0.01):
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout} s waiting for {what}')
        time.sleep(poll)


class Recorder:
    """``python -m cglp_ros.nodes.recorder`` in its own process, stderr collected by a thread."""

    def __init__(self, bag: Path, domain: int, *ros_params: str, extra=(), ros_args=(),
                 preexec_fn=None):
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                   PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get('PYTHONPATH', '')]))
        params = [a for p in (f'bag_path:={bag}', *ros_params) for a in ('-p', p)]
        self.proc = subprocess.Popen(
            [sys.executable, '-m', 'cglp_ros.nodes.recorder', *extra, '--ros-args', *ros_args,
             *params],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=ROOT,
            preexec_fn=preexec_fn)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stderr:
            self.lines.append(line)

    @property
    def log(self) -> str:
        return ''.join(self.lines)

    def wait_matched(self, topics, timeout=HANG_S):
        # the recorder logs the fully qualified names (relative ones in its namespace, /)
        full = [t if t.startswith('/') else '/' + t for t in topics]
        _wait(lambda: all(f'matched 1 publisher(s) on {t}' in self.log for t in full)
              or self.proc.poll() is not None, timeout, f'recorder to match {topics}')
        assert self.proc.poll() is None, self.log

    def stop(self, sig, timeout=HANG_S) -> int:
        self.proc.send_signal(sig)
        code = self.proc.wait(timeout)
        self._reader.join(5)
        return code

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
