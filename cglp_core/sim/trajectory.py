"""Fourth-order (snap-limited) point-to-point trajectories.

The symmetric 15-segment profile of Lambrechts, Boerlage and Steinbuch,
"Trajectory planning and feedforward design for electromechanical motion
systems", Control Engineering Practice 13 (2005), with the timing algorithm of
Lambrechts' public MATLAB ``make4``.  Snap (the derivative of jerk) is a
sequence of pulses of height ``+/-d``::

    phases   t1 t2 t1 t3 t1 t2 t1 t4 t1 t2 t1 t3 t1 t2 t1
    snap     +d  0 -d  0 -d  0 +d  0 -d  0 +d  0 +d  0 -d

``t1``: constant snap, ``t2``: constant jerk, ``t3``: constant acceleration,
``t4``: constant velocity; duration ``8 t1 + 4 t2 + 2 t3 + t4``.

Equivalently the position is a step of height ``distance`` filtered by four
normalised moving averages (boxcars) of widths::

    T1 = t1,  T2 = t1 + t2,  T3 = 2 t1 + t2 + t3,  T4 = 4 t1 + 2 t2 + t3 + t4

which gives the peaks in closed form: ``distance = d T1 T2 T3 T4``, peak jerk
``d T1``, peak acceleration ``d T1 T2``, peak velocity ``d T1 T2 T3``.
:func:`profile` integrates the snap pulses exactly; :func:`boxcar_profile`
evaluates the moving-average form; they agree (a test checks it).

Timing (:func:`make4`) fixes the phases one after another, each as long as
the bounds allow with the later phases zero: ``t1`` by distance, velocity,
acceleration or jerk; if jerk limited it, ``t2`` by distance, velocity or
acceleration; then ``t3``; then ``t4`` covers the rest at peak velocity.  In
discrete time (``ts > 0``) each phase is rounded up to whole samples and the
snap is lowered so the bound that limited the phase is met exactly; the snap
used at the end is ``distance / (T1 T2 T3 T4)``, so the move ends exactly at
the target and no bound is exceeded.  Sampled snap is then constant over every
sample interval, so a discrete quadruple integrator reproduces the profile.

Units are SI: m, m/s, m/s^2, m/s^3, m/s^4, s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cglp_core.validation import positive
from cglp_core.errors import ParameterError

__all__ = ['Profile4Timing', 'Trajectory', 'make4', 'profile', 'evaluate', 'boxcar_profile',
           'triangle', 'DEFAULT_V', 'DEFAULT_A', 'DEFAULT_J', 'DEFAULT_D']

#: Default bounds, chosen for the 1 mm triangle of SPEC section 5: every phase
#: is present (t1 = t2 = t3 = 5 ms, t4 = 65 ms at 10 kHz), a 1 mm move takes
#: 135 ms, so the triangle period is 0.27 s and a 2 s run holds 7 periods.  The
#: feedforward needs m a + c v = 0.62 V + 0.54 V on top of the 5.1 V that holds
#: the stage at 0.5 mm, well inside the 10 V amplifier range, and the snap
#: pulses (5 ms) keep the reference content below ~200 Hz.
DEFAULT_V = 0.01
DEFAULT_A = 0.5
DEFAULT_J = 50.0
DEFAULT_D = 1e4

# Snap sign of each of the 15 segments and which phase time it lasts.
_SNAP_PATTERN = np.array([1, 0, -1, 0, -1, 0, 1, 0, -1, 0, 1, 0, 1, 0, -1], dtype=float)
_SEGMENT_PHASE = (0, 1, 0, 2, 0, 1, 0, 3, 0, 1, 0, 2, 0, 1, 0)
_REL = 1e-12  # relative slack for comparing a peak with its bound


_positive = positive


def _nonnegative(value, name: str, meaning: str) -> float:
    """``value`` as a finite float >= 0, else a ParameterError naming it (and what 0 means)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not math.isfinite(v) or v < 0.0:
        raise ParameterError(f'{name} must be a finite number >= 0 ({meaning}), got {value!r}')
    return v


