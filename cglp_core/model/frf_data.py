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
Measured frequency-response data of a plant, usable wherever a plant model is.

A lab designs on the stage's measured frequency response function (FRF), not
on a fitted model.  :class:`FRFData` holds such a measurement (frequencies in
rad/s, complex response, coherence) and evaluates it at any frequency, so the
design code (:mod:`cglp_core.analysis.loop`, :mod:`cglp_core.design`) takes it in place
of an LTI model: every plant evaluation goes through
:func:`cglp_core.analysis.loop.plant_response`, which accepts it (and python-control's
``FrequencyResponseData``, converted here).

Interpolation
-------------
Between measured points the magnitude is interpolated linearly in log-log
(``log |H|`` against ``log w``) and the unwrapped phase linearly in lin-log
(phase against ``log w``): a straight line on a Bode plot, exact for
asymptotes ``K / (jw)^n`` and second-order accurate elsewhere.

Extrapolation
-------------
Outside the data the response follows the integrator asymptote the edge
decade fits: ``H(w) = K / w^n * exp(j phi)``.

* ``n`` is the least-squares slope of ``20 log10 |H|`` against ``log10 w``
  over the decade of data next to the edge (all of the data if it spans
  less), rounded to a whole number of integrators (``-20 n`` dB/decade).
  Rounding keeps the physical mass line (``n = 2`` above a spring-mass's
  resonance, ``n = 0`` below it) when a lightly damped mode or the
  zero-order hold's roll-off near Nyquist bends the last decade.
* ``K`` is the median of ``|H(w)| w^n`` over that decade, so one resonance
  peak or notch in it does not move the level.
* ``phi`` is the unwrapped measured phase at the edge point, held constant.
  The margins and gains the design reads (crossover, ``G_pre``) need the
  phase only near the crossover, which lies inside the data; the phase
  beyond it is a placeholder, stated as such.

Anything read from the extrapolated range is flagged:
:meth:`FRFData.extrapolated` and :meth:`FRFData.extrapolation_note` say which
frequencies and how; the ``cglp`` commands print the note (e.g. ``G_pre`` at
10 kHz lies above the 5 kHz Nyquist frequency of a 10 kHz identification).

Estimator
---------
:func:`h1_estimate` turns recorded arrays (command, measured position and,
in closed loop, the injected excitation) into an :class:`FRFData` with the
H1 estimator of SPEC section 7 (``scipy.signal.csd``/``welch``/``coherence``).

CSV format
----------
One header line ``freq_hz,re,im,coherence`` then one row per frequency
(Hz, real and imaginary part of the response in the plant's units, m/V for
the stage, and the coherence in [0, 1]); :meth:`FRFData.to_csv` /
:meth:`FRFData.from_csv`.  Reading rejects missing columns, non-numeric,
non-finite or zero entries, coherence outside [0, 1], and frequencies that
are not positive and strictly increasing, with one message naming the file,
the row and the problem.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
import math
import os
import sys

from cglp_core.errors import InputError
import numpy as np

__all__ = ['FRFData', 'Asymptote', 'CSV_COLUMNS', 'COHERENCE_THRESHOLD',
           'MIN_POINTS_BELOW_WC', 'EXCITATIONS', 'MAX_AMPLITUDE_V', 'MAX_DURATION_S',
           'as_frf_data', 'model_response', 'h1_estimate']

#: Columns of the FRF CSV file, in this order.
CSV_COLUMNS = ('freq_hz', 're', 'im', 'coherence')
#: Default coherence below which a design result is warned about.
COHERENCE_THRESHOLD = 0.8
#: Fewest measured points below the crossover a design accepts.
MIN_POINTS_BELOW_WC = 20
#: Excitations of a stage identification (cglp_ros.lab.identify, the identifier node).
EXCITATIONS = ('multisine', 'chirp', 'noise')
#: Largest identification excitation amplitude accepted, V.
MAX_AMPLITUDE_V = 100.0
#: Longest identification record accepted, s.
MAX_DURATION_S = 600.0
#: At most this many points in one FRF (a 1 Hz grid up to 1 MHz fits).
MAX_POINTS = 1_000_000

