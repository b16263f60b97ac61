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

"""Loop analysis of a controller and a plant: open-loop DF, margins, H_beta and theta_N."""
from cglp_core._lazy import lazy_exports

# name -> the module that defines it, imported on first use (cglp_core._lazy)
__all__ = lazy_exports(__name__, {
    'loop': ('open_loop_df', 'phase_margin', 'gain_db_at', 'crossovers', 'LoopMargins'),
    'stability': ('h_beta_test', 'StabilityResult'),
    'theta_n': ('theta_n_test', 'ThetaNResult'),
})
