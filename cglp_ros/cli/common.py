"""Argument parsing shared by the commands that design a controller.

``cglp design``, ``cglp simulate`` and the experiment commands take the same
design flags::

    ELEMENT                      linear | ri | cglp-gfore | cglp-gsore
    --gamma G                    reset value in [-1, 1] (required unless linear)
    --beta B                     GSORE damping (default 1)
    --goal tracking|bandwidth    same crossover and PM as the reference, or
                                 same G_pre and PM (more bandwidth)
    --wc-hz F                    reference crossover, Hz (default 100)
    --ref-scale A | --pm-deg P   reference PID: lead-lag scale a (default 2.9)
                                 or the phase margin to solve a for
    --wr-ratio, --wf-ratio       CgLp corners relative to wc (default 1, 10)
    --scale-rule paper|margin    lead-lag scale rule (cglp_core.design; default
                                 paper, the seed's Table I)

Use :func:`add_design_arguments` on a sub-parser and :func:`design_from_args`
on the parsed namespace; the latter raises ``ValueError`` naming the flag, which
``cglp`` reports as a one-line error with exit status 2.
"""
from __future__ import annotations

import argparse
import math
from cglp_core.errors import ParameterError

ELEMENT_CHOICES = ('linear', 'ri', 'cglp-gfore', 'cglp-gsore')


def add_design_arguments(parser: argparse.ArgumentParser, element: bool = True) -> None:
    """Add the design flags (and the positional ``element`` unless ``element=False``)."""
    if element:
        parser.add_argument('element', choices=ELEMENT_CHOICES, metavar='ELEMENT',
                            help=f'controller: {" | ".join(ELEMENT_CHOICES)}')
    group = parser.add_argument_group('design')
    group.add_argument('--gamma', type=float, default=None,
                       help='reset value in [-1, 1] (required unless ELEMENT is linear)')
    group.add_argument('--beta', type=float, default=1.0, help='GSORE damping (default 1)')
    group.add_argument('--goal', choices=('tracking', 'bandwidth'), default='tracking',
                       help='tracking: same crossover and phase margin as the reference; '
                            'bandwidth: same G_pre and phase margin (default tracking)')
    group.add_argument('--wc-hz', type=float, default=100.0,
                       help='reference crossover frequency, Hz (default 100)')
    ref = group.add_mutually_exclusive_group()
    ref.add_argument('--ref-scale', type=float, default=2.9,
                     help='reference PID lead-lag scale a > 1 (default 2.9)')
    ref.add_argument('--pm-deg', type=float, default=None,
                     help='reference phase margin in (0, 90) deg (solves a instead of --ref-scale)')
    group.add_argument('--wr-ratio', type=float, default=1.0,
                       help='CgLp corner wr / wc (default 1)')
    group.add_argument('--wf-ratio', type=float, default=10.0,
                       help='CgLp lead pole wf / wc (default 10)')
    add_scale_rule_argument(group)


def add_scale_rule_argument(parser) -> None:
    """``--scale-rule paper|margin`` (``cglp_core.design.SCALE_RULES``)."""
    from cglp_core.design import SCALE_RULES
    parser.add_argument('--scale-rule', choices=SCALE_RULES, default=SCALE_RULES[0],
                        help='lead-lag scale: paper = SPEC step 5 as the seed\'s Table I '
                             '(gamma = 1 gives the reference a for every element); margin = '
                             'meet the reference phase margin exactly (default paper)')


def add_saturation_argument(parser) -> None:
    """``--saturation V``: the stage's amplifier limit, overriding the preset's."""
    parser.add_argument('--saturation', type=float, default=None, metavar='V',
                        help="amplifier limit of the stage, V > 0 (default: the preset's: "
                             'none on nominal); the controller saturates at the same limit')


def saturation_from_args(args) -> float | None:
    """``--saturation`` checked: None (the preset's) or a finite number of volts > 0."""
    value = getattr(args, 'saturation', None)
    if value is None:
        return None
    from cglp_core.validation import positive
    return positive(value, '--saturation', unit=' V')


def _check(value, flag: str, lo: float, hi: float, lo_open: bool = True,
           hi_open: bool = True) -> float:
    from cglp_core.validation import in_range
    return in_range(value, flag, lo, hi, lo_open, hi_open)


