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

"""The real-time kernel (cglp_core.runtime.controller.RuntimeController)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

from cglp_core.design import design_from_params
from cglp_core.runtime.controller import RuntimeController
from cglp_core.sim.simulate import LTIPlant
import control
import numpy as np
import pytest

FS = 10e3
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture(scope='module')
def gsore():
    return design_from_params('cglp-gsore', 0.4)


@pytest.fixture(scope='module')
def ri0():
    return design_from_params('ri', 0.0)


def _reference_run(dc, e, u_min=-np.inf, u_max=np.inf):
    """Run the documented per-sample rule in plain numpy (no anti-windup)."""
    x = np.zeros(dc.n_states)
    last = 0.0
    out, resets = [], 0
    for v in e:
        if v != 0.0:
            sg = np.sign(v)
            if last != 0.0 and sg != last:
                x = dc.reset_vector * x
                resets += 1
            last = sg
        out.append(min(max(dc.C @ x + dc.D * v, u_min), u_max))
        x = dc.A @ x + dc.B * v
    return np.array(out), resets


# ------------------------------------------------------------------ reset rule
@pytest.mark.parametrize('seq,resets', [
    ([1, 0, 0, -1], 1),          # zeros between opposite signs: exactly one reset
    ([1, 0, 1], 0),              # touching zero is not a crossing
    ([0, 0, 1, -1], 1),          # leading zeros: no previous sign
    ([1, -1, 1, -1], 3),
    ([1, 0, -1, 0, 0, 1, 1], 2),
    ([-1, -2, 0, 0, 0, -3], 0),
    ([0, 0, 0], 0),
])
@pytest.mark.parametrize('backend', ['numba', 'python'])
def test_reset_rule(ri0, seq, resets, backend):
    rc = RuntimeController(ri0, backend=backend, u_min=-np.inf, u_max=np.inf)
    e = 1e-6 * np.asarray(seq, dtype=float)
    u = np.array([rc.step(v) for v in e])
    assert rc.reset_count == resets
    expected, n_ref = _reference_run(rc.discrete, e)
    assert n_ref == resets
    # the same rule in another order of operations: C x + D e sums 4 terms of up
    # to 10 |u| (measured) after <= 7 steps of A x + B e, 4 * 10 * 7 < 512 eps
    # (measured 1 eps); a missed or extra reset changes u by O(1)
    np.testing.assert_allclose(u, expected, rtol=512 * np.finfo(float).eps, atol=1e-18)


def test_reset_happens_once_and_acts_on_the_reset_states(ri0):
    rc = RuntimeController(ri0, u_min=-np.inf, u_max=np.inf)
    for v in (1e-6, 2e-6, 0.0, 0.0):
        rc.step(v)
    x_before = rc.get_state()
    assert x_before[0] != 0.0
    rc.step(-1e-6)
    assert rc.reset_count == 1
    # gamma = 0: the integrator restarted from zero at that sample
    dc = rc.discrete
    x_reset = dc.reset_vector * x_before
    # a matrix-vector product's roundoff bound: n eps |A| |x| (n = 3 states, + B e)
    bound = 8 * np.finfo(float).eps * (np.abs(dc.A) @ np.abs(x_reset) + np.abs(dc.B) * 1e-6)
    assert np.all(np.abs(rc.get_state() - (dc.A @ x_reset + dc.B * -1e-6)) <= bound)


# ------------------------------------------------------------------ backends
def test_numba_equals_python_on_random_input(gsore):
    rng = np.random.default_rng(7)
    n = 100_000
    # slow random walk + noise: resets, saturation and anti-windup all active
    e = np.cumsum(rng.standard_normal(n)) * 3e-8 + rng.standard_normal(n) * 3e-6
    u_ff = rng.uniform(-3, 3, n)
    for aw in ('conditional', 'back-calculation', 'none'):
        a = RuntimeController(gsore, backend='numba', anti_windup=aw, u_min=-10.0, u_max=10.0)
        b = RuntimeController(gsore, backend='python', anti_windup=aw, u_min=-10.0, u_max=10.0)
        ua = a.step_many(e, u_ff)
        ub = b.step_many(e, u_ff)
        # the same kernel functions, once compiled by numba (no fastmath: no
        # reassociation, no FMA contraction), so the same IEEE operations in the
        # same order: the same bits. No roundoff budget applies: one ulp of
        # difference could flip one of the >1000 resets and move u by volts
        np.testing.assert_array_equal(ua, ub)
        np.testing.assert_array_equal(a.get_state(), b.get_state())
        assert a.reset_count == b.reset_count > 1000
        assert np.mean(np.abs(ua) == 10.0) > 0.05   # saturation was exercised


def test_step_equals_step_many(gsore):
    e = np.random.default_rng(1).standard_normal(2000) * 1e-5
    a = RuntimeController(gsore)
    b = RuntimeController(gsore)
    np.testing.assert_array_equal([a.step(v) for v in e], b.step_many(e))
    assert a.reset_count == b.reset_count
    assert a.saturated == b.saturated and a.last_unsaturated == b.last_unsaturated


@pytest.mark.parametrize('element', ['linear', 'cglp-gfore', 'cglp-gsore', 'ri'])
def test_gamma_one_equals_sampled_linear_pid(element):
    design = design_from_params(element, 1.0)
    rc = RuntimeController(design, u_min=-np.inf, u_max=np.inf)
    n = 3000
    rng = np.random.default_rng(3)
    e = np.convolve(rng.standard_normal(n), np.ones(20) / 20, 'same') * 1e-6
    u = rc.step_many(e)
    # python-control's Tustin of each block, in series
    pid_d = None
    for blk in [control.ss(*[getattr(design.controller.reset_element, m)
                             for m in 'ABCD'])] + list(design.controller.linear_blocks):
        d = control.sample_system(blk, 1 / FS, method='tustin')
        pid_d = d if pid_d is None else control.series(pid_d, d)
    ref = control.forced_response(pid_d, np.arange(n) / FS, e).outputs
    np.testing.assert_allclose(u, ref, rtol=1e-9, atol=1e-9 * np.max(np.abs(ref)))


def test_saturation_flags(gsore):
    rc = RuntimeController(gsore, u_min=-2.0, u_max=3.0)
    u = rc.step(1.0)
    assert u == 3.0 and rc.saturated and rc.last_unsaturated > 3.0
    rc.reset()
    u = rc.step(-1.0, u_ff=0.5)
    assert u == -2.0 and rc.saturated
    rc.reset()
    u = rc.step(1e-9, u_ff=0.25)
    assert not rc.saturated and u == rc.last_unsaturated


# ------------------------------------------------------------------ anti-windup
def _saturated_step(design, aw):
    """0.8 mm step from rest through a 10 V amplifier: (overshoot, settle time, max |u|)."""
    rc = RuntimeController(design, anti_windup=aw, u_min=-10.0, u_max=10.0)
    plant = LTIPlant(None, FS)
    target, n = 0.8e-3, 4000
    y = plant.measure()
    ys, us = [], []
    for _ in range(n):
        u = rc.step(target - y)
        us.append(u)
        y = plant.step(u)
        ys.append(y)
    ys = np.array(ys)
    outside = np.flatnonzero(np.abs(ys - target) > 0.01 * target)
    settle = (outside[-1] + 1) / FS if outside.size else 0.0
    return (ys.max() - target) / target, settle, np.max(np.abs(us))


@pytest.mark.parametrize('element,gamma', [('linear', None), ('cglp-gfore', 0.0),
                                           ('cglp-gsore', 0.4)])
def test_anti_windup_on_saturated_step(element, gamma):
    design = design_from_params(element, gamma)
    over_none, settle_none, umax = _saturated_step(design, 'none')
    assert umax == 10.0
    assert over_none > 0.3          # windup: > 30 % overshoot without anti-windup
    for aw in ('conditional', 'back-calculation'):
        over, settle, umax = _saturated_step(design, aw)
        assert umax <= 10.0
        assert over < 0.4 * over_none
        assert settle < 0.75 * settle_none


def test_back_calculation_gain_validation(gsore):
    with pytest.raises(ValueError, match='aw_gain'):
        RuntimeController(gsore, anti_windup='back-calculation', aw_gain=2 * FS)
    with pytest.raises(ValueError, match='aw_gain'):
        RuntimeController(gsore, anti_windup='back-calculation', aw_gain=-1.0)


# ------------------------------------------------------------------ bumpless gamma
def _loop_with_switch(design, gamma_new, k_switch, naive=False, n=3000):
    rc = RuntimeController(design)
    plant = LTIPlant(None, FS)
    t = np.arange(n) / FS
    r = 2e-4 * np.sin(2 * np.pi * 5 * t)
    y = plant.measure()
    us = []
    for k in range(n):
        if k == k_switch:
            if naive:
                x = rc.get_state()
                rc = RuntimeController(design_from_params(design.element, gamma_new))
                rc.set_state(x)
            else:
                rc.set_gamma(gamma_new)
        u = rc.step(r[k] - y)
        us.append(u)
        y = plant.step(u)
    return np.array(us), rc


@pytest.mark.parametrize('element', ['cglp-gsore', 'cglp-gfore', 'ri'])
def test_bumpless_gamma_change(element):
    design = design_from_params(element, 0.8)
    k0 = 1500
    u_base, _ = _loop_with_switch(design, 0.8, -1)          # no switch
    u, rc = _loop_with_switch(design, 0.2, k0)
    assert rc.gamma == 0.2 and rc.design.gamma == 0.2
    du_base = np.abs(np.diff(u_base))
    local = np.max(du_base[k0 - 20:k0 + 20])     # normal change around the switch time
    normal = np.max(du_base[:k0])                # largest normal change (a reset) before it
    # the switch sample gives the old controller's command: no jump
    # up to roundoff: C x + D e of the old and of the bumpless new state are two
    # sums of <= 8 terms that reach ~700 |u| here (ri; measured at the switch),
    # so 2 * 8 * 1e3 eps = 3.6e-12 relative (measured 4e-14); the naive switch jumps 2.5 V
    assert u[k0] == pytest.approx(u_base[k0], rel=2 * 8 * 1e3 * np.finfo(float).eps)
    assert abs(u[k0] - u[k0 - 1]) <= local
    # then the new dynamics act from the kept states: nothing beyond a normal change
    du = np.abs(np.diff(u[k0:k0 + 50]))
    assert np.max(du) <= 0.1 * normal
    assert np.max(du) < 0.1                       # V
    # the redesign kept the procedure's targets
    ref = design_from_params(element, 0.2)
    assert rc.design.kp == pytest.approx(ref.kp, rel=1e-9)
    assert rc.design.scale_a == pytest.approx(ref.scale_a, rel=1e-9)
    # without the integrator correction the same switch jumps
    u_naive, _ = _loop_with_switch(design, 0.2, k0, naive=True)
    assert abs(u_naive[k0] - u_naive[k0 - 1]) > 10 * np.max(du)


def test_set_gamma_bad_input_leaves_controller_unchanged(gsore):
    rc = RuntimeController(gsore)
    rc.step(1e-6)
    x = rc.get_state()
    for bad in (1.5, float('nan'), 'x'):
        with pytest.raises(ValueError, match='gamma'):
            rc.set_gamma(bad)
    assert rc.gamma == 0.4
    np.testing.assert_array_equal(rc.get_state(), x)
    lin = RuntimeController(design_from_params('linear'))
    with pytest.raises(ValueError, match='linear'):
        lin.set_gamma(0.5)


def test_bandwidth_goal_redesign_keeps_g_pre():
    design = design_from_params('cglp-gfore', 0.6, goal='bandwidth')
    rc = RuntimeController(design)
    rc.set_gamma(0.2)
    ref = design_from_params('cglp-gfore', 0.2, goal='bandwidth')
    assert rc.design.wc == pytest.approx(ref.wc, rel=1e-6)
    assert rc.design.g_pre_db == pytest.approx(design.g_pre_db, abs=1e-6)


# ------------------------------------------------------------------ API / validation
def test_bad_inputs_raise_and_keep_state(gsore):
    rc = RuntimeController(gsore)
    rc.step(1e-6)
    x, count = rc.get_state(), rc.reset_count
    for e, uff in ((float('nan'), 0.0), (float('inf'), 0.0), (0.0, float('nan'))):
        with pytest.raises(ValueError, match='finite'):
            rc.step(e, uff)
    with pytest.raises(ValueError, match='e must'):
        rc.step_many([1.0, float('nan')])
    with pytest.raises(ValueError, match='u_ff'):
        rc.step_many([1.0, 2.0], [0.0])
    with pytest.raises(ValueError, match='x must'):
        rc.set_state(np.zeros(2))
    np.testing.assert_array_equal(rc.get_state(), x)
    assert rc.reset_count == count


@pytest.mark.parametrize('kwargs,match', [
    ({'u_min': 1.0, 'u_max': -1.0}, 'u_min'), ({'anti_windup': 'clamp'}, 'anti_windup'),
    ({'backend': 'cuda'}, 'backend'), ({'fs': -1.0}, 'fs'), ({'method': 'euler'}, 'method'),
    ({'u_max': float('nan')}, 'u_max'),
])
def test_constructor_validation(gsore, kwargs, match):
    with pytest.raises(ValueError, match=match):
        RuntimeController(gsore, **kwargs)


def test_from_params_and_state_roundtrip():
    rc = RuntimeController.from_params('cglp-gfore', 0.3, wc_hz=120.0, pm_deg=40.0, fs=5e3,
                                       method='zoh')
    assert rc.fs == 5e3 and rc.discrete.method == 'zoh'
    assert rc.design.wc_hz == pytest.approx(120.0)
    assert rc.design.pm_deg == pytest.approx(40.0, abs=1e-6)
    rc.step_many(np.random.default_rng(0).standard_normal(100) * 1e-6)
    x = rc.get_state()
    rc.reset()
    assert rc.reset_count == 0 and not np.any(rc.get_state())
    rc.set_state(x)
    np.testing.assert_array_equal(rc.get_state(), x)


# ------------------------------------------------------------------ numba lazy + cache
_PROBE = textwrap.dedent("""
    import json, sys, time, warnings
    t0 = time.perf_counter()
    import cglp_core.runtime.controller as rt
    lazy = 'numba' not in sys.modules
    design = rt.design_from_params('cglp-gsore', 0.4)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        rc = rt.RuntimeController(design)
        rc2 = rt.RuntimeController(design)
    t1 = time.perf_counter()
    rc.step(1e-6)
    t2 = time.perf_counter()
    for _ in range(1000):
        rc.step(1e-6)
    t3 = time.perf_counter()
    from cglp_core._jit import jit
    stats = {}
    if rc.backend == 'numba':
        d = jit(rt.controller_step)
        stats = {'hits': sum(d.stats.cache_hits.values()),
                 'misses': sum(d.stats.cache_misses.values())}
    print(json.dumps({'lazy': lazy, 'backend': rc.backend, 'numba_loaded': 'numba' in sys.modules,
                      'warnings': [str(w.message) for w in caught
                                   if issubclass(w.category, RuntimeWarning)],
                      'build_s': t1 - t0, 'first_step_s': t2 - t1,
                      'step_us': (t3 - t2) / 1000 * 1e6, **stats}))
