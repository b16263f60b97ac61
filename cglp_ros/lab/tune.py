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
Automatic tuning of a reset PID: search corners, gamma, beta and the scale rule.

The seed fixes ``wr = wc``, ``wf = 10 wc`` and ``beta = 1`` and sweeps only
gamma.  This module searches the whole space with optuna's TPE sampler and
scores each point with the same offline experiments the report shows, on the
stage emulator -- hence it sits in the lab layer, above :mod:`stage_sim`.

Search space (:class:`SearchSpace`)
    ``gamma`` in [0, 1], ``wr/wc`` in [0.1, 3] (log), ``wf/wr`` in [3, 30]
    (log), ``beta`` in [0.3, 2] (CgLp-GSORE only) and the scale rule
    (``paper``/``margin``).  The crossover follows the goal: fixed at the
    reference's for ``tracking``, solved from ``G_pre`` for ``bandwidth``.  The
    reset integrator has only gamma (and the rule, which changes nothing for it).

Cost (:class:`Evaluator`)
    ``w_t * e_RMS,tracking / linear + w_p * e_RMS,precision / linear``: each
    e_RMS over the tracking run and the precision runs (averaged over the
    noise seeds), divided by the linear reference PID's on the same stage and
    seeds.  So the reference costs ``w_t + w_p`` and lower is better.

Constraints, checked cheapest first; the first that fails is the trial's verdict
    ``no_design``            the procedure has no solution (e.g. no crossover
                             matches ``G_pre``);
    ``pm_below_reference``   DF phase margin below the reference's;
    ``base_unstable``        the base linear loop (gamma = 1 counterpart) is
                             unstable;
    ``diverged``             a tuning run diverged;
    ``not_robust``           the stability test cannot certify the loop (GSORE
                             typically) and a run diverged in the robustness
                             set: plant gain -/+10 %, second-mode frequency
                             -/+20 % (where the stage has one) and one extra
                             sample of delay.  The stability test is H_beta on
                             the model; on FRF data (``--plant-frf``) it is
                             theta_N (:mod:`cglp_core.analysis.theta_n`) on the
                             measured band where it applies (reset integrator,
                             CgLp-GFORE) and none for CgLp-GSORE, which then
                             always goes through the robustness set.
    A trial that passes them all is ``feasible``; only those can be best.

Pre-screen
    The pseudo-sensitivity (:mod:`cglp_core.sim.prediction`) predicts both
    ratios on the model in ~0.2 s.  Its level is biased (on the nominal stage it
    predicts ~1.7 where 1.25 is measured) but its ranking is useful, so a trial
    whose predicted cost exceeds ``prescreen`` times the *predicted* cost of the
    best measured design so far is not simulated (verdict ``prescreened``,
    optuna state PRUNED); :func:`prescreen_savings` says what that saved.  It
    is off by default: the prediction (~0.17 s, most of it the triangle's
    harmonics) costs about what the 2 s experiments it would spare cost
    (0.1 s each on the spyder stage), so on this simulator it saves nothing.

Optimiser (:func:`run_study`)
    optuna TPE seeded by ``seed``.  Trials are asked in fixed batches of
    ``batch``, evaluated in parallel on ``workers`` threads (the compiled
    loops release the GIL) and told in order, so a study is reproducible from
    its seed whatever ``workers`` is.  The study lives in optuna storage (a
    sqlite file by default), so an interrupted tuning resumes where it
    stopped.

