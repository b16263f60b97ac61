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

"""Offline closed-loop simulator, experiments, divergence and metrics."""
from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys

from cglp_core.design import design_from_params, GAMMAS
from cglp_core.model.describing_function import describing_function
from cglp_core.model.plant import stage_model
from cglp_core.runtime.controller import RuntimeController
from cglp_core.runtime.divergence import DivergenceMonitor
from cglp_core.sim.experiment import experiment_signals, ExperimentConfig
from cglp_core.sim.frf import element_response, make_element
from cglp_core.sim.metrics import DEFAULT_SKIP_S, metrics
from cglp_core.sim.simulate import linear_closed_loop, LTIPlant, measurement_noise, simulate
from cglp_ros.lab.experiments import run_experiment, run_sweep
import control
import numpy as np
import pytest
from scipy.signal import dlsim

FS = 10e3
EPS = np.finfo(float).eps
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture(scope='module')
def gsore():
    return design_from_params('cglp-gsore', 0.4)


# ------------------------------------------------------------------ linear truth
@pytest.mark.parametrize('element', ['linear', 'cglp-gsore', 'ri'])
def test_gamma_one_loop_equals_linear_closed_loop(element):
    design = design_from_params(element, 1.0)
    n = 20_000
    t = np.arange(n) / FS
    r = 1e-4 * np.sin(2 * np.pi * 7 * t) + 5e-5 * (t > 0.3)
    noise = measurement_noise(n, 5e-6, 3)
    u_ff = 0.1 * np.cos(2 * np.pi * 3 * t)
    res = simulate(design, r, u_ff, noise, u_min=-np.inf, u_max=np.inf, y0=0.0)
    # 1) python-control, built independently: e = S r - S P n - S P u_ff ...
    C = None
    blocks = [control.ss(*[getattr(design.controller.reset_element, m) for m in 'ABCD'])]
    for blk in blocks + list(design.controller.linear_blocks):
        d = control.sample_system(blk, 1 / FS, method='tustin')
        C = d if C is None else control.series(C, d)
    P = control.sample_system(control.ss(stage_model()), 1 / FS, method='zoh')
    # y = P (C (r - y - n) + u_ff) = SP (C (r - n) + u_ff), SP = P / (1 + P C), so
    # T = SP C; no memoryless system (NumPy 2.5 deprecates how python-control shapes one)
    SP = control.feedback(P, C)
    T = control.series(C, SP)
    y = (control.forced_response(T, t, r).outputs - control.forced_response(T, t, noise).outputs
         + control.forced_response(SP, t, u_ff).outputs)
    scale = np.max(np.abs(r))
    # python-control's tf/ss series and feedback realisation is another algorithm
    # (measured 1e-14 of the scale); 1e-9 still catches a one-sample shift (3e-3)
    np.testing.assert_allclose(res.e, r - y, rtol=0, atol=1e-9 * scale)
    # 2) scipy dlsim of linear_closed_loop (inputs r, n, u_ff; outputs e, u)
    cl = linear_closed_loop(RuntimeController(design).discrete)
    _, out, _ = dlsim((cl.A, cl.B, cl.C, cl.D, cl.dt), np.column_stack([r, noise, u_ff]))
    # the same discrete loop in another order of operations: a few eps a sample,
    # summed over the slowest closed-loop pole's decay 1 / (1 - |p|) ~ 173
    # samples, 6e-13 of the scale (measured 2e-15)
    cl_decay = 1 / (1 - np.max(np.abs(np.linalg.eigvals(cl.A))))
    np.testing.assert_allclose(res.e, out[:, 0], rtol=0, atol=16 * EPS * cl_decay * scale)
    np.testing.assert_allclose(res.u, out[:, 1], rtol=1e-9, atol=1e-9 * np.max(np.abs(res.u)))


def test_lti_plant_equals_nominal_stage_hook():
    from stage_sim.physics import make_stage
    design = design_from_params('cglp-gfore', 1.0)
    cfg = ExperimentConfig('tracking', duration=0.5)
    r, u_ff, noise = experiment_signals(cfg)
    a = simulate(design, r, u_ff, noise)                       # LTIPlant, scipy ZOH
    b = simulate(design, r, u_ff, noise, plant=make_stage('nominal', FS))
    # two float64 ZOHs of one plant: eps of the position (~5e-4 m) per sample,
    # grown by the plant's slow pole (1 / (1 - |p|) ~ 455): ~3e-15 m (measured 6e-17)
    decay = 1 / (1 - np.exp(-7738.0 / (2 * 175.9) / FS))
    np.testing.assert_allclose(a.e, b.e, rtol=0, atol=64 * EPS * decay * np.max(np.abs(r)))


