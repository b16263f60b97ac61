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
CgLp-PID design by loop shaping with the describing function (SPEC section 3).

Two procedures, both against a *reference design*: the linear PID with scale
``a`` (default 2.9) at crossover ``wc`` (default 2 pi 100 rad/s).

* :func:`design_same_bandwidth` ("better tracking and precision"): same
  crossover and phase margin as the reference, with less derivative action
  because the CgLp (or reset integrator) supplies phase lead ``Ph_nl``.
* :func:`design_more_bandwidth` ("more bandwidth at the same precision"): the
  highest crossover whose open-loop gain at ``w_high`` (``G_pre``) equals the
  reference's, at the same phase margin.

The lead-lag scale ``a`` is solved from the phase budget at ``wc``, by one of
two rules (``scale_rule``):

``'paper'`` (default)
    SPEC section 3 step 5, exactly as the seed paper's Table I: the phase the
    derivative must give is the one the linear PID needs at ``wc`` for the
    target margin, minus ``Ph_nl``, the element's DF phase at ``wc`` over that
    of its own ``gamma = 1`` counterpart.  So ``gamma = 1`` gives the
    reference's ``a = 2.9`` for every element.  CgLp-GSORE's lead filter has a
    double pole at ``wf`` where the PID has a single one; that extra lag
    (``atan(1/10)``, 5.7 deg at ``wc``) is not paid for, so GSORE designs
    have a DF margin that much below the target.  The seed's experiments ran
    these designs.
``'margin'``
    The derivative gives the target margin minus the margin the loop has
    without it, so every design meets the target DF margin exactly.  For the
    reset integrator and CgLp-GFORE this equals ``'paper'`` (their
    ``gamma = 1`` counterparts are the reference PID); for CgLp-GSORE it also
    pays for the extra pole.

Every :class:`Design` keeps the achieved ``pm_deg`` and the ``target_pm_deg``,
so the difference shows.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Sequence

from cglp_core.analysis.loop import gain_db_at, open_loop_df, phase_margin
from cglp_core.errors import DesignError, ParameterError
from cglp_core.model.controllers import element_order, ELEMENTS, make_controller
from cglp_core.model.elements import cglp_phase_lead, check_gamma, corner_shift
from cglp_core.model.plant import stage_model
from cglp_core.model.reset_system import ResetController
from cglp_core.validation import positive
import numpy as np

__all__ = ['GAMMAS', 'GOALS', 'SWEEP_ELEMENTS', 'SCALE_RULES', 'W_HIGH', 'Design',
           'reference_design',
           'design_for_phase_margin', 'design_same_bandwidth', 'design_more_bandwidth',
           'design_from_params', 'redesign', 'default_plant', 'gamma_sweep', 'scale_for_phase']

#: The gamma values of every comparison (SPEC section 5).
GAMMAS = (1.0, 0.8, 0.6, 0.4, 0.2, 0.0)
#: Reset controllers compared in the sweeps.
SWEEP_ELEMENTS = ('ri', 'cglp-gfore', 'cglp-gsore')
#: Frequency at which precision is measured, rad/s (2 pi 10 kHz).
W_HIGH = 2 * np.pi * 10e3
WC_DEFAULT = 2 * np.pi * 100.0
#: Rules for the lead-lag scale (module docstring); the first is the default.
SCALE_RULES = ('paper', 'margin')
#: Design procedures: the same bandwidth, or more bandwidth at the same precision; the
#: first is the default.
GOALS = ('tracking', 'bandwidth')


def check_scale_rule(scale_rule: str) -> str:
    """``scale_rule`` if it is one of :data:`SCALE_RULES`, else a ValueError naming it."""
    if scale_rule not in SCALE_RULES:
        raise ParameterError(f'scale_rule must be one of {", ".join(SCALE_RULES)}; '
                             f'got {scale_rule!r}')
    return scale_rule


def _default_plant(plant):
    return default_plant() if plant is None else plant


