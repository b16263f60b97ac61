"""Pseudo-sensitivity predictions of the two experiments (SPEC section 5), for the report.

Tracking
--------
With the inverse-model feedforward ``u_ff = F r`` the loop sees
``e = r - P (u_fb + u_ff)``, i.e. the feedback loop is driven by the residual
``d = (1 - P F) r``: the part of the triangle the feedforward does not
produce.  Its harmonics ``D_k`` at ``k w0`` (``w0`` the triangle's fundamental)
come from the FFT of one period of the sampled triangle times
``1 - P_zoh(e^{j k w0 T}) F(e^{j k w0 T})``, the sampled feedforward path in
periodic steady state.  Two predictions:

* :func:`tracking_prediction` ``s_inf_ratio``: ``S_inf(w0)`` of the design over
  ``|S(j w0)|`` of the linear reference PID -- the issue's single-number
  tracking figure;
* ``e_rms``: the error predicted from the whole harmonic content by
  superposition: each residual harmonic ``D_k`` drives its own
  pseudo-sensitivity response ``sum_n |D_k| |S_n(k w0)| sin(n (k w0 t +
  phi_k) + angle S_n)``, the responses are added coherently (terms landing on
  the same frequency ``n k w0`` add as phasors) and the RMS is taken over a
  period.  This is an approximation: a reset loop does not superpose; each
  ``S_n(k w0)`` assumes the resets happen at the zero crossings of *that*
  harmonic, while the real loop resets where the *total* error crosses zero.
  It is exact for the linear loop and good when one harmonic dominates the
  error.

Precision
---------
The reported error is ``e = -y`` while the controller sees ``e_fb = -(y +
n)``, so for a sine of noise the first harmonic of ``e`` is
``1 - S_1 = T_1`` (the DF complementary sensitivity) and the higher ones are
``-S_n``.  :func:`precision_prediction` treats the uniform noise in
``[-a, a]`` (variance ``a^2/3``) as white up to Nyquist and each of its
frequencies as an independent sine through that pseudo-complementary
sensitivity::

    e_rms^2 = (a^2 / 3) / (fs / 2) * integral_0^{fs/2} (|T_1(f)|^2 + sum_{n>=3} |S_n(f)|^2) df

The plant is evaluated with the zero-order hold's half-sample lag
``exp(-j w T/2)`` (SPEC section 7), which makes the linear case equal the
exact sampled loop's noise-to-error power (to 0.1 %; without it the
estimate is 2.5 % low).  For a reset loop it is outside the pseudo-sensitivity's assumptions:
broadband noise makes ``e_fb`` cross zero nearly every sample, not twice per
noise period, so read it as the describing-function-level estimate of the
noise transmission, best used as a ratio to the linear reference.
"""
from __future__ import annotations

import math

import numpy as np

from cglp_core.errors import DesignError, ParameterError

from cglp_core.analysis.pseudo_sensitivity import base_loop_is_stable, plant_frequency_response, pseudo_sensitivity

__all__ = ['tracking_residual_harmonics', 'tracking_prediction', 'precision_prediction',
           'rank_by_prediction', 'gamma_where_improvement_stops']


def _triangle_period(trajectory, fs: float) -> np.ndarray:
    period = getattr(trajectory, 'period', None)
    pos = np.asarray(getattr(trajectory, 'pos', trajectory), dtype=float)
    if period is None or not np.isfinite(period):
        raise ParameterError('trajectory must be a cglp_core.sim.trajectory.triangle (it has a period)')
    n = int(round(period * fs))
    if pos.size < n:
        raise ParameterError(f'trajectory must hold at least one period ({n} samples), '
                         f'has {pos.size}')
    return pos[:n]