Sharing one study (:func:`make_storage`)
    Several processes, on one PC or many, run one study when they open the
    same storage: a database URL every PC reaches (``postgresql://...``,
    ``mysql://...``; sqlite only on one PC) or ``journal:PATH``, optuna's
    journal file on a shared file system (NFS, SMB).  Each process asks its
    own trials (the storage gives every trial its own number, so none is run
    twice), evaluates them and tells them back; ``trials`` is the total of
    the study, counted in the storage before every batch, so together they
    stop at it (at most ``batch`` over when two ask at the same moment).
    Each process must have its own ``worker`` number: the sampler's seed is
    ``seed + worker``, so two processes do not draw the same random start-up
    points, and a second process with a number already running on the study
    refuses to start.  A process marks its running trials with a heartbeat
    every :data:`HEARTBEAT_S`; a RUNNING trial whose heartbeat is older than
    :data:`STALE_AFTER_S` belongs to a process that died and is failed (so it
    does not count), while the live trials of the others are left alone.
    The result lists every finished trial of the study, whichever process
    ran it, and the best is the best of all of them.  With several processes
    the trial order, and so the result, depends on their timing.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
import contextlib
import dataclasses
from dataclasses import dataclass, field
import math
from pathlib import Path
import time
from typing import Callable, Sequence

from cglp_core.design import (
    Design,
    design_more_bandwidth,
    design_same_bandwidth,
    GAMMAS,
    GOALS,
    reference_design,
    SCALE_RULES,
    SWEEP_ELEMENTS,
)
from cglp_core.errors import CglpError, ParameterError
from cglp_core.sim.experiment import ExperimentConfig, TESTS
from cglp_ros.lab.experiments import run_experiment
from cglp_ros.lab.plots import _pyplot, save_figure
import numpy as np
from stage_sim import presets

__all__ = ['SearchSpace', 'TuneConfig', 'Evaluation', 'Evaluator', 'TuneResult',
           'VERDICTS', 'TUNABLE_ELEMENTS', 'PM_TOLERANCE_DEG', 'run_study', 'open_study',
           'stored_evaluations', 'best_feasible', 'pareto_front', 'sweep_evaluations',
           'prescreen_savings', 'robustness_set', 'stage_variant', 'write_outputs',
           'make_storage', 'HEARTBEAT_S', 'STALE_AFTER_S']

#: Every reset element of the sweep can be tuned (linear has nothing to tune).
TUNABLE_ELEMENTS = SWEEP_ELEMENTS
VERDICTS = ('feasible', 'no_design', 'pm_below_reference', 'base_unstable', 'prescreened',
            'diverged', 'not_robust')
#: The DF margin of a 'margin'-rule design equals the reference's up to the root
#: finder; this much shortfall still counts as "at least the reference's".
PM_TOLERANCE_DEG = 1e-6
#: A process running trials of a study refreshes their heartbeat this often, s.
HEARTBEAT_S = 10.0
#: A RUNNING trial whose heartbeat is older than this is a dead process's, s
#: (generous against clock offsets between the PCs sharing a study).
STALE_AFTER_S = 120.0
#: optuna objective of a trial that never reached a measured cost (the sampler
#: also sees its constraint violation, so the value only has to be worse than any
#: plausible cost: the reference costs w_t + w_p).
_PENALTY_FACTOR = 10.0


def _check_range(rng, name: str, lo: float, hi: float) -> tuple[float, float]:
    """``rng`` as ``(a, b)`` with ``lo <= a < b <= hi``, else a ParameterError naming ``name``."""
    try:
        a, b = (float(v) for v in rng)
    except (TypeError, ValueError):
        raise ParameterError(f'{name} must be two numbers LO HI, got {rng!r}') from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ParameterError(f'{name} must be finite, got [{a:g}, {b:g}]')
    if not a < b:
        raise ParameterError(f'{name}: [{a:g}, {b:g}] is an empty or inverted range '
                             '(give LO < HI)')
    if a < lo or b > hi:
        raise ParameterError(f'{name}: [{a:g}, {b:g}] must lie within [{lo:g}, {hi:g}]')
    return a, b


@dataclass(frozen=True)
class SearchSpace:
    """
    Where the tuner looks.  Ranges are ``(lo, hi)`` with ``lo < hi``.

    Attributes
    ----------
    gamma : (float, float)
        Reset value, within [0, 1].
    wr_ratio : (float, float)
        CgLp corner ``wr / wc``, within (0, 100]; sampled on a log scale.
    wf_over_wr : (float, float)
        CgLp lead pole over its corner, ``wf / wr``, within (1, 1000]; log scale.
        (``wf_ratio = wr_ratio * wf_over_wr``, so ``wf > wr`` always holds.)
    beta : (float, float)
        CgLp-GSORE damping, within (0, 10].
    scale_rules : tuple of str
        Lead-lag scale rules to choose from (:data:`cglp_core.design.SCALE_RULES`).

    """

    gamma: tuple = (0.0, 1.0)
    wr_ratio: tuple = (0.1, 3.0)
    wf_over_wr: tuple = (3.0, 30.0)
    beta: tuple = (0.3, 2.0)
    scale_rules: tuple = SCALE_RULES

    def __post_init__(self):
        set_ = lambda name, v: object.__setattr__(self, name, v)  # noqa: E731 (frozen)
        set_('gamma', _check_range(self.gamma, 'gamma range', 0.0, 1.0))
        set_('wr_ratio', _check_range(self.wr_ratio, 'wr_ratio range', 1e-9, 100.0))
        set_('wf_over_wr', _check_range(self.wf_over_wr, 'wf_over_wr range', 1.0 + 1e-9,
                                        1000.0))
        set_('beta', _check_range(self.beta, 'beta range', 1e-9, 10.0))
        rules = tuple(dict.fromkeys(self.scale_rules))
        if not rules or any(r not in SCALE_RULES for r in rules):
            raise ParameterError(f'scale_rules must be a non-empty subset of '
                                 f'{", ".join(SCALE_RULES)}, got {self.scale_rules!r}')
        set_('scale_rules', rules)

    def suggest(self, trial, element: str) -> dict:
        """Sample one point for ``element`` with an optuna trial (define-by-run)."""
        params = {'gamma': trial.suggest_float('gamma', *self.gamma)}
        if element.startswith('cglp'):
            params['wr_ratio'] = trial.suggest_float('wr_ratio', *self.wr_ratio, log=True)
            params['wf_over_wr'] = trial.suggest_float('wf_over_wr', *self.wf_over_wr, log=True)
        if element == 'cglp-gsore':
            params['beta'] = trial.suggest_float('beta', *self.beta)
        if len(self.scale_rules) > 1 and element != 'ri':
            # once wr, wf leave the seed's values the rules differ for every CgLp (the
            # gamma = 1 counterpart is no longer the reference PID); never for the RI
            params['scale_rule'] = trial.suggest_categorical('scale_rule',
                                                             list(self.scale_rules))
        else:
            params['scale_rule'] = self.scale_rules[0]
        return params

    def to_dict(self) -> dict:
        return {'gamma': list(self.gamma), 'wr_ratio': list(self.wr_ratio),
                'wf_over_wr': list(self.wf_over_wr), 'beta': list(self.beta),
                'scale_rules': list(self.scale_rules)}


@dataclass(frozen=True)
class TuneConfig:
    """
    What is tuned, on what, and how it is scored.

    Parameters
    ----------
    element : {'ri', 'cglp-gfore', 'cglp-gsore'}
    goal : {'tracking', 'bandwidth'}
        Design procedure: the reference's crossover, or its ``G_pre``.
    weights : (float, float)
        ``(w_t, w_p)`` of the cost, each > 0.
    stage : {'nominal', 'spyder'}
        Emulator preset the experiments run on.
    duration : float
        Length of each experiment, s.
    seeds : tuple of int
        Noise seeds of the precision runs during tuning.
    heldout_seeds : tuple of int
        Seeds of the re-evaluation (disjoint from ``seeds``).
    space : SearchSpace
    prescreen : float
        Skip the simulation when the predicted cost exceeds this times the
        predicted cost of the best measured design so far; 0 disables the
        pre-screen.
    saturation : float, optional
        Amplifier limit overriding the preset's (V).
    plant : LTI or FRFData, optional
        The plant the designs are made on (default the stage model); the
        experiments still run on the emulator.
    plant_label : str
        Names ``plant`` in the study settings (e.g. the FRF file).

    """

    element: str
    goal: str = 'tracking'
    weights: tuple = (1.0, 1.0)
    stage: str = 'nominal'
    duration: float = 2.0
    seeds: tuple = (0, 1, 2)
    heldout_seeds: tuple = (1000, 1001, 1002, 1003, 1004)
    space: SearchSpace = field(default_factory=SearchSpace)
    prescreen: float = 0.0
    saturation: float | None = None
    plant: object = field(default=None, compare=False, repr=False)
    plant_label: str = 'stage model'

    def __post_init__(self):
        if self.element not in TUNABLE_ELEMENTS:
            raise ParameterError(f'element must be one of {", ".join(TUNABLE_ELEMENTS)} '
                                 f'(linear has nothing to tune), got {self.element!r}')
        if self.goal not in GOALS:
            raise ParameterError(f'goal must be one of {", ".join(GOALS)}, got {self.goal!r}')
        w = tuple(float(v) for v in self.weights)
        if len(w) != 2 or not all(math.isfinite(v) and v > 0 for v in w):
            raise ParameterError(f'weights must be two finite numbers > 0 (tracking, '
                                 f'precision), got {self.weights!r}')
        object.__setattr__(self, 'weights', w)
        if self.stage not in presets.PRESETS:
            raise ParameterError(f'stage must be one of {", ".join(presets.PRESETS)}, '
                                 f'got {self.stage!r}')
        for name in ('seeds', 'heldout_seeds'):
            seeds = tuple(getattr(self, name))
            if not seeds or any(isinstance(s, bool) or int(s) != s or s < 0 for s in seeds):
                raise ParameterError(f'{name} must be a non-empty list of integers >= 0, '
                                     f'got {seeds!r}')
            object.__setattr__(self, name, tuple(int(s) for s in seeds))
        if set(self.seeds) & set(self.heldout_seeds):
            raise ParameterError('heldout_seeds must differ from the tuning seeds, both have '
                                 f'{sorted(set(self.seeds) & set(self.heldout_seeds))}')
        if not math.isfinite(self.prescreen) or (self.prescreen != 0 and self.prescreen < 1):
            raise ParameterError(f'prescreen must be 0 (off) or a factor >= 1, '
                                 f'got {self.prescreen!r}')
        # validates duration (and the settling window) once, up front
        self.experiment('tracking', 0)

    @property
    def other_stage(self) -> str:
        """Return the other emulator preset (the over-fitting check)."""
        return next(p for p in presets.PRESETS if p != self.stage)

    def experiment(self, test: str, seed: int, stage: str | None = None) -> ExperimentConfig:
        return ExperimentConfig(test=test, duration=self.duration, seed=seed,
                                stage=self.stage if stage is None else stage,
                                saturation=self.saturation)

    def settings(self) -> dict:
        """Return the settings a stored study must match to be resumed."""
        return {'element': self.element, 'goal': self.goal, 'weights': list(self.weights),
                'stage': self.stage, 'duration': self.duration, 'seeds': list(self.seeds),
                'space': self.space.to_dict(), 'saturation': self.saturation,
                'prescreen': self.prescreen, 'plant': self.plant_label}


# ----------------------------------------------------------------- robustness set

def stage_variant(preset: str, fs: float, gain: float = 1.0, **overrides):
    """
    Build the emulator of ``preset`` with its actuator gain times ``gain`` (and ``overrides``).

    :class:`stage_sim.physics.StageConfig` has no gain parameter, so the
    variant subclasses :class:`~stage_sim.physics.Stage` and scales the
    mass-normalised actuator constant ``b`` where the stage derives it
    (``_physical``): the ZOH matrices, the RK4 forces and the holding command
    then all see the same gain, as a real plant with another gain would.
    """
    from stage_sim.physics import make_stage, Stage
    if gain == 1.0:
        return make_stage(preset, fs, **overrides)

    def physical(cfg, _base=Stage._physical):
        p = dict(_base(cfg))
        p['b'] *= gain
        return p

    scaled = type(f'StageGain{gain:g}', (Stage,), {'_physical': staticmethod(physical)})
    return scaled(make_stage(preset, fs, **overrides).config)


def robustness_set(stage: str, fs: float = 10e3, saturation: float | None = None) -> list:
    """
    ``[(label, stage), ...]``: the variants a not-certified design must survive.

    Plant gain -/+10 %, second-mode frequency -/+20 % (only where the preset
    has a second mode: the nominal stage has none to move) and one extra
    sample of measurement delay.
    """
    base = dict(presets.PRESETS[stage])
    over = {} if saturation is None else {'saturation': float(saturation)}
    out = [('gain -10 %', stage_variant(stage, fs, 0.9, **over)),
           ('gain +10 %', stage_variant(stage, fs, 1.1, **over))]
    mode = float(base.get('mode_frequency', 0.0))
    if mode > 0.0:
        for factor, label in ((0.8, 'mode -20 %'), (1.2, 'mode +20 %')):
            out.append((label, stage_variant(stage, fs, mode_frequency=min(mode * factor,
                                                                           fs / 2), **over)))
    out.append(('delay +1 sample', stage_variant(stage, fs, delay=int(base.get('delay', 0)) + 1,
                                                 **over)))
    return out


# ----------------------------------------------------------------- evaluation

@dataclass
class Evaluation:
    """
    One scored point of the search space.

    Attributes
    ----------
    params : dict
        ``gamma``, ``scale_rule`` and, for CgLp, ``wr_ratio``, ``wf_over_wr``
        (GSORE: ``beta``).
    verdict : str
        One of :data:`VERDICTS`; ``feasible`` when every constraint holds.
    reason : str
        Why the verdict (empty when feasible).
    checks : dict
        Each constraint's outcome: True, False, or None when not reached.
    stability : str or None
        The verdict of the stability test (``certified``, ``not_certified``,
        ``base_unstable``, or ``not_applicable`` when no test applies: CgLp-GSORE
        on FRF data).
    stability_test : str or None
        ``'H_beta'`` (on the model) or ``'theta_N'`` (on FRF data), None before it ran.
    tracking_ratio, precision_ratio, cost : float
        Measured ratios to the linear reference and the cost (NaN if not measured).
    tracking_nm, precision_nm : float
        Measured e_RMS, nm (precision: mean over the seeds).
    predicted_cost : float
        Pseudo-sensitivity estimate of the cost (NaN if not predicted).
    design : dict or None
        ``Design.to_dict()`` plus ``wr_ratio``, ``wf_ratio``, ``goal``.
    runs : int
        Simulations run for this evaluation.
    seconds : dict
        Time spent per stage (``design``, ``predict``, ``stability``,
        ``simulate``, ``robustness``), for the pre-screen report.

    """

    params: dict
    verdict: str = 'feasible'
    reason: str = ''
    checks: dict = field(default_factory=dict)
    stability: str | None = None
    stability_test: str | None = None
    tracking_ratio: float = math.nan
    precision_ratio: float = math.nan
    cost: float = math.nan
    tracking_nm: float = math.nan
    precision_nm: float = math.nan
    predicted_cost: float = math.nan
    design: dict | None = None
    runs: int = 0
    seconds: dict = field(default_factory=dict)
    number: int | None = None

    @property
    def feasible(self) -> bool:
        return self.verdict == 'feasible'

    def to_attrs(self) -> dict:
        """JSON-safe dict (optuna user attributes, the trials table)."""
        out = dataclasses.asdict(self)
        out.pop('number')
        for k, v in out.items():
            if isinstance(v, float) and not math.isfinite(v):
                out[k] = None
        return out

    @classmethod
    def from_attrs(cls, attrs: dict, number: int | None = None) -> 'Evaluation':
        kw = {f.name: attrs[f.name] for f in dataclasses.fields(cls)
              if f.name in attrs and f.name != 'number'}
        for name in ('tracking_ratio', 'precision_ratio', 'cost', 'tracking_nm',
                     'precision_nm', 'predicted_cost'):
            if kw.get(name) is None:
                kw[name] = math.nan
        return cls(number=number, **kw)


def design_for(element: str, params: dict, goal: str, reference: Design, plant=None) -> Design:
    """Design ``element`` at a search point (raises DesignError/ParameterError)."""
    procedure = design_same_bandwidth if goal == 'tracking' else design_more_bandwidth
    wr = float(params.get('wr_ratio', 1.0))
    wf = wr * float(params.get('wf_over_wr', 10.0))
    return procedure(element, float(params['gamma']), reference, plant,
                     beta=float(params.get('beta', 1.0)), wr_ratio=wr, wf_ratio=wf,
                     scale_rule=params.get('scale_rule', 'paper'))


class Evaluator:
    """
    Scores search points for one :class:`TuneConfig` (thread-safe, deterministic).

    Builds the reference design and measures it once: the linear PID's
    tracking and precision e_RMS on the configured stage are the cost's
    denominators.

    Parameters
    ----------
    config : TuneConfig
    stage : str, optional
        Run the experiments on this preset instead of ``config.stage``.
    seeds : sequence of int, optional
        Precision seeds instead of ``config.seeds``.

    """

    def __init__(self, config: TuneConfig, stage: str | None = None,
                 seeds: Sequence[int] | None = None):
        self.config = config
        self.stage = config.stage if stage is None else stage
        self.seeds = tuple(config.seeds if seeds is None else seeds)
        self.plant = config.plant
        self.reference = reference_design(plant=self.plant)
        self._analysis_plant = self._lti_plant()
        self._trajectory = None
        ref_track, ref_prec = self._measure(self.reference)
        if ref_track[0] is None or ref_prec[0] is None:
            raise ParameterError(f'the linear reference diverges on the {self.stage} stage: '
                                 'no cost can be normalised by it')
        if not (ref_track[0] > 0 and ref_prec[0] > 0):
            # e.g. saturation 1e-308 V: the stage never moves and the noise never shows
            raise ParameterError(
                f'saturation: the linear reference has e_RMS {ref_track[0]:g} nm (tracking), '
                f'{ref_prec[0]:g} nm (precision) on the {self.stage} stage with an amplifier '
                f'limit of {config.saturation!r} V: no cost can be normalised by 0')
        self.linear_tracking_nm, self.linear_precision_nm = ref_track[0], ref_prec[0]

    def _lti_plant(self):
        """Get the plant as an LTI model for H_beta, or None for FRF data (no state space)."""
        if self.plant is None:
            from cglp_core.model.plant import stage_model
            return stage_model()
        return None if hasattr(self.plant, 'freq_hz') or hasattr(self.plant, 'w') else self.plant

    def _measure(self, design, emulator=None, seeds=None):
        """
        ``((tracking_nm, runs), (precision_nm, runs))``; nm is None if a run diverged.

        ``emulator`` replaces the stage of ``self.stage`` (a robustness variant).
        """
        cfg = self.config
        track = run_experiment(design, cfg.experiment('tracking', 0, self.stage),
                               plant=emulator)
        t_nm = None if track.diverged else float(track.e_rms_nm)
        values = []
        for seed in (self.seeds if seeds is None else seeds):
            res = run_experiment(design, cfg.experiment('precision', seed, self.stage),
                                 plant=emulator)
            if res.diverged:
                return (t_nm, 1), (None, len(values) + 1)
            values.append(float(res.e_rms_nm))
        return (t_nm, 1), (float(np.mean(values)), len(values))

    def predicted_cost(self, design) -> float:
        """Pseudo-sensitivity estimate of the cost on the model (NaN where it cannot say)."""
        from cglp_core.sim.prediction import precision_prediction, tracking_prediction
        from cglp_core.sim.trajectory import triangle
        cfg = self.config
        try:
            if self._trajectory is None:
                exp = cfg.experiment('tracking', 0)
                self._trajectory = triangle(exp.amplitude_pp, period=exp.period, fs=exp.fs)
            tr = tracking_prediction(design, self._trajectory, self.reference,
                                     plant=self._analysis_plant)['e_rms_ratio']
            # a coarser grid than the report's: the ratio moves by < 1e-4 (checked on
            # the sweep) and it is 3x cheaper
            pr = precision_prediction(design, plant=self._analysis_plant,
                                      reference=self.reference, points=100,
                                      n_harmonics=8)['e_rms_ratio']
        except (CglpError, ValueError):
            return math.nan
        return cfg.weights[0] * tr + cfg.weights[1] * pr

    def evaluate(self, params: dict, best_predicted: float = math.nan,
                 prescreen: bool = True, measure_violations: bool = False) -> Evaluation:
        """
        Score ``params``.

        ``best_predicted`` is the predicted cost of the best feasible design so
        far; it arms the pre-screen (NaN: every trial is simulated).  A trial
        stops at its first violated constraint unless ``measure_violations``
        (the seed's sweep designs are measured whatever their verdict).
        """
        from cglp_core.analysis.pseudo_sensitivity import base_loop_is_stable
        from cglp_core.analysis.stability import h_beta_test
        cfg = self.config
        ev = Evaluation(params=dict(params))
        checks = ev.checks
        clock = time.perf_counter
        t0 = clock()
        try:
            design = design_for(cfg.element, params, cfg.goal, self.reference, self.plant)
        except (CglpError, ValueError) as exc:
            ev.verdict, ev.reason = 'no_design', ' '.join(str(exc).split())
            checks['design'] = False
            ev.seconds['design'] = clock() - t0
            return ev
        checks['design'] = True
        ev.design = {**design.to_dict(), 'wr_ratio': design.wr_ratio,
                     'wf_ratio': design.wf_ratio, 'goal': design.goal}
        ev.seconds['design'] = clock() - t0

        def violated(verdict: str, reason: str) -> bool:
            """Record the first violation; True when the evaluation stops here."""
            if ev.verdict == 'feasible':
                ev.verdict, ev.reason = verdict, reason
            return not measure_violations

        pm_ok = math.isfinite(design.pm_deg) and \
            design.pm_deg >= self.reference.pm_deg - PM_TOLERANCE_DEG
        checks['pm'] = bool(pm_ok)
        if not pm_ok and violated('pm_below_reference',
                                  f'DF phase margin {design.pm_deg:.2f} deg < the '
                                  f"reference's {self.reference.pm_deg:.2f} deg"):
            return ev
        base_ok = base_loop_is_stable(design.controller, self.plant if self.plant is not None
                                      else self._analysis_plant)
        checks['base_stable'] = bool(base_ok)
        if not base_ok and violated('base_unstable', 'the base linear loop is unstable'):
            return ev

        if prescreen and cfg.prescreen and ev.verdict == 'feasible':
            t0 = clock()
            ev.predicted_cost = self.predicted_cost(design)
            ev.seconds['predict'] = clock() - t0
            # The prediction ranks designs better than it sizes them (it assumes
            # superposition and the model plant), so a trial is judged against the
            # *prediction* of the best measured design, not against its measured cost.
            limit = cfg.prescreen * best_predicted
            if math.isfinite(ev.predicted_cost) and math.isfinite(limit) \
                    and ev.predicted_cost > limit:
                ev.verdict = 'prescreened'
                ev.reason = (f'predicted cost {ev.predicted_cost:.3f} > {cfg.prescreen:g} x '
                             f"{best_predicted:.3f}, the best design's: not simulated")
                return ev

        t0 = clock()
        if self._analysis_plant is None:
            # FRF data: no state space for H_beta, but theta_N needs FRFs only
            from cglp_core.analysis.theta_n import theta_n_test
            ev.stability = theta_n_test(design.controller, self.plant).verdict
            ev.stability_test = 'theta_N'
            checks['theta_n'] = ev.stability == 'certified'
        else:
            ev.stability = h_beta_test(design.controller, self._analysis_plant).verdict
            ev.stability_test = 'H_beta'
            checks['h_beta'] = ev.stability == 'certified'
        ev.seconds['stability'] = clock() - t0

        t0 = clock()
        (t_nm, n_t), (p_nm, n_p) = self._measure(design)
        ev.runs += n_t + n_p
        ev.seconds['simulate'] = clock() - t0
        checks['no_divergence'] = t_nm is not None and p_nm is not None
        if t_nm is not None:
            ev.tracking_nm = t_nm
            ev.tracking_ratio = t_nm / self.linear_tracking_nm
        if p_nm is not None:
            ev.precision_nm = p_nm
            ev.precision_ratio = p_nm / self.linear_precision_nm
        if not checks['no_divergence']:
            test = 'tracking' if t_nm is None else 'precision'
            violated('diverged', f'the {test} run diverged on the {self.stage} stage')
            return ev
        ev.cost = cfg.weights[0] * ev.tracking_ratio + cfg.weights[1] * ev.precision_ratio

        if ev.stability != 'certified':
            t0 = clock()
            failed = self._robustness_failure(design, ev)
            ev.seconds['robustness'] = clock() - t0
            checks['robust'] = failed is None
            if failed is not None:
                violated('not_robust', f'{ev.stability_test or "stability test"} '
                         f'{ev.stability}; diverged with {failed}')
        return ev

    def _robustness_failure(self, design, ev: Evaluation) -> str | None:
        """
        Find the first robustness variant (and test) under which ``design`` diverges.

        None when it diverges under none.
        """
        cfg = self.config
        for label, stage in robustness_set(self.stage, saturation=cfg.saturation):
            for test in TESTS:
                res = run_experiment(design, cfg.experiment(test, self.seeds[0], self.stage),
                                     plant=stage)
                ev.runs += 1
                if res.diverged:
                    return f'{label} ({test})'
        return None


# ----------------------------------------------------------------- the study

def _import_optuna():
    try:
        import optuna
    except ModuleNotFoundError:
        raise ParameterError("tuning needs optuna: pip install optuna (or the package's "
                             "'tune' extra)") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def _constraints(trial) -> list:
    return list(trial.user_attrs.get('violation', [1.0]))


#: Prefix of a journal-file storage: ``journal:PATH``.
JOURNAL_PREFIX = 'journal:'


def make_storage(storage: str):
    """
    Open optuna storage: ``journal:PATH`` (a journal file) or an RDB URL.

    Raises
    ------
    ParameterError
        It cannot be opened (the message starts with ``storage``).

    """
    optuna = _import_optuna()
    try:
        if storage.startswith(JOURNAL_PREFIX):
            from optuna.storages.journal import JournalFileBackend, JournalFileOpenLock
            path = storage[len(JOURNAL_PREFIX):]
            if not path:
                raise ValueError('no file after journal:')
            # the open(O_EXCL) lock works on network file systems, the symlink one not always
            return optuna.storages.JournalStorage(
                JournalFileBackend(path, lock_obj=JournalFileOpenLock(path)))
        return optuna.storages.RDBStorage(storage)
    except Exception as exc:  # noqa: BLE001 - drivers raise anything; say which URL and why
        reason = ' '.join(str(exc).split()) or type(exc).__name__
        raise ParameterError(f'storage {storage}: cannot open it ({reason[:200]})') from None


def open_study(storage: str, study_name: str, config: TuneConfig, seed: int, worker: int = 0):
    """
    Create or load the optuna study; refuse to resume one made with other settings.

    ``storage`` is what :func:`make_storage` opens; ``worker`` (>= 0) offsets the
    sampler's seed for a process sharing the study with others.

    Raises
    ------
    ParameterError
        The storage cannot be opened (message starts with ``storage``), or the
        stored study was made with other settings.

    """
    optuna = _import_optuna()
    import warnings
    rdb = make_storage(storage)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', optuna.exceptions.ExperimentalWarning)
        # optuna >= 5 reads the constraints a trial sets; older ones need constraints_func
        legacy = {} if hasattr(optuna.trial.Trial, 'set_constraint') else \
            {'constraints_func': _constraints}
        sampler = optuna.samplers.TPESampler(seed=(seed + worker) % 2 ** 32, multivariate=True,
                                             group=True,
                                             constant_liar=True, **legacy)
    study = optuna.create_study(storage=rdb, study_name=study_name, sampler=sampler,
                                direction='minimize', load_if_exists=True)
    settings = {**config.settings(), 'seed': seed}
    stored = study.user_attrs.get('settings')
    if stored is None:
        study.set_user_attr('settings', settings)
    elif stored != _jsonable(settings):
        diff = sorted(k for k in settings if stored.get(k) != _jsonable(settings)[k])
        raise ParameterError(f'study {study_name!r} in {storage} was made with other settings '
                             f'({", ".join(diff)}); give another --out or --storage to start '
                             'a new one')
    return study


def _jsonable(value):
    import json
    return json.loads(json.dumps(value))


def stored_evaluations(study) -> list[Evaluation]:
    """Collect the evaluations of every finished trial, in trial order."""
    out = []
    for t in study.get_trials(deepcopy=False):
        if t.state.name in ('COMPLETE', 'PRUNED') and 'verdict' in t.user_attrs:
            out.append(Evaluation.from_attrs(t.user_attrs, t.number))
    return out


def best_feasible(evaluations) -> Evaluation | None:
    """Return the lowest-cost *feasible* evaluation (never a constraint violation), or None."""
    feasible = [e for e in evaluations if e.feasible and math.isfinite(e.cost)]
    return min(feasible, key=lambda e: (e.cost, e.number if e.number is not None else 0),
               default=None)


def _tell(study, trial, ev: Evaluation, config: TuneConfig) -> None:
    optuna = _import_optuna()
    violation = 0.0 if ev.verdict in ('feasible', 'prescreened') else 1.0
    if ev.verdict == 'pm_below_reference' and ev.design is not None:
        # graded, so the sampler learns which way the margin recovers
        violation = max(1e-3, float(ev.design['target_pm_deg'] - ev.design['pm_deg']))
    if hasattr(trial, 'set_constraint'):
        trial.set_constraint('violation', violation)
    trial.set_user_attr('violation', [violation])
    for k, v in ev.to_attrs().items():
        trial.set_user_attr(k, v)
    if ev.verdict == 'prescreened':
        study.tell(trial, state=optuna.trial.TrialState.PRUNED)
        return
    value = ev.cost if math.isfinite(ev.cost) else _PENALTY_FACTOR * sum(config.weights)
    study.tell(trial, value)


@dataclass
class TuneResult:
    """What :func:`run_study` leaves: every evaluation and the best feasible one."""

    study_name: str
    storage: str
    evaluations: list
    best: Evaluation | None
    new_trials: int
    interrupted: bool = False
    #: A second Ctrl-C came while the first one's trials were being told.
    interrupted_again: bool = False


class _HeldInterrupts:
    """
    Hold Ctrl-C while the study's storage is written; deliver it while trials evaluate.

    A KeyboardInterrupt raised inside a database call surfaces as the
    storage's own error (sqlite's "database is locked": the heartbeat thread
    holds the write lock), a traceback instead of a stored study.  So SIGINT
    only raises inside :meth:`deliverable` (the wait for the evaluations);
    elsewhere it is noted and raised by the next :meth:`check`.  Only in the
    main thread, and only over Python's default handler.
    """

    def __init__(self):
        self.pending = 0              # Ctrl-Cs noted and not yet raised
        self._now = False
        self._old = None

    def __enter__(self):
        import signal
        import threading
        if (threading.current_thread() is threading.main_thread()
                and signal.getsignal(signal.SIGINT) is signal.default_int_handler):
            self._old = signal.signal(signal.SIGINT, self._on_sigint)
        return self

    def __exit__(self, *exc):
        import signal
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
        return False

    def _on_sigint(self, signum, frame):
        if self._now:
            raise KeyboardInterrupt
        self.pending += 1

    def check(self) -> None:
        """Raise a noted Ctrl-C now (between storage calls)."""
        if self.pending:
            self.pending -= 1
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def deliverable(self):
        """Let Ctrl-C raise at once inside this context (no storage call may be in it)."""
        self.check()
        self._now = True
        try:
            yield
        finally:
            self._now = False


def _finished(study) -> int:
    """Trials of the study that count: finished (COMPLETE or PRUNED) with an evaluation."""
    return sum(1 for t in study.get_trials(deepcopy=False)
               if t.state.name in ('COMPLETE', 'PRUNED') and 'verdict' in t.user_attrs)


def _running(study) -> list:
    optuna = _import_optuna()
    return study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,))