@dataclass(frozen=True)
class Design:
    """
    A designed controller and the numbers behind it.

    Attributes
    ----------
    element : str
        ``'linear'``, ``'ri'``, ``'cglp-gfore'`` or ``'cglp-gsore'``.
    gamma, beta, alpha : float
        Reset value, GSORE damping, corner shift (1 for linear and RI).
    phase_lead_deg : float
        ``Ph_nl``: the reset element's DF phase lead at ``wc`` over its linear
        counterpart, degrees.
    scale_a, kp : float
        Lead-lag scale and proportional gain (V/m).
    wc : float
        Design crossover, rad/s.
    pm_deg : float
        Achieved DF phase margin, degrees.
    g_pre_db : float
        Open-loop DF gain at ``w_high``, dB.
    controller : ResetController
        The controller itself.
    target_pm_deg : float
        The phase margin the design aimed at (the reference's); ``pm_deg``
        falls short of it under the ``'paper'`` rule for CgLp-GSORE.
    goal : {'tracking', 'bandwidth'}
    wr_ratio, wf_ratio : float
        CgLp corners over ``wc``.
    scale_rule : {'paper', 'margin'}
        How ``scale_a`` was solved (module docstring).

    """

    element: str
    gamma: float
    beta: float
    alpha: float
    phase_lead_deg: float
    scale_a: float
    kp: float
    wc: float
    pm_deg: float
    g_pre_db: float
    controller: ResetController = field(repr=False, compare=False)
    target_pm_deg: float = float('nan')
    goal: str = 'tracking'
    wr_ratio: float = 1.0
    wf_ratio: float = 10.0
    scale_rule: str = 'paper'

    @property
    def wc_hz(self) -> float:
        return self.wc / (2 * np.pi)

    def to_dict(self) -> dict:
        """Return the ``cglp design --json`` object."""
        return {
            'element': self.element, 'gamma': self.gamma, 'beta': self.beta,
            'alpha': self.alpha, 'phase_lead_deg': self.phase_lead_deg,
            'scale_a': self.scale_a, 'kp': self.kp, 'wc_hz': self.wc_hz,
            'pm_deg': self.pm_deg, 'target_pm_deg': self.target_pm_deg,
            'g_pre_db': self.g_pre_db, 'scale_rule': self.scale_rule,
        }

    def rebuild(self, **changes) -> ResetController:
        """Build a controller with the same design numbers and some changed (e.g. kp)."""
        args = {'element': self.element, 'wc': self.wc, 'scale_a': self.scale_a, 'kp': self.kp,
                'gamma': self.gamma, 'beta': self.beta, 'alpha': self.alpha,
                'wr_ratio': self.wr_ratio, 'wf_ratio': self.wf_ratio}
        args.update(changes)
        if args['element'] in ('linear', 'ri'):
            args.pop('alpha')
        return make_controller(**args)


def scale_for_phase(phase_deg: float) -> float:
    """
    Lead-lag scale ``a`` whose phase at ``wc`` is ``phase_deg``.

    ``(1 + s a/wc)/(1 + s/(a wc))`` has phase ``atan(a) - atan(1/a) =
    2 atan(a) - 90 deg`` at ``wc``, so ``a = tan((phase + 90 deg)/2)``.
    """
    if not -90.0 < phase_deg < 90.0:
        raise ParameterError(f'the lead-lag must give a phase in (-90, 90) deg at wc; '
                             f'the design needs {phase_deg:.2f} deg')
    return float(np.tan(np.radians(phase_deg + 90.0) / 2.0))


def _phase_lead(element: str, gamma: float, beta: float, wc: float, wr_ratio: float,
                wf_ratio: float) -> float:
    if element == 'linear' or gamma == 1.0:
        return 0.0
    if element == 'ri':
        ci = make_controller('ri', wc, 1.0, 1.0, gamma=gamma).reset_element
        return float(np.angle(open_loop_df(ci, (np.array([1.0]), np.array([1.0])), [wc])[0],
                              deg=True) + 90.0)
    lead = cglp_phase_lead([wc], wr_ratio * wc, wf_ratio * wc, gamma, element_order(element),
                           beta)
    return float(lead[0])


def _bare_margin(controller, plant, wc: float) -> float:
    """Phase margin at ``wc`` of a controller built with ``a = 1`` (no lead-lag phase)."""
    return float(np.angle(-open_loop_df(controller, plant, [wc])[0], deg=True))