def tracking_residual_harmonics(trajectory, fs: float = 10e3, plant=None,
                                feedforward: bool = True, max_harmonics: int = 400,
                                energy_tol: float = 1e-8):
    """Harmonics of the residual the feedback loop sees in the tracking test.

    Parameters
    ----------
    trajectory : cglp_core.sim.trajectory.Trajectory
        One (or more) periods of :func:`cglp_core.sim.trajectory.triangle` at ``fs``.
    fs : float
        Sampling frequency, Hz.
    plant : control.TransferFunction, optional
        Model for the feedforward and its residual (default the stage model).
    feedforward : bool
        With the inverse-model feedforward (the experiment), or without.
    max_harmonics : int
        At most this many harmonics are kept.
    energy_tol : float
        Harmonics are kept until the rest carries less than this fraction of
        the residual's AC power.

    Returns
    -------
    (w0, k, phasors)
        Fundamental (rad/s), harmonic numbers, and complex amplitudes in the
        sine convention (``|D_k| sin(k w0 t + angle D_k)``), m.
    """
    import control

    from cglp_core.sim.feedforward import feedforward_filter
    from cglp_core.model.plant import stage_model
    plant = stage_model() if plant is None else plant
    one = _triangle_period(trajectory, fs)
    n = one.size
    w0 = 2 * np.pi * fs / n
    spectrum = np.fft.rfft(one) / n
    k = np.arange(1, spectrum.size - (1 if n % 2 == 0 else 0))
    # x(t) = sum 2 Re(X_k e^{j k w0 t}) = sum |2 X_k| sin(k w0 t + angle(2 j X_k))
    phasors = 2j * spectrum[k]
    if feedforward:
        z = np.exp(1j * k * w0 / fs)
        F = feedforward_filter(fs, plant)
        Pd = control.sample_system(plant, 1.0 / fs, method='zoh')
        phasors = phasors * (1.0 - Pd(z) * F(z))
    power = np.abs(phasors) ** 2
    order = np.argsort(power)[::-1]
    cumulative = np.cumsum(power[order]) / max(power.sum(), 1e-300)
    keep = order[:min(max_harmonics, int(np.searchsorted(cumulative, 1 - energy_tol)) + 1)]
    keep = np.sort(keep)
    return w0, k[keep], phasors[keep]


def _superposed_rms(k: np.ndarray, phasors: np.ndarray, ps, rows: slice) -> float:
    """RMS of ``sum_k sum_n |D_k| S_n(k w0) e^{j n phi_k}`` on frequencies ``n k w0``.

    ``ps.s_n[rows]`` holds ``S_n`` at ``k w0``, one row per residual harmonic.
    """
    lines: dict[int, complex] = {}
    s_rows, counts = ps.s_n[rows], ps.n_harmonics[rows]
    for kk, d, s_k, used in zip(k, phasors, s_rows, counts):
        rot = np.exp(1j * np.angle(d))
        for n, s in zip(ps.orders[:int(used)], s_k[:int(used)]):
            key = int(n) * int(kk)
            lines[key] = lines.get(key, 0.0) + abs(d) * s * rot ** int(n)
    amps = np.abs(np.fromiter(lines.values(), dtype=complex))
    return float(math.sqrt(0.5 * np.sum(amps ** 2)))


