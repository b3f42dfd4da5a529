"""Helpers of the roller_node integration tests and the benchmark: an observer node that records
what the collective does (statuses, motor commands, teleop topics, true state), and a runner that
brings up the simulator and the module processes with :class:`truss_bringup.bringup.Collective`."""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Record:
    # (wall, module, cycle, state, reason, dis, est_it, ctrl_it, cycle_time, dropped_foreign,
    #  dropped_faulty)
    status: list = field(default_factory=list)
    motor: list = field(default_factory=list)      # (wall, module, stamp, velocity, hold, reason)
    cmd_vel: list = field(default_factory=list)    # (wall, module)
    # (wall, t_sim, positions (n, dim), module_positions, tube_lengths, support, com, tips)
    state: list = field(default_factory=list)


def hold_gait(robot, x, stamp: float, seq: int, name: str):
    """A valid GaitSchedule for ``robot``: hold shape ``x`` (n, 3) for 5 s on the robot's feet,
    knot 0 at ``stamp`` [s]."""
    from truss_msgs.msg import GaitSchedule
    from roller_node.conversions import sec_to_time
    g = GaitSchedule()
    g.header.stamp = sec_to_time(stamp)
    g.header.frame_id = 'world'
    g.name = name
    g.sequence = seq
    g.dim, g.n_vertices, g.n_knots = 3, robot.n, 2
    x = np.asarray(x, dtype=float)
    g.configurations = np.concatenate([x.reshape(-1), x.reshape(-1)]).tolist()
    g.times = [0.0, 5.0]
    g.support_size = 3
    g.support = [int(v) for v in robot.support] * 2
    return g


def make_observer(context, robot, record: Record):
    """A node on ``context`` that fills ``record``."""
    from rclpy.node import Node
    from geometry_msgs.msg import Twist
    from truss_msgs.msg import ModuleStatus, MotorCommand, TrussState
    from truss_util import qos, topics

    node = Node('roller_test_observer', context=context)
    dim = robot.dim

    def on_status(msg):
        record.status.append((time.monotonic(), int(msg.agent.split('_')[1]), int(msg.cycle),
                              int(msg.state), msg.reason, float(msg.disagreement),
                              int(msg.estimation_iterations), int(msg.control_iterations),
                              float(msg.cycle_time), int(msg.dropped_foreign),
                              int(msg.dropped_faulty)))

    def on_motor(msg):
        st = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        record.motor.append((time.monotonic(), int(msg.motor_id), st, float(msg.velocity),
                             bool(msg.hold), msg.reason))

    def on_state(msg):
        st = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        record.state.append((time.monotonic(), st, np.array(msg.positions).reshape(-1, dim),
                             np.array(msg.module_positions), np.array(msg.tube_lengths),
                             tuple(int(v) for v in msg.support),
                             np.array([msg.center_of_mass.x, msg.center_of_mass.y,
                                       msg.center_of_mass.z])[:dim], int(msg.tip_count)))

    for i in range(robot.n_modules):
        node.create_subscription(ModuleStatus, topics.module_topic(i, 'status'), on_status,
                                 qos.QOS_STATUS)
        node.create_subscription(MotorCommand, topics.module_topic(i, 'motor_cmd'), on_motor,
                                 qos.QOS_COMMAND)
        node.create_subscription(Twist, topics.module_topic(i, 'cmd_vel'),
                                 lambda msg, i=i: record.cmd_vel.append((time.monotonic(), i)),
                                 qos.QOS_COMMAND)
    node.create_subscription(TrussState, topics.TRUSS_STATE, on_state, qos.QOS_STATE)
    return node


def running_cycles(record: Record, module: int | None = None) -> list:
    """Status entries in STATE_RUNNING (optionally of one module)."""
    return [s for s in record.status if s[3] == 0 and (module is None or s[1] == module)]


def all_running_since(record: Record, n_modules: int, k: int = 3) -> bool:
    """Every module reported at least ``k`` running cycles in a row at the end of the record."""
    last: dict[int, list] = {}
    for s in record.status:
        last.setdefault(s[1], []).append(s[3])
    return len(last) == n_modules and all(len(v) >= k and not any(v[-k:]) for v in last.values())


# ---------------------------------------------------------------------------------------------
# in-process network of CycleMachines (pure; no ROS)

