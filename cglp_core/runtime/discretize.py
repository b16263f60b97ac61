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
Discretization of a reset controller, block by block.

Every block of a :class:`~cglp_core.model.reset_system.ResetController` (the reset
element first, then each linear block) is discretized on its own at the
sampling frequency ``fs``:

* ``method='tustin'`` (default): bilinear transform
  ``s = (2/T) (z - 1)/(z + 1)``; with ``prewarp`` the transform
  ``s = (w0/tan(w0 T/2)) (z - 1)/(z + 1)`` matches the response exactly at
  ``w0`` (the design crossover ``wc`` with ``prewarp=True``);
* ``method='zoh'``: zero-order hold (exact for piecewise-constant input).

The discrete blocks are then connected in series into one discrete
state-space ``(A, B, C, D)`` with state ``[x_reset; x_linear_0; x_linear_1; ...]``
and a reset vector ``gamma`` on the reset element's states, 1 elsewhere.
Discretizing the reset element separately keeps its own state basis: a
ZOH state is the continuous state at the sample, and a Tustin state is
``x_d = (I - hA) x_c - h B e`` (``h = T/2``), so resetting ``x_d`` by
``gamma`` equals the continuous reset up to a term ``(1 - gamma) h B e`` that
is small because ``e`` is near zero at a crossing (the stepped-sine check
against the DF in ``test_frf`` bounds its effect).  A combined realization
would mix reset and linear states and make the reset basis dependent.  It
also keeps the integrator state identifiable:
:attr:`DiscreteController.integrator_index` is its index in the combined
state, used by anti-windup and bumpless switching.
"""
from __future__ import annotations

from dataclasses import dataclass

from cglp_core.errors import ParameterError
from cglp_core.model.reset_system import ResetController, ResetSystem
from cglp_core.validation import positive
import numpy as np

__all__ = ['METHODS', 'DiscreteController', 'discretize', 'discretize_block', 'series_blocks']

METHODS = ('tustin', 'zoh')


def _check_fs(fs) -> float:
    return positive(fs, 'fs', 'a finite sampling frequency', ' Hz')


def _check_method(method) -> str:
    if method not in METHODS:
        raise ParameterError(f"method must be 'tustin' or 'zoh', got {method!r}")
    return method


def discretize_block(A, B, C, D, dt: float, method: str = 'tustin',
                     prewarp: float | None = None):
    """
    Discretize one continuous SISO block; returns ``(Ad, Bd, Cd, Dd)`` arrays.

    Parameters
    ----------
    A, B, C, D : array_like
        Continuous block, shapes ``(n, n)``, ``(n, 1)``, ``(1, n)``, ``(1, 1)``
        (``n = 0`` for a static gain).
    dt : float
        Sampling period, s.
    method : {'tustin', 'zoh'}
        Bilinear (Tustin) transform or zero-order hold.
    prewarp : float, optional
        Tustin prewarp frequency in rad/s, in (0, pi/dt).  Implemented as the
        bilinear transform with the effective period ``2 tan(w0 dt/2)/w0``,
        which is the prewarped substitution.

    """
    # scipy.signal costs 2.7 s of CPU to import: only a node that discretizes pays it
    from scipy.signal import cont2discrete
    _check_method(method)
    A = np.atleast_2d(np.asarray(A, dtype=float))
    D = np.atleast_2d(np.asarray(D, dtype=float))
    n = A.shape[0] if A.size else 0
    if n == 0:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), D.copy()
    B = np.asarray(B, dtype=float).reshape(n, 1)
    C = np.asarray(C, dtype=float).reshape(1, n)
    if method == 'zoh':
        if prewarp is not None:
            raise ParameterError("prewarp applies to method='tustin' only")
        Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, C, D), dt, method='zoh')
    else:
        t_eff = dt
        if prewarp is not None:
            w0 = float(prewarp)
            if not np.isfinite(w0) or not 0.0 < w0 < np.pi / dt:
                raise ParameterError(f'prewarp must be a frequency in (0, {np.pi / dt:g}) rad/s '
                                     f'(below Nyquist), got {prewarp!r}')
            t_eff = 2.0 * np.tan(w0 * dt / 2.0) / w0
        Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, C, D), t_eff, method='bilinear')
    return (np.asarray(Ad, dtype=float), np.asarray(Bd, dtype=float),
            np.asarray(Cd, dtype=float), np.asarray(Dd, dtype=float))


def series_blocks(blocks):
    """
    Series connection of discrete SISO blocks, first block first.

    Returns ``(A, B, C, D)`` with the state of block 0 first.  Block ``k``'s
    input is block ``k-1``'s output: ``x_k+ = A_k x_k + B_k y_{k-1}``.
    """
    A, B, C, D = (np.array(m, dtype=float) for m in blocks[0])
    for Ak, Bk, Ck, Dk in blocks[1:]:
        n, m = A.shape[0], Ak.shape[0]
        A = np.block([[A, np.zeros((n, m))], [Bk @ C, Ak]])
        B = np.vstack([B, Bk @ D])
        C = np.hstack([Dk @ C, Ck])
        D = Dk @ D
    return A, B, C, D


@dataclass(frozen=True, eq=False)
class DiscreteController:
    """
    A reset controller discretized at ``fs``: one state-space and a reset vector.

    Attributes
    ----------
    A : ndarray, shape (n, n)
    B, C : ndarray, shape (n,)
    D : float
        Combined discrete system, input the error ``e``, output the command.
    reset_vector : ndarray, shape (n,)
        ``gamma`` on the reset element's states (``x[:n_reset]``), 1 elsewhere.
    n_reset : int
        Number of reset-element states (they come first).
    block_slices : tuple of slice
        Where each block's states are; entry 0 is the reset element, entry
        ``k + 1`` is ``linear_blocks[k]``.
    blocks : tuple of (Ad, Bd, Cd, Dd)
        The discretized blocks, same order.
    integrator_index : int or None
        Index of the integrator state in the combined state (None: no
        integrator).
    fs, dt : float
        Sampling frequency (Hz) and period (s).
    method : str
        ``'tustin'`` or ``'zoh'``.
    prewarp : float or None
        Tustin prewarp frequency, rad/s.
    name : str

    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: float
    reset_vector: np.ndarray
    n_reset: int
    block_slices: tuple
    blocks: tuple
    integrator_index: int | None
    fs: float
    method: str
    prewarp: float | None
    name: str = 'controller'

    @property
    def dt(self) -> float:
        return 1.0 / self.fs

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def gamma(self) -> float:
        """Reset value of the reset element (1 for a linear controller)."""
        return float(self.reset_vector[0]) if self.n_reset else 1.0

    def base(self):
        """Return the base linear discrete system (no reset) as :class:`control.StateSpace`."""
        import control
        return control.ss(self.A, self.B.reshape(-1, 1), self.C.reshape(1, -1),
                          [[self.D]], self.dt)

    def __repr__(self) -> str:
        return (f'DiscreteController({self.name!r}, n={self.n_states}, fs={self.fs:g} Hz, '
                f'{self.method}, gamma={self.gamma:g}, integrator={self.integrator_index})')


