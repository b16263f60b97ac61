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
``cglp experiment``: the gamma sweep on the emulated stage, then the report.

For each controller (the linear PID, then the reset integrator, CgLp-GFORE and
CgLp-GSORE at each gamma) the tracking and the precision test run through a
*runner*, each recorded to its own bag.  ``cglp experiment`` passes
:func:`cglp_ros.bringup.run_lockstep`, so the runs go through the ROS nodes in
lockstep; this module itself imports no ROS, which keeps the plan, the
analysis and the report usable (and testable) without it.  The bags are then
analysed (the same metrics as the offline simulator,
:func:`cglp_core.sim.metrics.metrics`) into ``results.json``,
``report.md`` and PNG plots.  ``--from DIR`` re-analyses the bags of an
earlier run without running anything.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import json
import math
from pathlib import Path
import sys
import time

from cglp_core.design import SWEEP_ELEMENTS
from cglp_core.errors import ParameterError
from cglp_core.sim.experiment import TESTS
from cglp_ros.bag.layout import INTERRUPTED_MARKER, interrupted_note, mark_interrupted
from cglp_ros.wire import topics
import numpy as np

__all__ = ['ExperimentPlan', 'ExperimentInterrupted', 'QUICK_GAMMAS', 'DESIGN_ON', 'run_plan',
           'identify_stage', 'compare_designs', 'analyze_run_dir', 'load_results',
           'mark_interrupted', 'interrupted_note', 'INTERRUPTED_MARKER']

#: gamma values of ``--quick``: the ends and the middle of the sweep (``--full``:
#: :data:`cglp_core.design.GAMMAS`).
QUICK_GAMMAS = (0.8, 0.4, 0.0)
#: A run whose command sits at the amplifier limit for more than this share of its
#: samples after the settling window is limit-cycling, not passing through a limit.
LIMIT_CYCLE_PCT = 1.0
#: What the sweep is designed on: the stage model, or the FRF identified over ROS first.
DESIGN_ON = ('model', 'identified')
#: The identified FRF in the run directory (design_on='identified').
IDENTIFIED_CSV = 'identified_frf.csv'


