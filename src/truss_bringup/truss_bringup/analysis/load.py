"""Read a run's bag into arrays (:class:`RunData`): the only module of the analysis that opens
the bag. Topic names are those of a collective at the root namespace (``/truss/state``, ...)."""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from truss_bringup.bag import BagError, bag_topics, read_messages
from truss_util import topics
from truss_util.stamps import to_sec

__all__ = ['RunData', 'load_run', 'ABORT_ITERATION']

ABORT_ITERATION = 2 ** 32 - 1          # AdmmExchange.iteration of an abort marker (roller_node)
PHASE_VERDICT = 2                      # AdmmExchange.phase of the verdict rounds (admm_node.rounds)
_AGENT_RE = re.compile(r'^/(module|vertex)_(\d+)/(status|admm|motor_cmd|actuator_cmd)$')
_TRUSS_STATE = topics.fq(topics.TRUSS_STATE)
_TIP_EVENTS = topics.fq(topics.TIP_EVENTS)
_JOINT_STATES = topics.fq(topics.JOINT_STATES)
_PLANNER_GAIT = topics.fq(topics.PLANNER_GAIT)
_PLANNER_GOAL = topics.fq(topics.PLANNER_GOAL)
_PLANNER_TASK = topics.fq(topics.PLANNER_TASK)


@dataclass
class RunData:
    """Arrays extracted from one bag (times in seconds of the message stamps)."""

    bag: Path
    topics: dict[str, tuple[str, int]]
    robot_name: str = ''
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))          # (T,)
    x: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3)))  # (T, n, dim)
    com: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))   # (T, 3)
    support: list = field(default_factory=list)                          # T tuples
    tube_lengths: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    edge_lengths: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    edges: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=int))
    tip_count: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    steps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))   # sim step counter
    tips: list = field(default_factory=list)          # dicts: t, old, new, pivot, angle
    status: list = field(default_factory=list)        # dicts: agent, t, cycle, state, reason, ...
    admm: list = field(default_factory=list)          # tuples: agent, cycle, phase, iteration, r_p
    admm_final: dict = field(default_factory=dict)    # (phase, cycle) -> agent -> (iteration, x)
    admm_x: dict = field(default_factory=dict)        # (phase, cycle, iteration) -> agent -> x
    admm_aborts: int = 0                              # abort markers (iteration = 2^32 - 1)
    admm_flooding: int = 0                            # flooding agreement messages (not iterates)
    joint_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    joint_names: list = field(default_factory=list)
    joint_pos: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    motor: dict = field(default_factory=dict)         # agent -> list of (t, velocity, hold, reason)
    gaits: list = field(default_factory=list)         # dicts: name, t0, configurations (K,n,dim)
    goal: np.ndarray | None = None
    task_kinds: list = field(default_factory=list)


