"""Two hosts on one machine: Linux network namespaces joined by a veth pair (root and ``ip`` needed).

For trying and testing the stack split over hosts without a second computer: each namespace has
its own interfaces, so DDS traffic between them crosses the veth link as it would cross a network
(measured: the bytes of every message arrive on the other end's interface; the shared /dev/shm is
not used between them).  The pair's addresses (``10.231.0.1/24``, ``.2``) exist only inside the two
namespaces.  Each end has a multicast route, as a host with a default route has.

Names are unique per pair: ``rads-<pid>-<hex>-a|b`` for the namespaces (``<pid>`` the creating
process), ``rv<hex>a|b`` for the interfaces.  ``close()`` (also at the end of a ``with``) stops every
process still inside (SIGTERM, then SIGKILL) and deletes both namespaces, which deletes the veth
pair; a pair left by a process that died before its clean-up is deleted by the next one made.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import signal
import subprocess
import time
from dataclasses import dataclass

PREFIX = "rads-"
SUBNET = "10.231.0"
_ORPHAN = re.compile(rf"^{PREFIX}(\d+)-[0-9a-f]+-[ab]$")


class NetnsError(RuntimeError):
    """An ``ip`` command failed (not root, no iproute2, a name taken)."""


def ip(*args: str, check: bool = True) -> str:
    try:
        done = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)
    except FileNotFoundError:
        raise NetnsError("the ip command (iproute2) is not installed") from None
    if check and done.returncode != 0:
        raise NetnsError(f"ip {' '.join(args)}: {done.stderr.strip() or f'exit status {done.returncode}'}")
    return done.stdout


@dataclass(frozen=True)
class Host:
    namespace: str
    interface: str
    address: str

    def command(self, argv: list[str]) -> list[str]:
        """``argv`` run inside this host's namespace (``ip netns exec`` execs it: same pid)."""
        return ["ip", "netns", "exec", self.namespace, *argv]

    def pids(self) -> list[int]:
        return [int(pid) for pid in ip("netns", "pids", self.namespace, check=False).split()]

    def received_bytes(self) -> int:
        """Bytes received on this host's end of the link so far."""
        (link,) = json.loads(ip("-j", "-s", "-n", self.namespace, "link", "show", "dev", self.interface))
        return int(link["stats64"]["rx"]["bytes"])


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _stop_processes(host: Host, grace_s: float) -> None:
    for signum in (signal.SIGTERM, signal.SIGKILL):
        for pid in host.pids():
            try:
                os.kill(pid, signum)
            except ProcessLookupError:
                pass
        end = time.monotonic() + grace_s
        while host.pids() and time.monotonic() < end:
            time.sleep(0.05)
        if not host.pids():
            return


def remove_orphans() -> list[str]:
    """Delete the namespaces of pairs whose creating process is gone; their names."""
    removed = []
    for line in ip("netns", "list").splitlines():
        name = line.split()[0] if line.split() else ""
        match = _ORPHAN.match(name)
        if match and not _alive(int(match.group(1))):
            _stop_processes(Host(name, "", ""), 1.0)
            ip("netns", "del", name, check=False)
            removed.append(name)
    return removed


class HostPair:
    """Two namespaces ``a`` and ``b`` joined by a veth pair, up, addressed, with ``lo`` up."""

    def __init__(self):
        tag = secrets.token_hex(3)
        self.a = Host(f"{PREFIX}{os.getpid()}-{tag}-a", f"rv{tag}a", f"{SUBNET}.1")
        self.b = Host(f"{PREFIX}{os.getpid()}-{tag}-b", f"rv{tag}b", f"{SUBNET}.2")
        self._made: list[Host] = []

    def __enter__(self) -> "HostPair":
        remove_orphans()
        try:
            for host in (self.a, self.b):
                ip("netns", "add", host.namespace)
                self._made.append(host)
            ip("link", "add", self.a.interface, "type", "veth", "peer", "name", self.b.interface)
            for host in (self.a, self.b):
                ip("link", "set", host.interface, "netns", host.namespace)
                ip("-n", host.namespace, "addr", "add", f"{host.address}/24", "dev", host.interface)
                ip("-n", host.namespace, "link", "set", "lo", "up")
                ip("-n", host.namespace, "link", "set", host.interface, "up")
                ip("-n", host.namespace, "route", "add", "224.0.0.0/4", "dev", host.interface)
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *_exc) -> None:
        self.close()

    def close(self, grace_s: float = 3.0) -> None:
        while self._made:
            host = self._made.pop()
            _stop_processes(host, grace_s)
            ip("netns", "del", host.namespace, check=False)
        ip("link", "del", self.a.interface, check=False)  # still in this namespace if setup failed early
