"""Analyse a run from its rosbag2 bag: PNG plots and a JSON summary (``trussbot analyze RUN``).

``python -m truss_bringup.analysis RUN_FOLDER [--robot FILE] [--goal X Y] [--out DIR]``

Everything is computed from the recorded messages (never from a process's memory):

- ``/truss/state`` (truss_msgs/TrussState, the simulator's true state): centre-of-mass path,
  distance, speed in body lengths per minute of sim time, the margin to every feasibility limit of
  sec. 2.5 at every recorded state (recomputed with :func:`truss_kinematics.constraints.constraints`
  from the recorded vertex positions), tube-length conservation, support polygons;
- ``/truss/tip_events``: tips;
- ``/module_<i>/status``, ``/vertex_<i>/status`` (ModuleStatus): ADMM disagreement per control
  cycle, holds and their reasons;
- ``/module_<i>/admm`` (AdmmExchange): ADMM residual against iteration per cycle (fig. 4.4);
- ``/truss/joint_states``, ``/module_<i>/motor_cmd``: roller positions and motor commands;
- ``/planner/gait``, ``/planner/goal``: planned path and goal.

Outputs in ``RUN_FOLDER/analysis/`` (or ``--out``): ``summary.json``, ``com_path.png`` (like
fig. 2.13), ``constraints.png`` (like fig. 2.6), ``admm.png`` (like fig. 4.4), ``rollers.png``.

Margins are in physical units and positive when feasible: length [m] (``L - L_min``,
``L_max - L``), collision distance [m] (``d - d_min``), angle [deg] (``theta - theta_min``),
rigidity index (``rho - rho_min``), ground [m] (height of the lowest vertex not in contact; a foot
below the ground counts too). A violation is a margin below ``-tol``
(default 1e-6).

Body length: the largest distance between two vertices of the robot's initial shape (the
octahedron of four 3.4 m tubes: 1.60 m; the hardware's 2.14 body lengths/min at 3.6 m/min,
sec. 3.5.2, implies 1.68 m).
"""
from __future__ import annotations

from .load import ABORT_ITERATION, RunData, load_run
from .margins import MARGIN_UNITS, body_length, margins_of, point_in_polygon
from .consensus import iteration_disagreement
from .summary import HARDWARE_BODY_LENGTHS_PER_MIN, format_summary, summarize
from .plots import write_plots
from .run import analyze_run, main, resolve_robot

__all__ = ['RunData', 'load_run', 'summarize', 'format_summary', 'margins_of', 'body_length',
           'point_in_polygon', 'iteration_disagreement', 'write_plots', 'analyze_run',
           'resolve_robot', 'main', 'HARDWARE_BODY_LENGTHS_PER_MIN', 'MARGIN_UNITS',
           'ABORT_ITERATION']
