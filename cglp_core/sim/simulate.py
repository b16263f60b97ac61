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
Offline closed-loop simulation of a reset controller and the stage, at ``fs``.

The loop, per sample ``k`` (this is the order the ROS lockstep loop uses too;
reproduce it to get the same error sequence)::

    y_k     = plant measurement (encoder reading, quantized if configured)
    y_fb    = y_k + n_k                      injected measurement noise
    e_fb    = r_k - y_fb                     what the controller sees
    e_k     = r_k - y_k                      the reported error (no noise)
    u_k     = controller.step(e_fb, u_ff_k)  RuntimeController.step: reset,
                                             output, saturation, update
    plant advances one sample with u_k held (ZOH) -> y_{k+1}

``n`` comes from :func:`measurement_noise` (``default_rng(seed).uniform(-a, a, N)``).
Divergence (:class:`~cglp_core.runtime.divergence.DivergenceMonitor` semantics on
``e_k`` and the unsaturated command) stops the run early and is reported
instead of huge numbers.

Plants
------
* any python-control / scipy LTI model (continuous: discretized exactly with
  zero-order hold by ``scipy.signal.cont2discrete``; or discrete with
  ``dt = 1/fs``), strictly proper, wrapped in :class:`LTIPlant`;
* a nonlinear plant hook: any object with ``reset(position)``, ``measure()``
  and ``kernel() -> (step_fn, state, params)`` where
  ``step_fn(state, params, u) -> next measurement`` is a numba function of
  signature ``float64(float64[::1], float64[::1], float64)`` -- e.g.
  :class:`stage_sim.physics.Stage` (the ``spyder`` preset).  The compiled loop
  (:func:`closed_loop_kernel`) takes it as a first-class function argument,
  so it stays cached on disk.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
import threading
import warnings
import zlib

from cglp_core._jit import jit, kernel
from cglp_core.design import default_plant
from cglp_core.errors import ParameterError
from cglp_core.runtime.controller import (
    controller_sample,
    P_AW,
    P_AWK,
    P_BAND,
    P_CINT,
    P_D,
    P_FILT,
    P_HOLD,
    P_INT,
    P_UMAX,
    P_UMIN,
    reset_rule,
    RuntimeController,
    S_SCRATCH,
)
from cglp_core.runtime.divergence import divergence_message, DivergenceMonitor, SIGNALS
from cglp_core.sim.metrics import DEFAULT_SKIP_S, metrics
import numpy as np

__all__ = ['measurement_noise', 'saturated_percent', 'LTIPlant', 'SimResult', 'simulate',
           'linear_closed_loop', 'discretize_plant', 'closed_loop_kernel', 'lti_plant_step']


def measurement_noise(n: int, amplitude: float, seed: int) -> np.ndarray:
    """
    Uniform measurement noise in ``[-amplitude, amplitude]`` (m), reproducible.

    Exactly ``numpy.random.default_rng(seed).uniform(-amplitude, amplitude, n)``.
    """
    if isinstance(n, bool) or int(n) != n or n < 0:
        raise ParameterError(f'n must be an integer >= 0, got {n!r}')
    a = float(amplitude)
    if not math.isfinite(a) or a < 0.0:
        raise ParameterError(f'amplitude must be a finite number >= 0 (m), got {amplitude!r}')
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ParameterError(f'seed must be an integer >= 0, got {seed!r}')
    return np.random.default_rng(int(seed)).uniform(-a, a, int(n))


# ------------------------------------------------------------------ plants
def _plant_signature():
    from numba import types
    f8 = types.float64
    return f8(f8[::1], f8[::1], f8)


@kernel(signature=_plant_signature)
def lti_plant_step(state, params, u):
    """
    ZOH step of a discrete LTI plant; returns the (quantized) next output.

    ``params = [n, q, Ad (row-major), Bd, Cd]``, ``state = [x, n scratch]``.
    """
    n = int(params[0])
    q = params[1]
    a0 = 2
    b0 = a0 + n * n
    c0 = b0 + n
    for i in range(n):
        acc = params[b0 + i] * u
        for j in range(n):
            acc += params[a0 + i * n + j] * state[j]
        state[n + i] = acc
    y = 0.0
    for i in range(n):
        state[i] = state[n + i]
        y += params[c0 + i] * state[i]
    if q > 0.0:
        y = math.floor(y / q + 0.5) * q
    return y


