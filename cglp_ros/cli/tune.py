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
``cglp tune ELEMENT``: search gamma, the CgLp corners, beta and the scale rule.

The search, the cost and the constraints are :mod:`cglp_ros.lab.tune`'s.  This
command checks the flags, runs the optuna study with a progress line per
trial (and the best so far), re-evaluates the best design on held-out noise
seeds and on the other stage preset, writes everything into ``--out`` and
finally runs the best design over ROS in lockstep through the main job's path
(:func:`cglp_ros.bringup.run_lockstep` with the controller parameter
``design_file``), checking it against the offline simulation.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
from pathlib import Path
import sys

from cglp_ros.cli.errors import CliError


def register(sub) -> None:
    from cglp_core.design import GOALS, SCALE_RULES, SWEEP_ELEMENTS
    from cglp_ros.cli.common import add_plant_frf_arguments, add_saturation_argument, output_dir
    p = sub.add_parser('tune', help='tune a reset PID automatically (optuna TPE on the '
                                    'offline experiments)')
    p.add_argument('element', choices=SWEEP_ELEMENTS, metavar='ELEMENT',
                   help=' | '.join(SWEEP_ELEMENTS))
    p.add_argument('--goal', choices=GOALS, default=GOALS[0],
                   help='design procedure: tracking = the reference crossover; bandwidth = '
                        'crossover solved from G_pre (default tracking)')
    p.add_argument('--weights', nargs=2, type=float, default=(1.0, 1.0),
                   metavar=('TRACKING', 'PRECISION'),
                   help='cost = w_t tracking/linear + w_p precision/linear (default 1 1)')
    p.add_argument('--trials', type=int, default=100,
                   help='trials of the study in total; a resumed study runs the rest '
                        '(default 100)')
    p.add_argument('--workers', type=int, default=1,
                   help='threads evaluating trials in parallel (default 1)')
    p.add_argument('--batch', type=int, default=4,
                   help='trials asked per round; the result depends on --seed and --batch, '
                        'not on --workers (default 4)')
    p.add_argument('--seed', type=int, default=0, help='seed of the TPE sampler (default 0)')
    p.add_argument('--stage', choices=('nominal', 'spyder'), default='spyder',
                   help='emulator preset of the experiments (default spyder)')
    add_plant_frf_arguments(p)
    add_saturation_argument(p)
    p.add_argument('--duration', type=float, default=2.0,
                   help='seconds per experiment (default 2)')
    p.add_argument('--noise-seeds', type=int, default=3,
                   help='precision-test noise seeds averaged per trial (seeds 0..N-1, '
                        'default 3)')
    p.add_argument('--heldout-seeds', type=int, default=5,
                   help='held-out seeds of the re-evaluation (1000..1000+N-1, default 5)')
    space = p.add_argument_group('search space')
    space.add_argument('--gamma-range', nargs=2, type=float, default=None,
                       metavar=('LO', 'HI'), help='gamma, within [0, 1] (default 0 1)')
    space.add_argument('--wr-range', nargs=2, type=float, default=None,
                       metavar=('LO', 'HI'), help='wr / wc, within (0, 100] (default 0.1 3)')
    space.add_argument('--wf-range', nargs=2, type=float, default=None,
                       metavar=('LO', 'HI'), help='wf / wr, within (1, 1000] (default 3 30)')
    space.add_argument('--beta-range', nargs=2, type=float, default=None,
                       metavar=('LO', 'HI'), help='GSORE beta, within (0, 10] (default 0.3 2)')
    space.add_argument('--scale-rules', nargs='+', choices=SCALE_RULES,
                       default=list(SCALE_RULES), help='scale rules to search (default both)')
    p.add_argument('--prescreen', type=float, default=0.0, metavar='F',
                   help='skip simulating a trial whose pseudo-sensitivity prediction exceeds '
                        "F times the best design's (e.g. 1.1); 0 = off, the default: the "
                        'prediction costs about what the simulation it spares does')
    p.add_argument('--worker', type=int, default=0, metavar='K',
                   help="this process's number among processes sharing one study (default 0; "
                        'give each its own: the sampler seed is --seed + K)')
    p.add_argument('--storage', default=None, metavar='URL',
                   help='optuna storage: an RDB URL or journal:FILE (a journal file on a shared '
                        'file system) (default sqlite:///OUT/study.db; a database URL '
                        'lets several machines share the study)')
    p.add_argument('--study', default=None, metavar='NAME',
                   help='study name (default tune-ELEMENT-GOAL-STAGE)')
    p.add_argument('--out', type=output_dir, default=None,
                   help='output directory (default runs/tune-ELEMENT-<timestamp>); run the '
                        'same command with the same --out to resume')
    p.add_argument('--no-ros', action='store_true',
                   help='skip the final lockstep check over ROS')
    p.add_argument('--json', action='store_true', help='print the summary as JSON')
    p.set_defaults(func=run)


