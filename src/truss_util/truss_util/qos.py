"""QoS profiles of the trussbot stack, as named constants (one place for every node).

| constant    | used for                                   | reliability | durability      | depth |
| ----------- | ------------------------------------------ | ----------- | --------------- | ----- |
| QOS_CLOCK   | /clock                                     | best effort | volatile        | 1     |
| QOS_SENSOR  | per-module / per-vertex measurements       | best effort | volatile        | 5     |
| QOS_STATE   | true truss state, joint states, markers    | reliable    | volatile        | 10    |
| QOS_COMMAND | motor / actuator commands, teleop, tasks   | reliable    | volatile        | 10    |
| QOS_ADMM    | consensus-ADMM exchange between neighbours | reliable    | volatile        | 100   |
| QOS_STATUS  | agent status (hold reasons)                | reliable    | volatile        | 10    |
| QOS_EVENTS  | tip events, gait schedules (latched)       | reliable    | transient local | 10    |

ADMM exchange is reliable with a deep queue: a synchronous round needs every neighbour's message,
and rounds are tagged (cycle, phase, iteration), so old messages are dropped by the receiver, not by
the middleware.
"""
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

# What rclpy's TimeSource subscribes /clock with (depth 1, best effort): publishing reliable
# would also match, but best effort never blocks the simulator.
QOS_CLOCK = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)

QOS_SENSOR = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=5,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)

QOS_STATE = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

QOS_COMMAND = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

QOS_ADMM = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=100,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

QOS_STATUS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

QOS_EVENTS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
