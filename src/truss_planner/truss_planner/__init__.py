"""Greedy one-step planner, gait primitive optimiser, triangular-grid A*, planner node."""
