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
The runtime controller of a design file, for the controller node's ``design_file``.

Kept out of the node so that its one branch stays a line: the node's other
parameters (rate, discretization, limits, anti-windup, backend, reset variant) apply as they
do to a controller designed from the parameters; the design numbers come
from the file (:mod:`cglp_core.design_file`), whose element must be the
node's ``element``.
"""
from __future__ import annotations

from cglp_core.design_file import load_design_file
from cglp_core.runtime.controller import RuntimeController
from cglp_ros import params as P

__all__ = ['runtime_from_design_file']


def runtime_from_design_file(path, values: dict) -> RuntimeController:
    """
    :class:`RuntimeController` of the design in ``path`` with the node's runtime options.

    Parameters
    ----------
    path : str or Path
        The design file.
    values : dict
        The controller node's parameter values (:data:`cglp_ros.params.CONTROLLER`).

    Raises
    ------
    cglp_core.errors.InputError
        The file is unreadable, not a design file, of an unknown schema
        version or of another element than ``values['element']``.

    """
    design = load_design_file(path, element=values['element'])
    u_min, u_max = P.command_limits(values)
    return RuntimeController(design, fs=values['sample_rate_hz'], method=values['discretization'],
                             prewarp=values['prewarp'], u_min=u_min, u_max=u_max,
                             anti_windup=values['anti_windup'],
                             aw_gain=values['aw_gain'] or None, backend=values['backend'],
                             reset_band=values['reset_band'],
                             reset_min_interval=values['reset_min_interval'],
                             reset_filter_hz=values['reset_filter_hz'])