@dataclass
class ExperimentPlan:
    """
    What to run.

    Attributes
    ----------
    gammas : tuple of float
        gamma values for every reset element.
    elements : tuple of str
        Reset controllers (the linear PID always runs as the baseline).
    tests : tuple of str
        ``'tracking'`` and/or ``'precision'``.
    stage : str
        Emulator preset (``'spyder'`` or ``'nominal'``).
    duration : float
        Seconds of sample time per run.
    seed : int
        Seed of the precision test's noise.
    fs : float
        Sample rate, Hz.
    ref_scale : float
        Lead-lag scale of the reference linear PID.
    noise_amplitude : float
        Precision test noise half-width, m.
    scale_rule : {'paper', 'margin'}
        Lead-lag scale rule of the reset designs (:mod:`cglp_core.design`).
    saturation : float, optional
        Amplifier limit, V, for a saturation study; default the preset's (none on
        ``nominal``).  The controller saturates at the same limit.
    design_file : str, optional
        Run the linear PID and the design of this design file
        (:mod:`cglp_core.design_file`, e.g. from ``cglp tune``) instead of the sweep.
    reset_band, reset_min_interval, reset_filter_hz : float
        The reset variant of every reset controller (controller parameters of
        the same names; 0: off).
    design_on : {'model', 'identified'}
        Design on the stage model, or on the FRF identified from the emulated
        stage first (:func:`identify_stage`).

    """

    gammas: tuple = QUICK_GAMMAS
    elements: tuple = SWEEP_ELEMENTS
    tests: tuple = TESTS
    stage: str = 'spyder'
    duration: float = 2.0
    seed: int = 0
    fs: float = 10e3
    ref_scale: float = 2.9
    noise_amplitude: float = 5e-6
    scale_rule: str = 'paper'
    saturation: float | None = None
    controllers: list = field(default_factory=list)
    design_file: str | None = None
    reset_band: float = 0.0
    reset_min_interval: float = 0.0
    reset_filter_hz: float = 0.0
    design_on: str = 'model'

    def __post_init__(self):
        if self.design_on not in DESIGN_ON:
            raise ParameterError(f'design_on must be one of {", ".join(DESIGN_ON)}; got '
                                 f'{self.design_on!r}')
        if self.design_file is not None and not self.controllers:
            from cglp_core.design_file import load_design_file
            tuned = load_design_file(self.design_file)
            self.controllers = [('linear', 1.0), (tuned.element, float(tuned.gamma))]
        if not self.controllers:
            self.controllers = [('linear', 1.0)] + [(e, float(g)) for e in self.elements
                                                    for g in self.gammas]

    @property
    def amplifier_limit(self) -> float:
        """Return the amplifier limit of the runs, V (inf: none)."""
        if self.saturation is not None:
            return float(self.saturation)
        from stage_sim.presets import amplifier_limit
        return amplifier_limit(self.stage)

    def config(self) -> dict:
        limit = self.amplifier_limit
        return {'stage': self.stage, 'duration_s': self.duration, 'seed': self.seed,
                'fs_hz': self.fs, 'ref_scale': self.ref_scale,
                'noise_amplitude_um': self.noise_amplitude * 1e6,
                'scale_rule': self.scale_rule,
                # JSON has no infinity: null is "no amplifier limit"
                'amplifier_limit_v': limit if math.isfinite(limit) else None,
                'saturation_study': self.saturation is not None,
                'controllers': [list(c) for c in self.controllers], 'tests': list(self.tests),
                'design_file': self.design_file, 'design_on': self.design_on,
                **self.reset_variant}

    @property
    def reset_variant(self) -> dict:
        """Return the reset-variant controller parameters of the runs."""
        return {'reset_band': float(self.reset_band),
                'reset_min_interval': float(self.reset_min_interval),
                'reset_filter_hz': float(self.reset_filter_hz)}


class Progress:
    """A progress bar on a terminal, plain progress lines otherwise."""

    def __init__(self, total: int, stream=None):
        self.total, self.done = total, 0
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, 'isatty') and self.stream.isatty()
        self.start = time.monotonic()

    def step(self, label: str) -> None:
        self.done += 1
        elapsed = time.monotonic() - self.start
        eta = elapsed / self.done * (self.total - self.done)
        if self.tty:
            width = 30
            filled = int(width * self.done / self.total)
            bar = '#' * filled + '-' * (width - filled)
            self.stream.write(f'\r[{bar}] {self.done}/{self.total} {label:<40.40} '
                              f'eta {eta:4.0f} s')
            if self.done == self.total:
                self.stream.write('\n')
        else:
            self.stream.write(f'[{self.done}/{self.total}] {label} ({elapsed:.0f} s elapsed, '
                              f'~{eta:.0f} s left)\n')
        self.stream.flush()


class ExperimentInterrupted(Exception):
    """
    Ctrl-C during :func:`run_plan`; ``results.json`` already says which runs finished.

    Not a :class:`~cglp_core.errors.CglpError`: the user stopped a correct run
    (``cglp experiment`` exits 130, as a shell does for SIGINT).

    Attributes
    ----------
    results_path : Path
        The ``results.json`` written (finished runs only, not analysed).
    finished, planned : int
        Runs that finished, runs the plan has.

    """

    def __init__(self, results_path: Path, finished: int, planned: int, run: str):
        super().__init__(f'interrupted during {run}: {finished} of {planned} runs finished '
                         f'({results_path}; the interrupted bag is partial)')
        self.results_path, self.finished, self.planned = results_path, finished, planned


def _run_name(element: str, gamma: float, test: str) -> str:
    return f'{element}_g{gamma:.1f}_{test}'


