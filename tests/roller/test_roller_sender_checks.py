"""admm_node.sender_faults.MessageCheck passes every message correct roller modules send (real
in-process cycles of the octahedron's twelve modules), so the checks never hold a healthy
collective."""
import numpy as np

from admm_node.rounds import ABORT_ITERATION, PHASE_CONTROL, PHASE_ESTIMATION, PHASE_VERDICT
from admm_node.sender_faults import MessageCheck


def test_every_message_of_correct_cycles_passes():
    """Each message the twelve modules of the octahedron send in real in-process cycles (random
    delivery order, noisy measurements, a teleop command) passes the check."""
    from roller_node.agent import AgentSettings, ModuleAgent
    from roller_node.control_problem import VertexCommand
    from roller_node.cycle import CycleMachine
    from roller_testkit import exact_measurement
    from truss_kinematics.model import load_robot
    robot = load_robot('octahedron')
    ms = [CycleMachine(ModuleAgent(robot, i, AgentSettings()), verdict_rounds=3)
          for i in range(robot.n_modules)]
    check = MessageCheck(ms[0].agent.nv, robot.n_modules,
                         lengths=ms[0].agent.message_lengths(ms[0].agent.nv))
    rng = np.random.default_rng(3)
    seen = {PHASE_ESTIMATION: 0, PHASE_CONTROL: 0, PHASE_VERDICT: 0}
    bad = []
    for cycle in range(3):
        queue = []
        for i in range(robot.n_modules):
            meas = exact_measurement(robot, i, robot.x0, noise=0.01, rng=rng)
            cmds = (VertexCommand('teleop', 3, np.array([0.05, 0.0, 0.0])),) if i == 3 \
                else ()
            out, _ = ms[i].start(cycle, meas, 0.0, cmds)
            queue += [(i, o) for o in out]
        while queue:
            i, o = queue.pop(int(rng.integers(len(queue))))
            if o.iteration != ABORT_ITERATION:
                seen[o.phase] += 1
            why = check.check(o.cycle, o.phase, o.iteration, o.x, c_clock=cycle)
            if why:
                bad.append((i, o.cycle, o.phase, o.iteration, why))
            for j in robot.module_neighbours(i):
                out, _ = ms[j].receive(i, o.cycle, o.phase, o.iteration, o.x, 0.0)
                queue += [(j, oo) for oo in out]
    assert bad == []
    assert min(seen.values()) > 0, seen
