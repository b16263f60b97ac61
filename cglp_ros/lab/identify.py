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
Frequency-response identification of the emulated stage (ROS-free).

The lab's first step (SPEC section 7): excite the stage, record command and
measured position, and estimate the FRF from actuator command (V) to measured
position (m) as the sampled controller sees it, i.e. the zero-order-hold
plant ``G_zoh(e^{jwT})``.  The pieces, so that a recording made elsewhere (a
ROS bag of a real stage) can reuse them:

* :func:`plan_excitation` designs the excitation (an :class:`ExcitationPlan`:
  the samples, the excited lines, how to estimate);
* :func:`check_limits` refuses a plan that would exceed the amplifier limit
  or the end stops, predicted from a model before anything moves;
* :func:`run_open_loop` / :func:`run_closed_loop` apply it to a
  :class:`stage_sim.physics.Stage`;
* :meth:`ExcitationPlan.estimate` (:func:`cglp_core.model.frf_data.h1_estimate`)
  turns the arrays into :class:`cglp_core.model.frf_data.FRFData`;
* :func:`identify` does all of it.

Excitations
-----------
All three are built on one *period* of ``N = round(fs / f_min)`` samples, so
the frequency resolution is ``fs / N`` (about ``f_min``) and the estimate is
read at about ``points`` log-spaced bins between ``f_min`` and ``f_max`` (bins
rounded, duplicates dropped, so fewer at the low end).  The record is a whole
number of periods (the duration is rounded down to one).  The excitation
fades in over the first period, and that period plus enough whole periods
for 10 time constants of the slowest predicted decay are discarded as the
transient (2 periods for the defaults: the end of the fade still rings the
14 Hz resonance, and one contaminated average biased the estimate by 1e-3
at 1 kHz).

``'multisine'`` (default)
    Equal-amplitude cosines at exactly the selected bins, Schroeder phases
    (generalised to log-spaced lines) refined by clip-and-restore
    iterations to lower the crest factor (about 2.6 for the defaults),
    scaled to the peak ``amplitude``.
    Periodic: with a rectangular window over each period every line sits on
    a bin (no leakage) and each period is one average.
``'chirp'``
    A logarithmic sweep ``f_min -> f_max`` over one period, repeated
    (periodic chirp, peak ``amplitude``); estimated like the multisine.
``'noise'``
    Uniform white noise in ``[-amplitude, amplitude]`` (seeded), not
    periodic: Hann-windowed Welch segments of one period with 50 % overlap,
    so leakage remains near the lightly damped resonance.

Limits
------
``amplitude`` in (0, :data:`MAX_AMPLITUDE_V`] V, ``duration`` in (0,
:data:`MAX_DURATION_S`] s and at most :data:`MAX_SAMPLES` samples, a period of
at most :data:`MAX_PERIOD_SAMPLES` samples, ``0 < f_min < f_max < fs/2``; all
checked before any array is allocated.  Against the stage: the open-loop
command peak is ``amplitude`` itself and must not exceed the amplifier's
``saturation``; the predicted peak position (the model's response to the
record, computed from its gain at the excitation's frequencies: the FFT of
each period times the model's ZOH response and, in closed loop, the
sensitivity) times :data:`PEAK_MARGIN` must stay within the end stops, and in
closed loop the predicted command peak times the margin within the
saturation.  The margin covers the transient and the model's error; the
emulator's hardening flexure only lowers the displacement.  Without an
explicit amplitude, :data:`DEFAULT_AMPLITUDE_V` is lowered until these checks
pass (:func:`auto_amplitude`).

