"""What runs sample by sample: discretization, the controller kernel, divergence detection,
the sample protocol."""
from cglp_core.runtime.discretize import discretize, DiscreteController
from cglp_core.runtime.controller import RuntimeController, PreparedGamma, ANTI_WINDUP, BACKENDS
from cglp_core.runtime.divergence import DivergenceMonitor
from cglp_core.runtime.sample_loop import SampleLoop, LoopConfig, Command

__all__ = ['discretize', 'DiscreteController', 'RuntimeController', 'PreparedGamma', 'ANTI_WINDUP', 'BACKENDS', 'DivergenceMonitor',
           'SampleLoop', 'LoopConfig', 'Command']
