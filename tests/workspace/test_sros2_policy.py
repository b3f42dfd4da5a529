"""truss_bringup.sros2_policy: the SROS2 policy of a collective is well-formed XML and grants every
process exactly its own topics (pure; the signed permissions need a full ROS 2 install with
sros2, see docs/security.md)."""
import xml.etree.ElementTree as ET

import pytest

from truss_bringup.sros2_policy import (POLICY_VERSION, collective_policy, enclave_grants, main)
from truss_kinematics.model import load_robot

COMMON = {'/rosout', '/parameter_events'}


def _parse(text):
    root = ET.fromstring(text)
    assert root.tag == 'policy' and root.get('version') == POLICY_VERSION
    out = {}
    for enc in root.find('enclaves'):
        prof = enc.find('profiles/profile')
        pub = {t.text for el in prof.findall("topics[@publish='ALLOW']") for t in el}
        sub = {t.text for el in prof.findall("topics[@subscribe='ALLOW']") for t in el}
        srv = {s.text for el in prof.findall("services[@reply='ALLOW']") for s in el}
        out[enc.get('path')] = (prof.get('ns'), prof.get('node'), pub, sub, srv)
    return out


@pytest.mark.parametrize('robot_name', ['octahedron', 'single_tube_2d'])
def test_each_module_publishes_only_its_own_topics(robot_name):
    robot = load_robot(robot_name)
    pol = _parse(collective_policy(robot))
    assert len(pol) == robot.n_modules + 4          # sim, planner, teleop, recorder
    for i in range(robot.n_modules):
        ns, node, pub, sub, srv = pol[f'/trussbot/module_{i}']
        assert (ns, node) == (f'/module_{i}', 'roller_node')
        own = {f'/module_{i}/admm', f'/module_{i}/status'}
        if not robot.modules[i].passive:
            own.add(f'/module_{i}/motor_cmd')
        assert pub - COMMON == own
        admm_in = {t for t in sub if t.endswith('/admm')}
        assert admm_in == {f'/module_{j}/admm' for j in robot.module_neighbours(i)}
        assert f'/module_{i}/admm' not in sub
        assert sub - admm_in - COMMON == {f'/module_{i}/measurement', f'/module_{i}/cmd_vel',
                                          '/planner/task', '/planner/gait', '/clock'}
        assert '~/get_parameters' in srv


def test_every_topic_read_has_exactly_one_writer_enclave():
    """Closure: whatever an enclave subscribes to is published by exactly one enclave, apart from
    the planner's goal (an operator's input), the motor commands of passive modules (the
    simulator subscribes to every module's, a passive module never publishes) and the nodes'
    common topics; ADMM links are symmetric (i reads j's topic iff j reads i's)."""
    robot = load_robot('octahedron')
    pol = _parse(collective_policy(robot))
    writers = {}
    for path, (_, _, pub, _, _) in pol.items():
        for t in pub - COMMON:
            writers.setdefault(t, []).append(path)
    assert all(len(w) == 1 for w in writers.values()), writers
    passive = {f'/module_{m.id}/motor_cmd' for m in robot.modules if m.passive}
    assert passive
    for path, (_, _, _, sub, _) in pol.items():
        for t in sub - COMMON - {'/planner/goal'} - passive:
            assert t in writers, (path, t)
    reads = {(p, t) for p, v in pol.items() for t in v[3]
             if t.endswith('/admm') and p.startswith('/trussbot/module_')}
    for p, t in reads:
        i = p.rsplit('_', 1)[1]
        j = t.split('/')[1].split('_')[1]
        assert (f'/trussbot/module_{j}', f'/module_{i}/admm') in reads
    # the recorder reads everything anyone writes and writes nothing but the common topics
    assert pol['/trussbot/recorder'][3] - COMMON == set(writers)
    assert pol['/trussbot/recorder'][2] == COMMON


def test_namespace_and_enclave_root():
    robot = load_robot('octahedron')
    g = enclave_grants(robot, '/lab')
    assert g['module_3'][:2] == ('/lab/module_3', 'roller_node')
    assert '/lab/module_3/admm' in g['module_3'][2] and '/clock' in g['module_3'][3]
    pol = _parse(collective_policy(robot, '/lab', enclave_root='site/a'))
    assert '/site/a/module_3' in pol and '/site/a/truss_sim' in pol


def test_bad_input_rejected(tmp_path, capsys):
    with pytest.raises(ValueError, match='isoperimetric collectives'):
        enclave_grants(load_robot('octahedron_lar'))
    assert main(['--robot', 'no_such_robot']) == 2
    assert 'sros2_policy:' in capsys.readouterr().err
    out = tmp_path / 'policy.xml'
    assert main(['--robot', 'octahedron', '--out', str(out)]) == 0
    assert _parse(out.read_text())


@pytest.mark.ros
def test_enforced_security_never_runs_unsecured(tmp_path):
    """ROS_SECURITY_ENABLE=true with ROS_SECURITY_STRATEGY=Enforce: a node either gets DDS
    Security or is not created at all. The PyPI wheels' Fast DDS has no security plugins, so
    node creation fails with its message (skipped on an install whose Fast DDS has them)."""
    import subprocess
    import sys

    from conftest import child_env
    keystore = tmp_path / 'keystore'
    enclave = keystore / 'enclaves'          # the root enclave '/': the files rcl looks for
    enclave.mkdir(parents=True)
    for f in ('identity_ca.cert.pem', 'cert.pem', 'key.pem', 'permissions_ca.cert.pem',
              'governance.p7s', 'permissions.p7s'):
        (enclave / f).write_text('')
    code = ('import rclpy\nfrom rclpy.node import Node\nrclpy.init()\nNode("probe")\n'
            'print("NODE CREATED")\n')
    env = child_env(ROS_SECURITY_ENABLE='true', ROS_SECURITY_STRATEGY='Enforce',
                    ROS_SECURITY_KEYSTORE=str(keystore))
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, env=env,
                       timeout=60)
    out = r.stdout + r.stderr
    if "doesn't have the security libraries" not in out:
        pytest.skip('this Fast DDS has its security plugins (empty certificates must then be '
                    'rejected by the plugins themselves)')
    assert r.returncode != 0 and 'NODE CREATED' not in out
