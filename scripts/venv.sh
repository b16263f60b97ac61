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

# Create or refresh the project venv (.venv by default) with everything cglp needs.
# Sourced by main.sh and test.sh; safe to run again.
#
# By default the venv gets exactly locks/py<X.Y>.txt for the running Python
# (PYTHON=..., default python3), so every machine installs the same versions.
# CGLP_LATEST=1 installs the newest versions setup.py's ranges allow instead.
# A Python without a lock falls back to the ranges, after checking that they
# resolve, so a failed install never leaves a half-made venv.
#
# uv does the installing (about 15 s from a cold cache against pip's 90 s for
# the same lock); it lives in its own small venv (.venv-tools), pinned here.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${CGLP_VENV:-$here/.venv}"
tools="${CGLP_TOOLS:-$here/.venv-tools}"
python="${PYTHON:-python3}"
uv_version=0.13.15

if ! command -v "$python" > /dev/null; then
  echo "cglp: no Python interpreter '$python' (set PYTHON= to a Python 3.11 or newer)" >&2
  exit 2
fi
pyver="$("$python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
if ! "$python" -c 'import sys; sys.exit(sys.version_info < (3, 11))'; then
  echo "cglp: Python $pyver is too old: cglp needs Python 3.11 or newer (setup.py python_requires)" >&2
  exit 2
fi

if [ ! -x "$tools/bin/uv" ] || [ "$("$tools/bin/uv" --version | cut -d' ' -f2)" != "$uv_version" ]; then
  echo "cglp: installing uv $uv_version into $tools" >&2
  "$python" -m venv "$tools"
  "$tools/bin/python" -m pip install --quiet --disable-pip-version-check "uv==$uv_version"
fi
uv="$tools/bin/uv"

lock="$here/locks/py$pyver.txt"
if [ "${CGLP_LATEST:-0}" = 1 ] || [ ! -f "$lock" ]; then
  if [ "${CGLP_LATEST:-0}" != 1 ]; then
    echo "cglp: no lock for Python $pyver (locks/ has $(cd "$here/locks" && ls py*.txt | sed 's/^py//;s/\.txt$//' | tr '\n' ' ')): installing the newest versions setup.py allows" >&2
  fi
  # Resolve first: when the ranges do not resolve for this Python, say so and
  # stop before the venv is touched.
  requirements="$(mktemp)"
  if ! "$uv" pip compile --quiet "$here/setup.py" --extra ros --extra test \
        --python "$python" --output-file "$requirements" 2> "$requirements.err"; then
    echo "cglp: setup.py's requirements do not resolve for Python $pyver; nothing was installed: $(grep -m1 -E '^\s*(×|error)' "$requirements.err" || head -n1 "$requirements.err")" >&2
    rm -f "$requirements.err"
    exit 2
  fi
  rm -f "$requirements.err"
  source_of_versions="the newest versions setup.py allows"
else
  requirements="$lock"
  source_of_versions="locks/py$pyver.txt"
fi

if [ ! -x "$venv/bin/python" ]; then
  echo "cglp: creating venv $venv" >&2
  "$uv" venv --quiet --python "$python" "$venv"
fi
echo "cglp: installing cglp_ros and its dependencies into $venv from $source_of_versions" >&2
# install, not sync: the ROS wheels carry egg-info metadata of the packages
# inside them (rclpy 7.1.5 inside ros-rclpy 7.1.6), which sync takes for
# extraneous distributions and deletes, files and all.  Then the package
# itself, editable and without touching the pinned versions.
"$uv" pip install --quiet --python "$venv/bin/python" --compile-bytecode -r "$requirements"
[ "$requirements" = "$lock" ] || rm -f "$requirements"
"$uv" pip install --quiet --python "$venv/bin/python" --no-deps -e "$here"
"$uv" pip install --quiet --python "$venv/bin/python" pip   # for users who pip install more
# Bytecode, compiled here once: uv installs .py files only (--compile-bytecode
# above does the dependencies it installs), and where PYTHONDONTWRITEBYTECODE is
# set, as on this lab's machines, no process writes a .pyc, so every process
# compiled scipy, python-control and our own modules again from source:
# python-control's import cost 4.2 s of CPU instead of 1.9 s, and each of the
# suite's ROS nodes paid it.  compileall adds the package's own (editable) source
# and whatever an older venv lacks; it skips what is up to date (4 s).
"$venv/bin/python" -m compileall -q -j 0 "$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_path("purelib"))')" \
  "$here/cglp_core" "$here/stage_sim" "$here/cglp_ros" > /dev/null 2>&1 \
  || echo "cglp: some files did not compile to bytecode: imports are slower, nothing else" >&2
export PATH="$venv/bin:$PATH"
export VIRTUAL_ENV="$venv"
# DDS stays on this machine (see README, "Network").
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-42}"
export MPLBACKEND=Agg
