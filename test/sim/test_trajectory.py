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

"""Fourth-order trajectory: make4 timing, the two formulations, the triangle."""
from __future__ import annotations

import math

from cglp_core.sim.trajectory import (
    boxcar_profile,
    DEFAULT_A,
    DEFAULT_D,
    DEFAULT_J,
    DEFAULT_V,
    evaluate,
    make4,
    profile,
    triangle,
)
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

BOUND_OF = {'velocity': 'vel', 'acceleration': 'acc', 'jerk': 'jerk', 'snap': 'snap'}
SIGNALS = ('pos', 'vel', 'acc', 'jerk', 'snap')
EPS = np.finfo(float).eps


def _check_timing(tm, dist, bounds, ts):
    """Properties every make4 result must have, against independent closed forms."""
    t1, t2, t3, t4 = tm.t
    assert min(tm.t) >= 0.0 and t1 > 0.0
    # sums of <= 15 positive terms: 16 eps
    assert tm.duration == pytest.approx(8 * t1 + 4 * t2 + 2 * t3 + t4, rel=16 * EPS)
    # the moving-average identity: distance = snap * T1 T2 T3 T4 (ends exactly on target);
    # make4's quotient and this product are 8 roundings: 8 eps
    T1, T2, T3, T4 = t1, t1 + t2, 2 * t1 + t2 + t3, 4 * t1 + 2 * t2 + t3 + t4
    assert tm.snap * T1 * T2 * T3 * T4 == pytest.approx(abs(dist), rel=8 * EPS)
    peaks = {'snap': tm.snap, 'jerk': tm.snap * T1, 'acceleration': tm.snap * T1 * T2,
             'velocity': tm.snap * T1 * T2 * T3}
    for name, bound in bounds.items():
        assert peaks[name] <= bound * (1 + 1e-9), name
    if ts == 0.0:
        for name in tm.limits:
            assert peaks[name] == pytest.approx(bounds[name], rel=1e-9), name
    else:
        for x in tm.t:
            assert abs(x / ts - round(x / ts)) < 1e-6
    # a phase exists only if the bound it holds is reached
    for x, name in zip((t2, t3, t4), ('jerk', 'acceleration', 'velocity')):
        if x > 0.0:
            assert name in tm.limits


def test_default_move_has_every_phase_and_hits_every_bound():
    tm = make4(1e-3, DEFAULT_V, DEFAULT_A, DEFAULT_J, DEFAULT_D, 1e-4)
    # whole samples n ts: one rounding each; a sample more is 1e-4 s
    assert tm.t == pytest.approx((5e-3, 5e-3, 5e-3, 65e-3), abs=4 * EPS * 65e-3)
    assert tm.limits == ('snap', 'jerk', 'acceleration', 'velocity')
    traj = profile(tm, 10e3)
    peaks = traj.peaks()
    for name, attr in BOUND_OF.items():
        assert peaks[name] == pytest.approx(tm.bounds[name], rel=1e-9)


@pytest.mark.parametrize('dist, v, a, j, d, limits', [
    (1e-6, 0.01, 0.5, 50, 1e4, ('snap',)),                           # tiny move: snap only
    (1e-4, 0.01, 0.5, 50, 1e4, ('snap', 'jerk')),
    (1e-3, 1.0, 0.5, 50, 1e4, ('snap', 'jerk', 'acceleration')),
    (1e-3, 5e-3, 0.5, 50, 1e4, ('snap', 'jerk', 'velocity')),
    (1e-3, 0.01, 0.5, 1e4, 1e4, ('snap', 'acceleration', 'velocity')),  # jerk never binds
    (1e-3, 1e-4, 100, 1e4, 1e4, ('snap', 'velocity')),
])
def test_limiting_bounds_are_reached_exactly_in_continuous_time(dist, v, a, j, d, limits):
    bounds = {'velocity': v, 'acceleration': a, 'jerk': j, 'snap': d}
    tm = make4(dist, v, a, j, d, 0.0)
    assert tm.limits == limits
    _check_timing(tm, dist, bounds, 0.0)
    # and the sampled profile agrees with the closed-form peaks
    peaks = profile(tm, 1e6 / tm.duration).peaks()
    for name in limits:
        assert peaks[name] == pytest.approx(bounds[name], rel=1e-3 if name != 'snap' else 1e-9)


