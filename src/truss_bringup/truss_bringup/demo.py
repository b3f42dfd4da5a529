"""The main demo: a collective rolls to a goal (the isoperimetric octahedron by default, or any
robot file: roller modules for an isoperimetric robot, one vertex agent per vertex for a
linear-actuator truss such as k5 or octahedron_lar); record, analyse, show.

``python -m truss_bringup.demo [--robot R] [--goal X Y] [--mode gait|greedy|teleop] [--noise SIGMA]
[--rolls N] [--sim-time T] [--run-dir DIR] [--rtf F] [--seed S] [--rerun spawn|serve]
[--physics quasistatic|mujoco]``
(``./trussbot demo``, ``bash scripts/demo.sh``).

What it does:

1. Creates the run folder ``runs/demo_<UTC stamp>/`` (or ``--run-dir``) and writes ``run.json``.
2. Starts the ``recorder`` (all topics to ``bag/``, rosbag2 MCAP), then through
   :class:`truss_bringup.bringup.Collective` the simulator ``truss_sim`` (sensor noise on unless
   ``--noise 0``; ``--physics mujoco``: the MuJoCo dynamic backend, :mod:`truss_sim.dynamics`,
   and the analysis allows for its compliant contact and members), one ``roller_node`` process
   per module (``admm_node`` per vertex for a LAR)
   and the planner ``truss_planner``
   (mode ``gait``: punctuated rolling gait primitives + A* over the triangular grid; ``greedy``:
   centre-of-mass steps); process logs go to ``logs/``. Optionally a live Rerun viewer.
3. Sends the goal on ``/planner/goal`` (``teleop`` mode instead drives one module's vertex with
   ``geometry_msgs/Twist`` on ``/module_<i>/cmd_vel``, a LAR's vertex on ``/vertex_<i>/cmd_vel``)
   and follows ``/truss/state``: it stops when
   the goal lies in the support polygon (and the robot has settled), after ``--rolls`` tips, when
   ``--sim-time`` seconds of sim time have passed, or when a process dies.
4. Shuts every process down (SIGINT first: the recorder closes its bag; a bag the recorder could
   not close, because it was killed, is first recovered by :mod:`truss_bringup.bag_recover` and
   the demo says what was kept), then analyses the *bag*
   (:mod:`truss_bringup.analysis`: ``analysis/summary.json`` + PNG plots), writes ``recording.rrd``
   (:mod:`truss_bringup.rerun_log`) and prints the summary: distance, body lengths per minute of sim
   time against the hardware's 2.14, tips, the smallest margin to every feasibility limit, ADMM
   disagreement per cycle (median / worst) and every hold with its reason.

Exit status: 0 on success; 1 if the goal was not reached (with ``--rolls N``: fewer than N tips),
a feasibility limit was violated in the recorded true state, a process died or the recorder did
not close its bag (the analysis of the recovered bag is still written); 2 if start-up failed.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any
from collections.abc import Sequence

import numpy as np

from truss_util import topics
from truss_util.data import DataNotFound, params_file, runs_dir, share_path
from truss_util.stamps import to_sec

__all__ = ['default_goal', 'default_gait', 'grid_centroids', 'gait_mismatch', 'main',
           'resolve_gait', 'run_demo']


#: mode com: the least distance [m] the centre of mass must travel for the run to succeed (the
#: collective stops it at the support edge, so reaching the goal is not asked for)
COM_MODE_MIN_TRAVEL = 0.05

def grid_centroids(support_xy: np.ndarray, extent: int = 12) -> np.ndarray:
    """Centroids of the triangles of the triangular grid spanned by a support triangle.

    Parameters
    ----------
    support_xy : ndarray, shape (3, 2)
    extent : int

    Returns
    -------
    ndarray, shape (2 * (2 extent + 1)^2, 2)
    """
    p0 = support_xy[0]
    a = support_xy[1] - p0
    b = support_xy[2] - p0
    ij = np.array([(i, j) for i in range(-extent, extent + 1) for j in range(-extent, extent + 1)],
                  dtype=float)
    up = p0 + (ij[:, :1] + 1 / 3) * a + (ij[:, 1:] + 1 / 3) * b
    down = p0 + (ij[:, :1] + 2 / 3) * a + (ij[:, 1:] + 2 / 3) * b
    return np.vstack([up, down])


def default_goal(robot: Any, body_lengths: float = 3.0,
                 direction: Sequence[float] = (1.0, 0.0)) -> np.ndarray:
    """A grid triangle centroid about ``body_lengths`` away from the start, along ``direction``.

    The goal is the centroid of the triangular-grid cell (sec. 2.7) nearest to
    ``start + body_lengths * L_body * direction``, with ``start`` the initial support centroid.
    """
    from truss_bringup.analysis import body_length
    sup = robot.x0[list(robot.support), :2]
    start = sup.mean(axis=0)
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    target = start + body_lengths * body_length(robot.x0) * d
    cents = grid_centroids(sup, extent=int(np.ceil(body_lengths * 3)) + 4)
    return cents[np.argmin(np.linalg.norm(cents - target, axis=1))]


def _gait_index():
    """``index.yaml`` of the stored gait primitives (truss_planner's share data)."""
    return share_path('truss_planner', 'config', 'gaits', 'index.yaml')


def process_count(value: str) -> int | None:
    """The demo's ``--processes``: ``'cores'`` -> the number of cores this process may run on
    (``os.sched_getaffinity``), ``'agents'`` -> None (one process per agent), else an int >= 1.

    On the 2-core reference machine the octahedron's twelve modules packed into two processes
    walked 2.41 body lengths/min at 9 control cycles/s against 2.09 and 6 cycles/s as twelve
    processes (``docs/results.md``): fifteen interpreters competing for two cores cost more than
    the one extra process hop they save.
    """
    v = str(value).strip().lower()
    if v == 'agents':
        return None
    if v == 'cores':
        try:
            return max(1, len(os.sched_getaffinity(0)))
        except AttributeError:                   # not Linux
            return max(1, os.cpu_count() or 1)
    try:
        k = int(v)
    except ValueError:
        raise ValueError(f"expected 'cores', 'agents' or a count >= 1, got {value!r}") from None
    if k < 1:
        raise ValueError(f'expected at least 1 process, got {k}')
    return k


def default_gait(robot: Any) -> str | None:
    """The first gait primitive made for ``robot`` that fits it (:func:`gait_mismatch`): a name in
    the stored gaits' ``index.yaml``, else a file ``trussbot gaits --robot`` wrote to
    ``runs/gaits/<robot>/``."""
    import yaml
    lib = _gait_index()
    own = runs_dir() / 'gaits' / robot.name / 'index.yaml'
    for index in (lib, own):
        if not index.is_file():
            continue
        entries = yaml.safe_load(index.read_text()) or {}
        for name, e in entries.items():
            if not (isinstance(e, dict) and e.get('robot') == robot.name):
                continue
            path = index.parent / str(e.get('file', f'{name}.yaml'))
            if path.is_file() and gait_mismatch(robot, path) is None:
                return str(name) if index == lib else str(path)
    return None


def gait_mismatch(robot: Any, path: Path) -> str | None:
    """Why the gait file ``path`` does not fit ``robot`` as it stands (other edges, or another
    support triangle: a gait of another size), or None when it fits."""
    from truss_planner.gait import GaitError, load_gait
    try:
        prim = load_gait(path)
    except GaitError as exc:
        return str(exc)
    if prim.edges.shape != np.shape(robot.edges) or not np.array_equal(prim.edges, robot.edges):
        return (f'{path}: gait {prim.name!r} was made for robot {prim.robot!r}, whose edges are '
                f'not those of {robot.name!r}')
    tri = np.asarray(prim.triangles[0], dtype=float)
    feet = np.asarray(robot.x0, dtype=float)[list(robot.support), :2]
    side = np.sort(np.linalg.norm(tri - np.roll(tri, 1, axis=0), axis=1))
    have = np.sort(np.linalg.norm(feet - np.roll(feet, 1, axis=0), axis=1))
    if np.max(np.abs(side - have)) > 1e-3 * max(1.0, float(have.max())):
        return (f'{path}: gait {prim.name!r} stands on a triangle of sides '
                f'{np.round(side, 4).tolist()} m, robot {robot.name!r} on '
                f'{np.round(have, 4).tolist()} m (a gait of another size)')
    return None


def resolve_gait(robot: Any, gait: str) -> str:
    """The planner's ``gait`` parameter for ``--gait``: a file as an absolute path (the planner
    runs in another directory), a name of ``config/gaits/`` as is; either checked to fit ``robot``
    (:func:`gait_mismatch`).

    Raises
    ------
    ValueError
        When the gait does not fit the robot.
    """
    path = Path(gait)
    named = not path.is_file()
    if named:
        path = _gait_index().parent / (gait if gait.endswith('.yaml') else f'{gait}.yaml')
        if not path.is_file():
            return gait                      # the planner reports an unknown gait
    why = gait_mismatch(robot, path)
    if why is not None:
        raise ValueError(why)
    return gait if named else str(path.resolve())


def _executable_exists(package: str, exe: str) -> bool:
    try:
        from truss_bringup.bringup import BringupError, executable_path
    except ImportError:
        return False
    try:
        executable_path(package, exe)
        return True
    except BringupError:
        return False


def _agent_names(robot: Any) -> list[str]:
    """The agents of the collective: roller modules, or one vertex agent per vertex (LAR)."""
    if robot.is_isoperimetric:
        return [topics.module_name(m.id) for m in robot.modules]
    return [topics.vertex_name(v) for v in range(robot.n)]


class _Monitor:
    """Follows the run from a node in this process (private context)."""

    def __init__(self, robot: Any, domain_id: int | None) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from geometry_msgs.msg import PointStamped, Twist
        from truss_msgs.msg import GaitSchedule, ModuleStatus, TaskCommand, TrussState
        from truss_util import qos

        self.rclpy = rclpy
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        from rclpy.parameter import Parameter
        self.node = Node('demo', context=self.ctx, start_parameter_services=False,
                         parameter_overrides=[Parameter('use_sim_time', value=True)])
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.robot = robot
        self.state: Any = None
        self.t_sim = 0.0
        self.t_first: float | None = None
        self.planner_active = False
        self.holding: dict[str, str] = {}
        self.hold_events = 0
        self.PointStamped, self.Twist = PointStamped, Twist
        n = self.node
        n.create_subscription(TrussState, topics.TRUSS_STATE, self._on_state, qos.QOS_STATE)
        n.create_subscription(TaskCommand, topics.PLANNER_TASK, self._on_plan, qos.QOS_COMMAND)
        n.create_subscription(GaitSchedule, topics.PLANNER_GAIT, self._on_plan, qos.QOS_EVENTS)
        agents = _agent_names(robot)
        for a in agents:
            n.create_subscription(ModuleStatus, f'{a}/status',
                                  lambda m, a=a: self._on_status(a, m), qos.QOS_STATUS)
        self.goal_pub = n.create_publisher(PointStamped, topics.PLANNER_GOAL, qos.QOS_COMMAND)
        self.TaskCommand = TaskCommand
        self._task_pub = None
        self._planner: Any = None          # mode 'com': the node playing the planner
        self._task_seq = 0
        self._teleop_pub = None

    def _on_state(self, msg: Any) -> None:
        self.state = msg
        self.t_sim = to_sec(msg.header.stamp)
        if self.t_first is None:
            self.t_first = self.t_sim

    def _on_plan(self, _msg: Any) -> None:
        self.planner_active = True

    def _on_status(self, agent: str, msg: Any) -> None:
        if msg.state == 1:
            if self.holding.get(agent) != msg.reason:
                self.hold_events += 1
            self.holding[agent] = msg.reason
        else:
            self.holding.pop(agent, None)

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def send_goal(self, goal: Sequence[float]) -> None:
        m = self.PointStamped()
        m.header.frame_id = 'world'
        m.header.stamp = self.node.get_clock().now().to_msg()
        m.point.x, m.point.y = float(goal[0]), float(goal[1])
        m.point.z = float(goal[2]) if len(goal) > 2 else 0.0
        self.goal_pub.publish(m)

    def send_task(self, kind: int, value: Sequence[float] = (0.0, 0.0, 0.0),
                  duration: float = 1.0) -> None:
        """Broadcast a TaskCommand on /planner/task (mode 'com': the demo is the planner, so it
        publishes from a node named truss_planner, the node the modules take commands from)."""
        from rclpy.node import Node
        from truss_util import qos
        if self._task_pub is None:
            self._planner = Node(topics.PLANNER_NODE, context=self.ctx,
                                 start_parameter_services=False)
            self._task_pub = self._planner.create_publisher(self.TaskCommand, topics.PLANNER_TASK,
                                                            qos.QOS_COMMAND)
        m = self.TaskCommand()
        m.header.frame_id = 'world'
        m.header.stamp = self.node.get_clock().now().to_msg()
        self._task_seq += 1
        m.sequence = self._task_seq
        m.kind = int(kind)
        m.target = -1
        m.value.x, m.value.y, m.value.z = (float(v) for v in value)
        m.duration = float(duration)
        self._task_pub.publish(m)

    def send_teleop(self, module: int, velocity: Sequence[float]) -> None:
        from truss_util import qos
        if self._teleop_pub is None:
            topic = (topics.module_topic(module, 'cmd_vel') if self.robot.is_isoperimetric
                     else topics.vertex_topic(module, 'cmd_vel'))
            self._teleop_pub = self.node.create_publisher(self.Twist, topic, qos.QOS_COMMAND)
        m = self.Twist()
        m.linear.x, m.linear.y, m.linear.z = (float(v) for v in velocity)
        self._teleop_pub.publish(m)

    def support_xy(self) -> np.ndarray | None:
        if self.state is None:
            return None
        x = np.asarray(self.state.positions).reshape(-1, int(self.state.dim))
        return x[list(self.state.support), :2]

    def close(self) -> None:
        try:
            if self._planner is not None:
                self._planner.destroy_node()
            self.node.destroy_node()
            self.ex.shutdown(timeout_sec=1.0)
        finally:
            self.rclpy.try_shutdown(context=self.ctx)


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog='trussbot demo', description=(
        'Run the collective (sim + one process per module + planner + recorder) to a goal, then '
        'analyse the bag and print a summary.'))
    ap.add_argument('--robot', default='octahedron', help='robot file or library name '
                    '(default: octahedron, four 3.4 m tubes)')
    ap.add_argument('--goal', type=float, nargs=2, metavar=('X', 'Y'),
                    help='goal point [m] (default: the grid cell about 3 body lengths in +x)')
    ap.add_argument('--mode', choices=('gait', 'greedy', 'com', 'teleop'), default='gait',
                    help='gait: planner with gait primitives + A*; greedy: planner with greedy '
                    'centre-of-mass steps; com: no planner process, the demo broadcasts a '
                    'centre-of-mass velocity towards the goal (/planner/task) and the collective '
                    'stops at the support edge (it succeeds when the centre of mass moved, not at '
                    'the goal); teleop: Twist on one module (default gait)')
    ap.add_argument('--gait', default=None,
                    help='mode gait: gait primitive (name of a stored one or a file; default: the '
                    "first one made for the robot, octahedron_iso_roll_margins for the octahedron)")
    ap.add_argument('--com-speed', type=float, default=0.03,
                    help="mode com: centre-of-mass speed [m/s] (default 0.03)")
    ap.add_argument('--noise', type=float, default=0.01, metavar='SIGMA',
                    help='relative-position sensor noise std [m] (default 0.01; 0 = off)')
    ap.add_argument('--encoder-noise', type=float, default=0.001, metavar='SIGMA',
                    help='encoder noise std [m] (default 0.001; 0 when --noise 0)')
    ap.add_argument('--rolls', type=int, default=None, metavar='N',
                    help='stop after N tips (success = N tips instead of reaching the goal)')
    ap.add_argument('--sim-time', type=float, default=600.0, metavar='T',
                    help='stop after T seconds of sim time (default 600)')
    ap.add_argument('--rtf', type=float, default=1.0, help='sim real-time factor (default 1)')
    ap.add_argument('--physics', choices=('quasistatic', 'mujoco'), default='quasistatic',
                    help="simulator backend: 'quasistatic' (shape from the kinematics, rigid "
                    "tips) or 'mujoco' (dynamics: inertia, gravity, compliance, contact with "
                    'friction; tips happen by themselves); default quasistatic')
    ap.add_argument('--processes', default='cores', metavar='K',
                    help="pack the agents into K agent_container processes (one executor each), "
                         "'cores' (default: as many as this process may use cores, at most one "
                         "per agent; a container runs on one core) or 'agents' (one process per "
                         'agent)')
    ap.add_argument('--no-record-admm', action='store_true',
                    help="do not record the agents' ADMM exchange topics (a large collective's "
                         'rounds cost the recorder about as much CPU as the agents; the '
                         'analysis then skips the exchange figures)')
    ap.add_argument('--seed', type=int, default=1, help='sensor noise seed')
    ap.add_argument('--run-dir', default=None, help='run folder (default runs/demo_<UTC stamp>)')
    ap.add_argument('--teleop-module', type=int, default=3,
                    help='teleop mode: module whose vertex is driven (a LAR: the vertex; '
                    'default 3)')
    ap.add_argument('--teleop-velocity', type=float, nargs=3, default=(0.05, 0.0, 0.0),
                    metavar=('VX', 'VY', 'VZ'), help='teleop mode: vertex velocity [m/s]')
    ap.add_argument('--rerun', choices=('spawn', 'serve'), default=None,
                    help='also watch live in Rerun (native viewer, or gRPC server)')
    ap.add_argument('--settle', type=float, default=1.0,
                    help='sim seconds to keep running once the goal is in the support polygon')
    ap.add_argument('--startup-timeout', type=float, default=120.0)
    ap.add_argument('--sim-param', action='append', default=[], metavar='NAME=VALUE',
                    help='extra truss_sim parameter (repeatable)')
    ap.add_argument('--module-param', action='append', default=[], metavar='NAME=VALUE',
                    help='extra roller_node parameter (repeatable)')
    ap.add_argument('--planner-param', action='append', default=[], metavar='NAME=VALUE',
                    help='extra planner parameter (repeatable)')
    return ap.parse_args(argv)


