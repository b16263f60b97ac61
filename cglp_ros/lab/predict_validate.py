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
Check the pseudo-sensitivity prediction against the sampled time-domain loop.

For each reference frequency the offline simulator
(:func:`cglp_core.sim.simulate.simulate` with a
:class:`cglp_core.runtime.controller.RuntimeController`, no command limit) runs the
design against the nominal stage emulator
(``stage_sim.physics.make_stage('nominal', fs)``) with ``r = a sin(w t)``,
period by period until the error is periodic.  Over the last
:data:`ANALYSIS_PERIODS` periods it reports:

* ``sim_s_inf``: ``max |e| / a``, the simulated counterpart of ``S_inf``;
* ``resets_per_period``: the raw count;
* ``reset_shift_deg``: how far the reset that carries each half period's
  main state jump lies from the zero crossing of the first harmonic of the
  simulated ``e`` (least-squares fit at ``w``), the worst over the window,
  in degrees of that harmonic;
* ``extra_jump_fraction``: the share of the squared command jumps
  ``(C (A_rho - I) x)^2`` (V^2) that comes from resets other than those main
  ones.

* ``weighted_shift_deg``: the mean distance of *all* resets from their
  nearest first-harmonic crossing, weighted by the size of each reset's
  command jump -- the average timing error of the reset action.

Why not the raw count: SPEC section 6 measured 2 to 8 resets per period where
the prediction is within 3 %, up to 82 for CgLp-GSORE at gamma 0.  Most extra
resets are chatter right next to a main crossing (the next sample), and a
re-crossing 5 to 20 degrees later after the reset has kicked ``e`` back.  The
jump energy of the extras alone does not separate good from bad either: for
CgLp-GSORE gamma 0.4 the extras carry 25 to 29 % of the squared jumps from 1
to 50 Hz, while the prediction error grows from 0.0 % to 21 %.  What the
prediction assumes is that the reset *action* happens at the first
harmonic's zero crossings; so the flag weighs each reset's distance from the
crossing by how much that reset moves the command.  A chatter reset on the
next sample costs nothing, a tiny jump far away costs nothing, a large jump
far away costs a lot.  ``valid`` requires a periodic steady state, a reset
cluster at every first-harmonic crossing and ``weighted_shift_deg <=``
:data:`MAX_WEIGHTED_SHIFT_DEG`.  The threshold (7 deg) comes from the nominal
designs (``cglp predict --validate``, 5 to 50 Hz): the largest weighted shift
with an error above 5 % was 7.8 deg (CgLp-GSORE gamma 0.4 at 30 Hz, -10.5 %),
the largest with an error below 3 % was 10.8 deg (CgLp-GFORE gamma 0 at
20 Hz); 7 deg flags some good predictions as outside the assumptions rather
than pass a bad one.

With the paper's scale rule (the default; CgLp-GSORE then has 5.7 deg less
margin) one more case passed that test and was 12 % off: CgLp-GSORE gamma 0.4
at 30 Hz, weighted shift 4.7 deg, but the prediction's own sigma_2 was 0.047.
When the higher harmonics carry that much of ``e``, they move its zero
crossings and the reset sequence no longer follows the first harmonic closely
enough, whatever the mean shift says.  So ``valid`` also needs
``sigma_2 <=`` :data:`MAX_SIGMA2` (0.04): on the same designs every row within
4 % has sigma_2 <= 0.035 (CgLp-GFORE gamma 0 at 25 Hz), and every row
above it but that one was already flagged.

The frequency-domain reset events (:mod:`cglp_core.analysis.reset_events`:
resets per period, sigma_t, sigma_d of the predicted trigger signal) do not
make a better flag, so ``valid`` does not use them; ``cglp predict
--validate`` shows the predicted count beside the simulated one.  On the
nominal designs at 2, 5, 10, 20, 30, 40, 50 and 70 Hz (CgLp-GFORE gamma 0.4
and 0, CgLp-GSORE gamma 0.4; 24 rows, no filter) a rule "predicted count =
simulated count" flags five of the six rows off by more than 10 % (CgLp-GFORE
gamma 0 at 40 and 50 Hz, CgLp-GSORE gamma 0.4 at 40, 50, 70 Hz), which the
rule above flags too, plus CgLp-GSORE gamma 0.4 at 20 Hz (-3.8 %), which it passes; but
it also flags CgLp-GFORE gamma 0 and CgLp-GSORE gamma 0.4 at 2 Hz, where the
prediction is exact (the simulation's 6 resets there are chatter next to the
crossings) and misses CgLp-GSORE gamma 0.4 at 30 Hz (-12 %, 6 = 6) and, with
a 500 Hz trigger filter, CgLp-GFORE gamma 0 at 50 Hz (-14 %, 2 = 2).
sigma_t and sigma_d do not order the errors either: CgLp-GFORE gamma 0 at
20 Hz has sigma_t 14 % and sigma_d 109 % with an error of 0.8 %, CgLp-GFORE
gamma 0.4 at 50 Hz 3.5 % and 0 with 3.4 %.

