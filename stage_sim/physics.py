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
Emulator of one axis of the Spyder stage: the identified model plus real effects.

The nominal model (SPEC section 4, :func:`cglp_core.model.plant.stage_model`) read as
a mass on a spring, in the identified units::

    m x'' + c x' + k x = b u,    m = 175.9, c = 7738, k = 1.361e6, b = 142.9

with ``x`` in metres and ``u`` in volts (``b`` is the identified 1.429e8 um/V
numerator times 1e-6).  On top of it, each switchable (:class:`StageConfig`):

* flexure hardening: spring force ``k x (1 + hardening (x / hardening_ref)^2)``;
* a collocated second mode: the moving mass ``m`` split into ``m1`` (actuator
  and encoder) and ``m2 = mode_mass_ratio * m`` coupled to it by a spring
  ``k2`` and damper ``c2``; the encoder still reads ``x1``;
* amplifier saturation of the command at ``+/-saturation`` volts;
* end stops at ``+/-end_stop``: an inelastic stop (position clamped, outward
  velocity zeroed), checked at every integration substep;
* encoder quantization ``round(x1 / q) * q`` (round half up);
* uniform measurement noise in ``[-noise_amplitude, +noise_amplitude]``,
  reproducible for a seed;
* a transport delay of ``delay`` whole samples on the measurement.

Integration: the linear dynamics (no hardening, no end stop) are stepped with
the exact zero-order-hold discretization; otherwise fixed-step RK4 with
``substeps`` (>= 10) steps per sample.  Both are one numba kernel,
:func:`stage_step`, used by :meth:`Stage.step` and handed out by
:meth:`Stage.kernel` for compiled closed-loop simulation.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
import math

from cglp_core._jit import jit, kernel, numba_types
from cglp_core.errors import ParameterError
from cglp_core.model.plant import MODEL_DEN, MODEL_NUM_UM_PER_V, stage_model, UM
import numpy as np
from stage_sim.presets import PRESETS

__all__ = ['StageConfig', 'Stage', 'make_stage', 'nominal_plant', 'stage_step',
           'stage_step_py', 'step_signature', 'INTEGRATORS']

#: ``StageConfig.method``: exact ZOH when linear else RK4 (the first, the default), or forced.
INTEGRATORS = ('auto', 'zoh', 'rk4')

# numba is optional and imported lazily (cglp_core._jit): the kernels are plain
# Python functions; jit() compiles them (or loads numba's disk cache) on first
# use, and without numba (or with CGLP_NO_NUMBA=1) the same functions run as
# Python with identical arithmetic.


def step_signature():
    """
    Numba signature of :func:`stage_step`, for ``numba.types.FunctionType``.

    Imports numba; None without it.  See :meth:`Stage.kernel`.
    """
    t = numba_types()
    return None if t is None else t.float64(t.float64[::1], t.float64[::1], t.float64)


# Layout of the float64 ``params`` array (model normalised by the total mass m).
P_TS, P_NSUB, P_METHOD, P_MODE, P_B, P_C, P_K, P_HARD, P_XREF = range(9)
P_M1, P_M2, P_K2, P_C2, P_Q, P_USAT, P_DELAY, P_NOISE, P_XLIM = range(9, 18)
P_PHI = 18          # 4x4 ZOH transition matrix, row-major
P_GAM = P_PHI + 16  # 4 ZOH input vector
N_PARAMS = P_GAM + 4

# Layout of the float64 ``state`` array.
S_X1, S_V1, S_X2, S_V2, S_CONTACT, S_HITS, S_SAT, S_ATSTOP, S_MEAS, S_IDX = range(10)
S_RNG = 10          # 6 MRG32k3a words
S_BUF = S_RNG + 6   # delay ring buffer of past measurements
METHOD_ZOH, METHOD_RK4 = 0.0, 1.0

