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
The reset-variant study: band and regularisation on the spyder stage.

The 100 nm encoder and the precision test's +/-5 um noise make the
zero-crossing rule reset far more often than twice per period.  This study
runs the offline simulator (bit-identical to the lockstep ROS run) for
CgLp-GSORE and CgLp-GFORE at gamma 0.4 and 0, the tracking and the precision
test, with and without the +/-10 V amplifier limit of the fidelity issue, and
every reset variant of :data:`VARIANTS`
(:mod:`cglp_core.runtime.controller`, "Reset variants").  The same noise seed
is used for every variant, so differences between variants are the
variant's, not the noise draw's.

``cglp study-reset`` runs it and writes ``reset_study.{md,json,png}``.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
import json
import math
from pathlib import Path

from cglp_core.design import design_from_params
from cglp_core.sim.experiment import ExperimentConfig, TESTS
from cglp_ros.lab.experiments import run_experiment
from cglp_ros.lab.plots import _pyplot, save_figure

__all__ = ['COUNT', 'VARIANTS', 'run_reset_study', 'study_markdown', 'recommendation',
           'write_study']

#: One encoder count of the spyder stage, m.
COUNT = 1e-7
#: ``(label, controller options)``; the first is the plain rule every row is compared with.
VARIANTS = (
    ('zero crossing', {}),
    ('band 1 count', {'reset_band': 1 * COUNT}),
    ('band 2 counts', {'reset_band': 2 * COUNT}),
    ('band 3 counts', {'reset_band': 3 * COUNT}),
    ('rho 0.5 ms', {'reset_min_interval': 5e-4}),
    ('rho 1 ms', {'reset_min_interval': 1e-3}),
    ('rho 2 ms', {'reset_min_interval': 2e-3}),
    ('band 1 + rho 0.5 ms', {'reset_band': 1 * COUNT, 'reset_min_interval': 5e-4}),
    ('filter 1 kHz', {'reset_filter_hz': 1000.0}),
)
ELEMENTS = ('cglp-gsore', 'cglp-gfore')
GAMMAS = (0.4, 0.0)
#: ``None``: the spyder preset's amplifier (no binding limit); 10 V: the fidelity issue's case.
SATURATIONS = (None, 10.0)


def _num(v):
    return None if v is None or not math.isfinite(v) else float(v)


def _case(args):
    design, config = args
    res = run_experiment(design, config)
    return {'e_rms_nm': _num(res.e_rms_nm), 'e_max_nm': _num(res.e_max_nm),
            'resets': int(res.reset_count), 'diverged': bool(res.diverged),
            'peak_u_v': _num(res.peak_u), 'saturated_pct': _num(res.saturated_pct)}


def run_reset_study(elements=ELEMENTS, gammas=GAMMAS, variants=VARIANTS,
                    saturations=SATURATIONS, stage: str = 'spyder', duration: float = 2.0,
                    seeds=(0, 1, 2, 3), workers: int = 2) -> list[dict]:
    """
    Run every (element, gamma, amplifier limit, variant, test); one row per variant.

    Parameters
    ----------
    elements, gammas : sequence
        The designs (:func:`cglp_core.design.design_from_params` defaults).
    variants : sequence of (str, dict)
        Label and controller options (:data:`VARIANTS`); the first is the baseline.
    saturations : sequence of float or None
        Amplifier limits, V (None: the preset's).
    stage : str
        Emulator preset of the runs.
    duration : float
        Seconds per run.
    seeds : sequence of int
        Precision-test noise seeds, the same for every variant.  The precision
        figures combine them: e_RMS over all their samples (the root of the
        mean square), the largest max |e| and peak |u|, the mean reset count.
        One seed is not enough: the change a variant makes moves by up to 30
        points from one seed to the next (measured: rho = 0.5 ms on
        CgLp-GSORE gamma 0.4 gives +1 % to +34 % over seeds 0 to 3).
    workers : int
        Threads (the compiled loop releases the GIL).

    Returns
    -------
    list of dict
        ``element``, ``gamma``, ``saturation_v``, ``variant``, ``options``, and
        per test ``tracking`` / ``precision``: ``e_rms_nm``, ``e_max_nm``,
        ``resets``, ``diverged``, ``peak_u_v``, ``saturated_pct``.

    """
    keys, jobs = [], []
    for element in elements:
        for gamma in gammas:
            design = design_from_params(element, gamma)
            for sat in saturations:
                for label, opts in variants:
                    for test in TESTS:
                        # the tracking test injects no noise: one run is every seed's
                        for seed in (seeds[:1] if test == 'tracking' else seeds):
                            config = ExperimentConfig(test=test, duration=duration, seed=seed,
                                                      stage=stage, saturation=sat, **opts)
                            keys.append((element, float(gamma), sat, label, test, dict(opts)))
                            jobs.append((design, config))
    _case(jobs[0])                       # compile (or load) the loop before the threads start
    with ThreadPoolExecutor(max_workers=max(1, int(workers))) as pool:
        results = list(pool.map(_case, jobs))
    rows: dict = {}
    runs: dict = {}
    for (element, gamma, sat, label, test, opts), res in zip(keys, results):
        rows.setdefault((element, gamma, sat, label), {
            'element': element, 'gamma': gamma, 'saturation_v': sat, 'variant': label,
            'options': opts, 'stage': stage, 'duration_s': float(duration),
            'seeds': [int(s) for s in seeds]})
        runs.setdefault((element, gamma, sat, label, test), []).append(res)
    for (element, gamma, sat, label, test), group in runs.items():
        rows[(element, gamma, sat, label)][test] = _combine(group)
    return list(rows.values())


