"""``cglp design``: one CgLp-PID design, or the whole gamma sweep."""
from __future__ import annotations

import json

from cglp_ros.cli.common import (format_table, ELEMENT_CHOICES, add_design_arguments, add_plant_frf_arguments,
                                 design_from_args, plant_from_args, plant_frf_report)



def register(sub) -> None:
    p = sub.add_parser('design', help='design a CgLp-PID (or the gamma sweep) on the stage model')
    p.add_argument('element', nargs='?', choices=ELEMENT_CHOICES, metavar='ELEMENT',
                   help=f'controller: {" | ".join(ELEMENT_CHOICES)} (omit with --sweep)')
    add_design_arguments(p, element=False)
    add_plant_frf_arguments(p)
    p.add_argument('--sweep', action='store_true',
                   help='design ri, cglp-gfore and cglp-gsore at gamma 1, .8, .6, .4, .2, 0')
    p.add_argument('--rank-by', choices=('prediction', 'prediction-rms'), default=None,
                   help='with --sweep: sort by the predicted tracking ratio to the reference '
                        '(S_inf at the triangle fundamental, or the triangle e_RMS)')
    p.add_argument('--json', action='store_true', help='print JSON')
    from cglp_ros.cli.designfile import add_design_file_argument
    add_design_file_argument(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from cglp_ros.cli.errors import CliError
    if args.sweep and getattr(args, 'design_file', None):
        raise CliError('--design-file: give either --design-file or --sweep, not both')
    if args.design_file:
        from cglp_ros.cli.designfile import design_from_file_args
        design = design_from_file_args(args, args.element)
        print(json.dumps(design.to_dict()) if args.json else format_table([design.to_dict()]))
        return 0
    if args.sweep:
        if args.element is not None:
            raise CliError('ELEMENT: give either ELEMENT or --sweep, not both')
        if args.gamma is not None:
            raise CliError('--gamma does not apply to --sweep (it designs every gamma)')
        return _sweep(args)
    if args.element is None:
        raise CliError('ELEMENT is required (or use --sweep)')
    if getattr(args, 'rank_by', None):
        raise CliError('--rank-by needs --sweep')
    plant = plant_from_args(args)
    design = design_from_args(args, plant=plant)
    out = design.to_dict()
    report = plant_frf_report(args, plant, [design])
    if report is not None:
        out['plant'] = report
    if args.json:
        print(json.dumps(out))
    else:
        print(format_table([out]))
        _print_note(report)
    return 0


def _print_note(report) -> None:
    if report is not None and report['note']:
        print(f'note: {report["note"]}')


def _sweep(args) -> int:
    from cglp_core.design import GAMMAS, SWEEP_ELEMENTS
    designs = []
    plant = plant_from_args(args)
    args.element = 'linear'
    reference = design_from_args(args, plant=plant, check_applies=False)
    for element in SWEEP_ELEMENTS:
        for gamma in GAMMAS:
            args.element, args.gamma = element, gamma
            designs.append(design_from_args(args, plant=plant, check_applies=False))
    report = plant_frf_report(args, plant, [reference] + designs)
    if getattr(args, 'rank_by', None):
        from cglp_ros.cli.predict import print_ranked_sweep
        return print_ranked_sweep(designs, reference, args.rank_by, args.json)
    designs = [d.to_dict() for d in designs]
    if report is not None:
        for d in designs:
            d['plant'] = report
    if args.json:
        print(json.dumps(designs))
        return 0
    ref = reference.to_dict()
    print(f'reference: linear PID, a = {ref["scale_a"]:.3f}, wc = {ref["wc_hz"]:.1f} Hz, '
          f'PM = {ref["pm_deg"]:.2f} deg, G_pre = {ref["g_pre_db"]:.2f} dB; goal: {args.goal}')
    print(format_table(designs))
    _print_note(report)
    return 0
