"""stage_sim: emulator of one axis of the Spyder precision stage (ROS-free core).

The physics lives in :mod:`stage_sim.physics`; named parameter sets in
:mod:`stage_sim.presets`; the stage's side of the sample protocol in
:mod:`stage_sim.stepper`.
"""
from stage_sim.physics import Stage, StageConfig, make_stage, nominal_plant, stage_step, step_signature
from stage_sim.presets import PRESETS
from stage_sim.stepper import StageStepper, StepperConfig

__all__ = ['Stage', 'StageConfig', 'make_stage', 'nominal_plant', 'stage_step', 'PRESETS',
           'step_signature', 'StageStepper', 'StepperConfig']
