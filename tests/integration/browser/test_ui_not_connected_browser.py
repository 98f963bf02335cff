"""The link card of `boxfish ui --connect` to an endpoint nothing answers at, in real headless Chromium:
"No vehicle / not connected" naming the endpoint, then the vehicle's LINK OK once a sim comes up there."""

from __future__ import annotations

from typing import Any

from tests.integration.browser.conftest import URL_RE, opened_page
from tests.support.child import Child
from tests.support.ports import ARTIFACTS, free_port

CARD_S = 60_000  # ms: the card is due CONNECT_GRACE_S (3 s) after start; a bound that holds under load


def test_link_card_says_not_connected_then_shows_the_vehicle(chromium: Any) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    ui = Child.boxfish("ui", "--connect", endpoint, "--port", str(free_port()), "--plot-hz", "5", name="ui")
    sim: Child | None = None
    try:
        url = ui.wait_match(URL_RE, 90.0).group(1)
        with opened_page(chromium, url) as page:
            card = page.locator('[data-link="unconnected"]')
            card.wait_for(timeout=CARD_S)
            text = card.inner_text()
            assert "No vehicle / not connected" in text and endpoint in text, text
            ARTIFACTS.mkdir(exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "ui_not_connected.png"))
            sim = Child.boxfish("sim", "--listen", endpoint, name="sim")
            sim.wait_line("listening on " + endpoint)
            live = page.locator('[data-link="ok"]')
            live.wait_for(timeout=CARD_S)
            assert "boxfish1" in live.inner_text() and "SIMULATOR" in live.inner_text(), live.inner_text()
            assert page.locator('[data-link="unconnected"]').count() == 0
    finally:
        ui.close()
        if sim is not None:
            sim.close()
