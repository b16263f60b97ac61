"""``cglp bench``: benchmark figures, measured side by side in one run.

Each group lives in ``cglp_ros.bench.<group>`` and exposes
``run() -> dict`` of named figures.  Timings here are wall-clock and noisy on a
2-core machine; ratios measured in the same run are what to compare.
"""
from __future__ import annotations

import importlib
import json
import sys

GROUPS = ('df', 'design', 'step', 'sim', 'lockstep', 'analyze', 'realtime')


def register(sub) -> None:
    p = sub.add_parser('bench', help='run benchmarks and print named figures')
    p.add_argument('--only', nargs='+', choices=GROUPS, metavar='GROUP',
                   help=f'groups to run (default all): {", ".join(GROUPS)}')
    p.add_argument('--json', action='store_true', help='print one flat JSON object')
    p.set_defaults(func=run)


def run(args) -> int:
    figures: dict[str, float] = {}
    for group in args.only or GROUPS:
        try:
            module = importlib.import_module(f'cglp_ros.bench.{group}')
        except ModuleNotFoundError as exc:
            if exc.name != f'cglp_ros.bench.{group}':
                raise
            print(f'bench: group {group} is not available yet', file=sys.stderr)
            continue
        print(f'bench: running {group} ...', file=sys.stderr, flush=True)
        figures.update(module.run())
    if args.json:
        print(json.dumps(figures))
    else:
        width = max((len(k) for k in figures), default=0)
        for key, value in figures.items():
            print(f'{key:<{width}}  {value:.6g}')
    return 0
