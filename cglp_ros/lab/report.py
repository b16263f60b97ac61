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
The experiment report: ``report.md`` with its tables and PNG plots.

Input is the ``results.json`` structure of ``cglp experiment``::

    {"designs": [design dict + "verdict" + "predictions"], "runs": [run dict], ...}

plus a function that returns a run's error signal ``(t, e)`` (read from its
bag), so a report can be rebuilt from bags alone (``--from``).
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

from cglp_core.design import SWEEP_ELEMENTS
from cglp_core.sim.experiment import TESTS
from cglp_ros.lab.plots import _pyplot, save_figure
import numpy as np

ELEMENT_LABELS = {'linear': 'linear PID', 'ri': 'reset integrator', 'cglp-gfore': 'CgLp-GFORE',
                  'cglp-gsore': 'CgLp-GSORE'}
COLORS = {'linear': 'k', 'ri': 'tab:orange', 'cglp-gfore': 'tab:blue', 'cglp-gsore': 'tab:green'}
VERDICT_TEXT = {'certified': 'certified', 'not_certified': 'not certified (sufficient test)',
                'base_unstable': 'base linear loop unstable'}


def key(element: str, gamma: float) -> tuple[str, float]:
    return element, round(float(gamma), 6)


def _runs_by(runs, test: str) -> dict:
    return {key(r['element'], r['gamma']): r for r in runs if r['test'] == test}


def _fmt(value, spec: str = '.1f') -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return '-'
    return format(value, spec)


def performance_rows(results: dict) -> list[dict]:
    """One row per controller: tracking and precision figures and ratios to linear."""
    tracking = _runs_by(results['runs'], 'tracking')
    precision = _runs_by(results['runs'], 'precision')
    base_t = tracking.get(key('linear', 1.0))
    base_p = precision.get(key('linear', 1.0))

    def ratio(run, base, field):
        if not run or not base or run['diverged'] or base['diverged']:
            return None
        return run[field] / base[field] if base[field] else None

    rows = []
    for d in results['designs']:
        k = key(d['element'], d['gamma'])
        t, p = tracking.get(k), precision.get(k)
        rows.append({
            'element': d['element'], 'gamma': d['gamma'],
            'tracking_rms_nm': t and t['e_rms_nm'], 'tracking_diverged': bool(t and t['diverged']),
            'precision_rms_nm': p and p['e_rms_nm'], 'precision_max_nm': p and p['e_max_nm'],
            'precision_diverged': bool(p and p['diverged']),
            'tracking_saturated_pct': t and t.get('saturated_pct'),
            'precision_saturated_pct': p and p.get('saturated_pct'),
            'tracking_peak_u_v': t and t.get('peak_u_v'),
            'precision_peak_u_v': p and p.get('peak_u_v'),
            'tracking_ratio': ratio(t, base_t, 'e_rms_nm'),
            'precision_rms_ratio': ratio(p, base_p, 'e_rms_nm'),
            'precision_max_ratio': ratio(p, base_p, 'e_max_nm'),
            'predictions': d.get('predictions', {}),
        })
    return rows


def performance_table(results: dict) -> str:
    """Format the performance table as markdown (also printed by ``cglp experiment``)."""
    lines = ['| controller | gamma | tracking e_RMS [nm] | ratio | precision e_RMS [nm] | ratio '
             '| precision max abs e [nm] | ratio | peak \\|u\\| [V] tracking / precision '
             '| saturated [%] tracking / precision |',
             '|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|']
    for row in performance_rows(results):
        def cell(value, diverged, spec='.1f'):
            return 'diverged' if diverged else _fmt(value, spec)
        lines.append(
            f'| {ELEMENT_LABELS[row["element"]]} | {row["gamma"]:.1f} '
            f'| {cell(row["tracking_rms_nm"], row["tracking_diverged"])} '
            f'| {cell(row["tracking_ratio"], row["tracking_diverged"], ".3f")} '
            f'| {cell(row["precision_rms_nm"], row["precision_diverged"])} '
            f'| {cell(row["precision_rms_ratio"], row["precision_diverged"], ".3f")} '
            f'| {cell(row["precision_max_nm"], row["precision_diverged"])} '
            f'| {cell(row["precision_max_ratio"], row["precision_diverged"], ".3f")} '
            f'| {_fmt(row["tracking_peak_u_v"], ".2f")} '
            f'/ {_fmt(row["precision_peak_u_v"], ".2f")} '
            f'| {_fmt(row["tracking_saturated_pct"])} / {_fmt(row["precision_saturated_pct"])} |')
    return '\n'.join(lines)


