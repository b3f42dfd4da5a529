"""Greedy one-step planner (sec. 2.6)."""
from .step import (OBJECTIVES, FeasibilityRows, GreedyPlanner, GreedyRun, GreedyStep, constraint_report,
                   is_complete_graph, slsqp_step, trajectory_cost)
from .step import __all__  # noqa: F401