def _kv(items: Sequence[str]) -> dict[str, object]:
    out: dict[str, object] = {}
    for it in items:
        if '=' not in it:
            raise SystemExit(f'demo: parameter {it!r}: expected NAME=VALUE')
        k, v = it.split('=', 1)
        val: object = v
        if v.lower() in ('true', 'false'):
            val = v.lower() == 'true'
        else:
            for conv in (int, float):
                try:
                    val = conv(v)
                    break
                except ValueError:
                    pass
        out[k] = val
    return out


def _point_in_triangle(p: np.ndarray, tri: np.ndarray) -> bool:
    from truss_bringup.analysis import point_in_polygon
    return point_in_polygon(p, tri)


def run_demo(argv: Sequence[str] | None = None) -> int:
    """Run the demo (see module docstring); return the exit status."""
    a = _parse(argv)
    from truss_kinematics.model import library_dir, load_robot
    from truss_bringup.bringup import BringupError, Collective, ProcessSpec
    from truss_bringup.analysis import analyze_run, format_summary
    from truss_bringup.bag import BagError
    from truss_bringup.bag_recover import recover_bag
    from truss_bringup.rerun_log import bag_to_rrd
    from truss_msgs.msg import TaskCommand

    try:
        robot_path = Path(a.robot)
        if not robot_path.is_file():
            robot_path = library_dir() / f'{a.robot}.yaml'
        robot = load_robot(robot_path)
        demo_params = params_file('truss_bringup', 'demo')
    except (DataNotFound, ValueError) as exc:
        print(f'demo: {exc}', file=sys.stderr)
        return 2
    if robot.dim != 3:
        print(f'demo: {robot_path}: the demo rolls 3D robots; got a {robot.dim}D robot',
              file=sys.stderr)
        return 2
    if a.goal:
        goal = np.array(a.goal, dtype=float)
    elif a.mode == 'teleop':
        goal = None                          # teleop: the operator has no goal
    else:
        goal = default_goal(robot)
    stamp = _dt.datetime.now(_dt.UTC).strftime('%Y%m%d_%H%M%S')
    run = Path(a.run_dir) if a.run_dir else runs_dir() / f'demo_{stamp}'
    if (run / 'bag').exists():
        print(f'demo: {run / "bag"} exists already; choose another --run-dir', file=sys.stderr)
        return 2
    run.mkdir(parents=True, exist_ok=True)
    noise = max(0.0, float(a.noise))
    enc_noise = max(0.0, float(a.encoder_noise)) if noise > 0 else 0.0
    meta = {'robot_file': str(robot_path), 'robot': robot.name,
            'goal': None if goal is None else goal.tolist(),
            'mode': a.mode, 'relative_position_noise': noise, 'encoder_noise': enc_noise,
            'seed': a.seed, 'rolls': a.rolls, 'sim_time_limit': a.sim_time,
            'real_time_factor': a.rtf, 'started_utc': stamp, 'argv': list(argv or sys.argv[1:])}
    (run / 'run.json').write_text(json.dumps(meta, indent=1))

    sim_params = {'robot': str(robot_path), 'robot_file': str(robot_path),
                  'relative_position_noise': noise, 'encoder_noise': enc_noise,
                  'seed': int(a.seed), 'real_time_factor': float(a.rtf), 'publish_clock': True,
                  'physics': a.physics}
    sim_params.update(_kv(a.sim_param))
    meta['physics'] = str(sim_params['physics'])       # the analysis picks its tolerances by it
    try:
        processes = process_count(a.processes)
    except ValueError as err:
        print(f'demo: --processes: {err}', file=sys.stderr)
        return 2
    meta['processes'] = processes                       # None: one process per agent
    (run / 'run.json').write_text(json.dumps(meta, indent=1))
    module_params = _kv(a.module_param)
    rec_params: dict[str, object] = {'output': str(run / 'bag'), 'use_sim_time': True}
    if a.no_record_admm:
        agent_topic = topics.module_topic if robot.is_isoperimetric else topics.vertex_topic
        n_agents = robot.n_modules if robot.is_isoperimetric else robot.n
        rec_params['exclude'] = ['/parameter_events'] + [topics.fq(agent_topic(i, 'admm'))
                                                         for i in range(n_agents)]
        meta['record_admm'] = False
    recorder = ProcessSpec.ros('truss_bringup', 'recorder', 'recorder', params=rec_params,
                               params_files=[params_file('truss_bringup', 'recorder')])
    extra = []
    missing = []
    if a.mode in ('gait', 'greedy'):
        if _executable_exists('truss_planner', 'planner_node'):
            pp = {'robot': str(robot_path), 'mode': a.mode, 'use_sim_time': True}
            if a.mode == 'gait':
                gait = a.gait or default_gait(robot)
                if gait is None:
                    print(f'demo: no gait primitive for robot {robot.name!r} in '
                          f'{_gait_index()}; give --gait or '
                          f'compute one with ./trussbot gaits --robot {robot_path}',
                          file=sys.stderr)
                    return 2
                try:
                    gait = resolve_gait(robot, gait)
                except ValueError as exc:
                    print(f'demo: --gait: {exc}', file=sys.stderr)
                    return 2
                pp['gait'] = gait
                meta['gait'] = gait
                (run / 'run.json').write_text(json.dumps(meta, indent=1))
            pp.update(_kv(a.planner_param))
            extra.append(ProcessSpec.ros(
                'truss_planner', 'planner_node', topics.PLANNER_NODE, params=pp,
                params_files=[params_file('truss_planner', 'planner_node'), demo_params]))
        else:
            print(f'demo: WARNING: truss_planner/planner_node is not built; mode {a.mode} '
                  "needs it. Falling back to mode 'com' (the demo broadcasts a centre-of-mass "
                  'velocity towards the goal instead of planned gaits).', file=sys.stderr)
            meta['fallback'] = f'truss_planner/planner_node missing: mode com instead of {a.mode}'
            meta['mode'] = a.mode = 'com'
            (run / 'run.json').write_text(json.dumps(meta, indent=1))
    if a.rerun:
        extra.append(ProcessSpec.ros('truss_bringup', 'rerun_viewer', 'rerun_viewer',
                                     params={'robot': str(robot_path), 'sink': a.rerun,
                                             'use_sim_time': True},
                                     params_files=[params_file('truss_bringup', 'rerun_viewer')]))
    agent_exe = ('roller_node', 'roller_node') if robot.is_isoperimetric else \
        ('admm_node', 'admm_node')
    if not _executable_exists(*agent_exe):
        missing.append('/'.join(agent_exe))
    if missing:
        print('demo: cannot run the collective, missing executables: ' + ', '.join(missing) +
              ' (build with `bash scripts/build.sh`)', file=sys.stderr)
        return 2

    agent_word = 'module' if robot.is_isoperimetric else 'vertex'
    target = (f'teleop of {agent_word} {a.teleop_module} at {list(a.teleop_velocity)} m/s'
              if goal is None else f'to goal ({goal[0]:.2f}, {goal[1]:.2f}) m')
    agents = (f'{robot.n_modules} modules' if robot.is_isoperimetric
              else f'{robot.n} vertex agents')
    print(f'demo: {robot.name} ({agents}) {target}, mode {a.mode}, physics {meta["physics"]}, '
          f'noise {noise} m, run folder {run}', flush=True)
    try:
        col = Collective(robot_path, run_dir=run / 'logs', sim_params=sim_params,
                         module_params=module_params, params_files=[demo_params], extra=extra,
                         processes=processes)
    except (BringupError, ValueError) as err:
        print(f'demo: {err}', file=sys.stderr)
        return 2
    status = 0
    died: dict[str, int] = {}
    reason = ''
    monitor = None
    t_wall0 = time.monotonic()
    try:
        col.start_process(recorder)          # first, so it sees every topic from the start
        for spec in col.specs:
            if spec.name not in col.procs:
                col.start_process(spec)
        up = col.wait_until_up(a.startup_timeout)
        print(f'demo: {len(col.specs)} processes up after {up:.1f} s (logs in {run / "logs"})',
              flush=True)
        monitor = _Monitor(robot, int(os.environ['ROS_DOMAIN_ID'])
                           if os.environ.get('ROS_DOMAIN_ID') else None)
        wall_limit = a.sim_time / max(a.rtf, 1e-3) * 3.0 + 120.0
        last_print = last_goal = last_task = 0.0
        t_goal_in: float | None = None
        tips0: int | None = None
        while True:
            monitor.spin(0.1)
            now = time.monotonic()
            dead = col.poll()
            if dead:
                died.update(dead)
                reason = 'process died: ' + ', '.join(f'{k} (exit {v})' for k, v in dead.items())
                break
            if a.mode == 'teleop':
                monitor.send_teleop(a.teleop_module, a.teleop_velocity)
            elif a.mode == 'com' and monitor.state is not None and now - last_task > 0.2:
                c = monitor.state.center_of_mass
                d = goal[:2] - np.array([c.x, c.y])
                dist = float(np.linalg.norm(d))
                if t_goal_in is None and dist > 1e-6:
                    v = d / dist * min(a.com_speed, dist)
                    monitor.send_task(TaskCommand.KIND_COM_VELOCITY, (v[0], v[1], 0.0), 1.0)
                else:
                    monitor.send_task(TaskCommand.KIND_HOLD, (0.0, 0.0, 0.0), 0.0)
                last_task = now
            elif goal is not None and now - last_goal > 1.0 and not monitor.planner_active:
                monitor.send_goal(goal)      # volatile topic: repeat until the planner answers
                last_goal = now
            st = monitor.state
            if st is not None:
                if tips0 is None:
                    tips0 = int(st.tip_count)
                tips = int(st.tip_count) - tips0
                elapsed = monitor.t_sim - (monitor.t_first or 0.0)
                if now - last_print > 5.0:
                    c = st.center_of_mass
                    print(f'  sim t={elapsed:6.1f} s  com=({c.x:+.2f}, {c.y:+.2f}) m  tips={tips}'
                          f'  holding={len(monitor.holding)}  wall={now - t_wall0:.0f} s',
                          flush=True)
                    last_print = now
                sup = monitor.support_xy()
                if goal is not None and sup is not None and len(sup) == 3 and \
                        _point_in_triangle(goal[:2], sup):
                    t_goal_in = monitor.t_sim if t_goal_in is None else t_goal_in
                    if monitor.t_sim - t_goal_in >= a.settle:
                        reason = 'goal in the support polygon'
                        break
                else:
                    t_goal_in = None
                if a.rolls is not None and tips >= a.rolls:
                    reason = f'{tips} rolls done'
                    monitor.spin(0.5 / max(a.rtf, 1e-3))
                    break
                if elapsed >= a.sim_time:
                    reason = f'sim time limit {a.sim_time:.0f} s'
                    break
            if now - t_wall0 > wall_limit:
                reason = f'wall time limit {wall_limit:.0f} s'
                break
    except BringupError as err:
        print(f'demo: start-up failed: {err}', file=sys.stderr)
        status = 2
    except KeyboardInterrupt:
        reason = 'interrupted (Ctrl-C)'
    finally:
        if monitor is not None:
            monitor.close()
        # Stop the publishers first (SIGINT), then the recorder, which drains its queue and
        # closes the bag: the bag then holds everything that was published.
        others = [n for n in col.alive() if n != recorder.name]
        for n in others:
            try:
                col.kill(n, signal.SIGINT)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + 8.0
        while time.monotonic() < deadline and any(n in col.alive() for n in others):
            time.sleep(0.1)
        how = col.shutdown(t_int=20.0)
        bad = {k: v for k, v in how.items() if v in ('SIGKILL', 'still running')}
        if bad:
            print(f'demo: processes that needed SIGKILL: {bad}', file=sys.stderr)
    if status:
        return status
    print(f'demo: stopped: {reason}; wall time {time.monotonic() - t_wall0:.0f} s', flush=True)
    try:
        recovery = recover_bag(run / 'bag')
    except BagError as err:
        print(f'demo: the recorder left no usable bag: {err} (see '
              f'{run / "logs" / "recorder.log"})', file=sys.stderr)
        return 1
    if recovery.recovered:
        # killed before it closed the bag: what it had flushed is rewritten as an indexed bag
        print(f'demo: {recovery.describe()} (see {run / "logs" / "recorder.log"})', flush=True)
    summary = analyze_run(run, robot=str(robot_path),
                          goal=None if goal is None else goal.tolist())
    rrd = bag_to_rrd(run, robot=str(robot_path), margin_history=summary.get('_history'))
    print()
    print(format_summary(summary))
    print()
    print(f'run folder : {run}')
    n_msgs = sum(v['count'] for v in summary['topics'].values())
    print(f'  bag      : {run / "bag"}  (rosbag2, MCAP, {len(summary["topics"])} topics, '
          f'{n_msgs} messages; `ros2 bag info {run / "bag"}`)')
    print(f'  rerun    : {rrd}  (`rerun {rrd}`)')
    print(f'  plots    : {run / "analysis"}/*.png, summary {run / "analysis" / "summary.json"}')
    print(f'  logs     : {run / "logs"}')
    if meta.get('fallback'):
        print(f"NOTE: {meta['fallback']}")
    failures = []
    if recovery.recovered:
        failures.append(f'the recorder did not close its bag (recovered {recovery.messages} '
                        f'messages, {recovery.span_s:.1f} s)')
    if died:
        failures.append(reason)
    if summary['violations']:
        failures.append(f"{summary['violations']} limit violations")
    if a.rolls is not None:
        if summary['tips'] < a.rolls:
            failures.append(f"{summary['tips']} of {a.rolls} rolls")
    elif a.mode == 'com':
        # the collective keeps the centre of mass over its feet (no tip): it moves towards the goal
        # and stops in agreement at the support edge, so the goal itself is not the criterion
        if summary['distance_m'] < COM_MODE_MIN_TRAVEL:
            failures.append(f"the centre of mass moved {summary['distance_m']:.3f} m (less than "
                            f'{COM_MODE_MIN_TRAVEL} m)')
    elif goal is not None and not (summary.get('goal') or {}).get('reached'):
        failures.append('goal not reached')
    result = {'success': not failures, 'failures': failures, 'stop_reason': reason}
    (run / 'analysis' / 'demo_result.json').write_text(json.dumps(result, indent=1))
    if failures:
        print('demo: FAILED: ' + '; '.join(failures))
        return 1
    print('demo: OK')
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_demo(argv)


if __name__ == '__main__':
    sys.exit(main())
