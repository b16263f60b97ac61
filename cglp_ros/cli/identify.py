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
``cglp identify``: measure the emulated stage's FRF (command V -> position m).

Runs :func:`cglp_ros.lab.identify.identify` on ``stage_sim``'s ``nominal`` or
``spyder`` preset at 10 kHz, open loop or (``--closed-loop``) with the
reference linear PID in the loop, and reports:

* the estimate against the ZOH-sampled model (median relative error and
  coherence over 10 Hz - 1 kHz),
* the reference PID's phase margin and ``G_pre`` (gain at 10 kHz) on the
  model and on the identified FRF -- the seed's Table II inputs -- with the
  note that ``G_pre`` is read from the extrapolation above the data;

``--out FRF.csv`` writes the FRF (``freq_hz,re,im,coherence``, the input of
``cglp design --plant-frf``), ``--plot FILE.png`` the Bode magnitude, phase
and coherence against the ZOH model.

Over ROS: ``--ros`` runs the same identification against the ``stage_sim``
node in lockstep (``identifier`` node, and the ``controller`` with
``--closed-loop``; :func:`cglp_ros.bringup.run_identification`), recorded to
``--bag DIR`` by the recorder, then estimated from that bag.  ``--from-bag
BAG`` estimates from a bag recorded elsewhere (a real stage with the
``identifier`` node and the recorder); the excitation settings come from the
identifier's status in the bag, so the excitation flags do not apply.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

#: The band the identification is compared with the model over, Hz.
CHECK_BAND_HZ = (10.0, 1000.0)
MIN_AMPLITUDE_V = 1e-6


def register(sub) -> None:
    from cglp_ros import params as P
    from cglp_ros.lab.identify import DEFAULT_AMPLITUDE_V
    ident = P.by_name(P.IDENTIFIER)
    p = sub.add_parser('identify', help="identify the emulated stage's frequency response "
                                        '(command V to position m)')
    p.add_argument('--stage', choices=('nominal', 'spyder'), default='nominal',
                   help='stage_sim preset (default nominal)')
    P.add_flag(p, ident['excitation'], help='multisine (default; periodic, low crest factor) '
               '| chirp (periodic) | noise')
    P.add_flag(p, ident['amplitude'], default=None,
               help=f'peak excitation; refused if it would exceed the amplifier limit or the '
                    f'end stops (default {DEFAULT_AMPLITUDE_V:g} V, lowered as far as those '
                    f'limits require)')
    P.add_flag(p, ident['f_min_hz'], help='lowest frequency and frequency resolution')
    P.add_flag(p, ident['f_max_hz'], help='highest frequency, below fs/2')
    P.add_flag(p, ident['duration'], help='record length')
    P.add_flag(p, ident['points'], help='log-spaced frequencies requested')
    P.add_flag(p, ident['seed'], default=None, help='seed of the noise excitation (default 0)')
    p.add_argument('--closed-loop', action='store_true',
                   help='measure with the reference linear PID stabilising the stage '
                        '(excitation at the plant input, FRF = S_yd / S_ud)')
    from cglp_ros.cli.common import output_file
    p.add_argument('--out', metavar='FRF.csv', type=output_file,
                   help='write the FRF (freq_hz,re,im,coherence)')
    p.add_argument('--json', action='store_true', help='print JSON')
    p.add_argument('--plot', metavar='FILE.png', type=output_file,
                   help='write Bode magnitude, phase and coherence vs the ZOH model')
    src = p.add_mutually_exclusive_group()
    src.add_argument('--ros', action='store_true',
                     help='identify over ROS: the identifier node against the stage_sim node '
                          '(lockstep), recorded to --bag, estimated from the bag')
    src.add_argument('--from-bag', metavar='BAG',
                     help='estimate from a recorded identifier run (its settings come from the '
                          "bag's /diagnostics; the excitation flags do not apply)")
    p.add_argument('--bag', metavar='DIR',
                   help='--ros: the bag directory to record (absent or empty; default a new '
                        'temporary directory, kept)')
    p.set_defaults(func=run)


def plot_path(path: str) -> Path:
    """
    Return the path a ``--plot`` flag writes.

    As given, ``.png`` added only without a suffix.
    """
    p = Path(path)
    return p if p.suffix else p.with_suffix('.png')