def _combine(group: list[dict]) -> dict:
    """One figure set for runs of several seeds (equal lengths): see :func:`run_reset_study`."""
    if len(group) == 1:
        return group[0]
    diverged = any(g['diverged'] for g in group)

    def peak(key):
        vals = [g[key] for g in group if g[key] is not None]
        return max(vals) if vals else None
    rms = None if diverged else math.sqrt(sum(g['e_rms_nm'] ** 2 for g in group) / len(group))
    return {'e_rms_nm': rms, 'e_max_nm': None if diverged else peak('e_max_nm'),
            'resets': sum(g['resets'] for g in group) / len(group), 'diverged': diverged,
            'peak_u_v': peak('peak_u_v'), 'saturated_pct':
            sum(g['saturated_pct'] or 0.0 for g in group) / len(group), 'runs': len(group)}


def _rel(value, base):
    if value is None or base is None or base == 0:
        return None
    return value / base - 1.0


def _fmt_nm(res):
    if res['diverged'] or res['e_rms_nm'] is None:
        return 'diverged'
    return f'{res["e_rms_nm"]:.0f}'


def _fmt_rel(value, base):
    r = _rel(value, base)
    return '' if r is None else f' ({100 * r:+.0f} %)'


def _fmt_volts(v):
    return '' if v is None else f'{v:.1f}'


def study_markdown(rows: list[dict]) -> str:
    """One table per (element, gamma, amplifier limit): every variant against the plain rule."""
    out = []
    groups: dict = {}
    for row in rows:
        groups.setdefault((row['element'], row['gamma'], row['saturation_v']), []).append(row)
    for (element, gamma, sat), group in groups.items():
        base = group[0]
        limit = 'no amplifier limit' if sat is None else f'+/-{sat:g} V amplifier limit'
        out.append(f'#### {element}, gamma = {gamma:g}, {limit}\n')
        out.append('| reset rule | tracking e_RMS nm | tracking max nm | resets / s (tracking) '
                   '| precision e_RMS nm | precision max nm | resets / s (precision) '
                   '| peak \\|u\\| V (precision) |')
        out.append('|---|---|---|---|---|---|---|---|')
        for row in group:
            tr, pr = row['tracking'], row['precision']
            btr, bpr = base['tracking'], base['precision']
            dur = row['duration_s']
            out.append(
                f'| {row["variant"]} | {_fmt_nm(tr)}{_fmt_rel(tr["e_rms_nm"], btr["e_rms_nm"])} '
                f'| {_fmt_nm({**tr, "e_rms_nm": tr["e_max_nm"]})} '
                f'| {tr["resets"] / dur:.0f} '
                f'| {_fmt_nm(pr)}{_fmt_rel(pr["e_rms_nm"], bpr["e_rms_nm"])} '
                f'| {_fmt_nm({**pr, "e_rms_nm": pr["e_max_nm"]})} '
                f'| {pr["resets"] / dur:.0f} '
                f'| {_fmt_volts(pr["peak_u_v"])} |')
        out.append('')
    return '\n'.join(out)


