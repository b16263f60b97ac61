#!/usr/bin/env bash
# The main job: the gamma sweep on the emulated Spyder stage over ROS 2, with its report.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/venv.sh"
# --quick is the default; --full (or --gammas) widens the sweep
cglp experiment "$@"