THETA_N_TEXT = {'certified': 'certified', 'not_certified': 'not certified (sufficient test)',
                'base_unstable': 'base linear loop unstable',
                'not_applicable': 'not applicable'}


def theta_n_cell(theta: dict | None) -> str:
    """``'certified (-6.8..157.4 deg)'``, ``'not applicable'``, or ``'-'`` without a verdict."""
    if not theta:
        return '-'
    text = THETA_N_TEXT.get(theta.get('verdict'), '-')
    if theta.get('applicable') and theta.get('min_deg') is not None:
        text += f' ({theta["min_deg"]:.1f}..{theta["max_deg"]:.1f} deg)'
    return text


def design_table(results: dict) -> str:
    identified = any('theta_n_identified' in d for d in results['designs'])
    extra = ' theta_N identified FRF |' if identified else ''
    lines = ['| controller | gamma | alpha | Ph_nl at wc [deg] | scale a | Kp [V/m] | wc [Hz] '
             f'| PM [deg] | target PM [deg] | H_beta | theta_N model |{extra}',
             '|---|---:|---:|---:|---:|---:|---:|---:|---:|---|---|'
             + ('---|' if identified else '')]
    for d in results['designs']:
        line = (f'| {ELEMENT_LABELS[d["element"]]} | {d["gamma"]:.1f} | {d["alpha"]:.4f} '
                f'| {d["phase_lead_deg"]:.2f} | {d["scale_a"]:.3f} | {d["kp"]:.4g} '
                f'| {d["wc_hz"]:.1f} | {d["pm_deg"]:.2f} | {_fmt(d.get("target_pm_deg"), ".2f")} '
                f'| {VERDICT_TEXT.get(d.get("verdict"), "-")} '
                f'| {theta_n_cell(d.get("theta_n"))} |')
        if identified:
            line += f' {theta_n_cell(d.get("theta_n_identified"))} |'
        lines.append(line)
    return '\n'.join(lines)


def theta_n_text(results: dict) -> str:
    """Return the paragraph under the design table: what theta_N is and where it was run."""
    checks = [d['theta_n'] for d in results['designs']
              if d.get('theta_n', {}).get('applicable') and d['theta_n'].get('grid_check')]
    if checks:
        steps = ', '.join(f'{v:g}' for v in sorted({c['grid_check']['step_hz'] for c in checks}))
        band = checks[0]['band']
        stable = [c['grid_check']['min_max_change_deg'] for c in checks if c.get('base_stable')]
        where = (f'a uniform grid {band["f_min_hz"]:g}-{band["f_max_hz"]:g} Hz in {steps} Hz '
                 'steps')
        if stable:
            where += (f'; halving the step moved min and max by at most {max(stable):.2g} deg '
                      'on the designs with a stable base loop')
    else:
        where = 'no applicable design'
    text = ('theta_N (Hosseini, Kostic & HosseinNia, TCST 2026) is a frequency-domain '
            'condition from FRFs alone for first-order reset elements (reset integrator, '
            'CgLp-GFORE); it is sufficient only and certifies the band it was evaluated on. '
            f'On the model: {where}.')
    if any('theta_n_identified' in d for d in results['designs']):
        text += (' On the identified FRF: its measured frequencies below Nyquist only; the '
                 'notes name bands where the data are too coarse.')
        notes = sorted({n for d in results['designs']
                        for n in d.get('theta_n_identified', {}).get('notes', [])})
        text += ''.join(f'\n- {n}' for n in notes)
    return text


