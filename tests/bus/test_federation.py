"""Two routers on loopback, the robot's and a laptop's (``r1det server --connect <robot>``): a client of the laptop
router sees the ports of a camera module on the robot router, reads its frames, calls its RPC, and so does the
CLI. With user/password authentication: the robot router admits only the sessions of its users file (the laptop
router among them), the laptop router only its own users; a session without the credentials is refused."""
from __future__ import annotations

import subprocess
import sys

import pytest

from r1det.bus import BusConfig, BusError, Image, Node, list_ports
from tests.helpers import (
    Processes,
    bus_file,
    free_port,
    make_frames,
    robot_and_laptop_routers,
    start_router,
    wait_until,
)

CAMERA_PORTS = {"/camera/rpc", "/camera/rgbImage:o", "/camera/depthImage:o"}


def sees_the_camera(node: Node) -> bool:
    return CAMERA_PORTS <= {p.name for p in list_ports(node, timeout=1.0)}


def check_the_camera_through(node: Node) -> None:
    """From ``node`` (a client of the other router): the camera's ports listed, a frame read, RPC answered."""
    wait_until(lambda: sees_the_camera(node), 20, 0.2, what="the camera's ports seen across the routers")
    rgb = node.in_port("/laptop/rgb:i", Image, connect=["/camera/rgbImage:o"])
    frame = wait_until(lambda: rgb.read(timeout=1.0), 20, what="a frame across the routers")
    assert frame.encoding == "rgb8" and frame.data.shape == (240, 320, 3)
    status = node.rpc_client("/camera/rpc", timeout=10).ask("status")
    assert status["module"] == "camera" and status["published"] > 0, status


def test_a_client_of_a_federated_router_reaches_the_robot_routers_modules(router, procs, node, tmp_path):
    laptop = start_router(procs, "--connect", router)
    procs.module("camera", f"source={make_frames(tmp_path / 'frames')}", "rate=30", node=node)
    with Node("laptop", BusConfig(connect=(laptop,), namespace="test")) as far:
        check_the_camera_through(far)
    # the command line of the laptop, as a user types it
    cli = [sys.executable, "-m", "r1det"]
    listed = subprocess.run([*cli, "name", "list", "--connect", laptop], env=procs.env, capture_output=True,
                            text=True, timeout=60)
    assert listed.returncode == 0, listed.stderr
    assert all(port in listed.stdout for port in CAMERA_PORTS), listed.stdout
    read = subprocess.run([*cli, "read", "/camera/rgbImage:o", "--count", "1", "--timeout", "20", "--connect",
                           laptop], env=procs.env, capture_output=True, text=True, timeout=60)
    assert read.returncode == 0 and "rgb8" in read.stdout, (read.stdout, read.stderr)
    rpc = subprocess.run([*cli, "rpc", "/camera/rpc", "status", "--connect", laptop], env=procs.env,
                         capture_output=True, text=True, timeout=60)
    assert rpc.returncode == 0 and rpc.stdout.startswith('Response: ok {"module": "camera"'), (rpc.stdout, rpc.stderr)


@pytest.fixture
def protected(tmp_path):
    """The robot router admitting robot and laptop; a camera module on it logged in as robot; the laptop router
    joining it as laptop and admitting annotator. Yields (robot endpoint, laptop endpoint, processes)."""
    procs = Processes("tcp/127.0.0.1:0", tmp_path)
    del procs.env["R1DET_CONNECT"]  # each router's own listen endpoint, or --connect, says where it is
    try:
        robot, laptop = robot_and_laptop_routers(procs, tmp_path)
        procs.module("camera", f"source={make_frames(tmp_path / 'frames')}", "rate=30")
        yield robot, laptop, procs
    finally:
        procs.stop_all()


def test_routers_with_passwords_admit_their_users_only(protected):
    robot, laptop, procs = protected
    with Node("annotator", BusConfig(connect=(laptop,), namespace="test", user="annotator", password="4nn0")) as far:
        check_the_camera_through(far)
    for endpoint, creds in ((robot, {}), (laptop, {}), (laptop, {"user": "annotator", "password": "wrong"}),
                            (laptop, {"user": "robot", "password": "r0b0t"})):  # the robot's user is not the laptop's
        with pytest.raises(BusError, match="cannot join the bus .* user/password"):
            Node("intruder", BusConfig(connect=(endpoint,), namespace="test", **creds))
    # the command line gives the same refusal, in one line
    out = subprocess.run([sys.executable, "-m", "r1det", "name", "list", "--connect", laptop],
                         env={**procs.env, "R1DET_USER": "", "R1DET_PASSWORD": ""}, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 3 and "user/password" in out.stderr and "Traceback" not in out.stderr, out.stderr


def test_a_router_with_a_password_but_no_users_file_is_refused_with_the_reason(tmp_path):
    procs = Processes("tcp/127.0.0.1:0", tmp_path)
    del procs.env["R1DET_CONNECT"]
    out = subprocess.run([sys.executable, "-m", "r1det", "server", "--listen", f"tcp/127.0.0.1:{free_port()}",
                          "--bus-config", bus_file(tmp_path / "bad.toml", user="laptop", password="x")],
                         env=procs.env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "also needs users_file" in out.stderr, (out.stdout, out.stderr)
