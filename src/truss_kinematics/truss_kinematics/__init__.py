"""Truss and isoperimetric robot kinematics: model, rigidity, constraints, Jacobians (pure Python, no rclpy)."""
