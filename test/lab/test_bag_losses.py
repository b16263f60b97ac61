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

"""The recorder's loss count from the sample index, against the set of indices published."""
from __future__ import annotations

from cglp_ros.bag.losses import custom_data, LEARN, loss_note, SampleGapTracker
import numpy as np
import pytest


def _stamp(k, fs):
    return int(k) * 1_000_000_000 // int(fs)


@pytest.mark.parametrize('fs', [10_000, 3_000, 1_234])
def test_holes_counted_exactly_at_any_integer_rate(fs):
    rng = np.random.default_rng(fs)
    n = 50_000
    keep = rng.random(n) > 0.02                 # ~2 % lost, singles and runs
    keep[rng.integers(0, n - 500, 5)[:, None] + np.arange(300)] = False
    keep[[0, -1]] = True                         # holes lie between recorded samples
    t = SampleGapTracker(1)
    for k in np.flatnonzero(keep):
        t.add(0, _stamp(k, fs))
    t.finish()
    holes = np.diff(np.flatnonzero(keep)) - 1
    assert t.lost == n - keep.sum() and t.gaps == int((holes > 0).sum())
    assert t.largest == int(holes.max())


def test_loss_among_the_first_messages_and_resends_and_a_new_run():
    t = SampleGapTracker(2)
    ks = [0, 1, 2, *range(10, 200)]              # 3..9 lost while the period is learnt
    for k in ks:
        t.add(0, _stamp(k, 10_000))
    for k in [*range(150, 200), *range(200, 210)]:   # a resend of 150..199, then on
        t.add(0, _stamp(k, 10_000))
    for k in [0, 1, 5, 6]:                       # the stage restarted: k from 0 again
        t.add(0, _stamp(k, 10_000))
    for k in range(LEARN - 1):                   # too few to learn from until finish()
        t.add(1, _stamp(2 * k, 10_000))
    t.finish()
    assert t.lost_by_topic(['/a', '/b']) == {'/a': 7 + 3}          # /b lost none
    assert t.first_gap(0) == (2, 10)
    data = custom_data(t, ['/a', '/b'], dropped=4)
    assert data['cglp.recorder.lost_samples'] == '10' and data['cglp.recorder.sample_gaps'] == '2'
    assert loss_note(data) == ('the recorder lost 10 sample(s) in 2 gap(s) of the sample index '
                               'k (/a=10); the recorder dropped 4 message(s) it could not '
                               'write in time')
    assert loss_note(custom_data(SampleGapTracker(1), ['/a'])) is None
    assert loss_note(None) is None


def test_a_sample_sent_again_after_its_loss_is_in_the_bag_so_not_lost():
    """A hole filled by a later resend (a lost reference the trajectory served again)."""
    t = SampleGapTracker(1)
    for k in [*range(0, 100), *range(110, 300)]:        # 100..109 lost on the way
        t.add(0, _stamp(k, 10_000))
    assert (t.lost, t.gaps, t.largest) == (10, 1, 10)
    for k in range(100, 108):                            # a resend of 100..107
        t.add(0, _stamp(k, 10_000))
    assert (t.lost, t.gaps, t.largest) == (2, 1, 2)     # 108 and 109 are still missing
    t.add(0, _stamp(108, 10_000))
    t.add(0, _stamp(108, 10_000))                        # a duplicate fills nothing twice
    assert (t.lost, t.gaps) == (1, 1)
    for k in [0, 1, 2, 109]:                             # a new run: its 109 is not the old one
        t.add(0, _stamp(k, 10_000))
    assert t.lost == 1 + 106 and t.lost_by_topic(['/a']) == {'/a': 107}
