"""The command-line tools against real processes: rpc console (pty and piped), read, write, ping, launcher."""
from __future__ import annotations

import os
import pty
import select
import signal
import subprocess
import sys
import time

import pytest

from r1det.bus import Detections, Joints, list_ports
from tests.helpers import drain, make_frames, wait_until


def run_cli(procs, *argv, input=None, timeout=30):
    return subprocess.run([sys.executable, "-m", "r1det", *argv], env=procs.env, input=input,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def blobber(procs, node):
    return procs.module("blobber", node=node)


def test_rpc_console_piped(procs, blobber):
    out = run_cli(procs, "rpc", "/blobber/rpc", input="help\nset min_area 42\nbogus\n")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0] == "Response: ok commands:"
    assert "Response: ok min_area = 42" in lines
    assert any(line.startswith("Response: fail unknown command 'bogus'") for line in lines)
    assert ">>" not in out.stdout  # no prompt when piped
    one = run_cli(procs, "rpc", "/blobber/rpc", "set", "max_area", "900")
    assert one.stdout.strip() == "Response: ok max_area = 900"
    missing = run_cli(procs, "rpc", "/nobody/rpc", "help")
    assert missing.returncode == 2 and "no RPC port /nobody/rpc" in missing.stderr


class Terminal:
    """Reads a pty master: ``expect`` returns the output up to and including ``needle``."""

    def __init__(self, fd: int) -> None:
        self.fd, self.buf = fd, b""

    def expect(self, needle: bytes, timeout: float = 20.0) -> bytes:
        deadline = time.monotonic() + timeout
        while needle not in self.buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"did not see {needle!r} in {self.buf!r}")
            r, _, _ = select.select([self.fd], [], [], left)
            if r:
                try:
                    self.buf += os.read(self.fd, 4096)
                except OSError:
                    break
        i = self.buf.index(needle) + len(needle)
        out, self.buf = self.buf[:i], self.buf[i:]
        return out


def test_rpc_console_interactive_on_a_pty(procs, blobber, tmp_path):
    env = dict(procs.env, HOME=str(tmp_path))
    fd, slave = pty.openpty()
    # subprocess (fork + exec at once), never a bare fork: this process has a Zenoh session open.
    proc = subprocess.Popen([sys.executable, "-m", "r1det", "rpc", "/blobber/rpc"], env=env, stdin=slave,
                            stdout=slave, stderr=slave, start_new_session=True)
    os.close(slave)
    term = Terminal(fd)
    try:
        term.expect(b">> ")
        os.write(fd, b"set near 0.3\r")
        assert b"Response: ok near = 0.3" in term.expect(b"near = 0.3")
        term.expect(b">> ")
        os.write(fd, b"help\r")
        assert b"quit" in term.expect(b"set <param> <value>")
        term.expect(b">> ")
        os.write(fd, b"\x04")  # Ctrl-D leaves
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(fd)
    assert "set near 0.3" in (tmp_path / ".r1det_rpc_history").read_text()  # history kept


