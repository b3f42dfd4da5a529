"""truss_util.discovery: the localhost profile for more participants than rmw's LOCALHOST range
(32 participant ids) reaches, checked as XML and with real processes: more DDS participants than
that on this host, every one of which discovers every other."""
import os
import subprocess
import sys
import textwrap
import time
import xml.etree.ElementTree as ET

import pytest

from truss_util.data import fastdds_profile
from truss_util.discovery import (LOCALHOST_PEERS, localhost_env, localhost_profile,
                                  needs_wider_range)

NS = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def test_profile_keeps_the_writer_settings_and_widens_the_peer_range(tmp_path):
    out = localhost_profile(fastdds_profile(), tmp_path / 'p.xml', 80)
    root = ET.parse(out).getroot()                        # well-formed XML
    udp = [d for d in root.iterfind('f:transport_descriptors/f:transport_descriptor', NS)
           if d.findtext('f:type', namespaces=NS) == 'UDPv4']
    assert [d.findtext('f:maxInitialPeersRange', namespaces=NS) for d in udp] == ['80']
    part = root.find('f:participant', NS)
    assert part.get('is_default_profile') == 'true'
    rtps = part.find('f:rtps', NS)
    assert rtps.findtext('f:useBuiltinTransports', namespaces=NS) == 'false'
    assert rtps.find('f:builtin/f:initialPeersList/f:locator/f:udpv4/f:address',
                     NS).text == '127.0.0.1'
    assert rtps.find('f:builtin/f:metatrafficMulticastLocatorList', NS) is None
    # the stack's writer settings are still there
    assert root.find('f:data_writer', NS).get('is_default_profile') == 'true'
    with pytest.raises(ValueError, match='already has a participant profile'):
        localhost_profile(out, tmp_path / 'q.xml', 80)
    with pytest.raises(ValueError, match=r'peers must be in 1\.\.120'):
        localhost_profile(fastdds_profile(), tmp_path / 'q.xml', 121)
    bad = tmp_path / 'bad.xml'
    bad.write_text('<dds/>')
    with pytest.raises(ValueError, match='no </profiles> element'):
        localhost_profile(bad, tmp_path / 'q.xml', 64)


def test_only_a_localhost_collective_beyond_the_range_needs_it(tmp_path):
    assert needs_wider_range({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}, LOCALHOST_PEERS + 1)
    assert not needs_wider_range({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}, LOCALHOST_PEERS)
    assert not needs_wider_range({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}, 100)
    assert needs_wider_range({'ROS_LOCALHOST_ONLY': '1'}, 100)
    env = localhost_env({'ROS_LOCALHOST_ONLY': '1', 'FASTDDS_DEFAULT_PROFILES_FILE': 'x',
                         'ROS_DOMAIN_ID': '9'}, tmp_path / 'p.xml')
    assert env == {'ROS_DOMAIN_ID': '9', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SYSTEM_DEFAULT',
                   'FASTRTPS_DEFAULT_PROFILES_FILE': str(tmp_path / 'p.xml')}


CHILD = textwrap.dedent('''
    import pathlib, sys, time
    import rclpy
    from rclpy.node import Node
    i, n, t_max, folder = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
    rclpy.init()
    node = Node(f'peer_{i}')
    t0 = time.monotonic()
    seen = 0
    while time.monotonic() - t0 < t_max:
        rclpy.spin_once(node, timeout_sec=0.2)
        seen = len({m for m in node.get_node_names() if m.startswith('peer_')})
        if seen >= n:
            break
    pathlib.Path(folder, f'seen_{i}').write_text(str(seen))
    stop = pathlib.Path(folder, 'stop')
    while not stop.exists() and time.monotonic() - t0 < 3 * t_max:
        rclpy.spin_once(node, timeout_sec=0.2)       # stay in the graph for the others
    node.destroy_node()
    rclpy.try_shutdown()
''')


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.skipif(os.environ.get('TRUSSBOT_TEST_MANY_PROCESSES') != '1',
                    reason='40 processes at once: run alone with TRUSSBOT_TEST_MANY_PROCESSES=1 '
                    '(inside the whole suite on 2 cores some of them block for minutes in Fast DDS '
                    'while creating their node)')
def test_more_processes_than_the_localhost_range_all_discover_each_other(tmp_path):
    """40 processes (participant ids up to 39 and more): with the profile every process sees
    all 40 nodes."""
    pytest.importorskip('rclpy')
    from conftest import child_env
    n = LOCALHOST_PEERS + 8
    profile = localhost_profile(fastdds_profile(), tmp_path / 'fastdds_localhost.xml', 2 * n)
    env = localhost_env(child_env(), profile)
    script = tmp_path / 'peer.py'
    script.write_text(CHILD)
    # every process stays in the graph until all have reported: one that starts late (a loaded
    # machine) must not meet the others' teardown
    procs = [subprocess.Popen([sys.executable, str(script), str(i), str(n), '90', str(tmp_path)],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for i in range(n)]
    try:
        t0 = time.monotonic()
        while (len(list(tmp_path.glob('seen_*'))) < n and time.monotonic() - t0 < 240
               and all(p.poll() is None for p in procs)):
            time.sleep(0.2)
    finally:
        (tmp_path / 'stop').touch()
        outs = [p.communicate(timeout=120)[0] for p in procs]
    seen = []
    for i, o in enumerate(outs):
        f = tmp_path / f'seen_{i}'
        assert f.exists(), o[-800:]
        seen.append(int(f.read_text()))
    print(f'{n} processes: each saw {min(seen)}-{max(seen)} of {n} nodes')
    assert seen == [n] * n
    assert os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == 'LOCALHOST'   # the suite's own
