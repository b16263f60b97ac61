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
Named parameter sets for :func:`stage_sim.physics.make_stage`.

``nominal``
    The identified linear model and nothing else: exact ZOH stepping, no
    quantization, no saturation, no delay, no noise, no end stops.  It is the
    plant the controllers are designed on, so closed-loop results on it can be
    compared with linear analysis.

``spyder``
    The realistic emulation of one axis of the Spyder stage (SPEC section 4).
    Each default and the reason for it:

    ``hardening = 0.08``
        Flexure spring force ``k0 x (1 + 0.08 (x / 0.5 mm)^2)``: 8 % stiffer
        (secant stiffness, i.e. static gain 8 % lower) at the +/-0.5 mm ends of
        the trajectory than at the centre.  Leaf flexures harden with
        deflection; a few to ~10 % over the stroke is typical, and it is enough
        that the model-based feedforward leaves a visible position-dependent
        error for feedback to remove.  The local (tangent) stiffness
        ``k0 (1 + 3 c (x/x_ref)^2)`` is 24 % higher there, so the 14 Hz
        resonance moves up by about 11 %.
    ``mode_frequency = 2500 Hz, mode_damping = 0.02, mode_mass_ratio = 0.2``
        The collocated double mass-spring-damper of the SPEC: an
        anti-resonance (2.24 kHz) followed by a lightly damped resonance at
        2.5 kHz, well above the 100 Hz crossover and below the 5 kHz Nyquist
        frequency.  It is on because the SPEC lists it as a real departure
        from the model; being collocated it keeps the phase within
        [-180, 0] deg, so a 100 Hz loop stays stable with it (loop gain near
        the peak is ~0.1).
    ``quantization = 100 nm``
        The encoder resolution.
    ``saturation = 60 V``
        The amplifier's limit.  The seed gives none and reports no saturation
        in any test, so the limit must not bind in the paper's two tests.  With
        no limit, the peak commands of the 18 sweep designs and the reference
        on this preset are (offline simulator, 2 s runs, seed 0, e.g.
        ``cglp simulate ri --gamma 0.4 --test tracking --stage spyder
        --saturation 1e6``): 5.2 V for the linear PID, 5.2 to
        10.4 V for CgLp-GFORE, up to 18.1 V for CgLp-GSORE in the precision
        test (reset spikes amplified by the lead), 35.5 V for CgLp-GSORE at
        gamma 0 in tracking and 48.2 V for the reset integrator in tracking
        (its limit cycles).  60 V is 1.25 times the largest of them and 1.7
        times the largest CgLp peak, so none binds.  A +/-10 V limit (our
        first guess, never the seed's) makes CgLp-GSORE limit-cycle at
        gamma <= 0.6 in the precision test; ``cglp experiment --saturation``
        studies that explicitly.
    ``end_stop = 1 mm``
        Twice the trajectory amplitude: normal tracking never touches it, an
        unstable or badly saturated loop does.
    ``delay = 0``
        In the loop order used everywhere (y_k read, u_k computed from it and
        held over the next sample) the zero-order hold already costs half a
        sample of phase, as on a controller that computes within its sample.
        A transport delay of whole samples models a slower rig; it is off so
        that the ROS loop, the offline simulator and the design see the same
        plant.
    ``noise_amplitude = 0``
        SPEC section 5 injects the precision-test noise in the controller
        path, so noise in the stage is an extra, off by default.
"""
from __future__ import annotations

import math

from cglp_core.errors import ParameterError

__all__ = ['PRESETS', 'amplifier_limit']

PRESETS: dict[str, dict] = {
    'nominal': {},
    'spyder': {
        'hardening': 0.08,
        'mode_frequency': 2500.0,
        'mode_damping': 0.02,
        'mode_mass_ratio': 0.2,
        'quantization': 100e-9,
        'saturation': 60.0,
        'end_stop': 1.0e-3,
        'delay': 0,
        'noise_amplitude': 0.0,
    },
}


def amplifier_limit(preset: str) -> float:
    """
    Return the amplifier limit of ``preset`` in V (``inf``: none), the controller's default range.

    Raises
    ------
    ValueError
        ``preset`` is not one of :data:`PRESETS`.

    """
    if preset not in PRESETS:
        raise ParameterError(f'preset must be one of {", ".join(PRESETS)}; got {preset!r}')
    return float(PRESETS[preset].get('saturation', math.inf))