class _Heartbeat:
    """Refresh the ``heartbeat`` user attribute of this process's running trials."""

    def __init__(self, study, interval: float):
        import threading
        self.study, self.interval = study, interval
        self.trials = []
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name='tune-heartbeat', daemon=True)
        self.thread.start()

    def beat(self, trials) -> None:
        with self.lock:
            self.trials = list(trials)
            for t in self.trials:
                t.set_user_attr('heartbeat', time.time())

    def _run(self) -> None:
        while not self.stop.wait(self.interval):
            with self.lock:
                for t in self.trials:
                    try:
                        t.set_user_attr('heartbeat', time.time())
                    except Exception:  # noqa: BLE001 - told meanwhile: nothing to keep alive
                        pass

    def close(self) -> None:
        self.stop.set()
        self.thread.join()


def _fail_stale(study, token: str, worker: int, stale_after: float) -> None:
    """
    Fail the RUNNING trials of dead processes; refuse a live one with the same ``worker``.

    A trial's heartbeat older than ``stale_after`` seconds marks a dead
    process; a trial without one yet (just asked) counts from its start.
    """
    optuna = _import_optuna()
    now = time.time()
    for t in _running(study):
        beat = t.user_attrs.get('heartbeat')
        if beat is None:
            start = t.datetime_start
            beat = start.timestamp() if start is not None else now
        if now - float(beat) > stale_after:
            try:
                study.tell(t.number, state=optuna.trial.TrialState.FAIL)
            except (ValueError, RuntimeError):
                pass                    # told by its process a moment ago
        elif t.user_attrs.get('worker') == worker and t.user_attrs.get('token') != token:
            raise ParameterError(f'worker {worker} is already running on study '
                                 f'{study.study_name!r} (trial #{t.number}, '
                                 f'{t.user_attrs.get("token")}): give each process sharing '
                                 'a study its own worker number')