def design_all(plan: ExperimentPlan, plant=None):
    """
    Designs (same bandwidth and margin as the reference) and their stability verdicts.

    ``plant``: the plant designed on (default the stage model; identified FRF
    data for ``design_on='identified'``).  H_beta needs a state-space plant, so
    with FRF data its verdict is the model's.  theta_N
    (:mod:`cglp_core.analysis.theta_n`) needs FRFs only: ``theta_n`` is its
    verdict on the model, and with FRF data ``theta_n_identified`` its verdict
    on the identified FRF's measured band.
    """
    from cglp_core.analysis.loop import loop_predictions
    from cglp_core.analysis.stability import h_beta_test
    from cglp_core.design import reference_design
    from cglp_core.model.plant import stage_model
    from cglp_core.sim.trajectory import triangle
    model = stage_model()
    plant = model if plant is None else plant
    reference = reference_design(plant=plant, scale_a=plan.ref_scale)
    f_low = 1.0 / triangle(fs=plan.fs).period
    designs, dicts = [], []
    for element, gamma in plan.controllers:
        d = reference if element == 'linear' else _design_file_or_sweep(
            plan.design_file, element, gamma, reference, plant, plan.scale_rule)
        verdict = h_beta_test(d.controller, model).verdict
        row = d.to_dict()
        row['verdict'] = verdict
        row['theta_n'] = _theta_n_row(d, model, plan.fs)
        if plant is not model:
            row['theta_n_identified'] = _theta_n_row(d, plant, plan.fs)
        row['predictions'] = loop_predictions(d.controller, plant, d.wc, 2 * np.pi * f_low,
                                              2 * np.pi * 10e3)
        row['predictions'].update(_harmonic_predictions(d, reference, plant, plan))
        designs.append(d)
        dicts.append(row)
    return designs, dicts, plant, f_low


def _theta_n_row(design, plant, fs: float) -> dict:
    """theta_N verdict of a design on ``plant`` without the curve (the report's cell)."""
    from cglp_core.analysis.theta_n import theta_n_test
    return theta_n_test(design.controller, plant, fs=fs).to_dict(curve=False)


def _design_file_or_sweep(design_file, element, gamma, reference, plant, scale_rule):
    """Return the design of ``design_file`` if there is one, else the sweep's at ``gamma``."""
    if design_file:
        from cglp_core.design_file import load_design_file
        return load_design_file(design_file, element)
    from cglp_core.design import design_same_bandwidth
    return design_same_bandwidth(element, gamma, reference, plant, scale_rule=scale_rule)


def _harmonic_predictions(design, reference, plant, plan: ExperimentPlan) -> dict:
    """
    Closed-loop predictions beyond the DF (:mod:`cglp_core.sim.prediction`).

    Tracking: the pseudo-sensitivity S_inf at the triangle's fundamental and the
    triangle's e_RMS by superposing its residual harmonics, both over the
    reference's.  Precision: the noise's flat spectrum through ``1 - S_1`` plus
    the higher harmonics.  A design whose base linear loop is unstable has no
    prediction (its S_bl is meaningless); the reason is kept instead.
    """
    from cglp_core.errors import CglpError
    from cglp_core.sim.prediction import precision_prediction, tracking_prediction
    from cglp_core.sim.trajectory import triangle
    try:
        track = tracking_prediction(design, triangle(fs=plan.fs), reference, fs=plan.fs,
                                    plant=plant)
        prec = precision_prediction(design, plan.noise_amplitude, fs=plan.fs, plant=plant,
                                    reference=reference)
    except CglpError as exc:
        return {'hosidf_refused': ' '.join(str(exc).split())}
    return {'s_inf_ratio': track['s_inf_ratio'], 'tracking_rms_ratio_pred': track['e_rms_ratio'],
            'precision_rms_ratio_pred': prec['e_rms_ratio'],
            'precision_harmonic_share': prec['harmonic_share']}


