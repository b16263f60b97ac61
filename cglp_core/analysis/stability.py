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
Quadratic stability of a reset control loop: the H_beta condition.

The loop (SPEC section 3, "Stability") is negative unity feedback ``e = r - y``
around a strictly proper linear plant ``(A_p, B_p, C_p)``; the controller
``(A_r, B_r, C_r, D_r, A_rho)`` has its reset element first, so its states
jump when ``e`` crosses zero.  With ``r = 0`` the closed loop is::

    dx/dt = A_cl x,        A_cl = [[A_p - B_p D_r C_p, B_p C_r],
                                   [-B_r C_p,           A_r  ]]
    x+    = diag(I, A_rho) x   when C_p x_p = 0

and the state is reordered here as ``x = [x_p; x_nr; x_rho]``: plant states,
the controller states that never reset (``A_rho`` entry 1) and the resetting
states (entry ``gamma_i != 1``).

H_beta condition (Beker, Hollot, Chait & Han 2004; Banos & Barreiro 2012):
find ``beta`` (``n_rho x 1``) and ``P_rho = P_rho^T > 0`` such that
``H_beta(s) = [beta C_p, 0, P_rho] (sI - A_cl)^-1 [0; 0; I]`` is strictly
positive real.  By the KYP lemma this is the LMI::

    P = P^T > 0,   A_cl^T P + P A_cl < 0,   B0^T P = C0,
    B0 = [0; 0; I],   C0 = [beta C_p, 0, P_rho]

i.e. the last block row of ``P`` is fixed to ``[beta C_p, 0, P_rho]``.  Then
``V = x^T P x`` decreases strictly along the flow.  It is a *sufficient*
condition only: a loop that fails it is not shown to be unstable.

Partial reset.  Write ``x = [z; x_rho]`` with ``z = [x_p; x_nr]``; the
structure gives ``V = z^T P_zz z + 2 x_rho^T beta C_p x_p + x_rho^T P_rho x_rho``.
Resets happen on ``C_p x_p = 0``, where the cross term vanishes both before
and after the jump (the plant state does not jump), so a jump
``x_rho -> G x_rho`` (``G`` = diagonal of ``A_rho`` on the resetting states)
changes ``V`` by ``x_rho^T (G P_rho G - P_rho) x_rho``.  When ``G = gamma I``
this is ``(gamma^2 - 1) x_rho^T P_rho x_rho <= 0`` for every ``|gamma| <= 1``
with no further condition, so the same LMI certifies full reset, partial reset
and ``gamma < 0`` alike (and the verdict does not depend on ``gamma`` except
through the base matrices, e.g. the corner pre-shift ``wra`` of a CgLp).  When
the resetting states have *different* ``gamma_i`` the jump term is not
automatically non-positive: ``P_rho`` need not commute with ``G`` (e.g.
``P_rho = [[1, a], [a, 1]]``, ``G = diag(1/2, 0)`` gives an indefinite
``G P_rho G - P_rho`` for ``a`` near 1), so in that case the extra LMI
``P_rho - G P_rho G >= 0`` (linear in ``P_rho``) is added.  The row structure
itself is not a choice: for any ``gamma_i != 1`` a quadratic ``V`` can be
non-increasing at every point of the surface only if ``P[rho, z] z = 0``
whenever ``C_p x_p = 0``, i.e. ``P[rho, z] = [beta C_p, 0]``.

