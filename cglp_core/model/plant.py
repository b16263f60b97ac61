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
The identified model of one axis of the Spyder stage (SPEC section 4).

The identification gives, from actuator command in volts to position in
micrometres::

    G(s) = 1.429e8 / (175.9 s^2 + 7738 s + 1.361e6)      [um/V]

This package works in SI units at every interface, so :func:`stage_model`
returns the same system in metres per volt (numerator times 1e-6).  The
resonance is at ``sqrt(1.361e6 / 175.9) = 88.0 rad/s`` (14.0 Hz) with damping
``7738 / (2 sqrt(175.9 * 1.361e6)) = 0.25``; the static gain is
``1.429e8 / 1.361e6 = 105 um/V``, so the 1 mm stroke needs about +/-4.8 V.

The denominator coefficients are kept as identified (not normalised): read as
``m x'' + c x' + k x = b u`` they are a mass, a damping and a stiffness in one
consistent (arbitrary) force unit, which is how :mod:`stage_sim.physics` uses
them.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import control

__all__ = ['stage_model', 'MODEL_NUM_UM_PER_V', 'MODEL_DEN', 'UM']

#: Numerator of the identified model, in micrometres per volt.
MODEL_NUM_UM_PER_V = 1.429e8
#: Denominator ``(m, c, k)`` of the identified model: ``m s^2 + c s + k``.
MODEL_DEN = (175.9, 7738.0, 1.361e6)
#: One micrometre in metres.
UM = 1e-6


def stage_model() -> control.TransferFunction:
    """
    Nominal stage model from command (V) to position (m).

    Returns
    -------
    control.TransferFunction
        ``142.9 / (175.9 s^2 + 7738 s + 1.361e6)`` in m/V (continuous time),
        i.e. the identified ``1.429e8 / (...)`` um/V converted to metres.

    Notes
    -----
    This is the plant used by the controller design code and the plant the
    ``nominal`` emulator preset reproduces exactly (:func:`stage_sim.nominal_plant`).

    Examples
    --------
    >>> G = stage_model()
    >>> round(float(G.dcgain()) * 1e6, 2)   # um/V
    105.0

    """
    import control      # here, not at the top: 4 s of CPU that the stage node never needs
    return control.tf([MODEL_NUM_UM_PER_V * UM], list(MODEL_DEN))