def limit_text(results: dict) -> str:
    """``'60 V'`` or ``'none'``: the amplifier limit of the runs."""
    limit = results.get('config', {}).get('amplifier_limit_v')
    return 'none' if limit is None else f'+/-{limit:g} V'


def saturation_rows(results: dict) -> list[dict]:
    """
    Per run of a saturation study: its verdict and what the limit cost.

    ``verdict`` is ``'diverged'`` (the controller stopped the loop),
    ``'limit cycle'`` (the command sits at the limit in more than
    ``LIMIT_CYCLE_PCT`` of the samples after the settling window), ``'touches'``
    (it reaches the limit briefly) or ``'free'``.
    """
    rows = []
    for run in results['runs']:
        if run.get('diverged'):
            verdict = 'diverged'
        elif run.get('limit_cycle'):
            verdict = 'limit cycle'
        elif (run.get('saturated_pct') or 0.0) > 0.0:
            verdict = 'touches'
        else:
            verdict = 'free'
        free = run.get('unlimited_e_rms_nm')
        cost = run['e_rms_nm'] / free if free and run.get('e_rms_nm') is not None else None
        rows.append({'element': run['element'], 'gamma': run['gamma'], 'test': run['test'],
                     'verdict': verdict, 'e_rms_nm': run.get('e_rms_nm'),
                     'unlimited_e_rms_nm': free, 'cost_ratio': cost,
                     'saturated_pct': run.get('saturated_after_settling_pct'),
                     'peak_u_v': run.get('peak_u_v'), 'run': run})
    return rows


def worst_saturated_run(results: dict) -> dict | None:
    """Find the run the limit hurts most: a diverged one, else the largest e_RMS cost ratio."""
    rows = [r for r in saturation_rows(results) if r['verdict'] != 'free']
    if not rows:
        return None
    order = {'diverged': 2, 'limit cycle': 1, 'touches': 0}
    return max(rows, key=lambda r: (order[r['verdict']], r['cost_ratio'] or 0.0))['run']


def saturation_table(results: dict) -> str:
    lines = ['| controller | gamma | test | verdict | e_RMS [nm] | e_RMS without the limit [nm] '
             '| ratio | at the limit after settling [%] | peak \\|u\\| [V] |',
             '|---|---:|---|---|---:|---:|---:|---:|---:|']
    for r in saturation_rows(results):
        lines.append(
            f'| {ELEMENT_LABELS[r["element"]]} | {r["gamma"]:.1f} | {r["test"]} | {r["verdict"]} '
            f'| {_fmt(r["e_rms_nm"])} | {_fmt(r["unlimited_e_rms_nm"])} '
            f'| {_fmt(r["cost_ratio"], ".2f")} | {_fmt(r["saturated_pct"])} '
            f'| {_fmt(r["peak_u_v"], ".2f")} |')
    return '\n'.join(lines)


def prediction_table(results: dict) -> str:
    lines = ['| controller | gamma | DF \\|L\\| at f_low [dB] | tracking e_RMS [nm] '
             '| DF G_pre at 10 kHz [dB] | precision e_RMS [nm] | \\|H3\\|/\\|H1\\| at wc '
             '| open-loop \\|L3(wc)\\| [dB] |',
             '|---|---:|---:|---:|---:|---:|---:|---:|']
    for row in performance_rows(results):
        p = row['predictions']
        track = 'diverged' if row['tracking_diverged'] else _fmt(row['tracking_rms_nm'])
        prec = 'diverged' if row['precision_diverged'] else _fmt(row['precision_rms_nm'])
        lines.append(
            f'| {ELEMENT_LABELS[row["element"]]} | {row["gamma"]:.1f} '
            f'| {_fmt(p.get("l_low_db"), ".2f")} | {track} | {_fmt(p.get("g_pre_db"), ".2f")} '
            f'| {prec} | {_fmt(p.get("h3_ratio_wc"), ".3f")} | {_fmt(p.get("h3_wc_db"), ".2f")} |')
    return '\n'.join(lines)