def identify_stage(plan: ExperimentPlan, out_dir: Path, identify_runner):
    """
    Identify the emulated stage over ROS before the sweep; write ``identified_frf.csv``.

    ``identify_runner(stage, bag_path, fs=)`` runs the ``identifier`` node
    against the stage in lockstep with the recorder
    (:func:`cglp_ros.bringup.run_identification`: open loop, automatic
    multisine amplitude, 10 s, 1 Hz - 4 kHz); the FRF is estimated from its bag
    (:func:`cglp_ros.lab.identify_ros.identify_from_bag`).
    """
    from cglp_ros.lab.identify_ros import identify_from_bag
    bag = out_dir / 'bags' / 'identify'
    run = identify_runner(plan.stage, bag, fs=plan.fs)
    if run.why != 'finished':
        raise ParameterError(f'the identification over ROS ended {run.why} (bag {bag})')
    frf = identify_from_bag(bag)
    frf.source = f'{plan.stage} {frf.source}'
    frf.to_csv(out_dir / IDENTIFIED_CSV)
    return frf


def compare_designs(frf, model, ref_scale: float = 2.9) -> dict:
    """
    Design the reference PID and the bandwidth-goal sweep on the model and on ``frf``.

    The seed's Table II procedure (``cglp design --sweep --goal bandwidth``):
    every sweep element at every gamma designed for more bandwidth at the
    reference's precision, once on each plant.
    """
    from cglp_core.design import design_from_params, GAMMAS, reference_design
    out = {'reference': {}, 'bandwidth_sweep': []}
    for name, plant in (('model', model), ('identified', frf)):
        ref = reference_design(plant=plant, scale_a=ref_scale)
        out['reference'][name] = {'pm_deg': ref.pm_deg, 'g_pre_db': ref.g_pre_db, 'kp': ref.kp}
    for element in SWEEP_ELEMENTS:
        for gamma in GAMMAS:
            row = {'element': element, 'gamma': gamma}
            for name, plant in (('model', model), ('identified', frf)):
                d = design_from_params(element, gamma, ref_scale=ref_scale, goal='bandwidth',
                                       plant=plant)
                row[name] = {'wc_hz': d.wc / (2 * math.pi), 'pm_deg': d.pm_deg,
                             'g_pre_db': d.g_pre_db, 'kp': d.kp, 'scale_a': d.scale_a}
            out['bandwidth_sweep'].append(row)
    out['g_pre_note'] = frf.extrapolation_note({'G_pre': 2 * math.pi * 10e3})
    return out


