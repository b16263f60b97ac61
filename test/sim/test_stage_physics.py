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

"""Stage emulator physics against independent truth (python-control, closed forms)."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys

from cglp_core._jit import numba_available
from cglp_core.model.plant import stage_model
import control
import numpy as np
import pytest
import scipy.stats
from stage_sim import make_stage, nominal_plant, StageConfig
from stage_sim.physics import S_MEAS, stage_step_py
from stage_sim.presets import amplifier_limit

FS = 10e3
TS = 1 / FS
# identified model, SI: m x'' + c x' + k x = b u
M, C, K, B = 175.9, 7738.0, 1.361e6, 1.429e8 * 1e-6
EPS = np.finfo(float).eps
# roundoff a simulated step leaves grows by 1 / (1 - |p|) over the slow poles'
# decay, |p| = exp(-C / (2 M) TS): ~455 samples
DECAY = 1 / (1 - math.exp(-C / (2 * M) * TS))
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _zoh_response(G, u):
    """
    Simulate python-control's ZOH discretization of ``G``.

    Its transfer-function round trips cost ~1e-8 relative accuracy.
    """
    Gd = control.sample_system(G, TS, method='zoh')
    # output k of the stage is the position after step k, i.e. sample k + 1
    u = np.append(u, 0.0)
    return control.forced_response(Gd, np.arange(len(u)) * TS, u).outputs[1:]


def _state_matrices(mode):
    """Continuous (A, B) in states (x1, v1[, x2, v2]) from the documented physics."""
    if not mode:
        return np.array([[0, 1], [-K / M, -C / M]]), np.array([0, B / M])
    w = 2 * math.pi * 2500.0
    r = 0.2
    m1, m2, mu = (1 - r) * M, r * M, r * (1 - r) * M
    k2, c2 = w * w * mu, 2 * 0.02 * w * mu
    A = np.array([[0, 1, 0, 0],
                  [-(K + k2) / m1, -(C + c2) / m1, k2 / m1, c2 / m1],
                  [0, 0, 0, 1],
                  [k2 / m2, c2 / m2, -k2 / m2, -c2 / m2]])
    return A, np.array([0, B / m1, 0, 0])


def _exact_zoh_longdouble(mode, u):
    """Independent exact ZOH in extended precision: Taylor series with scaling and squaring."""
    L = np.longdouble
    A, Bv = _state_matrices(mode)
    n = A.shape[0]
    Maug = np.zeros((n + 1, n + 1), dtype=L)
    Maug[:n, :n] = A
    Maug[:n, n] = Bv
    Maug *= L(TS)
    squarings = max(0, int(np.ceil(np.log2(float(np.max(np.abs(Maug))) + 1e-300))) + 4)
    Ms = Maug / L(2.0) ** squarings
    E = np.eye(n + 1, dtype=L)
    term = np.eye(n + 1, dtype=L)
    for i in range(1, 30):
        term = term @ Ms / L(i)
        E = E + term
    for _ in range(squarings):
        E = E @ E
    Phi, Gam = E[:n, :n], E[:n, n]
    x = np.zeros(n, dtype=L)
    out = np.empty(len(u))
    for i, v in enumerate(u):
        x = Phi @ x + Gam * L(v)
        out[i] = float(x[0])
    return out


def _two_mass_tf(f_mode, zeta, r):
    """Collocated two-mass model, built from the documented parameter mapping."""
    w = 2 * math.pi * f_mode
    mu = r * (1 - r) * M           # reduced mass
    k2, c2 = w * w * mu, 2 * zeta * w * mu
    m1, m2 = (1 - r) * M, r * M
    s = control.tf('s')
    z = m2 * s ** 2 + c2 * s + k2
    den = (m1 * s ** 2 + (C + c2) * s + K + k2) * z - (c2 * s + k2) ** 2
    return control.minreal(B * z / den, verbose=False)


def test_nominal_plant_is_the_design_model():
    G = nominal_plant()
    assert isinstance(G, control.TransferFunction)
    np.testing.assert_allclose(G.num[0][0], [B])
    np.testing.assert_allclose(G.den[0][0], [M, C, K])
    assert float(G.dcgain()) == pytest.approx(1.429e8 / 1.361e6 * 1e-6)
    assert stage_model().num[0][0] == pytest.approx(G.num[0][0])
    cfg = make_stage('nominal').config
    assert cfg.integrator == 'zoh' and cfg.linear
    assert (cfg.quantization, cfg.saturation, cfg.delay, cfg.noise_amplitude, cfg.end_stop,
            cfg.mode_frequency, cfg.hardening) == (0.0, math.inf, 0, 0.0, math.inf, 0.0, 0.0)


def test_nominal_step_response_matches_model():
    stage = make_stage('nominal')
    n = 3000
    y = stage.run(np.full(n, 2.0))
    # a held step is exact at the samples: compare with the continuous step response
    t = np.arange(n + 1) * TS
    truth = 2.0 * control.step_response(nominal_plant(), t).outputs[1:]
    # two float64 exact ZOHs (python-control's through tf -> ss -> expm): a few
    # eps a step, grown by DECAY, i.e. ~1e-12; a half-sample shift is ~4e-3 off
    np.testing.assert_allclose(y, truth, rtol=0,
                               atol=16 * EPS * DECAY * 2.0 * float(nominal_plant().dcgain()))


@pytest.mark.parametrize('mode', [False, True])
def test_rk4_matches_exact_zoh_when_effects_are_off(mode):
    rng = np.random.default_rng(3)
    u = np.repeat(rng.uniform(-3, 3, 200), 10)  # staircase with content up to ~1 kHz
    extra = {'mode_frequency': 2500.0} if mode else {}
    rk4 = make_stage('nominal', method='rk4', **extra).run(u)
    zoh = make_stage('nominal', **extra).run(u)
    truth = _exact_zoh_longdouble(mode, u)
    scale = np.max(np.abs(truth))
    # float64 against extended precision: a few eps a step grown by DECAY, and
    # with the mode times the stiffness ratio (K + k2) / K ~ 5e3 whose terms
    # cancel in x1's row (measured 1e-14 and 2.5e-12 of the scale)
    stiff = 1 + (2 * math.pi * 2500.0) ** 2 * 0.2 * 0.8 * M / K if mode else 1.0
    np.testing.assert_allclose(zoh, truth, rtol=0, atol=4 * EPS * DECAY * stiff * scale)
    # RK4's local error (w h)^5 / 5! of the 14 Hz resonance (4e-13) summed over
    # DECAY: 2e-10 (a second-order method: 5e-5); the 2.5 kHz mode has w h = 1.6
    # and takes 1e-6 (measured 2.4e-8)
    tol = (2 * math.pi * 14.0 * TS) ** 5 / 120 * DECAY if not mode else 1e-6
    np.testing.assert_allclose(rk4, truth, rtol=0, atol=tol * scale)
    # and the transfer functions of the design model / the documented two-mass model
    G = _two_mass_tf(2500.0, 0.02, 0.2) if mode else nominal_plant()
    np.testing.assert_allclose(zoh, _zoh_response(G, u), rtol=0, atol=1e-7 * scale)


def test_quantization_to_100nm():
    stage = make_stage('nominal', quantization=100e-9)
    for x in np.linspace(-0.5e-3, 0.5e-3, 1237):
        stage.reset(x)
        y = stage.measure()
        assert abs(y - x) <= 50e-9 * (1 + 1e-9)
        assert abs(y / 100e-9 - round(y / 100e-9)) < 1e-6
    stage.reset(0.12345e-3)
    # the reading n q is one rounding (ulp 3e-20 m) off the literal; 1e-15 m
    # still is 1e-8 of a quantum
    assert stage.measure() == pytest.approx(0.1235e-3, abs=1e-15)
    # while moving too: the reading is the rounded true position
    stage.reset(0.0)
    for _ in range(500):
        stage.step(3.0)
        assert stage.measure() == pytest.approx(round(stage.position() / 100e-9) * 100e-9,
                                                abs=1e-15)


def test_saturation_at_10V():
    sat = make_stage('nominal', saturation=10.0)
    free = make_stage('nominal')
    for u in (20.0, -35.0):
        sat.reset(0.0)
        free.reset(0.0)
        for _ in range(300):
            sat.step(u)
            assert sat.saturated
            free.step(math.copysign(10.0, u))
            assert sat.position() == free.position()
    sat.step(9.999)
    assert not sat.saturated
    sat.step(-10.0)
    assert not sat.saturated  # the limit itself is not clipped


def test_end_stop_clamps_zeroes_velocity_and_counts():
    stage = make_stage('nominal', end_stop=0.5e-3)
    assert stage.config.integrator == 'rk4'
    u = K * 0.8e-3 / B  # would hold 0.8 mm without the stop
    steps_at_stop = 0
    for _ in range(3000):
        stage.step(u)
        assert stage.position() <= 0.5e-3
        if stage.at_end_stop:
            steps_at_stop += 1
            assert stage.position() == 0.5e-3 and stage.velocity() == 0.0
    assert steps_at_stop > 2000 and stage.end_stop_hits == 1
    # released, it leaves the stop; pushed again, it hits a second time
    for _ in range(300):
        stage.step(0.0)
    assert not stage.at_end_stop and stage.position() < 0.5e-3
    for _ in range(300):
        stage.step(-u)
    assert stage.position() == -0.5e-3 and stage.end_stop_hits == 2
    with pytest.raises(ValueError, match='position'):
        stage.reset(0.6e-3)


def test_hardening_changes_static_gain_as_documented():
    c = 0.08
    stage = make_stage('nominal', hardening=c)
    # static gain at the reference deflection is 1/(1 + c) of the centre's
    for x in (0.5e-3, -0.5e-3):
        # the same product and quotient (r = x / x_ref = +-1 exactly): 8 eps
        assert stage.holding_command(x) == pytest.approx(K * x * (1 + c) / B, rel=8 * EPS)
        stage.reset(0.0)
        stage.run(np.full(12000, stage.holding_command(x)))
        # the start-up transient left after 1.2 s, exp(-C / (2 M) 1.2 s) ~ 3e-12,
        # is what remains; without the (1 + c) the position is 7 % short
        assert stage.position() == pytest.approx(x, rel=1e-9)
    # the linear model's command settles short of the target: solve the cubic independently
    u = K * 0.5e-3 / B
    stage.reset(0.0)
    stage.run(np.full(12000, u))
    roots = np.roots([K * c / 0.5e-3 ** 2, 0.0, K, -B * u])
    x_ss = float(roots[np.argmin(np.abs(roots.imag))].real)
    assert stage.position() == pytest.approx(x_ss, rel=1e-9)   # transient: 3e-12 left
    assert 0.92 < x_ss / 0.5e-3 < 0.95  # ~7 % short at the end of the stroke
    # near the centre the gain is the nominal one
    assert stage.holding_command(1e-6) == pytest.approx(K * 1e-6 / B, rel=1e-6)


def test_hardening_raises_local_resonance():
    c = 0.08
    stage = make_stage('nominal', hardening=c)

    def damped_freq(x0):
        stage.reset(x0)
        y = stage.run(np.full(4000, stage.holding_command(x0) + 0.01)) - x0
        y -= np.mean(y[-1000:])
        zc = np.flatnonzero(np.diff(np.sign(y[:3000])) != 0)
        return 1 / (2 * np.mean(np.diff(zc)) * TS)

    def expected(x0):
        k_t = K * (1 + 3 * c * (x0 / 0.5e-3) ** 2)  # tangent stiffness
        return math.sqrt(k_t / M - (C / (2 * M)) ** 2) / (2 * math.pi)

    for x0 in (0.0, 0.5e-3):
        assert damped_freq(x0) == pytest.approx(expected(x0), rel=0.01)


@pytest.mark.parametrize('preset', ['nominal', 'spyder'])
def test_reset_anywhere_is_at_rest(preset):
    stage = make_stage(preset)
    for x0 in (-0.5e-3, 0.1234e-3, 0.5e-3):
        stage.reset(x0)
        assert stage.position() == x0 and stage.velocity() == 0.0
        u = stage.holding_command(x0)
        stage.run(np.full(5000, u))
        # a rounded holding command moves the rest point by a few eps (~1e-19 m):
        # 1e-15 m and 1e-12 m/s are far above that and catch a command 1e-11 off
        assert abs(stage.position() - x0) < 1e-15
        assert abs(stage.velocity()) < 1e-12
        assert stage.end_stop_hits == 0 and not stage.saturated


def _frf(stage, f, n=10000, tail=4000):
    k = np.arange(n)
    u = np.sin(2 * np.pi * f * k * TS)
    stage.reset(0.0)
    y = stage.run(u)
    # least squares fit of the steady state; the 14 Hz transient has decayed by e^-13.
    # Output k is the position after step k, at time (k + 1) T.
    kk = k[-tail:] + 1
    A = np.column_stack([np.sin(2 * np.pi * f * kk * TS), np.cos(2 * np.pi * f * kk * TS),
                         np.ones_like(kk, dtype=float)])
    a, b, _ = np.linalg.lstsq(A, y[-tail:], rcond=None)[0]
    return complex(a, b)


def test_second_mode_shows_up_in_frequency_response():
    G4 = control.sample_system(_two_mass_tf(2500.0, 0.02, 0.2), TS, method='zoh')
    G2 = control.sample_system(nominal_plant(), TS, method='zoh')
    fa = 2500.0 * math.sqrt(0.8)  # documented anti-resonance
    plain = make_stage('nominal')
    for method, tol in (('zoh', 1e-5), ('rk4', 1e-3)):
        mode = make_stage('nominal', mode_frequency=2500.0, method=method)
        for f in (100.0, 1000.0, fa, 2500.0, 3000.0):
            truth = complex(G4(np.exp(2j * np.pi * f * TS)))
            assert abs(_frf(mode, f) - truth) <= tol * abs(truth), (method, f)
    ratio = {f: abs(_frf(make_stage('nominal', mode_frequency=2500.0), f) / _frf(plain, f))
             for f in (100.0, fa, 2500.0)}
    assert ratio[100.0] == pytest.approx(1.0, abs=0.01)   # invisible below the bandwidth
    assert ratio[2500.0] > 5 and ratio[fa] < 0.3           # resonance and anti-resonance
    assert abs(_frf(plain, 100.0) - complex(G2(np.exp(2j * np.pi * 100.0 * TS)))) < 1e-5 * abs(
        _frf(plain, 100.0))


def test_rk4_converges_at_fourth_order_on_the_mode():
    truth = complex(control.sample_system(_two_mass_tf(2500.0, 0.02, 0.2), TS, method='zoh')(
        np.exp(2j * np.pi * 2500.0 * TS)))
    err = [abs(_frf(make_stage('nominal', mode_frequency=2500.0, method='rk4', substeps=n),
                    2500.0) - truth) for n in (10, 20)]
    assert err[0] / err[1] == pytest.approx(16.0, rel=0.15)


def test_delay_shifts_measurements_by_whole_samples():
    u = np.concatenate([np.zeros(5), np.full(200, 3.0), np.full(200, -1.0)])
    base = make_stage('spyder').run(u)
    for n in (1, 3, 17):
        stage = make_stage('spyder', delay=n)
        y = stage.run(u)
        np.testing.assert_array_equal(y[n:], base[:-n])
        # before the first delayed sample arrives, the reading at reset
        np.testing.assert_array_equal(y[:n], make_stage('spyder').measure())


def test_delay_leaves_position_alone():
    u = np.full(300, 2.0)
    a, b = make_stage('spyder'), make_stage('spyder', delay=5)
    a.run(u)
    b.run(u)
    assert a.position() == b.position()


def test_noise_is_uniform_with_set_amplitude_and_seeded():
    amp = 5e-6
    stage = make_stage('nominal', noise_amplitude=amp, noise_seed=11)
    y = stage.run(np.zeros(20000))
    assert np.all(np.abs(y) <= amp)
    assert np.max(y) > 0.999 * amp and np.min(y) < -0.999 * amp
    assert abs(np.mean(y)) < 4 * amp / math.sqrt(3 * y.size)
    assert np.var(y) == pytest.approx(amp ** 2 / 3, rel=0.03)
    assert scipy.stats.kstest(y, 'uniform', args=(-amp, 2 * amp)).pvalue > 1e-3
    # consecutive samples independent
    assert abs(np.corrcoef(y[:-1], y[1:])[0, 1]) < 0.03
    # deterministic for a seed, restarted by reset, different for another seed
    again = make_stage('nominal', noise_amplitude=amp, noise_seed=11).run(np.zeros(20000))
    np.testing.assert_array_equal(y, again)
    stage.reset(0.0)
    np.testing.assert_array_equal(stage.run(np.zeros(100)), y[:100])
    other = make_stage('nominal', noise_amplitude=amp, noise_seed=12).run(np.zeros(100))
    assert not np.array_equal(other, y[:100])
    stage.reset(0.0, seed=12)
    np.testing.assert_array_equal(stage.run(np.zeros(100)), other)
    # measure() reads the sample; it does not draw new noise
    assert stage.measure() == stage.measure()


def _noisy_spyder():
    return make_stage('spyder', noise_amplitude=1e-6, noise_seed=5, delay=2)


def _command(n=3000):
    k = np.arange(n)
    return 6.0 * np.sin(2 * np.pi * 7.0 * k * TS) + 8.0 * (k % 700 < 40)


def test_python_step_and_python_kernel_give_the_same_numbers():
    u = _command()
    fast = _noisy_spyder().run(u)
    stage = _noisy_spyder()
    stepped = []
    for v in u:
        stage.step(v)
        stepped.append(stage.measure())
    np.testing.assert_array_equal(stepped, fast)
    # the uncompiled twin of the kernel is bit-identical too
    step_fn, state, params = _noisy_spyder().kernel()
    py = [stage_step_py(state, params, float(v)) for v in u[:500]]
    np.testing.assert_array_equal(py, fast[:500])


@pytest.mark.skipif(not numba_available(), reason='numba not installed')
@pytest.mark.parametrize('typed', [False, True])
def test_kernel_can_be_passed_into_compiled_code(typed):
    import numba
    from numba import types
    from stage_sim import step_signature

    def closed_loop(step_fn, state, params, ref, kp):
        y = state[S_MEAS]  # the reading at reset
        out = np.empty(ref.size)
        for k in range(ref.size):
            y = step_fn(state, params, kp * (ref[k] - y))
            out[k] = y
        return out

    if typed:  # first-class function type: the caller becomes cacheable
        arr = types.float64[::1]
        closed_loop = numba.njit(arr(types.FunctionType(step_signature()), arr, arr, arr,
                                     types.float64))(closed_loop)
    else:      # plain dispatcher argument
        closed_loop = numba.njit(closed_loop)
    ref = np.full(2000, 0.2e-3)
    stage = make_stage('spyder')
    step_fn, state, params = stage.kernel()
    compiled = closed_loop(step_fn, state, params, ref, 2e4)
    other = make_stage('spyder')
    y = other.measure()
    expected = []
    for r in ref:
        other.step(2e4 * (r - y))
        y = other.measure()
        expected.append(y)
    np.testing.assert_array_equal(compiled, expected)
    assert stage.position() == other.position()  # the kernel advanced the stage itself


def test_package_works_without_numba():
    u = _command(400)
    code = f"""