def run_study(config: TuneConfig, trials: int, seed: int = 0, storage: str | None = None,
              study_name: str | None = None, workers: int = 1, batch: int = 4,
              progress: Callable[[Evaluation, Evaluation | None, int, int], None] | None = None,
              evaluator: Evaluator | None = None, worker: int = 0,
              heartbeat_s: float = HEARTBEAT_S, stale_after_s: float = STALE_AFTER_S
              ) -> TuneResult:
    """
    Run (or resume, or join) the study until it holds ``trials`` finished trials.

    Parameters
    ----------
    config : TuneConfig
        What is tuned, on what, and how it is scored.
    trials : int
        Total trials of the study (>= 1), counted in the storage: a resumed
        study runs only the rest, and processes sharing it stop together.
    seed : int
        Seed of the TPE sampler.
    storage : str, optional
        optuna RDB URL or ``journal:PATH`` (:func:`make_storage`; default an
        in-memory sqlite database).
    study_name : str, optional
        Default ``tune-<element>-<goal>-<stage>``.
    workers : int
        Threads evaluating a batch.
    batch : int
        Trials asked before any is told; fixed so the result does not depend on ``workers``.
    progress : callable, optional
        ``progress(evaluation, best, done, trials)`` after each trial.
    evaluator : Evaluator, optional
        Scores the trials; default ``Evaluator(config)``.
    worker : int
        This process's number among those sharing the study (>= 0; the
        sampler's seed is ``seed + worker``).
    heartbeat_s, stale_after_s : float
        Heartbeat period of this process's running trials, and the age after
        which another's running trial counts as dead (module notes).

    Returns
    -------
    TuneResult
        Every finished trial of the study (all processes') and the best of
        them; ``new_trials`` is this process's.  ``interrupted`` is True after
        Ctrl-C (the trials told so far are stored).

    """
    for name, value in (('trials', trials), ('workers', workers), ('batch', batch)):
        if isinstance(value, bool) or int(value) != value or value < 1:
            raise ParameterError(f'{name} must be an integer >= 1, got {value!r}')
    if isinstance(worker, bool) or int(worker) != worker or worker < 0:
        raise ParameterError(f'worker must be an integer >= 0, got {worker!r}')
    optuna = _import_optuna()
    import os
    import socket
    storage = storage or 'sqlite:///:memory:'
    study_name = study_name or f'tune-{config.element}-{config.goal}-{config.stage}'
    study = open_study(storage, study_name, config, seed, int(worker))
    token = f'{socket.gethostname()}:{os.getpid()}:{time.time():.6f}'
    _fail_stale(study, token, int(worker), stale_after_s)
    evaluator = evaluator or Evaluator(config)
    best = best_feasible(stored_evaluations(study))
    new, interrupted = 0, False
    pool = ThreadPoolExecutor(max(1, min(int(workers), int(batch))))
    heart = _Heartbeat(study, heartbeat_s)
    with _HeldInterrupts() as held:
        try:
            while True:
                # the study's own count: other processes add to it as well
                remaining = trials - _finished(study) - len(_running(study))
                if remaining <= 0:
                    break
                asked = []
                try:
                    held.check()
                    for _ in range(min(int(batch), remaining)):
                        trial = study.ask()
                        trial.set_user_attr('worker', int(worker))
                        trial.set_user_attr('token', token)
                        asked.append((trial, config.space.suggest(trial, config.element)))
                    heart.beat([t for t, _ in asked])
                    _fail_stale(study, token, int(worker), stale_after_s)
                    best_predicted = best.predicted_cost if best is not None else math.nan
                    futures = [pool.submit(evaluator.evaluate, params, best_predicted)
                               for _, params in asked]
                    with held.deliverable():
                        results = [f.result() for f in futures]
                except (KeyboardInterrupt, ParameterError) as exc:
                    heart.beat([])
                    for trial, _ in asked:
                        study.tell(trial, state=optuna.trial.TrialState.FAIL)
                    if isinstance(exc, ParameterError):
                        raise
                    interrupted = True
                    break
                heart.beat([])
                for (trial, _), ev in zip(asked, results):
                    ev.number = trial.number
                    _tell(study, trial, ev, config)
                    if ev.feasible and (best is None or ev.cost < best.cost):
                        best = ev
                    new += 1
                    if progress is not None:
                        progress(ev, best, _finished(study), trials)
        finally:
            heart.close()
            pool.shutdown(wait=not interrupted, cancel_futures=True)
    evaluations = stored_evaluations(study)
    return TuneResult(study_name, storage, evaluations, best_feasible(evaluations), new,
                      interrupted or bool(held.pending), interrupted and bool(held.pending))