def harmonic_prediction_table(results: dict) -> str:
    """Pseudo-sensitivity predictions (ratios to the linear PID) beside the measured ratios."""
    lines = ['| controller | gamma | S_inf ratio at f_low (pred.) | tracking e_RMS ratio (pred.) '
             '| tracking ratio (measured) | precision e_RMS ratio (pred.) '
             '| precision ratio (measured) |',
             '|---|---:|---:|---:|---:|---:|---:|']
    for row in performance_rows(results):
        p = row['predictions']
        if 'hosidf_refused' in p:
            pred = ['refused: base linear loop unstable'] + ['-', '-']
        else:
            pred = [_fmt(p.get('s_inf_ratio'), '.3f'), _fmt(p.get('tracking_rms_ratio_pred'),
                                                            '.3f'),
                    _fmt(p.get('precision_rms_ratio_pred'), '.3f')]
        lines.append(
            f'| {ELEMENT_LABELS[row["element"]]} | {row["gamma"]:.1f} | {pred[0]} | {pred[1]} '
            f'| {_fmt(row["tracking_ratio"], ".3f")} | {pred[2]} '
            f'| {_fmt(row["precision_rms_ratio"], ".3f")} |')
    return '\n'.join(lines)


def improvement_stop_table(results: dict) -> str:
    """Per element: the gamma at which each prediction, and each measurement, stops improving."""
    from cglp_core.sim.prediction import gamma_where_improvement_stops
    rows = performance_rows(results)
    columns = (('S_inf (pred.)', lambda r: r['predictions'].get('s_inf_ratio')),
               ('tracking e_RMS (pred.)',
                lambda r: r['predictions'].get('tracking_rms_ratio_pred')),
               ('tracking (measured)', lambda r: r['tracking_ratio']),
               ('precision (pred.)', lambda r: r['predictions'].get('precision_rms_ratio_pred')),
               ('precision (measured)', lambda r: r['precision_rms_ratio']))
    lines = ['| controller | ' + ' | '.join(c for c, _ in columns) + ' |',
             '|---|' + '---:|' * len(columns)]
    from cglp_core.design import SWEEP_ELEMENTS
    for element in SWEEP_ELEMENTS:
        mine = [r for r in rows if r['element'] == element]
        if not mine:
            continue
        cells = []
        for _, get in columns:
            g = gamma_where_improvement_stops([r['gamma'] for r in mine], [get(r) for r in mine])
            cells.append(_fmt(g, '.1f'))
        lines.append(f'| {ELEMENT_LABELS[element]} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def best_cglp(results: dict, test: str = 'tracking') -> dict | None:
    """Find the CgLp run with the lowest e_RMS in ``test`` (not diverged)."""
    runs = [r for r in results['runs'] if r['test'] == test and r['element'].startswith('cglp')
            and not r['diverged'] and r['gamma'] != 1.0]
    return min(runs, key=lambda r: r['e_rms_nm'], default=None)


# --------------------------------------------------------------------------- plots

def plot_tracking_error(results, load_error, path: Path) -> bool:
    plt = _pyplot()
    runs = _runs_by(results['runs'], 'tracking')
    linear = runs.get(key('linear', 1.0))
    best = best_cglp(results)
    if linear is None:
        return False
    fig, ax = plt.subplots(figsize=(8, 4))
    for run in (linear, best):
        if run is None:
            continue
        t, e = load_error(run)
        ax.plot(t, e * 1e9, color=COLORS[run['element']], lw=0.8,
                label=f'{ELEMENT_LABELS[run["element"]]} gamma={run["gamma"]:.1f} '
                      f'(e_RMS {run["e_rms_nm"]:.0f} nm)')
    ax.set_xlabel('time [s]')
    ax.set_ylabel('tracking error [nm]')
    ax.set_title('Tracking error: linear PID vs the best CgLp-PID')
    ax.grid(alpha=0.3)
    ax.legend(loc='upper right', fontsize=8)
    save_figure(fig, path)
    return True


def plot_error_spectra(results, load_error, fs: float, path: Path) -> bool:
    from scipy.signal import welch
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=False)
    drew = False
    for ax, test in zip(axes, TESTS):
        runs = _runs_by(results['runs'], test)
        best = best_cglp(results, test)
        for run in (runs.get(key('linear', 1.0)), best):
            if run is None:
                continue
            _, e = load_error(run)
            if e.size < 64:
                continue
            f, pxx = welch(e, fs=fs, nperseg=min(4096, e.size))
            ax.loglog(f[1:], np.sqrt(pxx[1:]) * 1e9, color=COLORS[run['element']], lw=0.8,
                      label=f'{ELEMENT_LABELS[run["element"]]} gamma={run["gamma"]:.1f}')
            drew = True
        ax.set_title(f'{test} error spectrum')
        ax.set_xlabel('frequency [Hz]')
        ax.set_ylabel('ASD [nm/sqrt(Hz)]')
        ax.grid(alpha=0.3, which='both')
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
        else:   # this test was not run
            ax.text(0.5, 0.5, 'not run', transform=ax.transAxes, ha='center')
    save_figure(fig, path)
    return drew


