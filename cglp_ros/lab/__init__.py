"""ROS-free lab tools: offline experiments on the emulator, the sweep plan, the report."""
from cglp_ros.lab.experiments import (run_experiment, run_sweep, make_plant, command_limits, amplifier_limit)

__all__ = ['run_experiment', 'run_sweep', 'make_plant', 'command_limits', 'amplifier_limit']
