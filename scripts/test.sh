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

# The whole test suite, in its own venv.  "No tests collected" is a failure.
#
# Three pytest-xdist workers on the 2-core lab PC (CGLP_TEST_WORKERS=N to change, 0
# for one process): many tests wait on DDS discovery or on subprocesses, so two
# workers kept the cores 75 % busy and three keep them 95 % busy (four were
# slower).  --dist loadfile keeps
# a module on one worker, so its module-scoped fixtures (a whole lockstep
# experiment, say) are built once.
# Each worker's tests take free ROS domains (test/conftest.py); modules marked
# slow go first.  The 15 slowest tests are printed at the end.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/venv.sh"
cd "$(dirname "${BASH_SOURCE[0]}")/.."
workers="${CGLP_TEST_WORKERS:-3}"
parallel=()
[ "$workers" != 0 ] && parallel=(-n "$workers" --dist loadfile)
# Compile the numba kernels once, in one process: otherwise, in a fresh clone,
# every node subprocess of the first ROS tests compiles the same kernels at once.
python -m cglp_ros.cli precompile
set +e
python -m pytest -ra -q -p no:cacheprovider "${parallel[@]}" --durations=15 test "$@"
status=$?
set -e
if [ "$status" -eq 5 ]; then
  echo "cglp: pytest collected no tests: failing" >&2
  exit 1
fi
exit "$status"
