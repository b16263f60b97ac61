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
Error metrics shared by the simulator and the bag analysis.

Both report the RMS and the maximum absolute error of ``e = r - y`` (the
encoder reading, without injected noise) after skipping an initial settling
window of ``skip_s`` seconds.  The default window, :data:`DEFAULT_SKIP_S` =
0.1 s, covers the start-up transient of the loops designed here: the slowest
closed-loop dynamics are set by the integrator corner ``wi = wc/10``
(10 Hz, time constant 16 ms), so 0.1 s is about six time constants, while
leaving 95 % of a 2 s run.  The experiments start from rest at the first
reference position with a feedforward, so the transient is small anyway;
the window keeps the numbers independent of how a run (or a recording)
starts.  Use the same ``skip_s`` when comparing a bag with a simulation.
"""
from __future__ import annotations

import math

from cglp_core.errors import ParameterError
import numpy as np

__all__ = ['DEFAULT_SKIP_S', 'metrics']

#: Settling window skipped before computing metrics, s.
DEFAULT_SKIP_S = 0.1


def metrics(e, fs: float, skip_s: float = DEFAULT_SKIP_S) -> dict:
    """
    RMS and maximum absolute error after the first ``skip_s`` seconds.

    Parameters
    ----------
    e : array_like
        Error samples ``r - y`` in m, one per sample at ``fs``.
    fs : float
        Sampling frequency, Hz (> 0).
    skip_s : float
        Initial window to ignore, s (>= 0); ``round(skip_s fs)`` samples are
        dropped and at least one sample must remain.

    Returns
    -------
    dict
        ``e_rms``, ``e_max`` (m), ``e_rms_nm``, ``e_max_nm`` (nm),
        ``samples`` (samples used) and ``skipped`` (samples dropped).

    """
    e = np.asarray(e, dtype=float)
    if e.ndim != 1:
        raise ParameterError(f'e must be one-dimensional, got shape {e.shape}')
    try:
        fs = float(fs)
        skip = float(skip_s)
    except (TypeError, ValueError):
        raise ParameterError(f'fs and skip_s must be numbers, got {fs!r}, {skip_s!r}') from None
    if not math.isfinite(fs) or fs <= 0.0:
        raise ParameterError(f'fs must be a finite frequency > 0 Hz, got {fs!r}')
    if not math.isfinite(skip) or skip < 0.0:
        raise ParameterError(f'skip_s must be a finite time >= 0 s, got {skip_s!r}')
    # compared as floats first: skip * fs may be beyond any integer (1e308 s), or inf
    n_skip = int(round(skip * fs)) if skip * fs < e.size else e.size
    if n_skip >= e.size:
        raise ParameterError(f'skip_s = {skip:g} s drops all {e.size} samples; '
                             f'it must lie in [0, {e.size / fs:g}) s')
    used = e[n_skip:]
    rms = float(np.sqrt(np.mean(used * used)))
    emax = float(np.max(np.abs(used)))
    return {'e_rms': rms, 'e_max': emax, 'e_rms_nm': rms * 1e9, 'e_max_nm': emax * 1e9,
            'samples': int(used.size), 'skipped': n_skip}