def reference_on(plant, controller=None) -> dict:
    """
    Compute the reference PID margin and ``G_pre`` on ``plant``.

    Without ``controller``: the reference designed on ``plant`` (``Kp`` for
    unit gain at wc there); with it: that controller evaluated on ``plant``.
    """
    from cglp_core.analysis.loop import gain_db_at, phase_margin
    from cglp_core.design import reference_design, W_HIGH
    if controller is None:
        d = reference_design(plant=plant)
        return {'pm_deg': d.pm_deg, 'g_pre_db': d.g_pre_db, 'kp': d.kp, 'wc_hz': d.wc_hz}
    m = phase_margin(controller, plant, 2 * math.pi * 100.0)
    return {'pm_deg': m.pm_deg, 'g_pre_db': gain_db_at(controller, plant, W_HIGH),
            'wc_hz': m.wc / (2 * math.pi)}


def _measure(args, fs: float):
    """Identify offline, or over ROS (``--ros``): the FRF."""
    if not args.ros:
        from cglp_ros.lab.identify import identify
        from stage_sim.physics import make_stage
        return identify(make_stage(args.stage, fs), args.excitation, amplitude=args.amplitude,
                        w_min=2 * math.pi * args.f_min_hz, w_max=2 * math.pi * args.f_max_hz,
                        duration=args.duration, closed_loop=args.closed_loop,
                        points=args.points, seed=args.seed)
    import tempfile

    from cglp_ros.bringup import quiet_node_logs, run_identification
    from cglp_ros.cli.errors import CliError
    from cglp_ros.lab.identify_ros import identify_from_bag
    bag = args.bag or str(Path(tempfile.mkdtemp(prefix='cglp_identify_')) / 'bag')
    quiet_node_logs()
    run = run_identification(args.stage, bag, excitation=args.excitation,
                             amplitude=args.amplitude or 0.0, f_min_hz=args.f_min_hz,
                             f_max_hz=args.f_max_hz, duration=args.duration,
                             points=args.points, seed=args.seed,
                             closed_loop=args.closed_loop, fs=fs)
    if run.why != 'finished':
        raise CliError(f'the ROS identification ended {run.why} after {run.stage_status["sample"]}'
                       f' of {run.samples} samples (bag {bag})')
    return identify_from_bag(bag)