# ----------------------------------------------------------------- analysis

def pareto_front(evaluations) -> list[Evaluation]:
    """Feasible evaluations no other feasible one beats in both ratios, by tracking ratio."""
    pts = [e for e in evaluations if e.feasible and math.isfinite(e.cost)]
    front = [e for e in pts
             if not any(o.tracking_ratio <= e.tracking_ratio and
                        o.precision_ratio <= e.precision_ratio and
                        (o.tracking_ratio < e.tracking_ratio or
                         o.precision_ratio < e.precision_ratio) for o in pts)]
    return sorted(front, key=lambda e: (e.tracking_ratio, e.precision_ratio))


def sweep_evaluations(evaluator: Evaluator, gammas: Sequence[float] = GAMMAS) -> list:
    """
    Score the seed's gamma sweep of the element like the trials (no pre-screen).

    The sweep's designs: wr = wc, wf = 10 wc, beta = 1, paper rule.
    """
    out = []
    for g in gammas:
        ev = evaluator.evaluate({'gamma': float(g), 'wr_ratio': 1.0, 'wf_over_wr': 10.0,
                                 'beta': 1.0, 'scale_rule': 'paper'}, prescreen=False,
                                measure_violations=True)
        out.append(ev)
    return out


def sweep_best(sweep) -> Evaluation | None:
    """
    Pick the sweep's best design: lowest measured cost among the runs that did not diverge.

    The seed ran these designs without our constraints, so a violation (e.g. a
    GSORE's paper-rule margin) does not exclude it; its verdict is reported.
    """
    measured = [e for e in sweep if math.isfinite(e.cost)]
    return min(measured, key=lambda e: e.cost, default=None)


