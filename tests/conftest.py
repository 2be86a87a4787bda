"""Shared fixtures: a real router process on a free loopback port, and real module processes.

Every test gets its own router port (never 7447), so the suite runs beside a live application and
in parallel. Processes are started with subprocess (never fork after a Zenoh session is open).
The helpers these fixtures use, and that tests import, are in ``tests/helpers.py``.
"""
from __future__ import annotations

import os
import tempfile

import pytest

from r1det.bus import BusConfig, Node
from tests.helpers import Processes, connectable, dev_full_mkstemp, free_port, wait_until


def pytest_addoption(parser):
    parser.addoption("--screenshots", default="", metavar="DIR",
                     help="the annotation page's tests also save the PNGs of docs/annotator.md in DIR (docs/img)")


@pytest.fixture
def router(tmp_path):
    """A real `r1det server` on a free port; yields its endpoint."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    procs = Processes(endpoint, tmp_path)
    proc = procs.start("server", "--listen", endpoint)
    wait_until(lambda: connectable(port), 15, what="router")
    yield endpoint
    procs.stop_all()
    assert proc.returncode == 0, (tmp_path / "proc0.log").read_text()


@pytest.fixture
def bus(router) -> BusConfig:
    return BusConfig(connect=(router,), namespace="test")


@pytest.fixture
def node(bus):
    with Node("pytest", bus) as n:
        yield n


@pytest.fixture
def procs(router, tmp_path):
    p = Processes(router, tmp_path)
    yield p
    p.stop_all()


@pytest.fixture
def full_disk(monkeypatch):
    """While it lasts, saving a file named ``full.pt`` (``full.json``, ...) with r1det's atomic writes fails
    with a real ENOSPC (see :func:`tests.helpers.dev_full_mkstemp`)."""
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full on this system")
    monkeypatch.setattr(tempfile, "mkstemp", dev_full_mkstemp(tempfile.mkstemp))
