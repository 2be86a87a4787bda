"""Shared fixtures: a real router process on a free loopback port, and real module processes.

Every test gets its own router port (never 7447), so the suite runs beside a live application and
in parallel. Processes are started with subprocess (never fork after a Zenoh session is open).
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from r1det.bus import BusConfig, Node, list_ports

ROOT = Path(__file__).resolve().parent.parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(predicate, timeout: float = 20.0, interval: float = 0.05, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


class Processes:
    """Starts r1det processes with the test's bus settings; kills leftovers at teardown."""

    def __init__(self, endpoint: str, tmp: Path) -> None:
        self.endpoint = endpoint
        self.tmp = tmp
        self.procs: list[subprocess.Popen] = []
        self.env = dict(os.environ, R1DET_CONNECT=endpoint, R1DET_NAMESPACE="test",
                        R1DET_DATA=str(tmp / "data"), PYTHONUNBUFFERED="1", MUJOCO_GL="egl")
        self.env.pop("R1DET_BUS_CONFIG", None)

    def start(self, *argv: str, **kw) -> subprocess.Popen:
        log = open(self.tmp / f"proc{len(self.procs)}.log", "w")
        kw.setdefault("stdout", log)
        kw.setdefault("stderr", subprocess.STDOUT)
        proc = subprocess.Popen([sys.executable, "-m", "r1det", *argv], env=self.env, **kw)
        proc.log_path = self.tmp / f"proc{len(self.procs)}.log"  # type: ignore[attr-defined]
        self.procs.append(proc)
        return proc

    def module(self, kind: str, *sets: str, name: str | None = None, node: Node | None = None,
               timeout: float = 60.0) -> subprocess.Popen:
        argv = ["module", kind] + [a for s in sets for a in ("--set", s)]
        if name:
            argv += ["--name", name]
        proc = self.start(*argv)
        rpc = f"/{name or kind}/rpc"
        if node is not None:
            def alive():
                if proc.poll() is not None:
                    raise AssertionError(f"{kind} exited with {proc.returncode}:\n{proc.log_path.read_text()}")
                return any(p.name == rpc for p in list_ports(node, timeout=0.5))
            wait_until(alive, timeout, what=f"{rpc} alive")
        return proc

    def stop_all(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in self.procs:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture
def router(tmp_path):
    """A real `r1det server` on a free port; yields its endpoint."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    procs = Processes(endpoint, tmp_path)
    proc = procs.start("server", "--listen", endpoint)
    wait_until(lambda: _connectable(port), 15, what="router")
    yield endpoint
    procs.stop_all()
    assert proc.returncode == 0, (tmp_path / "proc0.log").read_text()


def _connectable(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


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