def test_profile_ends_at_target_at_rest_and_is_point_symmetric():
    tm = make4(-0.7e-3, 0.02, 0.8, 80, 2e4, 1e-4)
    tr = profile(tm, 10e3, start=0.2e-3)
    # the end is start + distance, one rounding (ulp 1e-19 m)
    assert tr.pos[0] == 0.2e-3 and tr.pos[-1] == pytest.approx(-0.5e-3, abs=4 * EPS * 0.5e-3)
    for name in ('vel', 'acc', 'jerk'):
        assert getattr(tr, name)[0] == 0.0 and getattr(tr, name)[-1] == 0.0
    assert tr.snap[-1] == 0.0
    # sign of distance: everything mirrors the positive move
    pos = profile(make4(0.7e-3, 0.02, 0.8, 80, 2e4, 1e-4), 10e3)
    for name in SIGNALS[1:]:
        np.testing.assert_array_equal(getattr(tr, name), -getattr(pos, name))
    # point symmetry about the midpoint: x(T - t) = p - x(t), v(T - t) = v(t), a(T - t) = -a(t)
    # two evaluations of the piecewise polynomials (a few dozen roundings each, of
    # terms no larger than the signal's peak) at t and at T - t, whose rounding
    # (eps T) moves x by v eps T <= 2 eps |p|: 64 eps of each signal's peak
    # (measured 3, 2 and 8 eps); the default rtol of 1e-7 is dropped, it
    # would hide a wrong sample near the peak
    rev = evaluate(tm, tm.duration - tr.t)
    bound = {name: 64 * EPS * np.max(np.abs(getattr(tr, name))) for name in SIGNALS}
    np.testing.assert_allclose(rev.pos, tm.distance - (tr.pos - 0.2e-3), rtol=0,
                               atol=bound['pos'])
    np.testing.assert_allclose(rev.vel, tr.vel, rtol=0, atol=bound['vel'])
    np.testing.assert_allclose(rev.acc, -tr.acc, rtol=0, atol=bound['acc'])


def test_discrete_snap_held_per_sample_integrates_to_the_profile():
    # whole-sample phases: a discrete quadruple integrator of the ZOH snap is exact
    ts = 1e-4
    tm = make4(1e-3, 0.013, 0.7, 60, 1.3e4, ts)
    tr = profile(tm, 1 / ts)
    x = np.zeros(4)  # pos, vel, acc, jerk
    out = [x[0]]
    for s in tr.snap[:-1]:
        x = x + np.array([x[1] * ts + x[2] * ts ** 2 / 2 + x[3] * ts ** 3 / 6 + s * ts ** 4 / 24,
                          x[2] * ts + x[3] * ts ** 2 / 2 + s * ts ** 3 / 6,
                          x[3] * ts + s * ts ** 2 / 2, s * ts])
        out.append(x[0])
    # a recursion against the closed-form profile: each of the n = 1121 steps rounds
    # <= 4 times terms no larger than the 1 mm stroke, and the velocity's own
    # accumulated error (n eps |v|) enters over n ts |v| = 1.5 mm of travel: n 4 eps
    # of 1 mm (1e-15 m; measured 1e-17 m). The default rtol of 1e-7 (1e-10 m at the
    # peak) is dropped: it, not atol, bounded most samples
    np.testing.assert_allclose(out, tr.pos, rtol=0, atol=len(out) * 4 * EPS * 1e-3)


def test_two_formulations_agree():
    for ts, fs in ((1e-4, 1e4), (0.0, 2e4)):
        tm = make4(1e-3, 0.011, 0.6, 70, 1.5e4, ts)
        a, b = profile(tm, fs), boxcar_profile(tm, fs)
        for name in SIGNALS:
            x, y = getattr(a, name), getattr(b, name)
            # the float64 polynomials carry 15 segments forward with 5 terms each,
            # against longdouble sums: ~150 roundings of the peak, 256 eps (measured
            # <= 24 eps); a one-sample shift is 1e-2 of the peak or more
            np.testing.assert_allclose(x, y, atol=256 * EPS * np.max(np.abs(x)), err_msg=name)


@settings(max_examples=60, deadline=None)
@given(dist=st.floats(1e-6, 1e-2), v=st.floats(1e-3, 1.0), a=st.floats(0.05, 50.0),
       j=st.floats(1.0, 1e4), d=st.floats(1e2, 1e6), sign=st.sampled_from([-1.0, 1.0]),
       ts=st.sampled_from([0.0, 1e-4, 2.5e-4]))
def test_make4_properties(dist, v, a, j, d, sign, ts):
    bounds = {'velocity': v, 'acceleration': a, 'jerk': j, 'snap': d}
    tm = make4(sign * dist, v, a, j, d, ts)
    _check_timing(tm, dist, bounds, ts)
    if ts > 0.0:
        # rounding up costs at most one sample per segment over the continuous optimum
        tc = make4(sign * dist, v, a, j, d, 0.0)
        assert tc.duration - 1e-12 <= tm.duration <= tc.duration + 15 * ts


@settings(max_examples=25, deadline=None)
@given(dist=st.floats(1e-5, 2e-3), v=st.floats(2e-3, 0.1), a=st.floats(0.1, 5.0),
       j=st.floats(10.0, 1e3), d=st.floats(1e3, 1e5), sign=st.sampled_from([-1.0, 1.0]))
