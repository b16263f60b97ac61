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
What runs sample by sample.

Discretization, the controller kernel, divergence detection, the sample protocol.
"""
from cglp_core.runtime.controller import ANTI_WINDUP, BACKENDS, PreparedGamma, RuntimeController
from cglp_core.runtime.discretize import DiscreteController, discretize
from cglp_core.runtime.divergence import DivergenceMonitor
from cglp_core.runtime.sample_loop import Command, LoopConfig, SampleLoop

__all__ = ['discretize', 'DiscreteController', 'RuntimeController', 'PreparedGamma',
           'ANTI_WINDUP', 'BACKENDS', 'DivergenceMonitor', 'SampleLoop', 'LoopConfig',
           'Command']