def run(args) -> int:
    from cglp_core.analysis.loop import plant_response
    from cglp_core.design import reference_design, W_HIGH
    from cglp_core.model.plant import stage_model
    from cglp_ros import params as P
    from cglp_ros.cli.errors import CliError
    from cglp_ros.lab.identify import zoh_model
    import numpy as np

    if args.from_bag:
        # the plan comes from the bag's /diagnostics: a flag of a new plan would be ignored
        given = sorted(P.given_flags(args)) + (['--closed-loop'] if args.closed_loop else [])
        if given:
            raise CliError(f'{given[0]} does not apply with --from-bag (the bag holds the '
                           "identifier's plan)")
    for flag, value in (('--f-min-hz', args.f_min_hz), ('--f-max-hz', args.f_max_hz)):
        if not (math.isfinite(value) and value > 0):
            raise CliError(f'{flag} must be a finite frequency > 0 Hz, got {value!r}')
    if args.seed is not None and args.excitation != 'noise':
        raise CliError(f'--seed does not apply to --excitation {args.excitation} (only the '
                       'noise excitation is random)')
    args.seed = 0 if args.seed is None else args.seed
    if args.seed < 0:
        raise CliError(f'--seed must be an integer >= 0, got {args.seed}')
    if args.amplitude is not None and not args.amplitude >= MIN_AMPLITUDE_V:
        raise CliError(f'--amplitude must be at least {MIN_AMPLITUDE_V:g} V (a smaller '
                       f'excitation is lost in the rounding of the response), got '
                       f'{args.amplitude:g}')
    if not args.f_min_hz < args.f_max_hz:
        raise CliError(f'--f-min-hz ({args.f_min_hz:g}) must be below --f-max-hz '
                       f'({args.f_max_hz:g})')
    fs = 10e3
    if args.f_max_hz >= fs / 2:
        raise CliError(f'--f-max-hz must lie below the Nyquist frequency {fs / 2:g} Hz, '
                       f'got {args.f_max_hz:g}')
    if args.bag and not args.ros:
        raise CliError('--bag is the bag of a --ros run; use --from-bag BAG to read one')
    if args.from_bag:
        from cglp_ros.lab.identify_ros import identify_from_bag
        frf = identify_from_bag(args.from_bag)
        fs = frf.fs
    else:
        try:
            frf = _measure(args, fs)
        except ValueError as exc:
            # name the flag instead of the library's or the node's parameter
            msg = str(exc).removeprefix('identifier refuses to start: ')
            for name, flag in (('amplitude', '--amplitude'), ('duration', '--duration'),
                               ('w_min', '--f-min-hz'), ('w_max', '--f-max-hz'),
                               ('f_min_hz', '--f-min-hz'), ('f_max_hz', '--f-max-hz'),
                               ('points', '--points')):
                if msg.startswith(name + ' '):
                    msg = flag + msg[len(name):]
            raise CliError(msg) from None
        frf.source = f'{args.stage} {frf.source}'
    model = stage_model()
    truth = plant_response(zoh_model(model, fs), frf.omega)
    f = frf.freq_hz
    band = (f >= CHECK_BAND_HZ[0]) & (f <= CHECK_BAND_HZ[1])
    rel = np.abs(frf.response / truth - 1.0)
    model_ref = reference_design(plant=model)
    table = {'model': reference_on(model),
             'identified': reference_on(frf),
             'model_pid_on_identified': reference_on(frf, model_ref.controller)}
    note = frf.extrapolation_note({'G_pre': W_HIGH})
    info = frf.info
    if args.from_bag:
        args.stage, args.excitation, args.closed_loop = 'bag', info['excitation'], \
            info['closed_loop']
    out = {'stage': args.stage, 'excitation': args.excitation, 'closed_loop': args.closed_loop,
           'amplitude_v': info['amplitude_v'], 'amplitude_automatic': info['amplitude_automatic'],
           'fs_hz': fs, 'f_min_hz': info['f_min_hz'],
           'f_max_hz': info['f_max_hz'], 'duration_s': info['duration_s'],
           'points': len(frf), 'periods_averaged': info['averages'],
           'crest_factor': info['crest_factor'],
           'predicted_peak_position_m': info['predicted_peak_position_m'],
           'peak_position_m': info['peak_position_m'], 'peak_command_v': info['peak_command_v'],
           'vs_zoh_model': {'band_hz': list(CHECK_BAND_HZ),
                            'median_rel_error': float(np.median(rel[band])),
                            'max_rel_error': float(np.max(rel[band])),
                            'min_coherence': float(np.min(frf.coherence[band]))},
           'reference_pid': table, 'g_pre_note': note, 'warnings': info['warnings']}
    if 'bag' in info:
        out.update(bag=info['bag'], first_sample=info['first_sample'])
    if args.out:
        out['out'] = frf.to_csv(args.out)
    if args.plot:
        path = plot_path(args.plot)
        frf.plot(path, reference=zoh_model(model, fs), reference_label='ZOH model',
                 title=f'{frf.source}: identified vs ZOH model', format='png')
        out['plot'] = str(path)
    if args.json:
        print(json.dumps(out))
        return 0
    vs = out['vs_zoh_model']
    automatic = ' (automatic)' if info['amplitude_automatic'] else ''
    print(f'{frf.source}: {len(frf)} points {out["f_min_hz"]:g}-{out["f_max_hz"]:g} Hz, '
          f'{info["duration_s"]:g} s, {info["averages"]} averaged periods, '
          f'amplitude {info["amplitude_v"]:g} V{automatic} (crest factor '
          f'{info["crest_factor"]:.2f})')
    print(f'peak position {out["peak_position_m"] * 1e6:.1f} um (predicted '
          f'{out["predicted_peak_position_m"] * 1e6:.1f} um), peak command '
          f'{out["peak_command_v"]:.2f} V')
    print(f'vs ZOH model, {CHECK_BAND_HZ[0]:g}-{CHECK_BAND_HZ[1]:g} Hz: median relative error '
          f'{vs["median_rel_error"] * 100:.3g} %, max {vs["max_rel_error"] * 100:.3g} %, '
          f'min coherence {vs["min_coherence"]:.4f}')
    print('reference PID (a = 2.9, wc = 100 Hz):')
    for key, label in (('model', 'designed on the model'),
                       ('identified', 'designed on the identified FRF'),
                       ('model_pid_on_identified', 'model design on the identified FRF')):
        r = table[key]
        print(f'  {label:36s} PM = {r["pm_deg"]:6.2f} deg  G_pre = {r["g_pre_db"]:7.2f} dB')
    if note:
        print(f'note: {note}')
    for w in info['warnings']:
        print(f'warning: {w}')
    if args.out:
        print(f'wrote {out["out"]}')
    if args.plot:
        print(f'wrote {out["plot"]}')
    return 0
