"""Helpers shared by tests: bounded waits, a settable clock, real r1det processes, test inputs.

Tests import these from here (``from tests.helpers import wait_until``), never from another test file or
from a conftest; the fixtures that use them are in ``tests/conftest.py``.
"""
from __future__ import annotations

import os
import signal
import socket
import struct
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")

#: the checkout (the folder that holds ``r1det/`` and ``tests/``)
ROOT = Path(__file__).resolve().parent.parent


# ---------------------------------------------------------------- waiting, bounded
def wait_until(predicate: Callable[[], T], timeout: float = 20.0, interval: float = 0.05,
               what: str = "condition") -> T:
    """Poll ``predicate`` every ``interval`` s until it returns something true (returned);
    AssertionError naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def run_until(done: Callable[[], bool], step: Callable[[], Any], timeout: float = 60.0,
              what: str = "condition") -> None:
    """Call ``step()`` until ``done()``; AssertionError naming ``what`` after ``timeout`` s (no sleep:
    ``step`` is the work that makes progress, e.g. ``lambda: service.work(timeout=0.05)``)."""
    deadline = time.monotonic() + timeout
    while not done():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        step()


def drain(port, quiet: float = 0.2, timeout: float = 10.0, what: str = "") -> int:
    """Read ``port`` until nothing arrives for ``quiet`` s; returns how many were read. AssertionError
    after ``timeout`` s if messages keep coming (the stream did not stop)."""
    deadline = time.monotonic() + timeout
    n = 0
    while port.read(timeout=quiet) is not None:
        n += 1
        if time.monotonic() > deadline:
            raise AssertionError(f"{what or port.name}: messages still arrive after {timeout} s ({n} read)")
    return n


class Clock:
    """A settable clock (seconds): inject it where the code under test takes a ``clock`` callable."""

    def __init__(self, t: float = 1000.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


# ---------------------------------------------------------------- real processes
def free_port() -> int:
    """A TCP port free on loopback right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def connectable(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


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
        """``python -m r1det ARGV...``, its output in a log file of the test's folder."""
        return self.spawn([sys.executable, "-m", "r1det", *argv], **kw)

    def spawn(self, cmd: list[str], **kw) -> subprocess.Popen:
        """Any command with the test's bus environment (e.g. an example script)."""
        log_path = self.tmp / f"proc{len(self.procs)}.log"
        kw.setdefault("stdout", open(log_path, "w"))
        kw.setdefault("stderr", subprocess.STDOUT)
        proc = subprocess.Popen(cmd, env=self.env, **kw)
        proc.log_path = log_path  # type: ignore[attr-defined]
        self.procs.append(proc)
        return proc

    def module(self, kind: str, *sets: str, name: str | None = None, node=None,
               timeout: float = 60.0) -> subprocess.Popen:
        """``r1det module KIND --set ...``; with ``node``, returns once its RPC port is alive."""
        from r1det.bus import list_ports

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


def start_router(procs: Processes, *argv: str) -> str:
    """``r1det server --listen <free port> ARGV...``; returns its endpoint once it accepts connections."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    proc = procs.start("server", "--listen", endpoint, *argv)
    wait_until(lambda: proc.poll() is None and connectable(port), 15,
               what=f"router on {endpoint} ({proc.log_path.read_text() if proc.poll() is not None else ''})")
    return endpoint


def bus_file(path: Path, **settings: object) -> str:
    """A bus config file ``[bus]`` with ``settings`` (e.g. users_file, user, password); returns its path."""
    path.write_text("[bus]\n" + "".join(f'{k} = "{v}"\n' for k, v in settings.items()))
    return str(path)


# ---------------------------------------------------------------- faults
def dev_full_mkstemp(real: Callable[..., tuple[int, str]], stem: str = "full") -> Callable[..., tuple[int, str]]:
    """A ``tempfile.mkstemp`` for :func:`r1det.detection.serialization.atomic_write` under which saving a file
    named ``<stem>.pt`` (or ``<stem>.json``, ...) hits a full disk: its temporary file is created (so its removal
    can be checked) but written through ``/dev/full``, where every write fails with a real ENOSPC. Other
    files are saved normally. Install it with ``monkeypatch.setattr(tempfile, "mkstemp", ...)`` or, in a
    child process, :data:`FULL_DISK_PROCESS`."""
    def mkstemp(suffix=None, prefix=None, dir=None, text=False):
        fd, name = real(suffix=suffix, prefix=prefix, dir=dir, text=text)
        if prefix is not None and prefix.startswith(f".{stem}."):
            os.close(fd)
            fd = os.open("/dev/full", os.O_WRONLY)
        return fd, name
    return mkstemp


#: ``python -c FULL_DISK_PROCESS ARGV...`` is ``r1det ARGV...`` where saving ``full.pt`` fills the disk
FULL_DISK_PROCESS = """
import sys, tempfile
sys.path.insert(0, %r)
from tests.helpers import dev_full_mkstemp
tempfile.mkstemp = dev_full_mkstemp(tempfile.mkstemp)
from r1det.cli import main
sys.exit(main(sys.argv[1:]))
""" % (str(ROOT),)  # noqa: UP031 - the template is Python code


def robot_and_laptop_routers(procs: Processes, tmp_path: Path) -> tuple[str, str]:
    """The robot's router admitting users robot and laptop, and a laptop router joined to it as laptop and
    admitting annotator (password 4nn0); ``procs`` then starts processes as the robot's user. Returns the
    (robot, laptop) endpoints. ``procs`` must have no R1DET_CONNECT: each router's endpoint says where it is."""
    (tmp_path / "robot_users.txt").write_text("robot:r0b0t\nlaptop:l4pt0p\n")
    (tmp_path / "laptop_users.txt").write_text("annotator:4nn0\n")
    robot = start_router(procs, "--bus-config",
                         bus_file(tmp_path / "robot.toml", users_file=tmp_path / "robot_users.txt"))
    laptop = start_router(procs, "--connect", robot, "--bus-config",
                          bus_file(tmp_path / "laptop.toml", user="laptop", password="l4pt0p",
                                   users_file=tmp_path / "laptop_users.txt"))
    procs.env.update(R1DET_CONNECT=robot, R1DET_USER="robot", R1DET_PASSWORD="r0b0t")
    return robot, laptop


# ---------------------------------------------------------------- test inputs
def make_frames(folder: Path, n: int = 6) -> Path:
    """A camera folder (``r1det module camera --set source=FOLDER``): RGB frames uint8 [240, 320, 3] of
    grey level 20·i, each with a depth frame float32 [240, 320] metres at 2.5 m but for a near rectangle
    (0.6 m) at x = 100+5i..150+5i, y = 100..140 that moves 5 px per frame."""
    import cv2

    folder.mkdir()
    for i in range(n):
        cv2.imwrite(str(folder / f"{i:03d}.png"), np.full((240, 320, 3), 20 * i, np.uint8))
        d = np.full((240, 320), 2.5, np.float32)
        d[100:140, 100 + 5 * i:150 + 5 * i] = 0.6
        np.save(folder / f"{i:03d}.depth.npy", d)
    return folder


def reframe(payload: bytes, mutate: Callable[[dict], Any]) -> bytes:
    """Decode a message payload's msgpack header, let ``mutate`` change it, and frame it again."""
    import msgpack

    (n,) = struct.unpack_from("<I", payload)
    header = msgpack.unpackb(payload[4:4 + n])
    mutate(header)
    packed = msgpack.packb(header)
    return struct.pack("<I", len(packed)) + packed + payload[4 + n:]
