"""Localhost discovery for more DDS participants than rmw_fastrtps's LOCALHOST range reaches (pure).

With ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` rmw_fastrtps (Jazzy) turns multicast off, adds
``127.0.0.1`` as the one initial peer and a UDPv4 transport with ``maxInitialPeersRange = 32``:
a participant announces itself to the discovery ports of participant ids 0-31 on this host only
(RTPS sec. 9.6.1.1: port ``7400 + 250 domain + 10 + 2 id``). Two participants whose ids are both
32 or more never send each other a first announcement, so in a collective of more processes than
that some pairs never match (measured here: 4 of 36 module processes never saw all their
neighbours; 44 of 73 nodes of the 72-module robot never appeared in the graph).

:func:`localhost_profile` writes a Fast DDS profile that does what the LOCALHOST range does (no
multicast, shared memory and UDPv4, ``127.0.0.1`` as initial peer) with a wider ``peers`` range,
on top of the stack's writer settings (``fastdds_admm.xml``); the processes that use it run with
``ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT`` so that rmw takes the profile as it is
(:func:`localhost_env`). Every participant that probes the wider range also reaches those that
probe only 0-31 (a participant answers whoever announced itself to it), so tools started with
the plain LOCALHOST range (``ros2 topic echo``, a test's observer) still see the whole graph.

Notation
--------
peers    participant ids (0 .. peers-1) a participant announces itself to on this host
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

__all__ = ['LOCALHOST_PEERS', 'needs_wider_range', 'localhost_profile', 'localhost_env']

#: rmw_fastrtps's maxInitialPeersRange in the LOCALHOST discovery range (rmw_fastrtps_shared_cpp,
#: participant.cpp): the participant ids of one host that reach each other
LOCALHOST_PEERS = 32

_PARTICIPANT = """  <transport_descriptors>
    <transport_descriptor>
      <transport_id>trussbot_shm</transport_id>
      <type>SHM</type>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>trussbot_udp_localhost</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>{peers}</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="trussbot_localhost_{peers}" is_default_profile="true">
    <rtps>
      <useBuiltinTransports>false</useBuiltinTransports>
      <userTransports>
        <transport_id>trussbot_shm</transport_id>
        <transport_id>trussbot_udp_localhost</transport_id>
      </userTransports>
      <builtin>
        <metatrafficUnicastLocatorList>
          <locator>
            <udpv4/>
          </locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator>
            <udpv4>
              <address>127.0.0.1</address>
            </udpv4>
          </locator>
        </initialPeersList>
      </builtin>
    </rtps>
  </participant>
"""


def needs_wider_range(env: Mapping[str, str], participants: int) -> bool:
    """True when ``env`` asks for the LOCALHOST range (``ROS_AUTOMATIC_DISCOVERY_RANGE``, or
    the older ``ROS_LOCALHOST_ONLY=1``) and ``participants`` processes would not all fit in
    :data:`LOCALHOST_PEERS`."""
    localhost = (env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '') == 'LOCALHOST'
                 or env.get('ROS_LOCALHOST_ONLY', '') == '1')
    return localhost and int(participants) > LOCALHOST_PEERS


def localhost_profile(base: Path, out: Path, peers: int) -> Path:
    """Write ``base`` (a Fast DDS profile file without a participant profile) with the localhost
    participant profile of the module docstring added, announcing to ``peers`` ids; returns
    ``out``.

    Raises
    ------
    ValueError
        ``peers`` not in 1..120 (RTPS gives a host 120 participant ids per domain: ports
        ``7410 + 2 id`` below the next domain's), or ``base`` has no ``</profiles>`` or already a
        ``<participant`` profile.
    """
    peers = int(peers)
    if not 1 <= peers <= 120:
        raise ValueError(f'peers must be in 1..120 (participant ids of one host), got {peers}')
    text = Path(base).read_text()
    if '<participant' in text:
        raise ValueError(f'{base}: already has a participant profile')
    end = text.rfind('</profiles>')
    if end < 0:
        raise ValueError(f'{base}: no </profiles> element')
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text[:end] + _PARTICIPANT.format(peers=peers) + text[end:])
    return out


def localhost_env(env: Mapping[str, str], profile: Path) -> dict[str, str]:
    """``env`` for a process that discovers with :func:`localhost_profile`'s ``profile``: the
    range ``SYSTEM_DEFAULT`` (rmw leaves the profile's transports and peers alone), the profile
    file, and neither ``ROS_LOCALHOST_ONLY`` (it would override the range) nor a second profile
    variable."""
    out = {k: v for k, v in env.items()
           if k not in ('ROS_LOCALHOST_ONLY', 'FASTDDS_DEFAULT_PROFILES_FILE')}
    out['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SYSTEM_DEFAULT'
    out['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)
    return out
