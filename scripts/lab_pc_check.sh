#!/usr/bin/env bash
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

# Does this machine meet what a cglp lab PC needs?  One line per check, then a
# verdict; exit 0 when every check passes, 1 when one fails.  Nothing is changed.
#
#   bash scripts/lab_pc_check.sh              # with the python3 on PATH (a sourced
#                                             # /opt/ros/jazzy/setup.bash, or a venv)
#   PYTHON=.venv/bin/python bash scripts/lab_pc_check.sh
#
# Checks: the Python (3.12 is Jazzy's on noble), the ROS distribution and
# rclpy, the version of every package setup.py requires against its range
# (numpy and scipy from noble's apt are older than the ranges: doc/lab_pc.md), that the message type support works with the numpy that
# is installed (apt's messages are built against apt's numpy 1.26), the DDS
# discovery range and domain, and the real-time permissions rt_controller
# asks for (SCHED_FIFO, locked memory).
set -uo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
python="${PYTHON:-python3}"
if ! command -v "$python" > /dev/null; then
  echo "FAIL python: no interpreter '$python' (set PYTHON=)"
  exit 1
fi
exec "$python" - "$here" << 'PY'
import os
import re
import resource
import sys

here = sys.argv[1]
failed = []


def report(ok, what, detail, warn_only=False):
    tag = 'ok  ' if ok else ('WARN' if warn_only else 'FAIL')
    print(f'{tag} {what}: {detail}')
    if not ok and not warn_only:
        failed.append(what)


v = sys.version_info
report(v >= (3, 11), 'python', f'{sys.version.split()[0]} at {sys.executable} '
       '(cglp needs 3.11 or newer; Jazzy on noble runs 3.12)')

try:
    from importlib.metadata import PackageNotFoundError, version
except ImportError:                      # pragma: no cover - Python < 3.8
    version = None


def installed(name):
    try:
        return version(name)
    except Exception:  # noqa: BLE001 - not installed, or no metadata (apt's rclpy)
        return None


wheel = installed('ros-jazzy-rclpy')
try:
    import rclpy
    rclpy_version = installed('rclpy') or wheel or 'no metadata'
    report(True, 'rclpy', f'{rclpy_version} from {os.path.dirname(rclpy.__file__)}')
except Exception as exc:  # noqa: BLE001 - report any import failure
    report(False, 'rclpy', f'cannot import: {exc}')
distro = os.environ.get('ROS_DISTRO', '')
if not distro and wheel:
    report(True, 'ROS_DISTRO', f'unset; rclpy is the Jazzy PyPI wheel ros-jazzy-rclpy {wheel} '
           '(bags name jazzy)')
else:
    report(distro == 'jazzy', 'ROS_DISTRO',
           repr(distro) + ('' if distro == 'jazzy' else
                           ': cglp is built for Jazzy (source /opt/ros/jazzy/setup.bash)'))

# setup.py's ranges, read from the file (no install needed to check them)
text = open(os.path.join(here, 'setup.py'), encoding='utf-8').read()
block = text[text.index('INSTALL_REQUIRES = ['):]
block = block[:block.index(']')]
requirements = re.findall(r"'([^']+)'", block)
try:
    from packaging.markers import Marker
    from packaging.requirements import Requirement
except ImportError:
    Requirement = None
    report(False, 'packaging', 'not installed: the ranges cannot be checked '
           '(apt install python3-packaging)')
for line in requirements:
    if Requirement is None:
        break
    req = Requirement(line)
    if req.marker is not None and not req.marker.evaluate():
        continue
    have = installed(req.name)
    if have is None:
        report(False, req.name, f'not installed (setup.py: {req.specifier})')
    else:
        ok = req.specifier.contains(have, prereleases=True)
        report(ok, req.name, f'{have} (setup.py: {req.specifier})' +
               ('' if ok else ': outside the range; see doc/lab_pc.md'))

try:
    import numpy
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState
    msg = JointState(position=[1.5], velocity=[0.0], effort=[-2.0])
    back = deserialize_message(serialize_message(msg), JointState)
    ok = list(back.position) == [1.5] and list(back.effort) == [-2.0]
    report(ok, 'message type support', f'sensor_msgs/JointState round trip with numpy '
           f'{numpy.__version__}' + ('' if ok else ': values changed'))
except Exception as exc:  # noqa: BLE001 - an ABI mismatch shows here
    report(False, 'message type support', f'{type(exc).__name__}: {exc} (messages built '
           'against another numpy?)')

rng = os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '')
report(rng in ('LOCALHOST', 'OFF'), 'ROS_AUTOMATIC_DISCOVERY_RANGE',
       repr(rng) + ('' if rng in ('LOCALHOST', 'OFF') else
                    ': DDS discovers every host on the subnet; set LOCALHOST unless the '
                    'stage driver runs on another machine (doc/security.md)'),
       warn_only=True)
domain = os.environ.get('ROS_DOMAIN_ID', '')
report(domain.isdigit() and 0 <= int(domain) <= 232, 'ROS_DOMAIN_ID',
       repr(domain) + ('' if domain.isdigit() else ': unset, domain 0, shared with every '
                       'other ROS user of the network'), warn_only=True)

soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
fifo = ''
try:
    before = os.sched_getscheduler(0), os.sched_getparam(0)
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    os.sched_setscheduler(0, before[0], before[1])
except (OSError, AttributeError) as exc:
    fifo = str(exc)
report(not fifo, 'SCHED_FIFO', 'permitted' if not fifo else
       f'not permitted ({fifo}; rtprio limit {soft}): rt_controller runs SCHED_OTHER, best '
       'effort; add "@realtime - rtprio 98" to /etc/security/limits.conf and the user to '
       'group realtime', warn_only=True)
mem, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
unlimited = mem == resource.RLIM_INFINITY
report(unlimited or mem >= 256 << 20, 'locked memory',
       'unlimited' if unlimited else f'{mem >> 20} MiB (256 MiB or more keeps the runner\'s '
       'pages from being paged out: "@realtime - memlock unlimited")', warn_only=True)

print('cglp lab PC check: ' + ('everything cglp needs is here' if not failed else
                               'missing: ' + ', '.join(failed)))
sys.exit(1 if failed else 0)
PY