def _range(values, flag: str, lo: float, hi: float, lo_open: bool = False) -> tuple:
    a, b = values
    if not (math.isfinite(a) and math.isfinite(b)):
        raise CliError(f'{flag} must be two finite numbers, got {a:g} {b:g}')
    if not a < b:
        raise CliError(f'{flag}: [{a:g}, {b:g}] is an empty or inverted range (give LO < HI)')
    if (a <= lo if lo_open else a < lo) or b > hi:
        bound = f'{"(" if lo_open else "["}{lo:g}, {hi:g}]'
        raise CliError(f'{flag}: [{a:g}, {b:g}] must lie within {bound}')
    return a, b


def _integer(value: int, flag: str, lo: int, hi: int) -> int:
    if not lo <= value <= hi:
        raise CliError(f'{flag} must be an integer in [{lo}, {hi}], got {value}')
    return value


#: Upper limits of the integer flags: beyond them a study would run for weeks (trials at
#: about a second each), hold a thread per worker for nothing, or be a seed numpy refuses.
MAX_TRIALS = 100_000
MAX_WORKERS = 256
MAX_BATCH = 1000
MAX_SEED = 2 ** 32 - 1
MAX_NOISE_SEEDS = 100
MAX_HELDOUT_SEEDS = 1000


#: Largest --worker: more PCs than any lab has, and seed + worker stays a valid seed.
MAX_WORKER = 10_000


def config_from_args(args):
    """
    Build the :class:`~cglp_ros.lab.tune.TuneConfig` of the parsed flags.

    A bad flag raises CliError naming it.
    """
    from cglp_core.errors import CglpError
    from cglp_ros.cli.common import plant_from_args, saturation_from_args
    from cglp_ros.lab.tune import TuneConfig
    w_t, w_p = args.weights
    if not all(math.isfinite(w) and w > 0 for w in (w_t, w_p)):
        raise CliError(f'--weights: each weight must be a finite number > 0, got '
                       f'{w_t:g} {w_p:g}')
    _integer(args.trials, '--trials', 1, MAX_TRIALS)
    _integer(args.workers, '--workers', 1, MAX_WORKERS)
    _integer(args.batch, '--batch', 1, MAX_BATCH)
    _integer(args.seed, '--seed', 0, MAX_SEED)
    _integer(args.worker, '--worker', 0, MAX_WORKER)
    _integer(args.noise_seeds, '--noise-seeds', 1, MAX_NOISE_SEEDS)
    _integer(args.heldout_seeds, '--heldout-seeds', 1, MAX_HELDOUT_SEEDS)
    if not math.isfinite(args.duration) or not 0.2 < args.duration <= 600:
        raise CliError(f'--duration must lie in (0.2, 600] s, got {args.duration:g}')
    if not math.isfinite(args.prescreen) or (args.prescreen != 0 and args.prescreen < 1):
        raise CliError(f'--prescreen must be 0 (off) or a factor >= 1, got {args.prescreen:g}')
    for flag, elements in _RANGE_APPLIES.items():
        if getattr(args, flag[2:].replace('-', '_')) is not None and args.element not in elements:
            raise CliError(f'{flag} does not apply to {args.element} (only to '
                           f'{", ".join(elements)})')
    ranges = {flag: getattr(args, flag[2:].replace('-', '_')) or default
              for flag, default in DEFAULT_RANGES.items()}
    try:
        space = _space(args, ranges)
    except CglpError as exc:
        msg = str(exc)
        for name, flag in (('gamma range', '--gamma-range'), ('wr_ratio range', '--wr-range'),
                           ('wf_over_wr range', '--wf-range'), ('beta range', '--beta-range')):
            if msg.startswith(name):
                raise CliError(flag + msg[len(name):]) from None
        raise
    plant = plant_from_args(args)
    return TuneConfig(element=args.element, goal=args.goal, weights=(w_t, w_p),
                      stage=args.stage, duration=args.duration,
                      seeds=tuple(range(args.noise_seeds)),
                      heldout_seeds=tuple(range(1000, 1000 + args.heldout_seeds)),
                      space=space, prescreen=args.prescreen,
                      saturation=saturation_from_args(args), plant=plant,
                      plant_label=args.plant_frf or 'stage model')


#: The search-space flags' defaults, and the elements each applies to.
DEFAULT_RANGES = {'--gamma-range': (0.0, 1.0), '--wr-range': (0.1, 3.0),
                  '--wf-range': (3.0, 30.0), '--beta-range': (0.3, 2.0)}
