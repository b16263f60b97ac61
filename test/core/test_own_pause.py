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

"""The own-pause rule shared by the controller's and the stage's stall checks."""
from cglp_core.runtime.own_pause import OwnPause, TRANSPORT_REPAIR_S


def test_regular_checks_change_nothing():
    p = OwnPause(repair_s=3.0)
    for t in (0.0, 0.1, 0.2, 0.3):
        assert p.check(t, 0.15, t_progress=0.05) == (0.05, 0.0)


def test_a_pause_restarts_the_wait_and_adds_the_repair_time_until_progress():
    p = OwnPause(repair_s=3.0)
    p.check(1.0, 0.15, t_progress=0.5)
    assert p.check(11.0, 0.15, t_progress=0.5) == (11.0, 3.0)     # 10 s later: paused
    assert p.check(11.1, 0.15, t_progress=11.0) == (11.0, 3.0)    # still no input
    assert p.check(11.2, 0.15, t_progress=11.15) == (11.15, 0.0)  # input came


def test_no_pause_without_max_gap_or_a_previous_check():
    p = OwnPause()
    assert p.check(5.0, 0.1, t_progress=1.0) == (1.0, 0.0)        # the first check
    assert p.check(50.0, None, t_progress=1.0) == (1.0, 0.0)      # the caller never pauses
    p.reset()
    assert p.check(100.0, 0.1, t_progress=1.0) == (1.0, 0.0)      # forgotten at reset


def test_the_default_is_the_fast_dds_heartbeat_period():
    assert OwnPause().repair_s == TRANSPORT_REPAIR_S == 3.0
