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
The real-time reset controller kernel (what the ROS controller node calls).

:class:`RuntimeController` runs a designed controller (a
:class:`cglp_core.design.Design`), discretized block by block by
:func:`cglp_core.runtime.discretize.discretize`, one sample at a time.

Per sample ``k`` (input ``e_k``, feedforward ``u_ff,k``):

1. **Reset** -- if ``e_k`` is non-zero and its sign differs from the sign of
   the last *non-zero* input, ``x <- A_rho x`` (``gamma`` on the reset
   element's states, 1 elsewhere).  At most one reset per sample.  An exact
   zero (frequent with a 100 nm encoder) neither resets nor forgets the last
   sign, so ``+, 0, 0, -`` resets once (at the ``-``) and ``+, 0, +`` never.
   With a reset variant (below) the same rule runs on a trigger signal.
2. **Output** -- ``v = C x + D e_k``, ``u_unsat = v + u_ff,k`` and the command
   ``u_k = min(max(u_unsat, u_min), u_max)``.
3. **Update** -- ``x <- A x + B e_k``, then anti-windup on the integrator state
   ``x_I`` (:attr:`DiscreteController.integrator_index`) when saturated:

   ``'conditional'`` (default; conditional integration / clamping)
       keep ``x_I`` at its previous value when ``u_unsat`` is beyond a limit and
       the update of ``x_I`` would push the output further beyond it
       (``sign(C_I dx_I) = sign(u_unsat - u_sat)``).
   ``'back-calculation'``
       ``x_I += Kb Ts (u_sat - u_unsat) / C_I``: the integral action's share of
       the output, ``C_I x_I``, is pulled back toward the limit at the rate
       ``Kb`` (1/s).  ``C_I`` (the combined output gain of ``x_I``) expresses
       the correction in volts, so ``Kb`` does not depend on the state
       realization.  Default ``Kb = wc`` (tracking time ``Tt = 1/wc``, between
       the derivative time ``a/wc`` and the integral time ``10/wc``); the
       correction contracts the excess by ``1 - Kb Ts`` per sample, so
       ``Kb Ts`` must lie in (0, 1].
   ``'none'``
       saturate the output only.

Both backends run the same plain-Python kernel functions: ``backend='numba'``
their compiled versions (lazy import, on-disk cache: a fresh process loads
them in milliseconds; see :mod:`cglp_core._jit`), ``backend='python'`` the
functions themselves; ``'auto'`` picks numba when it is installed and warns
once otherwise.  The two agree to rounding (bitwise in practice).

Reset variants (SPEC section 6; all off by default, and then bit-identical to
the plain zero-crossing rule above):

``reset_band`` delta (m)
    Reset when the trigger crosses ``-delta`` going up or ``+delta`` going
    down.  Two sides are remembered, the last non-zero sign of ``z - delta``
    and of ``z + delta``; a sample exactly on a band edge (frequent: the
    encoder quantizes e to whole counts) keeps that side's last sign, as an
    exact zero does for ``delta = 0``.  So with a band of one count the
    one-count chatter ``0, +1, 0, -1, 0`` (counts) never resets, while a
    swing from ``+2`` to ``0`` does.
``reset_min_interval`` rho (s)
    Time regularisation: a crossing less than ``rho`` after the previous
    reset is dropped (not deferred), i.e. the next reset may come ``j``
    samples after the last one only if ``j / fs >= rho``
    (:func:`reset_hold_samples`).
``reset_filter_hz`` (Hz)
    The trigger ``z`` is a first-order low-pass of e, ``z_k = z_{k-1} + c
    (e_k - z_{k-1})``, ``c = 1 - exp(-2 pi f Ts)``; without it ``z = e``.
    Only the reset decision uses ``z``; the controller input stays e.

Bumpless gamma change (:meth:`RuntimeController.set_gamma`): the controller is
redesigned with the same procedure and targets (goal, crossover, phase
margin); the switch happens at the next :meth:`~RuntimeController.step`.
``set_gamma`` is :meth:`~RuntimeController.prepare_gamma` (the redesign: pure,
milliseconds, may run in another thread) followed by
:meth:`~RuntimeController.set_pending` (cheap: arms the switch).  That
sample's reset decision is the *old* controller's.  The state keeps its block
structure (same element, so the same blocks in the same order) and every
state keeps its value and meaning -- the reset filter's output, the lead and
lead-lag filter states, the integral -- except the integrator state, which
absorbs the output difference: ``x_I += (u_old - u_new)/C'_I`` with
``u = C x + D e`` of the old and new controller at that sample
(:func:`bumpless_state`).  So the command at the switch sample is the old
controller's exactly, and from the next sample on the new dynamics act from
the kept states: the blocks whose parameters changed (reset filter corner
``wra``, ``Kp``, lead-lag scale ``a``) settle to their new behaviour within a
few of their time constants.  Measured in test_runtime on a 5 Hz tracking
loop: the command is continuous at the switch and then moves by at most
0.06 V per sample for a few samples, less than one reset of the same
controller moves it.
"""
from __future__ import annotations

import dataclasses
import math

from cglp_core._jit import jit, kernel, numba_available
from cglp_core.design import design_from_params, redesign
from cglp_core.errors import ParameterError
from cglp_core.model.elements import check_gamma
from cglp_core.runtime.discretize import DiscreteController, discretize
import numpy as np

__all__ = ['RuntimeController', 'PreparedGamma', 'ANTI_WINDUP', 'BACKENDS', 'pack_controller',
           'controller_sample', 'controller_step', 'controller_run', 'bumpless_state',
           'check_reset_variant', 'reset_hold_samples', 'reset_rule']

ANTI_WINDUP = ('conditional', 'back-calculation', 'none')
BACKENDS = ('auto', 'numba', 'python')
_AW_CODE = {'none': 0.0, 'conditional': 1.0, 'back-calculation': 2.0}

# Layout of the packed parameter vector ``p``.
P_D, P_UMIN, P_UMAX, P_AW, P_INT, P_AWK, P_CINT, P_BAND, P_HOLD, P_FILT = range(10)
N_P = 10
# ``M`` (shape (n + 3, n)): rows 0..n-1 A, row n B, row n+1 C, row n+2 reset vector.
# (The product A x runs over all n columns: with n a compile-time constant in the
# simulator it unrolls, which skipping A's structural zeros would prevent.)
# ``s`` (length 2n + 8): x, last side of +band (the last non-zero sign of e for
# band 0), reset count, u_unsat, saturation side (+1, -1, 0), then (at these
# offsets from n) the last side of -band, the samples left in the reset hold,
# the filtered trigger and the "reset decided" flag of a bumpless switch, then
# n scratch entries.
S_LOW, S_HOLD, S_FILT, S_DECIDED = 4, 5, 6, 7
S_SCRATCH = 8


# ---------------------------------------------------------------- kernels
def _ctrl_signature():
    from numba import types
    f8 = types.float64
    return f8(f8[:, ::1], f8[::1], f8[::1], f8, f8)


def _run_signature():
    from numba import types
    f8 = types.float64
    return types.void(f8[:, ::1], f8[::1], f8[::1], f8[::1], f8[::1], f8[::1])


def _reset_signature():
    from numba import types
    f8 = types.float64
    return types.boolean(f8[:, ::1], f8[::1], f8[::1], f8, types.int64)


def _sample_signature():
    from numba import types
    f8 = types.float64
    return f8(f8[:, ::1], f8[::1], f8, f8, types.int64, f8, f8, f8, f8, types.int64, f8, f8,
              f8, f8, f8)


@kernel(signature=_reset_signature)
def reset_rule(M, p, s, e, n):
    """
    Decide and apply this sample's reset for input ``e``; True if it reset.

    The reset stage of :func:`controller_sample` on its own (the module notes,
    "Reset variants"), for a bumpless switch: it marks the sample as decided,
    so the :func:`controller_sample` that follows at the same input skips its
    reset stage (the hold count and the trigger filter advance once per
    sample).  ``n`` must equal ``M.shape[1]`` (an argument, so that a caller
    with a compile-time ``n`` unrolls the reset).
    """
    band = p[P_BAND]
    z = e
    if p[P_FILT] != 0.0:
        z = s[n + S_FILT] + p[P_FILT] * (e - s[n + S_FILT])
        s[n + S_FILT] = z
    trigger = False
    side = z - band            # side of +band; exactly on it keeps the last side
    if side != 0.0:
        sg = 1.0 if side > 0.0 else -1.0
        if s[n] == 1.0 and sg == -1.0:
            trigger = True     # crossed +band going down
        s[n] = sg
    side = z + band            # side of -band
    if side != 0.0:
        sg = 1.0 if side > 0.0 else -1.0
        if s[n + S_LOW] == -1.0 and sg == 1.0:
            trigger = True     # crossed -band going up
        s[n + S_LOW] = sg
    hold = s[n + S_HOLD]
    if hold > 0.0:
        hold -= 1.0
    did = False
    if trigger and hold <= 0.0:
        for i in range(n):
            s[i] *= M[n + 2, i]
        s[n + 1] += 1.0
        hold = p[P_HOLD]
        did = True
    s[n + S_HOLD] = hold
    s[n + S_DECIDED] = 1.0
    return did


@kernel(signature=_sample_signature, inline='always')
def controller_sample(M, s, e, u_ff, n, d, u_min, u_max, aw, ii, awk, c_int, band, hold, filt):
    """
    One controller sample of ``n`` states; returns ``u_k``.

    The only copy of the sample (reset, output, saturation, update,
    anti-windup).  ``M`` and ``s`` are the packed matrices and state of
    :func:`pack_controller`; the scalars are the entries of its ``p`` (``d =
    p[P_D]``, ..., ``ii = int(p[P_INT])``; ``band``, ``hold`` and ``filt`` are
    the reset variant: ``p[P_BAND]`` in m, ``p[P_HOLD]`` in samples and the
    trigger filter's ``c``, 0 = off), passed by value so that a loop
    calling this per sample reads them once (stores to ``s`` may alias ``p``
    for the compiler, so it would reload them every sample otherwise).
    :func:`controller_step` calls it with ``n = M.shape[1]``, the simulator's
    closed loop with ``n`` a compile-time constant; numba inlines it in both,
    so the small products unroll.  ``n`` must equal ``M.shape[1]``.
    """
    # The reset stage is reset_rule written out (test_runtime and test_reset_variants
    # check that they agree): calling it, even marked inline='always', made the
    # simulator's closed loop 2.8x slower (15 against 43 Msamples/s, 6 states).
    if s[n + S_DECIDED] != 0.0:
        s[n + S_DECIDED] = 0.0         # a bumpless switch already decided this sample
    else:
        z = e
        if filt != 0.0:
            z = s[n + S_FILT] + filt * (e - s[n + S_FILT])
            s[n + S_FILT] = z
        trigger = False
        side = z - band
        if side != 0.0:
            sg = 1.0 if side > 0.0 else -1.0
            if s[n] == 1.0 and sg == -1.0:
                trigger = True
            s[n] = sg
        side = z + band
        if side != 0.0:
            sg = 1.0 if side > 0.0 else -1.0
            if s[n + S_LOW] == -1.0 and sg == 1.0:
                trigger = True
            s[n + S_LOW] = sg
        hold_left = s[n + S_HOLD]
        if hold_left > 0.0:
            hold_left -= 1.0
        if trigger and hold_left <= 0.0:
            for i in range(n):
                s[i] *= M[n + 2, i]
            s[n + 1] += 1.0
            hold_left = hold
        s[n + S_HOLD] = hold_left
    v = d * e
    for i in range(n):
        v += M[n + 1, i] * s[i]
    u_unsat = v + u_ff
    u = u_unsat
    side = 0.0
    if u_unsat > u_max:
        u = u_max
        side = 1.0
    elif u_unsat < u_min:
        u = u_min
        side = -1.0
    t = n + S_SCRATCH
    for i in range(n):
        acc = M[n, i] * e
        for j in range(n):
            acc += M[i, j] * s[j]
        s[t + i] = acc
    if ii >= 0 and side != 0.0:
        if aw == 1.0:
            if side * c_int * (s[t + ii] - s[ii]) > 0.0:
                s[t + ii] = s[ii]
        elif aw == 2.0:
            s[t + ii] += awk * (u - u_unsat)
    for i in range(n):
        s[i] = s[t + i]
    s[n + 2] = u_unsat
    s[n + 3] = side
    return u


@kernel(signature=_ctrl_signature)
def controller_step(M, p, s, e, u_ff):
    """One controller sample on packed arrays (see :func:`pack_controller`); returns ``u_k``."""
    return controller_sample(M, s, e, u_ff, M.shape[1], p[P_D], p[P_UMIN], p[P_UMAX], p[P_AW],
                             int(p[P_INT]), p[P_AWK], p[P_CINT], p[P_BAND], p[P_HOLD],
                             p[P_FILT])


@kernel(signature=_run_signature)
def controller_run(M, p, s, e, u_ff, out):
    """``controller_step`` over arrays: ``out[k] = step(e[k], u_ff[k])``."""
    for k in range(e.size):
        out[k] = controller_step(M, p, s, e[k], u_ff[k])


def check_reset_variant(reset_band=0.0, reset_min_interval=0.0, reset_filter_hz=0.0,
                        fs: float | None = None) -> tuple[float, float, float]:
    """
    Validate the reset-variant options; returns them as floats.

    Parameters
    ----------
    reset_band : float
        Reset band ``delta``, m, finite and >= 0 (0: zero crossings).
    reset_min_interval : float
        Time regularisation ``rho``, s, finite and >= 0 (0: off).
    fs : float, optional
        Sampling frequency, Hz, for the filter's Nyquist check (None: not checked).
    reset_filter_hz : float
        Corner of the first-order trigger filter, Hz: 0 (off) or in
        ``(0, fs/2)`` (``fs`` given).

    Raises
    ------
    ParameterError
        The first bad option, named in the message.

    """
    out = []
    for name, value, unit in (('reset_band', reset_band, 'm'),
                              ('reset_min_interval', reset_min_interval, 's'),
                              ('reset_filter_hz', reset_filter_hz, 'Hz')):
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ParameterError(f'{name} must be a number >= 0 ({unit}), got {value!r}') from None
        if not (math.isfinite(v) and v >= 0.0):
            raise ParameterError(f'{name} must be a finite number >= 0 ({unit}), got {value!r}')
        out.append(v)
    if fs is not None and out[2] > 0.0 and not out[2] < fs / 2.0:
        raise ParameterError(f'reset_filter_hz must lie below Nyquist ({fs / 2.0:g} Hz) or be 0, '
                             f'got {reset_filter_hz!r}')
    return out[0], out[1], out[2]


def reset_hold_samples(reset_min_interval: float, fs: float) -> int:
    """
    Fewest samples ``j`` after a reset at which the next may happen: ``j / fs >= rho``.

    ``ceil(rho fs)``, with a relative tolerance of 1e-9 so that an interval of
    a whole number of samples (1 ms at 10 kHz: 10) is not rounded up by the
    float product.  0 and 1 both mean no restriction (one reset per sample at most).
    """
    x = float(reset_min_interval) * float(fs)
    return int(math.ceil(x - 1e-9 * max(1.0, x)))


def pack_controller(dc: DiscreteController, u_min: float = -math.inf, u_max: float = math.inf,
                    anti_windup: str = 'none', aw_gain: float | None = None,
                    wc: float | None = None, reset_band: float = 0.0,
                    reset_min_interval: float = 0.0, reset_filter_hz: float = 0.0):
    """
    Pack a discrete controller for the kernels: ``(M, p, s)`` arrays.

    ``s`` is a fresh zero state.  See the module notes for the layout and
    :func:`check_reset_variant` for the reset-variant options.
    """
    n = dc.n_states
    M = np.zeros((n + 3, n))
    M[:n] = dc.A
    M[n] = dc.B
    M[n + 1] = dc.C
    M[n + 2] = dc.reset_vector
    p = np.zeros(N_P)
    p[P_D] = dc.D
    p[P_UMIN] = u_min
    p[P_UMAX] = u_max
    ii = -1 if dc.integrator_index is None else dc.integrator_index
    p[P_INT] = ii
    mode = anti_windup if ii >= 0 else 'none'
    p[P_AW] = _AW_CODE[mode]
    if ii >= 0:
        c_int = float(dc.C[ii])
        p[P_CINT] = c_int
        if mode == 'back-calculation':
            kb = aw_gain if aw_gain is not None else wc
            if kb is None:
                raise ParameterError(
                    'aw_gain is required for back-calculation without a design wc')
            kb = float(kb)
            # Kb Ts > 1 overshoots the limit every sample instead of contracting to it.
            if not (math.isfinite(kb) and 0.0 < kb * dc.dt <= 1.0):
                source = 'aw_gain' if aw_gain is not None else 'aw_gain (default: the design wc)'
                raise ParameterError(f'{source} must lie in (0, fs] = (0, {dc.fs:g}] 1/s, '
                                     f'got {kb!r}')
            if c_int == 0.0:
                raise ParameterError('back-calculation needs an integrator with a non-zero '
                                     'output gain')
            p[P_AWK] = kb * dc.dt / c_int
    band, interval, corner_hz = check_reset_variant(reset_band, reset_min_interval,
                                                    reset_filter_hz, dc.fs)
    p[P_BAND] = band
    p[P_HOLD] = reset_hold_samples(interval, dc.fs)
    # z_k = z_{k-1} + c (e_k - z_{k-1}): the first-order low-pass, exact for e held
    # over a sample; c = 0 marks "off" (c is in (0, 1) whenever the filter is on).
    p[P_FILT] = -math.expm1(-2.0 * math.pi * corner_hz * dc.dt) if corner_hz > 0.0 else 0.0
    s = np.zeros(2 * n + S_SCRATCH)
    return M, p, s


def bumpless_state(old: DiscreteController, new: DiscreteController, x, e: float
                   ) -> np.ndarray:
    """
    State for ``new`` whose output at input ``e`` equals ``old``'s at state ``x``.

    Every state is kept except the integrator's, which absorbs the output
    difference: ``x_I += (u_old - u_new) / C'_I`` with ``u = C x + D e``.
    Without an integrator (or with ``C'_I = 0``) the difference is spread
    over the linear blocks' states (least norm).  Returns a new array.
    """
    x = np.array(x, dtype=float)
    u_old = float(old.C @ x + old.D * e)
    u_new = float(new.C @ x + new.D * e)
    ii = new.integrator_index
    if ii is not None and new.C[ii] != 0.0:
        x[ii] += (u_old - u_new) / new.C[ii]
    else:
        c = new.C.copy()
        c[:new.n_reset] = 0.0
        norm = float(c @ c)
        if norm > 0.0:
            x += c * ((u_old - u_new) / norm)
    return x


def _check_limit(value, name):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f'{name} must be a number (V), got {value!r}') from None
    if math.isnan(v):
        raise ParameterError(f'{name} must be a number (V), got {value!r}')
    return v


@dataclasses.dataclass(frozen=True)
class PreparedGamma:
    """A redesigned, discretized controller to switch to (``RuntimeController.prepare_gamma``)."""

    design: object
    discrete: DiscreteController

    @property
    def gamma(self) -> float:
        return float(self.design.gamma)


class RuntimeController:
    """
    A designed reset controller running sample by sample (see the module notes).

    Parameters
    ----------
    design : cglp_core.design.Design
        The controller and its design numbers.
    fs : float
        Sampling frequency, Hz (default 10 kHz).
    method : {'tustin', 'zoh'}
        Discretization of each block.
    prewarp : bool or float
        Tustin prewarp: ``True`` at the design crossover, or a frequency in rad/s.
    u_min, u_max : float
        Command limits, V; ``u_min < u_max``, infinite values allowed.  The
        default is no limit: the limit belongs to the amplifier of the stage the
        controller runs against (:func:`stage_sim.presets.command_limits`), so
        the caller that knows the stage sets it.
    anti_windup : {'conditional', 'back-calculation', 'none'}
    aw_gain : float, optional
        Back-calculation gain ``Kb`` in 1/s, with ``Kb / fs`` in (0, 1]
        (default: the design crossover ``wc``).  Ignored by the other modes.
    backend : {'auto', 'numba', 'python'}
    plant : LTI, optional
        Plant for :meth:`set_gamma`'s redesign (default the stage model).
    reset_band : float
        Reset band ``delta``, m (module notes, "Reset variants"; 0: zero crossings).
    reset_min_interval : float
        Time regularisation ``rho``, s: no reset within ``rho`` of the previous one (0: off).
    reset_filter_hz : float
        Corner of the first-order low-pass on the reset trigger, Hz (0: off).

    Raises
    ------
    ValueError
        Any parameter out of range (named in the message).

    """

    def __init__(self, design, fs: float = 10e3, method: str = 'tustin', prewarp=False,
                 u_min: float = -math.inf, u_max: float = math.inf,
                 anti_windup: str = 'conditional',
                 aw_gain: float | None = None, backend: str = 'auto', plant=None,
                 reset_band: float = 0.0, reset_min_interval: float = 0.0,
                 reset_filter_hz: float = 0.0):
        if not hasattr(design, 'controller') or not hasattr(design, 'element'):
            raise ParameterError(f'design must be a cglp_core.design.Design, '
                                 f'got {type(design).__name__}')
        u_min = _check_limit(u_min, 'u_min')
        u_max = _check_limit(u_max, 'u_max')
        if not u_min < u_max:
            raise ParameterError(f'u_min must be below u_max, got u_min = {u_min!r}, '
                                 f'u_max = {u_max!r}')
        if anti_windup not in ANTI_WINDUP:
            raise ParameterError(f'anti_windup must be one of {", ".join(ANTI_WINDUP)}; '
                                 f'got {anti_windup!r}')
        if backend not in BACKENDS:
            raise ParameterError(f'backend must be one of {", ".join(BACKENDS)}; got {backend!r}')
        dc = discretize(design, fs, method, prewarp)
        reset_band, reset_min_interval, reset_filter_hz = check_reset_variant(
            reset_band, reset_min_interval, reset_filter_hz, dc.fs)
        if aw_gain is not None:
            try:
                aw_gain = float(aw_gain)
            except (TypeError, ValueError):
                raise ParameterError(f'aw_gain must be a number in (0, fs] 1/s, '
                                     f'got {aw_gain!r}') from None
        if backend == 'numba' and not numba_available():
            raise ParameterError("backend='numba' needs numba installed; use 'auto' or 'python'")
        use_numba = backend != 'python' and numba_available()
        self._options = {'fs': dc.fs, 'method': method, 'prewarp': prewarp, 'u_min': u_min,
                         'u_max': u_max, 'anti_windup': anti_windup, 'aw_gain': aw_gain,
                         'reset_band': reset_band, 'reset_min_interval': reset_min_interval,
                         'reset_filter_hz': reset_filter_hz}
        self._backend = 'numba' if use_numba else 'python'
        self._plant = plant
        self._targets = design
        self._install(design, dc)
        self._pending = None
        if use_numba:
            self._step_fn = jit(controller_step)
            self._run_fn = jit(controller_run)
            self._reset_fn = jit(reset_rule)
        else:
            self._step_fn = controller_step
            self._run_fn = controller_run
            self._reset_fn = reset_rule

    def pack(self, design, dc: DiscreteController):
        """
        :func:`pack_controller` of ``dc`` (designed as ``design``) with this controller's options.

        Limits, anti-windup and the reset variant: what a packed switch
        (:func:`cglp_core.runtime.rt_runner.apply_switch`) must carry over.
        """
        o = self._options
        return pack_controller(dc, o['u_min'], o['u_max'], o['anti_windup'], o['aw_gain'],
                               design.wc, o['reset_band'], o['reset_min_interval'],
                               o['reset_filter_hz'])

    def _install(self, design, dc, state=None):
        M, p, s = self.pack(design, dc)
        if state is not None:
            s[:] = state
        self._design, self._dc = design, dc
        self._M, self._p, self._s = M, p, s
        self._n = dc.n_states

    @classmethod
    def from_params(cls, element: str, gamma: float | None = None, beta: float = 1.0,
                    wc_hz: float = 100.0, pm_deg: float | None = None, ref_scale: float = 2.9,
                    wr_ratio: float = 1.0, wf_ratio: float = 10.0, goal: str = 'tracking',
                    plant=None, scale_rule: str = 'paper',
                    **runtime_kwargs) -> 'RuntimeController':
        """
        Design with :func:`design_from_params` and build the runtime controller.

        ``runtime_kwargs`` go to the constructor (``fs``, ``method``, ...).
        """
        design = design_from_params(element, gamma, beta, wc_hz, pm_deg, ref_scale, wr_ratio,
                                    wf_ratio, goal, plant, scale_rule)
        return cls(design, plant=plant, **runtime_kwargs)

    # ------------------------------------------------------------ stepping
    def step(self, e: float, u_ff: float = 0.0) -> float:
        """
        One sample: error ``e`` (m) and feedforward ``u_ff`` (V) in, command (V) out.

        Returns the saturated command ``u_k = sat(C(e) + u_ff)``.

        Raises
        ------
        ValueError
            ``e`` or ``u_ff`` is not finite (the state is left unchanged).

        """
        e = float(e)
        u_ff = float(u_ff)
        if e - e != 0.0 or u_ff - u_ff != 0.0:
            raise ParameterError(
                f'e and u_ff must be finite numbers, got e = {e!r}, u_ff = {u_ff!r}')
        if self._pending is not None:
            self._switch(e)
        return self._step_fn(self._M, self._p, self._s, e, u_ff)

    def step_many(self, e, u_ff=None) -> np.ndarray:
        """
        :meth:`step` over arrays; returns the commands.

        Raises
        ------
        ValueError
            ``e`` (and ``u_ff``) not one-dimensional finite arrays of equal length.

        """
        e = np.ascontiguousarray(e, dtype=float)
        if e.ndim != 1 or not np.all(np.isfinite(e)):
            raise ParameterError('e must be a one-dimensional array of finite errors (m)')
        if u_ff is None:
            u_ff = np.zeros(e.size)
        else:
            u_ff = np.ascontiguousarray(u_ff, dtype=float)
            if u_ff.shape != e.shape or not np.all(np.isfinite(u_ff)):
                raise ParameterError(f'u_ff must be a finite array of the same length as e '
                                     f'({e.size}), got shape {u_ff.shape}')
        out = np.empty(e.size)
        if e.size == 0:
            return out
        if self._pending is not None:
            out[0] = self.step(e[0], u_ff[0])
            self._run_fn(self._M, self._p, self._s, e[1:], u_ff[1:], out[1:])
        else:
            self._run_fn(self._M, self._p, self._s, e, u_ff, out)
        return out

    # ------------------------------------------------------------ state
    def reset(self) -> None:
        """
        Zero the state, the last input sign, the reset count and the flags.

        A pending :meth:`set_gamma` takes effect at once (zero state: nothing to
        keep continuous).
        """
        if self._pending is not None:
            design, dc = self._pending
            self._pending = None
            self._install(design, dc)
        self._s[:] = 0.0

    def get_state(self) -> np.ndarray:
        """Copy of the controller state ``[x_reset; x_linear...]`` (discrete basis)."""
        return self._s[:self._n].copy()

    def set_state(self, x) -> None:
        """
        Set the controller state (the last input sign and counters are kept).

        Raises
        ------
        ValueError
            ``x`` is not a finite vector of length :attr:`n_states`.

        """
        x = np.asarray(x, dtype=float)
        if x.shape != (self._n,) or not np.all(np.isfinite(x)):
            raise ParameterError(f'x must be a finite vector of length {self._n}, '
                                 f'got shape {x.shape}')
        self._s[:self._n] = x

    # ------------------------------------------------------------ gamma
    def set_gamma(self, gamma: float) -> None:
        """
        Redesign at ``gamma`` and switch bumplessly at the next sample.

        ``set_pending(prepare_gamma(gamma))``: the redesign repeats the original
        design's procedure and targets (:func:`redesign`).  Calling it again
        before the next sample replaces the pending switch.

        Raises
        ------
        ValueError
            ``gamma`` outside [-1, 1], a linear design, or a redesign that fails
            (the running controller is left unchanged).

        """
        self.set_pending(self.prepare_gamma(gamma))

    def check_gamma(self, gamma: float) -> float:
        """
        Run the cheap checks of :meth:`prepare_gamma` (no redesign); return gamma as float.

        Raises
        ------
        ValueError
            A linear design, ``gamma`` outside [-1, 1], or ``gamma = -1`` for a
            CgLp element (corner shift unbounded).

        """
        element = self._design.element
        if element == 'linear':
            raise ParameterError("gamma cannot be changed for element 'linear' (no reset element)")
        g = check_gamma(gamma)
        if g == -1.0 and element.startswith('cglp'):
            raise ParameterError('gamma = -1 makes the corner shift alpha unbounded; '
                                 'use gamma in (-1, 1]')
        return g

    def prepare_gamma(self, gamma: float) -> 'PreparedGamma':
        """
        Redesign and discretize at ``gamma`` without touching the running controller.

        Pure (no state change) and safe to call from another thread while
        :meth:`step` runs: it reads only what a switch does not change (the
        element, the procedure's targets, the discretization options and the
        state structure).  Hand the result to :meth:`set_pending`.

        Raises
        ------
        ValueError
            As :meth:`set_gamma`.

        """
        g = self.check_gamma(gamma)
        current, targets, dc_now = self._design, self._targets, self._dc
        options = self._options
        design = redesign(current, g, self._plant, targets)
        dc = discretize(design, options['fs'], options['method'], options['prewarp'])
        if dc.n_states != dc_now.n_states or dc.integrator_index != dc_now.integrator_index:
            raise ParameterError('the redesigned controller has another structure; cannot switch')
        return PreparedGamma(design, dc)

    def set_pending(self, prepared: 'PreparedGamma') -> None:
        """
        Switch to a :meth:`prepare_gamma` result bumplessly at the next :meth:`step`.

        Cheap (no redesign).  Replaces an earlier pending switch.

        Raises
        ------
        ValueError
            ``prepared`` is not a :class:`PreparedGamma` of this controller's
            structure.

        """
        if not isinstance(prepared, PreparedGamma):
            raise ParameterError(f'prepared must come from prepare_gamma, '
                                 f'got {type(prepared).__name__}')
        dc = prepared.discrete
        if (dc.n_states != self._n or dc.integrator_index != self._dc.integrator_index
                or dc.fs != self._dc.fs):
            raise ParameterError('the prepared controller has another structure; cannot switch')
        self._pending = (prepared.design, dc)

    def apply_pending(self, e: float) -> None:
        """
        Make a pending :meth:`set_gamma` switch now, at a sample with input ``e``.

        :meth:`step` does this itself; code that runs the packed kernels
        directly (the offline simulator) calls it with the first input first.
        """
        if self._pending is not None:
            self._switch(float(e))

    def _switch(self, e: float) -> None:
        """Bumpless switch to the pending controller, at the sample with input ``e``."""
        design, dc = self._pending
        n = self._n
        s = self._s
        # the old controller's reset decision; it marks the sample decided, so the
        # step that follows at this input does not decide (or hold, or filter) again
        self._reset_fn(self._M, self._p, s, e, n)
        s[:n] = bumpless_state(self._dc, dc, s[:n], e)
        state = s.copy()
        self._pending = None
        self._install(design, dc, state)

    # ------------------------------------------------------------ properties
    @property
    def design(self):
        """
        Return the :class:`~cglp_core.design.Design` in effect.

        That is the pending one after set_gamma.
        """
        return self._pending[0] if self._pending is not None else self._design

    @property
    def gamma(self) -> float:
        return float(self.design.gamma)

    @property
    def discrete(self) -> DiscreteController:
        """Return the discretized controller running now."""
        return self._dc

    @property
    def backend(self) -> str:
        """``'numba'`` or ``'python'``."""
        return self._backend

    @property
    def fs(self) -> float:
        return self._dc.fs

    @property
    def n_states(self) -> int:
        return self._n

    @property
    def u_min(self) -> float:
        return self._options['u_min']

    @property
    def u_max(self) -> float:
        return self._options['u_max']

    @property
    def anti_windup(self) -> str:
        return self._options['anti_windup']

    @property
    def reset_variant(self) -> dict:
        """``{'reset_band': m, 'reset_min_interval': s, 'reset_filter_hz': Hz}`` in effect."""
        return {k: self._options[k] for k in ('reset_band', 'reset_min_interval',
                                              'reset_filter_hz')}

    @property
    def saturated(self) -> bool:
        """Tell whether the last step's command was clipped."""
        return bool(self._s[self._n + 3] != 0.0)

    @property
    def reset_count(self) -> int:
        """Count the resets since construction or :meth:`reset`."""
        return int(self._s[self._n + 1])

    @property
    def last_unsaturated(self) -> float:
        """Return the last step's command before saturation, ``C x + D e + u_ff`` (V)."""
        return float(self._s[self._n + 2])

    @property
    def packed(self):
        """``(M, p, s)``: the live kernel arrays (used by the simulator; do not resize)."""
        return self._M, self._p, self._s

    def __repr__(self) -> str:
        return (f'RuntimeController({self._design.element}, gamma={self.gamma:g}, '
                f'fs={self.fs:g} Hz, {self._dc.method}, backend={self._backend!r})')
