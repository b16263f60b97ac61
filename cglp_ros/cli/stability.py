"""``cglp stability``: design as ``cglp design`` does, then run the H_beta test."""
from __future__ import annotations

import json

from cglp_ros.cli.common import (add_design_arguments, add_plant_frf_arguments, design_from_args,
                                 plant_from_args, plant_frf_report)


def register(sub) -> None:
    p = sub.add_parser('stability', help='H_beta (quadratic) stability test of a designed loop')
    add_design_arguments(p)
    add_plant_frf_arguments(p)
    p.add_argument('--json', action='store_true', help='print the verdict and numbers as JSON')
    p.set_defaults(func=run)


def run(args) -> int:
    from cglp_core.model.plant import stage_model
    from cglp_core.analysis.stability import h_beta_test

    plant = plant_from_args(args)
    design = design_from_args(args, plant=plant)
    if plant is not None:
        return _frf_only(args, design, plant)
    result = h_beta_test(design.controller, stage_model())
    if args.json:
        out = {'verdict': result.verdict, 'message': result.message}
        out.update({k: v for k, v in result.to_dict().items() if k not in out})
        out['design'] = design.to_dict()
        print(json.dumps(out))
    else:
        d = design.to_dict()
        print(f'{d["element"]} gamma={d["gamma"]:g}: a={d["scale_a"]:.3f} kp={d["kp"]:.4g} '
              f'wc={d["wc_hz"]:.1f} Hz PM={d["pm_deg"]:.2f} deg')
        print(result.message)
        print(result.summary())
    return 0


#: Why ``--plant-frf`` gives no H_beta verdict (a choice: no model is fitted).
FRF_ONLY_MESSAGE = ('H_beta: not tested: the H_beta condition needs a state-space plant '
                    '(A_p, B_p, C_p) and {file} holds frequency-response data only; no '
                    'verdict is given for this design, which was made on that FRF. Run '
                    'without --plant-frf for the verdict on the stage model.')


def _frf_only(args, design, plant) -> int:
    """The design on FRF data, and the statement that H_beta cannot be tested on it."""
    report = plant_frf_report(args, plant, [design])
    message = FRF_ONLY_MESSAGE.format(file=args.plant_frf)
    if args.json:
        print(json.dumps({'verdict': 'not_tested', 'message': message,
                          'design': design.to_dict(), 'plant': report}))
        return 0
    d = design.to_dict()
    print(f'{d["element"]} gamma={d["gamma"]:g}: a={d["scale_a"]:.3f} kp={d["kp"]:.4g} '
          f'wc={d["wc_hz"]:.1f} Hz PM={d["pm_deg"]:.2f} deg (on {args.plant_frf})')
    if report['note']:
        print(f'note: {report["note"]}')
    print(message)
    return 0
