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
Tests of the H_beta stability test (cglp_core.analysis.stability).

The truths used here are independent of the module: closed-loop poles from
python-control, hand-derived Lyapunov certificates, a structural identity that
forbids any certificate, a frequency-domain (SPR-on-a-grid) relaxation solved
separately, and the certificate re-checked from raw matrices built in the test.
"""
from __future__ import annotations

import json

from cglp_core.analysis.stability import h_beta_test, StabilityResult
from cglp_core.model.describing_function import hosidf
from cglp_core.model.elements import cglp_gfore, cglp_gsore, clegg_integrator, fore, generalized_ci
from cglp_core.model.reset_system import ResetSystem, series
import control
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

S = control.tf('s')
# Stage model (SPEC section 4) in SI units: m/V.  Passed as a StateSpace so that
# the test knows the realization the certificate refers to.
G_TF = control.tf([1.429e2], [175.9, 7738.0, 1.361e6])
G_SS = control.ss(G_TF)
WC = 2 * np.pi * 100.0
WI, WF = WC / 10.0, 10.0 * WC
A_SCALE = 2.5


def stage_design(kind: str, gamma: float, a: float = A_SCALE, kp_factor: float = 1.0):
    """CgLp-GFORE / CgLp-GSORE / reset-integrator PID; Kp puts |DF(C) G| = 1 at wc."""
    wd, wt = WC / a, a * WC
    if kind == 'ri':
        tail = (S + WI) * (1 + S / wd) / ((1 + S / wt) * (1 + S / WF))
        ctrl = series(generalized_ci(gamma), tail)
    else:
        element = cglp_gfore(WC, WF, gamma) if kind == 'gfore' else cglp_gsore(WC, WF, gamma)
        ctrl = series(element, (S + WI) / S, (1 + S / wd) / (1 + S / wt))
    loop = hosidf(ctrl, WC)[0] * complex(G_TF(1j * WC))
    kp = kp_factor / abs(loop)
    return series(ctrl, kp), kp


def reordered_closed_loop(controller, plant_ss):
    """A_cl built here from raw matrices, state [x_p; x_nr; x_rho]."""
    r = controller.as_reset_system() if hasattr(controller, 'as_reset_system') else controller
    Ap, Bp, Cp = (np.asarray(m, dtype=float) for m in (plant_ss.A, plant_ss.B, plant_ss.C))
    A = np.block([[Ap - Bp @ r.D @ Cp, Bp @ r.C], [-r.B @ Cp, r.A]])
    rv = r.reset_vector
    n_p = Ap.shape[0]
    perm = np.concatenate([np.arange(n_p), n_p + np.flatnonzero(rv == 1),
                           n_p + np.flatnonzero(rv != 1)])
    return A[np.ix_(perm, perm)], Cp, n_p, int(np.sum(rv != 1))


def closed_loop_poles(controller, plant):
    """Poles of the unity negative feedback loop: A - B C / (1 + D) of L = C_base P."""
    # not control.feedback(L, 1): the scalar becomes a memoryless StateSpace, which
    # python-control builds by setting ndarray.shape (deprecated in NumPy 2.5)
    L = controller.base() * plant
    A, B, C, D = (np.asarray(m, dtype=float) for m in (L.A, L.B, L.C, L.D))
    return np.linalg.eigvals(A - B @ C / (1.0 + D[0, 0]))


def equilibrated_eigs(M):
    """Eigenvalues of D^-1/2 M D^-1/2 with D = |diag M| (same inertia as M)."""
    d = 1.0 / np.sqrt(np.abs(np.diag(M)))
    return np.linalg.eigvalsh(0.5 * (M + M.T) * d[:, None] * d[None, :])


# ----------------------------------------------------------------------------- base / linear

def test_base_unstable_positive_feedback():
    # Clegg integrator with negative gain around 1/(s+1): s^2 + s - 1 has a RHP root.
    plant = control.tf([1.0], [1.0, 1.0])
    ctrl = series(clegg_integrator(), -1.0)
    assert max(closed_loop_poles(ctrl, plant).real) > 0
    res = h_beta_test(ctrl, plant)
    assert res.verdict == 'base_unstable'
    assert res.message.startswith('base linear loop unstable')
    assert res.max_real_eig == pytest.approx((-1 + np.sqrt(5)) / 2, rel=1e-9)
    assert res.P is None


def test_base_unstable_excessive_gain_on_stage():
    ctrl, _ = stage_design('gfore', 0.4, kp_factor=100.0)
    assert max(closed_loop_poles(ctrl, G_SS).real) > 0   # independent truth
    assert h_beta_test(ctrl, G_SS).verdict == 'base_unstable'


def test_linear_case_gamma_one_uses_hurwitz_test():
    ctrl, _ = stage_design('gfore', 1.0)
    assert ctrl.as_reset_system().is_linear
    res = h_beta_test(ctrl, G_SS)
    assert res.verdict == 'certified'
    assert 'Hurwitz' in res.method and res.solver is None
    poles = closed_loop_poles(ctrl, G_SS)
    assert max(poles.real) < 0
    np.testing.assert_allclose(np.sort_complex(res.base_eigenvalues), np.sort_complex(poles),
                               rtol=1e-6)


def test_feedthrough_controller_closed_loop_matrix():
    # D_r != 0: A_cl = [[A_p - B_p D_r C_p, B_p C_r], [-B_r C_p, A_r]]
    ctrl = ResetSystem(-2.0, 1.0, 3.0, 0.7, 0.0)
    plant = control.ss(control.tf([2.0], [1.0, 3.0, 1.0]))
    res = h_beta_test(ctrl, plant)
    A_ref, *_ = reordered_closed_loop(ctrl, plant)
    np.testing.assert_allclose(res.A_cl, A_ref)
    np.testing.assert_allclose(np.sort_complex(res.base_eigenvalues),
                               np.sort_complex(closed_loop_poles(series(ctrl), plant)), rtol=1e-9)


# ----------------------------------------------------------------------------- certified

def test_textbook_clegg_first_order_plant_hand_certificate():
    # CI (gain 1) with 1/(s+1): A_cl = [[-1, 1], [-1, 0]]. P = [[1, -1/2], [-1/2, 1]]
    # (beta = -1/2, P_rho = 1) gives A^T P + P A = [[-1, 1/2], [1/2, -1]] < 0: certified.
    A = np.array([[-1.0, 1.0], [-1.0, 0.0]])
    P = np.array([[1.0, -0.5], [-0.5, 1.0]])
    assert np.all(np.linalg.eigvalsh(P) > 0)
    np.testing.assert_allclose(A.T @ P + P @ A, [[-1.0, 0.5], [0.5, -1.0]])
    res = h_beta_test(clegg_integrator(), control.tf([1.0], [1.0, 1.0]))
    assert res.verdict == 'certified', res.message
    np.testing.assert_allclose(res.A_cl, A)
    assert res.message.startswith('certified')


@settings(max_examples=12, deadline=None)
@given(a=st.floats(1e-2, 1e2), b=st.floats(1e-1, 1e1), k=st.floats(1e-2, 1e2))
def test_clegg_any_first_order_plant_certified(a, b, k):
    # Plant a/(s+b) (x' = -b x + u, y = a x), CI k/s. Hand certificate:
    # P = [[q, beta a], [beta a, 1]], q = a (b beta + 1)/k makes Q12 = 0,
    # Q11 = -2bq - 2 beta a^2 < 0 and Q22 = 2 beta a k < 0 for small beta < 0.
    theta = 0.5 * min(1 / b, b / (b * b + a * k), 1 / np.sqrt(2 * a * k))
    beta = -theta
    q = a * (b * beta + 1) / k
    A = np.array([[-b, k], [-a, 0.0]])
    P = np.array([[q, beta * a], [beta * a, 1.0]])
    Q = A.T @ P + P @ A
    assert abs(Q[0, 1]) <= 1e-9 * np.abs(Q).max()
    assert Q[0, 0] < 0 and Q[1, 1] < 0 and q * 1.0 > (beta * a) ** 2
    plant = control.ss(-b, 1.0, a, 0.0)
    res = h_beta_test(series(clegg_integrator(), k), plant)
    assert res.verdict == 'certified', res.message


def test_fore_first_order_plant_certified():
    res = h_beta_test(series(fore(10.0), 5.0), control.tf([3.0], [1.0, 2.0]))
    assert res.verdict == 'certified', res.message


def test_certificate_verified_in_original_coordinates():
    ctrl, _ = stage_design('gfore', 0.0)
    res = h_beta_test(ctrl, G_SS)
    assert res.verdict == 'certified', res.message
    A, Cp, n_p, n_rho = reordered_closed_loop(ctrl, G_SS)
    np.testing.assert_allclose(res.A_cl, A)
    P = res.P
    n = P.shape[0]
    n_z = n - n_rho
    # the certificate is returned symmetrised, (P + P^T) / 2: symmetric to the bit
    # (measured 0); the bound only allows last-bit noise of the largest entry
    np.testing.assert_allclose(P, P.T, rtol=0, atol=4 * np.finfo(float).eps * np.abs(P).max())
    # B0^T P = C0 = [beta C_p, 0, P_rho]
    C0 = np.hstack([res.beta.reshape(-1, 1) * Cp, np.zeros((n_rho, n_z - n_p)), res.P_rho])
    assert np.linalg.norm(P[n_z:] - C0) <= 1e-9 * np.linalg.norm(P[n_z:])
    assert np.all(np.linalg.eigvalsh(res.P_rho) > 0)
    # sign conditions in original units (raw and equilibrated eigenvalues)
    Q = A.T @ P + P @ A
    assert np.linalg.eigvalsh(P)[0] > 0
    assert np.linalg.eigvalsh(0.5 * (Q + Q.T))[-1] < 0
    assert equilibrated_eigs(P)[0] > 1e-6
    assert equilibrated_eigs(-Q)[0] > 1e-6
    # frequency-domain side: H_beta(jw) = C0 (jwI - A)^-1 B0 is positive real on a grid
    B0 = np.zeros((n, n_rho))
    B0[n_z:] = np.eye(n_rho)
    w = np.logspace(-1, 7, 400)
    H = np.array([(C0 @ np.linalg.solve(1j * wk * np.eye(n) - A, B0))[0, 0] for wk in w])
    assert np.all(H.real > 0)
    # and its high-frequency asymptote w^2 Re H -> -C0 A B0 > 0
    assert -(C0 @ A @ B0)[0, 0] > 0


def test_per_state_reset_values_add_jump_condition():
    # two resetting states with different gamma: P_rho - G P_rho G >= 0 must hold
    ctrl = ResetSystem(np.diag([-1.0, -3.0]), [1.0, 1.0], [1.0, 2.0], 0.0, [0.0, 0.5])
    res = h_beta_test(ctrl, control.tf([1.0], [1.0, 1.0]))
    assert res.verdict == 'certified', res.message
    g = np.diag(res.reset_values)
    assert np.linalg.eigvalsh(res.P_rho - g @ res.P_rho @ g)[0] >= -1e-9 * np.abs(res.P_rho).max()
    assert res.verification['jump_ok']


# ----------------------------------------------------------------------------- not certified

def test_reset_integrator_on_relative_degree_two_plant_cannot_pass():
    """
    Check that a reset integrator on a relative-degree-two plant cannot pass.

    Base stable, H_beta impossible: for every admissible P the (rho, rho) entry of
    A^T P + P A is 2 (beta C_p A_p,rho + P_rho A_rho,rho) = 0, because C_p B_p = 0
    (relative degree 2) and the integrator has A_rho,rho = 0.
    """
    ctrl, _ = stage_design('ri', 0.5)
    assert max(closed_loop_poles(ctrl, G_SS).real) < 0          # base stable
    A, Cp, n_p, n_rho = reordered_closed_loop(ctrl, G_SS)
    n = A.shape[0]
    n_z = n - n_rho
    assert n_rho == 1 and A[-1, -1] == 0.0
    assert abs((Cp @ np.asarray(G_SS.B))[0, 0]) == 0.0
    rng = np.random.default_rng(0)
    for _ in range(5):                                           # random admissible P
        M = rng.normal(size=(n, n))
        P = M @ M.T
        beta, p_rho = rng.normal(), rng.uniform(0.1, 2)
        P[-1, :] = np.concatenate([beta * Cp[0], np.zeros(n_z - n_p), [p_rho]])
        P[:, -1] = P[-1, :]
        Q = A.T @ P + P @ A
        assert abs(Q[-1, -1]) <= 1e-12 * np.abs(Q).max()
    res = h_beta_test(ctrl, G_SS)
    assert res.verdict == 'not_certified'
    assert res.solver_status in ('optimal', 'optimal_inaccurate')
    assert res.verification['farkas']['valid']                   # dual proof of infeasibility
    assert 'only sufficient' in res.message and 'not proven unstable' in res.message
    assert 'necessary condition fails' in res.message


def _frequency_grid_relaxation(A, Cp, n_p, n_rho, w):
    """
    Max t with He H_beta(jw_k) >= t I on a grid, P_rho >= t I, bounded variables.

    SPR needs positivity at every frequency, so t* <= 0 on a finite grid shows
    that no (beta, P_rho) exists -- solved here with cvxpy directly from the
    frequency response, not through the state-space LMI.
    """
    import cvxpy as cp
    n = A.shape[0]
    n_z = n - n_rho
    B0 = np.zeros((n, n_rho))
    B0[n_z:] = np.eye(n_rho)
    beta = cp.Variable((n_rho, 1))
    P_rho = cp.Variable((n_rho, n_rho), symmetric=True)
    t = cp.Variable()
    cons = [P_rho - t * np.eye(n_rho) >> 0, P_rho << np.eye(n_rho), cp.abs(beta) <= 1]
    for wk in w:
        M = np.linalg.solve(1j * wk * np.eye(n) - A, B0)
        cm, mr = Cp @ M[:n_p], M[n_z:]
        s = 1.0 / max(np.abs(cm).max(), np.abs(mr).max())
        H = beta @ (cm * s) + P_rho @ (mr * s)
        cons.append((H + H.H) / 2 - t * np.eye(n_rho) >> 0)
    prob = cp.Problem(cp.Maximize(t), cons)
    prob.solve(solver='CLARABEL')
    return t.value


def test_cglp_gsore_pid_fails_h_beta_frequency_check():
    ctrl, _ = stage_design('gsore', 0.4)
    assert max(closed_loop_poles(ctrl, G_SS).real) < 0
    res = h_beta_test(ctrl, G_SS)
    assert res.verdict == 'not_certified'
    assert res.verification['farkas']['valid']
    A, Cp, n_p, n_rho = reordered_closed_loop(ctrl, G_SS)
    t = _frequency_grid_relaxation(A, Cp, n_p, n_rho, np.logspace(1, 5.5, 150))
    assert t < 1e-7


# ----------------------------------------------------------------------------- scaling / project

@pytest.mark.parametrize('kind, gamma', [('gfore', 0.0), ('gfore', 0.8), ('gsore', 0.4),
                                         ('ri', 0.4)])
def test_same_verdict_in_micrometres(kind, gamma):
    ctrl, _ = stage_design(kind, gamma)
    res_m = h_beta_test(ctrl, G_SS)
    res_um = h_beta_test(series(ctrl, 1e-6), G_TF * 1e6)
    assert res_m.verdict == res_um.verdict
    if res_m.verdict == 'certified':
        assert res_um.lmi_margin == pytest.approx(res_m.lmi_margin, rel=0.5)


EXPECTED = {'gfore': 'certified', 'gsore': 'not_certified', 'ri': 'not_certified'}


@pytest.mark.parametrize('kind', ['gfore', 'gsore', 'ri'])
@pytest.mark.parametrize('gamma', [0.0, 0.4, 0.8])
def test_project_designs(kind, gamma):
    ctrl, kp = stage_design(kind, gamma)
    assert 1e4 < kp < 1e7
    res = h_beta_test(ctrl, G_SS)
    assert res.solver == 'CLARABEL' and res.solver_status == 'optimal'
    assert res.verdict == EXPECTED[kind], res.message
    if res.verdict == 'not_certified':
        assert res.verification['farkas']['valid']
    else:
        assert res.verification['ok']


# ----------------------------------------------------------------------------- API

def test_result_serialises_and_summarises():
    ctrl, _ = stage_design('gfore', 0.4)
    res = h_beta_test(ctrl, G_SS)
    assert isinstance(res, StabilityResult)
    d = json.loads(json.dumps(res.to_dict()))
    assert d['verdict'] == 'certified' and d['certified'] is True
    assert isinstance(d['P'], list) and isinstance(d['beta'], list)
    assert isinstance(d['lmi_margin'], float)
    line = res.summary()
    assert '\n' not in line and line.startswith('H_beta: certified')
    nc = h_beta_test(stage_design('ri', 0.4)[0], G_SS)
    assert nc.summary().startswith('H_beta: not certified (the test is only sufficient)')
    json.dumps(nc.to_dict())


def test_input_validation():
    plant = control.tf([1.0], [1.0, 1.0])
    with pytest.raises(ValueError, match='controller'):
        h_beta_test(control.tf([1.0], [1.0, 0.0]), plant)
    with pytest.raises(ValueError, match='plant'):
        h_beta_test(clegg_integrator(), clegg_integrator())
    with pytest.raises(ValueError, match='plant.*strictly proper'):
        h_beta_test(clegg_integrator(), control.tf([1.0, 2.0], [1.0, 1.0]))
    with pytest.raises(ValueError, match='plant'):
        mimo = control.tf([[[1.0]], [[1.0]]], [[[1.0, 1.0]], [[1.0, 2.0]]])
        h_beta_test(clegg_integrator(), mimo)
    with pytest.raises(ValueError, match='plant'):
        h_beta_test(clegg_integrator(), 'not a plant')