# ------------------------------------------------------------------ backends, order
def test_numba_loop_equals_python_loop_on_spyder_stage(gsore):
    from stage_sim.physics import make_stage
    cfg = ExperimentConfig('tracking', duration=0.4, stage='spyder')
    r, u_ff, noise = experiment_signals(cfg)
    noise = measurement_noise(r.size, 5e-6, 1)
    results = []
    for backend in ('numba', 'python'):
        rc = RuntimeController(gsore, backend=backend)
        results.append(simulate(rc, r, u_ff, noise, plant=make_stage('spyder', FS)))
    a, b = results
    # numba and Python do the same operations, in one run: bit for bit
    np.testing.assert_array_equal(a.e, b.e)
    np.testing.assert_array_equal(a.u, b.u)
    assert a.reset_count == b.reset_count > 10


def test_per_sample_loop_reproduces_run_experiment(gsore):
    """The documented order, as the ROS lockstep loop runs it, gives the same errors."""
    from stage_sim.physics import make_stage
    cfg = ExperimentConfig('precision', duration=0.3, stage='spyder', seed=4)
    res = run_experiment(gsore, cfg)
    r, u_ff, noise = experiment_signals(cfg)
    stage = make_stage(cfg.stage, cfg.fs)
    stage.reset(float(r[0]))
    rc = RuntimeController(gsore, fs=cfg.fs)
    errors = []
    for k in range(r.size):
        y = stage.measure()
        e_fb = r[k] - (y + noise[k])
        errors.append(r[k] - y)
        u = rc.step(e_fb, u_ff[k])
        stage.step(u)
    # the same operations in the same run (as the kernel test shows): bit for bit
    np.testing.assert_array_equal(res.e, errors)


@pytest.mark.parametrize('element,gamma', [('linear', None), ('ri', 0.2),
                                           ('cglp-gfore', 0.0), ('cglp-gsore', 0.4)])
@pytest.mark.parametrize('aw', ['conditional', 'back-calculation'])
def test_loop_kernel_equals_step_kernel(element, gamma, aw):
    """The simulator's written-out controller sample is RuntimeController.step."""
    design = design_from_params(element, gamma)
    cfg = ExperimentConfig('tracking', duration=0.3)
    r, u_ff, _ = experiment_signals(cfg)
    noise = measurement_noise(r.size, 5e-6, 9)
    kw = {'u_min': -5.2, 'u_max': 5.2, 'anti_windup': aw}      # saturates during the moves
    res = simulate(design, r, u_ff, noise, quantization=100e-9, **kw)
    rc = RuntimeController(design, **kw)
    plant = LTIPlant(None, FS, quantization=100e-9)
    plant.reset(float(r[0]))
    y = plant.measure()
    e_ref, u_ref = [], []
    for k in range(r.size):
        e_ref.append(r[k] - y)
        u_ref.append(rc.step(r[k] - (y + noise[k]), u_ff[k]))
        y = plant.step(u_ref[-1])
    assert np.mean(np.abs(u_ref) == 5.2) > 0.01
    np.testing.assert_array_equal(res.e, e_ref)
    np.testing.assert_array_equal(res.u, u_ref)
    python = simulate(RuntimeController(design, backend='python', **kw), r, u_ff, noise,
                      quantization=100e-9)
    np.testing.assert_array_equal(python.e, res.e)


# ------------------------------------------------------------------ experiments
def test_measurement_noise_definition():
    a = measurement_noise(1000, 5e-6, 42)
    np.testing.assert_array_equal(a, np.random.default_rng(42).uniform(-5e-6, 5e-6, 1000))
    assert np.all(np.abs(a) <= 5e-6)
    with pytest.raises(ValueError, match='amplitude'):
        measurement_noise(10, -1.0, 0)
    with pytest.raises(ValueError, match='seed'):
        measurement_noise(10, 1.0, -1)


def test_experiment_signals():
    p = ExperimentConfig('precision', duration=0.5, seed=3)
    r, u_ff, noise = experiment_signals(p)
    assert r.size == u_ff.size == noise.size == 5000
    assert not np.any(r) and not np.any(u_ff)
    np.testing.assert_array_equal(noise, measurement_noise(5000, 5e-6, 3))
    t = ExperimentConfig('tracking', duration=2.0)
    r, u_ff, noise = experiment_signals(t)
    assert r.size == 20000 and not np.any(noise)
    assert r[0] == pytest.approx(-0.5e-3) and np.ptp(r) == pytest.approx(1e-3, rel=1e-9)
    # the feedforward holds the stage at the start: u = r / G(0)
    assert u_ff[0] == pytest.approx(r[0] / float(stage_model().dcgain()), rel=1e-6)