def test_read_and_write_tools(procs, node, blobber):
    # write: typed lines (Joints as "name value" pairs) reach an input port
    joints_in = node.in_port("/t/joints:i", Joints, strict=True)
    wait_until(lambda: any(p.name == "/t/joints:i" for p in list_ports(node)), what="port visible")
    out = run_cli(procs, "write", "/t/joints:i", input="neck_pitch 0.25 neck_yaw -0.1\nnot-even\n")
    assert out.returncode == 1 and "name value" in out.stderr  # the bad line is reported, the good one sent
    msg = joints_in.read(timeout=5)
    assert msg is not None and msg.as_dict() == {"neck_pitch": 0.25, "neck_yaw": -0.1}
    # read: one text line per message, with the envelope
    pub = node.out_port("/t/dets:o", Detections)
    reader = subprocess.Popen([sys.executable, "-m", "r1det", "read", "/t/dets:o", "--count", "2"], env=procs.env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_until(lambda: pub.has_readers(), what="reader connected")
    for i in range(2):
        pub.write(Detections(seq=10 + i, stamp=5.0, image_seq=3, boxes=[[1, 2, 3, 4]], scores=[0.5], labels=["mug"]))
        time.sleep(0.05)
    out_text, err = reader.communicate(timeout=20)
    assert reader.returncode == 0, err
    assert out_text.splitlines() == [
        "[10 5.000000] Detections image_seq=3 n=1 (mug 0.50 1 2 3 4)",
        "[11 5.000000] Detections image_seq=3 n=1 (mug 0.50 1 2 3 4)",
    ]


def test_ping(procs, blobber):
    out = run_cli(procs, "ping", "/blobExtractor/roi:o", "--count", "3")
    assert out.returncode == 0, out.stderr
    assert "out port of module blobber, type Detections" in out.stdout and "round trip" in out.stdout
    assert run_cli(procs, "ping", "/ghost:o").returncode == 1


def _descendants(pid: int) -> set[int]:
    """All live descendant pids of ``pid`` (read from /proc; no psutil needed)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                if fields[0] != "Z":
                    children.setdefault(int(fields[1]), []).append(int(entry))
            except (OSError, IndexError):
                continue
    out, todo = set(), [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.add(c)
            todo.append(c)
    return out


def test_launcher_starts_and_stops_an_app_of_three_modules(procs, node, tmp_path):
    frames = make_frames(tmp_path / "frames")
    manifest = tmp_path / "app.toml"
    manifest.write_text(f"""
[app]
name = "three"

[[modules]]
kind = "camera"
name = "cam"
[modules.config]
source = "{frames}"
rate = 20

[[modules]]
kind = "blobber"
restart = true

[[modules]]
kind = "camera"
name = "cam2"
[modules.config]
source = "{frames}"
prefix = "/cam2"

[[connections]]
from = "/camera/depthImage:o"
to = "/blobExtractor/depth:i"
""")
    launcher = subprocess.Popen([sys.executable, "-m", "r1det", "run", str(manifest)], env=procs.env,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        lines: list[str] = []

        def started():
            line = launcher.stdout.readline()
            lines.append(line)
            return line.startswith("application three")
        wait_until(started, 90, interval=0, what="launcher ready")
        table = [launcher.stdout.readline() for _ in range(4)]
        assert table[0].split()[:4] == ["MODULE", "KIND", "PID", "STATE"]
        assert {row.split()[0] for row in table[1:]} == {"cam", "blobber", "cam2"}
        assert all(row.split()[3] == "running" for row in table[1:])
        dets = node.in_port("/t/dets:i", Detections, connect=["/blobExtractor/roi:o"])
        assert dets.read(timeout=10) is not None  # the manifest's connection was made
        # a module that dies is reported and, with restart = true, restarted and reconnected
        blob_pid = int(next(r for r in table if r.startswith("blobber")).split()[2])
        os.kill(blob_pid, signal.SIGKILL)
        wait_until(lambda: "exited with code -9" in launcher.stdout.readline(), 30, interval=0, what="death reported")
        wait_until(lambda: "restarting blobber" in launcher.stdout.readline(), 30, interval=0, what="restart")
        drain(dets, what="detections of the killed blobber")
        assert dets.read(timeout=30) is not None  # detections flow again after the restart
        kids = _descendants(launcher.pid)
        assert len(kids) >= 3
        launcher.send_signal(signal.SIGINT)
        launcher.wait(timeout=20)
        assert launcher.returncode == 0
        wait_until(lambda: not any(os.path.exists(f"/proc/{k}") and _alive(k) for k in kids), 10, what="no strays")
        assert not any(p.module in ("cam", "blobber", "cam2") for p in list_ports(node))
    finally:
        if launcher.poll() is None:
            launcher.kill()


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False