def test_sampled_profile_properties(dist, v, a, j, d, sign):
    tm = make4(sign * dist, v, a, j, d, 1e-4)
    tr = profile(tm, 1e4)
    peaks = tr.peaks()
    for name, attr in BOUND_OF.items():
        assert peaks[name] <= tm.bounds[name] * (1 + 1e-9)
    assert tr.pos[-1] == sign * dist
    assert tr.vel[-1] == tr.acc[-1] == tr.jerk[-1] == 0.0
    # the samples before the end already land on the target to rounding error
    assert tr.pos[-2] == pytest.approx(sign * dist, rel=1e-3)
    b = boxcar_profile(tm, 1e4)
    for name in SIGNALS:
        x = getattr(tr, name)
        np.testing.assert_allclose(getattr(b, name), x, atol=1e-8 * np.max(np.abs(x)))


def _assert_continuous_joins(tr):
    # at a join the stage is at rest: pos, vel, acc, jerk continuous; check every sample
    # step against the local Taylor bound of the next derivative
    ts = 1 / tr.fs
    peak = tr.peaks()
    for name, nxt in (('pos', 'velocity'), ('vel', 'acceleration'), ('acc', 'jerk'),
                      ('jerk', 'snap')):
        jumps = np.abs(np.diff(getattr(tr, name)))
        assert np.max(jumps) <= peak[nxt] * ts * (1 + 1e-6), name


def test_triangle_default():
    tr = triangle(periods=3)
    assert tr.period == pytest.approx(0.27)
    assert tr.pos[0] == -0.5e-3 and tr.pos[-1] == -0.5e-3
    # polynomial sums of terms up to the 1 mm stroke: 16 eps of 1 mm
    assert np.max(tr.pos) == pytest.approx(0.5e-3, abs=16 * EPS * 1e-3)
    assert len(tr) == round(3 * 0.27 * 1e4) + 1
    n = round(tr.period * tr.fs)
    # every period, and the way back negated, is copied from one table of the move
    # up (triangle indexes it by phase): equal bits, where atol 1e-18 with the
    # default rtol of 1e-7 allowed 5e-11 m
    np.testing.assert_array_equal(tr.pos[:n], tr.pos[n:2 * n])
    np.testing.assert_array_equal(tr.pos[n // 2:n], -tr.pos[:n // 2])
    assert tr.vel[0] == tr.acc[0] == tr.jerk[0] == 0.0
    _assert_continuous_joins(tr)
    # a 2 s run holds several periods
    assert 2.0 / tr.period > 5


def test_triangle_with_period_and_dwell():
    tr = triangle(period=0.4, dwell=0.02, periods=2, fs=10e3)
    assert tr.period == pytest.approx(0.4)
    n_half = 2000
    move = round(tr.timing.duration * 1e4)
    assert move <= n_half - 200
    # rests at the top for at least the dwell
    top = np.flatnonzero(tr.pos == 0.5e-3)
    assert top.size >= 200
    assert tr.timing.bounds['velocity'] < DEFAULT_V  # a slower period needs less velocity
    _assert_continuous_joins(tr)
    # the velocity bound found is the lowest that fits: a bit lower does not
    slower = make4(1e-3, tr.timing.bounds['velocity'] * 0.99, DEFAULT_A, DEFAULT_J, DEFAULT_D,
                   1e-4)
    assert slower.duration > (n_half - 200) * 1e-4


def test_triangle_peaks_match_timing():
    tr = triangle(v=0.02, a=1.0, j=200.0, d=5e4, periods=1)
    peaks = tr.peaks()
    for name in ('velocity', 'acceleration', 'jerk', 'snap'):
        assert peaks[name] == pytest.approx(tr.timing.peaks[name], rel=1e-6)
    assert peaks['position'] == pytest.approx(0.5e-3)


@pytest.mark.parametrize('kwargs, name', [
    ({'distance': 0.0}, 'distance'), ({'distance': math.inf}, 'distance'),
    ({'distance': math.nan}, 'distance'), ({'v': 0.0}, 'v'), ({'a': -1.0}, 'a'),
    ({'j': math.nan}, 'j'), ({'d': 0.0}, 'd'), ({'ts': -1e-4}, 'ts'), ({'ts': math.inf}, 'ts'),
])
def test_make4_bad_input(kwargs, name):
    args = {'distance': 1e-3, 'v': 0.01, 'a': 0.5, 'j': 50.0, 'd': 1e4, 'ts': 1e-4}
    args.update(kwargs)
    with pytest.raises(ValueError, match=rf'^{name} '):
        make4(**args)


@pytest.mark.parametrize('kwargs, name', [
    ({'amplitude_pp': 0.0}, 'amplitude_pp'), ({'dwell': -1.0}, 'dwell'),
    ({'periods': 0}, 'periods'), ({'period': 0.01}, 'period'), ({'fs': 0.0}, 'fs'),
    ({'period': 0.3, 'v': 0.01}, 'give either'),
])
def test_triangle_bad_input(kwargs, name):
    with pytest.raises(ValueError, match=rf'^{name}'):
        triangle(**kwargs)