Quantization and coherence
--------------------------
With a periodic excitation and a noise-free encoder (the ``spyder`` preset:
100 nm, no measurement noise) the quantization error repeats exactly every
period.  It does not average out, and the Welch coherence stays at 1 where
the estimate is poor: above about 1 kHz the motion per line is a few nm
against the 100 nm step, and the default 5 V multisine scatters by tens of
percent there (the 2.5 kHz mode still stands out, about 6 times the mass
line).  For the multisine the coherence is therefore also bounded by the
disturbance power at the unexcited bins next to each line
(:meth:`ExcitationPlan._disturbance_coherence`: ``1 - D / S``), which
shows it: on ``spyder`` the median coherence is 0.999 over 300 Hz - 1 kHz,
0.95 over 1-2 kHz and 0.63 over 2-4 kHz.  The periodic chirp excites every
bin, so only the ``noise`` excitation (or a stage with measurement noise)
shows it there.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math

from cglp_core.errors import ParameterError
from cglp_core.model.frf_data import (
    EXCITATIONS,
    FRFData,
    h1_estimate,
    MAX_AMPLITUDE_V,
    MAX_DURATION_S,
)
import numpy as np

__all__ = ['EXCITATIONS', 'DEFAULT_AMPLITUDE_V', 'MAX_AMPLITUDE_V', 'MAX_DURATION_S',
           'MAX_SAMPLES', 'MAX_PERIOD_SAMPLES', 'PEAK_MARGIN', 'ExcitationPlan',
           'plan_excitation', 'predict_peaks', 'check_limits', 'auto_amplitude', 'zoh_model',
           'run_open_loop', 'run_closed_loop', 'IdentificationSetup', 'prepare', 'identify',
           'estimate_record']

#: Amplitude used when none is given (lowered to fit the stage's limits), V.
DEFAULT_AMPLITUDE_V = 5.0
#: Most samples in one record (10 minutes at 10 kHz).
MAX_SAMPLES = 6_000_000
#: Longest period (finest resolution: fs / 2**17, 0.076 Hz at 10 kHz).
MAX_PERIOD_SAMPLES = 2 ** 17
#: Predicted peaks times this must stay within the end stops (and, in closed
#: loop, the amplifier limit).
PEAK_MARGIN = 1.5
#: Clip-and-restore iterations that lower the multisine's crest factor, and
#: the clip level in RMS units.
_CREST_ITERATIONS = 200
_CLIP_CREST = 1.4

_TWO_PI = 2.0 * math.pi


def _in(value, name, lo, hi, unit, lo_open=True):
    from cglp_core.validation import in_range
    return in_range(value, name, lo, hi, lo_open=lo_open, unit=unit)