With the trigger filter (``reset_filter_hz``) the kernel resets where the
filtered error ``z = C_s e`` crosses zero, so the crossings the resets are
measured from are those of the first harmonic of ``z`` (the first harmonic
of ``e`` turned by ``angle C_s(jw)``), and the prediction beside it is the
shaping-filter one (:func:`cglp_core.analysis.pseudo_sensitivity.pseudo_sensitivity`
with ``trigger_filter``).

This module needs ``stage_sim``, so it sits above ``cglp_core`` (which never
imports the emulator); it does not need ROS.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from fractions import Fraction
import math

from cglp_core.analysis.pseudo_sensitivity import pseudo_sensitivity
from cglp_core.errors import ParameterError
import numpy as np

__all__ = ['SineValidation', 'simulate_sine', 'validate_prediction',
           'MAX_WEIGHTED_SHIFT_DEG', 'MAX_SIGMA2', 'ANALYSIS_PERIODS', 'CLUSTER_HALF_WIDTH_DEG']

#: Periods at the end of the run that the figures are taken over.
ANALYSIS_PERIODS = 4
#: Resets within this many degrees of a first-harmonic crossing form its cluster.
CLUSTER_HALF_WIDTH_DEG = 45.0
#: Largest jump-weighted mean distance of the resets from the crossings for a valid flag.
MAX_WEIGHTED_SHIFT_DEG = 7.0
#: Largest predicted RMS rise due to the harmonics (sigma_2) for a valid flag.
MAX_SIGMA2 = 0.04
#: Relative change of max|e| and of the first harmonic between consecutive
#: periods below which the run counts as periodic.
PERIODIC_RTOL = 1e-4
#: Largest number of periods after which the sampled steady state must repeat.
MAX_PERIODS_PER_REPEAT = 8


@dataclass(frozen=True)
class SineValidation:
    """
    One frequency of :func:`validate_prediction` (see the module notes).

    Attributes
    ----------
    sim_freq_hz : float
        The simulated frequency: the requested one rounded so that the
        sampled steady state repeats within a few periods (relative change
        below ``1/(2 q^2 fs/f)``, ``q <= 8``).
    sim_s_inf : float
        Simulated ``max |e| / |r|`` over the analysis window.
    resets_per_period : float
        Raw count, averaged over the analysis window.
    main_resets_per_period : float
        Clusters with a main reset per period (2 in the assumed picture).
    reset_shift_deg : float
        Largest ``|shift|`` of a main reset from its first-harmonic crossing, degrees.
    extra_jump_fraction : float
        Share of ``sum (command jump)^2`` in resets other than the main ones.
    weighted_shift_deg : float
        ``sum |jump_i| |phase_i - crossing| / sum |jump_i|`` over all resets, degrees.
    periodic : bool
        The error reached periodic steady state within the run.
    periods_run : int
    valid : bool
        Whether the run stays inside the prediction's assumptions.
    reason : str
        Why not (empty when valid).

    """

    sim_freq_hz: float
    sim_s_inf: float
    resets_per_period: float
    main_resets_per_period: float
    reset_shift_deg: float
    extra_jump_fraction: float
    weighted_shift_deg: float
    periodic: bool
    periods_run: int
    valid: bool
    reason: str

    def to_dict(self) -> dict:
        """JSON-ready: non-finite numbers become None."""
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in asdict(self).items()}


def _first_harmonic(e: np.ndarray, t: np.ndarray, w: float) -> complex:
    """Least-squares ``e ~ Re(c) sin(w t) + Im(c) cos(w t)``: phasor ``c``, sine convention."""
    basis = np.column_stack([np.sin(w * t), np.cos(w * t)])
    (a, b), *_ = np.linalg.lstsq(basis, e, rcond=None)
    return complex(a, b)


