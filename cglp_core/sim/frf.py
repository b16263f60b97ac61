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
Frequency-response verification of a discretized reset element against its DF.

The element (a :class:`~cglp_core.model.reset_system.ResetSystem`: CI, GCI, FORE,
GFORE, SORE, GSORE, CgLp-GFORE, CgLp-GSORE) is discretized at ``fs``
(:func:`cglp_core.runtime.discretize.discretize`) and driven through the same kernel
the real-time controller runs (no saturation).  The frequency response is
estimated with the H1 estimator ``H1 = P_xy / P_xx`` (``scipy.signal.csd``
and ``welch``) and the coherence (``scipy.signal.coherence``), and compared
with the sinusoidal-input describing function of SPEC section 2.

Excitation
----------
A reset element is homogeneous (``e -> k e`` gives ``u -> k u``: the reset
instants depend only on the sign of ``e``), so the amplitude does not matter;
1 is used.  It is *not* additive, so its response to a broadband signal is
not the sine DF: a chirp or noise resets at the zero crossings of the whole
signal, not of each frequency component.  The default excitation is
therefore **stepped sines**: one sine per frequency, run until periodic steady
state, then ``P_xy / P_xx`` at the excitation frequency over whole periods
(boxcar window, so the sine sits exactly on a bin and the odd harmonics the
resets create fall on other bins).  That estimate is the first harmonic of
the steady-state response, which is what the DF predicts; the coherence at
the bin is ~1 when the response is periodic and stationary.  ``'chirp'``
(logarithmic) and ``'noise'`` (uniform white) are available to show how far
a broadband estimate departs from the DF (their coherence drops where the
resets spread power across frequencies).

Each stepped-sine frequency is rounded so a period is a whole, even number
of samples, and the sine is started half a sample after a zero crossing
(``sin(w (k + 1/2) T)``), so every zero crossing lies between two samples
and the sampled reset is consistently half a sample late.

Agreement with the DF (:data:`DF_TOLERANCE`): up to ``fs/20`` (500 Hz at
10 kHz) the stepped-sine estimate matches the DF within 0.3 dB and 1.5 deg
(measured: <= 0.2 dB, <= 1 deg for every element at gamma in [0, 1]; at
``fs/10`` up to 0.6 dB and 5 deg).  The residual is discretization, not
estimation: the sampled reset acts half a sample after the crossing (``w T/2``
of reset phase: 1.8 deg at 100 Hz, 9 deg at 500 Hz, of which the output sees
a fraction) and Tustin warps frequency by about ``(w T)^2/12``.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

from cglp_core.errors import ParameterError
from cglp_core.model import elements as el
from cglp_core.model.describing_function import describing_function
from cglp_core.model.reset_system import ResetSystem
from cglp_core.runtime.discretize import discretize
import numpy as np

__all__ = ['FRF_ELEMENTS', 'EXCITATIONS', 'DF_TOLERANCE', 'make_element', 'FRFResult',
           'estimate_frf', 'element_response']

FRF_ELEMENTS = ('ci', 'gci', 'fore', 'gfore', 'sore', 'gsore', 'cglp-gfore', 'cglp-gsore')
EXCITATIONS = ('stepped-sine', 'chirp', 'noise')
#: Stated agreement of the stepped-sine H1 estimate with the DF up to fs/20
#: where the coherence is >= 0.99: (gain dB, phase deg).
DF_TOLERANCE = (0.3, 1.5)


def make_element(element: str, gamma: float = 0.0, wr: float = 2 * math.pi * 100.0,
                 wf: float | None = None, beta: float = 1.0) -> ResetSystem:
    """
    One reset element by name (frequencies in rad/s; ``wf`` default ``10 wr``).

    ``ci`` and ``fore``/``sore`` are the full-reset elements (``gamma`` unused).
    """
    if element not in FRF_ELEMENTS:
        raise ParameterError(f'element must be one of {", ".join(FRF_ELEMENTS)}; got {element!r}')
    wf = 10.0 * wr if wf is None else wf
    if element == 'ci':
        return el.clegg_integrator()
    if element == 'gci':
        return el.generalized_ci(gamma)
    if element == 'fore':
        return el.fore(wr)
    if element == 'gfore':
        return el.gfore(wr, gamma)
    if element == 'sore':
        return el.sore(wr, beta)
    if element == 'gsore':
        return el.gsore(wr, beta, gamma)
    if element == 'cglp-gfore':
        return el.cglp_gfore(wr, wf, gamma)
    return el.cglp_gsore(wr, wf, gamma, beta)


