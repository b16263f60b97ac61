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
The reset-trigger shaping filter ``C_s`` of the sampled kernel (SPEC section 9).

The kernel decides a reset on a filtered copy of the error when
``reset_filter_hz`` is set: ``z_k = z_(k-1) + c (e_k - z_(k-1))`` with
``c = 1 - exp(-2 pi f Ts)``, a discrete first-order low-pass.  Its frequency
response, the ``C_s`` of the HOSIDF with a shaping filter and of the theta_N
test, is::

    C_s(jw) = c / (1 - (1 - c) exp(-j w Ts))

It has unit gain at DC and lags by about ``atan(w / (2 pi f))`` well below
Nyquist.
"""
from __future__ import annotations

import math

from cglp_core.errors import ParameterError
import numpy as np

__all__ = ['trigger_filter_coefficient', 'trigger_filter_response', 'check_trigger_filter',
           'trigger_filter']


def check_trigger_filter(f_hz, fs: float) -> float:
    """
    Validate a trigger-filter corner: a finite number in (0, fs/2) Hz.

    Raises
    ------
    ParameterError
        Naming ``reset_filter_hz`` and the allowed range.

    """
    fs = float(fs)
    try:
        f = float(f_hz)
    except (TypeError, ValueError):
        f = float('nan')
    if isinstance(f_hz, bool) or not math.isfinite(f) or not 0.0 < f < 0.5 * fs:
        raise ParameterError(f'reset_filter_hz must be a number in (0, {0.5 * fs:g}) Hz '
                             f'(below Nyquist of fs = {fs:g} Hz), got {f_hz!r}')
    return f


def trigger_filter_coefficient(f_hz: float, fs: float) -> float:
    """``c = 1 - exp(-2 pi f / fs)``, the kernel's update weight."""
    f = check_trigger_filter(f_hz, fs)
    return -math.expm1(-2.0 * math.pi * f / float(fs))


def trigger_filter_response(f_hz: float, fs: float, w) -> np.ndarray:
    """
    ``C_s(jw)`` of the kernel's trigger filter at ``w`` rad/s.

    Parameters
    ----------
    f_hz : float
        Corner ``reset_filter_hz``, in (0, fs/2).
    fs : float
        Sample rate of the kernel, Hz.
    w : array_like
        Frequencies, rad/s.

    Returns
    -------
    ndarray of complex, the shape of ``w``.

    """
    c = trigger_filter_coefficient(f_hz, fs)
    w = np.asarray(w, dtype=float)
    return c / (1.0 - (1.0 - c) * np.exp(-1j * w / float(fs)))


def trigger_filter(f_hz, fs: float):
    """
    ``C_s`` as a function of ``w`` (rad/s), or None when ``f_hz`` is 0 (off).

    The form :func:`cglp_core.analysis.pseudo_sensitivity.pseudo_sensitivity`
    takes as ``trigger_filter``.
    """
    if not f_hz:
        return None
    f = check_trigger_filter(f_hz, fs)

    def c_s(w):
        return trigger_filter_response(f, fs, w)
    return c_s