def _changes(rows, label, test, saturation=None):
    """Relative e_RMS changes of variant ``label`` against the plain rule, per design."""
    out = {}
    base = {(r['element'], r['gamma']): r for r in rows
            if r['variant'] == rows[0]['variant'] and r['saturation_v'] == saturation}
    for r in rows:
        if r['variant'] == label and r['saturation_v'] == saturation:
            b = base[(r['element'], r['gamma'])]
            out[(r['element'], r['gamma'])] = (_rel(r[test]['e_rms_nm'], b[test]['e_rms_nm']),
                                               r[test]['resets'] / max(1, b[test]['resets']))
    return out


def _ratio_span(changes):
    vals = [100 * (c[1] - 1.0) for c in changes.values()]
    return (min(vals), max(vals)) if vals else (math.nan, math.nan)


def _peak_span(rows, label, saturation=None):
    """Relative change of the precision test's peak |u| of ``label``, per design, %."""
    base = {(r['element'], r['gamma']): r['precision']['peak_u_v'] for r in rows
            if r['variant'] == rows[0]['variant'] and r['saturation_v'] == saturation}
    vals = [100 * _rel(r['precision']['peak_u_v'], base[(r['element'], r['gamma'])])
            for r in rows if r['variant'] == label and r['saturation_v'] == saturation
            and _rel(r['precision']['peak_u_v'], base[(r['element'], r['gamma'])]) is not None]
    return (min(vals), max(vals)) if vals else (math.nan, math.nan)


def _range_text(vals) -> str:
    lo, hi = round(min(vals)), round(max(vals))
    return f'{lo}' if lo == hi else f'{lo} to {hi}'


def _span(changes):
    vals = [100 * c[0] for c in changes.values() if c[0] is not None]
    return (min(vals), max(vals)) if vals else (math.nan, math.nan)


def recommendation(rows: list[dict]) -> str:
    """Say what to set, and why, with the study's own numbers."""
    labels = [r['variant'] for r in rows]
    lines = []
    band = [lb for lb in ('band 1 count', 'band 2 counts', 'band 3 counts') if lb in labels]
    if band:
        b1 = _changes(rows, band[0], 'tracking')
        b_lo, b_hi = _span(b1)
        b3_lo, b3_hi = _span(_changes(rows, band[-1], 'tracking'))
        p_lo, p_hi = _span(_changes(rows, band[-1], 'precision'))
        r_lo, r_hi = _ratio_span(_changes(rows, band[-1], 'tracking'))
        lines.append(
            f'* **Leave `reset_band` at 0 on this stage.** In tracking a band of one count '
            f'changes e_RMS by {b_lo:+.0f} to {b_hi:+.0f} %, three counts by {b3_lo:+.0f} to '
            f'{b3_hi:+.0f} %, and three counts change the number of resets by {r_lo:+.0f} to '
            f'{r_hi:+.0f} %: every excursion of the quantized error beyond a band edge and back '
            f'now resets, even one that never crosses zero, and each reset comes before the '
            f'zero crossing the design assumes.  In the precision test the noise (+/-5 um) is '
            f'17 to 50 times the band, so three counts change e_RMS by only {p_lo:+.0f} to '
            f'{p_hi:+.0f} %.')
    if 'rho 0.5 ms' in labels:
        t = _changes(rows, 'rho 0.5 ms', 'tracking')
        p = _changes(rows, 'rho 0.5 ms', 'precision')
        t_lo, t_hi = _span(t)
        p_lo, p_hi = _span(p)
        cut = [100 * (1 - c[1]) for c in t.values()]
        cut_p = [100 * (1 - c[1]) for c in p.values()]
        peak = _peak_span(rows, 'rho 0.5 ms')
        lines.append(
            f'* **If fewer resets are wanted, set `reset_min_interval` = 0.5 ms** (5 samples, '
            f'1/20 of the 100 Hz crossover period).  In tracking it removes {min(cut):.0f} to '
            f'{max(cut):.0f} % of the resets (mostly chatter next to the main crossings, '
            'SPEC section 6) and '
            f'changes e_RMS by only {t_lo:+.1f} to {t_hi:+.1f} %; in the precision test it '
            f'removes {_range_text(cut_p)} % of the resets and changes e_RMS by '
            f'{p_lo:+.0f} to {p_hi:+.0f} % (peak |u| {peak[0]:+.0f} to {peak[1]:+.0f} %).  '
            f'Keep the plain rule (0) where precision matters most.')
    if 'rho 2 ms' in labels:
        p_lo, p_hi = _span(_changes(rows, 'rho 2 ms', 'precision'))
        peak = _peak_span(rows, 'rho 2 ms')
        lines.append(
            f'* **Do not regularise longer.** With rho = 2 ms the precision e_RMS grows by '
            f'{p_lo:+.0f} to {p_hi:+.0f} % and the peak command by {peak[0]:+.0f} to '
            f'{peak[1]:+.0f} %: against broadband noise, resetting at the noise rate keeps the '
            f'reset states small; held for milliseconds they integrate the noise, and the '
            f'reset that finally comes is a larger jump.')
    sat = [s for s in {r['saturation_v'] for r in rows} if s is not None]
    if sat:
        s = sat[0]
        gs = [r for r in rows if r['saturation_v'] == s and r['element'] == 'cglp-gsore'
              and r['gamma'] == 0.4]
        if gs:
            base = gs[0]['precision']['e_rms_nm']
            free = next((r['precision']['e_rms_nm'] for r in rows
                         if r['saturation_v'] is None and r['element'] == 'cglp-gsore'
                         and r['gamma'] == 0.4 and r['variant'] == gs[0]['variant']), None)
            best = min((r for r in gs if r['precision']['e_rms_nm'] is not None),
                       key=lambda r: r['precision']['e_rms_nm'])
            lines.append(
                f'* **No variant cures the saturated limit cycle.** With a +/-{s:g} V amplifier '
                f'CgLp-GSORE gamma 0.4 has a precision e_RMS of {base / 1e3:.1f} um with the '
                f'plain rule; the best variant ({best["variant"]}) still gives '
                f'{best["precision"]["e_rms_nm"] / 1e3:.1f} um'
                + (f', {best["precision"]["e_rms_nm"] / free:.0f} times the unsaturated '
                   f'{free:.0f} nm' if free else '')
                + '.  The cure there is the amplifier (or gamma above 0.6), not the reset '
                'rule.')
    return '\n'.join(lines)