def _tune(element: str, gamma: float, pm_deg: float, wc: float, plant, beta: float,
          wr_ratio: float, wf_ratio: float, scale_rule: str = 'paper'):
    """Scale ``a`` from the phase budget at ``wc``, then ``Kp`` for unit DF gain there."""
    order = element_order(element)
    alpha = corner_shift(gamma, order) if element.startswith('cglp') else 1.0
    if not np.isfinite(alpha):
        raise ParameterError(
            'gamma = -1 makes the corner shift alpha unbounded; use gamma in (-1, 1]')
    common = {'gamma': gamma, 'beta': beta, 'wr_ratio': wr_ratio, 'wf_ratio': wf_ratio}
    if element.startswith('cglp'):
        common['alpha'] = alpha
    # Margin without the lead-lag (a = 1 makes it unity) tells what it must add.
    if scale_rule == 'margin' or element == 'linear':
        pm_bare = _bare_margin(make_controller(element, wc, 1.0, 1.0, **common), plant, wc)
    else:
        # SPEC step 5: the linear PID's derivative phase minus Ph_nl, where Ph_nl is
        # measured against the element's own gamma = 1 counterpart, not the PID.
        pm_bare = (_bare_margin(make_controller('linear', wc, 1.0, 1.0), plant, wc)
                   + _phase_lead(element, gamma, beta, wc, wr_ratio, wf_ratio))
    a = scale_for_phase(pm_deg - pm_bare)
    unit = make_controller(element, wc, a, 1.0, **common)
    kp = 1.0 / float(np.abs(open_loop_df(unit, plant, [wc])[0]))
    return make_controller(element, wc, a, kp, **common), a, kp, alpha


def design_for_phase_margin(element: str, gamma: float, pm_deg: float, wc: float = WC_DEFAULT,
                            plant=None, beta: float = 1.0, wr_ratio: float = 1.0,
                            wf_ratio: float = 10.0, w_high: float = W_HIGH,
                            goal: str = 'tracking', scale_rule: str = 'paper') -> Design:
    """
    Design ``element`` for DF phase margin ``pm_deg`` at crossover ``wc`` rad/s.

    The scale ``a`` comes from the phase budget at ``wc`` by ``scale_rule``
    (module docstring) and ``Kp`` puts the open-loop DF gain at 1 there.
    ``pm_deg`` of the result is the margin re-measured over all crossovers, so
    a second crossover would show; ``target_pm_deg`` is ``pm_deg`` as asked.
    """
    if element not in ELEMENTS:
        raise ParameterError(f'element must be one of {", ".join(ELEMENTS)}; got {element!r}')
    check_scale_rule(scale_rule)
    plant = _default_plant(plant)
    g = 1.0 if element == 'linear' else check_gamma(gamma)
    if not np.isfinite(pm_deg) or not 0.0 < pm_deg < 90.0:
        raise ParameterError(f'pm_deg must lie in (0, 90), got {pm_deg!r}')
    controller, a, kp, alpha = _tune(element, g, pm_deg, wc, plant, beta, wr_ratio, wf_ratio,
                                     scale_rule)
    margins = phase_margin(controller, plant, wc)
    return Design(
        element=element, gamma=g, beta=float(beta), alpha=float(alpha),
        phase_lead_deg=_phase_lead(element, g, beta, wc, wr_ratio, wf_ratio),
        scale_a=a, kp=kp, wc=wc, pm_deg=margins.pm_deg,
        g_pre_db=gain_db_at(controller, plant, w_high), controller=controller,
        target_pm_deg=float(pm_deg), goal=goal, wr_ratio=wr_ratio, wf_ratio=wf_ratio,
        scale_rule=scale_rule)


def reference_design(wc: float = WC_DEFAULT, plant=None, scale_a: float | None = 2.9,
                     pm_deg: float | None = None, w_high: float = W_HIGH) -> Design:
    """
    Design the linear reference PID: scale ``a = scale_a``, or ``a`` solved for ``pm_deg``.

    With ``scale_a`` the target phase margin of the other designs is this
    design's own margin on the model.
    """
    plant = _default_plant(plant)
    if pm_deg is not None:
        return design_for_phase_margin('linear', 1.0, pm_deg, wc, plant, w_high=w_high)
    if scale_a is None or not np.isfinite(scale_a) or scale_a <= 1.0:
        raise ParameterError(f'scale_a must be a finite number > 1, got {scale_a!r}')
    unit = make_controller('linear', wc, scale_a, 1.0)
    kp = 1.0 / float(np.abs(open_loop_df(unit, plant, [wc])[0]))
    controller = make_controller('linear', wc, scale_a, kp)
    margins = phase_margin(controller, plant, wc)
    return Design(element='linear', gamma=1.0, beta=1.0, alpha=1.0, phase_lead_deg=0.0,
                  scale_a=float(scale_a), kp=kp, wc=wc, pm_deg=margins.pm_deg,
                  g_pre_db=gain_db_at(controller, plant, w_high), controller=controller,
                  target_pm_deg=margins.pm_deg)


