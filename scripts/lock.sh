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

# Regenerate locks/py3.11.txt and locks/py3.12.txt: every package of the
# [ros,test] environment, transitive ones included, pinned to name==version.
# uv resolves for each Python without needing that interpreter installed.
# locks/constraints.txt holds the few choices the newest releases would get
# wrong (each line says why); setup.py's ranges stay wider.
#
#   bash scripts/lock.sh            # both locks, keeping today's pins where they fit
#   bash scripts/lock.sh 3.12       # one
#   CGLP_LOCK_UPGRADE=1 bash scripts/lock.sh   # move every pin to the newest allowed
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
uv="${UV:-uv}"
if ! command -v "$uv" > /dev/null; then
  echo "cglp: scripts/lock.sh needs uv (python3 -m pip install uv)" >&2
  exit 2
fi
upgrade=()
[ "${CGLP_LOCK_UPGRADE:-0}" = 1 ] && upgrade=(--upgrade)
versions=("$@")
[ "${#versions[@]}" -gt 0 ] || versions=(3.11 3.12)
for version in "${versions[@]}"; do
  out="locks/py$version.txt"
  # --custom-compile-command: the header names this script, not uv's own line.
  "$uv" pip compile setup.py --extra ros --extra test \
    --python-version "$version" --python-platform x86_64-unknown-linux-gnu \
    --constraint locks/constraints.txt --no-annotate --quiet "${upgrade[@]}" \
    --custom-compile-command "bash scripts/lock.sh $version" \
    --output-file "$out"
  echo "cglp: wrote $out ($(grep -c '==' "$out") packages)" >&2
done