@pytest.mark.parametrize('test', ['precision', 'tracking'])
def test_experiments_deterministic_for_a_seed(gsore, test):
    cfg = ExperimentConfig(test, duration=0.5, seed=5)
    a, b = run_experiment(gsore, cfg), run_experiment(gsore, cfg)
    np.testing.assert_array_equal(a.e, b.e)
    assert a.e_rms_nm == b.e_rms_nm and not a.diverged
    m = metrics(a.e, FS, DEFAULT_SKIP_S)
    assert a.e_rms_nm == pytest.approx(m['e_rms_nm']) and a.e_max_nm == pytest.approx(
        m['e_max_nm'])
    if test == 'precision':
        c = run_experiment(gsore, dataclasses.replace(cfg, seed=6))
        assert not np.array_equal(a.e, c.e)


def test_run_sweep_parallel_equals_sequential():
    designs = [design_from_params(el, g) for el in ('ri', 'cglp-gfore') for g in GAMMAS[:3]]
    cfg = ExperimentConfig('precision', duration=0.3)
    par = run_sweep(designs, cfg, workers=2)
    seq = [run_experiment(d, cfg) for d in designs]
    for p, s in zip(par, seq):
        np.testing.assert_array_equal(p.e, s.e)


def test_precision_improves_with_reset_at_same_bandwidth():
    # the point of the method: less noise transmission than the linear reference
    cfg = ExperimentConfig('precision', duration=1.0)
    lin = run_experiment(design_from_params('linear'), cfg)
    ri = run_experiment(design_from_params('ri', 0.2), cfg)
    assert ri.e_rms_nm < lin.e_rms_nm


# ------------------------------------------------------------------ divergence
def test_divergence_reported_on_unstable_design():
    design = design_from_params('linear')
    bad = dataclasses.replace(design, kp=20 * design.kp, controller=design.rebuild(
        kp=20 * design.kp))
    # independent truth: the sampled linear loop with Kp x 20 is unstable
    cl = linear_closed_loop(RuntimeController(bad).discrete)
    assert np.max(np.abs(np.linalg.eigvals(cl.A))) > 1.0
    n = 20_000
    res = simulate(bad, np.zeros(n), y0=1e-7, u_min=-np.inf, u_max=np.inf)
    assert res.diverged and res.samples < n
    assert math.isnan(res.e_rms_nm) and math.isnan(res.e_max_nm)
    assert res.diverged_at == pytest.approx((res.samples - 1) / FS)
    assert res.message.startswith('diverged at t = ')
    assert res.diverged_signal in ('e', 'u')
    assert np.all(np.isfinite(res.e))
    # the monitor fed the same samples (u = u_unsat without limits) flags the same sample
    mon = DivergenceMonitor(fs=FS)
    flags = [mon.update(e, u) for e, u in zip(res.e, res.u)]
    assert flags.index(True) == res.samples - 1 and mon.time == res.diverged_at
    assert mon.signal == res.diverged_signal
    # the stable design does not diverge
    ok = simulate(design, np.zeros(n), y0=1e-7, u_min=-np.inf, u_max=np.inf)
    assert not ok.diverged and ok.samples == n


def test_divergence_monitor_semantics():
    mon = DivergenceMonitor(e_limit=1.0, u_limit=5.0, hold_samples=3, fs=100.0)
    seq = [(2, 0), (2, 0), (0, 0), (2, 9), (2, 9), (0, 9)]
    assert [mon.update(*v) for v in seq] == [False] * 5 + [True]
    assert mon.signal == 'u' and mon.sample == 5 and mon.onset_sample == 3
    assert mon.time == pytest.approx(0.05)
    assert 'diverged at t = 0.0500 s' in mon.message()
    mon.reset()
    assert not mon.diverged and mon.message() == 'ok'
    for bad in ({'e_limit': 0.0}, {'u_limit': -1.0}, {'hold_samples': 0},
                {'hold_samples': 1.5}):
        with pytest.raises(ValueError):
            DivergenceMonitor(**bad)