def tracking_prediction(design, trajectory, reference=None, fs: float = 10e3, plant=None,
                        feedforward: bool = True) -> dict:
    """Predicted tracking figures of ``design`` for the triangle (see the module notes).

    Parameters
    ----------
    design : cglp_core.design.Design or ResetController
    trajectory : cglp_core.sim.trajectory.Trajectory
        :func:`cglp_core.sim.trajectory.triangle` sampled at ``fs``.
    reference : Design or ResetController, optional
        The linear reference PID (default :func:`cglp_core.design.reference_design`).
    fs : float
        Sampling frequency, Hz.
    plant : LTI, optional
        Default the stage model.
    feedforward : bool
        The experiment's inverse-model feedforward (default True).

    Returns
    -------
    dict
        ``fundamental_hz``; ``s_inf`` (design at ``w0``), ``s_linear_ref``
        (``|S|`` of the reference at ``w0``), ``s_inf_ratio``; ``e_rms``,
        ``e_rms_ref`` (m, by superposition) and ``e_rms_ratio``;
        ``n_harmonics`` (odd harmonics at ``w0``), ``triangle_harmonics``
        (residual harmonics used).

    Raises
    ------
    ValueError
        As :func:`cglp_core.analysis.pseudo_sensitivity.pseudo_sensitivity` (e.g. an
        unstable base linear loop).
    """
    from cglp_core.design import reference_design
    from cglp_core.model.plant import stage_model
    plant = stage_model() if plant is None else plant
    reference = reference_design(plant=plant) if reference is None else reference
    w0, k, phasors = tracking_residual_harmonics(trajectory, fs, plant, feedforward)
    w = np.concatenate([[w0], k * w0])
    ps = pseudo_sensitivity(design, plant, w)
    ps_ref = pseudo_sensitivity(reference, plant, w)
    # row 0 is the fundamental alone (for S_inf); rows 1.. are the residual's harmonics
    e_rms = _superposed_rms(k, phasors, ps, slice(1, None))
    e_rms_ref = _superposed_rms(k, phasors, ps_ref, slice(1, None))
    s_ref = float(abs(ps_ref.s1[0]))
    return {'fundamental_hz': float(w0 / (2 * np.pi)), 's_inf': float(ps.s_inf[0]),
            's_linear_ref': s_ref, 's_inf_ratio': float(ps.s_inf[0]) / s_ref,
            'e_rms': e_rms, 'e_rms_ref': e_rms_ref, 'e_rms_ratio': e_rms / e_rms_ref,
            'n_harmonics': int(ps.n_harmonics[0]), 'triangle_harmonics': int(k.size)}


class _HalfSampleLag:
    """``plant(j w) exp(-j w T/2)``: the zero-order hold's lag, as frequency-response data."""

    def __init__(self, plant, fs: float):
        self.plant, self.half_period = plant, 0.5 / fs

    def __call__(self, s):
        """The response at ``s = j w`` (how a plant model is evaluated)."""
        omega = np.imag(np.asarray(s, dtype=complex))
        return plant_frequency_response(self.plant, omega) * np.exp(-1j * omega * self.half_period)


def precision_prediction(design, noise_amplitude: float = 5e-6, fs: float = 10e3, plant=None,
                         reference=None, points: int = 400, n_harmonics: int = 16,
                         zoh_lag: bool = True) -> dict:
    """Predicted precision-test RMS error from the noise's flat spectrum (see the module notes).

    Parameters
    ----------
    design : Design or ResetController
    noise_amplitude : float
        Half-width ``a`` of the uniform noise, m (> 0).
    fs : float
        Sampling frequency, Hz; the noise is taken white up to ``fs/2``.
    plant : LTI, optional
        Default the stage model.
    reference : Design or ResetController, optional
        Linear reference for the ratio (default the reference PID).
    points : int
        Frequency grid (log-spaced from ``fs/1e5`` to ``fs/2``, trapezoidal in ``f``).
    n_harmonics : int
        Odd harmonics per frequency (the harmonic power converges fast; this
        is a power sum, not a peak).
    zoh_lag : bool
        Include the half-sample lag of the sampled loop (default True).

    Returns
    -------
    dict
        ``e_rms`` (m), ``e_rms_ref`` (m, the reference's ``|T|``-weighted
        noise), ``e_rms_ratio``, ``harmonic_share`` (fraction of the design's
        predicted error power in ``n >= 3``).
    """
    if not math.isfinite(noise_amplitude) or noise_amplitude <= 0:
        raise ParameterError(f'noise_amplitude must be a finite number > 0 m, got {noise_amplitude!r}')
    from cglp_core.design import reference_design
    from cglp_core.model.plant import stage_model
    plant = stage_model() if plant is None else plant
    reference = reference_design(plant=plant) if reference is None else reference
    f = np.geomspace(fs * 1e-5, fs / 2, int(points))
    w = 2 * np.pi * f
    variance_density = noise_amplitude ** 2 / 3.0 / (fs / 2)     # m^2/Hz, flat

    evaluated = _HalfSampleLag(plant, fs) if zoh_lag else plant

    def noise_power(controller):
        if not base_loop_is_stable(controller, plant):
            raise DesignError('the base linear loop (gamma = 1 counterpart) is unstable: '
                             'no precision prediction')
        ps = pseudo_sensitivity(controller, evaluated, w, n_harmonics=n_harmonics,
                                check_stability=False)
        first = np.abs(1.0 - ps.s1) ** 2
        higher = np.sum(np.abs(ps.s_n[:, 1:]) ** 2, axis=1)
        return (variance_density * np.trapezoid(first + higher, f),
                variance_density * np.trapezoid(higher, f))

    total, higher = noise_power(design)
    total_ref, _ = noise_power(reference)
    return {'e_rms': math.sqrt(total), 'e_rms_ref': math.sqrt(total_ref),
            'e_rms_ratio': math.sqrt(total / total_ref),
            'harmonic_share': higher / total if total > 0 else 0.0}