def prescreen_savings(evaluations) -> dict:
    """
    How much the pre-screen saved: trials skipped, simulations and seconds avoided.

    The saving per skipped trial is the mean of what a simulated trial spent
    past the cheap checks (H_beta, experiments, robustness set); the cost is
    the prediction time of every screened trial.
    """
    simulated = [e for e in evaluations if 'simulate' in e.seconds]
    skipped = [e for e in evaluations if e.verdict == 'prescreened']
    predicted = [e for e in evaluations if 'predict' in e.seconds]
    per_trial = float(np.mean([e.seconds.get('stability', 0.0) + e.seconds['simulate']
                               + e.seconds.get('robustness', 0.0) for e in simulated])) \
        if simulated else 0.0
    runs = float(np.mean([e.runs for e in simulated])) if simulated else 0.0
    predict_s = float(sum(e.seconds['predict'] for e in predicted))
    saved = per_trial * len(skipped) - predict_s
    spent = float(sum(sum(e.seconds.values()) for e in evaluations))
    return {'screened': len(predicted), 'skipped': len(skipped),
            'runs_avoided': int(round(runs * len(skipped))),
            'seconds_per_simulated_trial': per_trial, 'prediction_seconds': predict_s,
            'net_seconds_saved': saved, 'evaluation_seconds': spent,
            'saved_fraction': saved / (spent + saved) if spent + saved > 0 else 0.0}


