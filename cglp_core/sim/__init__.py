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

"""Offline simulation: the sampled loop, experiment signals, trajectory, feedforward, metrics."""
from cglp_core.sim.experiment import experiment_signals, ExperimentConfig, TESTS
from cglp_core.sim.feedforward import inverse_model_feedforward
from cglp_core.sim.frf import estimate_frf, FRFResult
from cglp_core.sim.metrics import metrics
from cglp_core.sim.simulate import linear_closed_loop, measurement_noise, SimResult, simulate
from cglp_core.sim.trajectory import profile, triangle

__all__ = ['simulate', 'SimResult', 'measurement_noise', 'linear_closed_loop', 'TESTS',
           'ExperimentConfig', 'experiment_signals', 'triangle', 'profile',
           'inverse_model_feedforward', 'metrics', 'estimate_frf', 'FRFResult']