def _reset_samples(e: np.ndarray, last_sign: float) -> np.ndarray:
    """
    Find the samples where the runtime kernel resets.

    Those are where ``e`` is non-zero with the other sign than the last non-zero
    ``e`` (exact zeros neither reset nor forget; ``cglp_core.runtime.controller``).
    """
    sign = np.sign(e)
    nonzero = np.flatnonzero(sign)
    held = sign[nonzero]
    previous = np.concatenate([[last_sign], held[:-1]])
    return nonzero[(previous != 0.0) & (held != previous)]


def _replayed_reset_samples(design, fs: float, e: np.ndarray, **variant) -> np.ndarray:
    """
    Find the samples where a fresh controller with the reset ``variant`` resets on ``e``.

    The controller is deterministic in ``e`` (no saturation here), so this is
    the simulated run's reset sequence; one Python step per sample.
    """
    from cglp_core.runtime.controller import RuntimeController
    rc = RuntimeController(design, fs=fs, u_min=-math.inf, u_max=math.inf, **variant)
    counts = np.empty(e.size)
    for k, v in enumerate(e.tolist()):
        rc.step(v)
        counts[k] = rc.reset_count
    return np.flatnonzero(np.diff(np.concatenate([[0.0], counts])) > 0.0)


def _controller_jumps(design, fs: float, e: np.ndarray, resets: np.ndarray,
                      **runtime) -> np.ndarray:
    """
    Command jump ``C (A_rho - I) x`` (V) at each reset sample, by replaying ``e``.

    The controller is deterministic in ``e`` (no saturation here), so a fresh
    copy fed the recorded error reproduces the simulated state exactly.
    ``resets`` must be sorted; the error before the first one is replayed in
    one call.
    """
    from cglp_core.runtime.controller import RuntimeController
    rc = RuntimeController(design, fs=fs, u_min=-math.inf, u_max=math.inf, **runtime)
    dc = rc.discrete
    jump_gain = np.asarray(dc.C, dtype=float) * (np.asarray(dc.reset_vector, dtype=float) - 1.0)
    jumps = np.empty(resets.size)
    done = 0
    for i, k in enumerate(resets):
        if k > done:
            rc.step_many(e[done:k])
        jumps[i] = float(jump_gain @ rc.get_state())
        done = k
    return jumps


