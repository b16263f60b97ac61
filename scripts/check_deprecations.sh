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

# The CLI's main commands under -W error::DeprecationWarning, in the project
# venv: a deprecation today (ours or a library's on our call path) is a break
# with the next release, so it fails here first.  CI runs this on the lock.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/venv.sh"
cd "$(dirname "${BASH_SOURCE[0]}")/.."
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
commands=(
  "df cglp-gsore --gamma 0 --freq-hz 10 100 1000 --harmonics 1 3 5 --json"
  "design --sweep --json"
  "design cglp-gsore --gamma 0.2 --goal bandwidth --json"
  "stability cglp-gfore --gamma 0.4 --json"
  "stability cglp-gsore --gamma 0.4 --json"
  "stability ri --gamma 0.4 --json"
  "stability linear --json"
  "predict cglp-gfore --gamma 0.4 --freq-hz 5 20 50 --json --plot $work/predict.png"
  "predict ri --gamma 0.4 --freq-hz 20 --validate --json"
  "simulate cglp-gfore --gamma 0.4 --test precision --duration 0.5 --json --plot $work/sim.png"
  "simulate cglp-gsore --gamma 0.4 --test tracking --stage spyder --json"
  "frf cglp-gfore --gamma 0.4 --plot $work/frf.png"
  "trajectory --triangle --json --plot $work/traj.png"
  "identify --duration 4 --json --out $work/frf.csv --plot $work/identify.png"
  "predict cglp-gfore --gamma 0.4 --freq-hz 20 --plant-frf $work/frf.csv --json"
  "experiment --quick --duration 0.3 --stage nominal --out $work/experiment"
  "analyze $work/experiment/bags/linear_g1.0_tracking --json --plot $work/analyze.png"
)
# One exception, by its exact message: Jazzy's rosidl_generator_py imports
# empy, which imports the stdlib's sre_parse and sre_constants (deprecated
# since Python 3.11).
# That is ROS's own import, outside our code and outside what a lock chooses.
filters=(-W error::DeprecationWarning
         -W "ignore:module 'sre_parse' is deprecated:DeprecationWarning"
         -W "ignore:module 'sre_constants' is deprecated:DeprecationWarning")
failed=0
for command in "${commands[@]}"; do
  start=$SECONDS
  # shellcheck disable=SC2086  # word splitting of the command line is intended
  if python "${filters[@]}" -m cglp_ros.cli $command > "$work/out.txt" 2>&1; then
    echo "ok    ($((SECONDS - start)) s) cglp $command" >&2
  else
    failed=$((failed + 1))
    echo "FAIL  ($((SECONDS - start)) s) cglp $command" >&2
    tail -n 15 "$work/out.txt" >&2
  fi
done
if [ "$failed" -gt 0 ]; then
  echo "cglp: $failed command(s) failed under -W error::DeprecationWarning" >&2
  exit 1
fi
echo "cglp: ${#commands[@]} commands clean under -W error::DeprecationWarning" >&2