def load_run(run: str | Path) -> RunData:
    """Read everything the analysis needs from a bag (bag dir, or a run folder holding ``bag/``)."""
    run = Path(run)
    bag = run / 'bag' if (run / 'bag' / 'metadata.yaml').is_file() else run
    info = bag_topics(bag)
    data = RunData(bag=bag, topics={k: (v.msgtype, v.count) for k, v in sorted(info.items())})
    t, xs, coms, sup, tubes, lens, tipc, steps = [], [], [], [], [], [], [], []
    jt, jpos = [], []
    admm = []          # (agent, (phase, cycle), iteration, primal, x) of the ADMM-phase messages
    wanted = [tp for tp in info if tp in (_TRUSS_STATE, _TIP_EVENTS,
                                          _JOINT_STATES, _PLANNER_GAIT,
                                          _PLANNER_GOAL, _PLANNER_TASK)
              or _AGENT_RE.match(tp)]
    for bm in read_messages(bag, wanted):
        m, tp = bm.msg, bm.topic
        if tp == _TRUSS_STATE:
            dim = int(m.dim)
            pos = np.asarray(m.positions, dtype=float).reshape(-1, dim)
            if xs and pos.shape != xs[-1].shape:
                raise BagError(f'{bag}: {tp}: vertex count changed within the run')
            t.append(to_sec(m.header))
            xs.append(pos)
            c = m.center_of_mass
            coms.append([c.x, c.y, c.z])
            sup.append(tuple(int(v) for v in m.support))
            tubes.append(np.asarray(m.tube_lengths, dtype=float))
            lens.append(np.asarray(m.edge_lengths, dtype=float))
            tipc.append(int(m.tip_count))
            steps.append(int(m.step))
            if not data.robot_name:
                data.robot_name = str(m.robot)
                data.edges = np.asarray(m.edges, dtype=int).reshape(-1, 2)
        elif tp == _TIP_EVENTS:
            c = m.center_of_mass
            data.tips.append({'t': to_sec(m.header), 'old_support': [int(v) for v in m.old_support],
                              'new_support': [int(v) for v in m.new_support],
                              'pivot': [int(v) for v in m.pivot], 'angle': float(m.angle),
                              'center_of_mass': [c.x, c.y, c.z]})
        elif tp == _JOINT_STATES:
            if not data.joint_names:
                data.joint_names = list(m.name)
            if len(m.position) == len(data.joint_names):
                jt.append(to_sec(m.header))
                jpos.append(np.asarray(m.position, dtype=float))
        elif tp == _PLANNER_GAIT:
            k, n, dim = int(m.n_knots), int(m.n_vertices), int(m.dim)
            conf = np.asarray(m.configurations, dtype=float)
            if conf.size == k * n * dim and k > 0:
                data.gaits.append({'name': str(m.name), 't0': to_sec(m.header),
                                   'sequence': int(m.sequence),
                                   'configurations': conf.reshape(k, n, dim),
                                   'times': np.asarray(m.times, dtype=float),
                                   'support': np.asarray(m.support, dtype=int)})
        elif tp == _PLANNER_GOAL:
            data.goal = np.array([m.point.x, m.point.y, m.point.z])
        elif tp == _PLANNER_TASK:
            data.task_kinds.append(int(m.kind))
        else:
            agent_kind, idx, leaf = _AGENT_RE.match(tp).groups()
            agent = f'{agent_kind}_{idx}'
            if leaf == 'status':
                data.status.append({'agent': agent, 't': to_sec(m.header), 'cycle': int(m.cycle),
                                    'state': int(m.state), 'reason': str(m.reason),
                                    'disagreement': float(m.disagreement),
                                    'primal_residual': float(m.primal_residual),
                                    'estimation_iterations': int(m.estimation_iterations),
                                    'control_iterations': int(m.control_iterations),
                                    'cycle_time': float(m.cycle_time),
                                    'admm_disagreement': float(
                                        getattr(m, 'admm_disagreement', -1.0)),
                                    'estimation_disagreement': float(
                                        getattr(m, 'estimation_disagreement', -1.0)),
                                    'scale': float(getattr(m, 'scale', -1.0))})
            elif leaf == 'admm':
                key, it = (int(m.phase), int(m.cycle)), int(m.iteration)
                if it >= ABORT_ITERATION:       # abort marker of a cycle, no iterate
                    data.admm_aborts += 1
                    continue
                if key[0] == PHASE_VERDICT:     # [ok, scale, sync...]: not an iterate
                    continue
                admm.append((agent, key, it, float(m.primal_residual),
                             np.asarray(m.x, dtype=float)))
            else:
                data.motor.setdefault(agent, []).append(
                    (to_sec(m.header), float(m.velocity), bool(m.hold), str(m.reason)))
    # only an agent's own copy has the shortest length: longer vectors are the frontier copies
    # of flooding agreement rounds (admm_node.flooding), not iterates
    nv = min((len(r[4]) for r in admm), default=0)
    for agent, key, it, primal, x in admm:
        if len(x) != nv:
            data.admm_flooding += 1
            continue
        data.admm.append((agent, key[1], key[0], it, primal))
        data.admm_x.setdefault((key[0], key[1], it), {})[agent] = x.astype(np.float32)
        per = data.admm_final.setdefault(key, {})
        if agent not in per or per[agent][0] <= it:
            per[agent] = (it, x)
    if xs:
        order = np.argsort(np.asarray(t), kind='stable')
        data.t = np.asarray(t)[order]
        data.x = np.stack(xs)[order]
        data.com = np.asarray(coms, dtype=float)[order]
        data.support = [sup[i] for i in order]
        data.tip_count = np.asarray(tipc)[order]
        data.steps = np.asarray(steps)[order]
        if all(len(v) == len(tubes[0]) for v in tubes):
            data.tube_lengths = np.stack(tubes)[order]
        if all(len(v) == len(lens[0]) for v in lens):
            data.edge_lengths = np.stack(lens)[order]
    if jt:
        data.joint_t = np.asarray(jt)
        data.joint_pos = np.stack(jpos)
    return data
