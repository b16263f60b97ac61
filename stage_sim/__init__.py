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
stage_sim: emulator of one axis of the Spyder precision stage (ROS-free core).

The physics lives in :mod:`stage_sim.physics`; named parameter sets in
:mod:`stage_sim.presets`; the stage's side of the sample protocol in
:mod:`stage_sim.stepper`.
"""
from stage_sim.physics import (
           make_stage,
           nominal_plant,
           Stage,
           stage_step,
           StageConfig,
           step_signature,
)
from stage_sim.presets import PRESETS
from stage_sim.stepper import StageStepper, StepperConfig

__all__ = ['Stage', 'StageConfig', 'make_stage', 'nominal_plant', 'stage_step', 'PRESETS',
           'step_signature', 'StageStepper', 'StepperConfig']
