"""What runs sample by sample: discretization, the controller kernel, divergence detection."""
from cglp_core.runtime.discretize import discretize, DiscreteController
from cglp_core.runtime.controller import RuntimeController, PreparedGamma, ANTI_WINDUP, BACKENDS
from cglp_core.runtime.divergence import DivergenceMonitor

__all__ = ['discretize', 'DiscreteController', 'RuntimeController', 'PreparedGamma', 'ANTI_WINDUP', 'BACKENDS', 'DivergenceMonitor']