def plot_performance_vs_gamma(results, path: Path) -> bool:
    plt = _pyplot()
    rows = performance_rows(results)
    panels = (('tracking_rms_nm', 'tracking_diverged', 'tracking e_RMS [nm]'),
              ('precision_rms_nm', 'precision_diverged', 'precision e_RMS [nm]'),
              ('precision_max_nm', 'precision_diverged', 'precision max|e| [nm]'))
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for ax, (field, diverged, label) in zip(axes, panels):
        for element in SWEEP_ELEMENTS:
            pts = sorted((r['gamma'], r[field]) for r in rows
                         if r['element'] == element and r[field] is not None and not r[diverged])
            if pts:
                g, v = zip(*pts)
                ax.plot(g, v, 'o-', color=COLORS[element], label=ELEMENT_LABELS[element])
            bad = [r['gamma'] for r in rows if r['element'] == element and r[diverged]]
            if bad:
                ax.plot(bad, [np.nan] * len(bad), 'x', color=COLORS[element])
        lin = [r[field] for r in rows if r['element'] == 'linear' and r[field] is not None]
        if lin:
            ax.axhline(lin[0], color='k', ls='--', lw=1, label='linear PID')
        ax.set_xlabel('gamma')
        ax.set_ylabel(label)
        # Log scale: a saturated run can be 20x off and would flatten the others.
        ax.set_yscale('log')
        ax.invert_xaxis()
        ax.grid(alpha=0.3)
    for ax in axes:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
            break
    fig.suptitle('Performance against gamma (diverged runs are left out)')
    save_figure(fig, path)
    return True


def plot_worst_saturated(results, load_error, load_command, path: Path) -> bool:
    """E and u of the run a saturation study's limit hurts most."""
    run = worst_saturated_run(results)
    if run is None or load_command is None:
        return False
    plt = _pyplot()
    t_e, e = load_error(run)
    t_u, u = load_command(run)
    limit = results['config'].get('amplifier_limit_v')
    fig, (ax_e, ax_u) = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
    ax_e.plot(t_e, e * 1e6, color=COLORS[run['element']], lw=0.7)
    ax_e.set_ylabel('e = r - y [um]')
    ax_e.set_title(f'{ELEMENT_LABELS[run["element"]]} gamma={run["gamma"]:.1f}, {run["test"]}, '
                   f'amplifier limit {limit_text(results)}')
    ax_u.plot(t_u, u, color=COLORS[run['element']], lw=0.7)
    if limit is not None:
        for sign in (-1, 1):
            ax_u.axhline(sign * limit, color='r', ls='--', lw=0.8)
    ax_u.set_ylabel('u [V]')
    ax_u.set_xlabel('time [s]')
    for ax in (ax_e, ax_u):
        ax.grid(alpha=0.3)
    save_figure(fig, path)
    return True