def _reference_margin(reference: Design) -> float:
    """
    Return the reference's DF phase margin, the target of every design.

    Raises DesignError if it is unusable.
    """
    pm = reference.pm_deg
    if not (np.isfinite(pm) and 0.0 < pm < 90.0):
        raise DesignError(
            f'the reference linear PID (wc = {reference.wc / (2 * np.pi):g} Hz, a = '
            f'{reference.scale_a:g}) has a DF phase margin of {pm:.1f} deg on this plant; the '
            'designs need it in (0, 90) deg: choose another wc_hz or ref_scale (or pm_deg)')
    return float(pm)


def design_same_bandwidth(element: str, gamma: float, reference: Design | None = None,
                          plant=None, beta: float = 1.0, wr_ratio: float = 1.0,
                          wf_ratio: float = 10.0, w_high: float = W_HIGH,
                          scale_rule: str = 'paper') -> Design:
    """
    "Better tracking and precision": the reference's ``wc`` and phase margin.

    ``scale_rule`` as in :func:`design_for_phase_margin`.
    """
    check_scale_rule(scale_rule)
    plant = _default_plant(plant)
    reference = reference or reference_design(plant=plant, w_high=w_high)
    if element == 'linear':
        return reference
    return design_for_phase_margin(element, gamma, _reference_margin(reference), reference.wc,
                                   plant, beta,
                                   wr_ratio, wf_ratio, w_high, goal='tracking',
                                   scale_rule=scale_rule)


def design_more_bandwidth(element: str, gamma: float, reference: Design | None = None,
                          plant=None, beta: float = 1.0, wr_ratio: float = 1.0,
                          wf_ratio: float = 10.0, w_high: float = W_HIGH,
                          scale_rule: str = 'paper') -> Design:
    """
    "More bandwidth at the same precision": ``G_pre`` and phase margin of the reference.

    Iterates on ``wc`` (Brent's method on ``log wc``) until the open-loop gain at
    ``w_high`` equals the reference's.  At each ``wc`` the scale follows
    ``scale_rule``; under ``'paper'`` the derivative phase is the one the linear
    PID needs at that ``wc`` minus ``Ph_nl``.
    """
    check_scale_rule(scale_rule)
    plant = _default_plant(plant)
    reference = reference or reference_design(plant=plant, w_high=w_high)
    if element == 'linear':
        return reference

    g = check_gamma(gamma)
    pm = _reference_margin(reference)

    def mismatch(log_wc: float) -> float:
        controller = _tune(element, g, pm, float(np.exp(log_wc)), plant, beta,
                           wr_ratio, wf_ratio, scale_rule)[0]
        return gain_db_at(controller, plant, w_high) - reference.g_pre_db

    lo, hi = np.log(reference.wc / 4.0), np.log(reference.wc * 4.0)
    f_lo, f_hi = mismatch(lo), mismatch(hi)
    if f_lo * f_hi > 0:
        raise ParameterError(f'no crossover between {np.exp(lo) / 2 / np.pi:.1f} and '
                             f'{np.exp(hi) / 2 / np.pi:.1f} Hz matches the reference G_pre '
                             f'({reference.g_pre_db:.2f} dB) for {element} at gamma = {gamma}')
    from scipy import optimize    # 1.4 s to import: not for the nodes' parameter tables
    wc = float(np.exp(optimize.brentq(mismatch, lo, hi, xtol=1e-10)))
    return design_for_phase_margin(element, g, pm, wc, plant, beta, wr_ratio,
                                   wf_ratio, w_high, goal='bandwidth', scale_rule=scale_rule)


def gamma_sweep(goal: str = 'tracking', gammas: Sequence[float] = GAMMAS,
                elements: Sequence[str] = SWEEP_ELEMENTS, reference: Design | None = None,
                plant=None, beta: float = 1.0, include_reference: bool = False,
                scale_rule: str = 'paper') -> list[Design]:
    """Every element at every gamma, designed for ``goal`` ('tracking' or 'bandwidth')."""
    procedures = {'tracking': design_same_bandwidth, 'bandwidth': design_more_bandwidth}
    if goal not in procedures:
        raise ParameterError(f'goal must be one of {", ".join(GOALS)}, got {goal!r}')
    plant = _default_plant(plant)
    reference = reference or reference_design(plant=plant)
    designs = [reference] if include_reference else []
    for element in elements:
        for gamma in gammas:
            designs.append(procedures[goal](element, gamma, reference, plant, beta,
                                            scale_rule=scale_rule))
    return designs


# ---------------------------------------------------------------- flat parameters

def default_plant():
    """Return the stage model ``G(s)`` in m/V (:func:`cglp_core.model.plant.stage_model`)."""
    return stage_model()