def rank_by_prediction(designs, trajectory=None, fs: float = 10e3, plant=None,
                       reference=None, key: str = 's_inf_ratio') -> list[tuple]:
    """Designs sorted by a tracking prediction, best (smallest) first.

    Parameters
    ----------
    designs : sequence of Design
    trajectory : Trajectory, optional
        Default :func:`cglp_core.sim.trajectory.triangle` at ``fs`` (1 mm, 0.27 s).
    key : {'s_inf_ratio', 'e_rms_ratio'}
        The prediction to rank by.

    Returns
    -------
    list of (design, prediction dict or None, reason)
        Designs the prediction refuses (unstable base loop) come last with
        ``None`` and the reason.
    """
    if key not in ('s_inf_ratio', 'e_rms_ratio'):
        raise ParameterError(f"key must be 's_inf_ratio' or 'e_rms_ratio', got {key!r}")
    from cglp_core.design import reference_design
    from cglp_core.model.plant import stage_model
    from cglp_core.sim.trajectory import triangle
    plant = stage_model() if plant is None else plant
    trajectory = triangle(fs=fs) if trajectory is None else trajectory
    reference = reference_design(plant=plant) if reference is None else reference
    ranked, refused = [], []
    for d in designs:
        try:
            ranked.append((d, tracking_prediction(d, trajectory, reference, fs, plant), ''))
        except ValueError as exc:
            refused.append((d, None, str(exc)))
    ranked.sort(key=lambda item: item[1][key])
    return ranked + refused


def gamma_where_improvement_stops(gammas, values, rtol: float = 0.01):
    """The gamma at which lowering gamma stops paying, for a "smaller is better" figure.

    The best value over the sweep, and among the gammas within ``rtol`` of it
    the largest (the least reset that gets there).  Use it on a prediction
    (``s_inf_ratio``, ``e_rms_ratio``, precision ``e_rms``) and on the
    measured counterpart to compare where each says performance stops
    improving.

    Parameters
    ----------
    gammas : sequence of float
    values : sequence of float or None
        One per gamma; None or non-finite (a refused prediction, a diverged
        run) is skipped.
    rtol : float
        Relative tolerance of "as good as the best", >= 0.

    Returns
    -------
    float or None
        None when no value is usable.
    """
    if not math.isfinite(rtol) or rtol < 0:
        raise ParameterError(f'rtol must be a finite number >= 0, got {rtol!r}')
    pairs = [(float(g), float(v)) for g, v in zip(gammas, values)
             if v is not None and math.isfinite(v)]
    if not pairs:
        return None
    best = min(v for _, v in pairs)
    return max(g for g, v in pairs if v <= best + rtol * abs(best))