_TWO_PI = 2.0 * math.pi


def _hz(w: float) -> str:
    return f'{w / _TWO_PI:.6g} Hz'


@dataclass(frozen=True)
class Asymptote:
    """
    Integrator asymptote ``K / w^n * exp(j phase)`` used beyond one edge of the data.

    Attributes
    ----------
    integrators : int
        ``n`` (negative for differentiators): the slope is ``-20 n`` dB/decade.
    gain : float
        ``K`` in the plant's units times (rad/s)^n.
    phase : float
        Constant phase, rad (the unwrapped measured phase at the edge).
    fitted_slope_db_per_decade : float
        The least-squares slope before rounding to ``-20 n``.
    w_from, w_to : float
        The range of data it was fitted on, rad/s.
    edge : float
        The measured frequency it continues from, rad/s.

    """

    integrators: int
    gain: float
    phase: float
    fitted_slope_db_per_decade: float
    w_from: float
    w_to: float
    edge: float

    def response(self, w) -> np.ndarray:
        """Return the asymptote at ``w`` rad/s (> 0)."""
        w = np.asarray(w, dtype=float)
        return self.gain * w ** (-float(self.integrators)) * np.exp(1j * self.phase)

    def describe(self) -> str:
        """One phrase: the slope, the fit range and the held phase (shown in (-360, 0] deg)."""
        return (f'{-20 * self.integrators:+d} dB/decade ({self.integrators} integrator(s); '
                f'fitted slope {self.fitted_slope_db_per_decade:+.1f} dB/decade over '
                f'{self.w_from / _TWO_PI:.4g}-{self.w_to / _TWO_PI:.4g} Hz), phase held at '
                f'{-(-math.degrees(self.phase) % 360.0):.1f} deg')


def _fit_asymptote(w: np.ndarray, log_mag: np.ndarray, phase: np.ndarray, high: bool
                   ) -> Asymptote:
    """Fit the integrator asymptote of the decade next to the high (or low) edge."""
    if high:
        sel = w >= w[-1] / 10.0
        edge_index = -1
    else:
        sel = w <= w[0] * 10.0
        edge_index = 0
    ws, lm = w[sel], log_mag[sel]
    if ws.size >= 2:
        slope = float(np.polyfit(np.log10(ws), 20.0 * lm / math.log(10.0), 1)[0])
    else:
        slope = 0.0
    n = int(round(-slope / 20.0))
    gain = float(np.exp(np.median(lm + n * np.log(ws))))
    return Asymptote(integrators=n, gain=gain, phase=float(phase[edge_index]),
                     fitted_slope_db_per_decade=slope, w_from=float(ws[0]),
                     w_to=float(ws[-1]), edge=float(w[edge_index]))


def _point(i: int) -> str:
    return f'point {i}'