def element_response(system: ResetSystem, e, fs: float = 10e3, method: str = 'tustin',
                     backend: str = 'auto') -> np.ndarray:
    """Output of the discretized ``system`` (reset rule of the runtime kernel) for input ``e``."""
    from cglp_core._jit import jit, numba_available
    from cglp_core.runtime.controller import controller_run, pack_controller
    dc = discretize(system, fs, method)
    M, p, s = pack_controller(dc)
    e = np.ascontiguousarray(e, dtype=float)
    out = np.empty(e.size)
    run = jit(controller_run) if backend != 'python' and numba_available() else controller_run
    run(M, p, s, e, np.zeros(e.size), out)
    return out


@dataclass
class FRFResult:
    """
    Estimated frequency response and the DF at the same frequencies.

    Attributes
    ----------
    freq_hz : ndarray
    h1 : ndarray of complex
        H1 estimate.
    coherence : ndarray
    df : ndarray of complex
        Describing function.
    excitation : str
    element : str
    gamma : float
    fs : float

    """

    freq_hz: np.ndarray
    h1: np.ndarray
    coherence: np.ndarray
    df: np.ndarray
    excitation: str
    element: str = ''
    gamma: float = float('nan')
    fs: float = 10e3

    @staticmethod
    def _db(h):
        return 20.0 * np.log10(np.abs(h))

    def gain_error_db(self) -> np.ndarray:
        return self._db(self.h1) - self._db(self.df)

    def phase_error_deg(self) -> np.ndarray:
        return np.degrees(np.angle(self.h1 / self.df))

    def table(self) -> list:
        """Rows ``{freq_hz, h1_gain_db, h1_phase_deg, df_gain_db, df_phase_deg, coherence}``."""
        rows = []
        for f, h, d, c in zip(self.freq_hz, self.h1, self.df, self.coherence):
            rows.append({'freq_hz': float(f), 'h1_gain_db': float(self._db(h)),
                         'h1_phase_deg': float(np.degrees(np.angle(h))),
                         'df_gain_db': float(self._db(d)),
                         'df_phase_deg': float(np.degrees(np.angle(d))),
                         'coherence': float(c)})
        return rows

    def plot(self, path: str) -> None:
        """Write a PNG: gain and phase (DF line, estimate markers) and coherence."""
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(3, 1, sharex=True, figsize=(7, 8))
        ax[0].semilogx(self.freq_hz, self._db(self.df), '-', label='DF')
        ax[0].semilogx(self.freq_hz, self._db(self.h1), 'o', mfc='none',
                       label=f'H1 ({self.excitation})')
        ax[0].set_ylabel('gain [dB]')
        ax[0].legend()
        ax[1].semilogx(self.freq_hz, np.degrees(np.angle(self.df)), '-')
        ax[1].semilogx(self.freq_hz, np.degrees(np.angle(self.h1)), 'o', mfc='none')
        ax[1].set_ylabel('phase [deg]')
        ax[2].semilogx(self.freq_hz, self.coherence, 'o-')
        ax[2].set_ylabel('coherence')
        ax[2].set_ylim(0, 1.05)
        ax[2].set_xlabel('frequency [Hz]')
        for a in ax:
            a.grid(True, which='both', alpha=0.3)
        fig.suptitle(f'{self.element} gamma = {self.gamma:g}: H1 estimate vs DF')
        fig.tight_layout()
        fig.savefig(path, dpi=100)
        plt.close(fig)


