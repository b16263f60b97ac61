"""stage_sim: emulator of one axis of the Spyder precision stage (ROS-free core).

The physics lives in :mod:`stage_sim.physics`; named parameter sets in
:mod:`stage_sim.presets`.
"""
from stage_sim.physics import Stage, StageConfig, make_stage, nominal_plant, stage_step, step_signature
from stage_sim.presets import PRESETS

__all__ = ['Stage', 'StageConfig', 'make_stage', 'nominal_plant', 'stage_step', 'PRESETS',
           'step_signature']