def plot_open_loops(designs, plant, path: Path) -> bool:
    """Bode plot of the designed open loops' DF."""
    from cglp_core.analysis.loop import open_loop_df
    plt = _pyplot()
    f = np.geomspace(1, 2e4, 500)
    w = 2 * np.pi * f
    fig, (ax_m, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(8, 7))
    for design in designs:
        L = open_loop_df(design.controller, plant, w)
        shade = 0.35 + 0.65 * (1 - design.gamma) if design.element != 'linear' else 1.0
        kw = {'color': COLORS[design.element], 'alpha': shade,
              'lw': 1.6 if design.element == 'linear' else 1.0}
        ax_m.semilogx(f, 20 * np.log10(np.abs(L)), **kw,
                      label=f'{ELEMENT_LABELS[design.element]} gamma={design.gamma:.1f}')
        ax_p.semilogx(f, np.degrees(np.unwrap(np.angle(L))), **kw)
    ax_m.axhline(0, color='0.5', lw=0.8)
    ax_p.axhline(-180, color='0.5', lw=0.8)
    ax_m.set_ylabel('|L| (DF) [dB]')
    ax_p.set_ylabel('phase [deg]')
    ax_p.set_xlabel('frequency [Hz]')
    ax_m.set_title('Designed open loops (describing function)')
    ax_m.legend(fontsize=7, ncol=2)
    for ax in (ax_m, ax_p):
        ax.grid(alpha=0.3, which='both')
    save_figure(fig, path)
    return True


def reset_rule_text(meta: dict) -> str:
    """Describe the reset rule of the runs (the controller's reset-variant parameters)."""
    parts = []
    if meta.get('reset_band'):
        parts.append(f'reset band {meta["reset_band"] * 1e9:g} nm')
    if meta.get('reset_min_interval'):
        parts.append(f'no reset within {meta["reset_min_interval"] * 1e3:g} ms of the last')
    if meta.get('reset_filter_hz'):
        parts.append(f'trigger low-pass at {meta["reset_filter_hz"]:g} Hz')
    if not parts:
        return ('zero crossings of e (no reset variant; `cglp study-reset` compares the '
                'variants)')
    return '; '.join(parts) + ' (`cglp study-reset` compares the variants)'


def identification_tables(ident: dict) -> tuple[str, str]:
    """
    Markdown tables of an experiment designed on the identified FRF.

    The reference PID's phase margin and G_pre on the model and on the FRF, and
    the bandwidth-goal sweep (the seed's Table II) on each, side by side.
    """
    ref = ident['reference']
    lines = ['| plant | PM [deg] | G_pre [dB] | Kp [V/m] |', '|---|---:|---:|---:|']
    for name, label in (('model', 'model'), ('identified', 'identified FRF')):
        r = ref[name]
        lines.append(f'| {label} | {r["pm_deg"]:.2f} | {r["g_pre_db"]:.2f} | {r["kp"]:.4g} |')
    sweep = ['| controller | gamma | wc model [Hz] | wc identified [Hz] | PM model [deg] '
             '| PM identified [deg] | G_pre model [dB] | G_pre identified [dB] |',
             '|---|---:|---:|---:|---:|---:|---:|---:|']
    for row in ident['bandwidth_sweep']:
        m, i = row['model'], row['identified']
        sweep.append(f'| {ELEMENT_LABELS.get(row["element"], row["element"])} | '
                     f'{row["gamma"]:.1f} | {m["wc_hz"]:.2f} | {i["wc_hz"]:.2f} | '
                     f'{m["pm_deg"]:.2f} | {i["pm_deg"]:.2f} | {m["g_pre_db"]:.2f} | '
                     f'{i["g_pre_db"]:.2f} |')
    return '\n'.join(lines), '\n'.join(sweep)