# MRG32k3a (L'Ecuyer 1999): designed for exact float64 arithmetic, so the
# compiled and the Python kernel draw bit-identical noise, and each stage owns
# its generator (numba's np.random state is one per thread, shared).
_M1 = 4294967087.0
_M2 = 4294944443.0
_A12, _A13N, _A21, _A23N = 1403580.0, 810728.0, 527612.0, 1370589.0
_NORM = 2.328306549295727688e-10


@kernel
def _uniform(state):
    s = S_RNG
    p1 = _A12 * state[s + 1] - _A13N * state[s]
    p1 -= float(int(p1 / _M1)) * _M1
    if p1 < 0.0:
        p1 += _M1
    state[s] = state[s + 1]
    state[s + 1] = state[s + 2]
    state[s + 2] = p1
    p2 = _A21 * state[s + 5] - _A23N * state[s + 3]
    p2 -= float(int(p2 / _M2)) * _M2
    if p2 < 0.0:
        p2 += _M2
    state[s + 3] = state[s + 4]
    state[s + 4] = state[s + 5]
    state[s + 5] = p2
    if p1 <= p2:
        return (p1 - p2 + _M1) * _NORM
    return (p1 - p2) * _NORM


@kernel
def _sample(state, params):
    """Read the encoder at the current position, with noise (no delay)."""
    y = state[S_X1]
    q = params[P_Q]
    if q > 0.0:
        y = math.floor(y / q + 0.5) * q
    amp = params[P_NOISE]
    if amp > 0.0:
        y += amp * (2.0 * _uniform(state) - 1.0)
    return y


@kernel
def _deriv(x1, v1, x2, v2, u, params):
    spring = params[P_K] * x1
    hard = params[P_HARD]
    if hard != 0.0:
        r = x1 / params[P_XREF]
        spring *= 1.0 + hard * r * r
    f1 = params[P_B] * u - params[P_C] * v1 - spring
    if params[P_MODE] != 0.0:
        f12 = params[P_K2] * (x2 - x1) + params[P_C2] * (v2 - v1)
        return v1, (f1 + f12) / params[P_M1], v2, -f12 / params[P_M2]
    return v1, f1, v2, 0.0


@kernel
def stage_step(state, params, u):
    """
    Advance the stage one sample with command ``u`` (V) held; return the measurement.

    Parameters
    ----------
    state, params : ndarray of float64, C-contiguous
        From :meth:`Stage.kernel`; ``state`` is updated in place.
    u : float
        Command in volts, held over the sample (saturation is applied here).

    Returns
    -------
    float
        The new encoder measurement in metres (quantized, noisy and delayed as
        configured); also stored in ``state``.

    """
    usat = params[P_USAT]
    sat = 0.0
    if u > usat:
        u = usat
        sat = 1.0
    elif u < -usat:
        u = -usat
        sat = 1.0
    state[S_SAT] = sat
    mode = params[P_MODE] != 0.0
    x1 = state[S_X1]
    v1 = state[S_V1]
    x2 = state[S_X2]
    v2 = state[S_V2]
    atstop = 0.0
    if params[P_METHOD] == METHOD_ZOH:
        z0, z1, z2, z3 = x1, v1, x2, v2
        p = P_PHI
        x1 = (params[p] * z0 + params[p + 1] * z1 + params[p + 2] * z2 + params[p + 3] * z3
              + params[P_GAM] * u)
        v1 = (params[p + 4] * z0 + params[p + 5] * z1 + params[p + 6] * z2 + params[p + 7] * z3
              + params[P_GAM + 1] * u)
        x2 = (params[p + 8] * z0 + params[p + 9] * z1 + params[p + 10] * z2
              + params[p + 11] * z3 + params[P_GAM + 2] * u)
        v2 = (params[p + 12] * z0 + params[p + 13] * z1 + params[p + 14] * z2
              + params[p + 15] * z3 + params[P_GAM + 3] * u)
    else:
        nsub = int(params[P_NSUB])
        h = params[P_TS] / nsub
        xlim = params[P_XLIM]
        contact = state[S_CONTACT]
        for _ in range(nsub):
            a0, a1, a2, a3 = _deriv(x1, v1, x2, v2, u, params)
            b0, b1, b2, b3 = _deriv(x1 + 0.5 * h * a0, v1 + 0.5 * h * a1,
                                    x2 + 0.5 * h * a2, v2 + 0.5 * h * a3, u, params)
            c0, c1, c2, c3 = _deriv(x1 + 0.5 * h * b0, v1 + 0.5 * h * b1,
                                    x2 + 0.5 * h * b2, v2 + 0.5 * h * b3, u, params)
            d0, d1, d2, d3 = _deriv(x1 + h * c0, v1 + h * c1, x2 + h * c2, v2 + h * c3,
                                    u, params)
            x1 += h / 6.0 * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
            v1 += h / 6.0 * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
            x2 += h / 6.0 * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
            v2 += h / 6.0 * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
            now = 0.0
            if x1 >= xlim:
                x1 = xlim
                if v1 > 0.0:
                    v1 = 0.0
                now = 1.0
            elif x1 <= -xlim:
                x1 = -xlim
                if v1 < 0.0:
                    v1 = 0.0
                now = 1.0
            if now != 0.0:
                atstop = 1.0
                if contact == 0.0:
                    state[S_HITS] += 1.0
            contact = now
        state[S_CONTACT] = contact
    if not mode:
        x2 = x1
        v2 = v1
    state[S_X1] = x1
    state[S_V1] = v1
    state[S_X2] = x2
    state[S_V2] = v2
    state[S_ATSTOP] = atstop
    y = _sample(state, params)
    n = int(params[P_DELAY])
    if n > 0:
        i = int(state[S_IDX])
        out = state[S_BUF + i]
        state[S_BUF + i] = y
        state[S_IDX] = float((i + 1) % n)
        y = out
    state[S_MEAS] = y
    return y