def _check_data(freq_hz, response, coherence, where=_point) -> None:
    """Raise ValueError naming the first bad entry (``where(i)`` names entry ``i``)."""
    n = freq_hz.size
    if n < 2:
        raise InputError(f'an FRF needs at least 2 frequencies, got {n}')
    if n > MAX_POINTS:
        raise InputError(f'an FRF may have at most {MAX_POINTS} frequencies, got {n}')
    for name, values in (('freq_hz', freq_hz), ('re', response.real), ('im', response.imag),
                         ('coherence', coherence)):
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            i = int(bad[0])
            raise InputError(f'non-finite {name} ({float(values[i])!r}) at {where(i)}')
    bad = np.flatnonzero(freq_hz <= 0.0)
    if bad.size:
        raise InputError(f'frequencies must be > 0 Hz: freq_hz = {freq_hz[bad[0]]!r} at '
                         f'{where(int(bad[0]))}')
    step = np.diff(freq_hz)
    dup = np.flatnonzero(step == 0.0)
    if dup.size:
        i = int(dup[0])
        raise InputError(f'duplicate frequency {freq_hz[i]:g} Hz at {where(i)} and '
                         f'{where(i + 1)}')
    down = np.flatnonzero(step < 0.0)
    if down.size:
        i = int(down[0])
        raise InputError(f'frequencies must increase (non-monotonic): {freq_hz[i + 1]:g} Hz '
                         f'at {where(i + 1)} follows {freq_hz[i]:g} Hz at {where(i)}')
    zero = np.flatnonzero(response == 0.0)
    if zero.size:
        raise InputError(f'zero response at {where(int(zero[0]))}: the magnitude is '
                         'interpolated in log-log')
    bad = np.flatnonzero((coherence < 0.0) | (coherence > 1.0))
    if bad.size:
        i = int(bad[0])
        raise InputError(f'coherence must lie in [0, 1], got {coherence[i]!r} at {where(i)}')