def simulate_sine(design, freq_hz: float, fs: float = 10e3, amplitude: float = 1e-4,
                  min_duration: float = 0.3, max_periods: int = 400, max_duration: float = 20.0,
                  stage: str = 'nominal',
                  backend: str = 'auto', **variant) -> dict:
    """
    Run the sampled loop with ``r = amplitude sin(2 pi freq_hz t)`` to periodic steady state.

    Parameters
    ----------
    design : cglp_core.design.Design
        The controller in the loop.
    freq_hz : float
        Reference frequency, Hz, in (0, fs/2).
    fs : float
        Sampling frequency, Hz.
    amplitude : float
        Reference amplitude, m (> 0).  The nominal loop without a command
        limit is homogeneous, so the figures do not depend on it.
    min_duration : float
        Run at least this long before testing periodicity, s (the loop's
        slowest base poles decay in a few tens of ms).
    max_periods, max_duration : int, float
        Stop after this many periods or seconds (whichever comes first) even
        if not periodic (limit cycles, chaotic resetting); ``periodic`` is
        then False.
    stage : str
        ``stage_sim.physics.make_stage`` preset.
    backend : str
        Runtime backend.
    **variant
        The controller's reset variant (``reset_band``, ``reset_min_interval``,
        ``reset_filter_hz``; :class:`~cglp_core.runtime.controller.RuntimeController`).

    Returns
    -------
    dict
        ``t``, ``r``, ``e`` (whole run), ``samples_per_period`` (float),
        ``periodic`` (bool), ``periods_run`` (int), ``last_sign`` (the sign
        state before the run, 0).

    """
    from cglp_core.runtime.controller import RuntimeController
    from cglp_core.sim.simulate import simulate
    from stage_sim.physics import make_stage
    f = float(freq_hz)
    if not math.isfinite(f) or not 0.0 < f < fs / 2.0:
        raise ParameterError(f'freq_hz must lie in (0, {fs / 2:g}) Hz (below Nyquist), '
                             f'got {freq_hz!r}')
    if not math.isfinite(amplitude) or amplitude <= 0.0:
        raise ParameterError(f'amplitude must be a finite number > 0 m, got {amplitude!r}')
    # Sampled periodic steady state repeats after q periods of p/q samples
    # each; round the frequency (by < 1/(2 q^2 p) relative) so q is small and
    # consecutive repeats can be compared sample by sample.
    ratio = Fraction(fs / f).limit_denominator(MAX_PERIODS_PER_REPEAT)
    repeat_periods, repeat = ratio.denominator, ratio.numerator       # periods, samples
    f_sim = fs * repeat_periods / repeat
    w = 2.0 * np.pi * f_sim
    rc = RuntimeController(design, fs=fs, u_min=-math.inf, u_max=math.inf, backend=backend,
                           **variant)
    plant = make_stage(stage, fs)
    analysis = max(1, math.ceil(ANALYSIS_PERIODS / repeat_periods))   # repeats analysed
    repeats = max(analysis + 1, math.ceil(min_duration * f_sim / repeat_periods))
    chunks = []
    done = 0
    periodic = False
    while True:
        k = np.arange(done, max(repeats * repeat, done + repeat))
        r = amplitude * np.sin(w * k / fs)
        res = simulate(rc, r, plant=plant, y0=0.0, reset_plant=done == 0, divergence=None,
                       skip_s=0.0)
        chunks.append(res.e)
        done = int(k[-1]) + 1
        e = np.concatenate(chunks)
        last, before = e[-repeat:], e[-2 * repeat:-repeat]
        scale = max(float(np.max(np.abs(last))), 1e-300)
        if float(np.max(np.abs(last - before))) <= PERIODIC_RTOL * scale:
            periodic = True
            break
        limit = max(analysis + 1, min(max_periods // repeat_periods,
                                      int(max_duration * fs) // repeat))
        if repeats >= limit:
            break
        repeats = min(max(repeats + 1, int(1.5 * repeats)), limit)
    t = np.arange(done) / fs
    return {'t': t, 'r': amplitude * np.sin(w * t), 'e': e, 'freq_hz': f_sim,
            'samples_per_period': repeat / repeat_periods,
            'analysis_start': done - analysis * repeat, 'periodic': periodic,
            'periods_run': int(round(done * f_sim / fs)), 'last_sign': 0.0,
            'variant': dict(variant)}


def _analyse(design, run: dict, fs: float, amplitude: float) -> SineValidation:
    per = run['samples_per_period']
    e, t = run['e'], run['t']
    freq_hz = run['freq_hz']
    w = 2.0 * np.pi * freq_hz
    start = run['analysis_start']
    window = slice(start, e.size)
    sim_s_inf = float(np.max(np.abs(e[window])) / amplitude)
    variant = {k: v for k, v in run.get('variant', {}).items() if v}
    if variant:     # the variant's rule is not the sign rule: ask the controller itself
        resets = _replayed_reset_samples(design, fs, e, **variant)
    else:
        resets = _reset_samples(e, run['last_sign'])
    resets_w = resets[resets >= start]
    jumps_w = _controller_jumps(design, fs, e, resets_w, **variant)
    periods = (e.size - start) / per
    # Zero crossings of the first harmonic c sin(w t) + ...: w t + angle(c) = m pi.
    c = _first_harmonic(e[window], t[window], w)
    phi = np.angle(c)
    c_s = _trigger_filter(variant, fs)
    if c_s is not None:      # the kernel resets on z = C_s e: its first harmonic's crossings
        phi += float(np.angle(c_s(np.array([w]))[0]))

    def phase_of(sample):
        """First-harmonic phase (rad) at a sample; its zero crossings are at m pi."""
        return w * sample / fs + phi
    m_lo = math.ceil(phase_of(start) / np.pi)
    m_hi = math.floor(phase_of(e.size - 1) / np.pi)
    crossings = np.arange(m_lo, m_hi + 1)
    half_width = np.radians(CLUSTER_HALF_WIDTH_DEG)
    main = np.zeros(resets_w.size, dtype=bool)
    shifts = []
    missing = 0
    reset_phase = phase_of(resets_w.astype(float))
    # A reset at sample k acts on e_k: the sign change happened between k-1 and k,
    # so the crossing instant it marks is half a sample earlier.
    reset_phase = reset_phase - 0.5 * w / fs
    for m in crossings:
        near = np.flatnonzero(np.abs(reset_phase - m * np.pi) <= half_width)
        if near.size == 0:
            # a crossing at the window's edge may have its resets outside it
            t_cross = (m * np.pi - phi) / w
            inside = start / fs + half_width / w <= t_cross <= (e.size - 1) / fs - half_width / w
            missing += int(inside)
            continue
        biggest = near[np.argmax(np.abs(jumps_w[near]))]
        main[biggest] = True
        shifts.append(np.degrees(reset_phase[biggest] - m * np.pi))
    energy = float(np.sum(jumps_w ** 2))
    extra = float(np.sum(jumps_w[~main] ** 2)) / energy if energy > 0 else 0.0
    shift = float(np.max(np.abs(shifts))) if shifts else math.nan
    if resets_w.size:
        # the crossings just outside the window are the nearest for resets at its edges
        around = np.arange(m_lo - 1, m_hi + 2)
        to_nearest = np.min(np.abs(reset_phase[:, None] - around[None, :] * np.pi), axis=1)
        weights = np.abs(jumps_w)
        weighted = (float(np.degrees(np.sum(weights * to_nearest) / np.sum(weights)))
                    if np.sum(weights) > 0 else 0.0)
    else:
        weighted = math.nan
    reasons = []
    if not run['periodic']:
        reasons.append(f'no periodic steady state in {run["periods_run"]} periods')
    if missing:
        reasons.append(f'{missing} first-harmonic crossings without a reset')
    if not weighted <= MAX_WEIGHTED_SHIFT_DEG:
        reasons.append(f'the reset action is on average {weighted:.1f} deg from the '
                       f'first-harmonic crossings (> {MAX_WEIGHTED_SHIFT_DEG:g})')
    return SineValidation(sim_freq_hz=float(freq_hz), sim_s_inf=sim_s_inf,
                          resets_per_period=float(resets_w.size / periods),
                          main_resets_per_period=float(np.sum(main) / periods),
                          reset_shift_deg=shift, extra_jump_fraction=extra,
                          weighted_shift_deg=weighted,
                          periodic=bool(run['periodic']), periods_run=int(run['periods_run']),
                          valid=not reasons, reason='; '.join(reasons))


def _trigger_filter(variant: dict, fs: float):
    """``C_s(w)`` of the kernel's trigger filter in ``variant`` (None when off)."""
    from cglp_core.model.trigger_filter import trigger_filter
    return trigger_filter(float(variant.get('reset_filter_hz') or 0.0), fs)


def validate_prediction(design, freq_hz, fs: float = 10e3, amplitude: float = 1e-4,
                        stage: str = 'nominal', backend: str = 'auto',
                        **variant) -> list[dict]:
    """
    Prediction and simulation side by side, one row per frequency.

    Parameters
    ----------
    design : cglp_core.design.Design
        The controller whose prediction is checked.
    freq_hz : sequence of float
        Reference frequencies, Hz, in (0, fs/2).
    fs : float
        Sampling frequency, Hz.
    amplitude : float
        Reference amplitude, m.
    stage : str
        Emulator preset (``'nominal'``: the model the prediction uses).
    backend : str
        Runtime backend.
    **variant
        The controller's reset variant, as :func:`simulate_sine` (the prediction
        assumes zero-crossing resets; a variant's row says how far it moves them).

    Returns
    -------
    list of dict
        ``freq_hz`` (as asked), :meth:`SineValidation.to_dict`, ``pred_s_inf``
        (the pseudo-sensitivity with the stage model at ``sim_freq_hz``) and
        ``rel_error`` (``pred / sim - 1``).

    """
    freqs = np.atleast_1d(np.asarray(freq_hz, dtype=float))
    if freqs.ndim != 1 or not np.all(np.isfinite(freqs)) or np.any(freqs <= 0) \
            or np.any(freqs >= fs / 2):
        raise ParameterError(f'freq_hz must be frequencies in (0, {fs / 2:g}) Hz (below Nyquist)')
    checks = []
    for f in freqs:
        run = simulate_sine(design, f, fs, amplitude, stage=stage, backend=backend, **variant)
        checks.append(_analyse(design, run, fs, amplitude))
    from cglp_core.model.plant import stage_model
    sim_freqs = np.array([c.sim_freq_hz for c in checks])
    prediction = pseudo_sensitivity(design, stage_model(), 2 * np.pi * sim_freqs,
                                    trigger_filter=_trigger_filter(variant, fs))
    rows = []
    for f, check, pred, sigma2 in zip(freqs, checks, prediction.s_inf, prediction.sigma2):
        row = {'freq_hz': float(f), **check.to_dict(), 'pred_s_inf': float(pred)}
        row['rel_error'] = float(pred) / check.sim_s_inf - 1.0 if check.sim_s_inf > 0 else None
        if not sigma2 <= MAX_SIGMA2:
            row['valid'] = False
            why = (f'the harmonics raise the RMS error by sigma_2 = {sigma2:.3f} '
                   f'(> {MAX_SIGMA2:g}): they move the zero crossings of e')
            row['reason'] = f'{row["reason"]}; {why}' if row['reason'] else why
        rows.append(row)
    return rows