#: The kernel as plain Python (identical arithmetic), e.g. for debugging.
stage_step_py = stage_step


@kernel
def _run_open_loop(state, params, u):
    out = np.empty(u.size)
    for k in range(u.size):
        out[k] = stage_step(state, params, u[k])
    return out


def nominal_plant():
    """
    Return the linear model the ``nominal`` preset reproduces exactly, in m/V.

    Returns
    -------
    control.TransferFunction
        :func:`cglp_core.model.plant.stage_model`.

    """
    return stage_model()


def _number(value, name, lo, hi, *, lo_open=False, allow_inf=False, rng=None):
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    ok = not math.isnan(v) and (allow_inf or math.isfinite(v))
    ok = ok and (v > lo if lo_open else v >= lo) and v <= hi
    if not ok:
        raise ParameterError(f'{name} must be in {rng}, got {value!r}')
    return v


def _integer(value, name, lo, hi):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) \
            or not lo <= value <= hi:
        raise ParameterError(f'{name} must be an integer in [{lo}, {hi}], got {value!r}')
    return int(value)


@dataclass(frozen=True)
class StageConfig:
    """
    Parameters of the stage emulator (SI units); defaults are the ``nominal`` preset.

    Parameters
    ----------
    fs : float
        Control (sample) rate in Hz, (0, 1e6].  Default 10 kHz.
    hardening : float
        ``c`` in the flexure force ``k x (1 + c (x / hardening_ref)^2)``, [0, 1].
        0 is the linear spring.  The static gain at ``+/-hardening_ref`` is then
        ``1/(1 + c)`` of the centre's.
    hardening_ref : float
        Deflection (m) at which the secant stiffness is ``1 + c`` times the
        centre's, (0, 0.1].  Default 0.5 mm, the trajectory amplitude.
    mode_frequency : float
        Second (collocated) mode resonance in Hz; 0 = no second mode, else in
        [100, fs/2].  With total mass ``m``, ``m2 = r m``, ``m1 = (1 - r) m``:
        ``k2 = w^2 m1 m2 / m``, so ``w^2 = k2 (1/m1 + 1/m2)``; the
        anti-resonance is at ``mode_frequency * sqrt(1 - r)``.  The stiffness
        ``k`` to ground shifts both by < 0.01 % and is ignored in this mapping.
    mode_damping : float
        Damping ratio of the second mode, (0, 1]: ``c2 = 2 zeta w m1 m2 / m``.
    mode_mass_ratio : float
        ``r = m2 / m``, (0, 0.9].
    quantization : float
        Encoder resolution in m, [0, 1e-3]; 0 = none.
    saturation : float
        Amplifier limit in V, (0, inf]; inf = none.
    delay : int
        Measurement transport delay in samples, [0, 10000].
    noise_amplitude : float
        Uniform measurement noise half-width in m, [0, 1e-3]; 0 = none.
    noise_seed : int
        Seed of the noise generator, [0, 2**63 - 1].
    end_stop : float
        End-stop position ``+/-end_stop`` in m, (0, inf]; inf = none.
    substeps : int
        RK4 steps per sample, [10, 1000].
    method : {'auto', 'zoh', 'rk4'}
        ``'auto'`` uses the exact ZOH stepping when the dynamics are linear
        (``hardening == 0`` and no end stop) and RK4 otherwise; ``'zoh'`` is
        refused for non-linear dynamics.

    Raises
    ------
    ValueError
        A parameter outside its range; the message names it and the range.

    """

    fs: float = 10e3
    hardening: float = 0.0
    hardening_ref: float = 0.5e-3
    mode_frequency: float = 0.0
    mode_damping: float = 0.02
    mode_mass_ratio: float = 0.2
    quantization: float = 0.0
    saturation: float = math.inf
    delay: int = 0
    noise_amplitude: float = 0.0
    noise_seed: int = 0
    end_stop: float = math.inf
    substeps: int = 10
    method: str = 'auto'

    def __post_init__(self):
        set_ = lambda name, v: object.__setattr__(self, name, v)  # noqa: E731 (frozen)
        set_('fs', _number(self.fs, 'fs', 0.0, 1e6, lo_open=True, rng='(0, 1e6] Hz'))
        set_('hardening', _number(self.hardening, 'hardening', 0.0, 1.0, rng='[0, 1]'))
        set_('hardening_ref', _number(self.hardening_ref, 'hardening_ref', 0.0, 0.1,
                                      lo_open=True, rng='(0, 0.1] m'))
        f = _number(self.mode_frequency, 'mode_frequency', 0.0, self.fs / 2,
                    rng=f'0 (off) or [100, fs/2 = {self.fs / 2:g}] Hz')
        if 0.0 < f < 100.0:
            raise ParameterError('mode_frequency must be 0 (off) or in '
                                 f'[100, fs/2 = {self.fs / 2:g}] Hz, got {self.mode_frequency!r}')
        set_('mode_frequency', f)
        set_('mode_damping', _number(self.mode_damping, 'mode_damping', 0.0, 1.0,
                                     lo_open=True, rng='(0, 1]'))
        set_('mode_mass_ratio', _number(self.mode_mass_ratio, 'mode_mass_ratio', 0.0, 0.9,
                                        lo_open=True, rng='(0, 0.9]'))
        set_('quantization', _number(self.quantization, 'quantization', 0.0, 1e-3,
                                     rng='[0, 1e-3] m'))
        set_('saturation', _number(self.saturation, 'saturation', 0.0, math.inf, lo_open=True,
                                   allow_inf=True, rng='(0, inf] V'))
        set_('delay', _integer(self.delay, 'delay', 0, 10000))
        set_('noise_amplitude', _number(self.noise_amplitude, 'noise_amplitude', 0.0, 1e-3,
                                        rng='[0, 1e-3] m'))
        set_('noise_seed', _integer(self.noise_seed, 'noise_seed', 0, 2 ** 63 - 1))
        set_('end_stop', _number(self.end_stop, 'end_stop', 0.0, math.inf, lo_open=True,
                                 allow_inf=True, rng='(0, inf] m'))
        set_('substeps', _integer(self.substeps, 'substeps', 10, 1000))
        if self.method not in INTEGRATORS:
            raise ParameterError(f'method must be one of {", ".join(INTEGRATORS)}, '
                                 f'got {self.method!r}')
        if self.method == 'zoh' and not self.linear:
            raise ParameterError("method='zoh' is exact only for linear dynamics: it needs "
                                 'hardening = 0 and end_stop = inf')

    @property
    def linear(self) -> bool:
        """Tell whether the dynamics (not the sensor/actuator effects) are linear."""
        return self.hardening == 0.0 and math.isinf(self.end_stop)

    @property
    def integrator(self) -> str:
        """Return the stepping actually used: ``'zoh'`` or ``'rk4'``."""
        if self.method == 'auto':
            return 'zoh' if self.linear else 'rk4'
        return self.method