def exact_measurement(robot, module_id: int, x: np.ndarray, support=None, stamp: float = 0.0,
                      noise: float = 0.0, rng=None):
    """Measurement of one module in shape ``x`` (n, dim); Gaussian noise of std ``noise`` [m]
    on each relative-position coordinate (noise-free by default)."""
    from roller_node.agent import Measurement, measured_vertices
    from truss_kinematics.isoperimetric import module_positions
    v = robot.modules[module_id].vertex
    nb = list(measured_vertices(robot, module_id))
    sup = robot.support if support is None else support
    s = module_positions(robot, x)[module_id]
    rel = x[nb] - x[v]
    if noise > 0.0:
        rel = rel + noise * rng.standard_normal(rel.shape)
    return Measurement(stamp, float(s), tuple(nb), rel, v in set(sup))


def run_network_cycle(machines, robot, x, cycle: int, commands=None, rng=None, drop=(),
                      now_wall: float = 0.0, x_dot_ref=None, noise: float = 0.0, support=None,
                      extra_est: int = 0):
    """One synchronous cycle of all machines with messages delivered in random order.

    ``drop``: module ids whose outgoing messages are lost (a dead module); ``support``: the
    feet the contact sensors report (default the robot file's). Returns the dict
    module -> Finished (modules that did not finish are missing)."""
    rng = rng or np.random.default_rng(0)
    commands = commands or {}
    queue, fins = [], {}
    for i in rng.permutation(len(machines)):
        meas = exact_measurement(robot, int(i), x, support=support, noise=noise, rng=rng)
        out, fin = machines[i].start(cycle, meas, now_wall,
                                     commands.get(int(i), ()), x_dot_ref, extra_est=extra_est)
        queue += [(int(i), o) for o in out]
        fins.update({int(i): f for f in fin})
    while queue:
        k = int(rng.integers(len(queue))) if rng.random() < 0.5 else 0
        i, o = queue.pop(k)
        if i in drop:
            continue
        for j in robot.module_neighbours(i):
            out, fin = machines[j].receive(i, o.cycle, o.phase, o.iteration, o.x, now_wall)
            queue += [(j, oo) for oo in out]
            for f in fin:
                fins[j] = f
    return fins


# ---------------------------------------------------------------------------------------------
# a running collective (simulator + module processes) with an observer, for integration tests

class LiveCollective:
    """Context manager: Collective (child processes, test env) + an in-process observer."""

    def __init__(self, robot_name: str, run_dir, env: dict, rtf: float = 0.5,
                 sim_params: dict | None = None, module_params: dict | None = None):
        from truss_bringup.bringup import Collective
        from truss_kinematics.model import load_robot
        self.robot = load_robot(robot_name)
        sp = {'real_time_factor': rtf}
        sp.update(sim_params or {})
        mp = {'round_timeout': 1.0, 'neighbour_timeout': 0.5}
        mp.update(module_params or {})
        self.rtf = rtf
        self.col = Collective(robot_name, run_dir=run_dir, sim_params=sp, module_params=mp, env=env)
        self.record = Record()
        self.ctx = self.node = self.executor = None
        self._planner = None

    def __enter__(self):
        import os
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=int(os.environ['ROS_DOMAIN_ID']))
        self.node = make_observer(self.ctx, self.robot, self.record)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        try:
            self.col.start()
            self.col.wait_until_up(90.0)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def spin(self, seconds: float, until=None) -> bool:
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            if until is not None and until():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return until() if until is not None else True

    def wait_running(self, timeout: float = 90.0) -> None:
        n = self.robot.n_modules
        if not self.spin(timeout, lambda: all_running_since(self.record, n, 3)):
            dead = self.col.poll()
            raise AssertionError(f'collective not running after {timeout} s (dead: {dead}); last '
                                 f'statuses: {self.record.status[-n:]}')

    def teleop_publisher(self, module: int):
        """A Twist publisher on ``module_<module>/cmd_vel`` (the observer node's)."""
        from geometry_msgs.msg import Twist
        from truss_util import qos, topics
        return self.node.create_publisher(Twist, topics.module_topic(module, 'cmd_vel'),
                                          qos.QOS_COMMAND)

    @property
    def planner(self):
        """A node named ``truss_planner`` in the collective's namespace, the node the modules take
        planner/task and planner/gait from (for tests that play the planner; not spun)."""
        if self._planner is None:
            from rclpy.node import Node
            from truss_util import topics
            self._planner = Node(topics.PLANNER_NODE, context=self.ctx)
        return self._planner

    @property
    def t_sim(self) -> float:
        return self.record.state[-1][1]

    def __exit__(self, *exc):
        try:
            if self.executor is not None:
                self.executor.shutdown(timeout_sec=1.0)
            if self._planner is not None:
                self._planner.destroy_node()
            if self.node is not None:
                self.node.destroy_node()
            if self.ctx is not None:
                import rclpy
                rclpy.try_shutdown(context=self.ctx)
        finally:
            self.how = self.col.shutdown()
        return False