def reevaluate(config: TuneConfig, params: dict, stage: str, seeds) -> Evaluation:
    """
    Score ``params`` on ``stage`` with precision ``seeds``.

    No pre-screen; a violation does not stop the measurement, its verdict is kept.
    """
    return Evaluator(config, stage=stage, seeds=seeds).evaluate(params, prescreen=False,
                                                                measure_violations=True)


# ----------------------------------------------------------------- outputs

def _fmt(v, spec='.3f'):
    return '-' if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def _param_text(params: dict) -> str:
    keys = ('gamma', 'wr_ratio', 'wf_over_wr', 'beta', 'scale_rule')
    return ', '.join(f'{k} {params[k]:.3g}' if isinstance(params[k], float) else
                     f'{k} {params[k]}' for k in keys if k in params)


def trials_table(evaluations) -> str:
    """Markdown table of every trial with its verdict."""
    lines = ['| # | gamma | wr/wc | wf/wr | beta | rule | verdict | stability | tracking | '
             'precision | cost | predicted | reason |',
             '|---|---|---|---|---|---|---|---|---|---|---|---|---|']
    for e in evaluations:
        p = e.params
        lines.append(f'| {e.number} | {_fmt(p.get("gamma"))} | {_fmt(p.get("wr_ratio"))} | '
                     f'{_fmt(p.get("wf_over_wr"))} | {_fmt(p.get("beta"))} | '
                     f'{p.get("scale_rule", "")} | {e.verdict} | '
                     f'{(e.stability_test + " ") if e.stability_test else ""}'
                     f'{e.stability or "-"} | '
                     f'{_fmt(e.tracking_ratio)} | {_fmt(e.precision_ratio)} | {_fmt(e.cost)} | '
                     f'{_fmt(e.predicted_cost)} | {e.reason} |')
    return '\n'.join(lines)


def comparison_table(rows, config: TuneConfig) -> str:
    """Markdown: the best tuned design against the sweep's best, both tests, per check."""
    lines = ['| evaluation | design | tracking e_RMS [nm] | tracking / linear | '
             'precision e_RMS [nm] | precision / linear | cost | verdict |',
             '|---|---|---|---|---|---|---|---|']
    for row in rows:
        for who in ('tuned', 'sweep'):
            e = row[who]
            if e is None:
                continue
            lines.append(f'| {row["check"]} | {who}: {_param_text(e.params)} | '
                         f'{_fmt(e.tracking_nm, ".1f")} | {_fmt(e.tracking_ratio)} | '
                         f'{_fmt(e.precision_nm, ".1f")} | {_fmt(e.precision_ratio)} | '
                         f'{_fmt(e.cost)} | {e.verdict} |')
    w_t, w_p = config.weights
    lines.append('')
    lines.append(f'cost = {w_t:g} x tracking / linear + {w_p:g} x precision / linear '
                 f'(the linear reference PID costs {w_t + w_p:g})')
    return '\n'.join(lines)


def pareto_table(front) -> str:
    lines = ['| # | tracking / linear | precision / linear | cost | design |',
             '|---|---|---|---|---|']
    for e in front:
        lines.append(f'| {e.number} | {e.tracking_ratio:.4f} | {e.precision_ratio:.4f} | '
                     f'{e.cost:.4f} | {_param_text(e.params)} |')
    return '\n'.join(lines)