@dataclass(frozen=True)
class Profile4Timing:
    """Timing of a symmetric fourth-order profile (result of :func:`make4`).

    Attributes
    ----------
    t : tuple of 4 float
        Phase durations ``(t1, t2, t3, t4)`` in s.
    snap : float
        Snap magnitude actually used (m/s^4), ``<= d``; lower than ``d`` only
        in discrete time.
    distance : float
        Signed move distance (m).
    ts : float
        Sample time the phases are whole multiples of (0 = continuous).
    bounds : dict
        The requested bounds ``{'velocity', 'acceleration', 'jerk', 'snap'}``.
    limits : tuple of str
        The bounds that shaped the profile, in the order they were met:
        ``'snap'`` always, then ``'jerk'``, ``'acceleration'``, ``'velocity'``
        as applicable.  In continuous time these peaks equal their bounds.
    """

    t: tuple
    snap: float
    distance: float
    ts: float
    bounds: dict
    limits: tuple

    @property
    def duration(self) -> float:
        """Total move time ``8 t1 + 4 t2 + 2 t3 + t4`` (s)."""
        t1, t2, t3, t4 = self.t
        return 8 * t1 + 4 * t2 + 2 * t3 + t4

    @property
    def widths(self) -> tuple:
        """Moving-average widths ``(T1, T2, T3, T4)`` (s)."""
        t1, t2, t3, t4 = self.t
        return (t1, t1 + t2, 2 * t1 + t2 + t3, 4 * t1 + 2 * t2 + t3 + t4)

    @property
    def switching_times(self) -> np.ndarray:
        """The 16 segment boundaries, from 0 to :attr:`duration` (s)."""
        return np.concatenate([[0.0], np.cumsum([self.t[i] for i in _SEGMENT_PHASE])])

    @property
    def peaks(self) -> dict:
        """Peak magnitudes (closed form): velocity, acceleration, jerk, snap."""
        T1, T2, T3, _ = self.widths
        d = self.snap
        return {'velocity': d * T1 * T2 * T3, 'acceleration': d * T1 * T2,
                'jerk': d * T1, 'snap': d}


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A sampled trajectory: time and position with four derivatives (SI).

    Attributes
    ----------
    t, pos, vel, acc, jerk, snap : ndarray
        Sample times (s) and values.  ``snap[k]`` is the snap applied over
        ``[t[k], t[k+1])``.
    fs : float
        Sample rate (Hz), or NaN for arbitrary sample times.
    timing : Profile4Timing or None
        Timing of the (single or repeated) move.
    period : float or None
        Period (s) of a periodic trajectory.
    """

    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    jerk: np.ndarray
    snap: np.ndarray
    fs: float = math.nan
    timing: Profile4Timing | None = None
    period: float | None = None

    def __len__(self) -> int:
        return len(self.t)

    def peaks(self) -> dict:
        """Largest magnitude of each signal over the samples."""
        return {name: float(np.max(np.abs(getattr(self, attr))))
                for name, attr in (('position', 'pos'), ('velocity', 'vel'),
                                   ('acceleration', 'acc'), ('jerk', 'jerk'), ('snap', 'snap'))}


def _round_up(t: float, ts: float) -> float:
    if ts == 0.0:
        return t
    # 1e-9 keeps a time that is a whole number of samples up to rounding error
    return math.ceil(t / ts - 1e-9) * ts


def _phase(d0: float, constraints, ts: float, minimum: float = 0.0):
    """Longest phase time allowed by ``constraints`` (checked in order), and the snap.

    Each constraint is ``(name, bound, candidate(d), product(t))`` where the
    constrained quantity is ``d * product(t)``, increasing in ``t``.
    """
    d, t, name_used = d0, None, None
    for name, bound, candidate, product in constraints:
        if t is None or d * product(t) > bound * (1.0 + _REL):
            t = max(_round_up(max(candidate(d0), 0.0), ts), minimum)
            # lowering snap makes the limiting bound hold exactly after rounding
            d = min(d0, bound / product(t)) if ts > 0.0 else d0
            name_used = name
    return t, d, name_used


def _cubic_t2(t1: float, rhs: float) -> float:
    """Root x >= 0 of (t1 + x)(2 t1 + x)^2 = rhs (rhs >= 4 t1^3)."""
    # increasing and convex on x >= 0: Newton from above converges monotonically
    x = max(rhs ** (1.0 / 3.0), 0.0)
    for _ in range(200):
        f = (t1 + x) * (2 * t1 + x) ** 2 - rhs
        df = (2 * t1 + x) ** 2 + 2 * (t1 + x) * (2 * t1 + x)
        step = f / df
        x_new = x - step
        if x_new >= x or x_new < 0.0:
            x = max(min(x_new, x), 0.0)
            break
        x = x_new
    return x


def _stable_quadratic(b: float, c: float) -> float:
    """Root x >= 0 of x^2 + b x - c = 0 with b > 0, c >= 0, without cancellation."""
    return 2.0 * c / (b + math.sqrt(b * b + 4.0 * c)) if c > 0.0 else 0.0


def make4(distance: float, v: float = DEFAULT_V, a: float = DEFAULT_A, j: float = DEFAULT_J,
          d: float = DEFAULT_D, ts: float = 0.0) -> Profile4Timing:
    """Timing of the symmetric fourth-order profile for one move.

    Parameters
    ----------
    distance : float
        Signed move length (m), non-zero.
    v, a, j, d : float
        Bounds (> 0) on velocity (m/s), acceleration (m/s^2), jerk (m/s^3) and
        snap (m/s^4).
    ts : float
        Sample time (s); every phase becomes a whole number of samples.
        0 means continuous time (no rounding).

    Returns
    -------
    Profile4Timing

    Raises
    ------
    ValueError
        ``distance`` zero or not finite, a bound not a finite number > 0, or
        ``ts`` negative or not finite.

    Examples
    --------
    >>> tm = make4(1e-3, 0.01, 0.5, 50.0, 1e4, 1e-4)
    >>> [round(x * 1e3, 3) for x in tm.t], round(tm.duration, 4)
    ([5.0, 5.0, 5.0, 65.0], 0.135)
    """
    try:
        dist = float(distance)
    except (TypeError, ValueError):
        dist = math.nan
    if not math.isfinite(dist) or dist == 0.0:
        raise ParameterError(f'distance must be a finite non-zero number (m), got {distance!r}')
    v = _positive(v, 'v')
    a = _positive(a, 'a')
    j = _positive(j, 'j')
    d = _positive(d, 'd')
    ts = _nonnegative(ts, 'ts', '0 = continuous time')
    p = abs(dist)
    bounds = {'velocity': v, 'acceleration': a, 'jerk': j, 'snap': d}

    # phase 1: constant snap, the others zero (distance = 8 d t1^4)
    t1, d, lim = _phase(d, [
        ('distance', p, lambda dd: (p / (8 * dd)) ** 0.25, lambda t: 8 * t ** 4),
        ('velocity', v, lambda dd: (v / (2 * dd)) ** (1 / 3), lambda t: 2 * t ** 3),
        ('acceleration', a, lambda dd: math.sqrt(a / dd), lambda t: t * t),
        ('jerk', j, lambda dd: j / dd, lambda t: t),
    ], ts, minimum=ts)
    t2 = t3 = t4 = 0.0
    limits = ['snap']
    if lim == 'jerk':
        limits.append('jerk')
        t2, d, lim = _phase(d, [
            ('distance', p, lambda dd: _cubic_t2(t1, p / (2 * dd * t1)),
             lambda t: 2 * t1 * (t1 + t) * (2 * t1 + t) ** 2),
            ('velocity', v, lambda dd: _stable_quadratic(3 * t1, v / (dd * t1) - 2 * t1 * t1),
             lambda t: t1 * (t1 + t) * (2 * t1 + t)),
            ('acceleration', a, lambda dd: a / (dd * t1) - t1, lambda t: t1 * (t1 + t)),
        ], ts)
    if lim == 'acceleration':
        limits.append('acceleration')
        P2 = t1 * (t1 + t2)  # peak acceleration / d
        S = 2 * t1 + t2      # T3 without t3
        t3, d, lim = _phase(d, [
            ('distance', p, lambda dd: _stable_quadratic(3 * S, p / (dd * P2) - 2 * S * S),
             lambda t: P2 * (S + t) * (2 * S + t)),
            ('velocity', v, lambda dd: v / (dd * P2) - S, lambda t: P2 * (S + t)),
        ], ts)
    if lim == 'velocity':
        limits.append('velocity')
        P3 = t1 * (t1 + t2) * (2 * t1 + t2 + t3)  # peak velocity / d
        T4_0 = 4 * t1 + 2 * t2 + t3
        t4, d, lim = _phase(d, [
            ('distance', p, lambda dd: p / (dd * P3) - T4_0, lambda t: P3 * (T4_0 + t)),
        ], ts)
    T1, T2, T3, T4 = t1, t1 + t2, 2 * t1 + t2 + t3, 4 * t1 + 2 * t2 + t3 + t4
    # the snap that lands exactly on the target (equal to d up to rounding in continuous time)
    snap = p / (T1 * T2 * T3 * T4)
    return Profile4Timing(t=(t1, t2, t3, t4), snap=snap, distance=dist, ts=ts,
                          bounds=bounds, limits=tuple(limits))


def _check_fs(fs) -> float:
    return _positive(fs, 'fs')


def evaluate(timing: Profile4Timing, t, start: float = 0.0) -> Trajectory:
    """Evaluate a profile at arbitrary times ``t`` (s) by exact integration of the snap.

    Before 0 the trajectory rests at ``start``; after the end at
    ``start + distance`` (exactly).  At a segment boundary the snap of the
    segment that starts there is returned.
    """
    t = np.asarray(t, dtype=float)
    sign = math.copysign(1.0, timing.distance)
    seg_len = np.array([timing.t[i] for i in _SEGMENT_PHASE])
    tt = timing.switching_times
    snaps = sign * timing.snap * _SNAP_PATTERN
    # state (pos, vel, acc, jerk) at the start of each segment, exact polynomials
    x = np.zeros((16, 4))
    for i in range(15):
        p, v, a, jk = x[i]
        s, h = snaps[i], seg_len[i]
        x[i + 1] = (p + v * h + a * h ** 2 / 2 + jk * h ** 3 / 6 + s * h ** 4 / 24,
                    v + a * h + jk * h ** 2 / 2 + s * h ** 3 / 6,
                    a + jk * h + s * h ** 2 / 2,
                    jk + s * h)
    tol = 1e-10 * tt[-1]
    seg = np.clip(np.searchsorted(tt, t + tol, side='right') - 1, 0, 14)
    h = t - tt[seg]
    p0, v0, a0, j0 = x[seg].T
    s = snaps[seg]
    pos = p0 + v0 * h + a0 * h ** 2 / 2 + j0 * h ** 3 / 6 + s * h ** 4 / 24
    vel = v0 + a0 * h + j0 * h ** 2 / 2 + s * h ** 3 / 6
    acc = a0 + j0 * h + s * h ** 2 / 2
    jerk = j0 + s * h
    snap = s.copy()
    before = t < -tol
    after = t >= tt[-1] - tol
    for arr in (pos, vel, acc, jerk, snap):
        arr[before | after] = 0.0
    pos[after] = timing.distance
    return Trajectory(t=t, pos=pos + start, vel=vel, acc=acc, jerk=jerk, snap=snap,
                      timing=timing)


def _sample_times(timing: Profile4Timing, fs: float) -> np.ndarray:
    n = math.ceil(timing.duration * fs - 1e-9)
    return np.arange(n + 1) / fs


def profile(timing: Profile4Timing, fs: float = 10e3, start: float = 0.0) -> Trajectory:
    """Sample a profile at ``fs`` from 0 up to and including its end.

    Parameters
    ----------
    timing : Profile4Timing
        From :func:`make4`.
    fs : float
        Sample rate (Hz), > 0.  With ``timing.ts = 1/fs`` every switching
        instant is a sample.
    start : float
        Start position (m).

    Returns
    -------
    Trajectory
        The last sample is at or just after the end of the move, at
        ``start + distance`` exactly, with zero derivatives.
    """
    fs = _check_fs(fs)
    traj = evaluate(timing, _sample_times(timing, fs), start)
    return Trajectory(traj.t, traj.pos, traj.vel, traj.acc, traj.jerk, traj.snap, fs=fs,
                      timing=timing)


def boxcar_profile(timing: Profile4Timing, fs: float = 10e3, start: float = 0.0) -> Trajectory:
    """The same profile as a step filtered by four moving averages (second formulation).

    Convolving a step of height ``distance`` with normalised boxcars of widths
    ``T1..T4`` gives, with ``x_+ = max(x, 0)``::

        pos(t) = distance / (T1 T2 T3 T4) * sum_S (-1)^|S| (t - sum_{i in S} T_i)_+^4 / 4!

    over the 16 subsets ``S`` of ``{1, 2, 3, 4}``; the derivatives lower the
    power.  Evaluated in extended precision and mirrored about the midpoint
    (the profile is point-symmetric) because the sum cancels strongly.
    Meant as an independent check of :func:`profile`; it is slower and less
    accurate (relative error grows like ``(duration / T1)^4 * eps``).
    """
    fs = _check_fs(fs)
    t = _sample_times(timing, fs)
    T = np.array(timing.widths, dtype=np.longdouble)
    D = np.longdouble(timing.duration)
    scale = np.longdouble(timing.distance) / np.prod(T)
    subsets = [(m, sum(T[i] for i in range(4) if m >> i & 1), (-1) ** bin(m).count('1'))
               for m in range(16)]

    def sums(tau, power):
        out = np.zeros(tau.shape, dtype=np.longdouble)
        for _, shift, sgn in subsets:
            x = tau - shift
            if power == 0:
                out += sgn * (x >= -1e-10 * D)
            else:
                out += sgn * np.where(x > 0, x, 0) ** power
        return out * scale / math.factorial(power)

    tl = t.astype(np.longdouble)
    first = tl <= D / 2
    mirror = np.where(first, tl, D - tl)
    pos = sums(mirror, 4)
    pos = np.where(first, pos, np.longdouble(timing.distance) - pos)
    vel = sums(mirror, 3)
    acc = sums(mirror, 2) * np.where(first, 1, -1)
    jerk = sums(mirror, 1)
    snap = sums(tl, 0)
    end = tl >= D * (1 - 1e-12)
    for arr in (vel, acc, jerk, snap):
        arr[end] = 0
    pos[end] = timing.distance
    return Trajectory(t=t, pos=pos.astype(float) + start, vel=vel.astype(float),
                      acc=acc.astype(float), jerk=jerk.astype(float), snap=snap.astype(float),
                      fs=fs, timing=timing)


def triangle(amplitude_pp: float = 1e-3, period: float | None = None, v: float | None = None,
             a: float = DEFAULT_A, j: float = DEFAULT_J, d: float = DEFAULT_D,
             dwell: float = 0.0, periods: int = 1, fs: float = 10e3) -> Trajectory:
    """Periodic back-and-forth moves: a triangle of ``amplitude_pp`` peak-to-peak centred on 0.

    Each period is: a move from ``-amplitude_pp/2`` to ``+amplitude_pp/2``, a
    dwell, the move back, a dwell.  The trajectory starts at
    ``-amplitude_pp/2`` at ``t = 0`` and ends there after ``periods`` periods;
    every join is at rest, so position through jerk are continuous.  Moves use
    :func:`make4` with ``ts = 1/fs``.

    Parameters
    ----------
    amplitude_pp : float
        Peak-to-peak amplitude (m), > 0.
    period : float, optional
        Wanted period (s).  The velocity bound is then the lowest that makes a
        move fit in ``period/2 - dwell``; the remainder (under a sample or so)
        is added to the dwell.  The period is rounded to an even number of
        samples.  Give either ``period`` or ``v``.
    v : float, optional
        Velocity bound (m/s); default :data:`DEFAULT_V` when ``period`` is not given.
    a, j, d : float
        Acceleration, jerk and snap bounds.
    dwell : float
        Rest (s) at each end, >= 0, rounded to whole samples.
    periods : int
        Number of periods, >= 1.
    fs : float
        Sample rate (Hz).

    Returns
    -------
    Trajectory
        With ``period`` set and ``timing`` the timing of one move;
        ``peaks()`` gives the peak values.

    Raises
    ------
    ValueError
        A bad parameter (named), both ``period`` and ``v`` given, or a
        ``period`` too short for the bounds.
    """
    pp = _positive(amplitude_pp, 'amplitude_pp')
    fs = _check_fs(fs)
    ts = 1.0 / fs
    a = _positive(a, 'a')
    j = _positive(j, 'j')
    d = _positive(d, 'd')
    dw = _nonnegative(dwell, 'dwell', 's')
    if isinstance(periods, bool) or not isinstance(periods, (int, np.integer)) or periods < 1:
        raise ParameterError(f'periods must be an integer >= 1, got {periods!r}')
    n_dwell = round(dw * fs)
    if period is not None and v is not None:
        raise ParameterError('give either period or v (the velocity bound follows from the period)')
    if period is None:
        timing = make4(pp, DEFAULT_V if v is None else v, a, j, d, ts)
        n_move = round(timing.duration * fs)
        n_half = n_move + n_dwell
    else:
        per = _positive(period, 'period')
        n_half = round(per * fs / 2)
        budget = (n_half - n_dwell) * ts  # time available for one move
        fastest = make4(pp, 1e3 * pp / ts, a, j, d, ts)
        if budget <= 0.0 or fastest.duration > budget * (1 + 1e-9):
            shortest = 2 * (fastest.duration + n_dwell * ts)
            raise ParameterError(f'period must be >= {shortest:.6g} s for dwell={dw:g} s and bounds '
                             f'a={a:g}, j={j:g}, d={d:g}, got {period!r}')
        # duration falls as v rises (until v stops binding): bisect in log(v)
        lo, hi = pp / budget, fastest.bounds['velocity']
        if make4(pp, lo, a, j, d, ts).duration <= budget * (1 + 1e-9):
            hi = lo
        for _ in range(100):
            if hi / lo < 1 + 1e-12:
                break
            mid = math.sqrt(lo * hi)
            if make4(pp, mid, a, j, d, ts).duration <= budget * (1 + 1e-9):
                hi = mid
            else:
                lo = mid
        timing = make4(pp, hi, a, j, d, ts)
        n_move = round(timing.duration * fs)
        n_dwell = n_half - n_move
    up = profile(timing, fs, start=-pp / 2)
    n_period = 2 * n_half
    n = periods * n_period + 1
    k = np.arange(n)
    phase = k % n_period
    out = {name: np.zeros(n) for name in ('pos', 'vel', 'acc', 'jerk', 'snap')}
    out['pos'][:] = -pp / 2
    moving_up = phase < n_move
    dwell_top = (phase >= n_move) & (phase < n_half)
    moving_down = (phase >= n_half) & (phase < n_half + n_move)
    idx_up = phase[moving_up]
    idx_down = phase[moving_down] - n_half
    for name, arr in out.items():
        src = getattr(up, name)
        arr[moving_up] = src[idx_up]
        # the way back mirrors the way up about 0 (the triangle is centred)
        arr[moving_down] = -src[idx_down]
    out['pos'][dwell_top] = pp / 2
    out['snap'][-1] = 0.0  # the last sample ends the run at rest, not a new move
    return Trajectory(t=k / fs, fs=fs, timing=timing, period=n_period / fs, **out)