_RANGE_APPLIES = {'--wr-range': ('cglp-gfore', 'cglp-gsore'),
                  '--wf-range': ('cglp-gfore', 'cglp-gsore'), '--beta-range': ('cglp-gsore',)}


def _space(args, ranges):
    from cglp_ros.lab.tune import SearchSpace
    return SearchSpace(
        gamma=_range(ranges['--gamma-range'], '--gamma-range', 0.0, 1.0),
        wr_ratio=_range(ranges['--wr-range'], '--wr-range', 0.0, 100.0, lo_open=True),
        wf_over_wr=_range(ranges['--wf-range'], '--wf-range', 1.0, 1000.0, lo_open=True),
        beta=_range(ranges['--beta-range'], '--beta-range', 0.0, 10.0, lo_open=True),
        scale_rules=tuple(args.scale_rules))


def _storage_url(args, out: Path) -> str:
    if args.storage is None:
        return f'sqlite:///{(out / "study.db").resolve()}'
    from cglp_ros.lab.tune import JOURNAL_PREFIX
    if args.storage.startswith(JOURNAL_PREFIX):
        if args.storage == JOURNAL_PREFIX:
            raise CliError('--storage journal: needs a file, e.g. journal:/shared/study.log')
        return args.storage
    if '://' not in args.storage:
        raise CliError(f'--storage {args.storage}: not a database URL nor journal:FILE (e.g. '
                       'sqlite:///study.db or postgresql://host/db)')
    return args.storage


def _progress_line(stream):
    def report(ev, best, done, total):
        params = ' '.join(f'{k}={v:.3g}' if isinstance(v, float) else f'{k}={v}'
                          for k, v in ev.params.items())
        score = f'cost {ev.cost:.4f}' if math.isfinite(ev.cost) else ev.reason
        best_text = (f'best {best.cost:.4f} (#{best.number})' if best is not None
                     else 'no feasible design yet')
        print(f'[{done}/{total}] #{ev.number} {params}: {ev.verdict}; {score} | {best_text}',
              file=stream, flush=True)
    return report


def lockstep_check(design_path: Path, config, seed: int) -> dict:
    """
    Both tests of the design file over ROS in lockstep against the offline simulation.

    Returns ``{test: {'samples', 'max_abs_diff_m', 'identical', 'controller_state',
    'e_rms_nm'}}``.
    """
    from cglp_core.design_file import load_design_file
    from cglp_ros.bringup import quiet_node_logs, run_lockstep
    from cglp_ros.lab.experiments import run_experiment
    import numpy as np
    design = load_design_file(design_path)
    quiet_node_logs()
    params = {'controller.design_file': str(design_path)}
    if config.saturation is not None:
        params['stage_sim.saturation'] = float(config.saturation)
    out = {}
    from cglp_core.sim.experiment import TESTS
    for test in TESTS:
        offline = run_experiment(design, config.experiment(test, seed))
        ros = run_lockstep(design.element, design.gamma, test, config.duration, config.stage,
                           params=params, seed=seed)
        n = min(ros.samples, offline.samples)
        diff = float(np.max(np.abs(ros.e[:n] - offline.e[:n]))) if n else math.inf
        out[test] = {'samples': int(ros.samples), 'offline_samples': int(offline.samples),
                     'max_abs_diff_m': diff,
                     'identical': bool(ros.samples == offline.samples and diff == 0.0
                                       and np.array_equal(ros.u[:n], offline.u[:n])),
                     'controller_state': ros.controller_state,
                     'e_rms_nm': None if offline.diverged else float(offline.e_rms_nm)}
    return out


def run(args) -> int:
    from cglp_core.errors import ParameterError
    from cglp_ros.lab import tune as T
    config = config_from_args(args)
    out = args.out or Path('runs') / f'tune-{args.element}-' \
        f'{_dt.datetime.now().strftime("%Y%m%d-%H%M%S")}'
    out.mkdir(parents=True, exist_ok=True)
    storage = _storage_url(args, out)
    study_name = args.study or f'tune-{config.element}-{config.goal}-{config.stage}'
    from cglp_core.errors import CglpError
    from cglp_ros.cli.common import with_flag_names
    try:
        # the linear reference normalises every cost: refused (one line) before the study
        evaluator = T.Evaluator(config)
    except CglpError as exc:
        raise with_flag_names(exc, {'saturation': '--saturation'}) from None
    try:
        T.open_study(storage, study_name, config, args.seed, args.worker)
    except ParameterError as exc:
        msg = str(exc)
        raise CliError(f'--{msg}' if msg.startswith('storage ') else msg) from None
    log = sys.stderr
    print(f'cglp tune: {config.element}, goal {config.goal}, {config.stage} stage, '
          f'{args.trials} trials (batch {args.batch}, {args.workers} workers, seed {args.seed}) '
          f'-> {out}; study {study_name!r} in {storage}', file=log, flush=True)
    said = []                     # the first Ctrl-C's line was printed
    try:
        return _run_and_report(args, config, evaluator, storage, study_name, out, log, said)
    except KeyboardInterrupt:
        # a second Ctrl-C (or the first one between two trials): every trial told so far
        # is in the study's storage already; only the summary is missing
        print(f'cglp tune: interrupted{" again" if said else ""}; the trials told so far are '
              f'stored in {storage}: run the same command to resume (the summary was not '
              'written)', file=log, flush=True)
        return 130


