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
Reset systems: a linear state-space base whose state jumps at zero crossings.

A reset system (SPEC section 1) is the SISO base ``(A, B, C, D)`` and a
diagonal reset matrix ``A_rho``::

    dx/dt = A x + B e      while e != 0
    x+    = A_rho x        when e crosses zero
    u     = C x + D e

In every controller of this package the reset element comes first and is fed
by the error, followed by linear blocks.  :class:`ResetController` keeps that
block order explicit (the discretization and the runtime kernel need it) and
can flatten itself into one :class:`ResetSystem`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import numbers
from typing import Iterable, Sequence

from cglp_core.errors import ParameterError
import numpy as np

__all__ = ['ResetSystem', 'ResetController', 'series', 'as_state_space']


def _matrix(value, name: str, shape: tuple[int, int] | None = None) -> np.ndarray:
    try:
        arr = np.atleast_2d(np.asarray(value, dtype=float))
    except (TypeError, ValueError) as exc:
        raise ParameterError(f'{name} must be a real numeric array: {exc}') from None
    if arr.ndim != 2:
        raise ParameterError(f'{name} must be two-dimensional, got shape {arr.shape}')
    if shape is not None and arr.shape != shape:
        raise ParameterError(f'{name} must have shape {shape}, got {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f'{name} must be finite (no NaN or inf)')
    return arr


@dataclass(frozen=True)
class ResetSystem:
    """
    A single-input single-output reset system.

    Parameters
    ----------
    A, B, C, D : array_like
        Base linear system, shapes ``(n, n)``, ``(n, 1)``, ``(1, n)``, ``(1, 1)``.
        ``B`` and ``C`` may be given as flat vectors.
    A_rho : array_like
        Reset matrix: a diagonal ``(n, n)`` matrix or its ``n`` diagonal entries.
        Entries must lie in [-1, 1]; 1 marks a non-resetting state.
    name : str, optional
        Label used in tables and plots.

    Raises
    ------
    ValueError
        When a matrix has the wrong shape, is not finite, or ``A_rho`` is not
        diagonal or has an entry outside [-1, 1].  The message names the
        argument.

    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    A_rho: np.ndarray
    name: str = 'reset system'

    def __init__(self, A, B, C, D=0.0, A_rho=None, name: str = 'reset system'):
        A = _matrix(A, 'A')
        n = A.shape[0]
        if A.shape != (n, n) or n == 0:
            raise ParameterError(f'A must be a non-empty square matrix, got shape {A.shape}')
        B = _matrix(np.reshape(np.asarray(B, dtype=float), (-1, 1)) if np.ndim(B) <= 1 else B,
                    'B', (n, 1))
        C = _matrix(np.reshape(np.asarray(C, dtype=float), (1, -1)) if np.ndim(C) <= 1 else C,
                    'C', (1, n))
        D = _matrix(D, 'D', (1, 1))
        if A_rho is None:
            raise ParameterError('A_rho is required (use ones for a linear system)')
        rho = np.asarray(A_rho, dtype=float)
        if rho.ndim == 2:
            rho = _matrix(rho, 'A_rho', (n, n))
            if np.any(rho - np.diag(np.diag(rho))):
                raise ParameterError('A_rho must be diagonal')
            rho = np.diag(rho).copy()
        elif rho.ndim <= 1:
            rho = np.atleast_1d(rho)
            if rho.shape != (n,):
                raise ParameterError(
                    f'A_rho must have one entry per state ({n}), got {rho.shape[0]}')
        else:
            raise ParameterError(
                f'A_rho must be a diagonal matrix or a vector, got shape {rho.shape}')
        if not np.all(np.isfinite(rho)):
            raise ParameterError('A_rho must be finite (no NaN or inf)')
        if np.any(np.abs(rho) > 1.0):
            raise ParameterError(f'A_rho entries must lie in [-1, 1], got {rho.tolist()}')
        for attr, val in (('A', A), ('B', B), ('C', C), ('D', D), ('A_rho', np.diag(rho))):
            val.setflags(write=False)
            object.__setattr__(self, attr, val)
        object.__setattr__(self, 'name', str(name))

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def reset_vector(self) -> np.ndarray:
        """Diagonal of ``A_rho``."""
        return np.diag(self.A_rho).copy()

    @property
    def is_linear(self) -> bool:
        """Tell whether no state resets (``A_rho = I``)."""
        return bool(np.all(self.reset_vector == 1.0))

    def base(self):
        """Return the base linear system as a :class:`control.StateSpace`."""
        import control
        return control.ss(self.A, self.B, self.C, self.D)

    def linear_response(self, w) -> np.ndarray:
        """Frequency response of the base linear system at ``w`` (rad/s)."""
        w = np.atleast_1d(np.asarray(w, dtype=float))
        n = self.n_states
        jw = 1j * w[:, None, None] * np.eye(n)
        x = np.linalg.solve(jw - self.A, np.broadcast_to(self.B, (w.size, n, 1)))
        return (self.C @ x)[:, 0, 0] + self.D[0, 0]

    def with_reset(self, A_rho) -> 'ResetSystem':
        """Return the same base system with another reset matrix."""
        return ResetSystem(self.A, self.B, self.C, self.D, A_rho, self.name)

    def __repr__(self) -> str:
        return (f'ResetSystem({self.name!r}, n={self.n_states}, '
                f'A_rho={np.round(self.reset_vector, 6).tolist()})')


def _state_space_response(sys, w: np.ndarray) -> np.ndarray:
    """
    ``C (jwI - A)^-1 B + D`` for a SISO state space, batched over ``w``.

    python-control evaluates one frequency at a time; the DF of a controller
    needs its tail at every harmonic frequency, so this is on the hot path.
    """
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    if n == 0:
        return np.full(w.shape, D[0, 0], dtype=complex)
    x = np.linalg.solve(1j * w[:, None, None] * np.eye(n) - A, np.broadcast_to(B, (w.size, n, 1)))
    return (C @ x)[:, 0, 0] + D[0, 0]


def as_state_space(block):
    """
    Convert a linear block to :class:`control.StateSpace`.

    Accepts python-control LTI objects (``StateSpace``, ``TransferFunction``),
    ``scipy.signal`` LTI objects, ``(num, den)`` tuples and scalars.
    """
    import control
    if isinstance(block, control.StateSpace):
        sys = block
    elif isinstance(block, control.TransferFunction):
        sys = control.tf2ss(block)
    elif isinstance(block, numbers.Real):
        if not np.isfinite(block):
            raise ParameterError(f'a scalar gain block must be finite, got {block}')
        sys = control.ss([], [], [], [[float(block)]])
    elif isinstance(block, tuple) and len(block) == 2:
        sys = control.tf2ss(control.tf(*block))
    elif hasattr(block, 'to_ss'):
        ss = block.to_ss()
        sys = control.ss(ss.A, ss.B, ss.C, ss.D)
    else:
        raise ParameterError(f'cannot use {type(block).__name__} as a linear block; give a '
                             'python-control StateSpace/TransferFunction, (num, den) or a scalar')
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise ParameterError('linear blocks must be single-input single-output')
    if not sys.isctime():
        raise ParameterError('linear blocks must be continuous-time (dt = 0)')
    return sys


def _scaled(sys, gain: float, side: str):
    """``sys`` with ``gain`` at its input (B, D) or its output (C, D); the states stay."""
    import control
    if side == 'input':
        return control.ss(sys.A, sys.B * gain, sys.C, sys.D * gain)
    return control.ss(sys.A, sys.B, sys.C * gain, sys.D * gain)


def _fold_static_gains(reset_element, blocks, integrator_block):
    """
    Fold memoryless blocks (gains) into their neighbours; the states are unchanged.

    python-control builds a memoryless StateSpace by setting ``ndarray.shape``,
    which NumPy 2.5 deprecates, and a gain has no state to keep anyway.  A gain
    goes into the input of the next dynamic block (whose state then sees what it
    saw behind the gain), else into the output of the one before it, else into
    the reset element's output.  ``integrator_block`` is renumbered.
    """
    dynamic, pending, index = [], 1.0, {}
    for i, block in enumerate(blocks):
        if isinstance(block, numbers.Real):
            if not np.isfinite(block):
                raise ParameterError(f'a scalar gain block must be finite, got {block}')
            gain = float(block)
        else:
            sys = as_state_space(block)
            if sys.nstates:
                if pending != 1.0:
                    sys = _scaled(sys, pending, 'input')
                index[i] = len(dynamic)
                dynamic.append(sys)
                pending = 1.0
                continue
            gain = float(np.asarray(sys.D)[0, 0])
        if i == integrator_block:
            raise ParameterError(f'integrator_block {i} is a static gain, not an integrator')
        pending *= gain
    if pending != 1.0:
        if dynamic:
            dynamic[-1] = _scaled(dynamic[-1], pending, 'output')
        else:
            r = reset_element
            reset_element = ResetSystem(r.A, r.B, r.C * pending, r.D * pending, r.A_rho, r.name)
    if integrator_block is not None and integrator_block >= 0:
        integrator_block = index[integrator_block]
    return reset_element, tuple(dynamic), integrator_block


@dataclass(frozen=True)
class ResetController:
    """
    A reset element fed by the error, followed in series by linear blocks.

    Parameters
    ----------
    reset_element : ResetSystem
        The first block; its input is the controller input.
    linear_blocks : sequence of LTI
        Linear blocks after it, in signal order (python-control objects or
        anything :func:`as_state_space` accepts).
    name : str
        Label.
    integrator_block : int or None
        Where the controller's integrator is, for anti-windup: ``-1`` for the
        reset element itself (reset integrator), ``k`` for
        ``linear_blocks[k]`` (a one-state PI block whose state is the
        integral), ``None`` when there is no integrator.

    """

    reset_element: ResetSystem
    linear_blocks: tuple = field(default_factory=tuple)
    name: str = 'reset controller'
    integrator_block: int | None = None

    def __init__(self, reset_element: ResetSystem, linear_blocks: Iterable = (),
                 name: str = 'reset controller', integrator_block: int | None = None):
        if not isinstance(reset_element, ResetSystem):
            raise ParameterError('reset_element must be a ResetSystem')
        linear_blocks = tuple(linear_blocks)
        if integrator_block is not None and not -1 <= integrator_block < len(linear_blocks):
            raise ParameterError(f'integrator_block must be None, -1 or a block index '
                                 f'in [0, {len(linear_blocks) - 1}], got {integrator_block}')
        reset_element, blocks, integrator_block = _fold_static_gains(
            reset_element, linear_blocks, integrator_block)
        object.__setattr__(self, 'reset_element', reset_element)
        object.__setattr__(self, 'linear_blocks', blocks)
        object.__setattr__(self, 'name', str(name))
        object.__setattr__(self, 'integrator_block', integrator_block)

    def linear_tail(self):
        """
        Product of the linear blocks, a python-control LTI system.

        With no linear blocks this is the unity ``TransferFunction``: python-control
        builds every memoryless ``StateSpace`` by setting ``ndarray.shape``, which
        NumPy 2.5 deprecates.  For the same reason the product folds from the
        first block rather than from a static unity start.
        """
        import control
        if not self.linear_blocks:
            return control.tf(1.0, 1.0)
        tail = self.linear_blocks[0]
        for block in self.linear_blocks[1:]:
            tail = control.series(tail, block)
        return tail

    def linear_tail_response(self, w) -> np.ndarray:
        """Frequency response of the linear blocks' product at ``w`` rad/s."""
        w = np.atleast_1d(np.asarray(w, dtype=float))
        out = np.ones(w.shape, dtype=complex)
        for block in self.linear_blocks:
            out = out * _state_space_response(block, w)
        return out

    def linear_response(self, w) -> np.ndarray:
        """Frequency response of the base linear controller (no reset)."""
        return self.reset_element.linear_response(w) * self.linear_tail_response(w)

    def as_reset_system(self) -> ResetSystem:
        """Flatten into one reset system with state ``[x_reset; x_linear]``."""
        r = self.reset_element
        if not self.linear_blocks:
            return ResetSystem(r.A, r.B, r.C, r.D, r.A_rho, self.name)
        tail = self.linear_tail()
        At, Bt, Ct, Dt = (np.asarray(m, dtype=float) for m in (tail.A, tail.B, tail.C, tail.D))
        nr, nt = r.n_states, At.shape[0]
        A = np.block([[r.A, np.zeros((nr, nt))], [Bt @ r.C, At]])
        B = np.vstack([r.B, Bt @ r.D])
        C = np.hstack([Dt @ r.C, Ct])
        D = Dt @ r.D
        rho = np.concatenate([r.reset_vector, np.ones(nt)])
        return ResetSystem(A, B, C, D, rho, self.name)

    def base(self):
        return self.as_reset_system().base()

    def __repr__(self) -> str:
        return (f'ResetController({self.name!r}, reset={self.reset_element!r}, '
                f'{len(self.linear_blocks)} linear blocks)')


def series(reset_element: ResetSystem, *linear_blocks: Sequence, name: str | None = None
           ) -> ResetController:
    """Series composition: ``reset_element`` first, then ``linear_blocks`` in order."""
    if isinstance(reset_element, ResetController):
        blocks = reset_element.linear_blocks + tuple(linear_blocks)
        return ResetController(reset_element.reset_element, blocks,
                               name or reset_element.name, reset_element.integrator_block)
    return ResetController(reset_element, linear_blocks, name or reset_element.name)
