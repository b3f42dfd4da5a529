"""Quasistatic simulator for truss and isoperimetric robots (pure core + ROS 2 node)."""
