"""Loop analysis of a controller and a plant: open-loop DF, margins, H_beta stability."""
from cglp_core.analysis.loop import open_loop_df, phase_margin, gain_db_at, crossovers, LoopMargins
from cglp_core.analysis.stability import h_beta_test, StabilityResult

__all__ = ['open_loop_df', 'phase_margin', 'gain_db_at', 'crossovers', 'LoopMargins', 'h_beta_test', 'StabilityResult']