def discretize_plant(plant, fs: float):
    """``(Ad, Bd, Cd)`` of a strictly proper SISO plant, exact ZOH at ``fs``."""
    import control
    from scipy.signal import cont2discrete
    if isinstance(plant, tuple):
        plant = control.tf(*plant)
    try:
        sys = control.ss(plant)
    except Exception as exc:  # noqa: BLE001 - any conversion failure is a bad argument
        raise ParameterError(f'plant must be an LTI model, got {type(plant).__name__}: {exc}') \
            from None
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise ParameterError('plant must be single-input single-output')
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    if np.any(D != 0.0):
        raise ParameterError('plant must be strictly proper (D = 0): a feedthrough would make '
                             'the sampled loop algebraic')
    dt = 1.0 / fs
    if sys.isctime():
        Ad, Bd, Cd, _, _ = cont2discrete((A, B, C, D), dt, method='zoh')
    else:
        if sys.dt is True or abs(float(sys.dt) - dt) > 1e-12 * dt:
            raise ParameterError(f'a discrete plant must have dt = 1/fs = {dt:g} s, got {sys.dt}')
        Ad, Bd, Cd = A, B, C
    return np.asarray(Ad, float), np.asarray(Bd, float).ravel(), np.asarray(Cd, float).ravel()


class LTIPlant:
    """
    A linear plant stepped exactly with ZOH, with the Stage hook interface.

    Parameters
    ----------
    plant : LTI, optional
        Strictly proper SISO model in m/V (default the stage model).
    fs : float
        Sampling frequency, Hz.
    quantization : float
        Encoder resolution, m (0: none); the reading is
        ``floor(y/q + 0.5) q`` like :mod:`stage_sim`.

    """

    def __init__(self, plant=None, fs: float = 10e3, quantization: float = 0.0):
        fs = float(fs)
        if not math.isfinite(fs) or fs <= 0.0:
            raise ParameterError(f'fs must be a finite frequency > 0 Hz, got {fs!r}')
        q = float(quantization)
        if not math.isfinite(q) or q < 0.0:
            raise ParameterError(
                f'quantization must be a finite step >= 0 (m), got {quantization!r}')
        self.fs = fs
        self.Ad, self.Bd, self.Cd = discretize_plant(default_plant() if plant is None
                                                     else plant, fs)
        n = self.Ad.shape[0]
        self._params = np.concatenate([[n, q], self.Ad.ravel(), self.Bd, self.Cd])
        self._state = np.zeros(2 * n)
        self._y = 0.0
        self.reset(0.0)

    @property
    def n_states(self) -> int:
        return self.Ad.shape[0]

    def reset(self, position: float = 0.0) -> None:
        """At rest (a fixed point under a constant command) at output ``position`` (m)."""
        n = self.n_states
        x = float(position)
        if not math.isfinite(x):
            raise ParameterError(f'position must be finite (m), got {position!r}')
        K = np.zeros((n + 1, n + 1))
        K[:n, :n] = self.Ad - np.eye(n)
        K[:n, n] = self.Bd
        K[n, :n] = self.Cd
        rhs = np.zeros(n + 1)
        rhs[n] = x
        sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
        self._state[:] = 0.0
        self._state[:n] = sol[:n]
        y = float(self.Cd @ sol[:n])
        q = self._params[1]
        self._y = math.floor(y / q + 0.5) * q if q > 0.0 else y
        self.holding_input = float(sol[n])

    def measure(self) -> float:
        return self._y

    def step(self, u: float) -> float:
        self._y = lti_plant_step(self._state, self._params, float(u))
        return self._y

    def kernel(self):
        """Return ``(step_fn, state, params)``, the plain kernel; the simulator compiles it."""
        return lti_plant_step, self._state, self._params


