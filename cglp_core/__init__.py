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
from cglp_core.analysis import (
    gain_db_at,
    h_beta_test,
    LoopMargins,
    open_loop_df,
    phase_margin,
    StabilityResult,
)
from cglp_core.design import (
    Design,
    design_from_params,
    design_more_bandwidth,
    design_same_bandwidth,
    gamma_sweep,
    GAMMAS,
    reference_design,
    SCALE_RULES,
)
from cglp_core.errors import CglpError, DesignError, InputError, ParameterError, StructureError
from cglp_core.model import (
    cglp_gfore,
    cglp_gsore,
    cglp_phase_lead,
    cglp_series,
    clegg_integrator,
    corner_shift,
    describing_function,
    ELEMENTS,
    fore,
    frequency_response,
    generalized_ci,
    gfore,
    gsore,
    harmonics,
    hosidf,
    make_controller,
    ResetController,
    ResetSystem,
    series,
    sore,
    stage_model,
)
from cglp_core.runtime import discretize, DivergenceMonitor, RuntimeController
from cglp_core.sim import (
    experiment_signals,
    ExperimentConfig,
    inverse_model_feedforward,
    measurement_noise,
    metrics,
    SimResult,
    simulate,
    triangle,
)

__all__ = [
    # model
    'ResetSystem', 'ResetController', 'series', 'clegg_integrator', 'generalized_ci', 'fore',
    'gfore', 'sore', 'gsore', 'cglp_gfore', 'cglp_gsore', 'cglp_series', 'corner_shift',
    'cglp_phase_lead', 'describing_function', 'hosidf', 'harmonics', 'frequency_response',
    'ELEMENTS', 'make_controller', 'stage_model',
    # analysis
    'open_loop_df', 'phase_margin', 'gain_db_at', 'LoopMargins', 'h_beta_test', 'StabilityResult',
    # design
    'Design', 'GAMMAS', 'SCALE_RULES', 'reference_design', 'design_same_bandwidth',
    'design_more_bandwidth', 'design_from_params', 'gamma_sweep',
    # runtime
    'RuntimeController', 'discretize', 'DivergenceMonitor',
    # simulation
    'simulate', 'SimResult', 'ExperimentConfig', 'experiment_signals', 'triangle',
    'inverse_model_feedforward', 'measurement_noise', 'metrics',
    # errors
    'CglpError', 'ParameterError', 'DesignError', 'StructureError', 'InputError',
]
