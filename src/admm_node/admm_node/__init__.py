"""Consensus ADMM estimation and control (pure library) and the per-vertex agent node."""
