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
The systems: reset elements, controllers and the stage model.

A reset system's describing function lives here too, not in
:mod:`cglp_core.analysis`: the CgLp constructors need the DF's corner shift
``alpha`` to build the element at all.
"""
from cglp_core._lazy import lazy_exports

# name -> the module that defines it, imported on first use (cglp_core._lazy)
__all__ = lazy_exports(__name__, {
    'controllers': ('ELEMENTS', 'make_controller'),
    'describing_function': ('describing_function', 'hosidf', 'harmonics', 'frequency_response'),
    'elements': ('clegg_integrator', 'generalized_ci', 'fore', 'gfore', 'sore', 'gsore',
                 'cglp_gfore', 'cglp_gsore', 'cglp_series', 'corner_shift', 'cglp_phase_lead'),
    'plant': ('stage_model',),
    'reset_system': ('ResetSystem', 'ResetController', 'series', 'as_state_space'),
})
