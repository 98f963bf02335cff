"""Which --connect endpoints nothing answers at (from zenoh's link destinations), and the link card that
says so: pure functions, no network (the processes: tests/integration/test_ui_cli_port.py)."""

from __future__ import annotations

from groundstation.ground.ui.gateway import endpoint_addresses, unanswered_endpoints
from groundstation.ground.ui.panels.status import status_html

ENDPOINTS = ("tcp/127.0.0.1:7447", "tcp/localhost:7448", "tcp/[::1]:7449")


def test_unanswered_endpoints_match_links_by_address() -> None:
    """A host name matches the address zenoh reports for its link, another port does not match, and an
    endpoint with no link is unanswered."""
    connect = {ep: endpoint_addresses(ep) for ep in ENDPOINTS}
    assert unanswered_endpoints(connect, []) == list(ENDPOINTS)
    assert unanswered_endpoints(connect, ["tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448"]) == ["tcp/[::1]:7449"]
    assert unanswered_endpoints(connect, ["tcp/127.0.0.1:7450", "tcp/[::1]:7449"]) == list(ENDPOINTS[:2])


def test_link_card_without_vehicle_says_not_connected_and_where() -> None:
    card = status_html(None, None, ("tcp/127.0.0.1:7999",))
    assert 'data-link="unconnected"' in card and "No vehicle / not connected" in card
    assert "tcp/127.0.0.1:7999" in card and "still trying" in card
    waiting = status_html(None)  # connected (or no --connect): waiting for a vehicle, not an alarm
    assert "not connected" not in waiting and "No vehicle on the bus yet" in waiting
