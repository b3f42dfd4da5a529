"""Topic and node names of the trussbot stack (pure: no rclpy import).

Every node builds its names with these helpers, so the table in docs/CONVENTIONS.md and README.md
is the only place a name is defined.
"""

CLOCK = '/clock'
TRUSS_STATE = '/truss/state'
JOINT_STATES = '/truss/joint_states'
MARKERS = '/truss/markers'
TIP_EVENTS = '/truss/tip_events'
PLANNER_TASK = '/planner/task'
PLANNER_GAIT = '/planner/gait'
PLANNER_GOAL = '/planner/goal'
SIM_RESET = '/truss_sim/reset'

SIM_NODE = 'truss_sim'
PLANNER_NODE = 'truss_planner'


def module_name(module_id: int) -> str:
    """Node name and namespace of roller module ``module_id`` (0-based)."""
    return f'module_{int(module_id)}'


def vertex_name(vertex: int) -> str:
    """Node name and namespace of the vertex agent of a linear-actuator truss (0-based)."""
    return f'vertex_{int(vertex)}'


def module_topic(module_id: int, leaf: str) -> str:
    """``/module_<i>/<leaf>``; leaf is one of measurement, motor_cmd, admm, cmd_vel, status."""
    return f'/{module_name(module_id)}/{leaf}'


def vertex_topic(vertex: int, leaf: str) -> str:
    """``/vertex_<i>/<leaf>``; leaf is one of measurement, actuator_cmd, admm, status."""
    return f'/{vertex_name(vertex)}/{leaf}'
