"""cglp_core: the ROS-free reset-control library.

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
from cglp_core.analysis import LoopMargins, StabilityResult, gain_db_at, h_beta_test, \
    open_loop_df, phase_margin
from cglp_core.design import GAMMAS, SCALE_RULES, Design, design_from_params, \
    design_more_bandwidth, design_same_bandwidth, gamma_sweep, reference_design
from cglp_core.errors import CglpError, DesignError, InputError, ParameterError, StructureError
from cglp_core.model import ELEMENTS, ResetController, ResetSystem, cglp_gfore, cglp_gsore, \
    cglp_phase_lead, cglp_series, clegg_integrator, corner_shift, describing_function, fore, \
    frequency_response, generalized_ci, gfore, harmonics, hosidf, make_controller, series, \
    sore, gsore, stage_model
from cglp_core.runtime import DivergenceMonitor, RuntimeController, discretize
from cglp_core.sim import ExperimentConfig, SimResult, experiment_signals, \
    inverse_model_feedforward, measurement_noise, metrics, simulate, triangle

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
