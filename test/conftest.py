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
Test configuration: keep DDS on this machine and give each test a domain no other run uses.

``ROS_DOMAIN_ID`` set (a CI job, a developer): every test uses it.  Not set,
or the suite runs in parallel (pytest-xdist workers, which one domain cannot
keep apart): each test takes a free domain (:mod:`ros_domains`: a lock file
per domain plus a look at the DDS discovery port), so test processes never
meet, and no test meets the participants an earlier test is still closing.
"""
from __future__ import annotations

import itertools
import os
from pathlib import Path
import signal

# A suite started in the background by a non-interactive shell (`cmd &`, nohup)
# inherits SIGINT ignored, and so does every process it starts: the Ctrl-C tests
# (tune's held interrupt, the CLI's exit 130) would send signals nobody sees.
# The tests run as from a terminal.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# Set before anything imports rclpy: DDS discovery stays on localhost, always.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('MPLBACKEND', 'Agg')

import pytest  # noqa: E402
from ros_domains import take_domain  # noqa: E402  (pytest puts test/ on sys.path)

#: The user's choice, read once: the fixture below exports a domain per test.
#: An xdist worker (PYTEST_XDIST_WORKER is set before conftest is imported)
#: takes free domains instead: workers sharing one domain would see each
#: other's topics.
_CHOSEN = {'ROS_DOMAIN_ID': os.environ['ROS_DOMAIN_ID']} \
    if os.environ.get('ROS_DOMAIN_ID', '').strip() \
    and 'PYTEST_XDIST_WORKER' not in os.environ else {}
# Code that reads the variable outside a test (e.g. run_lockstep's default) gets a
# domain held for the whole session.
_SESSION = take_domain(_CHOSEN, start=os.getpid())
os.environ['ROS_DOMAIN_ID'] = str(_SESSION.domain)
_next_start = itertools.count(os.getpid() + 1)
_held = [_SESSION]


def next_domain_id() -> int:
    """Take a domain for a module-scoped fixture: the chosen one, or a free one held to the end."""
    lock = take_domain(_CHOSEN, start=next(_next_start))
    _held.append(lock)              # released when this process exits
    return lock.domain


@pytest.fixture
def ros_domain_id() -> int:
    """Yield the test's ROS_DOMAIN_ID (also exported for child processes)."""
    lock = take_domain(_CHOSEN, start=next(_next_start))
    old = os.environ.get('ROS_DOMAIN_ID')
    os.environ['ROS_DOMAIN_ID'] = str(lock.domain)
    try:
        yield lock.domain
    finally:
        lock.release()
        if old is None:
            os.environ.pop('ROS_DOMAIN_ID', None)
        else:
            os.environ['ROS_DOMAIN_ID'] = old


@pytest.fixture
def ros_context(ros_domain_id):
    """Yield an initialised rclpy context on the test's own domain."""
    rclpy = pytest.importorskip('rclpy')
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    yield context
    if context.ok():
        rclpy.shutdown(context=context)


def pytest_collection_modifyitems(config, items):
    """
    Mark the tests that need ROS (``-m "not ros"`` runs the others); run the slow first.

    pytest-xdist (``--dist loadfile``) hands out modules in collection order,
    so modules marked ``slow`` (a minute or more), then the ROS ones, go first:
    a long module that starts last leaves the other worker idle to the end.
    """
    ros_dir = Path(__file__).resolve().parent / 'ros'
    for item in items:
        uses_ros = {'ros_context', 'ros_domain_id'} & set(getattr(item, 'fixturenames', ()))
        if uses_ros or ros_dir in Path(str(item.fspath)).resolve().parents:
            item.add_marker(pytest.mark.ros)

    rank: dict = {}                          # a module's rank: its most urgent test's
    for item in items:
        r = 0 if item.get_closest_marker('slow') else 1 if item.get_closest_marker('ros') else 2
        rank[item.fspath] = min(r, rank.get(item.fspath, 2))
    items.sort(key=lambda item: rank[item.fspath])   # stable: modules stay whole, in order
