"""Two test hosts on this machine: network namespaces joined by a veth pair.

    with TwoHosts() as hosts:
        hosts.prefix('a')          # ['ip', 'netns', 'exec', '<ns a>', 'env', 'ROS_STATIC_PEERS=<b>']
        hosts.set_link(up=False)   # a link fault
        hosts.link_bytes()         # bytes the veth of host b received and sent

The addresses exist only inside the two namespaces and there is no route out of them, so nothing a test sends
there can leave the pair. Everything is removed on exit, also when the test fails (deleting a namespace deletes
its end of the veth pair, and with it the pair).
"""
import json
import os
import shutil
import subprocess

SUBNET = '10.213.7'


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(['ip', *args], capture_output=True, text=True, check=check)


def unavailable_reason() -> str:
    """Why namespaces cannot be made here ('' if they can): not root, or no iproute2."""
    if shutil.which('ip') is None:
        return 'iproute2 (`ip`) is not installed'
    if os.geteuid() != 0:
        return 'network namespaces need root (CI runs the suite as root)'
    probe = f'rukfprobe{os.getpid()}'
    made = _ip('netns', 'add', probe, check=False)
    if made.returncode != 0:
        return f'`ip netns add` failed: {made.stderr.strip()}'
    _ip('netns', 'del', probe, check=False)
    return ''


class TwoHosts:
    """Hosts 'a' and 'b' (namespaces), addresses ``SUBNET.1`` and ``SUBNET.2``, one veth link between them."""

    def __init__(self):
        tag = os.getpid() % 100000
        self.namespace = {'a': f'rukf{tag}a', 'b': f'rukf{tag}b'}
        self.device = {'a': f'rk{tag}a', 'b': f'rk{tag}b'}       # at most 15 characters
        self.address = {'a': f'{SUBNET}.1', 'b': f'{SUBNET}.2'}
        self._made: list[str] = []

    def __enter__(self) -> 'TwoHosts':
        try:
            for host in ('a', 'b'):
                _ip('netns', 'add', self.namespace[host])
                self._made.append(self.namespace[host])
            _ip('link', 'add', self.device['a'], 'netns', self.namespace['a'], 'type', 'veth',
                'peer', 'name', self.device['b'], 'netns', self.namespace['b'])
            for host in ('a', 'b'):
                ns, dev = self.namespace[host], self.device[host]
                _ip('-n', ns, 'link', 'set', 'lo', 'up')
                _ip('-n', ns, 'addr', 'add', f'{self.address[host]}/24', 'dev', dev)
                _ip('-n', ns, 'link', 'set', dev, 'up')
                # DDS discovery announces itself by multicast: give it the link (the only route there is).
                _ip('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', dev)
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc) -> None:
        for ns in reversed(self._made):
            _ip('netns', 'del', ns, check=False)
        self._made.clear()

    def other(self, host: str) -> str:
        return 'b' if host == 'a' else 'a'

    def prefix(self, host: str) -> list[str]:
        """Command prefix that runs a program on ``host``, with the other host as its static DDS peer."""
        return ['ip', 'netns', 'exec', self.namespace[host],
                'env', f'ROS_STATIC_PEERS={self.address[self.other(host)]}']

    def set_link(self, up: bool) -> None:
        _ip('-n', self.namespace['a'], 'link', 'set', self.device['a'], 'up' if up else 'down')

    def link_bytes(self, host: str = 'b') -> dict[str, int]:
        """Bytes received and sent by ``host``'s end of the link so far."""
        stats = _ip('-n', self.namespace[host], '-s', '-j', 'link', 'show', self.device[host]).stdout
        link = json.loads(stats)[0]['stats64']
        return {'rx': int(link['rx']['bytes']), 'tx': int(link['tx']['bytes'])}

    def exists(self) -> bool:
        listed = _ip('netns', 'list', check=False).stdout
        return any(ns in listed for ns in self.namespace.values())