@dataclass
class ExcitationPlan:
    """
    An excitation record and how to estimate the FRF from its response.

    Attributes
    ----------
    signal : ndarray
        Excitation samples, V (faded in over the settling periods).
    fs : float
        Sample rate, Hz.
    kind : str
        ``'multisine'``, ``'chirp'`` or ``'noise'``.
    amplitude : float
        Peak of the excitation, V.
    period_samples : int
        Samples per period (and per estimation segment).
    periods : int
        Whole periods in the record.
    settle_periods : int
        Periods discarded at the start.
    lines_hz : ndarray
        The bins the FRF is read at, Hz.
    crest_factor : float
        Peak over RMS of one steady period.
    seed : int
        Noise seed.

    """

    signal: np.ndarray = field(repr=False)
    fs: float
    kind: str
    amplitude: float
    period_samples: int
    periods: int
    settle_periods: int
    lines_hz: np.ndarray = field(repr=False)
    crest_factor: float
    seed: int = 0

    @property
    def duration(self) -> float:
        """Record length, s."""
        return self.signal.size / self.fs

    @property
    def window(self) -> str:
        return 'hann' if self.kind == 'noise' else 'boxcar'

    @property
    def noverlap(self) -> int:
        return self.period_samples // 2 if self.kind == 'noise' else 0

    def estimate(self, command, position, excitation=None, source: str = '') -> FRFData:
        """
        FRF from the recorded arrays (:func:`cglp_core.model.frf_data.h1_estimate`).

        ``command`` and ``position`` are aligned as the controller sees them
        (``position[k]`` read before ``command[k]`` is applied); give the
        injected ``excitation`` for a closed-loop record.
        """
        skip = self.settle_periods * self.period_samples
        frf = h1_estimate(command, position, self.fs, excitation=excitation,
                          nperseg=self.period_samples, window=self.window,
                          noverlap=self.noverlap, freqs_hz=self.lines_hz,
                          skip=skip, source=source)
        if self.kind == 'multisine':
            signals = [position] if excitation is None else [position, command]
            bound = np.min([self._disturbance_coherence(np.asarray(x, dtype=float)[skip:])
                            for x in signals], axis=0)
            frf = FRFData(frf.omega, frf.response, np.minimum(frf.coherence, bound),
                          fs=frf.fs, source=frf.source, info=frf.info)
            frf.info['coherence'] = ('min(Welch coherence, 1 - disturbance/line power at the '
                                     'unexcited neighbouring bins)')
        frf.info.update(excitation=self.kind, amplitude_v=self.amplitude,
                        period_samples=self.period_samples, periods=self.periods,
                        settle_periods=self.settle_periods, duration_s=self.duration,
                        crest_factor=self.crest_factor)
        return frf

    def _disturbance_coherence(self, x: np.ndarray, neighbours: int = 4) -> np.ndarray:
        """
        Per line, ``1 - D / S``: the coherence the disturbance next to it allows.

        ``S`` is the power of ``x`` at the line and ``D`` the mean power at up
        to ``neighbours`` unexcited bins on each side within 10 % of its
        frequency (``scipy.signal.welch`` over whole periods).  A disturbance
        that repeats every period (quantization of a periodic motion, the
        hardening's harmonics) is invisible to the Welch coherence but shows
        in those bins; lines without unexcited neighbours (the consecutive
        low bins) keep 1.
        """
        from scipy.signal import welch
        n = self.period_samples
        _, power = welch(x, fs=self.fs, window='boxcar', nperseg=n, noverlap=0)
        lines = np.round(self.lines_hz * n / self.fs).astype(int)
        excited = np.zeros(power.size, dtype=bool)
        excited[lines] = True
        excited[0] = True                      # DC is no disturbance estimate
        free = np.flatnonzero(~excited)
        out = np.ones(lines.size)
        for i, b in enumerate(lines):
            span = max(1, int(0.1 * b))
            lo = free[(free < b) & (free >= b - span)][-neighbours:]
            hi = free[(free > b) & (free <= b + span)][:neighbours]
            near = np.concatenate([lo, hi])
            if near.size and power[b] > 0.0:
                out[i] = 1.0 - np.mean(power[near]) / power[b]
        return np.clip(out, 0.0, 1.0)


def _crest(x: np.ndarray) -> float:
    return float(np.max(np.abs(x)) / np.sqrt(np.mean(x ** 2)))


