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

"""The test domain chooser: ROS_DOMAIN_ID in one process, else a domain nobody uses."""
from __future__ import annotations

import os
from pathlib import Path
import socket
import subprocess
import sys

import pytest
import ros_domains as R

HERE = Path(__file__).resolve().parent


def test_a_set_domain_id_is_honoured(tmp_path):
    lock = R.take_domain({'ROS_DOMAIN_ID': '42'}, lock_dir=tmp_path)
    assert lock.domain == 42
    assert R.take_domain({'ROS_DOMAIN_ID': '42'}, lock_dir=tmp_path).domain == 42
    assert not list(tmp_path.iterdir())          # a chosen domain takes no lock


def test_a_domain_held_by_another_process_is_skipped(tmp_path, monkeypatch):
    # the lock files alone: the other workers' live participants bind discovery ports
    # of these domains at any time, which the test below covers on its own
    monkeypatch.setattr(R, 'port_in_use', lambda port: False)
    first = R.DOMAINS[0]
    # another test process holds the first domain's lock
    holder = subprocess.Popen(
        [sys.executable, '-c', 'import sys; sys.path.insert(0, sys.argv[1]); '
         'import ros_domains as R; fd = R._try_lock(int(sys.argv[2]), R.Path(sys.argv[3])); '
         'print("held" if fd is not None else "busy", flush=True); sys.stdin.read()',
         str(Path(__file__).parents[1]), str(first), str(tmp_path)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == 'held'
        lock = R.take_domain({}, lock_dir=tmp_path)
        assert lock.domain != first
        again = R.take_domain({}, lock_dir=tmp_path)
        assert again.domain not in (first, lock.domain)     # held by this process too
        again.release()
        lock.release()
        assert R.take_domain({}, lock_dir=tmp_path).domain == lock.domain
    finally:
        holder.stdin.close()
        holder.wait(10)
    # the holder exited: the kernel dropped its lock
    assert R.take_domain({}, lock_dir=tmp_path).domain == first


def test_a_domain_whose_discovery_port_is_bound_is_skipped(tmp_path):
    start = 30                          # away from the domains other tests may hold now
    domain = R.DOMAINS[start]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            sock.bind(('0.0.0.0', R.discovery_port(domain)))
        except OSError:
            pass                        # already bound by a real participant: same case
        assert R.port_in_use(R.discovery_port(domain))
        lock = R.take_domain({}, lock_dir=tmp_path, start=start)
        assert lock.domain != domain


@pytest.mark.skipif('CGLP_EXPECT_DOMAIN' not in os.environ, reason='run by the test below')
def test_fixture_domain(ros_domain_id):
    expected = os.environ['CGLP_EXPECT_DOMAIN']
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert os.environ['ROS_DOMAIN_ID'] == str(ros_domain_id)
    if expected == 'free':
        assert ros_domain_id in R.DOMAINS
        assert not R._try_lock(ros_domain_id, R.LOCK_DIR)      # held while the test runs
    else:
        assert ros_domain_id == int(expected)


@pytest.mark.parametrize('domain_env, xdist_worker, expected', [
    ('42', None, '42'),
    (None, None, 'free'),
    # parallel workers cannot share the one domain: each test takes a free one
    ('42', 'gw1', 'free'),
])
def test_conftest_honours_ros_domain_id_else_takes_a_free_one(domain_env, xdist_worker,
                                                              expected):
    env = {k: v for k, v in os.environ.items()
           if k not in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')
           and not k.startswith('PYTEST_XDIST')}
    env['CGLP_EXPECT_DOMAIN'] = expected
    if domain_env is not None:
        env['ROS_DOMAIN_ID'] = domain_env
    if xdist_worker is not None:
        env['PYTEST_XDIST_WORKER'] = xdist_worker
    res = subprocess.run([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider',
                          f'{HERE / "test_ros_domains.py"}::test_fixture_domain'],
                         cwd=HERE.parents[1], env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and '1 passed' in res.stdout, res.stdout + res.stderr
