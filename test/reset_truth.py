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
Independent truth for the describing-function tests.

The periodic steady state of a reset system driven by ``sin(w t)``, computed in
the time domain: exact state transition between the zero crossings (an
augmented matrix exponential carries the sine), the half-wave symmetry
``x(t + pi/w) = -x(t)`` of the steady state, then a Fourier integral over one
period.  Nothing here uses the DF formula.
"""
from __future__ import annotations

import numpy as np
from scipy.integrate import simpson
from scipy.linalg import expm


def steady_state_half_period(sys, w: float, points: int = 4001):
    """
    Output over the first half period ``[0, pi/w]`` of the steady state.

    The reset happens at ``t = 0`` (the value there is the post-reset one) and
    the last sample is the value just before the next reset; the second half
    period is ``-y``.  Returns ``(t, y)``.
    """
    n = sys.n_states
    M = np.zeros((n + 2, n + 2))
    M[:n, :n] = sys.A
    M[:n, n] = sys.B[:, 0]              # input sin(w t) is the state s
    M[n, n + 1] = w                     # ds/dt =  w c
    M[n + 1, n] = -w                    # dc/dt = -w s
    half = np.pi / w
    phi = expm(M * half)
    # Just before the crossing at t = pi/w: x = Phi_xx x0 + Phi_xc * c(0), c(0) = 1.
    rho = sys.A_rho
    x0 = np.linalg.solve(np.eye(n) + rho @ phi[:n, :n], -rho @ phi[:n, n + 1])
    t = np.linspace(0.0, half, points)
    step = expm(M * (t[1] - t[0]))
    z = np.concatenate([x0, [0.0, 1.0]])
    ys = np.empty(points)
    for i in range(points):
        ys[i] = sys.C[0] @ z[:n] + sys.D[0, 0] * z[n]
        z = step @ z
    return t, ys


def harmonic_from_time_domain(sys, w: float, n: int, points: int = 4001) -> complex:
    """
    Complex gain of harmonic ``n``: output ``|H| sin(n w t + angle H)``.

    Even harmonics vanish by the half-wave symmetry; for odd ``n`` the second
    half period contributes as much as the first, so only the first (smooth)
    half is integrated.
    """
    if n % 2 == 0:
        return 0j
    t, y = steady_state_half_period(sys, w, points)
    period = 2 * np.pi / w
    a = 4 / period * simpson(y * np.sin(n * w * t), x=t)
    b = 4 / period * simpson(y * np.cos(n * w * t), x=t)
    return complex(a, b)
