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
cglp_core: the ROS-free reset-control library.

Design CgLp-PID and reset-integrator controllers by loop shaping with the
describing function, check them (margins, H_beta), run them sample by sample
and simulate the sampled loop.  The stable names are here; the subpackages,
lowest layer first, are :mod:`~cglp_core.model`, :mod:`~cglp_core.analysis`,
:mod:`~cglp_core.design`, :mod:`~cglp_core.runtime` and :mod:`~cglp_core.sim`.

Examples
--------
>>> import numpy as np
>>> import cglp_core as cg
>>> ci = cg.clegg_integrator()
>>> round(float(np.angle(cg.describing_function(ci, [10.0])[0], deg=True)), 1)
-38.1
>>> d = cg.design_same_bandwidth('cglp-gfore', 0.4)
>>> d.scale_a < 2.9, round(d.pm_deg, 1)
(True, 44.6)

"""
from cglp_core._lazy import lazy_exports

# name -> the module that defines it, imported on first use (cglp_core._lazy)
__all__ = lazy_exports(__name__, {
    'analysis': ('open_loop_df', 'phase_margin', 'gain_db_at', 'LoopMargins', 'h_beta_test',
                 'StabilityResult'),
    'design': ('Design', 'GAMMAS', 'SCALE_RULES', 'reference_design', 'design_same_bandwidth',
               'design_more_bandwidth', 'design_from_params', 'gamma_sweep'),
    'errors': ('CglpError', 'ParameterError', 'DesignError', 'StructureError', 'InputError'),
    'model': ('ResetSystem', 'ResetController', 'series', 'clegg_integrator', 'generalized_ci',
              'fore', 'gfore', 'sore', 'gsore', 'cglp_gfore', 'cglp_gsore', 'cglp_series',
              'corner_shift', 'cglp_phase_lead', 'describing_function', 'hosidf', 'harmonics',
              'frequency_response', 'ELEMENTS', 'make_controller', 'stage_model'),
    'runtime': ('RuntimeController', 'discretize', 'DivergenceMonitor'),
    'sim': ('simulate', 'SimResult', 'ExperimentConfig', 'experiment_signals', 'triangle',
            'inverse_model_feedforward', 'measurement_noise', 'metrics'),
}, submodules=('analysis', 'design', 'design_file', 'errors', 'model', 'runtime', 'sim',
               'validation'))
