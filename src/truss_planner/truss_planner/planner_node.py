"""The ``truss_planner`` node: goals in, task commands and gait schedules out (secs. 2.6-2.7).

Subscribes
    ``/planner/goal`` (geometry_msgs/PointStamped): a goal for the horizontal centre of mass;
    ``/truss/state`` (truss_msgs/TrussState): the collective's configuration and support;
    ``/truss/tip_events`` (truss_msgs/TipEvent): rolls onto a new support.
Publishes
    ``/planner/task`` (truss_msgs/TaskCommand): greedy mode with ``greedy_output:=com_velocity``,
    a centre-of-mass velocity for one tick; a hold with the reason logged;
    ``/planner/gait`` (truss_msgs/GaitSchedule, latched): gait mode, the primitive placed along
    the A* path of support triangles; greedy mode (``greedy_output:=schedule``, the default), a
    horizon of greedy steps (:mod:`truss_planner.greedy.schedule`).

Parameters (``ros2 param describe`` gives ranges): ``robot`` (library name or YAML), ``mode``
(``greedy`` or ``gait``), ``objective`` (``2.28``/``2.29``), ``com_step``, ``period``,
``waypoints`` (flat ``[x0, y0, x1, y1, ...]``, queued at start), ``bounds`` (grid
``[xmin, ymin, xmax, ymax]``), ``obstacles`` (flat boxes), ``gait`` (gait file or name in
``share/truss_planner/config/gaits/``), ``goal_tolerance``, ``deviation_tolerance``,
``start_tolerance``, ``state_wait``, ``cpu_policy``; greedy mode: ``greedy_output``, ``horizon``,
``margin_length`` / ``margin_collision`` / ``margin_angle`` / ``margin_rigidity`` (planning limits
moved inward by at least the agents' barrier buffers), ``reach_tolerance``, ``schedule_timeout``.

Gait mode, start pose (sec. 2.7.1): before the first plan the node compares the collective's state
with the gait's start pose placed on the current feet (:func:`truss_planner.gait.start_transition`).
Within ``start_tolerance`` it plans from there; otherwise it computes a transition primitive (same
NLP as the gait primitives: current configuration -> start pose on the same support, every limit
at every knot, no tip) and prepends it to the first gait schedule. Without a state after
``state_wait`` seconds it assumes the start pose (the behaviour before transitions existed).
After a tip onto an unplanned support (the session's ``needs_alignment``) it does the same once a
state on that support arrives: the replanned schedule starts with a transition from the measured
shape into the start pose on the new feet (without such a state within ``state_wait`` s it
replans from the last placement).

All decisions live in :class:`truss_planner.session.PlannerSession` (pure); this node wires topics,
parameters and conversions.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from truss_msgs.msg import GaitSchedule, TaskCommand, TipEvent, TrussState

from truss_kinematics.model import RobotModelError, load_robot
from truss_util import topics
from truss_util.cpu_policy import CPU_POLICIES
from truss_util.node_main import run_node
from truss_util.params import Param, declare_parameters
from truss_util.qos import QOS_COMMAND, QOS_EVENTS, QOS_STATE

from . import conversions as conv
from .gait import GaitError
from .greedy.schedule import PlanMargins, default_margins
from .session import PlannerSession

__all__ = ['PlannerNode', 'main']


PARAMS = {
    'robot': Param('k5', 'robot description: YAML file or library name', read_only=True),
    'mode': Param('greedy', "planning mode: 'greedy' (centre of mass, sec. 2.6) or 'gait' "
                  "(primitives + A*, sec. 2.7)", choices=('greedy', 'gait'), read_only=True),
    'objective': Param('2.29', "greedy objective: '2.28' (length change) or '2.29' "
                       "(nominal lengths)", read_only=True),
    'com_step': Param(0.01, 'greedy centre-of-mass step per tick [m]', (1e-6, 1.0), read_only=True),
    'period': Param(0.5, "planner tick [s] (gait, schedule 'fixed': time per knot interval)",
                    (1e-3, 100.0), read_only=True),
    'schedule': Param('retimed', "gait schedule timing: 'retimed' (each knot interval as short as "
                      "the actuator speed and acceleration limits allow, truss_planner.retime) or "
                      "'fixed' (period per interval)", choices=('retimed', 'fixed'),
                      read_only=True),
    'max_actuator_speed': Param(0.1, 'retimed schedule: roller speed along the tube / member '
                                'length rate limit [m/s]', (1e-4, 10.0), read_only=True),
    'max_vertex_speed': Param(0.3, 'retimed schedule: vertex speed limit outside tips [m/s]',
                              (1e-4, 10.0), read_only=True),
    'max_accel': Param(0.5, 'retimed schedule: actuator acceleration limit [m/s^2]',
                       (1e-4, 100.0), read_only=True),
    'speed_margin': Param(0.9, 'retimed schedule: fraction of the speed and acceleration limits '
                          'used', (0.05, 1.0), read_only=True),
    'tip_approach_knots': Param(0, 'retimed schedule: knot intervals before each tip run at '
                                'tip_approach_factor of the speed limits (0: none)', (0, 1000),
                                read_only=True),
    'tip_approach_factor': Param(1.0, 'retimed schedule: speed fraction of the tip approach',
                                 (0.01, 1.0), read_only=True),
    'greedy_output': Param('schedule', "greedy mode: 'schedule' (horizons of greedy steps sent "
                           "as gait schedules the agents track) or 'com_velocity' (one "
                           "centre-of-mass velocity task per tick, sec. 4.5)",
                           choices=('schedule', 'com_velocity'), read_only=True),
    'horizon': Param(60, 'greedy schedules: largest number of greedy steps per schedule '
                     '(a schedule also ends after its first roll)', (1, 100000), read_only=True),
    'margin_length': Param(-1.0, 'greedy mode: plan this far inside the length limits [m] '
                           '(< 0: by robot kind, truss_planner.greedy.schedule.default_margins, '
                           'the agents\' barrier buffers plus a little)', (-1.0, 10.0),
                           read_only=True),
    'margin_collision': Param(-1.0, 'greedy mode: plan this far outside the collision distance '
                              '[m] (< 0: by robot kind)', (-1.0, 10.0), read_only=True),
    'margin_angle': Param(-1.0, 'greedy mode: plan this far above the minimum angle [deg] '
                          '(< 0: by robot kind)', (-1.0, 90.0), read_only=True),
    'margin_rigidity': Param(-1.0, 'greedy mode: plan this far above the minimum rigidity '
                             'index (< 0: by robot kind)', (-1.0, 1.0), read_only=True),
    'reach_tolerance': Param(0.02, 'greedy schedules: a schedule without a roll is done when '
                             'no vertex is farther than this from its last knot [m]',
                             (1e-6, 10.0), read_only=True),
    'schedule_timeout': Param(2.0, 'greedy schedules: replan from the measured state this long '
                              'after a schedule\'s planned end, once the measured shape has come '
                              'no closer to its last knot for as long [s]', (0.0, 3600.0),
                              read_only=True),
    'waypoints': Param(Parameter.Type.DOUBLE_ARRAY, 'goals queued at start: [x0, y0, x1, '
                       'y1, ...] [m] (default: none)', read_only=True),
    'bounds': Param([-10.0, -10.0, 10.0, 10.0], 'grid bounds [xmin, ymin, xmax, ymax] [m]',
                    read_only=True),
    'obstacles': Param(Parameter.Type.DOUBLE_ARRAY, 'obstacle boxes [xmin, ymin, xmax, '
                       'ymax, ...] [m] (default: none)', read_only=True),
    'gait': Param('', 'gait mode: gait file or name of a stored primitive '
                  '(share/truss_planner/config/gaits/)', read_only=True),
    'goal_tolerance': Param(1e-3, 'goal reached within this distance [m]', (0.0, 10.0),
                            read_only=True),
    'start_tolerance': Param(0.01, 'gait mode: largest vertex distance from the gait start '
                             'pose that needs no transition [m]', (0.0, 10.0), read_only=True),
    'state_wait': Param(2.0, 'gait mode: wait this long for a first truss/state before '
                        'assuming the start pose [s]', (0.0, 3600.0), read_only=True),
    'deviation_tolerance': Param(0.05, 'replan when the measured centre of mass deviates '
                                 'this much from the commanded one [m]', (1e-6, 10.0),
                                 read_only=True),
    'cpu_policy': Param('normal', "Linux scheduling policy of the process: 'normal', 'batch' or "
                        "'idle' (SCHED_IDLE on the executor thread, not the DDS threads: plan only "
                        'on CPU time the collective does not want, where both share a small '
                        'machine; truss_util.cpu_policy)',
                        read_only=True, choices=tuple(CPU_POLICIES)),
}


class PlannerNode(Node):
    """Planner node (see the module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__(topics.PLANNER_NODE, **kwargs)
        ns = self.get_namespace()          # fully qualified names, for the log and rejections
        self._fq_goal = topics.fq(topics.PLANNER_GOAL, ns)
        self._fq_state = topics.fq(topics.TRUSS_STATE, ns)
        self._fq_tips = topics.fq(topics.TIP_EVENTS, ns)
        p = self._declare()
        try:
            self.robot = load_robot(p['robot'])
        except RobotModelError as exc:
            raise ValueError(f'parameter robot: {exc}') from None
        bounds = list(p['bounds'])
        if len(bounds) != 4:
            raise ValueError(f'parameter bounds: expected [xmin, ymin, xmax, ymax], got {bounds}')
        obs = list(p['obstacles'] or [])
        if len(obs) % 4:
            raise ValueError(f'parameter obstacles: expected groups of 4 values, got {len(obs)}')
        gait = None
        if p['mode'] == 'gait':
            gait = self._load_gait(p['gait'])
        boxes = [obs[i:i + 4] for i in range(0, len(obs), 4)]
        timing = None
        if p['schedule'] == 'retimed':
            from .retime import SpeedLimits
            timing = SpeedLimits(v_max=p['max_actuator_speed'], v_vertex=p['max_vertex_speed'],
                                 a_max=p['max_accel'], margin=p['speed_margin'],
                                 approach_knots=p['tip_approach_knots'],
                                 approach_factor=p['tip_approach_factor'])
        self.session = PlannerSession(
            self.robot, p['mode'], bounds=bounds, obstacles=boxes,
            objective=p['objective'], com_step=p['com_step'], period=p['period'],
            goal_tol=p['goal_tolerance'], deviation_tol=p['deviation_tolerance'], gait=gait,
            timing=timing, greedy_output=p['greedy_output'], horizon=p['horizon'],
            margins=self._margins(p),
            reach_tol=p['reach_tolerance'], horizon_timeout=p['schedule_timeout'])
        self.seq = 0
        self.start_tolerance = float(p['start_tolerance'])
        self.state_wait = float(p['state_wait'])
        self.period = float(p['period'])
        self._aligned = p['mode'] != 'gait'
        self._wait_ticks = 0
        self._realign_ticks = 0
        self.transition = None                 # the last transition prepended to a gait plan
        self._pending_transition = None
        self.start_error = ''
        self.rejections: list[tuple[str, str]] = []
        self.refused: list[str] = []
        self._log_seen = 0
        self.pub_task = self.create_publisher(TaskCommand, topics.PLANNER_TASK, QOS_COMMAND)
        self.pub_gait = self.create_publisher(GaitSchedule, topics.PLANNER_GAIT, QOS_EVENTS)
        self.create_subscription(PointStamped, topics.PLANNER_GOAL, self._on_goal, QOS_COMMAND)
        self.create_subscription(TrussState, topics.TRUSS_STATE, self._on_state, QOS_STATE)
        self.create_subscription(TipEvent, topics.TIP_EVENTS, self._on_tip, QOS_EVENTS)
        for w in conv.waypoints_from_param(p['waypoints'] or []):
            self._add_goal(w, 'parameter waypoints')
        if p['mode'] == 'greedy':                # load the compiled kernels before the first tick
            self.session.greedy.step(self.robot.x0, self.robot.support,
                                     self.session.greedy.com(self.robot.x0))
        self._timer = self.create_timer(float(p['period']), self._tick)
        self.get_logger().info(f"planner for {self.robot.name}: mode {p['mode']}, period "
                               f"{p['period']} s, {len(self.session.goals)} goals queued")

    # -- parameters ---------------------------------------------------------------------------
    def _declare(self) -> dict:
        return declare_parameters(self, PARAMS)

    def _margins(self, p: dict) -> PlanMargins:
        """Planning margins: each ``margin_*`` parameter, or the robot kind's default where it
        is negative."""
        d = default_margins(self.robot)
        return PlanMargins(**{k: (p[f'margin_{k}'] if p[f'margin_{k}'] >= 0.0 else getattr(d, k))
                              for k in ('length', 'collision', 'angle', 'rigidity')})

    def _load_gait(self, name: str):
        from .gait import gait_dir, load_gait
        if not name:
            raise ValueError("parameter gait: mode 'gait' needs a gait file or name")
        path = Path(name)
        if not path.exists():
            path = gait_dir() / (name if name.endswith('.yaml') else f'{name}.yaml')
        try:
            return load_gait(path)
        except GaitError as exc:
            raise ValueError(f'parameter gait: {exc}') from None

    # -- callbacks ----------------------------------------------------------------------------
    def _add_goal(self, p, source: str) -> None:
        ok, why = self.session.add_goal(p)
        if ok:
            self.get_logger().info(f'goal ({p[0]:.3f}, {p[1]:.3f}) accepted ({source})')
        else:
            self.refused.append(why)
            self.get_logger().warning(f'goal refused ({source}): {why}')

    def _on_goal(self, msg: PointStamped) -> None:
        try:
            p = conv.goal_from_msg(msg, self._fq_goal)
        except ValueError as exc:
            self.rejections.append((self._fq_goal, str(exc)))
            self.get_logger().warning(f'rejected: {exc}')
            return
        self._add_goal(p, self._fq_goal)

    def _on_state(self, msg: TrussState) -> None:
        try:
            x, sup = conv.state_from_msg(msg, self.robot.n, self.robot.dim, self._fq_state)
            self.session.update_state(x, sup)
        except ValueError as exc:
            self.rejections.append((self._fq_state, str(exc)))
            self.get_logger().warning(f'rejected: {exc}', throttle_duration_sec=1.0)

    def _on_tip(self, msg: TipEvent) -> None:
        try:
            sup = conv.support_from_tip(msg, self.robot.n, self._fq_tips)
        except ValueError as exc:
            self.rejections.append((self._fq_tips, str(exc)))
            self.get_logger().warning(f'rejected: {exc}')
            return
        self.session.on_tip(sup)

    def _align_start(self, after_tip: bool = False) -> bool:
        """Gait mode, before the first plan (or after an unplanned tip, ``after_tip``): place the
        start pose on the measured feet and plan a transition into it when needed (sec. 2.7.1).
        Returns False while waiting for a state or when the goals were dropped."""
        from .gait import start_transition
        s = self.session
        if s.x is None:
            self._wait_ticks += 1
            if self._wait_ticks * self.period < self.state_wait:
                return False
            self._aligned = True
            self.get_logger().warning(f'no {self._fq_state} within {self.state_wait} s: '
                                      'assuming the robot is in the start pose of gait '
                                      f'{s.prim.name!r}')
            return True
        self._aligned = True
        s.needs_alignment = False
        try:
            state, tr, tri = start_transition(s.prim, self.robot, s.x, s.support, s.grid,
                                              tol=self.start_tolerance)
        except GaitError as exc:
            if 'no feasible transition' in str(exc):
                self._aligned = False                  # a new goal tries again from the then state
                self._drop_goals('gait start', str(exc))
                return False
            if after_tip:
                # a schedule from the old placement would not match the body's new feet: hold
                self._aligned = False
                self._drop_goals('gait replan', f'cannot re-place gait {s.prim.name!r} after the '
                                                f'tip: {exc}')
                return False
            # the gait does not fit these feet (other scale/triangle): plan in the gait's own frame
            self.get_logger().warning(f'gait start: {exc}; assuming the start pose of gait '
                                      f'{s.prim.name!r}')
            return True
        # solver trouble: never move blindly
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            self._aligned = False
            self._drop_goals('gait start', f'transition into the start pose failed: {exc}')
            return False
        s.grid_state = state
        s.current_tri = tri
        if tr is None:
            self.transition = None
            self.get_logger().info(f'gait start: in the start pose of {s.prim.name!r} on triangle '
                                   f'{tuple(tri)}')
        else:
            self.transition = self._pending_transition = tr
            self.get_logger().info(
                f"gait start: transition into the start pose ({tr.info['start_distance']:.3f} "
                f"m away): {tr.configurations.shape[0]} knots, cost {tr.cost:.4f}, "
                f"{tr.info['iterations']} it, "
                f"{tr.info['time_s']:.2f} s")
        return True

    def _drop_goals(self, stage: str, why: str) -> None:
        """Drop the queued goals, log ``why`` as an error and leave it for
        :meth:`_hold_on_start_error` to broadcast a hold."""
        self.start_error = why
        self.session.goals.clear()
        self.get_logger().error(f'{stage}: {why}; goals dropped')

    def _hold_on_start_error(self) -> None:
        """Broadcast a hold once for the error :meth:`_drop_goals` left (if any)."""
        if self.start_error:
            self.seq += 1
            self.pub_task.publish(conv.hold_msg(self.get_clock().now().to_msg(), self.seq))
            self.start_error = ''

    def _tick(self) -> None:
        s = self.session
        if s.mode == 'gait' and s.needs_alignment and s.plan is None and s.goals:
            # after an unplanned tip: re-place the gait on the state of the new support
            if s.x is not None and s.support is not None and \
                    tuple(sorted(s.support)) == s.tip_support:
                self._realign_ticks = 0
                if not self._align_start(after_tip=True):
                    self._hold_on_start_error()
                    return
            else:
                self._realign_ticks += 1
                if self._realign_ticks * self.period < self.state_wait:
                    return                      # wait for the state after the tip
                s.needs_alignment = False
                self.get_logger().warning(f'no {self._fq_state} on support {s.tip_support} within '
                                          f'{self.state_wait} s: replanning from the last '
                                          'placement')
        if not self._aligned and self.session.plan is None and self.session.goals:
            if not self._align_start():
                self._hold_on_start_error()
                return
        try:
            cmd = self.session.tick(now=self.get_clock().now().nanoseconds * 1e-9)
        except GaitError as exc:             # a move the gait cannot make here: hold, never die
            self._drop_goals('gait plan failed', str(exc))
            self._hold_on_start_error()
            return
        if not self.context.ok():
            return                           # shut down during a long plan: nothing to publish
        t_pub = self.get_clock().now()          # after planning, which can take long
        stamp = t_pub.to_msg()
        if cmd is not None:
            self.seq += 1
            if cmd.kind == 'com_velocity':
                self.pub_task.publish(conv.com_velocity_msg(stamp, self.seq, cmd.value,
                                                            cmd.duration))
            elif cmd.kind == 'hold':
                self.pub_task.publish(conv.hold_msg(stamp, self.seq))
                self.get_logger().info(f'hold: {cmd.reason}')
            elif cmd.kind == 'gait':
                plan = cmd.plan
                if self._pending_transition is not None:
                    from .gait import prepend_transition
                    plan = self.session.retimed(
                        prepend_transition(plan, self._pending_transition, self.period))
                    self._pending_transition = None
                self.last_plan = plan
                self.pub_gait.publish(conv.gait_schedule_msg(stamp, self.seq, plan))
                self.session.issued(t_pub.nanoseconds * 1e-9)
        for line in self.session.log[self._log_seen:]:
            self.get_logger().info(line)
        self._log_seen = len(self.session.log)


def main(args=None) -> None:
    """Entry point of the ``planner_node`` executable."""
    run_node(PlannerNode, 'truss_planner', args)


if __name__ == '__main__':
    main()
