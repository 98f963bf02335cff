"""`boxfish router`: a zenoh router run from Python, the hub of a fleet spread over several hosts.

No zenohd binary is available here, and none is needed: a zenoh session opened in router mode routes
for every client and peer that connects to it. Sims, bridges and dashboards reach it with `--connect`;
routers chain with `--connect` to one another (routers route among themselves by link state).

Safe defaults, as everywhere in the project (docs/design.md): loopback only, multicast scouting off, a 1 s
lease so that a vanished host is noticed within about a second, and an optional access-control file
(`--acl`, see docs/access-control.md) that limits which hosts may command the vehicles.
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from groundstation.infra.bus import is_loopback

log = logging.getLogger(__name__)

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


class AclError(ValueError):
    """An access-control file that zenoh refuses, or one that enables nothing."""


@dataclass(frozen=True)
class RouterOptions:
    """What a router listens on, whom it connects to, and how it treats links.

    lease_ms: link lease announced to the others; with keep-alives at lease/4 a silent host is
        dropped after at most this long (a killed one at once: its TCP connection closes).
    retry_init_ms / retry_max_ms: back-off of the reconnection to `connect` endpoints, so that a
        chained router that restarts is found again within about retry_max_ms.
    """

    listen: tuple[str, ...] = (DEFAULT_LISTEN,)
    connect: tuple[str, ...] = ()
    acl_file: Path | None = None
    lease_ms: int = 1000
    retry_init_ms: int = 200
    retry_max_ms: int = 1000
    extra: dict[str, object] = field(default_factory=dict)  # further "key/path": value insertions


def load_acl(path: str | Path) -> dict[str, object]:
    """The `access_control` section of a zenoh json5 config file, validated by zenoh itself.

    The file is an ordinary zenoh config fragment (`{ access_control: {...} }`), so the same file
    also works with zenohd; only its access_control section is taken. Zenoh parses it (json5,
    unknown fields refused), so a typo fails here, at start-up, instead of silently allowing all.
    """
    text = Path(path).read_text(encoding="utf-8")
    try:
        parsed = zenoh.Config.from_json5(text)
    except Exception as exc:  # zenoh raises its own ZError with the parser's message
        raise AclError(f"{path}: not a valid zenoh config: {exc}") from exc
    section = parsed.get_json("access_control")
    acl = json.loads(section) if isinstance(section, str) else section
    if not isinstance(acl, dict) or not acl.get("enabled"):
        raise AclError(f"{path}: access_control is missing or not enabled (set enabled: true)")
    return acl


def router_config(opts: RouterOptions) -> zenoh.Config:
    """The zenoh Config of a router with the project's safe defaults."""
    conf = zenoh.Config()
    settings: dict[str, object] = {
        "mode": "router",
        "listen/endpoints": list(opts.listen),
        "connect/endpoints": list(opts.connect),
        # A chained router may start before the one it connects to: keep trying, never exit.
        "connect/timeout_ms": -1,
        "connect/exit_on_failure": False,
        "connect/retry": {
            "period_init_ms": opts.retry_init_ms,
            "period_max_ms": opts.retry_max_ms,
            "period_increase_factor": 2,
        },
        "scouting/multicast/enabled": False,
        # Open at once: a client that reconnects while a router still waits out its scouting delay
        # (0.5 s by default) has its declarations lost for good (seen with zenoh 1.10.2).
        "scouting/delay": 0,
        "transport/link/tx/lease": opts.lease_ms,
        **opts.extra,
    }
    if opts.acl_file is not None:
        settings["access_control"] = load_acl(opts.acl_file)
    for key, value in settings.items():
        conf.insert_json5(key, json.dumps(value))
    return conf


def open_router(opts: RouterOptions) -> zenoh.Session:
    """Open the router session (listening as soon as this returns)."""
    return zenoh.open(router_config(opts))


def run_router(
    opts: RouterOptions,
    stop: threading.Event | None = None,
    say: Callable[[str], None] = print,
) -> int:
    """Run a router until `stop` is set (SIGINT/SIGTERM set it when run from the CLI). A router that
    cannot start raises: AclError for the access-control file, zenoh's error for the endpoints."""
    stop = stop or threading.Event()
    session = open_router(opts)
    try:
        acl = f", access control from {opts.acl_file}" if opts.acl_file else ""
        say(f"boxfish router {session.info.zid()} listening on {', '.join(opts.listen)}"
            + (f", connecting to {', '.join(opts.connect)}" if opts.connect else "") + acl)
        exposed = [ep for ep in opts.listen if not is_loopback(ep)]
        if exposed and opts.acl_file is None:
            say(f"note: {', '.join(exposed)} is reachable from the network and any host there may command "
                "the vehicles; see --acl and docs/access-control.md")
        while not stop.wait(0.5):
            pass
    finally:
        session.close()
        say("boxfish router stopped")
    return 0
