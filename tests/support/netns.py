"""Hosts as Linux network namespaces: a hub namespace (the router host) and one namespace per host,
each joined to the hub by its own veth pair on its own /24.

Why a star of veth pairs rather than one bridge: the router then sees every host behind its own
interface, which is what zenoh's access control matches (`interfaces` subjects), and hosts reach one
another only through the router (the hub does not forward IP: a new namespace has ip_forward = 0).

Addresses are taken from 10.213.0.0/16 and exist only inside the namespaces created here: before
anything is created, every address and route of the root namespace and of every other namespace is
checked, and a /24 that is in use anywhere is never picked (`AddressRangeInUse` if none is left).
Namespaces are named ``bfx-<pid>-<tag>-<host>``; `Topology.destroy` kills every process started in
them (by pid, then whatever `ip netns pids` still lists in these namespaces) and deletes them.
Interfaces are created inside the namespaces directly (``ip -n NS link add ... peer ... netns NS2``),
so no interface ever appears in the root namespace.
"""

from __future__ import annotations

import ipaddress
import os
import re
import shutil
import signal
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

PREFIX = "bfx"
RANGE = ipaddress.ip_network("10.213.0.0/16")
IP = shutil.which("ip") or "/usr/sbin/ip"


class NetnsUnavailable(RuntimeError):
    """Network namespaces cannot be created here (not root, no CAP_SYS_ADMIN, no iproute2)."""


class AddressRangeInUse(RuntimeError):
    """The private test range already appears outside our namespaces."""


