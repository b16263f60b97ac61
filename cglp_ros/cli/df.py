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

"""``cglp df``: describing function and higher harmonics of a reset element."""
from __future__ import annotations

import json

from cglp_core.sim.frf import FRF_ELEMENTS
from cglp_ros.cli.common import (
    add_element_arguments,
    add_plot_argument,
    check_element_flags,
    FREQUENCY_HZ,
)

#: The elements of cglp_core.sim.frf, where ``ci`` takes ``--gamma`` (so no separate gci).
ELEMENTS = tuple(e for e in FRF_ELEMENTS if e != 'gci')


def register(sub) -> None:
    p = sub.add_parser('df', help='describing function (and HOSIDF) of a reset element')
    add_element_arguments(p, ELEMENTS)
    p.add_argument('--freq-hz', type=FREQUENCY_HZ, nargs='+', required=True, metavar='F',
                   help='input frequencies in Hz')
    p.add_argument('--harmonics', type=int, nargs='+', default=[1], metavar='N',
                   help='harmonic numbers (1 = DF; odd n >= 3 = HOSIDF)')
    p.add_argument('--json', action='store_true', help='print a JSON list')
    add_plot_argument(p, 'write a Bode plot')
    p.set_defaults(func=run)


def build_element(name: str, gamma: float, beta: float, wr: float, wf: float | None):
    """Build the reset system the ``df`` subcommand analyses (frequencies in rad/s)."""
    from cglp_core.model import elements as el
    from cglp_core.sim.frf import make_element
    from cglp_ros.cli.errors import CliError
    el.check_gamma(gamma)
    if name in ('fore', 'sore') and gamma != 0.0:
        raise CliError(f'--gamma: {name} resets to zero by definition; '
                       f'use g{name} for gamma = {gamma:g}')
    if not name.startswith('cglp'):
        # Here `ci` takes --gamma (there is no separate gci element).
        return make_element('gci' if name == 'ci' else name, gamma, wr, beta=beta)
    wf = 10.0 * wr if wf is None else wf
    if wf <= wr:
        raise CliError(f'--wf-hz must be greater than --wr-hz ({wr / 6.283185307179586:g} Hz)')
    # The series form: same DF as the single state-space form, cheaper to evaluate.
    return el.cglp_series(1 if name == 'cglp-gfore' else 2, wr, wf, gamma, beta)


def run(args) -> int:
    from cglp_core.model.describing_function import harmonics
    from cglp_ros.cli.errors import CliError
    import numpy as np

    two_pi = 2.0 * np.pi
    check_element_flags(args)
    for flag, value in (('--wr-hz', args.wr_hz), ('--wf-hz', args.wf_hz)):
        if value is not None and (not np.isfinite(value) or value <= 0):
            raise CliError(f'{flag} must be a frequency > 0 Hz, got {value:g}')
    freqs = np.asarray(args.freq_hz, dtype=float)
    if np.any(~np.isfinite(freqs)) or np.any(freqs <= 0):
        raise CliError('--freq-hz: every frequency must be > 0 Hz')
    if any(n < 1 for n in args.harmonics):
        raise CliError('--harmonics: harmonic numbers must be integers >= 1')
    wf = None if args.wf_hz is None else two_pi * args.wf_hz
    try:
        system = build_element(args.element, args.gamma, args.beta, two_pi * args.wr_hz, wf)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    w = two_pi * freqs
    result = harmonics(system, w, args.harmonics)
    rows = []
    for n in args.harmonics:
        for f, h in zip(freqs, result[n]):
            gain = float(abs(h))
            # a harmonic that is exactly 0 (even n) has no dB value: null in JSON, not -Infinity
            rows.append({'freq_hz': float(f), 'harmonic': int(n), 'gain': gain,
                         'gain_db': float(20 * np.log10(gain)) if gain > 0 else None,
                         'phase_deg': float(np.angle(h, deg=True))})
    if args.json:
        print(json.dumps(rows, allow_nan=False))
    else:
        print(f'{system.name}  gamma={args.gamma:g}  wr={args.wr_hz:g} Hz')
        print(f'{"freq_hz":>12} {"n":>3} {"gain":>12} {"gain_db":>9} {"phase_deg":>10}')
        for r in rows:
            gain_db = '-inf' if r['gain_db'] is None else f'{r["gain_db"]:.3f}'
            print(f'{r["freq_hz"]:12.6g} {r["harmonic"]:3d} {r["gain"]:12.6g} '
                  f'{gain_db:>9} {r["phase_deg"]:10.3f}')
    if args.plot:
        from cglp_ros.lab.plots import bode_df
        bode_df(system, freqs, args.harmonics, args.plot)
        if not args.json:
            print(f'plot: {args.plot}')
    return 0
