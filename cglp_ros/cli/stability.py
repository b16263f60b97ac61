"""``cglp stability``: design as ``cglp design`` does, then run the H_beta test."""
from __future__ import annotations

import json

from cglp_ros.cli.common import add_design_arguments, design_from_args


def register(sub) -> None:
    p = sub.add_parser('stability', help='H_beta (quadratic) stability test of a designed loop')
    add_design_arguments(p)
    p.add_argument('--json', action='store_true', help='print the verdict and numbers as JSON')
    p.set_defaults(func=run)


def run(args) -> int:
    from cglp_core.model.plant import stage_model
    from cglp_core.analysis.stability import h_beta_test

    design = design_from_args(args)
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