def plot_pareto(evaluations, front, sweep, best, path, title: str) -> None:
    """Tracking against precision ratio: every measured trial, the front, the sweep, the best."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 5.5))
    measured = [e for e in evaluations if math.isfinite(e.tracking_ratio)
                and math.isfinite(e.precision_ratio)]
    ok = [e for e in measured if e.feasible]
    bad = [e for e in measured if not e.feasible]
    if ok:
        ax.scatter([e.tracking_ratio for e in ok], [e.precision_ratio for e in ok], s=14,
                   c='0.6', label=f'feasible trials ({len(ok)})')
    if bad:
        ax.scatter([e.tracking_ratio for e in bad], [e.precision_ratio for e in bad], s=18,
                   marker='x', c='tab:red', alpha=0.6,
                   label=f'measured but violating ({len(bad)})')
    if front:
        ax.plot([e.tracking_ratio for e in front], [e.precision_ratio for e in front], '-o',
                c='tab:blue', ms=4, label='Pareto front')
    sw = [e for e in sweep if math.isfinite(e.tracking_ratio) and math.isfinite(e.precision_ratio)]
    if sw:
        ax.plot([e.tracking_ratio for e in sw], [e.precision_ratio for e in sw], '--s',
                c='tab:orange', ms=5, label='gamma sweep (seed)')
        for e in sw:
            ax.annotate(f'{e.params["gamma"]:g}', (e.tracking_ratio, e.precision_ratio),
                        fontsize=7, xytext=(3, 3), textcoords='offset points')
    if best is not None:
        ax.plot([best.tracking_ratio], [best.precision_ratio], '*', c='tab:green', ms=16,
                label=f'best tuned (#{best.number})')
    ax.plot([1.0], [1.0], 'kD', ms=6, label='linear reference')
    # A few feasible but poor designs (limit-cycling tracking, 20x the noise) would
    # squash the interesting corner: the view stops at the 90th percentile (at least
    # the linear reference) and says how many trials lie beyond it.
    xs = [e.tracking_ratio for e in measured] + [1.0]
    ys = [e.precision_ratio for e in measured] + [1.0]
    x_hi = 1.08 * max(1.05, float(np.percentile(xs, 90)))
    y_hi = 1.08 * max(1.05, float(np.percentile(ys, 90)))
    outside = sum(x > x_hi or y > y_hi for x, y in zip(xs, ys))
    ax.set_xlim(0.0, x_hi)
    ax.set_ylim(0.0, y_hi)
    if outside:
        title = f'{title} ({outside} trials beyond the view)'
    ax.set_xlabel('tracking e_RMS / linear')
    ax.set_ylabel('precision e_RMS / linear')
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, path)


def plot_convergence(evaluations, sweep_best_cost, path, title: str) -> None:
    """Cost per trial, best feasible so far and the sweep's best."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    n = [e.number for e in evaluations]
    ok = [(e.number, e.cost) for e in evaluations if e.feasible]
    bad = [(e.number, e.cost) for e in evaluations if not e.feasible and math.isfinite(e.cost)]
    skipped = [(e.number, e.predicted_cost) for e in evaluations if e.verdict == 'prescreened']
    if ok:
        ax.plot(*zip(*ok), 'o', c='0.5', ms=4, label='feasible')
    if bad:
        ax.plot(*zip(*bad), 'x', c='tab:red', ms=5, label='measured, violating')
    best, line = math.inf, []
    for e in evaluations:
        if e.feasible:
            best = min(best, e.cost)
        line.append(best if math.isfinite(best) else np.nan)
    ax.step(n, line, where='post', c='tab:green', lw=2, label='best feasible so far')
    if sweep_best_cost is not None and math.isfinite(sweep_best_cost):
        ax.axhline(sweep_best_cost, c='tab:orange', ls='--', label='best of the gamma sweep')
    finite = [c for _, c in ok + bad] + ([sweep_best_cost] if sweep_best_cost else [])
    if finite:
        lo, hi = min(finite), np.percentile(finite, 90)
        ax.set_ylim(lo - 0.05 * (hi - lo + 1e-9), hi + 0.2 * (hi - lo + 1e-9))
    # trials without a measured cost sit on the top edge, so every trial shows
    top = ax.get_ylim()[1]
    if skipped:
        ax.plot([k for k, _ in skipped], [min(c, top) for _, c in skipped], '^',
                c='tab:purple', ms=5, alpha=0.7, clip_on=False,
                label='pre-screened (predicted cost, capped)')
    unmeasured = [e.number for e in evaluations
                  if not e.feasible and e.verdict != 'prescreened' and not math.isfinite(e.cost)]
    if unmeasured:
        ax.plot(unmeasured, [top] * len(unmeasured), 'v', c='tab:red', ms=5, alpha=0.7,
                clip_on=False, label='violated before simulation (no cost)')
    ax.set_xlabel('trial')
    ax.set_ylabel('cost (linear reference = w_t + w_p)')
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, path)


def write_outputs(out: Path, config: TuneConfig, result: TuneResult, sweep, checks: dict,
                  extra: dict | None = None) -> dict:
    """
    Write the design file, tables, plots and ``summary.json`` into ``out``.

    ``checks`` maps an evaluation label (``'tuning seeds'``, ``'held-out seeds'``,
    ``'<other> stage'``) to ``{'tuned': Evaluation, 'sweep': Evaluation}``.
    Returns the summary dict.
    """
    import json

    from cglp_core.design_file import save_design_file
    out.mkdir(parents=True, exist_ok=True)
    evaluations, best = result.evaluations, result.best
    front = pareto_front(evaluations)
    best_sweep = sweep_best(sweep)
    title = f'{config.element}, goal {config.goal}, {config.stage} stage'
    files = {}
    if best is not None:
        reference = reference_design(plant=config.plant)
        design = design_for(config.element, best.params, config.goal, reference, config.plant)
        source = {'tool': 'cglp tune', 'study': result.study_name, 'trial': best.number,
                  'settings': config.settings(), 'params': best.params, 'cost': best.cost,
                  'tracking_ratio': best.tracking_ratio,
                  'precision_ratio': best.precision_ratio, 'stability': best.stability,
                  'stability_test': best.stability_test}
        files['design'] = str(save_design_file(design, out / 'best_design.json', source))
    plot_pareto(evaluations, front, sweep, best, out / 'pareto.png', title)
    plot_convergence(evaluations, best_sweep.cost if best_sweep else None,
                     out / 'convergence.png', title)
    (out / 'pareto.md').write_text(pareto_table(front) + '\n')
    (out / 'trials.md').write_text(trials_table(evaluations) + '\n')
    rows = [{'check': k, **v} for k, v in checks.items()]
    (out / 'comparison.md').write_text(comparison_table(rows, config) + '\n')
    files.update(pareto_plot=str(out / 'pareto.png'), pareto_table=str(out / 'pareto.md'),
                 convergence_plot=str(out / 'convergence.png'),
                 trials_table=str(out / 'trials.md'), comparison=str(out / 'comparison.md'))
    verdicts = {v: sum(e.verdict == v for e in evaluations) for v in VERDICTS}
    summary = {
        'settings': config.settings(), 'study': result.study_name,
        'trials': len(evaluations), 'verdicts': verdicts,
        'best': None if best is None else {**best.to_attrs(), 'number': best.number},
        'sweep_best': None if best_sweep is None else best_sweep.to_attrs(),
        'checks': {k: {who: (None if e is None else e.to_attrs()) for who, e in v.items()}
                   for k, v in checks.items()},
        'pareto_front': [{**e.to_attrs(), 'number': e.number} for e in front],
        'prescreen': prescreen_savings(evaluations), 'files': files,
        'interrupted': result.interrupted,
    }
    summary.update(extra or {})
    (out / 'summary.json').write_text(json.dumps(summary, indent=2, default=float) + '\n')
    return summary
