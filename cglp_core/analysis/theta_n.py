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
theta_N: a frequency-domain stability test of a reset loop from FRFs alone (SPEC section 9).

Hosseini, Kostic & HosseinNia (IEEE TCST 2026).  The loop is written as
``C_pre -> [R beside C_par] -> C_pos -> P`` with ``R`` a strictly proper
*first-order* reset element (one state: the reset integrator, FORE/GFORE),
``C_R(jw) = C (jw - A)^-1 B`` its base-linear FRF and ``C_s`` the shaping
filter in the reset-trigger path (1 without one).  With
``L = C_pre C_pos P``::

    M1 = 1 + L (C_R + C_par)
    M2 = L C_s C_R
    M3 = (1 + L C_par) C_R
    theta_N(w) = atan2(Re(conj(M1) M3), Re(conj(M1) M2))   degrees, on [-90, 270)

The loop is certified when ``max - min`` of theta_N is below 180 deg and every
angle lies in (-90, 180) or every one in (0, 270).  The condition is
sufficient only, and a finite grid (or an FRF's measured band) certifies that
grid: a failure is not a proof of instability, a pass says nothing about
frequencies off the grid.  A direct feedthrough ``D_R`` of the reset element
is moved into ``C_par``, so ``R`` stays strictly proper.

For a reset element of higher order (GSORE, the second-order CgLp) the
condition does not apply and the answer is "not applicable" with that
reason, never "not certified".  The condition is one on a loop whose base
linear system (every ``A_rho = I``) is stable; an unstable base loop gives
the verdict 'base_unstable' (checked as
:func:`cglp_core.analysis.pseudo_sensitivity.base_loop_is_stable` checks it:
poles for a model, the Nyquist criterion for FRF data of a stable plant), and
the angles are still reported.

When an extreme of theta_N lies at an end of the band (e.g. the reset
integrator's angle tends to 180 deg towards Nyquist), the verdict can change
with the band, and a note says so.

Grids
-----
On a model the test runs from 0.1 Hz to Nyquist on a uniform grid
(:data:`MODEL_STEP_HZ` steps, as the checked figure of SPEC section 9) and
halves the step until halving it once more moves both min and max by less
than :data:`GRID_TOL_DEG`; the result says which grid was used and by how
much the finer one differed.  On FRF data it runs on the measured
frequencies only (below Nyquist of the data's rate, if known), and names
every band where the data are too coarse for the check
(:func:`coarse_bands`: fewer than :data:`MIN_POINTS_PER_DECADE` points per
decade, or an extreme between two measured points, by the data's own
interpolation at the midpoints).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math

from cglp_core.analysis.pseudo_sensitivity import (
    as_reset_controller,
    base_loop_is_stable,
    plant_frequency_response,
)
from cglp_core.errors import ParameterError
from cglp_core.model.frf_data import as_frf_data
import numpy as np

__all__ = ['ThetaNResult', 'theta_n_angles', 'theta_n_verdict', 'theta_n_test', 'coarse_bands',
           'not_applicable_reason', 'MODEL_F_MIN_HZ', 'MODEL_STEP_HZ', 'GRID_TOL_DEG',
           'MIN_POINTS_PER_DECADE']

#: Lowest frequency of the model grid, Hz.
MODEL_F_MIN_HZ = 0.1
#: First step of the uniform model grid, Hz.
MODEL_STEP_HZ = 0.1
#: Halving the grid step must move min and max of theta_N by less than this, deg.
GRID_TOL_DEG = 0.1
#: Finest model step tried, Hz (a 5 kHz band at this step is 800 k points).
MIN_MODEL_STEP_HZ = 0.1 / 16
#: FRF data thinner than this many points per decade are too coarse for the check.
MIN_POINTS_PER_DECADE = 20


def theta_n_angles(c_r, loop, c_par=0.0, c_s=1.0) -> np.ndarray:
    """
    theta_N in degrees on the branch [-90, 270) from the loop's FRFs.

    Parameters
    ----------
    c_r : array_like of complex
        Base-linear FRF of the strictly proper reset element, ``C_R(jw)``.
    loop : array_like of complex
        ``L = C_pre C_pos P`` at the same frequencies.
    c_par : array_like of complex or float
        FRF of the parallel linear path (0 for a series loop).
    c_s : array_like of complex or float
        FRF of the reset-trigger shaping filter (1 without one).

    Returns
    -------
    ndarray of float

    """
    c_r, loop = np.asarray(c_r, dtype=complex), np.asarray(loop, dtype=complex)
    m1 = 1.0 + loop * (c_r + c_par)
    m2 = loop * c_s * c_r
    m3 = (1.0 + loop * c_par) * c_r
    angle = np.degrees(np.arctan2(np.real(np.conj(m1) * m3), np.real(np.conj(m1) * m2)))
    # atan2 gives (-180, 180]: move (-180, -90) up by a turn onto [-90, 270)
    return np.where(angle < -90.0, angle + 360.0, angle)


def theta_n_verdict(theta_deg) -> tuple[bool, float, float, float]:
    """``(certified, min, max, spread)`` of theta_N angles (deg) on the branch [-90, 270)."""
    theta = np.asarray(theta_deg, dtype=float)
    if theta.size == 0 or not np.all(np.isfinite(theta)):
        raise ParameterError('theta_N needs at least one finite angle')
    lo, hi = float(theta.min()), float(theta.max())
    spread = hi - lo
    inside = bool(np.all((theta > -90.0) & (theta < 180.0))
                  or np.all((theta > 0.0) & (theta < 270.0)))
    return bool(spread < 180.0 and inside), lo, hi, spread


def not_applicable_reason(controller) -> str | None:
    """Why theta_N does not apply to ``controller`` (None when it does)."""
    ctrl = as_reset_controller(controller)
    reset = ctrl.reset_element
    if reset.is_linear:
        return (f'{ctrl.name} has no resetting state (a linear controller): theta_N is a '
                'condition on a reset element; the linear loop is checked by its poles or '
                'the Nyquist criterion')
    if reset.n_states != 1:
        return (f'theta_N holds for first-order reset elements only (the reset integrator, '
                f'FORE/GFORE); the reset element of {ctrl.name} has {reset.n_states} states '
                '(e.g. GSORE), so the test does not apply')
    return None


@dataclass
class ThetaNResult:
    """
    Outcome of :func:`theta_n_test`.

    Attributes
    ----------
    applicable : bool
        False for a reset element of order > 1 or a linear controller.
    reason : str
        Verdict in words (why not applicable, or what was certified on which band).
    certified : bool or None
        None when not applicable.
    min_deg, max_deg, spread_deg : float or None
        Extremes and spread of theta_N over the grid.
    freq_hz, theta_deg : ndarray
        The curve (empty when not applicable).
    band_hz : tuple of float or None
        ``(lowest, highest)`` frequency evaluated.
    source : {'model', 'frf'} or None
        Evaluated on a model's grid or on the FRF data's measured band.
    grid : str
        Which grid, in words.
    grid_check : dict
        Model grid: step, the finer step and the change of min/max it gave.
    notes : list of str
        Bands where FRF data are too coarse, and other caveats.
    base_stable : bool or None
        Whether the base linear loop is stable (None when not applicable, or
        not checked: ``c_pre``/``c_par`` given).

    """

    applicable: bool
    reason: str
    certified: bool | None = None
    min_deg: float | None = None
    max_deg: float | None = None
    spread_deg: float | None = None
    freq_hz: np.ndarray = field(default_factory=lambda: np.zeros(0))
    theta_deg: np.ndarray = field(default_factory=lambda: np.zeros(0))
    band_hz: tuple | None = None
    source: str | None = None
    grid: str = ''
    grid_check: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)

    base_stable: bool | None = None

    @property
    def verdict(self) -> str:
        """'certified', 'not_certified', 'base_unstable' or 'not_applicable'."""
        if not self.applicable:
            return 'not_applicable'
        if self.base_stable is False:
            return 'base_unstable'
        return 'certified' if self.certified else 'not_certified'

    def summary(self) -> str:
        """One line for a CLI table."""
        if not self.applicable:
            return f'theta_N: not applicable: {self.reason}'
        word = {'certified': 'certified', 'base_unstable': 'base linear loop unstable',
                'not_certified': 'not certified (the test is only sufficient)'}[self.verdict]
        lo, hi = self.band_hz
        return (f'theta_N: {word} on {lo:g}-{hi:g} Hz ({self.grid}); min {self.min_deg:.2f} '
                f'deg, max {self.max_deg:.2f} deg, spread {self.spread_deg:.2f} deg')

    def to_dict(self, curve: bool = True, max_points: int | None = None) -> dict:
        """
        JSON-friendly dict.

        ``curve`` is a list of ``{freq_hz, theta_deg}``; ``max_points`` thins it
        to about that many points spread evenly in log frequency (the extremes
        are always kept) for a compact output.
        """
        out = {'applicable': self.applicable, 'verdict': self.verdict,
               'certified': self.certified, 'reason': self.reason,
               'min_deg': self.min_deg, 'max_deg': self.max_deg,
               'spread_deg': self.spread_deg, 'base_stable': self.base_stable,
               'band': None if self.band_hz is None else
               {'f_min_hz': float(self.band_hz[0]), 'f_max_hz': float(self.band_hz[1]),
                'source': self.source},
               'grid': self.grid, 'grid_check': self.grid_check, 'notes': list(self.notes)}
        if curve:
            idx = np.arange(self.freq_hz.size)
            if max_points is not None and idx.size > max_points:
                targets = np.geomspace(self.freq_hz[0], self.freq_hz[-1], max_points)
                near = np.searchsorted(self.freq_hz, targets).clip(0, idx.size - 1)
                keep = set(near.tolist())
                keep.update((0, idx.size - 1, int(np.argmin(self.theta_deg)),
                             int(np.argmax(self.theta_deg))))
                idx = np.array(sorted(keep))
            out['curve'] = [{'freq_hz': float(self.freq_hz[i]),
                             'theta_deg': float(self.theta_deg[i])} for i in idx]
        return out


def _loop_frfs(ctrl, plant, w, c_pre, c_par, c_s):
    """``(C_R, L, C_par, C_s)`` at ``w`` rad/s; ``D_R`` moved into ``C_par``."""
    reset = ctrl.reset_element
    d_r = float(reset.D[0, 0])
    c_r = reset.linear_response(w) - d_r
    p = plant_frequency_response(plant, w)
    loop = _evaluate(c_pre, w, 1.0) * ctrl.linear_tail_response(w) * p
    return c_r, loop, _evaluate(c_par, w, 0.0) + d_r, _evaluate(c_s, w, 1.0)


def _evaluate(block, w, default):
    """Evaluate a block given as None (``default``), a constant, an array or a function of w."""
    if block is None:
        return default
    if callable(block):
        return np.asarray(block(w), dtype=complex)
    return np.asarray(block, dtype=complex)


def coarse_bands(freq_hz, theta_deg, theta_mid_deg=None,
                 min_points_per_decade: float = MIN_POINTS_PER_DECADE,
                 tol_deg: float = GRID_TOL_DEG) -> list[tuple[float, float]]:
    """
    Bands (Hz) where measured data are too coarse for the theta_N check.

    A gap between neighbouring points is too coarse when the points are
    further apart than ``1 / min_points_per_decade`` of a decade (the data
    cannot show a resonance there), or when theta_N at the gap's geometric
    midpoint (``theta_mid_deg``, from the data's interpolation: the FRF
    counterpart of halving the model grid) lies more than ``tol_deg`` outside
    the range of the measured points (an extreme falls between them).
    Touching gaps are merged into one band.
    """
    f = np.asarray(freq_hz, dtype=float)
    t = np.asarray(theta_deg, dtype=float)
    if f.size < 2:
        return [(float(f[0]), float(f[0]))] if f.size else []
    bad = np.log10(f[1:] / f[:-1]) > 1.0 / min_points_per_decade
    if theta_mid_deg is not None:
        mid = np.asarray(theta_mid_deg, dtype=float)
        bad |= (mid > t.max() + tol_deg) | (mid < t.min() - tol_deg)
    bands = []
    for i in np.flatnonzero(bad):
        lo, hi = float(f[i]), float(f[i + 1])
        if bands and bands[-1][1] == lo:
            bands[-1] = (bands[-1][0], hi)
        else:
            bands.append((lo, hi))
    return bands


def _uniform_grid(f_min: float, f_max: float, step: float) -> np.ndarray:
    count = int(math.floor((f_max - f_min) / step + 1e-9)) + 1
    # the last point must not pass f_max (Nyquist) by a rounding error
    return np.minimum(f_min + step * np.arange(count), f_max)


def theta_n_test(controller, plant, *, fs: float | None = 10e3, c_pre=None, c_par=None,
                 c_s=None, freq_hz=None) -> ThetaNResult:
    """
    theta_N stability test of a reset loop on a model or on measured FRF data.

    Parameters
    ----------
    controller : ResetController, ResetSystem or Design
        Reset element first; its linear tail is ``C_pos``.
    plant : LTI model or FRF data
        A model is evaluated on the model grid (module notes); FRF data
        (:class:`~cglp_core.model.frf_data.FRFData` or
        ``control.FrequencyResponseData``) on its measured frequencies only.
    fs : float or None
        Sample rate of the controller, Hz: the model grid ends at its
        Nyquist frequency ``fs/2``, and FRF points at or above it are left
        out.  None: the model grid ends at 5 kHz.
    c_pre, c_par, c_s : None, complex, array or callable of w (rad/s)
        Pre-filter, parallel path and shaping filter (defaults 1, 0, 1).  With
        ``c_pre`` or ``c_par`` the base loop's stability is not checked
        (``base_stable`` None, and a note says so).
    freq_hz : array_like, optional
        Evaluate exactly here instead (no grid refinement).

    Returns
    -------
    ThetaNResult

    """
    ctrl = as_reset_controller(controller)
    why = not_applicable_reason(ctrl)
    if why is not None:
        return ThetaNResult(applicable=False, reason=why)
    if fs is not None and (isinstance(fs, bool) or not math.isfinite(float(fs)) or fs <= 0):
        raise ParameterError(f'fs must be a finite rate > 0 Hz, got {fs!r}')
    nyquist = 0.5 * float(fs) if fs is not None else 5e3
    frf = as_frf_data(plant)
    notes = []
    if c_pre is None and c_par is None:
        base_stable = bool(base_loop_is_stable(ctrl, plant))
    else:
        base_stable = None
        notes.append('the base linear loop with C_pre and C_par given as FRFs is not checked '
                     'here: theta_N certifies only if it is stable')
    grid_check = {}

    def angles(f):
        w = 2.0 * np.pi * f
        return theta_n_angles(*_loop_frfs(ctrl, plant, w, c_pre, c_par, c_s))

    if freq_hz is not None:
        f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
        if f.ndim != 1 or f.size == 0 or not np.all(np.isfinite(f)) or np.any(f <= 0):
            raise ParameterError('freq_hz must be a non-empty list of finite frequencies > 0 Hz')
        theta = angles(f)
        source = 'frf' if frf is not None else 'model'
        grid = f'{f.size} given frequencies'
    elif frf is not None:
        f = frf.freq_hz
        if frf.fs is not None:
            f = f[f < 0.5 * frf.fs]
        if f.size == 0:
            raise ParameterError('the FRF data have no point below Nyquist of their rate')
        theta = angles(f)
        source = 'frf'
        grid = f'the {f.size} measured frequencies of the FRF data'
        theta_mid = angles(np.sqrt(f[:-1] * f[1:])) if f.size > 1 else None
        if theta_mid is not None:
            change = max(theta.min() - min(theta.min(), theta_mid.min()),
                         max(theta.max(), theta_mid.max()) - theta.max())
            grid_check = {'midpoints': 'geometric midpoints of the measured frequencies, '
                                       "from the data's interpolation",
                          'min_max_change_deg': float(change), 'tolerance_deg': GRID_TOL_DEG}
        for lo, hi in coarse_bands(f, theta, theta_mid):
            notes.append(f'the FRF data are too coarse for the theta_N check in {lo:.4g}-{hi:.4g} '
                         f'Hz (fewer than {MIN_POINTS_PER_DECADE} points per decade, or an '
                         f'extreme of theta_N between measured points, by more than '
                         f'{GRID_TOL_DEG:g} deg): the verdict there rests on too few points')
        notes.append(f'evaluated on the measured band {f[0]:.4g}-{f[-1]:.4g} Hz only: the '
                     'condition is certified on that band, not beyond it')
    else:
        step = MODEL_STEP_HZ
        f = _uniform_grid(MODEL_F_MIN_HZ, nyquist, step)
        theta = angles(f)
        while True:
            f_fine = _uniform_grid(MODEL_F_MIN_HZ, nyquist, step / 2.0)
            theta_fine = angles(f_fine)
            change = max(abs(theta_fine.min() - theta.min()), abs(theta_fine.max() - theta.max()))
            # an unstable base loop gets no verdict: its angles need no refinement
            if change < GRID_TOL_DEG or step / 2.0 < MIN_MODEL_STEP_HZ or base_stable is False:
                break
            step, f, theta = step / 2.0, f_fine, theta_fine
        grid_check = {'step_hz': step, 'finer_step_hz': step / 2.0,
                      'min_max_change_deg': float(change), 'tolerance_deg': GRID_TOL_DEG,
                      'converged': bool(change < GRID_TOL_DEG)}
        if not change < GRID_TOL_DEG:
            notes.append(f'halving the grid step to {step / 2:g} Hz still moved min/max of '
                         f'theta_N by {change:.3g} deg (>= {GRID_TOL_DEG:g})')
        source = 'model'
        grid = (f'uniform {f[0]:g}-{f[-1]:g} Hz in {step:g} Hz steps ({f.size} points); '
                f'halving the step moved min/max by {change:.2g} deg')
    certified, lo, hi, spread = theta_n_verdict(theta)
    band = (float(f[0]), float(f[-1]))
    where = 'the measured band' if source == 'frf' else 'the grid'
    for name, k in (('minimum', int(np.argmin(theta))), ('maximum', int(np.argmax(theta)))):
        if f.size > 1 and k in (0, f.size - 1):
            notes.append(f'the {name} of theta_N ({theta[k]:.2f} deg) lies at the band edge '
                         f'{f[k]:.4g} Hz: on a wider band the verdict may change')
    if base_stable is False:
        certified = False
        reason = (f'base linear loop unstable: theta_N is a condition on a loop with a stable '
                  f'base linear system, so it certifies nothing here (angles on {where} '
                  f'{band[0]:.4g}-{band[1]:.4g} Hz: spread {spread:.2f} deg)')
    elif certified:
        reason = (f'certified on {where} {band[0]:.4g}-{band[1]:.4g} Hz: spread {spread:.2f} deg '
                  '< 180 and every angle in one admissible sector (sufficient condition)')
    else:
        reason = (f'not certified on {where} {band[0]:.4g}-{band[1]:.4g} Hz (spread '
                  f'{spread:.2f} deg, min {lo:.2f}, max {hi:.2f}): the test is only '
                  'sufficient, the design is not proven unstable')
    return ThetaNResult(applicable=True, reason=reason, certified=certified, min_deg=lo,
                        max_deg=hi, spread_deg=spread, freq_hz=f, theta_deg=theta,
                        band_hz=band, source=source, grid=grid, grid_check=grid_check,
                        notes=notes, base_stable=base_stable)
