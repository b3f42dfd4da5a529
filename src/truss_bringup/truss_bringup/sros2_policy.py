"""SROS2 access-control policy of an isoperimetric collective, from its robot file (pure: no
rclpy).

DDS Security (``docs/security.md``) authenticates every participant and grants it, per topic,
the right to publish or subscribe. ``ros2 security create_permission <keystore> <enclave>
<policy.xml>`` turns an SROS2 *policy* (``<policy version="0.2.0">``, one ``<enclave>`` per
process with a ``<profile ns=... node=...>`` per node) into the signed ``permissions.xml`` of
that enclave. :func:`collective_policy` writes the policy of the whole collective so that every
process may publish only on its own topics and subscribe only to what it reads:

==================  ======================================  ====================================
enclave             publishes                               subscribes
==================  ======================================  ====================================
``truss_sim``       ``/clock``, ``truss/*``, every          every ``module_<i>/motor_cmd``
                    ``module_<i>/measurement``
``module_<i>``      ``module_<i>/admm``, ``/status``,       ``module_<i>/measurement``,
                    ``/motor_cmd`` (active modules only)    ``/cmd_vel``, ``module_<j>/admm`` of
                                                            each physical neighbour ``j``,
                                                            ``planner/task``, ``planner/gait``,
                                                            ``/clock``
``truss_planner``   ``planner/task``, ``planner/gait``      ``truss/state``, ``truss/tip_events``,
                                                            ``planner/goal``, ``/clock``
``teleop``          every ``module_<i>/cmd_vel``            --
``recorder``        --                                      every topic above
==================  ======================================  ====================================

Every node also gets what any rclpy node uses: ``/rosout`` and ``/parameter_events`` (publish),
``/parameter_events`` (subscribe) and its own parameter services (``~/get_parameters`` ...);
the simulator also answers its reset service.
Topic names are absolute (the collective at ``namespace``); enclaves are
``<enclave_root>/<process>``.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterable

from truss_util import topics

__all__ = ['collective_policy', 'policy_xml', 'enclave_grants', 'PARAMETER_SERVICES',
           'POLICY_VERSION']

POLICY_VERSION = '0.2.0'
PARAMETER_SERVICES = ('~/describe_parameters', '~/get_parameter_types', '~/get_parameters',
                      '~/list_parameters', '~/set_parameters', '~/set_parameters_atomically',
                      '~/get_type_description')
_SIM_SERVICES = ('~/reset',)           # topics.SIM_RESET: the simulator's reset (std_srvs/Trigger)
_COMMON_PUBLISH = ('/rosout', '/parameter_events')
_COMMON_SUBSCRIBE = ('/parameter_events',)


def _fq(name: str, namespace: str) -> str:
    return name if name.startswith('/') else topics.fq(name, namespace)


def enclave_grants(robot, namespace: str = '/') -> dict:
    """``{process: (node namespace, node name, publish topics, subscribe topics)}`` of the
    collective of ``robot`` (an isoperimetric :class:`truss_kinematics.model.Robot`) at
    ``namespace``; topic tuples sorted, absolute."""
    if not robot.is_isoperimetric:
        raise ValueError(f'{robot.name}: the policy covers isoperimetric collectives (roller '
                         'modules)')
    ns = namespace if namespace.startswith('/') else '/' + namespace
    mods = range(robot.n_modules)

    def mt(i: int, name: str) -> str:
        return _fq(topics.module_topic(i, name), ns)

    def agent_ns(i: int) -> str:
        return topics.fq(topics.module_name(i), ns)
    sim_pub = [topics.CLOCK] + [_fq(t, ns) for t in (topics.TRUSS_STATE, topics.JOINT_STATES,
                                                     topics.MARKERS, topics.TIP_EVENTS)]
    sim_pub += [mt(i, 'measurement') for i in mods]
    sim_sub = [mt(i, 'motor_cmd') for i in mods]
    out = {topics.SIM_NODE: (ns, topics.SIM_NODE, sim_pub, sim_sub)}
    planner = [_fq(topics.PLANNER_TASK, ns), _fq(topics.PLANNER_GAIT, ns)]
    for i in mods:
        pub = [mt(i, 'admm'), mt(i, 'status')]
        if not robot.modules[i].passive:
            pub.append(mt(i, 'motor_cmd'))
        sub = [mt(i, 'measurement'), mt(i, 'cmd_vel'), topics.CLOCK, *planner]
        sub += [mt(j, 'admm') for j in robot.module_neighbours(i)]
        out[topics.module_name(i)] = (agent_ns(i), topics.ROLLER_NODE, pub, sub)
    out[topics.PLANNER_NODE] = (ns, topics.PLANNER_NODE, planner,
                                [_fq(topics.TRUSS_STATE, ns), _fq(topics.TIP_EVENTS, ns),
                                 _fq(topics.PLANNER_GOAL, ns), topics.CLOCK])
    out['teleop'] = (ns, 'teleop_keyboard', [mt(i, 'cmd_vel') for i in mods], [])
    every = sorted({t for v in out.values() for t in v[2]})
    out['recorder'] = (ns, 'recorder', [], every)
    return {k: (v[0], v[1], tuple(sorted(set(v[2]))), tuple(sorted(set(v[3]))))
            for k, v in out.items()}


def _topics(parent: ET.Element, mode: str, names: Iterable[str]) -> None:
    names = list(names)
    if names:
        el = ET.SubElement(parent, 'topics', {mode: 'ALLOW'})
        for t in names:
            ET.SubElement(el, 'topic').text = t


def policy_xml(grants: dict, enclave_root: str = '/trussbot') -> str:
    """The SROS2 policy document of ``grants`` (:func:`enclave_grants`)."""
    root = ET.Element('policy', {'version': POLICY_VERSION})
    enclaves = ET.SubElement(root, 'enclaves')
    base = '/' + enclave_root.strip('/')
    for process, (ns, node, pub, sub) in grants.items():
        enc = ET.SubElement(enclaves, 'enclave', {'path': f'{base}/{process}'})
        profiles = ET.SubElement(enc, 'profiles')
        prof = ET.SubElement(profiles, 'profile', {'ns': ns, 'node': node})
        _topics(prof, 'publish', sorted(set(pub) | set(_COMMON_PUBLISH)))
        _topics(prof, 'subscribe', sorted(set(sub) | set(_COMMON_SUBSCRIBE)))
        srv = ET.SubElement(prof, 'services', {'reply': 'ALLOW'})
        for s in PARAMETER_SERVICES + (_SIM_SERVICES if node == topics.SIM_NODE else ()):
            ET.SubElement(srv, 'service').text = s
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding='unicode') \
        + '\n'


def collective_policy(robot, namespace: str = '/', enclave_root: str = '/trussbot') -> str:
    """The SROS2 policy of the collective of ``robot`` (see the module docstring)."""
    return policy_xml(enclave_grants(robot, namespace), enclave_root)


def main(argv=None) -> int:
    """``python -m truss_bringup.sros2_policy --robot octahedron [--namespace /] [--out FILE]``:
    write the policy (stdout without ``--out``)."""
    import argparse
    import sys

    from truss_kinematics.model import RobotModelError, load_robot
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--robot', default='octahedron', help='robot file or library name')
    ap.add_argument('--namespace', default='/', help='namespace of the collective')
    ap.add_argument('--enclave-root', default='/trussbot', help='parent of every enclave path')
    ap.add_argument('--out', help='write the policy here (default: stdout)')
    a = ap.parse_args(argv)
    try:
        robot = load_robot(a.robot)
        text = collective_policy(robot, a.namespace, a.enclave_root)
    except (RobotModelError, ValueError) as exc:
        print(f'sros2_policy: {exc}', file=sys.stderr)
        return 2
    if a.out:
        with open(a.out, 'w') as f:
            f.write(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
