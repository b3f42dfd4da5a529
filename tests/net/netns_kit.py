"""Network namespaces on a bridge for the multi-host tests: one namespace per process, a veth
pair per namespace (one end on the bridge, the other ``eth0`` inside with an address on one
subnet), multicast routed over ``eth0`` for DDS discovery, and faults injected with nftables
(random UDP loss) or by taking a namespace's link down (a partition).

Everything is created with unique names (a per-run tag) and removed by :meth:`NetLab.close`, also
after a failure. Needs root, ``ip`` (iproute2) and, for loss, ``nft`` (nftables; installed with
apt-get when missing, see :func:`ensure_nft`).
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
from dataclasses import dataclass, field

SUBNET = '10.77.0'          # /24 inside each lab's bridge (the root namespace has no address)


class NetLabError(RuntimeError):
    """A namespace, link or rule could not be set up; the message names the command."""


def run(cmd: list[str], check: bool = True) -> subprocess.CompletedProcess:
    """Run one command; raise :class:`NetLabError` with its stderr when it fails."""
    res = subprocess.run(cmd, capture_output=True, text=True)
    if check and res.returncode != 0:
        raise NetLabError(f'{" ".join(cmd)}: exit {res.returncode}: {res.stderr.strip()}')
    return res


def why_not_available() -> str | None:
    """None if network namespaces can be made here, else the reason (for a skip message)."""
    if os.geteuid() != 0:
        return 'needs root (network namespaces, veth pairs, a bridge)'
    if shutil.which('ip') is None:
        return 'needs iproute2 (the ip command)'
    probe = f'tbprobe{os.getpid()}'
    res = run(['ip', 'netns', 'add', probe], check=False)
    if res.returncode != 0:
        return f'ip netns add failed: {res.stderr.strip()}'
    run(['ip', 'netns', 'del', probe], check=False)
    return None


def ensure_nft() -> str | None:
    """Make sure ``nft`` exists (``apt-get update && apt-get install -y nftables`` when it does
    not); None on success, else the reason it is missing."""
    if shutil.which('nft'):
        return None
    if shutil.which('apt-get') is None:
        return 'nft (nftables) is missing and there is no apt-get to install it'
    env = dict(os.environ, DEBIAN_FRONTEND='noninteractive')
    for cmd in (['apt-get', 'update', '-qq'], ['apt-get', 'install', '-y', '-qq', 'nftables']):
        res = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if res.returncode != 0:
            return f'{" ".join(cmd)} failed: {res.stderr.strip()[-300:]}'
    return None if shutil.which('nft') else 'nftables installed but nft not found on PATH'


@dataclass
class NetLab:
    """A bridge and one namespace per host name (use as a context manager).

    Attributes
    ----------
    tag : str
        Unique per lab (default: from the pid); prefixes every bridge, link and namespace name.
    hosts : dict
        Host name -> (namespace, address, root-side veth name).
    """

    tag: str = field(default_factory=lambda: f'tb{os.getpid() % 100000}')
    hosts: dict[str, tuple[str, str, str]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not re.fullmatch(r'[a-z0-9]{2,8}', self.tag):
            raise NetLabError(f'tag {self.tag!r}: 2-8 lower-case letters or digits')
        self.bridge = f'{self.tag}br'

    def __enter__(self) -> NetLab:
        try:
            run(['ip', 'link', 'add', 'name', self.bridge, 'type', 'bridge',
                 'mcast_snooping', '0'])
            run(['ip', 'link', 'set', self.bridge, 'up'])
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def add_host(self, name: str) -> str:
        """A namespace for ``name`` on the bridge; returns its address."""
        k = len(self.hosts)
        if k > 250:
            raise NetLabError('at most 250 hosts on one lab subnet')
        ns, veth, addr = f'{self.tag}_{name}', f'{self.tag}v{k}', f'{SUBNET}.{k + 2}'
        self.hosts[name] = (ns, addr, veth)
        run(['ip', 'netns', 'add', ns])
        run(['ip', 'link', 'add', veth, 'type', 'veth', 'peer', 'name', 'eth0', 'netns', ns])
        run(['ip', 'link', 'set', veth, 'master', self.bridge, 'up'])
        run(['ip', '-n', ns, 'addr', 'add', f'{addr}/24', 'dev', 'eth0'])
        run(['ip', '-n', ns, 'link', 'set', 'eth0', 'up'])
        run(['ip', '-n', ns, 'link', 'set', 'lo', 'up'])
        # DDS discovery is multicast (239.255.0.1): route it over the lab link
        run(['ip', '-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', 'eth0'])
        return addr

    def prefix(self, name: str) -> list[str]:
        """The command prefix that runs a program inside ``name``'s namespace."""
        return ['ip', 'netns', 'exec', self.hosts[name][0]]

    def link(self, name: str, up: bool) -> None:
        """Take ``name``'s link down (a partition: nothing in or out) or bring it back up."""
        run(['ip', 'link', 'set', self.hosts[name][2], 'up' if up else 'down'])

    def packets(self, name: str) -> tuple[int, int]:
        """(received, sent) packets of ``name``'s ``eth0`` so far."""
        stats = f'/sys/class/net/{self.hosts[name][2]}/statistics'
        with open(f'{stats}/tx_packets') as tx, open(f'{stats}/rx_packets') as rx:
            return int(tx.read()), int(rx.read())   # the bridge side sees them reversed

    def set_udp_loss(self, name: str, percent: int) -> None:
        """Drop ``percent`` % of the UDP packets into and out of ``name`` (nftables, random,
        each packet independently); 0 removes the rules."""
        ns = self.hosts[name][0]
        run(['ip', 'netns', 'exec', ns, 'nft', 'flush', 'ruleset'])
        if percent <= 0:
            return
        if not 0 < percent < 100:
            raise NetLabError(f'loss {percent} %: must be 0..99')
        script = (
            'table inet trussbot_loss {\n'
            '  chain input { type filter hook input priority 0; policy accept;\n'
            f'    meta l4proto udp numgen random mod 100 < {percent} counter drop\n  }}\n'
            '  chain output { type filter hook output priority 0; policy accept;\n'
            f'    meta l4proto udp numgen random mod 100 < {percent} counter drop\n  }}\n'
            '}\n')
        res = subprocess.run(['ip', 'netns', 'exec', ns, 'nft', '-f', '-'], input=script,
                             capture_output=True, text=True)
        if res.returncode != 0:
            raise NetLabError(f'nft -f (loss {percent} % in {ns}): {res.stderr.strip()}')

    def dropped(self, name: str) -> int:
        """UDP packets the loss rules of ``name`` dropped so far."""
        res = run(['ip', 'netns', 'exec', self.hosts[name][0], 'nft', 'list', 'ruleset'],
                  check=False)
        return sum(int(n) for n in re.findall(r'counter packets (\d+)', res.stdout))

    def close(self) -> None:
        """Remove every namespace and link of this lab (idempotent, never raises)."""
        for ns, _addr, veth in self.hosts.values():
            run(['ip', 'link', 'del', veth], check=False)
            run(['ip', 'netns', 'del', ns], check=False)
        self.hosts.clear()
        run(['ip', 'link', 'del', self.bridge], check=False)
