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
``cglp stability``: design as ``cglp design`` does, then run the H_beta and theta_N tests.

H_beta (:mod:`cglp_core.analysis.stability`) needs the state-space stage model.
theta_N (:mod:`cglp_core.analysis.theta_n`) needs FRFs only: on the model it
runs on a uniform grid from 0.1 Hz to the 5 kHz Nyquist frequency of the
10 kHz kernel, refined until halving the step moves min and max by less than
0.1 deg; with ``--plant-frf`` on the measured frequencies only.  It applies
to first-order reset elements (the reset integrator, CgLp-GFORE) and says
"not applicable" with the reason otherwise.  ``--json`` prints it as the
``theta_n`` object (``applicable``, ``certified``, ``min_deg``, ``max_deg``,
``spread_deg``, ``band``, ``grid``, ``notes``, ``curve``).
"""
from __future__ import annotations

import json

from cglp_ros.cli.common import (
    add_design_arguments,
    add_plant_frf_arguments,
    design_from_args,
    plant_frf_report,
    plant_from_args,
)


def register(sub) -> None:
    p = sub.add_parser('stability', help='H_beta (quadratic) stability test of a designed loop')
    add_design_arguments(p)
    add_plant_frf_arguments(p)
    p.add_argument('--json', action='store_true', help='print the verdict and numbers as JSON')
    p.add_argument('--curve-points', type=int, default=CURVE_POINTS, metavar='N',
                   help='theta_N curve points in the JSON output, spread in log frequency '
                        f'(default {CURVE_POINTS}; 0: every grid point)')
    p.set_defaults(func=run)


#: theta_N curve points in the JSON output by default.
CURVE_POINTS = 400
#: Sample rate of the kernel the theta_N model grid ends at Nyquist of, Hz.
KERNEL_FS = 10e3


def theta_n_dict(design, plant, curve_points: int | None = CURVE_POINTS) -> tuple:
    """``(ThetaNResult, JSON dict)`` of the design on ``plant`` (model or FRF data)."""
    from cglp_core.analysis.theta_n import theta_n_test
    result = theta_n_test(design.controller, plant, fs=KERNEL_FS)
    return result, result.to_dict(max_points=curve_points or None)


def _print_theta_n(result) -> None:
    print(result.summary())
    for note in result.notes:
        print(f'note: {note}')


def run(args) -> int:
    from cglp_core.analysis.stability import h_beta_test
    from cglp_core.model.plant import stage_model
    from cglp_ros.cli.errors import CliError

    if args.curve_points < 0:
        raise CliError(f'--curve-points must be an integer >= 0, got {args.curve_points}')
    plant = plant_from_args(args)
    design = design_from_args(args, plant=plant)
    if plant is not None:
        return _frf_only(args, design, plant)
    result = h_beta_test(design.controller, stage_model())
    theta, theta_json = theta_n_dict(design, stage_model(), args.curve_points)
    if args.json:
        out = {'verdict': result.verdict, 'message': result.message}
        out.update({k: v for k, v in result.to_dict().items() if k not in out})
        out['design'] = design.to_dict()
        out['theta_n'] = theta_json
        print(json.dumps(out))
    else:
        d = design.to_dict()
        print(f'{d["element"]} gamma={d["gamma"]:g}: a={d["scale_a"]:.3f} kp={d["kp"]:.4g} '
              f'wc={d["wc_hz"]:.1f} Hz PM={d["pm_deg"]:.2f} deg')
        print(result.message)
        print(result.summary())
        _print_theta_n(theta)
    return 0


#: Why ``--plant-frf`` gives no H_beta verdict (a choice: no model is fitted).
FRF_ONLY_MESSAGE = ('H_beta: not tested: the H_beta condition needs a state-space plant '
                    '(A_p, B_p, C_p) and {file} holds frequency-response data only; no '
                    'H_beta verdict is given for this design, which was made on that FRF '
                    '(theta_N below needs FRFs only). Run without --plant-frf for the H_beta '
                    'verdict on the stage model.')


def _frf_only(args, design, plant) -> int:
    """Report the design on FRF data, and the statement that H_beta cannot be tested on it."""
    report = plant_frf_report(args, plant, [design])
    message = FRF_ONLY_MESSAGE.format(file=args.plant_frf)
    theta, theta_json = theta_n_dict(design, plant, args.curve_points)
    if args.json:
        print(json.dumps({'verdict': 'not_tested', 'message': message,
                          'design': design.to_dict(), 'plant': report,
                          'theta_n': theta_json}))
        return 0
    d = design.to_dict()
    print(f'{d["element"]} gamma={d["gamma"]:g}: a={d["scale_a"]:.3f} kp={d["kp"]:.4g} '
          f'wc={d["wc_hz"]:.1f} Hz PM={d["pm_deg"]:.2f} deg (on {args.plant_frf})')
    if report['note']:
        print(f'note: {report["note"]}')
    print(message)
    _print_theta_n(theta)
    return 0