class FRFData:
    """
    A plant's frequency response at measured frequencies (see the module notes).

    Parameters
    ----------
    omega : array_like
        Frequencies, rad/s, positive and strictly increasing (at least 2).
    response : array_like of complex
        Response at ``omega`` in the plant's units (m/V for the stage).
    coherence : array_like, optional
        Coherence in [0, 1] at ``omega``; default 1 (data computed from a
        model).
    fs : float, optional
        Sample rate of the identification, Hz, if the data were measured by a
        sampled system (then its Nyquist frequency bounds the data).
    source : str
        Where the data come from (a file name, ``'identified nominal
        open-loop multisine'``, ...), used in messages.
    info : dict, optional
        Free-form metadata (identification settings).

    Raises
    ------
    ValueError
        Arrays of different lengths, or any entry rejected by the rules of
        the module notes (the message names the point).

    """

    def __init__(self, omega, response, coherence=None, fs: float | None = None,
                 source: str = '', info: dict | None = None):
        omega = np.array(omega, dtype=float).ravel()
        response = np.array(response, dtype=complex).ravel()
        coherence = (np.ones(omega.size) if coherence is None
                     else np.array(coherence, dtype=float).ravel())
        if not omega.size == response.size == coherence.size:
            raise InputError(f'omega, response and coherence must have the same length, got '
                             f'{omega.size}, {response.size}, {coherence.size}')
        _check_data(omega / _TWO_PI, response, coherence)
        if fs is not None:
            fs = float(fs)
            if not math.isfinite(fs) or fs <= 0.0:
                raise InputError(f'fs must be a finite rate > 0 Hz, got {fs!r}')
        self.omega = omega
        self.response = response
        self.coherence = coherence
        self.fs = fs
        self.source = str(source)
        self.info = dict(info or {})
        self._log_w = np.log(omega)
        self._log_mag = np.log(np.abs(response))
        self._phase = np.unwrap(np.angle(response))
        self.high_asymptote = _fit_asymptote(omega, self._log_mag, self._phase, high=True)
        self.low_asymptote = _fit_asymptote(omega, self._log_mag, self._phase, high=False)
        for arr in (self.omega, self.response, self.coherence):
            arr.setflags(write=False)

    # ------------------------------------------------------------ views
    @property
    def freq_hz(self) -> np.ndarray:
        """Return the measured frequencies in Hz."""
        return self.omega / _TWO_PI

    @property
    def w_min(self) -> float:
        """Lowest measured frequency, rad/s."""
        return float(self.omega[0])

    @property
    def w_max(self) -> float:
        """Highest measured frequency, rad/s."""
        return float(self.omega[-1])

    def __len__(self) -> int:
        return self.omega.size

    def __repr__(self) -> str:
        name = f' {self.source!r}' if self.source else ''
        return (f'FRFData({len(self)} points{name}, {self.w_min / _TWO_PI:.4g}-'
                f'{self.w_max / _TWO_PI:.4g} Hz)')

    # ------------------------------------------------------------ evaluation
    def response_at(self, w) -> np.ndarray:
        """
        Return the response at ``w`` rad/s (> 0): interpolated inside, asymptote outside.

        Returns
        -------
        ndarray of complex, the shape of ``w``.

        """
        w = np.asarray(w, dtype=float)
        flat = np.atleast_1d(w).ravel()
        if not np.all(flat > 0.0):
            raise InputError('FRF data are evaluated at frequencies > 0 rad/s only')
        out = np.empty(flat.size, dtype=complex)
        below = flat < self.omega[0]
        above = flat > self.omega[-1]
        inside = ~(below | above)
        lw = np.log(flat[inside])
        out[inside] = (np.exp(np.interp(lw, self._log_w, self._log_mag))
                       * np.exp(1j * np.interp(lw, self._log_w, self._phase)))
        out[below] = self.low_asymptote.response(flat[below])
        out[above] = self.high_asymptote.response(flat[above])
        return out.reshape(w.shape)

    def __call__(self, s):
        """``H(s)`` on the imaginary axis (``s = jw``), as an LTI model is called."""
        s = np.asarray(s, dtype=complex)
        if np.any(s.real != 0.0):
            raise InputError('FRF data are defined on the imaginary axis only (s = jw)')
        return self.response_at(s.imag)

    def extrapolated(self, w) -> np.ndarray:
        """Tell where ``w`` (rad/s) lies outside the measured range (True there)."""
        w = np.asarray(w, dtype=float)
        return (w < self.omega[0]) | (w > self.omega[-1])

    def extrapolation_note(self, frequencies: dict) -> str | None:
        """
        One sentence for the results read outside the data, or None.

        Parameters
        ----------
        frequencies : dict
            ``{label: w}`` (rad/s) of the results to check, e.g.
            ``{'G_pre': W_HIGH, 'wc': design.wc}``.

        """
        parts = []
        for label, w in frequencies.items():
            w = float(w)
            if w > self.omega[-1]:
                where = f'above the last measured frequency {_hz(self.w_max)}'
                if self.fs is not None and w > math.pi * self.fs:
                    where += f' and the Nyquist frequency {self.fs / 2:g} Hz of the identification'
                parts.append(f'{label} at {_hz(w)} lies {where}: extrapolated with the '
                             f'asymptote {self.high_asymptote.describe()}')
            elif w < self.omega[0]:
                parts.append(f'{label} at {_hz(w)} lies below the first measured frequency '
                             f'{_hz(self.w_min)}: extrapolated with the asymptote '
                             f'{self.low_asymptote.describe()}')
        if not parts:
            return None
        name = f' {self.source}' if self.source else ''
        return f'FRF data{name}: ' + '; '.join(parts)

    def coherence_at(self, w: float) -> float:
        """
        Coherence at ``w`` rad/s: interpolated in log frequency inside the data.

        Outside the data, the median coherence of the decade the asymptote is
        fitted on: that is the data the extrapolated value rests on.
        """
        w = float(w)
        if w > self.omega[-1]:
            a = self.high_asymptote
            sel = (self.omega >= a.w_from) & (self.omega <= a.w_to)
            return float(np.median(self.coherence[sel]))
        if w < self.omega[0]:
            a = self.low_asymptote
            sel = (self.omega >= a.w_from) & (self.omega <= a.w_to)
            return float(np.median(self.coherence[sel]))
        return float(np.interp(math.log(w), self._log_w, self.coherence))

    def coherence_warnings(self, frequencies: dict, threshold: float = COHERENCE_THRESHOLD
                           ) -> list[str]:
        """Warnings for each ``{label: w}`` (rad/s) whose coherence is below ``threshold``."""
        if not 0.0 <= float(threshold) <= 1.0:
            raise InputError(f'threshold must lie in [0, 1], got {threshold!r}')
        out = []
        for label, w in frequencies.items():
            c = self.coherence_at(w)
            if c < threshold:
                how = ' (median of the decade the extrapolation rests on)' \
                    if self.extrapolated(w) else ''
                out.append(f'coherence {c:.3f} < {threshold:g} at {label} = {_hz(w)}{how}')
        return out

    def points_below(self, w: float) -> int:
        """Count the measured frequencies below ``w`` rad/s."""
        return int(np.count_nonzero(self.omega < float(w)))

    def check_points_below(self, wc: float, minimum: int = MIN_POINTS_BELOW_WC) -> None:
        """Raise ValueError if fewer than ``minimum`` measured points lie below ``wc`` rad/s."""
        n = self.points_below(wc)
        if n < minimum:
            raise InputError(f'only {n} measured point(s) below the crossover {_hz(wc)}; '
                             f'a design on FRF data needs at least {minimum}')

    # ------------------------------------------------------------ conversions
    @classmethod
    def from_model(cls, plant, omega, source: str = 'model', fs: float | None = None
                   ) -> 'FRFData':
        """
        Sample a model at ``omega``.

        Any plant :func:`cglp_core.analysis.loop.plant_response` takes.
        """
        omega = np.asarray(omega, dtype=float)
        data = as_frf_data(plant)
        response = data.response_at(omega) if data is not None else model_response(plant, omega)
        return cls(omega, response, fs=fs, source=source)

    @classmethod
    def from_frd(cls, frd, source: str = 'FrequencyResponseData') -> 'FRFData':
        """Convert a SISO ``control.FrequencyResponseData`` (coherence taken as 1)."""
        if frd.ninputs != 1 or frd.noutputs != 1:
            raise InputError('only single-input single-output frequency response data')
        return cls(np.asarray(frd.omega, dtype=float),
                   np.asarray(frd.complex, dtype=complex).reshape(-1), source=source)

    def to_frd(self):
        """
        Return the data as ``control.FrequencyResponseData``.

        That class interpolates its own way.
        """
        import control
        return control.frd(self.response, self.omega)

    def to_csv(self, path) -> str:
        """Write the CSV file (module notes); returns the path."""
        with open(path, 'w', newline='') as fh:
            writer = csv.writer(fh, lineterminator='\n')
            writer.writerow(CSV_COLUMNS)
            for f, h, c in zip(self.freq_hz, self.response, self.coherence):
                writer.writerow([repr(float(f)), repr(float(h.real)), repr(float(h.imag)),
                                 repr(float(c))])
        return str(path)

    @classmethod
    def from_csv(cls, path, fs: float | None = None) -> 'FRFData':
        """
        Read the CSV file (module notes).

        Raises
        ------
        ValueError
            One line naming the file and the problem: missing file or columns,
            a non-numeric or non-finite entry, coherence outside [0, 1],
            non-monotonic or duplicate frequencies.

        """
        if os.path.exists(path) and not os.path.isfile(path):   # a FIFO would block the read
            raise InputError(f'{path}: not a regular file (an FRF file is CSV text)')
        try:
            with open(path, newline='') as fh:
                rows = list(csv.reader(fh))
        except OSError as exc:
            raise InputError(f'{path}: cannot read the FRF file ({exc.strerror})') from None
        except (UnicodeDecodeError, csv.Error) as exc:
            raise InputError(f'{path}: not a CSV text file ({exc})') from None
        rows = [r for r in rows if any(cell.strip() for cell in r)]
        if not rows:
            raise InputError(f'{path}: empty file; expected the header '
                             f'{",".join(CSV_COLUMNS)}')
        header = [cell.strip() for cell in rows[0]]
        missing = [c for c in CSV_COLUMNS if c not in header]
        if missing:
            raise InputError(f'{path}: missing column(s) {", ".join(missing)} (header has '
                             f'{", ".join(header) or "nothing"}; expected '
                             f'{",".join(CSV_COLUMNS)})')
        index = [header.index(c) for c in CSV_COLUMNS]
        values = np.empty((len(rows) - 1, 4))
        for k, row in enumerate(rows[1:]):
            line = k + 2
            if len(row) < len(header):
                raise InputError(f'{path}: row {line} has {len(row)} field(s), the header '
                                 f'{len(header)}')
            for j, (col, i) in enumerate(zip(CSV_COLUMNS, index)):
                try:
                    values[k, j] = float(row[i])
                except ValueError:
                    raise InputError(f'{path}: row {line}: {col} = {row[i].strip()!r} is not '
                                     'a number') from None
        response = np.empty(values.shape[0], dtype=complex)
        response.real, response.imag = values[:, 1], values[:, 2]   # inf stays in its part
        try:
            # rows named as the file numbers them (header = row 1)
            _check_data(values[:, 0], response, values[:, 3], where=lambda i: f'row {i + 2}')
        except ValueError as exc:
            raise InputError(f'{path}: {exc}') from None
        data = cls(values[:, 0] * _TWO_PI, response, values[:, 3], fs=fs, source=str(path))
        return data

    # ------------------------------------------------------------ plot
    def plot(self, path=None, reference=None, reference_label: str = 'model',
             title: str | None = None,
             format: str | None = None):  # noqa: A002 (public keyword, passed to savefig)
        """
        Bode magnitude, phase and coherence, optionally against a reference plant.

        Parameters
        ----------
        path : str or Path, optional
            Write the figure there (PNG by the suffix) and close it.
        reference : plant, optional
            Any plant :func:`cglp_core.analysis.loop.plant_response` takes (e.g. the
            ZOH-sampled model, a discrete ``control.TransferFunction``),
            drawn as a line at the same frequencies.
        reference_label : str
            Legend label of the reference line.
        title : str, optional
            Figure title (none by default).
        format : str, optional
            Image format for ``savefig`` (default: from the suffix of ``path``).

        Returns
        -------
        matplotlib.figure.Figure

        """
        import matplotlib
        if path is not None:
            matplotlib.use('Agg')
        import matplotlib.pyplot as plt
        f = self.freq_hz
        fig, ax = plt.subplots(3, 1, sharex=True, figsize=(7, 8),
                               gridspec_kw={'height_ratios': [3, 2, 1.3]})
        if reference is not None:
            data = as_frf_data(reference)
            ref = data.response_at(self.omega) if data is not None else \
                model_response(reference, self.omega)
            ax[0].semilogx(f, 20 * np.log10(np.abs(ref)), '-', color='k', lw=1.2,
                           label=reference_label)
            ax[1].semilogx(f, np.degrees(np.unwrap(np.angle(ref))), '-', color='k', lw=1.2)
        label = self.source or 'FRF data'
        ax[0].semilogx(f, 20 * np.log10(np.abs(self.response)), '.', ms=3, color='C0',
                       label=label)
        ax[1].semilogx(f, np.degrees(self._phase), '.', ms=3, color='C0')
        ax[2].semilogx(f, self.coherence, '.', ms=3, color='C0')
        ax[0].set_ylabel('magnitude [dB]')
        ax[0].legend(fontsize=8)
        ax[1].set_ylabel('phase [deg]')
        ax[2].set_ylabel('coherence')
        ax[2].set_ylim(0, 1.05)
        ax[2].set_xlabel('frequency [Hz]')
        for a in ax:
            a.grid(True, which='both', alpha=0.3)
        if title:
            fig.suptitle(title)
        fig.tight_layout()
        if path is not None:
            fig.savefig(path, dpi=100, format=format)
            plt.close(fig)
        return fig