def design_from_args(args: argparse.Namespace, plant=None):
    """The :class:`cglp_core.design.Design` the parsed design flags ask for.

    Raises
    ------
    ValueError
        A flag out of range, with the flag named.
    """
    from cglp_core.design import design_from_params
    element = args.element
    gamma = getattr(args, 'gamma', None)
    if gamma is None and element != 'linear':
        raise ParameterError(f'--gamma is required for {element} (a number in [-1, 1])')
    if gamma is not None:
        _check(gamma, '--gamma', -1.0, 1.0, lo_open=False, hi_open=False)
    _check(args.beta, '--beta', 0.0, math.inf)
    _check(args.wc_hz, '--wc-hz', 0.0, math.inf)
    if args.pm_deg is not None:
        _check(args.pm_deg, '--pm-deg', 0.0, 90.0)
    else:
        _check(args.ref_scale, '--ref-scale', 1.0, math.inf)
    _check(args.wr_ratio, '--wr-ratio', 0.0, math.inf)
    _check(args.wf_ratio, '--wf-ratio', args.wr_ratio, math.inf)
    return design_from_params(element, gamma, beta=args.beta, wc_hz=args.wc_hz,
                              pm_deg=args.pm_deg, ref_scale=args.ref_scale,
                              wr_ratio=args.wr_ratio, wf_ratio=args.wf_ratio,
                              goal=args.goal, plant=plant,
                              scale_rule=getattr(args, 'scale_rule', 'paper'))


def add_plant_frf_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--plant-frf FRF.csv`` and ``--min-coherence C`` (design on measured FRF data)."""
    group = parser.add_argument_group('plant')
    group.add_argument('--plant-frf', metavar='FRF.csv', default=None,
                       help='design on this measured FRF (freq_hz,re,im,coherence; '
                            '`cglp identify --out`) instead of the stage model')
    group.add_argument('--min-coherence', type=float, default=0.8,
                       help='warn when the FRF coherence at wc or at w_high is below this '
                            '(default 0.8)')


def plant_from_args(args: argparse.Namespace):
    """The plant ``--plant-frf`` names (:class:`cglp_core.model.frf_data.FRFData`), or None.

    Raises
    ------
    CliError
        The file is unreadable or invalid, or it has fewer than 20 points below
        the crossover ``--wc-hz``: one line naming the file and the problem.
    """
    path = getattr(args, 'plant_frf', None)
    if path is None:
        return None
    from cglp_core.model.frf_data import FRFData
    from cglp_ros.cli.errors import CliError
    _check(args.min_coherence, '--min-coherence', 0.0, 1.0, lo_open=False, hi_open=False)
    try:
        frf = FRFData.from_csv(path)
        frf.check_points_below(2.0 * math.pi * args.wc_hz)
    except ValueError as exc:
        msg = str(exc)
        raise CliError(msg if msg.startswith(f'{path}:') else f'{path}: {msg}') from None
    return frf


def plant_frf_report(args: argparse.Namespace, plant, designs) -> dict | None:
    """Extrapolation note and coherence warnings for designs made on ``--plant-frf`` data.

    Prints each warning to stderr (``cglp <command>: warning: ...``) and
    returns ``{'frf': file, 'extrapolated': bool, 'note': str|None,
    'warnings': [...]}`` for the JSON output; None without ``--plant-frf``.
    """
    if plant is None:
        return None
    import sys
    from cglp_core.design import W_HIGH
    points = {'w_high (G_pre)': W_HIGH}
    for d in designs:
        points.setdefault(f'wc ({d.element} gamma {d.gamma:g})', d.wc)
    # one entry per distinct frequency keeps the messages short for a sweep
    seen, unique = set(), {}
    for label, w in points.items():
        key = round(float(w), 6)
        if key not in seen:
            seen.add(key)
            unique[label] = w
    note = plant.extrapolation_note(unique)
    warnings = plant.coherence_warnings(unique, args.min_coherence)
    for w in warnings:
        print(f'cglp {args.command}: warning: {args.plant_frf}: {w}', file=sys.stderr)
    return {'frf': args.plant_frf, 'extrapolated': note is not None, 'note': note,
            'warnings': warnings}


# (key, width, format): the table of `cglp design` and of the experiment report.
COLUMNS = (('element', 11, '<'), ('gamma', 5, '>.2f'), ('alpha', 7, '>.4f'),
           ('phase_lead_deg', 14, '>.2f'), ('scale_a', 7, '>.3f'), ('kp', 11, '>.4g'),
           ('wc_hz', 8, '>.2f'), ('pm_deg', 7, '>.2f'), ('g_pre_db', 9, '>.2f'))


def format_table(designs) -> str:
    """Fixed-width table of design dicts (as printed by ``cglp design``)."""
    lines = [' '.join(f'{name:{fmt[0]}{width}}' for name, width, fmt in COLUMNS)]
    for d in designs:
        lines.append(' '.join(f'{d[name]:{fmt[0]}{width}{fmt[1:]}}'
                              for name, width, fmt in COLUMNS))
    return '\n'.join(lines)
