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
Series PID, CgLp-PID and reset-integrator controllers (SPEC section 3).

    PID(s) = Kp (s + wi)/s * (1 + s/wd)/(1 + s/wt) * 1/(1 + s/wf)
    wd = wc/a, wt = a wc, wi = wc/10, wf = 10 wc

Every controller is a :class:`~cglp_core.model.reset_system.ResetController`: the
reset element comes first and is fed by the error.  In a CgLp-PID the CgLp
replaces the PID's low-pass (its lead filter holds the pole at ``wf``); the
linear PID is built the same way with a non-resetting low-pass, so one code
path serves all four elements.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from cglp_core.errors import ParameterError
from cglp_core.model.elements import check_gamma, corner_shift, generalized_ci, gfore, gsore
from cglp_core.model.reset_system import ResetController
from cglp_core.validation import positive
import numpy as np

if TYPE_CHECKING:
    import control

__all__ = ['ELEMENTS', 'element_order', 'pi_block', 'lead_lag_block', 'make_controller']

#: Controller families understood by :func:`make_controller`.
ELEMENTS = ('linear', 'ri', 'cglp-gfore', 'cglp-gsore')

_ORDER = {'linear': 1, 'ri': 1, 'cglp-gfore': 1, 'cglp-gsore': 2}


def element_order(element: str) -> int:
    """Order of the element's reset filter (used by ``alpha``)."""
    _check_element(element)
    return _ORDER[element]


def _check_element(element: str) -> None:
    if element not in ELEMENTS:
        raise ParameterError(f'element must be one of {", ".join(ELEMENTS)}; got {element!r}')


_check_positive = positive


# python-control is imported where a block is built, not with this module:
# cglp_core.design (hence every node's parameter table) imports ELEMENTS from
# here, and python-control costs 4 s of CPU to import on the lab PC.

def pi_block(kp: float, wi: float) -> control.TransferFunction:
    """``Kp (s + wi)/s``: one state, the integral of its input."""
    import control
    return control.tf([kp, kp * wi], [1.0, 0.0])


def lead_lag_block(wc: float, a: float) -> control.TransferFunction:
    """``(1 + s/wd)/(1 + s/wt)`` with ``wd = wc/a`` and ``wt = a wc``."""
    import control
    wd, wt = wc / a, wc * a
    return control.tf([1.0 / wd, 1.0], [1.0 / wt, 1.0])


def make_controller(element: str, wc: float, scale_a: float, kp: float, gamma: float = 1.0,
                    beta: float = 1.0, wr_ratio: float = 1.0, wf_ratio: float = 10.0,
                    wi_ratio: float = 0.1, alpha: float | None = None) -> ResetController:
    """
    Build one of the four controllers of SPEC section 3.

    Parameters
    ----------
    element : {'linear', 'ri', 'cglp-gfore', 'cglp-gsore'}
        Controller family.  ``'linear'`` ignores ``gamma``.
    wc : float
        Crossover frequency, rad/s.
    scale_a : float
        Lead-lag scale ``a`` (``wd = wc/a``, ``wt = a wc``).
    kp : float
        Proportional gain (V/m with the stage model in m/V).
    gamma : float
        Reset value in [-1, 1].
    beta : float
        Damping of the second-order CgLp.
    wr_ratio, wf_ratio, wi_ratio : float
        ``wr = wr_ratio wc``, ``wf = wf_ratio wc``, ``wi = wi_ratio wc``.
    alpha : float, optional
        Corner shift; computed from ``gamma`` when omitted.

    """
    import control
    _check_element(element)
    wc = _check_positive(wc, 'wc')
    a = _check_positive(scale_a, 'scale_a')
    kp = _check_positive(kp, 'kp')
    g = check_gamma(gamma)
    wr = wc * _check_positive(wr_ratio, 'wr_ratio')
    wf = wc * _check_positive(wf_ratio, 'wf_ratio')
    wi = wc * _check_positive(wi_ratio, 'wi_ratio')
    if wf <= wr:
        raise ParameterError(f'wf_ratio must exceed wr_ratio ({wr_ratio:g}), got {wf_ratio!r}')
    # Coefficients are written out: python-control's s-expression arithmetic
    # cost 90% of a design (the bandwidth goal builds hundreds of controllers).
    if element == 'linear':
        low_pass = gfore(wf, 1.0)
        return ResetController(low_pass, [pi_block(kp, wi), lead_lag_block(wc, a)],
                               name='linear PID', integrator_block=0)
    if element == 'ri':
        # The integrator itself resets; the rest of the PID is one linear block.
        rest = control.tf(kp * np.polymul([1.0, wi], [a / wc, 1.0]),
                          np.polymul([1.0 / (a * wc), 1.0], [1.0 / wf, 1.0]))
        return ResetController(generalized_ci(g), [rest], name='RI-PID', integrator_block=-1)
    order = _ORDER[element]
    if alpha is None:
        alpha = corner_shift(g, order)
        if not np.isfinite(alpha):
            raise ParameterError('gamma = -1 makes the corner shift alpha unbounded; '
                                 'give alpha explicitly or use gamma in (-1, 1]')
    wra = wr / _check_positive(alpha, 'alpha')
    if order == 1:
        reset = gfore(wra, g)
        lead = control.tf([1.0 / wr, 1.0], [1.0 / wf, 1.0])
        name = 'CgLp-GFORE PID'
    else:
        beta = _check_positive(beta, 'beta')
        reset = gsore(wra, beta, g)
        lead = control.tf([1.0 / wr ** 2, 2.0 * beta / wr, 1.0],
                          [1.0 / wf ** 2, 2.0 / wf, 1.0])
        name = 'CgLp-GSORE PID'
    reset = type(reset)(reset.A, reset.B, reset.C, reset.D, reset.A_rho, name=name.split()[0])
    return ResetController(reset, [lead, pi_block(kp, wi), lead_lag_block(wc, a)],
                           name=name, integrator_block=1)