def design_from_params(element: str, gamma: float | None = None, beta: float = 1.0,
                       wc_hz: float = 100.0, pm_deg: float | None = None,
                       ref_scale: float = 2.9, wr_ratio: float = 1.0, wf_ratio: float = 10.0,
                       goal: str = 'tracking', plant=None, scale_rule: str = 'paper'):
    """
    Design a controller from the flat parameters used by the CLI and the ROS nodes.

    The reference is the linear PID at ``wc_hz`` with lead-lag scale
    ``ref_scale`` (or, with ``pm_deg``, the scale that gives that phase
    margin); ``goal='tracking'`` then designs ``element`` at the reference's
    crossover and phase margin (:func:`cglp_core.design.design_same_bandwidth`),
    ``goal='bandwidth'`` at its ``G_pre`` and phase margin
    (:func:`cglp_core.design.design_more_bandwidth`).

    Parameters
    ----------
    element : {'linear', 'ri', 'cglp-gfore', 'cglp-gsore'}
        Controller family to design (:data:`cglp_core.model.controllers.ELEMENTS`).
    gamma : float
        Reset value in [-1, 1]; required unless ``element='linear'``.
    beta : float
        GSORE damping (> 0).
    wc_hz : float
        Reference crossover, Hz (> 0).
    pm_deg : float, optional
        Reference phase margin in (0, 90) deg, instead of ``ref_scale``.
    ref_scale : float
        Reference lead-lag scale ``a`` (> 1), used when ``pm_deg`` is None.
    wr_ratio, wf_ratio : float
        CgLp corners relative to ``wc``.
    goal : {'tracking', 'bandwidth'}
        What the design keeps from the reference (see above).
    plant : LTI, optional
        Plant model in m/V; the stage model by default.
    scale_rule : {'paper', 'margin'}
        Lead-lag scale rule (:mod:`cglp_core.design`).

    Returns
    -------
    cglp_core.design.Design

    """
    if element not in ELEMENTS:
        raise ParameterError(f'element must be one of {", ".join(ELEMENTS)}; got {element!r}')
    if goal not in GOALS:
        raise ParameterError(f'goal must be one of {", ".join(GOALS)}, got {goal!r}')
    if gamma is None:
        if element != 'linear':
            raise ParameterError(
                f'gamma is required for element {element!r} (a number in [-1, 1])')
        gamma = 1.0
    wc = 2.0 * np.pi * positive(wc_hz, 'wc_hz')
    plant = default_plant() if plant is None else plant
    if pm_deg is None:
        scale = positive(ref_scale, 'ref_scale')
        if scale <= 1.0:
            raise ParameterError(f'ref_scale must be a finite number > 1, got {ref_scale!r}')
        reference = reference_design(wc=wc, plant=plant, scale_a=scale)
    else:
        reference = reference_design(wc=wc, plant=plant, pm_deg=float(pm_deg))
    procedure = design_same_bandwidth if goal == 'tracking' else design_more_bandwidth
    return procedure(element, gamma, reference, plant, float(beta), float(wr_ratio),
                     float(wf_ratio), scale_rule=scale_rule)


def redesign(design, gamma: float, plant=None, targets=None):
    """
    ``design``'s element redesigned at ``gamma`` with the same procedure and targets.

    ``goal='tracking'``: the same crossover ``wc`` and target phase margin;
    ``goal='bandwidth'``: the same ``G_pre`` (open-loop gain at ``w_high``)
    and target phase margin, iterating on ``wc``.  ``targets`` (a Design)
    supplies the targets when they should come from an earlier design than
    ``design`` (so repeated changes do not drift).
    """
    if design.element == 'linear':
        raise ParameterError("gamma cannot be changed for element 'linear' (no reset element)")
    g = check_gamma(gamma)
    plant = default_plant() if plant is None else plant
    ref = design if targets is None else targets
    pm = ref.target_pm_deg if np.isfinite(ref.target_pm_deg) else ref.pm_deg
    if design.goal == 'bandwidth':
        stand_in = dataclasses.replace(ref, pm_deg=pm)
        return design_more_bandwidth(design.element, g, stand_in, plant, design.beta,
                                     design.wr_ratio, design.wf_ratio,
                                     scale_rule=design.scale_rule)
    return design_for_phase_margin(design.element, g, pm, ref.wc, plant, design.beta,
                                   design.wr_ratio, design.wf_ratio, goal=design.goal,
                                   scale_rule=design.scale_rule)
