"""The command inputs of an agent node, owner-filtered: ``planner/task``, ``planner/gait`` and
the agent's own ``cmd_vel`` (rclpy; shared by roller_node and the vertex agent node).

Who may command a collective is two parameters of every agent node (:data:`COMMAND_PARAMS`,
string arrays of node names; fully qualified ``/lab/truss_planner`` or relative to the
collective's namespace, the parent of the agent's own):

- ``command_publishers``: the nodes whose ``<collective>/planner/task`` (truss_msgs/TaskCommand)
  and ``<collective>/planner/gait`` (truss_msgs/GaitSchedule) are obeyed; default the planner
  node ``truss_planner``;
- ``teleop_publishers``: the nodes whose ``<agent>/cmd_vel`` (geometry_msgs/Twist) is obeyed;
  default ``['*']``, anyone: ``ros2 topic pub`` and the keyboard teleop run under node names of
  their own, so a deployment that wants the filter names its teleop node
  (``['teleop_keyboard']``, the node of ``roller_node.teleop``).

``['*']`` accepts every publisher (an ordinary subscription). Any other publisher's message is
dropped before it is deserialised, counted with the agent's other foreign messages
(:attr:`admm_node.owned_topics.OwnedTopics.dropped`, ``ModuleStatus.dropped_foreign``) and
reported to ``warn`` with the topic, the publisher GID and its node.

In an ``agent_container`` the commands are taken by the container's I/O thread
(:class:`truss_bringup.container.ClockThread`), not by the executor that runs the control cycles:
that executor is busy for most of each period, and rclpy's EventsExecutor, driving timers on sim
time, then let a subscription's samples wait seconds behind its queue (a container of 36 modules
at 10 Hz took the planner's gait schedules 0.02-52 s late while it stood still). The
:class:`CommandInbox` carries each accepted message to the agent's own thread, where its next
timer callback (:meth:`CommandInbox.drain`) validates it and applies it in arrival order.
"""
from __future__ import annotations

import collections
from collections.abc import Callable
from typing import Optional

from geometry_msgs.msg import Twist
from truss_msgs.msg import GaitSchedule, TaskCommand

from truss_util import qos, topics
from truss_util.params import Param

from .owned_topics import OwnedTopics
from .owner_filter import ANYONE, allowed_publishers

__all__ = ['COMMAND_PARAMS', 'SYNC_COMMAND_PARAMS', 'CommandInbox', 'CommandTopics']

COMMAND_PARAMS = {
    'command_publishers': Param(
        [topics.PLANNER_NODE], 'nodes whose planner/task and planner/gait are obeyed (node '
        'names, relative ones in the collective namespace; [\'*\']: anyone); other publishers\' '
        'commands are dropped and counted in ModuleStatus.dropped_foreign', read_only=True),
    'teleop_publishers': Param(
        [ANYONE], 'nodes whose cmd_vel of this agent is obeyed (node names, relative ones in the '
        "collective namespace; ['*']: anyone, the default, for ros2 topic pub and teleop tools "
        'of any name)', read_only=True),
}

#: The timing of an agent's own motor commands, the same for both agent kinds
#: (:func:`admm_node.rounds.apply_time`).
SYNC_COMMAND_PARAMS = {
    'sync_commands': Param(True, 'the motor commands of a cycle carry one apply_at, the same on '
                           'every agent (the latest cycle start + one period, or the latest '
                           'finish + command_lead), so all motors switch together; off: on '
                           'arrival', read_only=True),
    'command_lead': Param(0.05, "with sync_commands, the least time from the last agent's "
                          'finish to apply_at: the verdict rounds and the delivery of the '
                          'commands [s]', (0.0, 10.0), read_only=True),
}