def _plot(rows: list[dict], path: Path) -> None:
    plt = _pyplot()
    import numpy as np
    free = [r for r in rows if r['saturation_v'] is None]
    labels = list(dict.fromkeys(r['variant'] for r in free))
    designs = list(dict.fromkeys((r['element'], r['gamma']) for r in free))
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharey=False)
    width = 0.8 / max(1, len(designs))
    x = np.arange(len(labels))
    for ax, test in zip(axes, TESTS):
        for i, (element, gamma) in enumerate(designs):
            sel = {r['variant']: r for r in free if (r['element'], r['gamma']) == (element, gamma)}
            base = sel[labels[0]][test]['e_rms_nm']
            vals = [100 * (_rel(sel[lb][test]['e_rms_nm'], base) or 0.0) for lb in labels]
            ax.bar(x + (i - (len(designs) - 1) / 2) * width, vals, width,
                   label=f'{element} gamma {gamma:g}')
        ax.axhline(0.0, color='k', lw=0.7)
        ax.set_xticks(x)
        ax.set_xticklabels(labels, rotation=35, ha='right', fontsize=8)
        ax.set_ylabel(f'{test} e_RMS change vs zero crossing [%]')
        ax.set_title(f'{test}, spyder stage, no amplifier limit')
        ax.grid(True, axis='y', alpha=0.3)
    axes[0].legend(fontsize=8)
    save_figure(fig, path, dpi=100)


def write_study(out_dir, rows: list[dict], command: str = 'cglp study-reset') -> dict:
    """
    Write ``reset_study.md``, ``reset_study.json`` and ``reset_study.png`` to ``out_dir``.

    Returns the paths written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md, js, png = out / 'reset_study.md', out / 'reset_study.json', out / 'reset_study.png'
    first = rows[0]
    head = (f'## Reset variants on the {first["stage"]} stage\n\n'
            f'`{command}`: offline simulator (bit-identical to the lockstep ROS run), '
            f'{first["duration_s"]:g} s per run, precision test over noise seeds '
            f'{", ".join(str(s) for s in first["seeds"])} (the same for every variant; e_RMS '
            f'over all of them, max |e| and peak |u| the largest), default same-bandwidth '
            f'designs.  Percentages are against the '
            f'plain zero-crossing rule of the same design and amplifier; one encoder count is '
            f'100 nm.\n\n![reset variants](reset_study.png)\n\n### What to set\n\n')
    md.write_text(head + recommendation(rows) + '\n\n### Numbers\n\n' + study_markdown(rows))
    js.write_text(json.dumps(rows, indent=1))
    _plot(rows, png)
    return {'markdown': md, 'json': js, 'plot': png}