def _stepped_sine(system, freqs, fs, amplitude, periods, settle, method, backend):
    from scipy.signal import coherence, csd, welch
    f_out, h1, coh = [], [], []
    for f in freqs:
        n_per = max(4, 2 * int(round(fs / f / 2)))   # even: no crossing on a sample
        f_exact = fs / n_per
        # settle: enough periods and at least 10 time constants of the slowest pole
        ev = np.linalg.eigvals(system.A)
        slow = np.min(np.abs(ev.real[ev.real < 0])) if np.any(ev.real < 0) else 2 * np.pi * f
        n_settle = max(settle * n_per, int(math.ceil(10.0 / slow * fs / n_per)) * n_per)
        n_seg = 4 * n_per
        segments = max(periods // 4, 2)
        n = n_settle + segments * n_seg
        k = np.arange(n)
        x = amplitude * np.sin(2 * np.pi * f_exact * (k + 0.5) / fs)
        y = element_response(system, x, fs, method, backend)
        xs, ys = x[n_settle:], y[n_settle:]
        kw = {'fs': fs, 'window': 'boxcar', 'nperseg': n_seg, 'noverlap': 0, 'detrend': 'constant'}
        fr, pxy = csd(xs, ys, **kw)
        _, pxx = welch(xs, **kw)
        _, cxy = coherence(xs, ys, **kw)
        i = int(np.argmin(np.abs(fr - f_exact)))
        f_out.append(f_exact)
        h1.append(pxy[i] / pxx[i])
        coh.append(cxy[i])
    return np.array(f_out), np.array(h1), np.array(coh)


def _broadband(system, freqs, fs, amplitude, excitation, duration, seed, method, backend):
    from scipy.signal import chirp, coherence, csd, welch
    n = int(round(duration * fs))
    t = np.arange(n) / fs
    if excitation == 'chirp':
        x = amplitude * chirp(t, f0=freqs[0], t1=t[-1], f1=freqs[-1], method='logarithmic')
    else:
        x = np.random.default_rng(seed).uniform(-amplitude, amplitude, n)
    y = element_response(system, x, fs, method, backend)
    skip = min(n // 10, int(fs))
    xs, ys = x[skip:], y[skip:]
    nper = int(2 ** math.ceil(math.log2(max(256, 4 * fs / freqs[0]))))
    nper = min(nper, xs.size)
    kw = {'fs': fs, 'nperseg': nper}
    fr, pxy = csd(xs, ys, **kw)
    _, pxx = welch(xs, **kw)
    _, cxy = coherence(xs, ys, **kw)
    idx = np.array([int(np.argmin(np.abs(fr - f))) for f in freqs])
    return fr[idx], pxy[idx] / pxx[idx], cxy[idx]


def estimate_frf(system: ResetSystem, freqs_hz, fs: float = 10e3,
                 excitation: str = 'stepped-sine', amplitude: float = 1.0,
                 periods: int = 16, settle_periods: int = 8, duration: float = 20.0,
                 seed: int = 0, method: str = 'tustin', backend: str = 'auto',
                 element: str = '', gamma: float = float('nan')) -> FRFResult:
    """
    H1 estimate and coherence of the discretized element, and its DF.

    Parameters
    ----------
    system : ResetSystem
        The reset element to measure.
    freqs_hz : array_like
        Frequencies, Hz, in (0, fs/2).  Stepped sines round them to
        ``fs / N`` with an even number of samples ``N`` per period.
    fs : float
        Sampling frequency, Hz.
    excitation : {'stepped-sine', 'chirp', 'noise'}
        Input signal of the estimate.
    amplitude : float
        Excitation amplitude (> 0; the result does not depend on it).
    periods, settle_periods : int
        Stepped sine: periods averaged (in segments of 4) and discarded first.
    duration : float
        Chirp/noise record length, s.
    seed : int
        Noise seed.
    method : {'tustin', 'zoh'}
        Discretization method (:func:`cglp_core.runtime.discretize.discretize`).
    backend : {'auto', 'numba', 'python'}
        Kernel backend; ``'python'`` never compiles with numba.
    element : str
        Element name stored in the result (default: ``system.name``).
    gamma : float
        Reset value stored in the result (NaN by default).

    """
    if not isinstance(system, ResetSystem):
        raise ParameterError(f'system must be a ResetSystem, got {type(system).__name__}')
    if excitation not in EXCITATIONS:
        raise ParameterError(f'excitation must be one of {", ".join(EXCITATIONS)}; '
                             f'got {excitation!r}')
    fs = float(fs)
    if not math.isfinite(fs) or fs <= 0:
        raise ParameterError(f'fs must be a finite frequency > 0 Hz, got {fs!r}')
    freqs = np.atleast_1d(np.asarray(freqs_hz, dtype=float))
    if freqs.ndim != 1 or freqs.size == 0 or not np.all(np.isfinite(freqs)) \
            or np.any(freqs <= 0) or np.any(freqs >= fs / 2):
        raise ParameterError(f'freqs_hz must be frequencies in (0, fs/2 = {fs / 2:g}) Hz')
    if not (math.isfinite(amplitude) and amplitude > 0):
        raise ParameterError(f'amplitude must be a finite number > 0, got {amplitude!r}')
    if excitation == 'stepped-sine':
        f, h1, coh = _stepped_sine(system, np.sort(freqs), fs, amplitude, int(periods),
                                   int(settle_periods), method, backend)
    else:
        if not (math.isfinite(duration) and duration * fs >= 1024):
            raise ParameterError(f'duration must give at least 1024 samples, got {duration!r} s')
        f, h1, coh = _broadband(system, np.sort(freqs), fs, amplitude, excitation, duration,
                                seed, method, backend)
    df = describing_function(system, 2 * np.pi * f)
    return FRFResult(freq_hz=f, h1=h1, coherence=coh, df=df, excitation=excitation,
                     element=element or system.name, gamma=gamma, fs=fs)