def _schroeder_multisine(bins: np.ndarray, n: int) -> np.ndarray:
    """
    One period (``n`` samples) of equal cosines at ``bins``, low crest factor, peak 1.

    Schroeder's phases for lines that are not consecutive harmonics: line
    ``k`` of ``K`` gets the group delay ``k/K`` of a period, so the multisine
    sweeps through its lines once per period like a chirp; for the harmonics
    ``1..K`` this is ``phi_k = -pi k (k - 1) / K``.
    """
    delay = np.arange(bins.size) / bins.size               # in periods
    phase = -2.0 * np.pi * np.concatenate([[0.0], np.cumsum(np.diff(bins) * delay[:-1])])
    spectrum = np.zeros(n // 2 + 1, dtype=complex)
    spectrum[bins] = np.exp(1j * phase)
    x = np.fft.irfft(spectrum, n)
    # Schroeder's phases assume the lines are spread evenly in time; the low
    # end (consecutive 1/period bins) cannot be, so refine: clip at
    # _CLIP_CREST times the RMS, restore the line amplitudes keeping the new
    # phases (the excitation stays exactly on the lines), keep the best.
    # For the default 147 lines this takes the crest factor from 4.3 to 2.6.
    best, best_crest = x, _crest(x)
    for _ in range(_CREST_ITERATIONS):
        limit = _CLIP_CREST * np.sqrt(np.mean(x ** 2))
        clipped = np.fft.rfft(np.clip(x, -limit, limit))
        spectrum[bins] = np.exp(1j * np.angle(clipped[bins]))
        x = np.fft.irfft(spectrum, n)
        if _crest(x) < best_crest:
            best, best_crest = x, _crest(x)
    x = best
    return x / np.max(np.abs(x))


def plan_excitation(fs: float, kind: str = 'multisine', amplitude: float = 1.0,
                    w_min: float = _TWO_PI * 1.0, w_max: float | None = None,
                    duration: float = 10.0, points: int = 200, seed: int = 0,
                    settle_time: float = 0.0) -> ExcitationPlan:
    """
    Design the excitation record (module notes).

    Parameters
    ----------
    fs : float
        Sample rate, Hz.
    kind : {'multisine', 'chirp', 'noise'}
        Excitation signal.
    amplitude : float
        Peak excitation, V, in (0, :data:`MAX_AMPLITUDE_V`].
    w_min, w_max : float
        Band, rad/s; ``w_min`` also sets the period (``2 pi / w_min``).
        Default ``w_max``: 0.4 ``fs`` (in rad/s, ``0.8 pi fs``).
    duration : float
        Record length, s, in (0, :data:`MAX_DURATION_S`]; rounded down to
        whole periods.
    points : int
        Log-spaced frequencies requested, [2, 10000].
    seed : int
        Noise seed.
    settle_time : float
        Transient to let decay after the fade-in period, s (at least one more
        period is discarded).

    Raises
    ------
    ValueError
        A parameter out of its range, or a duration too short for the
        settling periods plus two averages; the message states the limit.

    """
    if kind not in EXCITATIONS:
        raise ParameterError(f'excitation must be one of {", ".join(EXCITATIONS)}; got {kind!r}')
    fs = _in(fs, 'fs', 0.0, 1e6, ' Hz')
    nyquist = math.pi * fs
    amplitude = _in(amplitude, 'amplitude', 0.0, MAX_AMPLITUDE_V, ' V')
    duration = _in(duration, 'duration', 0.0, MAX_DURATION_S, ' s')
    w_max = 0.8 * nyquist if w_max is None else w_max
    w_min = _in(w_min, 'w_min', _TWO_PI * fs / MAX_PERIOD_SAMPLES, nyquist, ' rad/s',
                lo_open=False)
    w_max = _in(w_max, 'w_max', w_min, nyquist, ' rad/s (above w_min, below the Nyquist '
                'frequency pi fs)')
    if w_max >= nyquist:
        raise ParameterError(f'w_max must lie below the Nyquist frequency pi fs = {nyquist:g} '
                             f'rad/s ({fs / 2:g} Hz), got {w_max!r}')
    if isinstance(points, bool) or int(points) != points or not 2 <= points <= 10000:
        raise ParameterError(f'points must be an integer in [2, 10000], got {points!r}')
    total = int(math.floor(duration * fs))
    if total > MAX_SAMPLES:
        raise ParameterError(f'duration {duration:g} s at {fs:g} Hz is {total} samples; at most '
                             f'{MAX_SAMPLES} are allowed')
    n = int(round(_TWO_PI * fs / w_min))
    fade = n
    settle = 1 + max(1, int(math.ceil(float(settle_time) * fs / n)))
    periods = total // n
    if periods < settle + 2:
        raise ParameterError(f'duration must hold {settle} settling period(s) plus 2 averaged '
                             f'ones of 1/f_min = {n / fs:g} s: at least '
                             f'{(settle + 2) * n / fs:g} s, got {duration:g} s')
    resolution = fs / n
    wanted = np.geomspace(w_min, w_max, int(points)) / _TWO_PI
    bins = np.unique(np.clip(np.round(wanted / resolution).astype(int), 1, n // 2 - 1))
    if kind == 'multisine':
        period = _schroeder_multisine(bins, n)
        signal = np.tile(period, periods)
    elif kind == 'chirp':
        from scipy.signal import chirp
        t = np.arange(n) / fs
        period = chirp(t, f0=w_min / _TWO_PI, t1=n / fs, f1=w_max / _TWO_PI,
                       method='logarithmic', phi=-90.0)
        signal = np.tile(period, periods)
    else:
        signal = np.random.default_rng(seed).uniform(-1.0, 1.0, periods * n)
        period = signal[settle * n:(settle + 1) * n]
    crest = _crest(period)
    signal *= amplitude / np.max(np.abs(signal))
    # Fade in over the first period (discarded): a step onto the full
    # excitation would ring the resonance beyond the steady-state peak.
    signal[:fade] *= 0.5 * (1.0 - np.cos(np.pi * np.arange(fade) / fade))
    return ExcitationPlan(signal=signal, fs=fs, kind=kind, amplitude=amplitude,
                          period_samples=n, periods=periods, settle_periods=settle,
                          lines_hz=bins * resolution, crest_factor=crest, seed=int(seed))


def zoh_model(model, fs: float):
    """``model`` (continuous LTI, m/V) sampled with zero-order hold at ``fs`` Hz."""
    import control
    return control.c2d(control.ss(model), 1.0 / float(fs), method='zoh')


def _discrete_controller(design, fs: float):
    """
    Build the controller as a discrete ``control.StateSpace``.

    It is the runtime's discretization.
    """
    from cglp_core.runtime.discretize import discretize
    import control
    dc = discretize(design, fs, 'tustin')
    return control.ss(dc.A, dc.B.reshape(-1, 1), dc.C.reshape(1, -1), dc.D, 1.0 / fs)


def predict_peaks(plan: ExcitationPlan, model, design=None) -> dict:
    """
    Predicted peak position (m) and command (V) for ``plan`` on ``model``.

    Each steady period's spectrum times the ZOH model's response (open
    loop), or times process sensitivity and sensitivity with ``design``
    closing the loop, i.e. the model's periodic steady state.  A periodic
    excitation needs one period; for noise every period of the record is
    predicted as if it repeated, and the largest peak counts.  See the
    module notes for the margin applied.
    """
    from cglp_core.analysis.loop import plant_response
    n, fs = plan.period_samples, plan.fs
    steady = plan.signal[plan.settle_periods * n:]
    segments = steady.reshape(-1, n) if plan.kind == 'noise' else steady[None, :n]
    spectrum = np.fft.rfft(segments, axis=1)
    w = _TWO_PI * np.fft.rfftfreq(n, 1.0 / fs)
    w[0] = w[1] * 1e-6   # DC: the model's static gain (w = 0 is not evaluated)
    g = plant_response(zoh_model(model, fs), w)
    if design is None:
        sensitivity = np.ones_like(g)
    else:
        sensitivity = 1.0 / (1.0 + plant_response(_discrete_controller(design, fs), w) * g)
    position = np.fft.irfft(spectrum * (g * sensitivity), n, axis=1)
    command = np.fft.irfft(spectrum * sensitivity, n, axis=1)
    return {'position_m': float(np.max(np.abs(position))),
            'command_v': float(np.max(np.abs(command)))}


def check_limits(plan: ExcitationPlan, saturation: float, end_stop: float, model,
                 design=None) -> dict:
    """
    Refuse ``plan`` if it would exceed the amplifier limit or the end stops.

    Parameters
    ----------
    plan : ExcitationPlan
        The planned excitation (:func:`plan_excitation`).
    saturation : float
        Amplifier limit, V (inf: none).
    end_stop : float
        End-stop distance from the start position, m (inf: none).
    model : LTI
        Continuous model, m/V, for the prediction.
    design : cglp_core.design.Design, optional
        The stabilising controller of a closed-loop run.

    Returns
    -------
    dict
        The predicted peaks (:func:`predict_peaks`).

    Raises
    ------
    ValueError
        Naming the limit, the predicted value and the margin.

    """
    peaks = predict_peaks(plan, model, design)
    if design is None and plan.amplitude > saturation:
        raise ParameterError(f'amplitude {plan.amplitude:g} V exceeds the amplifier limit '
                             f'(saturation) {saturation:g} V')
    if design is not None and peaks['command_v'] * PEAK_MARGIN > saturation:
        raise ParameterError(f'the predicted closed-loop command peak {peaks["command_v"]:.3g} V '
                             f'times the margin {PEAK_MARGIN:g} exceeds the amplifier limit '
                             f'(saturation) {saturation:g} V; lower the amplitude')
    if peaks['position_m'] * PEAK_MARGIN > end_stop:
        raise ParameterError(f'the predicted peak displacement {peaks["position_m"] * 1e3:.3g} mm '
                             f'times the margin {PEAK_MARGIN:g} exceeds the end stops at '
                             f'+/-{end_stop * 1e3:g} mm (end_stop); lower the amplitude')
    return peaks


def run_open_loop(stage, signal) -> tuple[np.ndarray, np.ndarray]:
    """
    Apply ``signal`` (V) to ``stage`` from rest at 0; return ``(command, position)``.

    ``position[k]`` is the reading before ``command[k]`` is applied.
    """
    stage.reset(0.0)
    first = stage.measure()
    after = stage.run(signal)
    return np.asarray(signal, dtype=float), np.concatenate([[first], after[:-1]])


def run_closed_loop(stage, signal, design) -> tuple[np.ndarray, np.ndarray]:
    """
    Run ``design`` (regulating to 0) around ``stage`` with ``signal`` added at the plant input.

    The controller is :class:`cglp_core.runtime.controller.RuntimeController` at the
    stage's rate with its command limited to the stage's saturation; the
    loop is :func:`cglp_core.sim.simulate.simulate` with ``signal`` as the
    feedforward, which is added to the controller output.  Returns
    ``(command, position)``.
    """
    from cglp_core.runtime.controller import RuntimeController
    from cglp_core.sim.simulate import simulate
    limit = stage.config.saturation
    rc = RuntimeController(design, fs=stage.fs, u_min=-limit, u_max=limit)
    signal = np.asarray(signal, dtype=float)
    res = simulate(rc, np.zeros(signal.size), u_ff=signal, plant=stage, y0=0.0,
                   divergence=None, skip_s=0.0)
    return res.u, res.y


def _slowest_decay(model, design, fs: float) -> float:
    """Slowest decay rate (1/s) of the open loop (or of the loop with ``design``)."""
    import control
    if design is None:
        poles = np.asarray(control.poles(model))
        return float(np.min(-poles.real))
    from cglp_core.runtime.discretize import discretize
    from cglp_core.sim.simulate import linear_closed_loop
    loop = linear_closed_loop(discretize(design, fs, 'tustin'), model, fs)
    z = np.linalg.eigvals(np.asarray(loop.A))
    return float(np.min(-np.log(np.abs(z))) * fs)


def auto_amplitude(plan: ExcitationPlan, saturation: float, end_stop: float, model,
                   design=None, ceiling: float = DEFAULT_AMPLITUDE_V) -> float:
    """
    Largest amplitude up to ``ceiling`` V that :func:`check_limits` accepts for ``plan``.

    The predicted peaks scale with the amplitude (the prediction is linear),
    so the limit is read from ``plan``'s prediction and rounded down to 0.01 V.

    Raises
    ------
    ValueError
        Not even 0.01 V fits.

    """
    peaks = predict_peaks(plan, model, design)
    per_volt_x = peaks['position_m'] / plan.amplitude
    per_volt_u = peaks['command_v'] / plan.amplitude
    bound = min(ceiling, saturation if design is None
                else saturation / (per_volt_u * PEAK_MARGIN),
                end_stop / (per_volt_x * PEAK_MARGIN) if per_volt_x > 0 else math.inf)
    amplitude = math.floor(bound * 100.0) / 100.0
    if amplitude < 0.01:
        raise ParameterError(f'no amplitude of at least 0.01 V keeps the predicted peaks times '
                             f'the margin {PEAK_MARGIN:g} within the amplifier limit (saturation) '
                             f'{saturation:g} V and the end stops (end_stop) +/-{end_stop:g} m')
    return amplitude


@dataclass
class IdentificationSetup:
    """
    A planned identification, checked against the stage's limits (:func:`prepare`).

    Attributes
    ----------
    plan : ExcitationPlan
        The excitation.
    design : cglp_core.design.Design or None
        The stabilising controller of a closed-loop run (None: open loop).
    predicted : dict
        Predicted peaks (:func:`predict_peaks`): ``position_m``, ``command_v``.
    automatic : bool
        Whether the amplitude was chosen by :func:`auto_amplitude`.
    settle_time : float
        The transient (s) the plan lets decay after its fade-in period.

    """

    plan: ExcitationPlan
    design: object
    predicted: dict
    automatic: bool
    settle_time: float

    @property
    def closed_loop(self) -> bool:
        return self.design is not None


def prepare(fs: float, excitation: str = 'multisine', amplitude: float | None = None,
            w_min: float = _TWO_PI * 1.0, w_max: float | None = None,
            duration: float = 10.0, closed_loop: bool = False, design=None,
            points: int = 200, seed: int = 0, model=None, *, saturation: float = math.inf,
            end_stop: float = math.inf, check: bool = True) -> IdentificationSetup:
    """
    Plan an identification and refuse it if it would exceed the stage's limits.

    The one planning step of every identification: offline (:func:`identify`),
    the ROS ``identifier`` node (from its parameters, before anything moves)
    and the re-planning from a bag (:func:`estimate_from_record`, with
    ``check=False``: the record exists).

    Parameters
    ----------
    fs : float
        Sample rate, Hz.
    excitation, amplitude, w_min, w_max, duration, closed_loop, design, points, seed, model
        As for :func:`identify`.
    saturation : float
        Amplifier limit, V (inf: none).
    end_stop : float
        Distance from the start position to the end stops, m (inf: none).
    check : bool
        Apply :func:`check_limits` (and choose an automatic amplitude).

    Raises
    ------
    ValueError
        A parameter out of range, or a plan that would exceed the limits
        (the message names the limit).

    """
    from cglp_core.model.plant import stage_model
    model = stage_model() if model is None else model
    if closed_loop and design is None:
        from cglp_core.design import reference_design
        design = reference_design()
    if not closed_loop and design is not None:
        raise ParameterError('design is the controller of a closed-loop run; '
                             'pass closed_loop=True')
    settle_time = 10.0 / _slowest_decay(model, design, fs)
    automatic = amplitude is None
    plan = plan_excitation(fs, excitation, 1.0 if automatic else amplitude, w_min, w_max,
                           duration, points, seed, settle_time)
    if automatic:
        amplitude = auto_amplitude(plan, saturation, end_stop, model, design)
        plan.signal *= amplitude / plan.amplitude
        plan.amplitude = amplitude
    predicted = (check_limits(plan, saturation, end_stop, model, design) if check
                 else predict_peaks(plan, model, design))
    return IdentificationSetup(plan=plan, design=design, predicted=predicted,
                               automatic=automatic, settle_time=settle_time)


def identify(stage, excitation: str = 'multisine', amplitude: float | None = None,
             w_min: float = _TWO_PI * 1.0, w_max: float | None = None,
             duration: float = 10.0, closed_loop: bool = False, design=None,
             points: int = 200, seed: int = 0, model=None) -> FRFData:
    """
    Identify ``stage``'s FRF from command (V) to measured position (m).

    Parameters
    ----------
    stage : stage_sim.physics.Stage
        The emulated stage (``make_stage(preset, fs)``); its rate is the
        identification's.
    excitation : {'multisine', 'chirp', 'noise'}
        Excitation signal (:func:`plan_excitation`).
    amplitude : float, optional
        Peak excitation, V.  Default: :data:`DEFAULT_AMPLITUDE_V`, lowered
        (:func:`auto_amplitude`) as far as the stage's limits require.
    w_min, w_max : float
        Band, rad/s (default 2 pi 1 Hz to 0.4 fs).
    duration : float
        Record length, s.
    closed_loop : bool
        Measure with ``design`` stabilising the stage; the excitation is
        added at the plant input and ``H = S_yd / S_ud``.
    design : cglp_core.design.Design, optional
        The closed-loop controller; default the reference linear PID
        (:func:`cglp_core.design.reference_design`).
    points : int
        Log-spaced frequencies requested.
    seed : int
        Noise seed.
    model : LTI, optional
        Continuous model used to predict the peaks and the transient;
        default :func:`cglp_core.model.plant.stage_model`.

    Returns
    -------
    FRFData
        The estimate (the ZOH plant the controller sees) with coherence;
        ``info`` holds the settings, the predicted and measured peaks, the
        end-stop hits and ``warnings`` (saturation reached, end stop hit).

    Raises
    ------
    ValueError
        A parameter out of range, or a plan that would exceed the stage's
        amplifier limit or end stops (the message names the limit).

    """
    if not all(hasattr(stage, name) for name in ('config', 'fs', 'run', 'kernel')):
        raise ParameterError('stage must be a stage_sim.physics.Stage, '
                             f'got {type(stage).__name__}')
    cfg = stage.config
    setup = prepare(stage.fs, excitation, amplitude, w_min, w_max, duration, closed_loop,
                    design, points, seed, model, saturation=cfg.saturation,
                    end_stop=cfg.end_stop)
    if closed_loop:
        command, position = run_closed_loop(stage, setup.plan.signal, setup.design)
    else:
        command, position = run_open_loop(stage, setup.plan.signal)
    return estimate_record(setup, command, position,
                           setup.plan.signal if closed_loop else None,
                           saturation=cfg.saturation, end_stop_hits=stage.end_stop_hits)


def estimate_record(setup: IdentificationSetup, command, position, excitation=None, *,
                    saturation: float = math.inf, end_stop_hits: int = 0,
                    warnings=()) -> FRFData:
    """
    Estimate the FRF of one identification record and note what may bias it.

    The estimate of every identification, offline (:func:`identify`) and
    from a ROS bag (:mod:`cglp_ros.lab.identify_bag`).

    Parameters
    ----------
    setup : IdentificationSetup
        The plan the record was made with (:func:`prepare`).
    command, position : array_like
        ``u_k`` (V) and ``y_k`` (m), ``y_k`` read before ``u_k`` is applied,
        one per sample of the plan.
    excitation : array_like, optional
        The injected ``d_k`` of a closed-loop record.
    saturation : float
        Amplifier limit, V: a command reaching it is warned about.
    end_stop_hits : int
        End-stop hits the stage reported (warned about).
    warnings : iterable of str
        Further warnings to keep (e.g. samples missing from a bag).

    """
    plan, design = setup.plan, setup.design
    frf = plan.estimate(command, position, excitation=excitation)
    warnings = list(warnings)
    command = np.asarray(command, dtype=float)
    position = np.asarray(position, dtype=float)
    peak_u = float(np.max(np.abs(command)))
    if peak_u >= saturation:
        warnings.append(f'the command reached the amplifier limit {saturation:g} V: '
                        'the estimate is biased')
    if end_stop_hits:
        warnings.append(f'the stage hit an end stop {end_stop_hits} time(s): '
                        'the estimate is biased')
    loop = 'closed-loop' if setup.closed_loop else 'open-loop'
    frf.source = f'identified {loop} {plan.kind}'
    frf.info.update(closed_loop=setup.closed_loop, f_min_hz=plan.lines_hz[0],
                    f_max_hz=plan.lines_hz[-1], fs_hz=plan.fs, points=len(frf),
                    predicted_peak_position_m=setup.predicted['position_m'],
                    predicted_peak_command_v=setup.predicted['command_v'],
                    peak_position_m=float(np.max(np.abs(position - position[0]))),
                    peak_command_v=peak_u, end_stop_hits=int(end_stop_hits),
                    warnings=warnings, amplitude_automatic=setup.automatic,
                    controller=None if design is None else design.element)
    return frf