Numerics.  In SI units the stage loop's ``A_cl`` has nonzero entries from ~1
up to ~1e9 (CgLp-GFORE-PID) and ~1e16 (CgLp-GSORE-PID, reset-integrator PID,
through ``tf2ss`` of the tail), and conic solvers fail on it directly.  The
LMI is solved in scaled coordinates ``x = T x~`` and time ``tau = w0 t``:
``T`` is the positive diagonal of :func:`scipy.linalg.matrix_balance` of
``A_cl`` and ``w0`` the geometric mean of the nonzero ``|eig(A_cl)|``, so
``A~ = T^-1 A_cl T / w0`` is O(1).  A diagonal similarity keeps the LMI
structure exactly: ``P~ = T P T`` has last block row ``[beta~ c~, 0, P~_rho]``
with ``c~ = C_p T_p / ||C_p T_p||``, ``beta~ = ||C_p T_p|| T_rho beta``,
``P~_rho = T_rho P_rho T_rho`` (still > 0), and, ``T_rho`` being diagonal,
``G P~_rho G - P~_rho = T_rho (G P_rho G - P_rho) T_rho``; time scaling only
multiplies ``A^T P + P A`` by ``1/w0``.  The scaled problem maximises the
margin ``t`` subject to ``P~ >= t I``, ``A~^T P~ + P~ A~ <= -t I`` and
``P~ <= I`` (normalisation, so ``t`` is in [0, 1]).  After a feasible solve
one re-equilibration pass ``T <- T diag(P~)^-1/2`` is solved again; it
typically raises ``t`` ~100x and makes it unit-independent.  The certificate
is mapped back (``P = T^-1 P~ T^-1``, ``beta = beta~ / (T_rho ||C_p T_p||)``,
``P_rho``) and re-checked in the original coordinates and units: eigenvalues
of ``P`` and ``A_cl^T P + P A_cl`` (raw, and after a diagonal congruence that
keeps the inertia), and ``B0^T P = C0``.  Only a certificate that passes
these checks is reported as 'certified'.  When none exists, the dual of the
margin problem (a Farkas certificate ``Y, Z >= 0``, ``tr(Y + Z) = 1``, whose
pairing with every admissible ``P`` vanishes) is checked, which shows the LMI
infeasible rather than merely unsolved.

Observed without scaling (``scale=False``) on the stage CgLp-GFORE-PID at
gamma = 0, a = 2.5: Clarabel stops with "Solver failed", SCS returns
'optimal_inaccurate' with an indefinite ``P`` (verification fails), so the
loop comes out 'not_certified'; scaled, it is certified with margin 2.5e-3.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any
import warnings

from cglp_core.errors import ParameterError
from cglp_core.model.reset_system import as_state_space, ResetController, ResetSystem
import numpy as np
import scipy.linalg

__all__ = ['StabilityResult', 'h_beta_test', 'closed_loop_matrix']

VERDICTS = ('certified', 'not_certified', 'base_unstable')
_MESSAGES = {
    'certified': 'certified',
    'not_certified': 'not certified (the test is only sufficient)',
    'base_unstable': 'base linear loop unstable',
}
_OK = ('optimal', 'optimal_inaccurate')


def _jsonable(value):
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else repr(v)
    if isinstance(value, (complex, np.complexfloating)):
        return {'re': _jsonable(value.real), 'im': _jsonable(value.imag)}
    if isinstance(value, np.ndarray):
        return [_jsonable(v) for v in value.tolist()] if value.ndim else _jsonable(value.item())
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return repr(value)


