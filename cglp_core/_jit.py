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
Lazy numba compilation with a pure-Python fallback (shared by cglp_core and stage_sim).

Write a kernel as a plain Python function in the subset numba compiles (loops
over float64 arrays, scalars, calls to other kernels) and mark it with
:func:`kernel`.  The decorator returns the function *unchanged*: calling it
runs pure Python, and kernels calling kernels stay pure Python.  :func:`jit`
returns the compiled version, compiling (or loading from numba's on-disk
cache) on first use only::

    from cglp_core._jit import kernel, jit

    @kernel(signature='float64(float64[::1], float64)')
    def scale_sum(x, k):
        s = 0.0
        for i in range(x.size):
            s += k * x[i]
        return s

    scale_sum(x, 2.0)          # pure Python
    jit(scale_sum)(x, 2.0)     # numba (compiled once, cached on disk)

Rules
-----
* ``numba`` is imported on the first :func:`jit` call, never at import time,
  so importing cglp is cheap and works without numba.
* Without numba (or with ``CGLP_NO_NUMBA=1`` in the environment) :func:`jit`
  returns the plain function and warns once (``RuntimeWarning``).
* Kernels are compiled with ``cache=True`` (the compiled code is stored next
  to the source, or in numba's user cache when that is read-only; a fresh
  process loads it in milliseconds instead of compiling for seconds) and
  ``nogil=True`` (compiled loops run in parallel threads).
* A kernel that calls another kernel by its module-global name gets the
  compiled callee: :func:`jit` compiles the callees first and compiles the
  caller against them.
* ``signature`` (a numba signature string or object, or a list of them) makes
  the compilation eager at :func:`jit` time and pins the argument types, so a
  call with a Python int where a float is declared converts instead of
  compiling a new specialization.  Give it as a zero-argument callable that
  returns the signature (called at :func:`jit` time, so numba is imported
  only then).  A signature may declare an argument as a first-class function
  type, ``numba.types.FunctionType(sig)``: the kernel then takes another
  compiled function (e.g. a plant step) as an argument and stays cacheable
  on disk, which a dispatcher-typed argument does not (numba 0.68).
"""
from __future__ import annotations

import os
import threading
import types
import warnings

from cglp_core.errors import ParameterError

__all__ = ['kernel', 'jit', 'numba_available', 'is_kernel', 'numba_types']

_lock = threading.RLock()
_numba = None          # the module, False when unavailable, None before the first look
_warned = False
_compiled: dict = {}


def numba_available() -> bool:
    """Tell whether numba can be imported (imports it on the first call)."""
    global _numba, _warned
    with _lock:
        if _numba is None:
            if os.environ.get('CGLP_NO_NUMBA', '').strip() not in ('', '0'):
                _numba = False
            else:
                try:
                    import numba
                    _numba = numba
                except ImportError:
                    _numba = False
        if _numba is False and not _warned:
            _warned = True
            warnings.warn('numba is not available: cglp runs its pure-Python kernels '
                          '(same results, about 100x slower)', RuntimeWarning, stacklevel=3)
        return _numba is not False


def kernel(func=None, *, signature=None, **options):
    """
    Mark a plain function as a lazily compiled kernel; returns it unchanged.

    Parameters
    ----------
    func : callable, optional
        The function to mark; without it, return a decorator that marks one.
    signature : str, numba signature or list, optional
        Explicit signature(s); see the module notes.
    **options
        Extra ``numba.njit`` options (``cache=True`` and ``nogil=True`` are the
        defaults).

    """
    def mark(f):
        f.__cglp_kernel__ = {'signature': signature, 'options': options}
        return f
    return mark(func) if func is not None else mark


def is_kernel(func) -> bool:
    return hasattr(func, '__cglp_kernel__')


def _resolve_signature(sig):
    if callable(sig) and not isinstance(sig, str):
        return sig()
    return sig


def jit(func):
    """
    Return the compiled version of kernel ``func`` (``func`` itself without numba).

    Thread-safe; compiles once per process.
    """
    if not is_kernel(func):
        raise ParameterError(f'{getattr(func, "__name__", func)!r} is not marked with @kernel')
    if not numba_available():
        return func
    with _lock:
        done = _compiled.get(func)
        if done is not None:
            return done
        spec = func.__cglp_kernel__
        code = func.__code__
        glb = func.__globals__
        replaced = {}
        for name in code.co_names:
            dep = glb.get(name)
            if dep is not func and callable(dep) and is_kernel(dep):
                replaced[name] = jit(dep)
        target = func
        if replaced:
            new_globals = dict(glb)
            new_globals.update(replaced)
            target = types.FunctionType(code, new_globals, func.__name__, func.__defaults__,
                                        func.__closure__)
            target.__qualname__ = func.__qualname__
            target.__module__ = func.__module__
            target.__doc__ = func.__doc__
        options = {'cache': True, 'nogil': True}
        options.update(spec['options'])
        sig = _resolve_signature(spec['signature'])
        njit = _numba.njit
        compiled = njit(sig, **options)(target) if sig is not None else njit(**options)(target)
        _compiled[func] = compiled
        return compiled


def numba_types():
    """Numba's ``types`` module (imports numba); None without numba."""
    if not numba_available():
        return None
    return _numba.types
