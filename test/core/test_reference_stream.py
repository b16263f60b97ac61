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
The blocked reference equals the one-shot arrays, and its memory does not grow with the run.

Truth: :func:`cglp_core.sim.experiment.experiment_signals` (the offline run's
arrays) and ``numpy.gradient(r) fs`` (the velocity the trajectory node always
published).  The same operations in the same order, so equality is exact.
"""
from __future__ import annotations

import tracemalloc

from cglp_core.errors import ParameterError
from cglp_core.sim.experiment import experiment_signals, ExperimentConfig
from cglp_core.sim.reference_stream import ReferenceStream
import numpy as np
import pytest


def one_shot(cfg):
    r, u_ff, _ = experiment_signals(cfg)
    return r, np.gradient(r) * cfg.fs, u_ff


@pytest.mark.parametrize('duration, period, test', [
    (0.6, None, 'tracking'),       # two periods and a part (the default 0.27 s period)
    (0.27, None, 'tracking'),      # about one period: the pad to the final rest position
    (1.37, 0.5, 'tracking'),
    (0.05, None, 'precision'),
])
@pytest.mark.parametrize('block', [2, 999, 8192])
def test_blocks_equal_the_one_shot_arrays_to_the_bit(duration, period, test, block):
    cfg = ExperimentConfig(test=test, duration=duration, fs=10e3, skip_s=0.0, period=period)
    r, v, ff = one_shot(cfg)
    s = ReferenceStream(cfg, block=block)
    assert s.n == r.size
    got = np.array([s[k] for k in range(s.n)])
    np.testing.assert_array_equal(got[:, 0], r)
    np.testing.assert_array_equal(got[:, 1], v)
    np.testing.assert_array_equal(got[:, 2], ff)
    assert s[s.n] == s[s.n + 12345] == (r[-1], 0.0, ff[-1])     # held after the run
    assert len(s._cache) <= 2


def test_any_order_of_access_gives_the_same_values():
    """Back to sample 0 (a stage restart), far ahead (a trajectory restart), back and forth."""
    cfg = ExperimentConfig(test='tracking', duration=1.0, fs=10e3, skip_s=0.0)
    r, v, ff = one_shot(cfg)
    s = ReferenceStream(cfg, block=1000)
    rng = np.random.default_rng(3)
    for k in [9999, 0, 5000, 4999, 1, 9998, 3000] + rng.integers(0, s.n, 200).tolist():
        assert s[k] == (r[k], v[k], ff[k]), k
    assert len(s._cache) <= 2


def test_memory_of_a_3600_s_reference_is_that_of_a_10_s_one():
    """
    Peak traced memory of computing every block of 3600 s and of 10 s.

    (The node keeps the newest two blocks as lists for fast scalar access:
    bounded by the block, see the cache checks above.)

    At 2.5 kHz (the feedforward low-pass needs fs > 2 kHz) to keep the run
    short; the bound is what matters: the one-shot arrays of 3600 s would be
    3 x 9e6 doubles = 216 MB.  The two peaks hold the same things (one
    triangle period, the filter, one block), so they may differ by
    allocator noise only: 10 % of the 10 s peak.
    """
    def peak(duration):
        cfg = ExperimentConfig(test='tracking', duration=duration, fs=2500.0, skip_s=0.0)
        tracemalloc.start()
        try:
            s = ReferenceStream(cfg)
            for c in range(-(-s.n // s.block)):
                r, v, ff = s.arrays(c)
            return tracemalloc.get_traced_memory()[1], s.n, (r[-1], v[-1], ff[-1])
        finally:
            tracemalloc.stop()

    short, n_short, _ = peak(10.0)
    long_, n_long, last = peak(3600.0)
    assert n_long == 360 * n_short
    assert long_ <= 1.1 * short, (long_, short)
    assert long_ < 0.01 * 3 * 8 * n_long                       # far below the arrays' size
    assert np.isfinite(last).all()


def test_bad_block_names_the_parameter():
    cfg = ExperimentConfig(test='tracking', duration=0.1, fs=10e3, skip_s=0.0)
    for bad in (1, 0, 2.5, True):
        with pytest.raises(ParameterError, match='block must be an integer >= 2'):
            ReferenceStream(cfg, block=bad)