# ------------------------------------------------------------------ the loop
def _loop_signature():
    from numba import types
    f8 = types.float64
    plant_fn = types.FunctionType(f8(f8[::1], f8[::1], f8))
    v = f8[::1]
    return types.int64(plant_fn, v, v, f8, f8[:, ::1], v, v, v, v, v, v, v, v, v, v)


def _code_fingerprint(*funcs) -> bytes:
    out = b''
    for f in funcs:
        code = f.__code__
        out += code.co_code + repr(code.co_consts).encode() + repr(code.co_names).encode()
    return out


#: Fingerprint of the packed-controller layout and the controller sample the loop inlines.
_LAYOUT_TAG = zlib.crc32(repr((P_D, P_UMIN, P_UMAX, P_AW, P_INT, P_AWK, P_CINT, P_BAND, P_HOLD,
                               P_FILT, S_SCRATCH)).encode()
                         + _code_fingerprint(controller_sample, reset_rule))

_LOOPS: dict = {}
_LOOP_LOCK = threading.Lock()


def closed_loop_kernel(n: int, compiled: bool = True):
    """
    Return the closed-loop kernel for a controller of ``n`` states.

    Returns ``closed_loop(plant_fn, pstate, pparams, y0, M, p, s, r, uff,
    noise, div, e_out, u_out, y_out, counts) -> samples run``: the loop of
    the module notes on the packed controller arrays
    (:func:`cglp_core.runtime.controller.pack_controller`).  ``div = [enabled, e_limit,
    u_limit, hold]``; on divergence ``counts[2]`` holds the signal code (1:
    e, 2: u) and the run stops after that sample.

    The controller sample is :func:`cglp_core.runtime.controller.controller_sample`,
    the same function :meth:`RuntimeController.step` runs, with ``n`` a
    compile-time constant (a closure constant) and the scalar parameters read
    once before the loop: numba inlines it, the small matrix products unroll
    and nothing is called per sample but the plant.
    ``compiled=False`` gives the same function as plain Python.  Each ``n``
    is compiled once and cached on disk under its own name.
    """
    n = int(n)
    key = (n, bool(compiled))
    with _LOOP_LOCK:
        done = _LOOPS.get(key)
        if done is None:
            done = _LOOPS[key] = _make_loop(n, bool(compiled))
    return done


def _make_loop(n: int, compiled: bool):
    """Build (and compile) the loop of :func:`closed_loop_kernel` for ``n`` states."""

    def closed_loop(plant_fn, pstate, pparams, y0, M, p, s, r, uff, noise, div, e_out,
                    u_out, y_out, counts):
        check = div[0] != 0.0
        e_limit = div[1]
        u_limit = div[2]
        hold = div[3]
        run_e = counts[0]
        run_u = counts[1]
        d = p[P_D]
        u_min = p[P_UMIN]
        u_max = p[P_UMAX]
        aw = p[P_AW]
        ii = int(p[P_INT])
        awk = p[P_AWK]
        c_int = p[P_CINT]
        band = p[P_BAND]
        reset_hold = p[P_HOLD]
        reset_filter = p[P_FILT]
        y = y0
        for k in range(r.size):
            y_fb = y + noise[k]
            e_fb = r[k] - y_fb
            e = r[k] - y
            u = controller_sample(M, s, e_fb, uff[k], n, d, u_min, u_max, aw, ii, awk, c_int,
                                  band, reset_hold, reset_filter)
            u_unsat = s[n + 2]
            e_out[k] = e
            u_out[k] = u
            y_out[k] = y
            if check:
                run_e = run_e + 1.0 if abs(e) > e_limit else 0.0
                run_u = run_u + 1.0 if abs(u_unsat) > u_limit else 0.0
                if run_e >= hold or run_u >= hold:
                    counts[0] = run_e
                    counts[1] = run_u
                    counts[2] = 1.0 if run_e >= hold else 2.0
                    return k + 1
            y = plant_fn(pstate, pparams, u)
        counts[0] = run_e
        counts[1] = run_u
        return r.size

    # numba's disk cache is invalidated by changes to this file only; the packed
    # layout and the inlined controller sample live in runtime/controller.py, so
    # their fingerprint is part of the cached name.
    tag = f'closed_loop_n{n}_p{_LAYOUT_TAG}'
    closed_loop.__qualname__ = tag
    closed_loop.__name__ = tag
    return _compile_loop(closed_loop) if compiled else closed_loop


