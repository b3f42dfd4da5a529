"""Kinematics of truss and isoperimetric robots: model, rigidity, constraints, Jacobians (no rclpy).

Modules
-------
model          robot description (YAML schema: docs/schema.md), validation, modules and neighbours
rigidity       L, R (2.3), C (sec. 2.4.3), H (2.4), node velocities (2.5), rigidity tests,
               master-slave split (2.6-2.10), rigidity index (2.17), signed volume (2.18)
mass           mass matrix and centre of mass (2.21-2.22)
isoperimetric  B (3.14), encoder positions, tube-length rows, J_theta (3.15)
tipping        quasistatic rolling over a support edge (sec. 2.4.3), shared by simulator and planner
offsets        the offset model of sec. 3.4.1: joints A plus roller points B, D per module,
               R_node, R_bisect (3.16), R_planar (3.17-3.18), H_full (3.19), J_theta_full (3.20)
loads          J_L (3.12), axial loads (3.13), motor torques, manipulability (sec. 3.6.1)
constraints    g(x) <= 0 with Jacobians (2.11-2.19), counts (2.13, 2.15), violations
random_robot   seeded random minimally rigid robots (sec. 2.6.4)
design         the analysis behind ``trussbot inspect``
library        builders of the library robots (config/robots/*.yaml of this package)
inspect, workspace   the CLIs (``python -m truss_kinematics.inspect`` / ``.workspace``)

Note on the contact matrix: ``H_matrix(x, ...)`` passes ``x`` to ``contact_matrix`` so that the
lateral coordinate fixed at foot b is the horizontal axis along which ``b - a`` is shorter (y when
``|dx| >= |dy|``, else x); ``contact_matrix(support, n, dim)`` without ``x`` always uses y. Build C
with ``x=`` (or take it from ``H_matrix``) when it must match H.
"""
from .model import Limits, Module, Robot, RobotModelError, Tube, load_robot, robot_from_dict  # noqa: F401