class Stage:
    """
    One emulated stage axis; see the module docstring for the physics.

    Parameters
    ----------
    config : StageConfig, optional
        Defaults to the ``nominal`` preset.

    Notes
    -----
    The stage starts with :meth:`reset` at position 0.  Every per-sample
    quantity lives in one float64 ``state`` array advanced by the kernel
    :func:`stage_step`, so :meth:`step` in Python and a compiled loop over
    :meth:`kernel` produce the same numbers and see the same stage.

    """

    def __init__(self, config: StageConfig | None = None):
        self.config = StageConfig() if config is None else config
        if not isinstance(self.config, StageConfig):
            raise ParameterError(f'config must be a StageConfig, got {type(config).__name__}')
        self._params = self._build_params(self.config)
        self._state = np.zeros(S_BUF + self.config.delay)
        self.reset(0.0)

    # -- construction -----------------------------------------------------
    @staticmethod
    def _physical(cfg: StageConfig):
        m, c, k = MODEL_DEN
        b = MODEL_NUM_UM_PER_V * UM
        out = {'b': b / m, 'c': c / m, 'k': k / m, 'm1': 1.0, 'm2': 0.0, 'k2': 0.0, 'c2': 0.0}
        if cfg.mode_frequency > 0.0:
            r = cfg.mode_mass_ratio
            w = 2.0 * math.pi * cfg.mode_frequency
            mu = r * (1.0 - r)  # reduced mass over total mass
            out.update(m1=1.0 - r, m2=r, k2=w * w * mu, c2=2.0 * cfg.mode_damping * w * mu)
        return out

    @classmethod
    def _linear_matrices(cls, cfg: StageConfig):
        """Continuous ``A`` (4x4) and ``B`` (4) of the linear part, normalised by mass."""
        p = cls._physical(cfg)
        A = np.zeros((4, 4))
        B = np.zeros(4)
        if cfg.mode_frequency > 0.0:
            m1, m2, k2, c2 = p['m1'], p['m2'], p['k2'], p['c2']
            A[0, 1] = A[2, 3] = 1.0
            A[1] = [-(p['k'] + k2) / m1, -(p['c'] + c2) / m1, k2 / m1, c2 / m1]
            A[3] = [k2 / m2, c2 / m2, -k2 / m2, -c2 / m2]
            B[1] = p['b'] / m1
        else:
            # the second pair mirrors the first, so x2 = x1 stays exact
            for i in (0, 2):
                A[i, i + 1] = 1.0
                A[i + 1, i] = -p['k']
                A[i + 1, i + 1] = -p['c']
                B[i + 1] = p['b']
        return A, B

    @classmethod
    def _build_params(cls, cfg: StageConfig) -> np.ndarray:
        p = cls._physical(cfg)
        par = np.zeros(N_PARAMS)
        par[P_TS] = 1.0 / cfg.fs
        par[P_NSUB] = cfg.substeps
        par[P_METHOD] = METHOD_ZOH if cfg.integrator == 'zoh' else METHOD_RK4
        par[P_MODE] = 1.0 if cfg.mode_frequency > 0.0 else 0.0
        par[P_B], par[P_C], par[P_K] = p['b'], p['c'], p['k']
        par[P_HARD], par[P_XREF] = cfg.hardening, cfg.hardening_ref
        par[P_M1], par[P_M2], par[P_K2], par[P_C2] = p['m1'], p['m2'] or 1.0, p['k2'], p['c2']
        par[P_Q], par[P_USAT], par[P_DELAY] = cfg.quantization, cfg.saturation, cfg.delay
        par[P_NOISE], par[P_XLIM] = cfg.noise_amplitude, cfg.end_stop
        # exact ZOH: expm of the augmented [[A, B], [0, 0]] * Ts
        A, B = cls._linear_matrices(cfg)
        M = np.zeros((5, 5))
        M[:4, :4] = A
        M[:4, 4] = B
        import scipy.linalg     # here: the other nodes import this module for its constants
        E = scipy.linalg.expm(M / cfg.fs)
        par[P_PHI:P_PHI + 16] = E[:4, :4].ravel()
        par[P_GAM:P_GAM + 4] = E[:4, 4]
        return par

    # -- public interface -------------------------------------------------
    @property
    def fs(self) -> float:
        """Sample rate in Hz."""
        return self.config.fs

    @property
    def ts(self) -> float:
        """Sample time in s."""
        return 1.0 / self.config.fs

    def holding_command(self, position: float) -> float:
        """
        Constant command (V) that holds the stage at rest at ``position`` (m).

        At rest every velocity is zero and the second-mode spring is relaxed
        (``x2 = x1``), so the only forces are the flexure and the actuator; the
        static balance ``b u = k x (1 + c (x / x_ref)^2)`` gives ``u``.  With
        hardening the centre-referenced linear estimate ``k x / b`` is too low
        by the factor ``1 + c (x / x_ref)^2``.  The value is not limited to the
        saturation: where ``|u| > saturation`` the stage cannot be held.
        """
        x = _number(position, 'position', -math.inf, math.inf, rng='(-inf, inf) m')
        p = self._physical(self.config)
        r = x / self.config.hardening_ref
        return p['k'] * x * (1.0 + self.config.hardening * r * r) / p['b']

    def reset(self, position: float = 0.0, seed: int | None = None) -> None:
        """
        Put the stage at rest at ``position`` (m), in static equilibrium.

        Velocities are zero, the second mass sits at the same position (its
        spring relaxed), end-stop counter and flags are cleared, the noise
        generator restarts from ``seed`` (default ``config.noise_seed``) and the
        delay line is filled with the reading at ``position``.  The stage stays
        there if it is commanded :meth:`holding_command` ``(position)``.

        Raises
        ------
        ValueError
            ``position`` is not finite or lies beyond the end stops.

        """
        lim = self.config.end_stop
        x = _number(position, 'position', -lim, lim, rng=f'[-{lim:g}, {lim:g}] m (end stops)')
        seed = self.config.noise_seed if seed is None else _integer(seed, 'seed', 0, 2 ** 63 - 1)
        st = self._state
        st[:] = 0.0
        st[S_X1] = st[S_X2] = x
        st[S_CONTACT] = 1.0 if abs(x) >= lim else 0.0
        words = np.random.SeedSequence(seed).generate_state(6, dtype=np.uint64)
        w1 = [float(int(v) % int(_M1)) for v in words[:3]]
        w2 = [float(int(v) % int(_M2)) for v in words[3:]]
        # MRG32k3a needs each component's three words not all zero
        st[S_RNG:S_RNG + 3] = w1 if any(w1) else [12345.0] * 3
        st[S_RNG + 3:S_RNG + 6] = w2 if any(w2) else [12345.0] * 3
        y = _sample(st, self._params)
        st[S_BUF:] = y
        st[S_MEAS] = y

    def step(self, u_volts: float) -> None:
        """
        Advance one sample with ``u_volts`` held (ZOH); saturation is applied.

        Raises
        ------
        ValueError
            ``u_volts`` is not a finite number.

        """
        u = _number(u_volts, 'u_volts', -math.inf, math.inf, rng='(-inf, inf) V (finite)')
        jit(stage_step)(self._state, self._params, u)

    def run(self, u) -> np.ndarray:
        """
        Open-loop: apply the commands ``u`` (V) in turn, return the measurements.

        Equivalent to ``[step(v) or measure() for v in u]`` but in compiled code.
        """
        u = np.ascontiguousarray(u, dtype=float)
        if u.ndim != 1 or not np.all(np.isfinite(u)):
            raise ParameterError('u must be a one-dimensional array of finite commands (V)')
        return jit(_run_open_loop)(self._state, self._params, u)

    def measure(self) -> float:
        """
        Read the encoder (m) at the current sample: quantized, noisy, delayed as configured.

        Reading twice returns the same value; the noise is drawn once per sample.
        """
        return float(self._state[S_MEAS])

    def position(self) -> float:
        """Return the true position of the encoder body (m)."""
        return float(self._state[S_X1])

    def velocity(self) -> float:
        """Return the true velocity of the encoder body (m/s)."""
        return float(self._state[S_V1])

    @property
    def at_end_stop(self) -> bool:
        """Tell whether the stage touched an end stop during the last step."""
        return bool(self._state[S_ATSTOP])

    @property
    def end_stop_hits(self) -> int:
        """Count the times the stage ran into an end stop since :meth:`reset`."""
        return int(self._state[S_HITS])

    @property
    def saturated(self) -> bool:
        """Tell whether the last step's command was clipped by the amplifier."""
        return bool(self._state[S_SAT])

    def kernel(self):
        """
        Return the compiled fast path: ``(step_fn, state, params)``.

        ``step_fn(state, params, u) -> float`` advances one sample in place and
        returns the new measurement; it is :func:`stage_step`, the function
        :meth:`step` calls, and ``state`` is this stage's own array, so
        :meth:`position`, :meth:`measure` etc. see what compiled code did.
        Both arrays are C-contiguous float64; do not resize them.

        Notes
        -----
        Checked with numba 0.68.1: an ``@njit`` function accepts ``step_fn`` as
        an argument and calls it (it is specialised on that dispatcher's
        type), but such a caller is never loaded from the on-disk cache
        (``cache=True`` misses in every new process and recompiles, ~0.1-0.5
        s).  Declaring the argument as a first-class function type,
        ``numba.types.FunctionType(step_signature())``, in an explicit signature
        of the caller makes it cacheable, and the dispatcher is accepted
        there as is.  The indirect call costs nothing measurable next to the
        RK4 step: a 200 000-sample ``spyder`` loop took 0.083 s either way.
        Without numba, ``step_fn`` is the plain Python function.

        """
        return jit(stage_step), self._state, self._params

    def __repr__(self) -> str:
        changed = {f.name: getattr(self.config, f.name) for f in fields(StageConfig)
                   if getattr(self.config, f.name) != f.default}
        args = ', '.join(f'{k}={v!r}' for k, v in changed.items())
        return f'Stage({args})'


def make_stage(preset: str = 'nominal', fs: float = 10e3, **overrides) -> Stage:
    """
    Build a :class:`Stage` from a named preset.

    Parameters
    ----------
    preset : {'nominal', 'spyder'}
        ``'nominal'``: the linear model only; ``'spyder'``: the realistic
        defaults documented in :mod:`stage_sim.presets`.
    fs : float
        Sample rate in Hz.
    **overrides
        Any :class:`StageConfig` field, replacing the preset's value.

    Raises
    ------
    ValueError
        Unknown preset or field, or a parameter out of range.

    """
    if preset not in PRESETS:
        raise ParameterError(f'preset must be one of {sorted(PRESETS)}, got {preset!r}')
    names = {f.name for f in fields(StageConfig)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ParameterError(f'unknown stage parameter(s) {unknown}; allowed: {sorted(names)}')
    return Stage(StageConfig(**{**PRESETS[preset], 'fs': fs, **overrides}))