def plot_identified_frf(out_dir: Path, ident: dict, fs: float, path: Path) -> bool:
    """Bode magnitude, phase and coherence of the identified FRF against the ZOH model."""
    from cglp_core.model.frf_data import FRFData
    from cglp_core.model.plant import stage_model
    from cglp_ros.lab.identify import zoh_model
    frf = FRFData.from_csv(Path(out_dir) / ident['csv'], fs=fs)
    frf.source = ident.get('source', frf.source)
    frf.plot(path, reference=zoh_model(stage_model(), fs), reference_label='ZOH model',
             title=f'{frf.source} vs the ZOH model', format='png')
    return True


def identification_lines(out_dir: Path, results: dict, fs: float) -> list[str]:
    """Return the report section of ``design_on='identified'`` (none otherwise)."""
    ident = results.get('identification')
    if not ident:
        return []
    name = 'identified_frf.png'
    plot_identified_frf(out_dir, ident, fs, Path(out_dir) / name)
    ref_table, sweep_table = identification_tables(ident)
    note = ident.get('g_pre_note')
    return [
        '## Designed on the identified FRF', '',
        f'The sweep above is designed on the FRF identified from the emulated stage over ROS '
        f'before the runs (the `identifier` node against `stage_sim` in lockstep, recorded '
        f'to `{ident["bag"]}` and estimated from that bag: {ident["points"]} points, '
        f'{ident["f_min_hz"]:.3g}-{ident["f_max_hz"]:.4g} Hz, multisine of '
        f'{ident["amplitude_v"]:g} V; `{ident["csv"]}`). The FRF is the zero-order-hold '
        'plant the controller sees, so near wc it lags the continuous model by half a '
        'sample (1.8 deg at 100 Hz). H_beta verdicts are for the model (H_beta needs a '
        'state-space plant); theta_N is given on both.', '',
        f'![identified FRF against the model]({name})', '',
        '### The reference PID on each plant', '', ref_table, '',
        '### Bandwidth-goal sweep (Table II procedure) on the model and on the identified FRF',
        '', '`cglp design --sweep --goal bandwidth` and the same with `--plant-frf '
        f'{ident["csv"]}`.', '', sweep_table, '',
        *([f'Note: {note}', ''] if note else [])]