""")


def _probe(env_extra=None):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get('PYTHONPATH', ''))
    env.update(env_extra or {})
    out = subprocess.run([sys.executable, '-c', _PROBE], capture_output=True, text=True,
                         env=env, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_warm_start_loads_compiled_kernels_from_cache(gsore):
    RuntimeController(gsore).step(1e-6)       # make sure the cache exists
    info = _probe()
    assert info['lazy'] is True               # importing cglp_core does not import numba
    assert info['backend'] == 'numba'
    assert info['misses'] == 0 and info['hits'] >= 1   # no compilation in a fresh process
    print(f"warm start: build {info['build_s'] * 1e3:.0f} ms, first step "
          f"{info['first_step_s'] * 1e6:.0f} us, then {info['step_us']:.2f} us/step")


def test_works_without_numba_and_warns_once():
    info = _probe({'CGLP_NO_NUMBA': '1'})
    assert info['backend'] == 'python'
    assert len([w for w in info['warnings'] if 'numba' in w]) == 1


def test_simulate_applies_a_pending_gamma_change_at_the_first_sample():
    from cglp_core.design import design_same_bandwidth
    from cglp_core.runtime.controller import RuntimeController
    from cglp_core.sim.experiment import experiment_signals, ExperimentConfig
    from cglp_core.sim.simulate import simulate
    cfg = ExperimentConfig('tracking', duration=0.2)
    r, u_ff, noise = experiment_signals(cfg)
    switched = RuntimeController(design_same_bandwidth('cglp-gfore', 0.8))
    switched.set_gamma(0.2)
    direct = RuntimeController(design_same_bandwidth('cglp-gfore', 0.2))
    a = simulate(switched, r, u_ff, noise, y0=r[0])
    b = simulate(direct, r, u_ff, noise, y0=r[0])
    assert switched.discrete.gamma == 0.2
    np.testing.assert_allclose(a.u, b.u, atol=1e-9)


def test_default_back_calculation_gain_is_range_checked():
    from cglp_core.runtime.controller import RuntimeController
    with pytest.raises(ValueError, match=r'aw_gain \(default: the design wc\) must lie in'):
        RuntimeController.from_params('cglp-gfore', 0.5, wc_hz=2000.0,
                                      anti_windup='back-calculation')
    with pytest.raises(ValueError, match='aw_gain must be a number'):
        RuntimeController.from_params('cglp-gfore', 0.5, anti_windup='back-calculation',
                                      aw_gain='fast')


# ------------------------------------------------------------------ prepare / set_pending
def _sine_errors(n=400):
    return 2e-6 * np.sin(2 * np.pi * 50 * np.arange(n) / FS)


def test_prepare_gamma_is_pure_and_set_pending_equals_set_gamma(gsore):
    e = _sine_errors()
    a, b = RuntimeController(gsore), RuntimeController(gsore)
    ua, ub = a.step_many(e[:200]), b.step_many(e[:200])
    x = a.get_state()
    prepared = a.prepare_gamma(0.1)
    # no state change: same gamma, same state, nothing pending, the same next command
    assert a.gamma == 0.4 and prepared.gamma == pytest.approx(0.1)
    np.testing.assert_array_equal(a.get_state(), x)
    a.set_pending(prepared)
    b.set_gamma(0.1)
    assert a.gamma == b.gamma == pytest.approx(0.1)        # pending design reported
    ua = np.concatenate([ua, a.step_many(e[200:])])
    ub = np.concatenate([ub, b.step_many(e[200:])])
    np.testing.assert_array_equal(ua, ub)
    # a prepared result can be armed on another controller of the same structure
    c = RuntimeController(gsore)
    c.set_pending(prepared)
    assert c.gamma == pytest.approx(0.1)


def test_prepare_gamma_rejects_like_set_gamma_and_set_pending_checks_its_input(gsore):
    rc = RuntimeController(gsore)
    for bad in (1.5, float('nan'), 'x'):
        with pytest.raises(ValueError, match='gamma'):
            rc.prepare_gamma(bad)
        with pytest.raises(ValueError, match='gamma'):
            rc.check_gamma(bad)
    with pytest.raises(ValueError, match=r'\(-1, 1\]'):
        rc.check_gamma(-1.0)                              # CgLp: alpha unbounded
    lin = RuntimeController(design_from_params('linear'))
    with pytest.raises(ValueError, match='linear'):
        lin.check_gamma(0.5)
    with pytest.raises(ValueError, match='prepare_gamma'):
        rc.set_pending((rc.design, rc.discrete))
    other = RuntimeController(design_from_params('cglp-gfore', 0.5))
    with pytest.raises(ValueError, match='structure'):
        rc.set_pending(other.prepare_gamma(0.2))
    assert rc.gamma == 0.4


def test_prepare_gamma_in_a_thread_while_stepping(gsore):
    """The worker-thread use of the ROS node: the loop keeps stepping the old controller."""
    import threading
    e = _sine_errors(2000)
    rc, ref = RuntimeController(gsore), RuntimeController(gsore)
    box = {}
    worker = threading.Thread(target=lambda: box.setdefault('p', rc.prepare_gamma(0.2)))
    worker.start()
    us = [rc.step(v) for v in e[:1000]]
    worker.join()
    us += [rc.step(v) for v in e[1000:1500]]             # still the old controller
    rc.set_pending(box['p'])
    us += [rc.step(v) for v in e[1500:]]
    expected = list(ref.step_many(e[:1500]))
    ref.set_gamma(0.2)
    expected += list(ref.step_many(e[1500:]))
    assert us == expected


@pytest.mark.parametrize('backend', ['numba', 'python'])
def test_reset_rule_is_the_rule_controller_sample_applies(gsore, backend):
    """
    Check that reset_rule is the rule controller_sample writes out for speed.

    reset_rule (used at a gamma switch) must be the same rule: applying it first
    leaves nothing for the sample to do (it marks the sample decided).
    """
    from cglp_core._jit import jit
    from cglp_core.runtime.controller import controller_step, reset_rule
    rc = RuntimeController(gsore, u_min=-5.0, u_max=5.0)
    M, p, s0 = rc.packed
    n = rc.n_states
    step = jit(controller_step) if backend == 'numba' else controller_step
    rule = jit(reset_rule) if backend == 'numba' else reset_rule
    rng = np.random.default_rng(4)
    e = 1e-5 * rng.standard_normal(400)
    e[::7] = 0.0                                       # exact zeros: no reset, sign kept
    a, b = s0.copy(), s0.copy()
    resets = 0
    for v in e:
        u_a = step(M, p, a, v, 0.0)
        resets += rule(M, p, b, v, n)
        u_b = step(M, p, b, v, 0.0)                    # decided: no second reset
        assert u_a == u_b
        np.testing.assert_array_equal(a[:n + 8], b[:n + 8])   # all but the scratch
    assert resets == a[n + 1] > 50
