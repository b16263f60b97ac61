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
``cglp study-reset``: the reset-variant study on the spyder stage.

Runs :func:`cglp_ros.lab.reset_study.run_reset_study` (offline simulator, a
few seconds on 2 cores) and prints the recommendation and the tables; with
``--out DIR`` it also writes ``DIR/reset_study.{md,json,png}``, and when
``DIR`` holds an experiment report (``cglp experiment --out DIR``) it links the
study from that ``report.md``.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

LINK = '\nSee also the [reset-variant study](reset_study.md) (`cglp study-reset`).\n'


def register(sub) -> None:
    from cglp_ros import params as P
    from cglp_ros.cli.common import add_stage_argument, output_dir
    p = sub.add_parser('study-reset',
                       help='effect of the reset band and time regularisation (offline)')
    add_stage_argument(p, default='spyder', help='stage emulator preset (default spyder)')
    p.add_argument('--duration', type=float, default=2.0, help='seconds per run (default 2)')
    p.add_argument('--seeds', type=int, default=4,
                   help='precision noise seeds 0..N-1, combined (default 4)')
    P.add_flag(p, P.by_name(P.STAGE)['saturation'], default=10.0, metavar='V',
               help='amplifier limit of the saturated case (> 0; the other case has none)')
    p.add_argument('--out', type=output_dir, help='write reset_study.{md,json,png} here')
    p.add_argument('--json', action='store_true', help='print the rows as JSON')
    p.set_defaults(func=run)


def run(args) -> int:
    from cglp_ros.cli.errors import CliError
    from cglp_ros.lab.reset_study import (
        recommendation,
        run_reset_study,
        study_markdown,
        write_study,
    )
    if not math.isfinite(args.duration) or not 0.2 < args.duration <= 600:
        raise CliError(f'--duration must lie in (0.2, 600] s, got {args.duration:g}')
    if not 1 <= args.seeds <= 100:
        raise CliError(f'--seeds must lie in [1, 100], got {args.seeds}')
    if not args.saturation > 0:
        raise CliError(f'--saturation must be > 0 V (the saturated case needs a limit), '
                       f'got {args.saturation:g}')
    rows = run_reset_study(stage=args.stage, duration=args.duration,
                           seeds=tuple(range(args.seeds)),
                           saturations=(None, float(args.saturation)))
    if args.json:
        print(json.dumps(rows))
    else:
        print(recommendation(rows))
        print()
        print(study_markdown(rows))
    if args.out is not None:
        command = (f'cglp study-reset --stage {args.stage} --duration {args.duration:g} '
                   f'--seeds {args.seeds} --saturation {args.saturation:g}')
        paths = write_study(args.out, rows, command)
        report = Path(args.out) / 'report.md'
        if report.exists() and 'reset_study.md' not in report.read_text():
            with report.open('a') as fh:
                fh.write(LINK)
        if not args.json:
            print(f'study: {paths["markdown"]} (plot {paths["plot"].name} beside it)')
    return 0