def write_report(out_dir: Path, results: dict, designs, plant, load_error: Callable,
                 fs: float, load_command: Callable | None = None) -> Path:
    """
    Write ``report.md`` and its plots into ``out_dir``; returns the report's path.

    ``load_command(run)`` gives a run's command ``(t, u)``; the saturation
    study's plot needs it.
    """
    out_dir = Path(out_dir)
    meta = results.get('config', {})
    saturation_lines = []
    if meta.get('saturation_study'):
        worst = out_dir / 'saturation_worst.png'
        saturation_lines = [
            f'## Saturation study: amplifier limit {limit_text(results)}', '',
            'The same designs with the amplifier (and the controller) limited. "limit cycle": '
            'the command sits at the limit in more than 1 % of the samples after the settling '
            'window; "ratio" is e_RMS over that of the same design without the limit (offline '
            'simulator, which equals the lockstep run to the bit). Reset elements whose lead '
            "amplifies the reset spikes (CgLp-GSORE) saturate on the precision test's noisy "
            'feedback; once the command is clipped, the reset loop is no longer the one the DF '
            'describes and it can lock into a large periodic orbit. That is a property of '
            'reset control with a saturating actuator and noisy feedback, not of the emulator.',
            '', saturation_table(results), '']
        if plot_worst_saturated(results, load_error, load_command, worst):
            saturation_lines += ['### The run the limit hurts most', '',
                                 f'![e and u of the worst run]({worst.name})', '']
    plots = []
    for name, title, make in (
            ('tracking_error.png', 'Tracking error, linear vs the best CgLp',
             lambda p: plot_tracking_error(results, load_error, p)),
            ('error_spectra.png', 'Error spectra',
             lambda p: plot_error_spectra(results, load_error, fs, p)),
            ('performance_vs_gamma.png', 'Tracking and precision against gamma',
             lambda p: plot_performance_vs_gamma(results, p)),
            ('open_loops_bode.png', 'Designed open loops (DF)',
             lambda p: plot_open_loops(designs, plant, p))):
        if make(out_dir / name):
            plots.append((title, name))
    rule = meta.get('scale_rule', 'paper')
    rule_text = ("the paper's rule (SPEC step 5: the derivative gives the reference "
                 "derivative's phase minus Ph_nl, so gamma = 1 gives the reference a; "
                 "CgLp-GSORE's extra lead pole is not paid for and its PM falls short of the "
                 'target)' if rule == 'paper' else
                 'the margin rule (every design meets the target phase margin exactly)')
    lines = [
        '# cglp experiment report', '',
        f'Stage: `{meta.get("stage", "?")}`; tests: tracking (fourth-order triangle, 1 mm '
        f'peak to peak, inverse-model feedforward) and precision (zero reference, uniform '
        f'measurement noise of {meta.get("noise_amplitude_um", 5):g} um); '
        f'{meta.get("duration_s", "?")} s per run at {fs:g} Hz, run over ROS 2 in lockstep. '
        'Errors are reference minus encoder reading (without the injected noise).', '',
        f'Amplifier limit: {limit_text(results)} (the controller saturates at the same '
        'limit).', '',
        f'Reset rule: {reset_rule_text(meta)}.', '',
        '## Designs', '',
        'Same crossover and phase margin as the reference (linear PID, a = '
        f'{meta.get("ref_scale", 2.9)}); lead-lag scale by {rule_text}. Ph_nl is the reset '
        "element's DF phase lead at wc over its linear counterpart. H_beta is sufficient "
        'only: "not certified" does not mean unstable.', '',
        design_table(results), '',
        theta_n_text(results), '',
        '## Performance', '',
        'Ratios are to the linear PID (below 1 is better). "saturated" is the share of '
        f'samples at the amplifier limit ({limit_text(results)}): a loop that saturates is no '
        'longer the loop the DF describes.', '',
        performance_table(results), '',
        *saturation_lines,
        *identification_lines(out_dir, results, fs),
        '## DF predictions beside the measurements', '',
        f'f_low = {meta.get("f_low_hz", 0):.2f} Hz (the triangle\'s fundamental); G_pre at '
        "10 kHz decides precision. |H3|/|H1| is the controller's third harmonic relative to "
        'its DF at wc: the nonlinearity the DF ignores.', '',
        prediction_table(results), '',
        '## Beyond the DF: closed-loop harmonics beside the measurements', '',
        'The pseudo-sensitivity (SPEC section 6) predicts the closed loop with the higher '
        "harmonics the DF ignores. Tracking: S_inf at the triangle's fundamental, and the "
        "triangle's e_RMS by superposing the pseudo-sensitivity at each harmonic of what the "
        "feedforward leaves over. Precision: the uniform noise's flat spectrum through "
        '1 - S_1 plus the higher harmonics. Its assumptions (two resets per period at the '
        "first harmonic's zero crossings) fail in the precision test, where the noise makes "
        'the controller reset almost every sample, so that column is the weak one.', '',
        harmonic_prediction_table(results), '',
        'Where lowering gamma stops paying (the largest gamma within 1 % of the best value of '
        'the sweep):', '',
        improvement_stop_table(results), '']
    for title, name in plots:
        lines += [f'### {title}', '', f'![{title}]({name})', '']
    path = out_dir / 'report.md'
    path.write_text('\n'.join(lines))
    return path
