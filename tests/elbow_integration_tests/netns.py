"""Two hosts on one machine: two network namespaces joined by a veth pair (a cable).

    pair = HostPair.create(f'elbow{os.getpid()}')   # HostsUnavailable(reason) if it cannot be made
    try:
        graph.start(specs, prefix=pair.exec_prefix(pair.arm))
        pair.set_link(pair.control, up=False)         # pull the cable on one side
    finally:
        pair.remove()

Each namespace has its loopback up and one end of the veth, addressed on a private /24,
multicast on, with a route for multicast (224.0.0.0/4) through it, as a host's default route
would give: Fast DDS discovers over multicast when ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``.
(Fast DDS 3 itself does without the route: it names the interface of each multicast socket;
tried here without it. Tools that go by the routing table do not.) Needs root (CAP_NET_ADMIN and mounts: ``ip
netns exec`` remounts /sys). Namespaces see nothing of each other's or of the machine's
network: only what crosses the veth.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from dataclasses import dataclass

MULTICAST = '224.0.0.0/4'


class HostsUnavailable(RuntimeError):
    """Network namespaces cannot be made here (the reason is the message)."""


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    done = subprocess.run(['ip', *args], capture_output=True, text=True)
    if check and done.returncode != 0:
        raise subprocess.CalledProcessError(done.returncode, ['ip', *args], done.stdout, done.stderr)
    return done


@dataclass
class Host:
    """One namespace: its name, its end of the veth and that end's address."""

    namespace: str
    interface: str
    address: str


@dataclass
class HostPair:
    """The arm's board (``arm``) and the control computer (``control``), one cable between."""

    arm: Host
    control: Host
    prefix_len: int = 24

    @classmethod
    def create(cls, tag: str, subnet: int | None = None) -> 'HostPair':
        """Make both namespaces and the veth pair; names from ``tag`` (make it unique, e.g.
        with the pid: namespaces are machine-wide); addresses 10.213.<subnet>.1 and .2 (by
        default from the pid; the namespaces' routing is their own, so it cannot collide
        with the machine's). HostsUnavailable if this machine does not let us."""
        if os.geteuid() != 0:
            raise HostsUnavailable('network namespaces need root (CAP_NET_ADMIN); running as uid '
                                   f'{os.geteuid()}')
        if shutil.which('ip') is None:
            raise HostsUnavailable("no 'ip' command (iproute2) on PATH")
        subnet = 1 + os.getpid() % 250 if subnet is None else subnet
        pair = cls(Host(f'{tag}_arm', f'{tag[:11]}a', f'10.213.{subnet}.1'),
                   Host(f'{tag}_ctl', f'{tag[:11]}c', f'10.213.{subnet}.2'))
        made: list[str] = []
        try:
            for host in pair.hosts:
                done = _ip('netns', 'add', host.namespace, check=False)
                if done.returncode != 0:
                    raise HostsUnavailable(f'ip netns add {host.namespace}: {done.stderr.strip()}')
                made.append(host.namespace)
            _ip('link', 'add', pair.arm.interface, 'netns', pair.arm.namespace, 'type', 'veth',
                'peer', 'name', pair.control.interface, 'netns', pair.control.namespace)
            for host in pair.hosts:
                _ip('-n', host.namespace, 'link', 'set', 'lo', 'up')
                _ip('-n', host.namespace, 'addr', 'add', f'{host.address}/{pair.prefix_len}',
                    'dev', host.interface)
                _ip('-n', host.namespace, 'link', 'set', host.interface, 'multicast', 'on', 'up')
                pair._route_multicast(host)
            probe = subprocess.run([*pair.exec_prefix(pair.arm), 'true'], capture_output=True, text=True)
            if probe.returncode != 0:
                raise HostsUnavailable(f'ip netns exec {pair.arm.namespace}: {probe.stderr.strip()}')
        except subprocess.CalledProcessError as exc:
            pair._delete(made)
            raise HostsUnavailable(f'{" ".join(exc.cmd)}: {exc.stderr.strip()}') from None
        except BaseException:
            pair._delete(made)
            raise
        return pair

    @property
    def hosts(self) -> tuple[Host, Host]:
        return (self.arm, self.control)

    @staticmethod
    def exec_prefix(host: Host) -> list[str]:
        """The command prefix that runs a command in ``host`` (it execs: same pid)."""
        return ['ip', 'netns', 'exec', host.namespace]

    def set_link(self, host: Host, up: bool) -> None:
        """Take ``host``'s end of the cable down (the other end loses its carrier) or up
        again. Down drops the routes through it, the multicast one too: restored here."""
        _ip('-n', host.namespace, 'link', 'set', host.interface, 'up' if up else 'down')
        if up:
            self._route_multicast(host)

    def _route_multicast(self, host: Host) -> None:
        _ip('-n', host.namespace, 'route', 'replace', MULTICAST, 'dev', host.interface)

    def remove(self) -> list[str]:
        """Delete both namespaces (the veth pair goes with them); the errors, if any."""
        return self._delete([h.namespace for h in self.hosts])

    @staticmethod
    def _delete(namespaces: list[str]) -> list[str]:
        errors = []
        for name in namespaces:
            done = _ip('netns', 'delete', name, check=False)
            if done.returncode != 0 and name in _ip('netns', 'list', check=False).stdout.split():
                errors.append(f'ip netns delete {name}: {done.stderr.strip()}')
        return errors