def run_plan(plan: ExperimentPlan, out_dir: Path, runner, progress_stream=None,
             identify_runner=None) -> dict:
    """
    Run every controller and test, then analyse and report; returns the results.

    ``runner(element, gamma, test, duration, stage, bag_path=, seed=, fs=,
    noise_amplitude=, params=)`` runs one experiment, records its bag and returns
    an object with ``samples``, ``wall_s`` and ``controller_state``
    (:func:`cglp_ros.bringup.run_lockstep` and its ``LockstepResult``).
    ``identify_runner``: for ``plan.design_on == 'identified'``, see
    :func:`identify_stage`.
    """
    out_dir = Path(out_dir)
    (out_dir / 'bags').mkdir(parents=True, exist_ok=True)
    frf, identification = None, None
    if plan.design_on == 'identified':
        from cglp_core.model.plant import stage_model
        if identify_runner is None:
            raise ParameterError("design_on='identified' needs an identify_runner")
        frf = identify_stage(plan, out_dir, identify_runner)
        identification = {'csv': IDENTIFIED_CSV, 'bag': 'bags/identify', 'over_ros': True,
                          'source': frf.source, 'points': len(frf),
                          'f_min_hz': float(frf.freq_hz[0]), 'f_max_hz': float(frf.freq_hz[-1]),
                          'amplitude_v': frf.info['amplitude_v'],
                          **compare_designs(frf, stage_model(), plan.ref_scale)}
    designs, design_dicts, plant, f_low = design_all(plan, frf)
    # a disk that fills stops the loop at 0 V: no run goes on unrecorded
    params = {'controller.ref_scale': plan.ref_scale, 'controller.scale_rule': plan.scale_rule,
              'controller.stop_on_recording_failure': True}
    if plan.saturation is not None:
        # the controller takes the stage's limit as its own (cglp_ros.bringup)
        params['stage_sim.saturation'] = float(plan.saturation)
    params.update({f'controller.{k}': v for k, v in plan.reset_variant.items() if v})
    progress = Progress(len(plan.controllers) * len(plan.tests), progress_stream)
    runs = []
    for element, gamma in plan.controllers:
        for test in plan.tests:
            name = _run_name(element, gamma, test)
            bag = out_dir / 'bags' / name
            run_params = params
            if plan.design_file and element != 'linear':
                run_params = {**params, 'controller.design_file': str(plan.design_file)}
            try:
                result = runner(element, gamma, test, plan.duration, plan.stage, bag_path=bag,
                                seed=plan.seed, fs=plan.fs,
                                noise_amplitude=plan.noise_amplitude, params=run_params)
            except KeyboardInterrupt:
                # The runner's teardown closed the bag; keep what finished, name what did not.
                mark_interrupted(bag, f'{name} was stopped by SIGINT after {len(runs)} of '
                                      f'{len(plan.controllers) * len(plan.tests)} runs')
                path = out_dir / 'results.json'
                planned = len(plan.controllers) * len(plan.tests)
                path.write_text(json.dumps({
                    'config': plan.config() | {'f_low_hz': f_low}, 'designs': design_dicts,
                    'runs': runs, 'interrupted': {
                        'run': name, 'bag': str(bag.relative_to(out_dir)), 'partial': True,
                        'finished_runs': len(runs), 'planned_runs': planned}}, indent=1))
                raise ExperimentInterrupted(path, len(runs), planned, name) from None
            runs.append({'element': element, 'gamma': gamma, 'test': test,
                         'bag': str(bag.relative_to(out_dir)),
                         'lockstep_samples': result.samples,
                         'lockstep_samples_per_s': result.samples / result.wall_s
                         if result.wall_s else None,
                         'controller_state': result.controller_state,
                         'recording_failed': getattr(result, 'recording_failed', '')})
            progress.step(f'{name} ({result.samples / max(result.wall_s, 1e-9):.0f} samples/s)')
    results = {'config': plan.config() | {'f_low_hz': f_low}, 'designs': design_dicts,
               'runs': runs}
    if identification is not None:
        results['identification'] = identification
    return analyze_run_dir(out_dir, results, designs, plant)


def _diverged(analysis) -> bool:
    """
    Check whether a run diverged: the controller said so on /diagnostics.

    A short error record alone is not divergence: the controller publishes no
    error for a faulted (stalled or non-finite) sample; those runs are kept,
    with ``missing_samples`` in the results.
    """
    for entry in analysis.diagnostics.get('entries', []):
        if entry.get('level') == 'ERROR' and 'diverged' in entry.get('message', ''):
            return True
    return False