def _compile_loop(func):
    import types

    import numba
    # the compiled sample (numba inlines it: it is marked inline='always')
    glb = dict(func.__globals__, controller_sample=jit(controller_sample))
    target = types.FunctionType(func.__code__, glb, func.__name__, func.__defaults__,
                                func.__closure__)
    target.__qualname__ = func.__qualname__
    return numba.njit(_loop_signature(), cache=True, nogil=True)(target)


@dataclass
class SimResult:
    """
    Outcome of :func:`simulate`.

    Attributes
    ----------
    t, r, e, u, y, u_ff, noise : ndarray
        Time (s), reference, reported error ``r - y`` (no noise), command
        (saturated), encoder reading, feedforward and injected noise, one
        entry per simulated sample (shorter than the input on divergence).
    fs : float
    samples : int
        Samples simulated.
    diverged : bool
    diverged_at : float or None
        Detection time, s.
    diverged_signal : str or None
        ``'e'`` or ``'u'``.
    e_rms_nm, e_max_nm : float
        Metrics (:func:`cglp_core.sim.metrics.metrics` with ``skip_s``); NaN when
        the run diverged.
    skip_s : float
    reset_count : int
        Resets of the controller during the run.
    message : str
    command_limits : tuple of float
        The controller's ``(u_min, u_max)``, V (infinite: no limit).

    """

    t: np.ndarray
    r: np.ndarray
    e: np.ndarray
    u: np.ndarray
    y: np.ndarray
    u_ff: np.ndarray
    noise: np.ndarray
    fs: float
    samples: int
    diverged: bool
    diverged_at: float | None
    diverged_signal: str | None
    e_rms_nm: float
    e_max_nm: float
    skip_s: float
    reset_count: int
    message: str
    info: dict = field(default_factory=dict)
    command_limits: tuple = (-math.inf, math.inf)

    @property
    def peak_u(self) -> float:
        """Largest ``|u|`` of the run, V (NaN for an empty run)."""
        return float(np.max(np.abs(self.u))) if self.u.size else math.nan

    @property
    def saturated_pct(self) -> float:
        """Share of samples with the command at a limit, % (0 without limits)."""
        return saturated_percent(self.u, self.command_limits)

    def summary(self) -> dict:
        """Return a JSON-ready summary; NaN metrics become None."""
        def num(v):
            return None if v is None or not math.isfinite(v) else float(v)
        return {'e_rms_nm': num(self.e_rms_nm), 'e_max_nm': num(self.e_max_nm),
                'diverged': bool(self.diverged), 'diverged_at': num(self.diverged_at),
                'samples': int(self.samples), 'reset_count': int(self.reset_count),
                'peak_u_v': num(self.peak_u), 'saturated_pct': num(self.saturated_pct),
                'message': self.message}


def saturated_percent(u, limits) -> float:
    """Share of the commands ``u`` at or beyond ``limits = (u_min, u_max)``, in %."""
    u = np.asarray(u, dtype=float)
    if not u.size:
        return math.nan
    lo, hi = limits
    # a relative tolerance: a clamped command equals the limit to the last bit, but a
    # command read back from a bag went through a float round trip
    at_limit = (u >= hi - 1e-9 * abs(hi)) | (u <= lo + 1e-9 * abs(lo))
    return float(100.0 * np.mean(at_limit))


def _as_signal(x, n, name):
    if x is None:
        return np.zeros(n)
    a = np.ascontiguousarray(x, dtype=float)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ParameterError(f'{name} must be a finite array of the same length as r ({n}), '
                             f'got shape {a.shape}')
    return a


