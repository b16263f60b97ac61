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
``cglp predict``: closed-loop harmonics (pseudo-sensitivity) of a design, optionally validated.

Designs exactly as ``cglp design`` with the same flags, then computes at each
``--freq-hz`` the closed-loop harmonics ``S_n``, ``|S_1|``, ``S_inf`` and
``sigma_2`` (:mod:`cglp_core.analysis.pseudo_sensitivity`) with the stage model.
``--validate`` runs the sampled loop against the nominal stage emulator at
10 kHz (no command limit) and adds the simulated figures and a validity flag
(:mod:`cglp_ros.lab.predict_validate`).

``--plant-frf FRF.csv`` designs and predicts on measured FRF data instead of
the model (every plant evaluation goes through
:func:`cglp_core.analysis.loop.plant_response`, which interpolates the data;
the base loop's stability is the Nyquist criterion on the data).  The
harmonics above the last measured frequency come from the extrapolated
asymptote, and the output says from which frequency on.

``--reset-filter-hz F`` predicts with the kernel's trigger filter as the
shaping filter ``C_s`` of the reset trigger (the HOSIDF with a shaping
filter, :func:`cglp_core.model.describing_function.shaped_harmonics`;
``C_s`` is :func:`cglp_core.model.trigger_filter.trigger_filter_response` at
10 kHz), and ``--validate`` simulates the kernel with that filter.  Every row
carries the reset events predicted from the reset-trigger signal ``q(t)``
(:mod:`cglp_core.analysis.reset_events`): ``resets_per_period``,
``sigma_t_pct``, ``sigma_d_pct``; with ``--validate`` the simulated count
sits beside them in ``validation``.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
import sys

from cglp_ros.cli.common import add_design_arguments, design_from_args, format_table

#: Sampling frequency of the --validate simulation, Hz.
VALIDATE_FS = 10e3


def register(sub) -> None:
    p = sub.add_parser('predict', help='closed-loop harmonics and pseudo-sensitivity of a design')
    add_design_arguments(p)
    from cglp_ros.cli.common import FREQUENCY_HZ
    p.add_argument('--freq-hz', type=FREQUENCY_HZ, nargs='+', required=True, metavar='F',
                   help='reference frequencies, Hz (> 0; below Nyquist with --validate)')
    p.add_argument('--json', action='store_true', help='print JSON rows, one per frequency')
    from cglp_ros.cli.common import add_plot_argument
    add_plot_argument(p, 'plot |S_1| and S_inf (and the simulated points with --validate)')
    p.add_argument('--validate', action='store_true',
                   help='simulate the sampled loop (nominal stage, 10 kHz, no command limit) '
                        'and flag where the prediction is outside its assumptions')
    from cglp_ros.cli.common import add_plant_frf_arguments, add_reset_variant_arguments
    add_reset_variant_arguments(p)       # the --validate simulation's controller
    add_plant_frf_arguments(p)
    p.set_defaults(func=run)


def _num(value):
    """JSON number or None (non-finite numbers never reach the output)."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _clean(obj):
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return obj
    if getattr(getattr(obj, 'dtype', None), 'kind', '') == 'b':    # numpy bool
        return bool(obj)
    if isinstance(obj, (int, float)) or hasattr(obj, '__float__'):
        if isinstance(obj, int):
            return obj
        return _num(obj)
    return obj


def _check_frequencies(freqs, validate: bool) -> None:
    from cglp_ros.cli.errors import CliError
    for f in freqs:
        if not math.isfinite(f) or f <= 0.0:
            raise CliError(f'--freq-hz must be frequencies > 0 Hz, got {f:g}')
        if validate and f >= VALIDATE_FS / 2:
            raise CliError(f'--freq-hz must lie below Nyquist ({VALIDATE_FS / 2:g} Hz) with '
                           f'--validate, got {f:g}')


def prediction_rows(design, freqs_hz, validate: bool = False, variant: dict | None = None,
                    plant=None) -> list[dict]:
    """
    Return the ``cglp predict --json`` rows for a design.

    ``plant``: the plant of the prediction (default the stage model; FRF
    data, :class:`cglp_core.model.frf_data.FRFData`, works as well).
    ``variant``: the reset variant of the ``validate`` simulation's controller
    (the prediction itself assumes zero-crossing resets).
    """
    from cglp_core.analysis.pseudo_sensitivity import pseudo_sensitivity
    from cglp_core.analysis.reset_events import reset_event_metrics
    from cglp_core.model.plant import stage_model
    import numpy as np
    freqs = np.asarray(freqs_hz, dtype=float)
    plant = stage_model() if plant is None else plant
    trigger = trigger_filter_of(variant)
    ps = pseudo_sensitivity(design, plant, 2 * np.pi * freqs, trigger_filter=trigger)
    events = reset_event_metrics(design, plant, 2 * np.pi * freqs, trigger_filter=trigger,
                                 check_stability=False)
    rows = []
    for i, f in enumerate(freqs):
        s1 = ps.s1[i]
        rows.append({'freq_hz': float(f), 's1_abs': float(abs(s1)),
                     's1_phase_deg': float(np.degrees(np.angle(s1))),
                     's_inf': float(ps.s_inf[i]), 'sigma2': float(ps.sigma2[i]),
                     's_linear_abs': float(abs(ps.s_linear[i])),
                     'n_harmonics': int(ps.n_harmonics[i]),
                     **events[i].to_dict(),
                     'reset_filter_hz': (variant or {}).get('reset_filter_hz') or None,
                     'harmonics': ps.harmonic_rows(i)})
    if validate:
        from cglp_ros.lab.predict_validate import validate_prediction
        checks = validate_prediction(design, freqs, fs=VALIDATE_FS, **(variant or {}))
        for row, check in zip(rows, checks):
            row['validation'] = {k: v for k, v in check.items() if k != 'freq_hz'}
    return _clean(rows)


def trigger_filter_of(variant: dict | None):
    """``C_s`` of the kernel's trigger filter for ``variant['reset_filter_hz']`` (None if off)."""
    from cglp_core.model.trigger_filter import trigger_filter
    return trigger_filter(float((variant or {}).get('reset_filter_hz') or 0.0), VALIDATE_FS)


def _plot(rows, path: str, title: str, validate: bool) -> Path:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    out = Path(path)
    if not out.suffix:
        out = out.with_suffix('.png')
    f = [r['freq_hz'] for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.loglog(f, [r['s1_abs'] for r in rows], 'o-', label='|S_1| (DF)')
    ax.loglog(f, [r['s_inf'] for r in rows], 's-', label='S_inf (pseudo-sensitivity)')
    ax.loglog(f, [r['s_linear_abs'] for r in rows], ':', color='gray',
              label='|S_bl| (base linear loop)')
    if validate:
        good = [(r['freq_hz'], r['validation']['sim_s_inf']) for r in rows
                if r['validation']['valid'] and r['validation']['sim_s_inf']]
        bad = [(r['freq_hz'], r['validation']['sim_s_inf']) for r in rows
               if not r['validation']['valid'] and r['validation']['sim_s_inf']]
        if good:
            ax.loglog(*zip(*good), 'k^', label='simulated max|e|/|r| (valid)')
        if bad:
            ax.loglog(*zip(*bad), 'rx', markersize=9,
                      label='simulated max|e|/|r| (outside assumptions)')
    ax.set_xlabel('reference frequency (Hz)')
    ax.set_ylabel('|e| / |r|')
    ax.set_title(title)
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _table(rows, validate: bool, design) -> str:
    counts = sorted({r['n_harmonics'] for r in rows})
    lines = [f'{design.controller.name}, gamma = {design.gamma:g}: odd harmonics used per '
             f'frequency (S_inf converged to 0.1 %): {", ".join(map(str, counts))}']
    head = (f'{"freq_hz":>8} {"|S_1|":>10} {"phase_deg":>9} {"S_inf":>10} {"sigma2":>8} {"N":>4}'
            f' {"resets":>6} {"sig_t%":>6} {"sig_d%":>6}')
    if validate:
        head += f' {"sim":>10} {"pred/sim-1":>10} {"sim_rs":>6} {"shift_w":>7}  valid'
    lines.append(head)

    def fmt(value, spec):
        return 'n/a' if value is None else format(value, spec)
    for r in rows:
        line = (f'{r["freq_hz"]:>8.3g} {r["s1_abs"]:>10.4g} {r["s1_phase_deg"]:>9.2f} '
                f'{r["s_inf"]:>10.4g} {r["sigma2"]:>8.4f} {r["n_harmonics"]:>4d} '
                f'{fmt(r["resets_per_period"], "d"):>6} {fmt(r["sigma_t_pct"], ".2f"):>6} '
                f'{fmt(r["sigma_d_pct"], ".1f"):>6}')
        if validate:
            v = r['validation']
            line += (f' {fmt(v["sim_s_inf"], ".4g"):>10} {fmt(v["rel_error"], "+.2%"):>10} '
                     f'{fmt(v["resets_per_period"], ".1f"):>6} '
                     f'{fmt(v["weighted_shift_deg"], ".1f"):>7}  '
                     f'{"yes" if v["valid"] else "no: " + v["reason"]}')
        lines.append(line)
    return '\n'.join(lines)


def _frf_note(plant, rows) -> str | None:
    """Where the harmonics left the measured data (None when they did not)."""
    highest = max(r['freq_hz'] * max(h['n'] for h in r['harmonics']) for r in rows)
    return plant.extrapolation_note({'the highest harmonic used': 2 * math.pi * highest})


def run(args) -> int:
    import warnings

    from cglp_core.errors import CglpError
    from cglp_ros import params as P
    from cglp_ros.cli.common import RESET_VARIANT, reset_variant_from_args
    from cglp_ros.cli.errors import CliError
    import numpy as np
    _check_frequencies(args.freq_hz, args.validate)
    given = P.given_flags(args)
    variant = sorted(given & {'--' + n.replace('_', '-') for n in RESET_VARIANT
                              if n != 'reset_filter_hz'})
    if variant and not args.validate:
        raise CliError(f'{variant[0]} does not apply without --validate (the prediction '
                       'assumes zero-crossing resets or the trigger filter; only the validating '
                       'simulation has a reset band or time regularisation)')
    if '--reset-filter-hz' in given:
        if args.element == 'linear':
            raise CliError('--reset-filter-hz does not apply to linear (the linear PID never '
                           'resets, so there is no reset trigger to filter)')
        if not args.reset_filter_hz < VALIDATE_FS / 2:
            raise CliError(f'--reset-filter-hz must be 0 (off) or lie in (0, '
                           f'{VALIDATE_FS / 2:g}) Hz, below Nyquist of the {VALIDATE_FS:g} Hz '
                           f'kernel, got {args.reset_filter_hz:g}')
    from cglp_ros.cli.common import plant_frf_report, plant_from_args
    plant = plant_from_args(args)
    if plant is not None and args.validate:
        raise CliError('--validate simulates the nominal stage emulator, not the --plant-frf '
                       'data; give one of them')
    design = design_from_args(args, plant=plant)
    try:
        # far-off frequencies under- or overflow on the way to the refusal
        with warnings.catch_warnings(), np.errstate(all='ignore'):
            warnings.simplefilter('ignore', RuntimeWarning)
            rows = prediction_rows(design, args.freq_hz, args.validate,
                                   reset_variant_from_args(args), plant=plant)
    except CglpError as exc:
        freqs = ' '.join(f'{f:g}' for f in args.freq_hz)
        raise CliError(f'{design.element} --gamma {design.gamma:g} at --freq-hz {freqs}: '
                       f'{exc}') from None
    notes = []
    if plant is not None:
        report = plant_frf_report(args, plant, [design])
        notes = [n for n in (report['note'], _frf_note(plant, rows)) if n]
    if args.json:
        print(json.dumps(rows, allow_nan=False))
    else:
        print(_table(rows, args.validate, design))
        for note in notes:
            print(f'note: {note}')
    if args.plot:
        title = f'{design.controller.name}, gamma = {design.gamma:g}'
        out = _plot(rows, args.plot, title, args.validate)
        # with --json, stdout stays one JSON document
        print(f'wrote {out}', file=sys.stderr if args.json else sys.stdout)
    return 0


def print_ranked_sweep(designs, reference, rank_by: str, as_json: bool) -> int:
    """
    ``cglp design --sweep --rank-by ...``: the sweep sorted by the tracking prediction.

    ``rank_by='prediction'`` sorts by ``S_inf`` at the triangle's fundamental
    over the reference PID's ``|S|``; ``'prediction-rms'`` by the predicted
    triangle ``e_RMS`` ratio (:mod:`cglp_core.sim.prediction`).  Designs
    whose base linear loop is unstable cannot be predicted and come last.
    """
    from cglp_core.sim.prediction import rank_by_prediction
    key = 's_inf_ratio' if rank_by == 'prediction' else 'e_rms_ratio'
    ranked = rank_by_prediction(designs, reference=reference, key=key)
    rows = []
    for design, pred, reason in ranked:
        row = design.to_dict()
        row['pred_s_inf_ratio'] = None if pred is None else pred['s_inf_ratio']
        row['pred_e_rms_ratio'] = None if pred is None else pred['e_rms_ratio']
        row['prediction_refused'] = reason or None
        rows.append(row)
    if as_json:
        print(json.dumps(_clean(rows), allow_nan=False))
        return 0
    ref = reference.to_dict()
    print(f'reference: linear PID, a = {ref["scale_a"]:.3f}, wc = {ref["wc_hz"]:.1f} Hz; '
          f'ranked by predicted {"S_inf" if key == "s_inf_ratio" else "triangle e_RMS"} '
          'ratio to it '
          '(triangle fundamental 3.7 Hz)')
    table = format_table(rows).splitlines()

    def fmt(value):
        return '   refused' if value is None else f'{value:10.3f}'
    print(f'{table[0]} {"S_inf/ref":>10} {"eRMS/ref":>10}')
    for line, row in zip(table[1:], rows):
        print(f'{line} {fmt(row["pred_s_inf_ratio"])} {fmt(row["pred_e_rms_ratio"])}')
    refused = [r for r in rows if r['prediction_refused']]
    if refused:
        print(f'refused ({len(refused)}): the base linear loop (gamma = 1 counterpart) is '
              'unstable, so the pseudo-sensitivity is meaningless there')
    return 0
