"""The systems: reset elements, controllers and the stage model.

A reset system's describing function lives here too, not in
:mod:`cglp_core.analysis`: the CgLp constructors need the DF's corner shift
``alpha`` to build the element at all.
"""
from cglp_core.model.reset_system import ResetSystem, ResetController, series, as_state_space
from cglp_core.model.describing_function import (describing_function, hosidf, harmonics, frequency_response)
from cglp_core.model.elements import (clegg_integrator, generalized_ci, fore, gfore, sore, gsore, cglp_gfore, cglp_gsore, cglp_series, corner_shift, cglp_phase_lead)
from cglp_core.model.controllers import ELEMENTS, make_controller
from cglp_core.model.plant import stage_model

__all__ = ['ResetSystem', 'ResetController', 'series', 'as_state_space', 'describing_function', 'hosidf', 'harmonics', 'frequency_response', 'clegg_integrator', 'generalized_ci', 'fore', 'gfore', 'sore', 'gsore', 'cglp_gfore', 'cglp_gsore', 'cglp_series', 'corner_shift', 'cglp_phase_lead', 'ELEMENTS', 'make_controller', 'stage_model']