def _is_dispatcher(fn) -> bool:
    return hasattr(fn, 'py_func') and hasattr(fn, 'signatures')


def simulate(controller, r, u_ff=None, noise=None, plant=None, fs: float | None = None,
             quantization: float = 0.0, y0: float | None = None, reset_plant: bool = True,
             divergence: DivergenceMonitor | None | str = 'default',
             skip_s: float = DEFAULT_SKIP_S, **runtime_kwargs) -> SimResult:
    """
    Simulate the sampled closed loop (order in the module notes).

    Parameters
    ----------
    controller : RuntimeController or Design
        A runtime controller is used as it is (its state carries over and is
        advanced); a Design is built with ``RuntimeController(design, fs=fs,
        **runtime_kwargs)``.
    r : array_like
        Reference, m, one sample per period.
    u_ff : array_like, optional
        Feedforward command, V (default zeros).
    noise : array_like, optional
        Measurement noise added to the fed-back position, m (default zeros).
    plant : LTI model or plant hook, optional
        See the module notes; default the stage model (ZOH).
    fs : float, optional
        Sampling frequency, Hz (default the controller's, else 10 kHz).
    quantization : float
        Encoder resolution for an LTI plant, m (0: none).  A hook quantizes
        itself.
    y0 : float, optional
        Initial position; default ``r[0]``.
    reset_plant : bool
        Put the plant at rest at ``y0`` first (default True).
    divergence : DivergenceMonitor, None or 'default'
        Limits for early stopping (its ``e_limit``, ``u_limit``,
        ``hold_samples``); None disables; ``'default'`` is
        ``DivergenceMonitor()``.
    skip_s : float
        Settling window for the metrics, s.
    **runtime_kwargs
        Options of the :class:`~cglp_core.runtime.controller.RuntimeController` built
        when ``controller`` is a Design (``method``, ``u_min``, ...).

    Returns
    -------
    SimResult

    """
    if isinstance(controller, RuntimeController):
        if runtime_kwargs:
            raise ParameterError(f'runtime options {sorted(runtime_kwargs)} need a Design, '
                                 'not a RuntimeController')
        rc = controller
        if fs is not None and abs(float(fs) - rc.fs) > 1e-9 * rc.fs:
            raise ParameterError(f'fs = {fs!r} differs from the controller rate {rc.fs:g} Hz')
        fs = rc.fs
    else:
        fs = 10e3 if fs is None else fs
        rc = RuntimeController(controller, fs=fs, **runtime_kwargs)
        fs = rc.fs
    r = np.ascontiguousarray(r, dtype=float)
    if r.ndim != 1 or r.size == 0 or not np.all(np.isfinite(r)):
        raise ParameterError('r must be a non-empty one-dimensional array of finite positions (m)')
    n = r.size
    skip = float(skip_s)
    if not math.isfinite(skip) or skip < 0.0 or round(skip * fs) >= n:
        raise ParameterError(f'skip_s must lie in [0, {n / fs:g}) s (the run length), '
                             f'got {skip_s!r}')
    u_ff = _as_signal(u_ff, n, 'u_ff')
    noise = _as_signal(noise, n, 'noise')
    if divergence == 'default':
        divergence = DivergenceMonitor()
    if divergence is not None and not isinstance(divergence, DivergenceMonitor):
        raise ParameterError('divergence must be a DivergenceMonitor, None or "default"')
    if plant is None or not hasattr(plant, 'kernel'):
        plant = LTIPlant(plant, fs, quantization)
    elif quantization:
        raise ParameterError(
            'quantization applies to LTI plants; configure the plant hook instead')
    if abs(getattr(plant, 'fs', fs) - fs) > 1e-9 * fs:
        raise ParameterError(f'the plant runs at {plant.fs:g} Hz, the controller at {fs:g} Hz')
    start = float(r[0]) if y0 is None else float(y0)
    if reset_plant:
        plant.reset(start)
    y_first = float(plant.measure())
    step_fn, pstate, pparams = plant.kernel()
    if divergence is None:
        div = np.zeros(4)
    else:
        div = np.array([1.0, divergence.e_limit, divergence.u_limit,
                        float(divergence.hold_samples)])
    e_out, u_out, y_out = np.empty(n), np.empty(n), np.empty(n)
    counts = np.zeros(3)
    # A pending set_gamma switches at the first sample, as rc.step would do.
    rc.apply_pending(float(r[0]) - (y_first + float(noise[0])))
    M, p, s = rc.packed
    resets_before = rc.reset_count
    args = (pstate, pparams, y_first, M, p, s, r, u_ff, noise, div, e_out, u_out, y_out,
            counts)
    compiled = False
    if rc.backend == 'numba':
        if step_fn is lti_plant_step:
            step_fn = jit(lti_plant_step)
        if _is_dispatcher(step_fn):
            compiled = True
        else:
            warnings.warn('the plant step function is not compiled: running the loop in '
                          'Python', RuntimeWarning, stacklevel=2)
    loop = closed_loop_kernel(rc.n_states, compiled)
    done = int(loop(step_fn, *args))
    diverged = counts[2] != 0.0
    sig = SIGNALS.get(int(counts[2])) if diverged else None
    if diverged:
        at = (done - 1) / fs
        message = divergence_message(done - 1, sig, fs, divergence.e_limit,
                                     divergence.u_limit, divergence.hold_samples)
        rms = mx = float('nan')
    else:
        at = None
        m = metrics(e_out, fs, skip_s)
        rms, mx = m['e_rms_nm'], m['e_max_nm']
        message = f'ok: e_rms = {rms:.1f} nm, max |e| = {mx:.1f} nm'
    return SimResult(t=np.arange(done) / fs, r=r[:done], e=e_out[:done], u=u_out[:done],
                     y=y_out[:done], u_ff=u_ff[:done], noise=noise[:done], fs=fs,
                     samples=done, diverged=bool(diverged), diverged_at=at,
                     diverged_signal=sig, e_rms_nm=rms, e_max_nm=mx, skip_s=float(skip_s),
                     reset_count=rc.reset_count - resets_before, message=message,
                     command_limits=(rc.u_min, rc.u_max))