@dataclass
class StabilityResult:
    """
    Outcome of :func:`h_beta_test`.

    Matrices refer to the reordered closed-loop state ``[x_p; x_nr; x_rho]``
    in the original units; ``nonreset_states`` / ``reset_states`` give the
    controller-state indices (of the flattened controller) behind ``x_nr`` and
    ``x_rho``.

    Attributes
    ----------
    verdict : {'certified', 'not_certified', 'base_unstable'}
    message : str
        Human-readable verdict and reason.
    method : str
        'H_beta LMI' or 'Hurwitz test (linear loop)' or 'Hurwitz test'.
    base_eigenvalues : ndarray of complex
        Eigenvalues of ``A_cl`` (rad/s).
    max_real_eig : float
        Largest real part among them.
    beta, P_rho, P : ndarray or None
        The certificate (``None`` unless the LMI was solved).
    lmi_margin : float or None
        Optimal margin ``t`` of the normalised scaled problem (``P~ <= I``).
    solver, solver_status : str or None
    verification : dict
        Checks of the certificate in original coordinates (and of the Farkas
        certificate when not certified).
    scaling : dict
        ``time_scale`` ``w0`` (rad/s) and ``state_scale`` (diagonal of ``T``).

    """

    verdict: str
    message: str
    method: str
    base_eigenvalues: np.ndarray
    max_real_eig: float
    beta: np.ndarray | None = None
    P_rho: np.ndarray | None = None
    P: np.ndarray | None = None
    lmi_margin: float | None = None
    solver: str | None = None
    solver_status: str | None = None
    A_cl: np.ndarray | None = None
    n_plant: int = 0
    nonreset_states: tuple = ()
    reset_states: tuple = ()
    reset_values: tuple = ()
    verification: dict = field(default_factory=dict)
    scaling: dict = field(default_factory=dict)
    attempts: list = field(default_factory=list)

    @property
    def certified(self) -> bool:
        return self.verdict == 'certified'

    def summary(self) -> str:
        """One line, e.g. for a CLI table."""
        parts = [f'H_beta: {_MESSAGES[self.verdict]}',
                 f'max Re(eig) {self.max_real_eig:.4g} rad/s']
        if self.lmi_margin is not None:
            parts.append(f'LMI margin {self.lmi_margin:.3g}')
        if self.solver:
            parts.append(f'{self.solver} {self.solver_status}')
        else:
            parts.append(self.method)
        return '; '.join(parts)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (lists, floats, strings)."""
        out = {}
        for name in self.__dataclass_fields__:
            out[name] = _jsonable(getattr(self, name))
        out['certified'] = self.certified
        out['summary'] = self.summary()
        return out


# --------------------------------------------------------------------------- inputs

def _controller_system(controller) -> ResetSystem:
    if isinstance(controller, ResetController):
        return controller.as_reset_system()
    if isinstance(controller, ResetSystem):
        return controller
    raise ParameterError('controller must be a ResetController or ResetSystem, got '
                         f'{type(controller).__name__}')


def _plant_matrices(plant):
    if isinstance(plant, (ResetSystem, ResetController)):
        raise ParameterError('plant must be a linear LTI system (python-control StateSpace or '
                             'TransferFunction), not a reset system')
    if getattr(plant, 'ninputs', 1) != 1 or getattr(plant, 'noutputs', 1) != 1:
        raise ParameterError('plant must be single-input single-output')
    try:
        sys = as_state_space(plant)
    except Exception as exc:  # python-control raises its own types for odd input
        raise ParameterError(f'plant: {exc}') from None
    A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (sys.A, sys.B, sys.C, sys.D))
    if A.size == 0 or A.shape[0] == 0:
        raise ParameterError(
            'plant must have at least one state (a static gain is not a plant here)')
    if not all(np.all(np.isfinite(m)) for m in (A, B, C, D)):
        raise ParameterError('plant matrices must be finite')
    if D.shape != (1, 1) or D[0, 0] != 0.0:
        raise ParameterError('plant must be strictly proper (D = 0): the reset surface e = 0 '
                             'is then C_p x_p = 0')
    return A, B.reshape(-1, 1), C.reshape(1, -1)


def closed_loop_matrix(controller, plant):
    """
    Closed-loop base matrix, reordered ``[x_p; x_nr; x_rho]``.

    Returns ``(A_cl, C_p, n_plant, nonreset_idx, reset_idx, gammas)`` where the
    index arrays refer to the flattened controller's states.
    """
    ctrl = _controller_system(controller)
    Ap, Bp, Cp = _plant_matrices(plant)
    Ar, Br, Cr, Dr = ctrl.A, ctrl.B, ctrl.C, ctrl.D
    top = np.hstack([Ap - Bp @ Dr @ Cp, Bp @ Cr])
    bottom = np.hstack([-Br @ Cp, Ar])
    A_full = np.vstack([top, bottom])
    rv = ctrl.reset_vector
    reset_idx = np.flatnonzero(rv != 1.0)
    nonreset_idx = np.flatnonzero(rv == 1.0)
    n_p = Ap.shape[0]
    perm = np.concatenate([np.arange(n_p), n_p + nonreset_idx, n_p + reset_idx])
    A_cl = A_full[np.ix_(perm, perm)]
    return A_cl, Cp, n_p, nonreset_idx, reset_idx, rv[reset_idx]


# --------------------------------------------------------------------------- numerics

def _scaling(A_cl: np.ndarray, scale: bool):
    """Time scale w0, state scale T (x = T x~) and A~ = T^-1 A_cl T / w0."""
    n = A_cl.shape[0]
    if not scale:
        return 1.0, np.ones(n), A_cl.copy()
    _, (T, _) = scipy.linalg.matrix_balance(A_cl, permute=False, separate=True)
    Ab = A_cl / T[:, None] * T[None, :]
    mags = np.abs(np.linalg.eigvals(Ab))
    nz = mags[mags > 1e-12 * max(mags.max(), 1e-300)]
    w0 = float(np.exp(np.mean(np.log(nz)))) if nz.size else 1.0
    return w0, T, Ab / w0


def _sym(M):
    return 0.5 * (M + M.T)


def _eig_checks(M: np.ndarray, sign: int) -> dict:
    """
    Sign-definiteness of symmetric ``M`` (sign +1: > 0, -1: < 0).

    Raw eigenvalues in original units, plus the eigenvalues of the
    diagonally equilibrated ``D^-1/2 M D^-1/2`` (a congruence, so the same
    inertia by Sylvester's law) which stay accurate when the units make ``M``
    badly scaled.
    """
    M = _sym(M)
    raw = np.linalg.eigvalsh(M)
    d = np.diag(M) * sign
    out = {'eig_min': float(raw[0]), 'eig_max': float(raw[-1])}
    if np.any(d <= 0):
        out.update(ok=False, equilibrated_extreme=float('nan'), raw_ok=False)
        return out
    s = 1.0 / np.sqrt(d)
    eq = np.linalg.eigvalsh(M * s[:, None] * s[None, :] * sign)
    n = M.shape[0]
    # equilibrated matrix has unit diagonal; its rounding error is ~ n eps
    eq_ok = bool(eq[0] > 1e3 * n * np.finfo(float).eps)
    raw_ok = bool(sign * (raw[0] if sign > 0 else raw[-1]) > 0)
    out.update(ok=eq_ok, raw_ok=raw_ok, equilibrated_extreme=float(eq[0]),
               raw_relative=float(np.min(sign * raw) / np.max(np.abs(raw))))
    return out


def _structured_p(n_z: int, n_rho: int, c_row):
    """
    Build the LMI unknown ``P`` with the H_beta structure ``B0^T P = [beta C_p, 0, P_rho]``.

    Returns ``(P, P_rho, beta)`` as cvxpy expressions/variables.
    """
    import cvxpy as cp
    Pz = cp.Variable((n_z, n_z), symmetric=True)
    Pr = cp.Variable((n_rho, n_rho), symmetric=True)
    bt = cp.Variable((n_rho, 1))
    P21 = bt @ c_row
    return cp.bmat([[Pz, P21.T], [P21, Pr]]), Pr, bt


def _solve_margin(At, c_row, n_z, n_rho, G, scalar_reset, solver):
    import cvxpy as cp
    n = At.shape[0]
    P, Pr, bt = _structured_p(n_z, n_rho, c_row)
    t = cp.Variable()
    eye = np.eye(n)
    lyap = At.T @ P + P @ At
    cons = [P - t * eye >> 0, -lyap - t * eye >> 0, eye - P >> 0]
    if not scalar_reset:
        Gm = np.diag(G)
        cons.append(Pr - Gm @ Pr @ Gm >> 0)
    prob = cp.Problem(cp.Maximize(t), cons)
    kwargs = {}
    if solver == 'SCS':
        kwargs = {'eps_abs': 1e-9, 'eps_rel': 1e-9, 'max_iters': 200000}
    with warnings.catch_warnings():  # 'inaccurate' is reported through the status
        warnings.simplefilter('ignore', UserWarning)
        prob.solve(solver=solver, **kwargs)
    status = prob.status
    if status not in _OK or t.value is None:
        return status, None
    duals = [None if c.dual_value is None else _sym(np.asarray(c.dual_value)) for c in cons]
    return status, {'t': float(t.value), 'P': _sym(np.asarray(P.value)),
                    'beta': np.asarray(bt.value).reshape(-1), 'duals': duals}


def _solve_feasibility(At, c_row, n_z, n_rho, G, scalar_reset, solver):
    """Homogeneous strict LMI as P >= I, A^T P + P A <= -I; returns the status."""
    import cvxpy as cp
    n = At.shape[0]
    P, Pr, bt = _structured_p(n_z, n_rho, c_row)
    eye = np.eye(n)
    cons = [P - eye >> 0, -(At.T @ P + P @ At) - eye >> 0]
    if not scalar_reset:
        Gm = np.diag(G)
        cons.append(Pr - Gm @ Pr @ Gm >> 0)
    prob = cp.Problem(cp.Minimize(0), cons)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', UserWarning)
        prob.solve(solver=solver)
    return prob.status


def _farkas_check(At, c_row, n_z, n_rho, G, scalar_reset, duals) -> dict:
    """
    Check a dual (Farkas) certificate of infeasibility of the strict LMI.

    ``Y, Z >= 0``, not both 0, with ``<Y - (A Z + Z A^T), F> + <X - G X G, F_rho> = 0``
    for every ``F`` in the structured subspace, make the strict system
    infeasible: for a feasible ``P`` the left side would be > 0.
    """
    Y, Z = duals[0], duals[1]
    X = duals[3] if (not scalar_reset and len(duals) > 3) else None
    if Y is None or Z is None:
        return {'valid': False, 'reason': 'no dual values'}
    scale = np.trace(Y) + np.trace(Z)
    if not scale > 0:
        return {'valid': False, 'reason': 'zero dual'}
    Y, Z = Y / scale, Z / scale
    R = Y - (At @ Z + Z @ At.T)
    res = [R[:n_z, :n_z].ravel()]
    Rrr = R[n_z:, n_z:].copy()
    if X is not None:
        Xs = X / scale
        Rrr = Rrr + Xs - np.diag(G) @ Xs @ np.diag(G)
        x_min = float(np.linalg.eigvalsh(Xs)[0])
    else:
        x_min = 0.0
    res.append(Rrr.ravel())
    res.append((2.0 * R[n_z:, :n_z] @ c_row.T).ravel())
    residual = float(np.max(np.abs(np.concatenate(res))))
    ymin = float(np.linalg.eigvalsh(Y)[0])
    zmin = float(np.linalg.eigvalsh(Z)[0])
    valid = residual < 1e-6 and min(ymin, zmin, x_min) > -1e-7
    return {'valid': bool(valid), 'residual': residual, 'Y_min_eig': ymin,
            'Z_min_eig': zmin, 'Z_trace': float(np.trace(Z))}


def _structural_diagnosis(A_cl, Cp, n_p, n_z) -> str:
    """
    Explain a structural failure of the (rho, rho) block, if there is one.

    ``B0^T (A^T P + P A) B0 = sym(P_rho A_rr + beta C_p A_p,rho)`` because the
    last row of ``P`` is ``[beta C_p, 0, P_rho]``.  If ``C_p A_p,rho = 0``
    (plant relative degree >= 2, or the reset states reach the plant only
    through dynamics) this block is negative definite only if ``A_rr`` is
    Hurwitz.
    """
    A_pr = A_cl[:n_p, n_z:]
    A_rr = A_cl[n_z:, n_z:]
    cpa = Cp @ A_pr
    tiny = 1e-13 * (np.linalg.norm(Cp) * np.linalg.norm(A_pr) + 1e-300)
    if np.all(np.abs(cpa) <= tiny):
        re = np.max(np.linalg.eigvals(A_rr).real)
        if re >= -1e-12 * max(np.linalg.norm(A_rr), 1e-300):
            return ('necessary condition fails: C_p A_p,rho = 0 (the reset states do not act '
                    'on the plant output derivative, e.g. plant relative degree >= 2) and the '
                    "reset states' own dynamics A_rho,rho are not Hurwitz (max Re eig "
                    f'{re:.3g}), so the (rho, rho) block of A^T P + P A cannot be negative '
                    'definite for any beta, P_rho')
    return ''


def _attempt(pb, solver, T, attempts, rnd):
    """Solve the margin problem in coordinates ``x = T x~`` and check it in the original."""
    A_cl, Cp, n_p, n_z, n_rho = pb['A_cl'], pb['Cp'], pb['n_p'], pb['n_z'], pb['n_rho']
    gammas, scalar_reset = pb['gammas'], pb['scalar_reset']
    At = A_cl / T[:, None] * T[None, :] / pb['w0']
    c_full = Cp.reshape(-1) * T[:n_p]
    c_norm = float(np.linalg.norm(c_full))
    if c_norm == 0.0:
        raise ParameterError('plant: output matrix C_p is zero')
    c_row = np.concatenate([c_full / c_norm, np.zeros(n_z - n_p)])[None, :]
    entry = {'solver': solver, 'pass': rnd}
    attempts.append(entry)
    try:
        status, sol = _solve_margin(At, c_row, n_z, n_rho, gammas, scalar_reset, solver)
    except Exception as exc:  # solver errors (cvxpy.SolverError, numerical) -> next
        entry['status'] = f'error: {exc}'[:200]
        return None
    entry['status'] = status
    if sol is None:
        return None
    entry['margin'] = sol['t']
    # back to original coordinates and units: P = T^-1 P~ T^-1, beta = beta~ / (T_rho |C_p T_p|)
    P = _sym(sol['P'] / T[:, None] / T[None, :])
    beta = sol['beta'] / (T[n_z:] * c_norm)
    P_rho = P[n_z:, n_z:]
    Q = A_cl.T @ P + P @ A_cl
    row = P[n_z:, :]
    row_ref = np.hstack([beta[:, None] * Cp, np.zeros((n_rho, n_z - n_p)), P_rho])
    eq_res = float(np.linalg.norm(row - row_ref) / np.linalg.norm(row)) if np.any(row) else 0.0
    ver = {'P': _eig_checks(P, +1), 'lyapunov': _eig_checks(Q, -1),
           'equality_residual': eq_res, 'equality_ok': eq_res <= pb['eq_rtol']}
    if not scalar_reset:
        J = P_rho - np.diag(gammas) @ P_rho @ np.diag(gammas)
        jmin = float(np.linalg.eigvalsh(_sym(J))[0])
        ver['jump_min_eig'] = jmin
        ver['jump_ok'] = bool(jmin >= -1e-9 * np.linalg.norm(P_rho, 2))
    ok = bool(sol['t'] > pb['min_margin'] and ver['P']['ok'] and ver['lyapunov']['ok']
              and ver['equality_ok'] and ver.get('jump_ok', True))
    ver['ok'] = ok
    entry['verified'] = ok
    return {'solver': solver, 'status': status, 'sol': sol, 't': sol['t'], 'P': P, 'beta': beta,
            'P_rho': P_rho, 'ver': ver, 'ok': ok, 'T': T, 'At': At, 'c_row': c_row}


# --------------------------------------------------------------------------- API

def h_beta_test(controller, plant, *, scale: bool = True, solvers=('CLARABEL', 'SCS'),
                min_margin: float = 1e-7, eq_rtol: float = 1e-9, refine: int = 1
                ) -> StabilityResult:
    """
    H_beta (quadratic) stability test of a reset control loop.

    Parameters
    ----------
    controller : ResetController or ResetSystem
        Reset element first, fed by the error ``e = r - y``.
    plant : control.StateSpace or control.TransferFunction (or what
        :func:`cglp_core.model.reset_system.as_state_space` accepts)
        Strictly proper SISO continuous-time plant.
    scale : bool
        Solve in time-scaled, diagonally balanced coordinates (default).  Only
        switch off to observe why it is needed.
    solvers : sequence of str
        cvxpy conic solvers tried in order (Clarabel, then SCS).
    min_margin : float
        Smallest normalised LMI margin accepted as strict feasibility.
    eq_rtol : float
        Relative tolerance of ``B0^T P = C0`` in the original coordinates.
    refine : int
        Re-equilibration passes after a feasible solve (``T <- T diag(P~)^-1/2``);
        one pass typically raises the normalised margin by ~100x and makes it
        independent of the units.

    Returns
    -------
    StabilityResult
        ``verdict`` is 'certified' (a verified certificate, or a linear loop
        with Hurwitz ``A_cl``), 'not_certified' (no certificate; the test is
        only sufficient, the design is not proven unstable) or
        'base_unstable' (``A_cl`` not Hurwitz, the test does not apply).

    Raises
    ------
    ValueError
        For a controller that is not a reset system/controller or a plant that
        is not a strictly proper SISO LTI system.

    """
    if isinstance(solvers, str):
        solvers = (solvers,)
    A_cl, Cp, n_p, nr_idx, r_idx, gammas = closed_loop_matrix(controller, plant)
    n = A_cl.shape[0]
    n_rho = r_idx.size
    n_z = n - n_rho
    w0, T, At = _scaling(A_cl, True)
    eigs = np.linalg.eigvals(At) * w0
    order = np.argsort(-eigs.real)
    eigs = eigs[order]
    max_re = float(eigs.real.max())
    common = {'base_eigenvalues': eigs, 'max_real_eig': max_re, 'A_cl': A_cl, 'n_plant': n_p,
              'nonreset_states': tuple(int(i) for i in nr_idx),
              'reset_states': tuple(int(i) for i in r_idx),
              'reset_values': tuple(float(g) for g in gammas)}
    hurwitz = max_re < -1e-10 * float(np.max(np.abs(eigs)))
    if not hurwitz:
        msg = (f'{_MESSAGES["base_unstable"]}: A_cl has an eigenvalue with Re >= 0 '
               f'(max Re {max_re:.4g} rad/s); the H_beta test needs a Hurwitz base and '
               'does not apply (the reset loop is not certified)')
        return StabilityResult('base_unstable', msg, 'Hurwitz test', **common)
    if n_rho == 0:
        msg = ('certified: no resetting states, the loop is linear and A_cl is Hurwitz '
               f'(eigenvalue test, max Re {max_re:.4g} rad/s)')
        return StabilityResult('certified', msg, 'Hurwitz test (linear loop)', **common)

    if not scale:
        w0, T, At = _scaling(A_cl, False)
    scalar_reset = bool(np.all(gammas == gammas[0]))
    problem = {'A_cl': A_cl, 'Cp': Cp, 'n_p': n_p, 'n_z': n_z, 'n_rho': n_rho, 'gammas': gammas,
               'scalar_reset': scalar_reset, 'w0': w0, 'min_margin': min_margin,
               'eq_rtol': eq_rtol}

    attempts = []
    best = None
    for solver in solvers:
        T_try = T
        for rnd in range(1 + (refine if scale else 0)):
            cand = _attempt(problem, solver, T_try, attempts, rnd)
            if cand is None:
                break
            if (best is None or (cand['ok'] and not best['ok'])
                    or (cand['ok'] == best['ok'] and cand['t'] > best['t'])):
                best = cand
            if cand['t'] <= min_margin:
                break
            # one re-equilibration: T <- T diag(P~)^-1/2 gives the next P~ unit diagonal
            d = np.diag(cand['sol']['P'])
            if np.any(d <= 0) or not np.all(np.isfinite(d)):
                break
            T_try = cand['T'] / np.sqrt(d)
        if best is not None and best['ok']:
            break
        # a clean optimum at t ~ 0 is an answer, not a solver failure: stop here
        if best is not None and best['status'] == 'optimal' and best['t'] <= min_margin:
            break

    scaling = {'enabled': bool(scale), 'time_scale': w0,
               'state_scale': T if best is None else best['T']}
    if best is None:
        msg = (f'{_MESSAGES["not_certified"]}: no solver returned a solution '
               f'({attempts}); the design is not proven unstable')
        return StabilityResult('not_certified', msg, 'H_beta LMI', solver=None,
                               solver_status='failed', scaling=scaling, attempts=attempts,
                               **common)
    res = StabilityResult('not_certified', '', 'H_beta LMI', beta=best['beta'],
                          P_rho=best['P_rho'], P=best['P'], lmi_margin=best['t'],
                          solver=best['solver'], solver_status=best['status'],
                          verification=best['ver'], scaling=scaling, attempts=attempts,
                          **common)
    if best['ok']:
        res.verdict = 'certified'
        res.message = ('certified: H_beta LMI feasible (normalised margin '
                       f'{best["t"]:.3g}); the quadratic Lyapunov certificate was '
                       'verified in original coordinates')
        return res
    # No certificate: is the LMI infeasible (Farkas) or only numerically unresolved?
    farkas = _farkas_check(best['At'], best['c_row'], n_z, n_rho, gammas, scalar_reset,
                           best['sol']['duals'])
    try:
        feas_status = _solve_feasibility(best['At'], best['c_row'], n_z, n_rho, gammas,
                                         scalar_reset, best['solver'])
    except Exception as exc:
        feas_status = f'error: {exc}'[:200]
    res.verification['farkas'] = farkas
    res.verification['feasibility_problem_status'] = feas_status
    diag = _structural_diagnosis(A_cl, Cp, n_p, n_z)
    if farkas['valid'] or feas_status == 'infeasible':
        why = 'the H_beta LMI is infeasible ('
        why += 'verified dual certificate' if farkas['valid'] else 'solver infeasibility status'
        why += f', margin {best["t"]:.2g})'
    else:
        why = (f'no verified certificate (margin {best["t"]:.2g}, '
               f'{best["solver"]} {best["status"]}); numerically inconclusive')
    if diag:
        why += '; ' + diag
    res.message = f'{_MESSAGES["not_certified"]}: {why}; the design is not proven unstable'
    return res