def analyze_run_dir(out_dir: Path, results: dict, designs=None, plant=None) -> dict:
    """Fill in each run's metrics from its bag, write results.json and the report."""
    from cglp_core.sim.metrics import DEFAULT_SKIP_S, metrics
    from cglp_ros.bag import analyze_bag, read_signal
    from cglp_ros.lab.report import performance_table, write_report
    out_dir = Path(out_dir)
    from cglp_core.sim.simulate import saturated_percent
    cfg = results['config']
    fs = float(cfg['fs_hz'])
    expected = int(round(cfg['duration_s'] * fs))
    limit = cfg.get('amplifier_limit_v')
    limit = math.inf if limit is None else float(limit)
    skip = int(round(DEFAULT_SKIP_S * fs))
    signals = {}
    for run in results['runs']:
        bag = out_dir / run['bag']
        analysis = analyze_bag(bag, error_topic=topics.ERROR, fs=fs, source='error')
        signals[run['bag']] = (analysis.t, analysis.e)
        run['diverged'] = _diverged(analysis)
        run['samples'] = analysis.samples
        run['missing_samples'] = max(0, expected - analysis.samples)
        # The simulator's metric rule (skip the settling window), so runs compare with it;
        # a diverged run may be shorter than the window and has no metrics anyway.
        m = None if run['diverged'] else metrics(analysis.e, fs, DEFAULT_SKIP_S)
        run['e_rms_nm'] = m and m['e_rms_nm']
        run['e_max_nm'] = m and m['e_max_nm']
        _, u = read_signal(bag, topics.COMMAND, 'effort[0]')
        # The amplifier's limit explains runs whose error is far off the DF prediction.
        run['peak_u_v'] = float(np.max(np.abs(u))) if u.size else None
        run['saturated_pct'] = saturated_percent(u, (-limit, limit)) if u.size else None
        settled = u[skip:]
        run['saturated_after_settling_pct'] = saturated_percent(settled, (-limit, limit)) \
            if settled.size else None
        run['limit_cycle'] = bool(not run['diverged'] and settled.size and
                                  run['saturated_after_settling_pct'] > LIMIT_CYCLE_PCT)
    if plant is None:
        plant = _design_plant(out_dir, results)
    if designs is None:
        designs = _redesign(results, plant)
    if cfg.get('saturation_study'):
        _unlimited_reference(results, designs)
    (out_dir / 'results.json').write_text(json.dumps(results, indent=1))

    def load_error(run):
        t, e = signals[run['bag']]
        return t - t[0], e

    def load_command(run):
        t, u = read_signal(out_dir / run['bag'], topics.COMMAND, 'effort[0]')   # t in s
        return t - t[0] if t.size else t, u

    write_report(out_dir, results, designs, plant, load_error, fs, load_command)
    results['performance_table'] = performance_table(results)
    return results


def _unlimited_reference(results: dict, designs) -> None:
    """
    Each run's e_RMS without the amplifier limit, from the offline simulator.

    A saturation study asks what the limit costs; the same design on the same
    stage without it answers that (the simulator equals the lockstep run to
    the bit, so the difference is the limit's alone).
    """
    from cglp_core.sim.experiment import ExperimentConfig
    from cglp_ros.lab.experiments import run_experiment
    cfg = results['config']
    by_key = {(d.element, round(d.gamma, 6)): d for d in designs}
    for run in results['runs']:
        design = by_key.get((run['element'], round(float(run['gamma']), 6)))
        if design is None:
            continue
        config = ExperimentConfig(run['test'], duration=cfg['duration_s'], fs=cfg['fs_hz'],
                                  seed=cfg['seed'], stage=cfg['stage'], saturation=math.inf,
                                  noise_amplitude=cfg['noise_amplitude_um'] * 1e-6,
                                  **{k: cfg.get(k, 0.0) for k in ('reset_band',
                                     'reset_min_interval', 'reset_filter_hz')})
        res = run_experiment(design, config)
        run['unlimited_e_rms_nm'] = None if res.diverged else float(res.e_rms_nm)


def _design_plant(out_dir: Path, results: dict):
    """Return the plant the designs were made on: the identified FRF's CSV, else the model."""
    ident = results.get('identification')
    if ident:
        from cglp_core.model.frf_data import FRFData
        return FRFData.from_csv(Path(out_dir) / ident['csv'])
    from cglp_core.model.plant import stage_model
    return stage_model()


def _redesign(results: dict, plant=None):
    """Rebuild the Design objects behind ``results['designs']`` (for plots on ``--from``)."""
    from cglp_core.design import reference_design
    cfg = results['config']
    ref = reference_design(scale_a=cfg.get('ref_scale', 2.9), plant=plant)
    rule = cfg.get('scale_rule', 'paper')
    return [ref if d['element'] == 'linear'
            else _design_file_or_sweep(cfg.get('design_file'), d['element'], d['gamma'], ref,
                                       plant, rule)
            for d in results['designs']]


def load_results(run_dir: Path) -> dict:
    path = Path(run_dir) / 'results.json'
    if not path.is_file():
        raise ParameterError(f'--from: {run_dir} has no results.json '
                             '(not a cglp experiment directory)')
    results = json.loads(path.read_text())
    results.pop('performance_table', None)
    return results