def linear_closed_loop(dc, plant=None, fs: float | None = None):
    """
    Build the sampled loop without reset and saturation, as a discrete ``control.StateSpace``.

    State ``[x_plant; x_controller]``, inputs ``[r, n, u_ff]``, outputs
    ``[e, u]`` (``e = r - y``), same timing as :func:`simulate`.  At
    ``gamma = 1`` and without saturation :func:`simulate` reproduces it.

    Parameters
    ----------
    dc : DiscreteController
        The discretized controller (its reset is ignored).
    plant : LTI, optional
        Default the stage model.
    fs : float, optional
        Default ``dc.fs``.

    """
    import control
    fs = dc.fs if fs is None else float(fs)
    Ap, Bp, Cp = discretize_plant(default_plant() if plant is None else plant, fs)
    nc = dc.n_states
    Bp = Bp.reshape(-1, 1)
    Cp = Cp.reshape(1, -1)
    Ac, Bc, Cc, Dc = dc.A, dc.B.reshape(-1, 1), dc.C.reshape(1, -1), dc.D
    A = np.block([[Ap - Bp @ (Dc * Cp), Bp @ Cc], [-Bc @ Cp, Ac]])
    # inputs r, n, u_ff: e_fb = r - Cp xp - n, u = Cc xc + Dc e_fb + u_ff
    B = np.block([[Bp * Dc, -Bp * Dc, Bp], [Bc, -Bc, np.zeros((nc, 1))]])
    C = np.block([[-Cp, np.zeros((1, nc))], [-Dc * Cp, Cc]])
    D = np.array([[1.0, 0.0, 0.0], [Dc, -Dc, 1.0]])
    return control.ss(A, B, C, D, 1.0 / fs)
