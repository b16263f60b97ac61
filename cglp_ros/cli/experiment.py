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

"""``cglp experiment``: gamma sweep on the emulated stage over ROS 2, with a report."""
from __future__ import annotations

import datetime as _dt
from pathlib import Path
import sys


def register(sub) -> None:
    p = sub.add_parser('experiment',
                       help='run the gamma sweep over ROS 2 in lockstep and report')
    size = p.add_mutually_exclusive_group()
    size.add_argument('--quick', action='store_true',
                      help='linear PID + each reset element at gamma 0.8, 0.4, 0 (the default)')
    size.add_argument('--full', action='store_true',
                      help='every element at gamma 1, .8, .6, .4, .2, 0')
    from cglp_core.design import SWEEP_ELEMENTS
    from cglp_core.sim.experiment import TESTS
    from cglp_ros.cli.common import (
        add_reset_variant_arguments,
        add_saturation_argument,
        add_scale_rule_argument,
        add_stage_argument,
        output_dir,
    )
    add_stage_argument(p, help='emulator preset (default spyder)')
    p.add_argument('--duration', type=float, default=2.0, help='seconds per run (default 2)')
    p.add_argument('--seed', type=int, default=0, help='seed of the precision noise')
    p.add_argument('--elements', nargs='+', choices=SWEEP_ELEMENTS,
                   help='reset elements to sweep (default all three)')
    p.add_argument('--gammas', nargs='+', type=float,
                   help='gamma values (overrides --quick/--full)')
    p.add_argument('--tests', nargs='+', choices=TESTS, default=list(TESTS))
    add_scale_rule_argument(p)
    add_saturation_argument(p)
    add_reset_variant_arguments(p)
    from cglp_ros.cli.designfile import add_design_file_argument
    add_design_file_argument(p)
    from cglp_ros.lab.experiment import DESIGN_ON
    p.add_argument('--design-on', choices=DESIGN_ON, default='model',
                   help='design the sweep on the stage model (default) or on the FRF '
                        'identified first from the emulated stage over ROS (identifier node '
                        'in lockstep, estimated from its bag)')
    p.add_argument('--out', type=output_dir, help='output directory (default runs/<timestamp>)')
    p.add_argument('--from', dest='from_dir', type=Path, metavar='DIR',
                   help='re-analyse the bags of an earlier run instead of running')
    p.set_defaults(func=run)


def _check_nothing_beside_from(args) -> None:
    """Refuse the flags of a new run beside ``--from`` (they would be ignored silently)."""
    from cglp_core.sim.experiment import TESTS
    from cglp_ros import params as P
    from cglp_ros.cli.errors import CliError
    plain = (('--duration', args.duration, 2.0), ('--seed', args.seed, 0),
             ('--elements', args.elements, None), ('--gammas', args.gammas, None),
             ('--tests', args.tests, list(TESTS)), ('--quick', args.quick, False),
             ('--full', args.full, False), ('--design-file', args.design_file, None),
             ('--out', args.out, None))
    given = sorted(P.given_flags(args)) + [f for f, value, default in plain if value != default]
    if given:
        raise CliError(f'{given[0]} does not apply with --from (it re-analyses the bags of '
                       'that run as they were recorded)')


def run(args) -> int:
    import math

    from cglp_core.design import GAMMAS
    from cglp_ros.cli.errors import CliError
    from cglp_ros.lab.experiment import (
        analyze_run_dir,
        ExperimentInterrupted,
        ExperimentPlan,
        load_results,
        QUICK_GAMMAS,
        run_plan,
    )
    if args.from_dir is not None:
        _check_nothing_beside_from(args)
        results = analyze_run_dir(args.from_dir, load_results(args.from_dir))
        out = args.from_dir
    else:
        # the runs' DDS discovery stays on this machine unless the user exported another
        # range (doc/security.md): a peer could otherwise set their parameters
        import os
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        if not math.isfinite(args.duration) or not 0.2 < args.duration <= 600:
            raise CliError(f'--duration must lie in (0.2, 600] s, got {args.duration:g}')
        gammas = tuple(args.gammas) if args.gammas else (GAMMAS if args.full else QUICK_GAMMAS)
        runs = {}
        for g in gammas:
            if not -1.0 < g <= 1.0:
                raise CliError(f'--gammas: each gamma must lie in (-1, 1], got {g:g}')
            # each run's bag is named by gamma to one decimal: two such gammas share a bag
            if f'{g:.1f}' in runs:
                raise CliError(f'--gammas: {runs[f"{g:.1f}"]:g} and {g:g} both name the runs '
                               f'g{g:.1f}; give each gamma once, apart in the first decimal')
            runs[f'{g:.1f}'] = g
        from cglp_ros.params import INT_MAX
        if not 0 <= args.seed <= INT_MAX:        # the stage's noise_seed parameter
            raise CliError(f'--seed must be an integer in [0, {INT_MAX}], got {args.seed}')
        from cglp_ros.cli.common import reset_variant_from_args, saturation_from_args
        elements = tuple(args.elements or ExperimentPlan.elements)
        if args.design_file and (args.gammas or args.elements or args.full):
            raise CliError('--design-file runs the linear PID and that design: give no '
                           '--gammas, --elements or --full with it')
        plan = ExperimentPlan(gammas=gammas, elements=elements,
                              tests=tuple(args.tests), stage=args.stage, duration=args.duration,
                              seed=args.seed, scale_rule=args.scale_rule,
                              saturation=saturation_from_args(args),
                              design_file=args.design_file, design_on=args.design_on,
                              **reset_variant_from_args(args))
        out = args.out or Path('runs') / _dt.datetime.now().strftime('%Y%m%d-%H%M%S')
        limit = plan.amplifier_limit
        print(f'cglp experiment: {len(plan.controllers)} controllers x {len(plan.tests)} tests '
              f'on the {plan.stage} stage, {plan.duration:g} s each, scale rule '
              f'{plan.scale_rule}, amplifier limit '
              f'{"none" if math.isinf(limit) else f"{limit:g} V"} -> {out}', flush=True)
        from cglp_ros.bringup import quiet_node_logs, run_identification, run_lockstep
        quiet_node_logs()
        if args.design_on == 'identified':
            print(f'cglp experiment: identifying the {plan.stage} stage over ROS first',
                  flush=True)
        try:
            # run_lockstep turns a SIGINT into KeyboardInterrupt after closing the bag
            results = run_plan(plan, out, run_lockstep, identify_runner=run_identification)
        except ExperimentInterrupted as exc:
            print(f'cglp experiment: {exc}', file=sys.stderr)
            return 130                   # as a shell reports a command stopped by SIGINT
        except KeyboardInterrupt:        # after the last run: the bags are complete
            print(f'cglp experiment: interrupted while analysing; every run finished, '
                  f'"cglp experiment --from {out}" analyses them', file=sys.stderr)
            return 130
    print()
    print(results['performance_table'])
    print()
    print(f'results: {out / "results.json"}')
    print(f'report:  {out / "report.md"} (plots beside it)')
    return 0
