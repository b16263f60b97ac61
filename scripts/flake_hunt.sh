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

# Hunt flaky tests: run the ROS tests and the timing-sensitive ones N times
# (default 5) while 2 busy processes load the CPU beside them, then tabulate
# every failure by test.
#
#   bash scripts/flake_hunt.sh [N] [extra pytest args]
#   CGLP_FLAKE_LOAD=0 bash scripts/flake_hunt.sh 3     # without the load
#
# The tests chosen: everything marked `ros` (real DDS, several processes) and
# the tests with threads against a clock (the real-time runner, the runtime
# controller's background redesign, the sample loop's locking).  Each run writes a
# JUnit XML file under $CGLP_FLAKE_DIR (default runs/flake_hunt/<time>), so the
# table can be rebuilt: python scripts/flake_table.py DIR.
set -euo pipefail
runs="${1:-5}"
shift || true
source "$(dirname "${BASH_SOURCE[0]}")/venv.sh"
cd "$(dirname "${BASH_SOURCE[0]}")/.."
out="${CGLP_FLAKE_DIR:-runs/flake_hunt/$(date -u +%Y%m%dT%H%M%SZ)}"
mkdir -p "$out"
load_pids=()
stop_load() {
  for pid in "${load_pids[@]:-}"; do
    [ -n "$pid" ] && kill "$pid" 2> /dev/null || true
  done
}
trap stop_load EXIT
if [ "${CGLP_FLAKE_LOAD:-1}" != 0 ]; then
  for _ in 1 2; do
    # a busy loop that stops by itself after 2 hours at the latest
    timeout 7200 python3 -c 'while True: pass' &
    load_pids+=("$!")
  done
  echo "cglp: CPU load: 2 busy processes (${load_pids[*]})" >&2
fi
selection=(-m "ros" test)
timing=(test/sim/test_rt_runner.py test/core/test_runtime.py test/core/test_sample_loop.py)
# the same workers as scripts/test.sh, so that the hunt sees what CI sees
workers="${CGLP_TEST_WORKERS:-3}"
parallel=()
[ "$workers" != 0 ] && parallel=(-n "$workers" --dist loadfile)
for i in $(seq 1 "$runs"); do
  echo "cglp: flake hunt run $i of $runs" >&2
  set +e
  python -m pytest -q -p no:cacheprovider "${parallel[@]}" \
    --junitxml="$out/run$i-ros.xml" "${selection[@]}" "$@" > "$out/run$i-ros.log" 2>&1
  python -m pytest -q -p no:cacheprovider "${parallel[@]}" \
    --junitxml="$out/run$i-timing.xml" "${timing[@]}" "$@" > "$out/run$i-timing.log" 2>&1
  set -e
  tail -n 1 "$out/run$i-ros.log" "$out/run$i-timing.log" >&2
done
python scripts/flake_table.py "$out"