def as_frf_data(plant) -> FRFData | None:
    """
    ``plant`` as :class:`FRFData` if it is frequency-response data, else None.

    Accepts :class:`FRFData` (returned as is) and a SISO
    ``control.FrequencyResponseData`` (converted; coherence 1).
    """
    if isinstance(plant, FRFData):
        return plant
    control = sys.modules.get('control')   # an FRD object implies control is imported
    if control is not None and isinstance(plant, control.FrequencyResponseData):
        return FRFData.from_frd(plant)
    return None


def _signal(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim != 1 or not np.all(np.isfinite(a)):
        raise InputError(f'{name} must be a one-dimensional array of finite samples')
    return a


def h1_estimate(command, position, fs: float, excitation=None, nperseg: int | None = None,
                window='hann', noverlap: int | None = None, freqs_hz=None, skip: int = 0,
                source: str = '') -> FRFData:
    """
    H1 estimate of the plant from recorded command and position (SPEC section 7).

    Open loop (``excitation`` None): ``H = S_uy / S_uu`` with coherence
    ``|S_uy|^2 / (S_uu S_yy)``.  Closed loop (``excitation`` = the signal ``d``
    added at the plant input): ``H = S_dy / S_du``, the ratio of process
    sensitivity to input sensitivity, unbiased by the feedback; the
    coherence is the smaller of ``coh(d, y)`` and ``coh(d, u)``, since either
    path's noise corrupts the ratio.  Spectra come from ``scipy.signal.csd``,
    ``welch`` and ``coherence`` with the same segments.

    Parameters
    ----------
    command : array_like
        Actuator command ``u_k`` (V) applied over sample ``k`` (zero-order hold).
    position : array_like
        Measured position ``y_k`` (m), read *before* ``u_k`` is applied (the
        order a sampled controller sees), so the estimate is the ZOH plant
        ``G_zoh(e^{jwT})``.  A one-sample misalignment would add ``wT`` of
        phase lag.
    fs : float
        Sample rate, Hz.
    excitation : array_like, optional
        The injected ``d`` for a closed-loop record.
    nperseg : int, optional
        Segment length (default ``min(len, 2**14)``).  For a periodic
        excitation give one period with ``window='boxcar'`` and
        ``noverlap=0``: the excited lines then fall exactly on bins (no
        leakage) and each period is one average.
    window, noverlap
        As for ``scipy.signal.welch``.
    freqs_hz : array_like, optional
        Return only the bins nearest these frequencies (the excited lines).
        Default: every bin in (0, fs/2) whose input spectrum is excited
        (above 1e-10 of its peak).
    skip : int
        Samples discarded at the start (transient).
    source : str
        Label for the result.

    Returns
    -------
    FRFData
        With ``fs`` set and ``info`` recording the estimator settings.

    Raises
    ------
    ValueError
        Arrays of unequal length, non-finite samples, a record shorter than
        two segments after ``skip``, or an unexcited requested frequency.

    """
    from scipy.signal import coherence, csd, welch
    fs = float(fs)
    if not math.isfinite(fs) or fs <= 0.0:
        raise InputError(f'fs must be a finite rate > 0 Hz, got {fs!r}')
    u = _signal(command, 'command')
    y = _signal(position, 'position')
    d = None if excitation is None else _signal(excitation, 'excitation')
    if y.size != u.size or (d is not None and d.size != u.size):
        sizes = [u.size, y.size] + ([] if d is None else [d.size])
        raise InputError(f'command, position (and excitation) must have the same length, got '
                         f'{sizes}')
    skip = int(skip)
    if not 0 <= skip < u.size:
        raise InputError(f'skip must lie in [0, {u.size}) samples, got {skip}')
    u, y = u[skip:], y[skip:]
    d = None if d is None else d[skip:]
    nperseg = min(u.size, 2 ** 14) if nperseg is None else int(nperseg)
    if nperseg < 8 or u.size < 2 * nperseg:
        raise InputError(f'the record after skip ({u.size} samples) must hold at least two '
                         f'segments of nperseg = {nperseg} (>= 8) samples for a coherence')
    kw = {'fs': fs, 'window': window, 'nperseg': nperseg, 'noverlap': noverlap}
    ref = u if d is None else d
    freq, p_ref = welch(ref, **kw)
    _, p_ref_y = csd(ref, y, **kw)
    # unexcited bins divide 0 by 0; they are dropped below
    with np.errstate(invalid='ignore', divide='ignore'):
        if d is None:
            h = p_ref_y / p_ref
            _, coh = coherence(u, y, **kw)
        else:
            _, p_du = csd(d, u, **kw)
            h = p_ref_y / p_du
            coh = np.minimum(coherence(d, y, **kw)[1], coherence(d, u, **kw)[1])
    excited = p_ref > 1e-10 * np.max(p_ref)
    if freqs_hz is None:
        idx = np.flatnonzero(excited & (freq > 0.0) & (freq < fs / 2))
    else:
        want = np.atleast_1d(np.asarray(freqs_hz, dtype=float))
        idx = np.unique(np.clip(np.round(want / (freq[1] - freq[0])).astype(int), 0,
                                freq.size - 1))
        if np.any(~excited[idx]) or np.any(freq[idx] <= 0.0):
            bad = freq[idx][~excited[idx] | (freq[idx] <= 0.0)]
            raise InputError(f'requested frequencies not excited in the record: '
                             f'{", ".join(f"{v:g}" for v in bad[:5])} Hz')
    overlap = nperseg // 2 if noverlap is None else int(noverlap)
    info = {'estimator': 'H1' if d is None else 'S_yd/S_ud', 'nperseg': nperseg,
            'window': window if isinstance(window, str) else 'custom',
            'averages': 1 + (u.size - nperseg) // (nperseg - overlap),
            'skip': skip, 'closed_loop': d is not None}
    return FRFData(_TWO_PI * freq[idx], h[idx], np.clip(coh[idx], 0.0, 1.0), fs=fs,
                   source=source, info=info)


def model_response(plant, w) -> np.ndarray:
    """
    Frequency response of a plant *model* at ``w`` rad/s (no FRF data).

    A continuous python-control LTI model is evaluated at ``s = jw``, a discrete
    one at ``z = exp(jw dt)`` (only below its Nyquist frequency), ``(num, den)``
    in ``s`` as polynomials.  :func:`cglp_core.analysis.loop.plant_response`
    adds FRF data on top.
    """
    w = np.atleast_1d(np.asarray(w, dtype=float))
    if isinstance(plant, tuple):
        num, den = plant
        s = 1j * w
        return np.polyval(num, s) / np.polyval(den, s)
    dt = getattr(plant, 'dt', 0)
    if dt is True:
        raise InputError('a discrete plant needs a numeric sample time dt to be evaluated')
    # dt = 0 (continuous) or None (unspecified: python-control treats it as either)
    if dt and np.any(w > np.pi / dt * (1.0 + 1e-12)):
        # Above Nyquist a sampled response repeats (at 1/dt it equals the DC gain), which
        # the design procedures would read as spurious crossovers and a wrong G_pre.
        raise InputError(f'a discrete plant is evaluated only below its Nyquist frequency '
                         f'{0.5 / dt:g} Hz, asked for {np.max(w) / (2 * np.pi):g} Hz; to design '
                         'on it, sample it below Nyquist with cglp_core.model.frf_data.FRFData.'
                         'from_model (asymptote beyond the data)')
    point = np.exp(1j * w * float(dt)) if dt else 1j * w
    if hasattr(plant, 'freqresp') and not callable(plant):      # scipy.signal LTI
        return np.asarray(plant.freqresp(w)[1], dtype=complex).reshape(w.shape)
    if not callable(plant):
        raise InputError(f'plant must be an LTI model, (num, den), frequency-response data or '
                         f'a callable of s = jw; got {type(plant).__name__}')
    response = np.asarray(plant(point), dtype=complex)
    return response.reshape(w.shape)
