"""Access control on the bus: a router on TLS with a users file (certificates made by the test with ``trustme``)
admits a session that trusts its CA and gives a user's password; without the CA, with another CA, without the
password or with a wrong one the session is refused and can neither read nor write a port. Two robots on one
router are kept apart by namespace: each sees, reads and commands only its own ports."""
from __future__ import annotations

import pytest
import trustme

from r1det.bus import BusConfig, BusError, Image, Node, list_ports
from tests.helpers import Processes, connectable, free_port, make_frames, wait_until


def _pem(blob, path) -> str:
    blob.write_to_path(str(path))
    return str(path)


@pytest.fixture
def tls_robot(tmp_path):
    """A router on ``tls/localhost:<port>`` admitting user ``annotator``, and a camera module on it (over TLS,
    with its own user); yields (endpoint, the CA's PEM path, processes)."""
    ca = trustme.CA()
    cert = ca.issue_cert("localhost")
    ca_pem = _pem(ca.cert_pem, tmp_path / "ca.pem")
    cert_pem = _pem(cert.cert_chain_pems[0], tmp_path / "router.pem")
    key_pem = _pem(cert.private_key_pem, tmp_path / "router.key")
    (tmp_path / "users.txt").write_text("annotator:4nn0\ncamera:c4m\n")
    port = free_port()
    endpoint = f"tls/localhost:{port}"
    (tmp_path / "router.toml").write_text(
        f'[bus]\nlisten = ["{endpoint}"]\nusers_file = "{tmp_path / "users.txt"}"\n'
        f'tls_cert = "{cert_pem}"\ntls_key = "{key_pem}"\n')
    procs = Processes(endpoint, tmp_path)
    procs.env.pop("R1DET_CONNECT")
    try:
        router = procs.start("server", "--bus-config", str(tmp_path / "router.toml"))
        wait_until(lambda: router.poll() is None and connectable(port), 15, what="the TLS router")
        (tmp_path / "camera.toml").write_text(f'[bus]\nconnect = ["{endpoint}"]\nnamespace = "test"\n'
                                              f'user = "camera"\npassword = "c4m"\ntls_root_ca = "{ca_pem}"\n')
        procs.env["R1DET_BUS_CONFIG"] = str(tmp_path / "camera.toml")
        procs.module("camera", f"source={make_frames(tmp_path / 'frames')}", "rate=30")
        yield endpoint, ca_pem, procs
    finally:
        procs.stop_all()


def test_tls_and_passwords_admit_only_trusted_sessions_with_a_users_password(tls_robot, tmp_path):
    endpoint, ca_pem, _ = tls_robot
    good = BusConfig(connect=(endpoint,), namespace="test", user="annotator", password="4nn0", tls_root_ca=ca_pem)
    with Node("annotator", good) as node:
        wait_until(lambda: "/camera/rgbImage:o" in {p.name for p in list_ports(node, timeout=1.0)}, 20,
                   what="the camera's ports over TLS")
        rgb = node.in_port("/annotator/rgb:i", Image, connect=["/camera/rgbImage:o"])
        frame = wait_until(lambda: rgb.read(timeout=1.0), 20, what="a frame over TLS")
        assert frame.data.shape == (240, 320, 3)
    other_ca = _pem(trustme.CA().cert_pem, tmp_path / "other_ca.pem")
    refused = {"no password": BusConfig(connect=(endpoint,), namespace="test", tls_root_ca=ca_pem),
               "wrong password": good.replace(password="nope"),
               "another user's name": good.replace(user="intruder"),
               "no CA": BusConfig(connect=(endpoint,), namespace="test", user="annotator", password="4nn0"),
               "another CA": good.replace(tls_root_ca=other_ca),
               "plain tcp": good.replace(connect=(endpoint.replace("tls/", "tcp/"),), tls_root_ca=None)}
    for why, cfg in refused.items():
        with pytest.raises(BusError, match="cannot join the bus"):
            Node("intruder", cfg)
            pytest.fail(f"a session with {why} was admitted")


def sees_one_camera(node: Node, ns: str) -> bool:
    wait_until(lambda: "/camera/rpc" in {p.name for p in list_ports(node, timeout=1.0)}, 20, what=f"camera of {ns}")
    return sum(p.name == "/camera/rpc" for p in list_ports(node, timeout=1.0)) == 1


def frames_of(node: Node, ns: str, n: int) -> list[Image]:
    rgb = node.in_port("/viewer/rgb:i", Image, strict=True, connect=["/camera/rgbImage:o"])
    return [wait_until(lambda: rgb.read(timeout=1.0), 20, what=f"frame of {ns}") for _ in range(n)]


def test_two_robots_on_one_router_are_kept_apart_by_namespace(router, tmp_path):
    """Two cameras named alike, in namespaces r1a (320x240 frames) and r1b (160x120): each namespace's client
    lists only its robot's ports and reads only its frames; a pause sent in r1a leaves r1b streaming."""
    frames = make_frames(tmp_path / "frames")
    robots = {}
    for ns, size in (("r1a", (320, 240)), ("r1b", (160, 120))):
        p = Processes(router, tmp_path / ns)
        (tmp_path / ns).mkdir()
        p.env["R1DET_NAMESPACE"] = ns
        p.module("camera", f"source={frames}", "rate=30", f"width={size[0]}", f"height={size[1]}")
        robots[ns] = (p, size)
    try:
        for ns, (_, (w, h)) in robots.items():
            with Node("viewer", BusConfig(connect=(router,), namespace=ns)) as node:
                assert sees_one_camera(node, ns)
                shapes = {frame.data.shape for frame in frames_of(node, ns, 10)}
                assert shapes == {(h, w, 3)}, (ns, shapes)
        with Node("viewer", BusConfig(connect=(router,), namespace="r1a")) as node:
            assert node.rpc_client("/camera/rpc", timeout=10).call("pause").startswith("ok")
            assert node.rpc_client("/camera/rpc", timeout=10).ask("status")["paused"] is True
        with Node("viewer", BusConfig(connect=(router,), namespace="r1b")) as node:
            assert node.rpc_client("/camera/rpc", timeout=10).ask("status")["paused"] is False
            assert frames_of(node, "r1b", 3)[-1].data.shape == (120, 160, 3)  # still streaming
    finally:
        for p, _ in robots.values():
            p.stop_all()
