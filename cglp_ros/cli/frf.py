"""``cglp frf``: estimate a discretized reset element's frequency response and compare with its DF.

Prints a JSON object whose ``rows`` are ``{freq_hz, h1_gain_db, h1_phase_deg,
df_gain_db, df_phase_deg, coherence}``; ``--plot FILE.png`` writes the DF,
the estimate and the coherence.  See :mod:`cglp_core.sim.frf` for why the
default excitation is stepped sines.
"""
from __future__ import annotations

import json
import math

from cglp_core.errors import ParameterError
from cglp_ros import params as P
from cglp_ros.cli.common import add_element_arguments, add_plot_argument, check_samples

#: More frequencies than a plot can show apart; each one is a stepped-sine run.
MAX_POINTS = 1000


def register(sub) -> None:
    from cglp_core.sim.frf import EXCITATIONS, FRF_ELEMENTS
    p = sub.add_parser('frf', help='H1 frequency-response estimate of a reset element vs its DF')
    add_element_arguments(p, FRF_ELEMENTS)
    p.add_argument('--fs-hz', type=float, default=10e3, help='sampling frequency, Hz (default 10k)')
    p.add_argument('--f-min-hz', type=float, default=1.0, help='lowest frequency, Hz (default 1)')
    p.add_argument('--f-max-hz', type=float, default=1000.0, help='highest frequency, Hz '
                   '(default 1000)')
    p.add_argument('--points', type=int, default=16, help='log-spaced frequencies (default 16)')
    p.add_argument('--excitation', choices=EXCITATIONS, default='stepped-sine',
                   help='stepped-sine (default, comparable with the DF) | chirp | noise')
    p.add_argument('--amplitude', type=float, default=1.0,
                   help='excitation amplitude (a reset element is homogeneous: no effect)')
    P.add_flag(p, P.by_name(P.CONTROLLER)['discretization'], '--method')
    p.add_argument('--duration', type=float, default=20.0, help='chirp/noise length, s')
    p.add_argument('--seed', type=int, default=0, help='noise seed')
    add_plot_argument(p, 'write the comparison plot')
    p.set_defaults(func=run)


def run(args) -> int:
    import numpy as np
    from cglp_core.model.elements import check_gamma
    from cglp_core.sim.frf import DF_TOLERANCE, estimate_frf, make_element
    gamma = check_gamma(args.gamma, '--gamma')
    for flag, value in (('--wr-hz', args.wr_hz), ('--fs-hz', args.fs_hz),
                        ('--f-min-hz', args.f_min_hz), ('--f-max-hz', args.f_max_hz)):
        if not (math.isfinite(value) and value > 0):
            raise ParameterError(f'{flag} must be a finite number > 0, got {value!r}')
    if not args.f_min_hz < args.f_max_hz < args.fs_hz / 2:
        raise ParameterError(f'need --f-min-hz < --f-max-hz < fs/2 = {args.fs_hz / 2:g} Hz, got '
                         f'{args.f_min_hz:g}, {args.f_max_hz:g}')
    if not 1 <= args.points <= MAX_POINTS:
        raise ParameterError(f'--points must be an integer in [1, {MAX_POINTS}], got '
                             f'{args.points}')
    freqs = np.geomspace(args.f_min_hz, args.f_max_hz, args.points)
    if args.excitation == 'stepped-sine':
        # each frequency runs (periods + settle periods) of its sine: 24 periods by default
        check_samples(float(np.sum(np.ceil(24 * args.fs_hz / freqs))),
                      f'--points {args.points} stepped sines from {args.f_min_hz:g} Hz at '
                      f'--fs-hz {args.fs_hz:g}')
    else:
        check_samples(args.duration * args.fs_hz,
                      f'--duration {args.duration:g} s at --fs-hz {args.fs_hz:g}')
    wf = None if args.wf_hz is None else 2 * math.pi * args.wf_hz
    system = make_element(args.element, gamma, 2 * math.pi * args.wr_hz, wf, args.beta)
    res = estimate_frf(system, freqs, fs=args.fs_hz, excitation=args.excitation,
                       amplitude=args.amplitude, duration=args.duration, seed=args.seed,
                       method=args.method, element=args.element, gamma=gamma)
    out = {'element': args.element, 'gamma': gamma, 'beta': args.beta, 'wr_hz': args.wr_hz,
           'fs_hz': args.fs_hz, 'excitation': args.excitation, 'method': args.method,
           'tolerance': {'gain_db': DF_TOLERANCE[0], 'phase_deg': DF_TOLERANCE[1],
                         'valid_below_hz': args.fs_hz / 20,
                         'applies_to': 'stepped-sine, coherence >= 0.99'},
           'rows': res.table()}
    if args.plot:
        res.plot(args.plot)
        out['plot'] = args.plot
    print(json.dumps(out))
    return 0
