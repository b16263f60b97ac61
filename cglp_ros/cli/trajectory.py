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
``cglp trajectory``: timing and peaks of fourth-order (snap-limited) profiles.

A single move prints its phase times ``t1..t4``, the snap actually used and
the duration; ``--triangle`` builds the periodic 1 mm triangle of SPEC
section 5 and prints its period and peak values.  ``--plot`` draws position
through snap.  All values SI.
"""
from __future__ import annotations

import json
import math
import sys

from cglp_ros import params as P
from cglp_ros.cli.common import check_samples, number_in
from cglp_ros.cli.errors import CliError

#: The kinematic bounds --v --a --j --d: positive, and within 1e-9..1e12 (SI) so that
#: the phase times stay finite numbers.
BOUND = number_in(1e-9, 1e12)

#: library parameter name -> command-line option, so errors name the option
_OPTION = {'distance': '--distance', 'amplitude_pp': '--distance', 'v': '--v', 'a': '--a',
           'j': '--j', 'd': '--d', 'ts': '--ts', 'fs': '--ts', 'period': '--period',
           'dwell': '--dwell', 'periods': '--periods'}


def register(sub) -> None:
    from cglp_core.sim.trajectory import DEFAULT_A, DEFAULT_D, DEFAULT_J, DEFAULT_V

    p = sub.add_parser('trajectory', help='fourth-order trajectory timing (make4) and triangle',
                       description=__doc__.split('\n\n')[0])
    p.add_argument('--distance', type=float, default=1e-3, metavar='M',
                   help='move distance, or the triangle peak-to-peak amplitude (m, default '
                        '1e-3); write a negative value as --distance=-2e-3')
    p.add_argument('--v', type=BOUND, default=None, metavar='M/S',
                   help=f'velocity bound (default {DEFAULT_V:g}; derived from --period if given)')
    p.add_argument('--a', type=BOUND, default=DEFAULT_A, metavar='M/S2',
                   help=f'acceleration bound (default {DEFAULT_A:g})')
    p.add_argument('--j', type=BOUND, default=DEFAULT_J, metavar='M/S3',
                   help=f'jerk bound (default {DEFAULT_J:g})')
    p.add_argument('--d', type=BOUND, default=DEFAULT_D, metavar='M/S4',
                   help=f'snap bound (default {DEFAULT_D:g})')
    p.add_argument('--ts', type=float, default=1e-4, metavar='S',
                   help='sample time; phases become whole samples (default 1e-4, 0 = continuous)')
    p.add_argument('--json', action='store_true', help='print one JSON object')
    from cglp_ros.cli.common import add_plot_argument
    add_plot_argument(p, 'write a plot of position..snap')
    p.add_argument('--triangle', action='store_true',
                   help='periodic back-and-forth moves centred on 0 (starts at -distance/2)')
    P.add_flag(p, P.by_name(P.TRAJECTORY)['period'], default=None, metavar='S',
               help='triangle period (sets the velocity bound; not with --v)')
    p.add_argument('--dwell', type=float, default=None, metavar='S',
                   help='triangle rest at each end (default 0)')
    p.add_argument('--periods', type=int, default=None, metavar='N',
                   help='number of triangle periods (default 1)')
    p.set_defaults(func=run)


def _option_error(exc: ValueError) -> CliError:
    msg = str(exc)
    name = msg.split(' ', 1)[0]
    if name in _OPTION:
        msg = _OPTION[name] + msg[len(name):]
    return CliError(msg)


#: Sample times the trajectory tool takes: 0 (continuous) or 1 us .. 1 s (1 MHz .. 1 Hz,
#: the nodes' sample_rate_hz range).
TS_RANGE = (1e-6, 1.0)
#: Far beyond any stage's travel; keeps the profile arithmetic finite (1e308 m overflows).
MAX_DISTANCE_M = 1e6
#: Triangle periods and dwell: the same bound as the trajectory node's ``period``.
MAX_PERIODS = 1000


def _check_sizes(args, tr) -> None:
    """Refuse sample times, periods and dwells whose trajectory would not fit in memory."""
    if not (math.isfinite(args.distance) and abs(args.distance) <= MAX_DISTANCE_M):
        raise CliError(f'--distance must be a number of metres in [-{MAX_DISTANCE_M:g}, '
                       f'{MAX_DISTANCE_M:g}], got {args.distance!r}')
    if args.ts != 0.0 and not (math.isfinite(args.ts) and TS_RANGE[0] <= args.ts <= TS_RANGE[1]):
        raise CliError(f'--ts must be 0 (continuous) or in [{TS_RANGE[0]:g}, {TS_RANGE[1]:g}] s, '
                       f'got {args.ts!r}')
    if not args.triangle:
        return
    periods = 1 if args.periods is None else args.periods
    if not 1 <= periods <= MAX_PERIODS:
        raise CliError(f'--periods must be an integer in [1, {MAX_PERIODS}], got {periods}')
    dwell = 0.0 if args.dwell is None else args.dwell
    max_period = P.by_name(P.TRAJECTORY)['period'].hi
    if not (math.isfinite(dwell) and 0.0 <= dwell <= max_period / 2):
        raise CliError(f'--dwell must be in [0, {max_period / 2:g}] s, got {dwell!r}')
    if args.period is not None:
        period, source = args.period, ''
    else:
        v = tr.DEFAULT_V if args.v is None else args.v
        move = tr.make4(args.distance, v, args.a, args.j, args.d, args.ts)
        period = 2.0 * (move.duration + dwell)
        source = f' (--distance {args.distance:g} m at --v {v:g} m/s)'
    check_samples(periods * period / args.ts,
                  f'--periods {periods} of a {period:g} s triangle{source} at --ts {args.ts:g}')


def run(args) -> int:
    from cglp_core.sim import trajectory as tr

    if args.period is not None and args.v is not None:
        raise CliError('--period and --v: give either (the velocity bound follows from the '
                       'period)')
    if not args.triangle:
        for opt in ('period', 'dwell', 'periods'):
            if getattr(args, opt) is not None:
                raise CliError(f'--{opt} needs --triangle')
    try:
        if args.triangle and not args.ts > 0.0:
            raise CliError(f'--ts must be > 0 with --triangle (a sampled trajectory), '
                           f'got {args.ts!r}')
        _check_sizes(args, tr)
        if args.triangle:
            traj = tr.triangle(amplitude_pp=args.distance, period=args.period, v=args.v,
                               a=args.a, j=args.j, d=args.d,
                               dwell=0.0 if args.dwell is None else args.dwell,
                               periods=1 if args.periods is None else args.periods,
                               fs=1.0 / args.ts)
            report = {'period': traj.period}
            report.update({f'peak_{k}': v for k, v in traj.peaks().items()})
        else:
            timing = tr.make4(args.distance, tr.DEFAULT_V if args.v is None else args.v,
                              args.a, args.j, args.d, args.ts)
            fs = 1.0 / args.ts if args.ts > 0.0 else max(1e4, 2000.0 / timing.duration)
            if args.plot:
                check_samples(timing.duration * fs, f'--distance {args.distance:g} m (a '
                              f'{timing.duration:g} s move) plotted at {fs:g} Hz')
            traj = tr.profile(timing, fs) if args.plot else None
            report = {'t': list(timing.t), 'snap': timing.snap, 'duration': timing.duration}
    except ValueError as exc:
        raise _option_error(exc) from None
    if args.json:
        print(json.dumps(report))
    elif args.triangle:
        print(f'period             {report["period"]:.6g} s')
        for key, unit in (('position', 'm'), ('velocity', 'm/s'), ('acceleration', 'm/s^2'),
                          ('jerk', 'm/s^3'), ('snap', 'm/s^4')):
            print(f'peak {key:<13} {report["peak_" + key]:.6g} {unit}')
    else:
        for i, value in enumerate(report['t'], start=1):
            print(f't{i}        {value:.6g} s')
        print(f'snap      {report["snap"]:.6g} m/s^4')
        print(f'duration  {report["duration"]:.6g} s')
    if args.plot:
        _plot(traj, args.plot)
        print(f'plot: {args.plot}', file=sys.stderr if args.json else sys.stdout)
    return 0


def _plot(traj, path: str) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    rows = (('pos', 'position [m]'), ('vel', 'velocity [m/s]'), ('acc', 'acceleration [m/s²]'),
            ('jerk', 'jerk [m/s³]'), ('snap', 'snap [m/s⁴]'))
    fig, axes = plt.subplots(len(rows), 1, sharex=True, figsize=(7, 9))
    for ax, (attr, label) in zip(axes, rows):
        ax.plot(traj.t, getattr(traj, attr), lw=1.0, drawstyle='steps-post' if attr == 'snap'
                else 'default')
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel('time [s]')
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=100)
    except (OSError, ValueError) as exc:
        raise CliError(f'--plot: cannot write {path!r}: {exc}') from None
    finally:
        plt.close(fig)
