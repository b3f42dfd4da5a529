"""Greedy one-step planner: move the centre of mass one step with a feasible shape (sec. 2.6).

Each step solves (eqs. 2.23-2.27)

    min_{x^j}  J(x^j)                                   (2.23), J from (2.28) or (2.29)
    s.t.       C x^j = b                                (2.24)  support vertices stay put
               G x^j >= 0                               (2.25)  no vertex below the ground
               f(x^j) <= 0                              (2.26)  lengths (2.11), collisions (2.12),
                                                                angles (2.14, angle above the
                                                                minimum), rigidity index (2.17)
               ||p_i^j - p_i^{j-1}|| <= d_move          (2.27)
               M_h x^j = x_com,target                   the commanded horizontal centre-of-mass
                                                        step (sec. 2.6.1, eq. 2.21)
               sum_{k in tube} L_k(x^j) = tube length   isoperimetric robots only (sec. 3.4)

by SQP (:mod:`truss_planner.sqp`) over the coordinates of the free (non-support) vertices, with
warm-started OSQP subproblems and analytic gradients. After the step the robot settles: if the
centre of mass left the support triangle it rolls (:mod:`truss_kinematics.tipping`, sec. 2.4.3,
the same rolls as the simulator's).

A step is accepted only when the solver converged *and* an evaluation of every constraint at the
returned configuration with the true limits passes; otherwise its status says why and the planner
stops (an infeasible step is never applied).

Modules (one concern each):

=========  ====================================================================================
rows       feasibility rows with analytic Jacobians (2.11-2.17, tubes), constraint report
step       the one-step problem for one support and its SQP solve (2.23-2.27)
slsqp      the same problem solved by SLSQP (fallback of the planner, baseline of the benchmarks)
planner    :class:`GreedyPlanner`: steps through waypoints, rolls, :class:`GreedyRun`
cost       trajectory cost (2.40)
=========  ====================================================================================

Notation
--------
x, x_prev   (n, dim) vertex positions at steps j and j-1
z           (n_free*dim,) coordinates of the free vertices (the decision variables)
L           (m,) edge lengths (2.1); R the scaled rigidity matrix (2.3)
l_N         (m,) nominal lengths of objective (2.29) (default: the robot's initial lengths)
M_h         (dim-1, n*dim) horizontal rows of the mass matrix (2.21)
d_move      move bound of (2.27); d_min collision distance (2.12); theta_min angle (2.14)
"""
from .cost import trajectory_cost
from .planner import OBJECTIVES, GreedyPlanner, GreedyRun
from .rows import FeasibilityRows, constraint_report, is_complete_graph
from .slsqp import slsqp_step
from .step import GreedyStep

__all__ = [
    'OBJECTIVES', 'FeasibilityRows', 'GreedyStep', 'GreedyRun', 'GreedyPlanner',
    'constraint_report',
    'is_complete_graph', 'trajectory_cost', 'slsqp_step',
]