import sys, json, warnings
sys.modules['numba'] = None
with warnings.catch_warnings(record=True) as w:
    warnings.simplefilter('always')
    import stage_sim
    from cglp_core._jit import numba_available
    y = stage_sim.make_stage('spyder', noise_amplitude=1e-6, noise_seed=5,
                             delay=2).run({u.tolist()!r}).tolist()
print(json.dumps({{'numba': numba_available(),
                  'warned': any('numba' in str(x.message) for x in w), 'y': y}}))
"""
    out = subprocess.run([sys.executable, '-c', code], cwd=REPO, capture_output=True, text=True,
                         check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res['numba'] is False and res['warned']
    np.testing.assert_array_equal(res['y'], _noisy_spyder().run(u))


def test_spyder_preset_defaults():
    cfg = make_stage('spyder').config
    assert cfg.integrator == 'rk4' and cfg.substeps >= 10
    assert cfg.quantization == 100e-9 and cfg.saturation == 60.0
    assert cfg.hardening == 0.08 and cfg.end_stop == 1e-3
    assert cfg.mode_frequency > 1000 and cfg.noise_amplitude == 0.0
    stage = make_stage('spyder')
    # the trajectory's ends are reachable within the amplifier range
    assert abs(stage.holding_command(0.5e-3)) < 10.0
    assert amplifier_limit('spyder') == 60.0 and amplifier_limit('nominal') == math.inf


@pytest.mark.parametrize('kwargs, name', [
    ({'fs': 0.0}, 'fs'), ({'hardening': -0.1}, 'hardening'), ({'hardening': 2.0}, 'hardening'),
    ({'hardening_ref': 0.0}, 'hardening_ref'), ({'mode_frequency': 50.0}, 'mode_frequency'),
    ({'mode_frequency': 6000.0}, 'mode_frequency'), ({'mode_damping': 0.0}, 'mode_damping'),
    ({'mode_mass_ratio': 1.0}, 'mode_mass_ratio'), ({'quantization': -1e-9}, 'quantization'),
    ({'saturation': 0.0}, 'saturation'), ({'delay': -1}, 'delay'), ({'delay': 1.5}, 'delay'),
    ({'noise_amplitude': math.nan}, 'noise_amplitude'), ({'noise_seed': -1}, 'noise_seed'),
    ({'end_stop': 0.0}, 'end_stop'), ({'substeps': 5}, 'substeps'),
    ({'method': 'euler'}, 'method'),
    ({'method': 'zoh', 'hardening': 0.1}, 'method'),
])
def test_config_validation_names_parameter(kwargs, name):
    with pytest.raises(ValueError, match=rf'^{name}'):
        StageConfig(**kwargs)


def test_make_stage_and_step_reject_bad_input():
    with pytest.raises(ValueError, match='preset'):
        make_stage('granite')
    with pytest.raises(ValueError, match='unknown stage parameter'):
        make_stage('nominal', stiffnes=1.0)
    with pytest.raises(ValueError, match='u_volts'):
        make_stage('nominal').step(math.nan)
    with pytest.raises(ValueError, match='position'):
        make_stage('nominal').reset(math.inf)


def test_importing_stage_sim_does_not_import_numba():
    code = ("import sys, stage_sim, stage_sim.physics; s = stage_sim.make_stage('spyder'); "
            "print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, '-c', code], cwd=REPO, capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == 'False'
