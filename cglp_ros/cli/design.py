"""``cglp design``: one CgLp-PID design, or the whole gamma sweep."""
from __future__ import annotations

import json

from cglp_ros.cli.common import ELEMENT_CHOICES, add_design_arguments, design_from_args

# (key, width, format): the table of `cglp design` and of the experiment report.
COLUMNS = (('element', 11, '<'), ('gamma', 5, '>.2f'), ('alpha', 7, '>.4f'),
           ('phase_lead_deg', 14, '>.2f'), ('scale_a', 7, '>.3f'), ('kp', 11, '>.4g'),
           ('wc_hz', 8, '>.2f'), ('pm_deg', 7, '>.2f'), ('g_pre_db', 9, '>.2f'))


def register(sub) -> None:
    p = sub.add_parser('design', help='design a CgLp-PID (or the gamma sweep) on the stage model')
    p.add_argument('element', nargs='?', choices=ELEMENT_CHOICES, metavar='ELEMENT',
                   help=f'controller: {" | ".join(ELEMENT_CHOICES)} (omit with --sweep)')
    add_design_arguments(p, element=False)
    p.add_argument('--sweep', action='store_true',
                   help='design ri, cglp-gfore and cglp-gsore at gamma 1, .8, .6, .4, .2, 0')
    p.add_argument('--json', action='store_true', help='print JSON')
    p.set_defaults(func=run)


def format_table(designs) -> str:
    """Fixed-width table of design dicts (as printed by ``cglp design``)."""
    lines = [' '.join(f'{name:{fmt[0]}{width}}' for name, width, fmt in COLUMNS)]
    for d in designs:
        lines.append(' '.join(f'{d[name]:{fmt[0]}{width}{fmt[1:]}}'
                              for name, width, fmt in COLUMNS))
    return '\n'.join(lines)


def run(args) -> int:
    from cglp_ros.cli.errors import CliError
    if args.sweep:
        if args.element is not None:
            raise CliError('ELEMENT: give either ELEMENT or --sweep, not both')
        if args.gamma is not None:
            raise CliError('--gamma does not apply to --sweep (it designs every gamma)')
        return _sweep(args)
    if args.element is None:
        raise CliError('ELEMENT is required (or use --sweep)')
    design = design_from_args(args)
    out = design.to_dict()
    if args.json:
        print(json.dumps(out))
    else:
        print(format_table([out]))
    return 0


def _sweep(args) -> int:
    from cglp_core.design import GAMMAS, SWEEP_ELEMENTS
    designs = []
    args.element = 'linear'
    reference = design_from_args(args, check_applies=False)
    for element in SWEEP_ELEMENTS:
        for gamma in GAMMAS:
            args.element, args.gamma = element, gamma
            designs.append(design_from_args(args, check_applies=False).to_dict())
    if args.json:
        print(json.dumps(designs))
        return 0
    ref = reference.to_dict()
    print(f'reference: linear PID, a = {ref["scale_a"]:.3f}, wc = {ref["wc_hz"]:.1f} Hz, '
          f'PM = {ref["pm_deg"]:.2f} deg, G_pre = {ref["g_pre_db"]:.2f} dB; goal: {args.goal}')
    print(format_table(designs))
    return 0