def discretize(controller, fs: float = 10e3, method: str = 'tustin', prewarp=False
               ) -> DiscreteController:
    """
    Discretize a designed controller block by block (see the module notes).

    Parameters
    ----------
    controller : Design, ResetController or ResetSystem
        A :class:`cglp_core.design.Design` (its ``.controller``), a controller,
        or a reset element alone (no linear blocks).
    fs : float
        Sampling frequency, Hz.
    method : {'tustin', 'zoh'}
        Bilinear (Tustin) transform or zero-order hold, for every block.
    prewarp : bool or float
        Tustin only.  ``False``: plain Tustin; ``True``: prewarp at the design
        crossover ``wc`` (needs a ``Design``); a float: prewarp frequency in
        rad/s.

    Returns
    -------
    DiscreteController

    """
    fs = _check_fs(fs)
    _check_method(method)
    wc = getattr(controller, 'wc', None)
    if hasattr(controller, 'controller') and isinstance(controller.controller, ResetController):
        controller = controller.controller
    if isinstance(controller, ResetSystem):
        controller = ResetController(controller, [], name=controller.name)
    if not isinstance(controller, ResetController):
        raise ParameterError(f'controller must be a Design, ResetController or ResetSystem, '
                             f'got {type(controller).__name__}')
    if prewarp is True:
        if wc is None:
            raise ParameterError('prewarp=True needs a Design (its crossover wc); '
                                 'give the prewarp frequency in rad/s instead')
        w0 = float(wc)
    elif prewarp is False or prewarp is None:
        w0 = None
    else:
        try:
            w0 = float(prewarp)
        except (TypeError, ValueError):
            raise ParameterError(f'prewarp must be True, False or a frequency in rad/s, '
                                 f'got {prewarp!r}') from None
    if w0 is not None and method != 'tustin':
        raise ParameterError("prewarp applies to method='tustin' only")
    dt = 1.0 / fs
    r = controller.reset_element
    continuous = [(r.A, r.B, r.C, r.D)]
    for block in controller.linear_blocks:
        continuous.append(tuple(np.asarray(m, dtype=float)
                                for m in (block.A, block.B, block.C, block.D)))
    blocks = tuple(discretize_block(*blk, dt, method, w0) for blk in continuous)
    A, B, C, D = series_blocks(blocks)
    slices, start = [], 0
    for Ad, *_ in blocks:
        slices.append(slice(start, start + Ad.shape[0]))
        start += Ad.shape[0]
    rho = np.concatenate([r.reset_vector, np.ones(A.shape[0] - r.n_states)])
    ib = controller.integrator_block
    if ib is None:
        integrator = None
    else:
        sl = slices[0] if ib == -1 else slices[ib + 1]
        if sl.stop - sl.start != 1:
            raise ParameterError(f'the integrator block must have one state, '
                                 f'it has {sl.stop - sl.start}')
        integrator = sl.start
    B, C = B[:, 0].copy(), C[0, :].copy()
    for arr in (A, B, C, rho):
        arr.setflags(write=False)
    return DiscreteController(
        A=A, B=B, C=C, D=float(D[0, 0]), reset_vector=rho,
        n_reset=r.n_states, block_slices=tuple(slices), blocks=blocks,
        integrator_index=integrator, fs=fs, method=method, prewarp=w0, name=controller.name)