def _run_and_report(args, config, evaluator, storage, study_name, out, log, said) -> int:
    """Run the study, then the checks and the summary (``run`` catches a second Ctrl-C)."""
    from cglp_core.errors import CglpError
    from cglp_ros.cli.common import with_flag_names
    from cglp_ros.lab import tune as T
    try:
        result = T.run_study(config, args.trials, seed=args.seed, storage=storage,
                             study_name=study_name, workers=args.workers, batch=args.batch,
                             progress=_progress_line(log), worker=args.worker)
    except CglpError as exc:
        raise with_flag_names(exc, {'saturation': '--saturation'}) from None
    if result.interrupted:
        print(f'cglp tune: interrupted; {len(result.evaluations)} trials are stored in '
              f'{storage}: run the same command to resume', file=log, flush=True)
        said.append(True)
        if result.interrupted_again:          # held while the first one's trials were told
            raise KeyboardInterrupt
    print('cglp tune: the gamma sweep, held-out seeds and the other stage ...', file=log,
          flush=True)
    sweep = T.sweep_evaluations(evaluator)
    best_sweep = T.sweep_best(sweep)
    checks = {}
    if result.best is not None:
        checks['tuning seeds'] = {'tuned': result.best, 'sweep': best_sweep}
        for label, stage, seeds in (('held-out seeds', config.stage, config.heldout_seeds),
                                    (f'{config.other_stage} stage, held-out seeds',
                                     config.other_stage, config.heldout_seeds)):
            checks[label] = {
                'tuned': T.reevaluate(config, result.best.params, stage, seeds),
                'sweep': None if best_sweep is None else
                T.reevaluate(config, best_sweep.params, stage, seeds)}
    summary = T.write_outputs(out, config, result, sweep, checks)
    if result.best is not None and not args.no_ros and not result.interrupted:
        print('cglp tune: lockstep check over ROS ...', file=log, flush=True)
        summary['lockstep'] = lockstep_check(Path(summary['files']['design']), config,
                                             config.seeds[0])
        (out / 'summary.json').write_text(json.dumps(summary, indent=2, default=float) + '\n')
    if args.json:
        print(json.dumps(summary, default=float))
    else:
        _print_summary(summary, out)
    return 130 if result.interrupted else 0


def _print_summary(summary: dict, out: Path) -> None:
    best = summary['best']
    counts = ', '.join(f'{k} {v}' for k, v in summary['verdicts'].items() if v)
    print(f'{summary["trials"]} trials: {counts}')
    if best is None:
        print('no feasible design: every trial violated a constraint (see trials.md)')
    else:
        print(f'best: trial #{best["number"]} cost {best["cost"]:.4f} '
              f'(tracking {best["tracking_ratio"]:.4f}, precision {best["precision_ratio"]:.4f}'
              f' of the linear PID), {best.get("stability_test") or "stability"} '
              f'{best["stability"]}')
    print()
    print((out / 'comparison.md').read_text().rstrip())
    ps = summary['prescreen']
    print()
    print(f'pre-screen: {ps["skipped"]} of {ps["screened"]} screened trials not simulated '
          f'({ps["runs_avoided"]} runs avoided); net {ps["net_seconds_saved"]:+.1f} s '
          f'({100 * ps["saved_fraction"]:+.0f} % of the evaluation time)')
    for test, check in summary.get('lockstep', {}).items():
        same = 'identical to' if check['identical'] else \
            f'max |e| difference {check["max_abs_diff_m"]:.3g} m from'
        print(f'lockstep over ROS, {test}: {check["samples"]} samples, {same} the offline '
              f'simulation; controller {check["controller_state"]}')
    print()
    for key in ('design', 'comparison', 'pareto_plot', 'pareto_table', 'convergence_plot',
                'trials_table'):
        if key in summary['files']:
            print(f'{key}: {summary["files"][key]}')
