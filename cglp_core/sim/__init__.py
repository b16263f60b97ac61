"""Offline simulation: the sampled loop, experiment signals, trajectory, feedforward, metrics."""
from cglp_core.sim.simulate import simulate, SimResult, measurement_noise, linear_closed_loop
from cglp_core.sim.experiment import TESTS, ExperimentConfig, experiment_signals
from cglp_core.sim.trajectory import triangle, profile
from cglp_core.sim.feedforward import inverse_model_feedforward
from cglp_core.sim.metrics import metrics
from cglp_core.sim.frf import estimate_frf, FRFResult

__all__ = ['simulate', 'SimResult', 'measurement_noise', 'linear_closed_loop', 'TESTS', 'ExperimentConfig', 'experiment_signals', 'triangle', 'profile', 'inverse_model_feedforward', 'metrics', 'estimate_frf', 'FRFResult']
