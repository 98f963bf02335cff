"""Shared pytest fixtures and the test tiers.

Tiers by path: everything under tests/unit/ is marked `unit` (no processes, no network, no browser; the
whole tier runs in under a minute), everything under tests/integration/ `integration` (real zenoh sessions,
MAVLink over UDP, child processes, Chromium, network namespaces). `make test` runs both; `pytest -m unit`
or `pytest tests/unit` only the fast tier.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.support.ports import ARTIFACTS, PYTHON, ROOT, free_port, free_udp_port  # noqa: F401 (re-exported)

_TIERS = {"unit": "unit", "integration": "integration"}


def pytest_sessionstart(session: pytest.Session) -> None:
    """Compile the numba kernels before the first test (sim.warmup.warm): on a fresh clone the first
    `boxfish` child would otherwise spend its start-up timeout compiling them (about a minute on this machine)."""
    from sim.warmup import warm

    warm()


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark every test with its tier, from the folder it lives in."""
    tests_dir = Path(__file__).resolve().parent
    for item in items:
        try:
            tier = Path(item.fspath).resolve().relative_to(tests_dir).parts[0]
        except ValueError:
            continue
        if tier in _TIERS:
            item.add_marker(getattr(pytest.mark, _TIERS[tier]))


@pytest.fixture
def artifacts() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


@pytest.fixture
def subprocess_env() -> dict[str, str]:
    """Environment for child `boxfish` processes: unbuffered output, project on the path."""
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env
