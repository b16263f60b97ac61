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
Reset elements of SPEC section 1, the CgLp element, and its corner shift.

Frequencies are in rad/s.  ``gamma`` is the reset value of the resetting
states, meaningful on [-1, 1]; ``gamma = 1`` gives the base linear system.
"""
from __future__ import annotations

from functools import lru_cache

from cglp_core.errors import ParameterError
from cglp_core.model.describing_function import hosidf
from cglp_core.model.reset_system import ResetSystem
from cglp_core.validation import positive
import numpy as np

__all__ = [
    'clegg_integrator', 'generalized_ci', 'fore', 'gfore', 'sore', 'gsore',
    'cglp_gfore', 'cglp_gsore', 'cglp_series', 'corner_shift', 'cglp_phase_lead', 'check_gamma',
]


def check_gamma(gamma, name: str = 'gamma') -> float:
    """Validate a reset value; returns it as float."""
    try:
        g = float(gamma)
    except (TypeError, ValueError):
        raise ParameterError(f'{name} must be a number in [-1, 1], got {gamma!r}') from None
    if not np.isfinite(g) or g < -1.0 or g > 1.0:
        raise ParameterError(f'{name} must lie in [-1, 1], got {gamma!r}')
    return g


_positive = positive


def _damping(beta) -> float:
    return positive(beta, 'beta')


def clegg_integrator() -> ResetSystem:
    """Clegg integrator: ``1/s`` reset to zero."""
    return ResetSystem(0.0, 1.0, 1.0, 0.0, 0.0, name='CI')


def generalized_ci(gamma: float) -> ResetSystem:
    """Generalized Clegg integrator: ``1/s`` with ``A_rho = gamma``."""
    return ResetSystem(0.0, 1.0, 1.0, 0.0, check_gamma(gamma), name='GCI')


def gfore(wr: float, gamma: float) -> ResetSystem:
    """Generalized first-order reset element ``wr/(s + wr)``, ``A_rho = gamma``."""
    wr = _positive(wr, 'wr')
    return ResetSystem(-wr, wr, 1.0, 0.0, check_gamma(gamma), name='GFORE')


def fore(wr: float) -> ResetSystem:
    """First-order reset element (full reset, ``gamma = 0``)."""
    return gfore(wr, 0.0).with_reset(0.0)


def gsore(wr: float, beta: float = 1.0, gamma: float = 0.0) -> ResetSystem:
    """Generalized second-order reset element ``wr^2/(s^2 + 2 beta wr s + wr^2)``."""
    wr = _positive(wr, 'wr')
    beta = _damping(beta)
    g = check_gamma(gamma)
    return ResetSystem([[0.0, 1.0], [-wr ** 2, -2.0 * beta * wr]], [0.0, wr ** 2], [1.0, 0.0],
                       0.0, [g, g], name='GSORE')


def sore(wr: float, beta: float = 1.0) -> ResetSystem:
    """Second-order reset element (full reset)."""
    return gsore(wr, beta, 0.0)


@lru_cache(maxsize=256)
def _corner_shift(order: int, gamma: float) -> float:
    if gamma == 1.0:
        return 1.0
    if gamma == -1.0:
        return float('inf')
    # alpha depends on gamma and the order only (the DF is a function of w/wr,
    # and the high-frequency ratio does not depend on beta); the ratio
    # approaches its limit as 1/w, so a Richardson step removes that term.
    element = gfore(1.0, gamma) if order == 1 else gsore(1.0, 1.0, gamma)
    w = np.array([1e5, 2e5])
    ratio = np.abs(hosidf(element, w, 1)) / np.abs(element.linear_response(w))
    limit = 2.0 * ratio[1] - ratio[0]
    return float(limit ** (1.0 / order))


def corner_shift(gamma: float, order: int = 1) -> float:
    """
    Corner-frequency shift ``alpha(gamma)`` of a reset lag filter.

    ``alpha = (|DF(w)| / |linear(w)|)^(1/order)`` in the limit ``w >> wr``
    (SPEC section 2). It is 1 at ``gamma = 1`` and unbounded as ``gamma -> -1``.

    Parameters
    ----------
    gamma : float
        Reset value in [-1, 1].
    order : {1, 2}
        1 for GFORE, 2 for GSORE.

    """
    g = check_gamma(gamma)
    if order not in (1, 2):
        raise ParameterError(f'order must be 1 or 2, got {order!r}')
    return _corner_shift(int(order), g)


def _alpha_or_default(alpha, gamma: float, order: int) -> float:
    if alpha is None:
        alpha = corner_shift(gamma, order)
        if not np.isfinite(alpha):
            raise ParameterError('gamma = -1 makes the corner shift alpha unbounded; '
                                 'give alpha explicitly or use gamma in (-1, 1]')
        return alpha
    return _positive(alpha, 'alpha')


def _check_corners(wr: float, wf: float) -> tuple[float, float]:
    wr = _positive(wr, 'wr')
    wf = _positive(wf, 'wf')
    if wf <= wr:
        raise ParameterError(f'wf must be greater than wr ({wr:g} rad/s), got {wf:g} rad/s')
    return wr, wf


def cglp_gfore(wr: float, wf: float, gamma: float, alpha: float | None = None) -> ResetSystem:
    """
    First-order CgLp as one reset system (SPEC section 1).

    ``R = 1/(s/wra + 1)`` with ``A_rho = gamma`` in series with
    ``L = (s/wr + 1)/(s/wf + 1)``; ``wra = wr/alpha``, with ``alpha`` from
    :func:`corner_shift` unless given.
    """
    wr, wf = _check_corners(wr, wf)
    g = check_gamma(gamma)
    wra = wr / _alpha_or_default(alpha, g, 1)
    A = [[-wra, 0.0], [wf, -wf]]
    B = [wra, 0.0]
    C = [wf / wr, 1.0 - wf / wr]
    return ResetSystem(A, B, C, 0.0, [g, 1.0], name='CgLp-GFORE')


def cglp_gsore(wr: float, wf: float, gamma: float, beta: float = 1.0,
               alpha: float | None = None) -> ResetSystem:
    """Second-order CgLp as one reset system (SPEC section 1)."""
    wr, wf = _check_corners(wr, wf)
    g = check_gamma(gamma)
    b = _damping(beta)
    wra = wr / _alpha_or_default(alpha, g, 2)
    A = [[0.0, 1.0, 0.0, 0.0],
         [-wra ** 2, -2.0 * b * wra, 0.0, 0.0],
         [0.0, 0.0, 0.0, 1.0],
         [1.0, 0.0, -wf ** 2, -2.0 * wf]]
    B = [0.0, wra ** 2, 0.0, 0.0]
    C = [wf ** 2 / wr ** 2, 0.0, wf ** 2 - wf ** 4 / wr ** 2,
         2.0 * b * wf ** 2 / wr - 2.0 * wf ** 3 / wr ** 2]
    return ResetSystem(A, B, C, 0.0, [g, g, 1.0, 1.0], name='CgLp-GSORE')


def cglp_series(order: int, wr: float, wf: float, gamma: float, beta: float = 1.0,
                alpha: float | None = None):
    """
    Build CgLp as a reset lag filter followed by its linear lead filter.

    The same element as :func:`cglp_gfore` / :func:`cglp_gsore` (their DFs
    agree), kept as two blocks: the reset filter has only 1 or 2 states, so
    its DF is several times cheaper to evaluate than the flat form's.
    """
    from cglp_core.model.reset_system import ResetController
    import control
    wr, wf = _check_corners(wr, wf)
    g = check_gamma(gamma)
    s = control.tf('s')
    if order == 1:
        reset = gfore(wr / _alpha_or_default(alpha, g, 1), g)
        lead = (s / wr + 1) / (s / wf + 1)
        name = 'CgLp-GFORE'
    elif order == 2:
        b = _damping(beta)
        reset = gsore(wr / _alpha_or_default(alpha, g, 2), b, g)
        lead = ((s / wr) ** 2 + 2 * b * s / wr + 1) / ((s / wf) ** 2 + 2 * s / wf + 1)
        name = 'CgLp-GSORE'
    else:
        raise ParameterError(f'order must be 1 or 2, got {order!r}')
    return ResetController(reset, [lead], name=name)


def cglp_phase_lead(w, wr: float, wf: float, gamma: float, order: int = 1,
                    beta: float = 1.0) -> np.ndarray:
    """
    Phase lead of CgLp over its linear counterpart (gamma = 1), in degrees.

    ``DF phase(gamma) - phase(gamma = 1)`` at each frequency in ``w`` (rad/s).
    """
    if order == 1:
        reset, linear = cglp_gfore(wr, wf, gamma), cglp_gfore(wr, wf, 1.0)
    elif order == 2:
        reset, linear = cglp_gsore(wr, wf, gamma, beta), cglp_gsore(wr, wf, 1.0, beta)
    else:
        raise ParameterError(f'order must be 1 or 2, got {order!r}')
    lead = np.angle(hosidf(reset, w, 1) / linear.linear_response(w), deg=True)
    return lead