def _ip(*args: str, check: bool = True, timeout: float = 10.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([IP, *args], check=check, capture_output=True, text=True, timeout=timeout)


def probe() -> str | None:
    """None if a namespace can be created and deleted here, else the reason why not."""
    if not Path(IP).exists():
        return f"iproute2 not found ({IP})"
    name = f"{PREFIX}-{os.getpid()}-probe"
    try:
        r = _ip("netns", "add", name, check=False)
    except (OSError, subprocess.SubprocessError) as exc:
        return f"`ip netns add` failed: {exc}"
    if r.returncode != 0:
        return f"`ip netns add` failed (root/CAP_SYS_ADMIN needed): {r.stderr.strip()}"
    _ip("netns", "del", name, check=False)
    return None


def list_namespaces() -> list[str]:
    out = _ip("netns", "list", check=False).stdout
    return [line.split()[0] for line in out.splitlines() if line.strip()]


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def cleanup_stale() -> list[str]:
    """Delete bfx-<pid>-... namespaces whose creating process is gone (an earlier run killed hard)."""
    removed = []
    for ns in list_namespaces():
        m = re.fullmatch(rf"{PREFIX}-(\d+)-.+", ns)
        if m and not _pid_alive(int(m.group(1))):
            _kill_ns_pids(ns)
            _ip("netns", "del", ns, check=False)
            removed.append(ns)
    return removed


def _networks_in(text: str) -> list[ipaddress.IPv4Network]:
    nets = []
    for tok in re.findall(r"\b(\d+\.\d+\.\d+\.\d+(?:/\d+)?)\b", text):
        try:
            nets.append(ipaddress.ip_network(tok, strict=False))
        except ValueError:
            continue
    return nets


def used_subnets(exclude: Sequence[str] = ()) -> set[int]:
    """Third octets k of 10.213.k.0/24 that overlap any address or route outside `exclude`."""
    texts = [_ip("-4", "-o", "addr", "show", check=False).stdout, _ip("-4", "route", "show", "table", "all",
                                                                     check=False).stdout]
    for ns in list_namespaces():
        if ns in exclude:
            continue
        texts.append(_ip("-n", ns, "-4", "-o", "addr", "show", check=False).stdout)
        texts.append(_ip("-n", ns, "-4", "route", "show", "table", "all", check=False).stdout)
    used: set[int] = set()
    for net in _networks_in("\n".join(texts)):
        if net.prefixlen == 0:  # "default" routes print no address; 0.0.0.0/0 would overlap everything
            continue
        if net.overlaps(RANGE):
            if net.prefixlen <= 16:  # the whole range (or more) is taken
                return set(range(256))
            lo = int(net.network_address) - int(RANGE.network_address)
            hi = int(net.broadcast_address) - int(RANGE.network_address)
            used.update(range(lo >> 8, (hi >> 8) + 1))
    return used


def _kill_ns_pids(ns: str) -> None:
    """SIGKILL whatever still runs inside namespace `ns` (only ever called on our own namespaces)."""
    out = _ip("netns", "pids", ns, check=False).stdout
    for tok in out.split():
        if tok.isdigit() and int(tok) != os.getpid():
            try:
                os.kill(int(tok), signal.SIGKILL)
            except ProcessLookupError:
                pass


@dataclass
class Host:
    """A host namespace and its link to the hub."""

    name: str  # logical name ("sim1")
    ns: str  # namespace name
    hub_iface: str  # the hub's side of the veth: what the router's ACL sees
    iface: str  # the host's side
    addr: str  # the host's address
    hub_addr: str  # the hub's address on this link: where this host reaches the router


@dataclass
class Topology:
    """A hub namespace plus host namespaces, star-connected. Use as a context manager."""

    hosts_spec: dict[str, str]  # logical host name -> hub-side interface name (<= 15 chars)
    tag: str = "fleet"
    hub: str = ""
    hosts: dict[str, Host] = field(default_factory=dict)
    procs: list[subprocess.Popen[bytes]] = field(default_factory=list)
    created: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        for iface in self.hosts_spec.values():
            if not re.fullmatch(r"[A-Za-z0-9_-]{1,15}", iface):
                raise ValueError(f"interface name {iface!r}: 1-15 of [A-Za-z0-9_-]")
        self.hub = f"{PREFIX}-{os.getpid()}-{self.tag}-hub"

    # -- lifetime ---------------------------------------------------------------------------------
    def create(self) -> Topology:
        reason = probe()
        if reason is not None:
            raise NetnsUnavailable(reason)
        cleanup_stale()
        used = used_subnets()
        free = [k for k in range(1, 255) if k not in used]
        if len(free) < len(self.hosts_spec):
            raise AddressRangeInUse(f"{RANGE} is in use outside the test namespaces (subnets {sorted(used)})")
        try:
            self._add_ns(self.hub)
            for (name, hub_iface), k in zip(self.hosts_spec.items(), free, strict=False):
                ns = f"{PREFIX}-{os.getpid()}-{self.tag}-{name}"
                self._add_ns(ns)
                host = Host(name=name, ns=ns, hub_iface=hub_iface, iface="up0",
                            addr=f"10.213.{k}.2", hub_addr=f"10.213.{k}.1")
                _ip("-n", self.hub, "link", "add", hub_iface, "type", "veth", "peer", "name", host.iface,
                    "netns", ns)
                _ip("-n", self.hub, "addr", "add", f"{host.hub_addr}/24", "dev", hub_iface)
                _ip("-n", ns, "addr", "add", f"{host.addr}/24", "dev", host.iface)
                _ip("-n", self.hub, "link", "set", hub_iface, "up")
                _ip("-n", ns, "link", "set", host.iface, "up")
                self.hosts[name] = host
        except BaseException:
            self.destroy()
            raise
        return self

    def _add_ns(self, ns: str) -> None:
        _ip("netns", "add", ns)
        self.created.append(ns)
        _ip("-n", ns, "link", "set", "lo", "up")

    def destroy(self) -> None:
        """Kill every process we started in the namespaces, then delete the namespaces."""
        for p in self.procs:
            if p.poll() is None:
                try:
                    p.terminate()
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 3.0
        for p in self.procs:
            try:
                p.wait(timeout=max(0.05, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)
        for ns in reversed(self.created):
            _kill_ns_pids(ns)
            _ip("netns", "del", ns, check=False)
        self.created.clear()

    def __enter__(self) -> Topology:
        return self.create()

    def __exit__(self, *exc: object) -> None:
        self.destroy()

    # -- running things inside --------------------------------------------------------------------
    def ns_of(self, host: str) -> str:
        return self.hub if host == "hub" else self.hosts[host].ns

    def command(self, host: str, argv: Sequence[str]) -> list[str]:
        """argv run inside `host` ("hub" for the router host); `ip netns exec` execs in place, so the
        child's pid is the program's own pid."""
        return [IP, "netns", "exec", self.ns_of(host), *argv]

    def popen(self, host: str, argv: Sequence[str], **kwargs: object) -> subprocess.Popen[bytes]:
        p: subprocess.Popen[bytes] = subprocess.Popen(self.command(host, argv), **kwargs)  # type: ignore[call-overload]
        self.procs.append(p)
        return p

    def run(self, host: str, argv: Sequence[str], timeout: float = 30.0,
            **kwargs: object) -> subprocess.CompletedProcess[str]:
        return subprocess.run(self.command(host, argv), capture_output=True, text=True, timeout=timeout,
                              **kwargs)  # type: ignore[call-overload]

    def addresses(self, host: str) -> list[str]:
        out = _ip("-n", self.ns_of(host), "-4", "-o", "addr", "show").stdout
        return re.findall(r"inet (\d+\.\d+\.\d+\.\d+)", out)
