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
``cglp simulate``: one offline closed-loop experiment (SPEC section 5).

Designs the controller with the same flags as ``cglp design``
(:mod:`cglp_ros.cli.common`), runs :func:`cglp_core.sim.experiment.run_experiment`
and prints the metrics (RMS and max |e| in nm after the settling window), or
``diverged at t = ...`` when the loop diverged.
"""
from __future__ import annotations

import json
import math

from cglp_ros import params as P
from cglp_ros.cli.common import (
    add_design_arguments,
    add_plot_argument,
    add_reset_variant_arguments,
    add_saturation_argument,
    add_stage_argument,
    design_from_args,
    reset_variant_from_args,
    saturation_from_args,
)


def register(sub) -> None:
    p = sub.add_parser('simulate', help='simulate the precision or tracking experiment offline')
    add_design_arguments(p)
    P.add_flag(p, P.by_name(P.TRAJECTORY)['test'], default=None, required=True,
               help='precision: zero reference, 5 um noise; tracking: 1 mm triangle')
    p.add_argument('--duration', type=float, default=2.0, help='run length, s (default 2)')
    p.add_argument('--seed', type=int, default=None,
                   help='precision test noise seed (default 0)')
    # nominal by default here (the linear model the DF describes); the node's is spyder
    add_stage_argument(p, default='nominal',
                       help='stage emulator preset (default nominal, the model the DF describes)')
    p.add_argument('--noise-um', type=float, default=None,
                   help='precision test noise amplitude, um (default 5)')
    add_saturation_argument(p)
    P.add_flag(p, P.by_name(P.CONTROLLER)['anti_windup'],
               help='integrator anti-windup at saturation (default conditional)')
    add_reset_variant_arguments(p)
    p.add_argument('--json', action='store_true', help='print one JSON object')
    add_plot_argument(p, 'write error and command plots')
    from cglp_ros.cli.designfile import add_design_file_argument
    add_design_file_argument(p)
    p.set_defaults(func=run)


#: The offline experiment's limits (cglp_core.sim.experiment.ExperimentConfig).
MAX_DURATION_S = 3600.0
MAX_NOISE_UM = 1000.0
_FLAGS = {'duration': '--duration', 'seed': '--seed', 'saturation': '--saturation',
          'reset_band': '--reset-band', 'reset_min_interval': '--reset-min-interval',
          'reset_filter_hz': '--reset-filter-hz', 'anti_windup': '--anti-windup'}


def _check_flags_apply(args, design) -> None:
    """Refuse the noise flags on the tracking test and a reset variant on a linear PID."""
    from cglp_ros.cli.common import RESET_VARIANT
    from cglp_ros.cli.errors import CliError
    if args.test == 'tracking':
        for flag, value in (('--seed', args.seed), ('--noise-um', args.noise_um)):
            if value is not None:
                raise CliError(f'{flag} does not apply to --test tracking (only the precision '
                               'test injects noise)')
    if design.element == 'linear':
        given = sorted(P.given_flags(args) & {'--' + n.replace('_', '-') for n in RESET_VARIANT})
        if given:
            raise CliError(f'{given[0]} does not apply to linear (a reset variant needs a reset '
                           'element)')


def _num(v):
    return None if v is None or not math.isfinite(v) else float(v)


def run(args) -> int:
    from cglp_core.errors import CglpError
    from cglp_core.sim.experiment import ExperimentConfig
    from cglp_ros.cli.common import check_samples, with_flag_names
    from cglp_ros.cli.designfile import design_from_file_args
    from cglp_ros.cli.errors import CliError
    from cglp_ros.lab.experiments import amplifier_limit, run_experiment
    kw = dict(test=args.test, duration=args.duration,
              seed=0 if args.seed is None else args.seed, stage=args.stage,
              anti_windup=args.anti_windup, saturation=saturation_from_args(args),
              **reset_variant_from_args(args))
    if args.noise_um is not None:
        if not (math.isfinite(args.noise_um) and 0.0 <= args.noise_um <= MAX_NOISE_UM):
            raise CliError(f'--noise-um must lie in [0, {MAX_NOISE_UM:g}] um, got '
                           f'{args.noise_um:g}')
        kw['noise_amplitude'] = args.noise_um * 1e-6
    from cglp_core.sim.metrics import DEFAULT_SKIP_S
    if not (math.isfinite(args.duration) and DEFAULT_SKIP_S < args.duration <= MAX_DURATION_S):
        raise CliError(f'--duration must lie in ({DEFAULT_SKIP_S:g}, {MAX_DURATION_S:g}] s (the '
                       f'first {DEFAULT_SKIP_S:g} s are the settling window the metrics leave '
                       f'out), got {args.duration:g}')
    check_samples(args.duration * ExperimentConfig.fs,
                  f'--duration {args.duration:g} s at {ExperimentConfig.fs:g} Hz')
    try:
        config = ExperimentConfig(**kw)
    except CglpError as exc:
        raise with_flag_names(exc, _FLAGS) from None
    # the design last: it is the expensive check (python-control, the design's root
    # finding), so a bad --duration or --stage is refused at once
    design = design_from_file_args(args, args.element) or design_from_args(args)
    _check_flags_apply(args, design)
    res = run_experiment(design, config)
    out = {'element': design.element, 'gamma': float(design.gamma), 'test': args.test,
           'e_rms_nm': _num(res.e_rms_nm), 'e_max_nm': _num(res.e_max_nm),
           'diverged': bool(res.diverged), 'samples': int(res.samples),
           'scale_rule': design.scale_rule, 'amplifier_limit_v': _num(amplifier_limit(config)),
           'peak_u_v': _num(res.peak_u), 'saturated_pct': _num(res.saturated_pct),
           'resets': int(res.reset_count), **reset_variant_from_args(args)}
    if args.plot:
        _plot(res, design, args.test, args.plot)
        out['plot'] = args.plot
    if args.json:
        out['diverged_at'] = _num(res.diverged_at)
        print(json.dumps(out))
        return 0
    label = f'{design.element} gamma = {design.gamma:g}, {args.test}, stage {args.stage}'
    if res.diverged:
        print(f'{label}: {res.message}')
    else:
        print(f'{label}: e_rms = {res.e_rms_nm:.1f} nm, max |e| = {res.e_max_nm:.1f} nm '
              f'({res.samples} samples, first {res.skip_s:g} s skipped, '
              f'{res.reset_count} resets); peak |u| = {res.peak_u:.2f} V, '
              f'{res.saturated_pct:.1f} % of samples at the amplifier limit '
              f'({amplifier_limit(config):g} V)')
    if args.plot:
        print(f'plot: {args.plot}')
    return 0


def _plot(res, design, test, path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    ax[0].plot(res.t, res.e * 1e9, lw=0.7)
    ax[0].set_ylabel('e = r - y [nm]')
    ax[0].set_title(f'{design.element} gamma = {design.gamma:g}, {test}: '
                    + (res.message if res.diverged else
                       f'e_rms = {res.e_rms_nm:.1f} nm, max = {res.e_max_nm:.1f} nm'))
    ax[1].plot(res.t, res.u, lw=0.7)
    ax[1].set_ylabel('u [V]')
    ax[1].set_xlabel('t [s]')
    for a in ax:
        a.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