class CommandInbox:
    """Messages taken in one thread, handled in another, in arrival order.

    :meth:`wrap` turns a message callback into one that only queues ``(callback, msg)`` (a
    ``collections.deque``, whose ``append`` and ``popleft`` are thread-safe); :meth:`drain`,
    called from the agent's own thread, calls the queued callbacks. Nothing is dropped: every
    queued message is handled at the next drain (command topics carry a few messages per second,
    and a later command supersedes an earlier one only once it has been validated).
    """

    def __init__(self) -> None:
        self._queue: collections.deque = collections.deque()

    def __len__(self) -> int:
        return len(self._queue)

    def wrap(self, callback: Callable) -> Callable:
        """``callback(msg)``, deferred to the next :meth:`drain`."""
        append = self._queue.append
        return lambda msg: append((callback, msg))

    def drain(self) -> int:
        """Call every queued callback with its message, oldest first; returns how many."""
        n = 0
        pop = self._queue.popleft
        while self._queue:
            callback, msg = pop()
            callback(msg)
            n += 1
        return n


class CommandTopics:
    """Subscribes an agent node to its command topics, each with its owners.

    Parameters
    ----------
    owned : OwnedTopics
        The node's owner-filtered subscriptions.
    command_publishers, teleop_publishers : sequence of str
        The parameters of the same names (see the module docstring).
    on_task, on_gait, on_cmd_vel : callable
        Callbacks of accepted TaskCommand, GaitSchedule and Twist messages.
    warn : callable
        ``warn(text)``: a rate-limited warning (a dropped message's log line).
    agent_name : str
        ``module_<i>`` / ``vertex_<i>``, the subject of the log lines.
    agent_node : rclpy.node.Node, optional
        The agent node when ``owned`` belongs to another node (the container's I/O node): the
        topics are named in its namespace and resolved with its remapping rules. Default
        ``owned.node``.

    Raises
    ------
    ValueError
        ``parameter <name>: ...`` for a bad list (empty, ``'*'`` with names, an invalid node
        name).
    """

    def __init__(self, owned: OwnedTopics, command_publishers, teleop_publishers, *,
                 on_task: Callable, on_gait: Callable, on_cmd_vel: Callable,
                 warn: Callable[[str], None], agent_name: str,
                 agent_node: Optional[object] = None) -> None:
        node = owned.node if agent_node is None else agent_node
        shared = topics.collective_namespace(node.get_namespace())
        self.planner_owners = allowed_publishers(command_publishers, shared,
                                                 'command_publishers')
        self.teleop_owners = allowed_publishers(teleop_publishers, shared, 'teleop_publishers')
        # another node's subscriptions do not know the agent's remapping rules: apply them here
        name = node.resolve_topic_name if node is not owned.node else (lambda t: t)
        self.task_topic = name(topics.fq(topics.PLANNER_TASK, shared))
        self.gait_topic = name(topics.fq(topics.PLANNER_GAIT, shared))
        self.cmd_vel_topic = name(topics.fq('cmd_vel', node.get_namespace()))
        self.owned = owned

        def dropped(topic: str, parameter: str):
            return lambda gid: warn(owned.foreign_text(topic, gid, agent_name,
                                                       f'parameter {parameter}'))
        self.subscriptions = [
            owned.subscribe(TaskCommand, self.task_topic, on_task, qos.QOS_COMMAND,
                            self.planner_owners,
                            on_foreign=dropped(self.task_topic, 'command_publishers')),
            owned.subscribe(GaitSchedule, self.gait_topic, on_gait, qos.QOS_EVENTS,
                            self.planner_owners,
                            on_foreign=dropped(self.gait_topic, 'command_publishers')),
            owned.subscribe(Twist, self.cmd_vel_topic, on_cmd_vel, qos.QOS_COMMAND,
                            self.teleop_owners,
                            on_foreign=dropped(self.cmd_vel_topic, 'teleop_publishers')),
        ]

    def describe(self) -> str:
        """``commands from /truss_planner, teleop from anyone`` (for the start-up log)."""
        def who(owners) -> str:
            return 'anyone' if owners is None else ', '.join(str(o) for o in owners)
        return f'commands from {who(self.planner_owners)}, teleop from {who(self.teleop_owners)}'
