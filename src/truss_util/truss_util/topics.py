"""Topic and node names of the trussbot stack (pure: no rclpy import).

Every node builds its names with these helpers, so this module is the only place a name is
defined. Names are *relative* (ROS 2 name resolution puts them under the node's namespace), so a
whole collective runs under any namespace and a module node runs in its own one::

    truss_sim   --ros-args                      truss/state  -> /truss/state
    roller_node --ros-args -r __ns:=/module_3   status       -> /module_3/status

A module (or vertex) agent runs in the namespace ``<collective>/module_<i>``; what it shares with
the rest of the collective (its neighbours' ``admm`` topics, ``planner/task``, ...) lies in the
parent namespace: ``fq(name, collective_namespace(node.get_namespace()))``.
Tools that read bags or the ROS graph of a collective at the root namespace compare against
:func:`fq` of these names (``fq(TRUSS_STATE) == '/truss/state'``).
"""
from __future__ import annotations

__all__ = ['CLOCK', 'TRUSS_STATE', 'JOINT_STATES', 'MARKERS', 'TIP_EVENTS', 'PLANNER_TASK',
           'PLANNER_GAIT', 'PLANNER_GOAL', 'SIM_RESET', 'SIM_NODE', 'PLANNER_NODE', 'ROLLER_NODE',
           'VERTEX_NODE', 'module_name', 'vertex_name', 'module_topic', 'vertex_topic', 'fq',
           'collective_namespace', 'check_agent_namespace']

CLOCK = '/clock'                 # absolute by ROS convention (rclpy's TimeSource listens there)
TRUSS_STATE = 'truss/state'
JOINT_STATES = 'truss/joint_states'
MARKERS = 'truss/markers'
TIP_EVENTS = 'truss/tip_events'
PLANNER_TASK = 'planner/task'
PLANNER_GAIT = 'planner/gait'
PLANNER_GOAL = 'planner/goal'
SIM_RESET = 'truss_sim/reset'    # the simulator's reset service (std_srvs/Trigger)

SIM_NODE = 'truss_sim'
PLANNER_NODE = 'truss_planner'
ROLLER_NODE = 'roller_node'      # in the namespace module_<i>
VERTEX_NODE = 'vertex_agent'     # in the namespace vertex_<i>


def module_name(module_id: int) -> str:
    """Agent name and namespace of roller module ``module_id`` (0-based): ``module_<i>``."""
    return f'module_{int(module_id)}'


def vertex_name(vertex: int) -> str:
    """Agent name and namespace of the vertex agent of a linear-actuator truss: ``vertex_<i>``."""
    return f'vertex_{int(vertex)}'


def module_topic(module_id: int, leaf: str) -> str:
    """``module_<i>/<leaf>`` (relative); leaf: measurement, motor_cmd, admm, cmd_vel, status."""
    return f'{module_name(module_id)}/{leaf}'


def vertex_topic(vertex: int, leaf: str) -> str:
    """``vertex_<i>/<leaf>`` (relative); leaf: measurement, actuator_cmd, admm, status."""
    return f'{vertex_name(vertex)}/{leaf}'


def fq(name: str, namespace: str = '/') -> str:
    """Fully qualified form of the topic ``name`` for a node in ``namespace`` (absolute names and
    ``~`` are not expanded: give relative names)."""
    if name.startswith('/'):
        return name
    ns = namespace.rstrip('/')
    return f'{ns}/{name}'


def collective_namespace(namespace: str) -> str:
    """The parent of an agent's namespace: ``'/'`` for ``'/module_3'``, ``'/a'`` for
    ``'/a/module_3'``."""
    parent = namespace.rstrip('/').rsplit('/', 1)[0]
    return parent or '/'



def check_agent_namespace(namespace: str, agent: str, parameter: str) -> None:
    """Raise ValueError unless ``namespace`` ends in ``agent`` (``module_3`` for ``/module_3``):
    an agent's own topics are relative, so it must run in its own namespace.

    ``parameter`` names the id parameter (``module_id``, ``vertex``) in the message.
    """
    if namespace.rstrip('/').rsplit('/', 1)[-1] != agent:
        raise ValueError(f'parameter {parameter}: {agent} must run in the namespace {agent}, not '
                         f'{namespace!r} (start it with --ros-args -r __ns:=/{agent})')
