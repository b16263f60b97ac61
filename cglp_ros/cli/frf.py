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
``cglp frf``: estimate a discretized reset element's frequency response and compare with its DF.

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
from cglp_ros.cli.common import (
    add_element_arguments,
    add_plot_argument,
    check_element_flags,
    check_samples,
)

#: More frequencies than a plot can show apart; each one is a stepped-sine run.
MAX_POINTS = 1000
DEFAULT_DURATION_S = 20.0


def register(sub) -> None:
    from cglp_core.sim.frf import EXCITATIONS, FRF_ELEMENTS
    p = sub.add_parser('frf', help='H1 frequency-response estimate of a reset element vs its DF')
    add_element_arguments(p, FRF_ELEMENTS)
    p.add_argument('--fs-hz', type=float, default=10e3,
                   help='sampling frequency, Hz (default 10k)')
    p.add_argument('--f-min-hz', type=float, default=1.0, help='lowest frequency, Hz (default 1)')
    p.add_argument('--f-max-hz', type=float, default=1000.0, help='highest frequency, Hz '
                   '(default 1000)')
    p.add_argument('--points', type=int, default=16, help='log-spaced frequencies (default 16)')
    p.add_argument('--excitation', choices=EXCITATIONS, default='stepped-sine',
                   help='stepped-sine (default, comparable with the DF) | chirp | noise')
    p.add_argument('--amplitude', type=float, default=1.0,
                   help='excitation amplitude (a reset element is homogeneous: no effect)')
    P.add_flag(p, P.by_name(P.CONTROLLER)['discretization'], '--method')
    p.add_argument('--duration', type=float, default=None,
                   help=f'chirp/noise length, s (default {DEFAULT_DURATION_S:g})')
    p.add_argument('--seed', type=int, default=None, help='noise seed (default 0)')
    add_plot_argument(p, 'write the comparison plot')
    p.set_defaults(func=run)


def run(args) -> int:
    from cglp_core.model.elements import check_gamma
    from cglp_core.sim.frf import DF_TOLERANCE, estimate_frf, make_element
    import numpy as np
    gamma = check_gamma(args.gamma, '--gamma')
    check_element_flags(args)
    for flag, value in (('--wr-hz', args.wr_hz), ('--fs-hz', args.fs_hz),
                        ('--f-min-hz', args.f_min_hz), ('--f-max-hz', args.f_max_hz)):
        if not (math.isfinite(value) and value > 0):
            raise ParameterError(f'{flag} must be a finite number > 0, got {value!r}')
    if not args.f_min_hz < args.f_max_hz < args.fs_hz / 2:
        raise ParameterError(f'need --f-min-hz < --f-max-hz < --fs-hz/2 = {args.fs_hz / 2:g} Hz, '
                             f'got {args.f_min_hz:g}, {args.f_max_hz:g}')
    if not (math.isfinite(args.amplitude) and args.amplitude > 0):
        raise ParameterError(f'--amplitude must be a finite number > 0, got {args.amplitude!r}')
    # the stepped sines have their own length (periods per frequency) and no noise
    for flag, value in (('--duration', args.duration), ('--seed', args.seed)):
        if value is not None and args.excitation == 'stepped-sine':
            raise ParameterError(f'{flag} does not apply to --excitation stepped-sine (only to '
                                 'chirp and noise)')
        if flag == '--seed' and value is not None and not 0 <= value < 2 ** 32:
            raise ParameterError(f'--seed must be an integer in [0, 2**32), got {value}')
    duration = DEFAULT_DURATION_S if args.duration is None else args.duration
    if not (math.isfinite(duration) and duration > 0):
        raise ParameterError(f'--duration must be a finite number of seconds > 0, got '
                             f'{duration!r}')
    if not 1 <= args.points <= MAX_POINTS:
        raise ParameterError(f'--points must be an integer in [1, {MAX_POINTS}], got '
                             f'{args.points}')
    freqs = np.geomspace(args.f_min_hz, args.f_max_hz, args.points)
    if args.excitation == 'stepped-sine':
        # each frequency runs (periods + settle periods) of its sine: 24 periods by default
        with np.errstate(over='ignore'):        # --f-min-hz 1e-308: inf samples, refused
            stepped = float(np.sum(np.ceil(24 * args.fs_hz / freqs)))
        check_samples(stepped,
                      f'--points {args.points} stepped sines from --f-min-hz {args.f_min_hz:g} at '
                      f'--fs-hz {args.fs_hz:g}')
    else:
        check_samples(duration * args.fs_hz,
                      f'--duration {duration:g} s at --fs-hz {args.fs_hz:g}')
    wf = None if args.wf_hz is None else 2 * math.pi * args.wf_hz
    system = make_element(args.element, gamma, 2 * math.pi * args.wr_hz, wf, args.beta)
    res = estimate_frf(system, freqs, fs=args.fs_hz, excitation=args.excitation,
                       amplitude=args.amplitude, duration=duration,
                       seed=0 if args.seed is None else args.seed,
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