# ------------------------------------------------------------------ metrics
def test_metrics_skip_window():
    fs = 1000.0
    e = np.concatenate([np.full(100, 1.0), np.full(900, 2e-9) * np.tile([1, -1], 450)])
    m = metrics(e, fs, 0.1)
    assert m['skipped'] == 100 and m['samples'] == 900
    assert m['e_rms_nm'] == pytest.approx(2.0) and m['e_max_nm'] == pytest.approx(2.0)
    assert metrics(e, fs, 0.0)['e_max'] == 1.0
    with pytest.raises(ValueError, match='skip_s'):
        metrics(e, fs, 1.0)
    with pytest.raises(ValueError, match='fs'):
        metrics(e, 0.0)


# ------------------------------------------------------------------ DF check
@pytest.mark.parametrize('name,gamma', [('gfore', 0.0), ('cglp-gfore', 0.2),
                                        ('cglp-gsore', 0.4), ('gci', 0.5)])
def test_sine_steady_state_matches_describing_function(name, gamma):
    system = make_element(name, gamma)
    for f in (20.0, 50.0, 100.0, 250.0):
        n_per = int(round(FS / f))
        n_per += n_per % 2
        f = FS / n_per
        k = np.arange(60 * n_per)
        e = np.sin(2 * np.pi * f * (k + 0.5) / FS)
        u = element_response(system, e, FS)
        # first harmonic over the last 20 whole periods, least squares on sin/cos
        sl = slice(40 * n_per, None)
        ph = 2 * np.pi * f * (k[sl] + 0.5) / FS
        basis = np.column_stack([np.sin(ph), np.cos(ph), np.ones(ph.size)])
        (a, b, _), *_ = np.linalg.lstsq(basis, u[sl], rcond=None)
        h = complex(a, b)            # u ~ Re{h e^{j ph}} / ... : a sin + b cos
        df = describing_function(system, [2 * np.pi * f])[0]
        assert 20 * np.log10(abs(h) / abs(df)) == pytest.approx(0.0, abs=0.2)
        assert np.degrees(np.angle(h / df)) == pytest.approx(0.0, abs=1.0)


# ------------------------------------------------------------------ CLI
def _cli(*args):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get('PYTHONPATH', ''))
    return subprocess.run([sys.executable, '-m', 'cglp_ros.cli', *args], capture_output=True,
                          text=True, env=env, cwd=ROOT, timeout=300)


def test_cli_simulate_json_and_plot(tmp_path):
    png = tmp_path / 'sim.png'
    out = _cli('simulate', 'cglp-gfore', '--gamma', '0.4', '--test', 'precision',
               '--duration', '0.3', '--seed', '2', '--json', '--plot', str(png))
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert {'element', 'gamma', 'test', 'e_rms_nm', 'e_max_nm', 'diverged',
            'samples'} <= set(data)
    res = run_experiment(design_from_params('cglp-gfore', 0.4),
                         ExperimentConfig('precision', duration=0.3, seed=2))
    # the same computation in a subprocess on this machine, through JSON's exact
    # float round trip: the same bits
    assert data['e_rms_nm'] == res.e_rms_nm
    assert data['diverged'] is False and data['samples'] == 3000
    assert png.stat().st_size > 1000


@pytest.mark.parametrize('args,flag', [
    (['ri', '--gamma', '2', '--test', 'precision'], '--gamma'),
    (['ri', '--test', 'precision'], '--gamma'),
    (['ri', '--gamma', '0.2', '--test', 'precision', '--stage', 'moon'], '--stage'),
    (['ri', '--gamma', '0.2', '--test', 'precision', '--duration', '-1'], 'duration'),
])
def test_cli_simulate_bad_arguments(args, flag):
    out = _cli('simulate', *args)
    assert out.returncode == 2
    assert flag in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_sweep_without_numba_uses_processes_and_agrees():
    code = ('import json, sys\n'
            'from cglp_core.design import design_from_params\n'
            'from cglp_core.sim.experiment import ExperimentConfig\n'
            'from cglp_ros.lab.experiments import run_experiment, run_sweep\n'
            'ds = [design_from_params("cglp-gfore", 0.4), design_from_params("linear")]\n'
            'cfg = ExperimentConfig("precision", duration=0.15)\n'
            'par = [r.e_rms_nm for r in run_sweep(ds, cfg, workers=2)]\n'
            'seq = [run_experiment(d, cfg).e_rms_nm for d in ds]\n'
            'print(json.dumps({"par": par, "seq": seq, "numba": "numba" in sys.modules}))\n')
    env = dict(os.environ, CGLP_NO_NUMBA='1',
               PYTHONPATH=ROOT + os.pathsep + os.environ.get('PYTHONPATH', ''))
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, env=env,
                         cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout.strip().splitlines()[-1])
    assert data['par'] == data['seq'] and not data['numba']
