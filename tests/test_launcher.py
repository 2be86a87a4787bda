"""The launcher checks a manifest's connections against the modules' port tables before it starts
anything: a wrong port name, a wrong direction or a type mismatch is an error naming the manifest line.
Where no router answers on a loopback endpoint it starts one (as ``r1det demo`` does) and stops it after."""
from __future__ import annotations

import io
import json

import pytest

from r1det.bus import BusConfig, Node
from r1det.launcher import Launcher, ManifestError, check_manifest, load_manifest
from r1det.resources import data_path
from tests.helpers import connectable, free_port, make_frames

APP = """\
[app]
name = "wrong"

[[modules]]
kind = "camera"
[modules.config]
source = "frames/"

[[modules]]
kind = "blobber"
restart = true

[[modules]]
kind = "gaze"

[[connections]]
from = "/camera/depthImage:o"
to = "/blobExtractor/depth:i"

[[connections]]
from = "/camera/depthImage:o"    # line 21: an Image into a Joints port
to = "/gaze/joints:i"

[[connections]]
to = "/gaze/blob:i"              # 'to' first: the line of 'from' is reported
from = "/blobExtractor/roi"

[[connections]]
from = "/gaze/blob:i"
to = "/blobExtractor/roi:o"
"""


def test_the_shipped_demo_manifest_is_consistent():
    check_manifest(load_manifest(data_path("ports") / "demo.toml"))


def test_wrong_names_directions_and_types_name_the_manifest_line(tmp_path):
    path = tmp_path / "wrong.toml"
    path.write_text(APP)
    manifest = load_manifest(path)
    assert manifest.connection_lines == (17, 21, 26, 29)
    with pytest.raises(ManifestError) as e:
        check_manifest(manifest)
    lines = str(e.value).splitlines()
    assert lines == [
        (f"{path}:21: connection /camera/depthImage:o -> /gaze/joints:i: type mismatch: /camera/depthImage:o "
         "(camera) writes Image, /gaze/joints:i (gaze) reads Joints"),
        (f"{path}:26: connection /blobExtractor/roi -> /gaze/blob:i: no output port /blobExtractor/roi in the "
         "manifest's modules (did you mean /blobExtractor/roi:o?)"),
        (f"{path}:29: connection /gaze/blob:i -> /blobExtractor/roi:o: /gaze/blob:i is an input port of gaze, "
         "not an output; /blobExtractor/roi:o is an output port of blobber, not an input"),
    ]


def test_a_bad_manifest_starts_nothing(tmp_path):
    path = tmp_path / "wrong.toml"
    path.write_text(APP.replace('source = "frames/"', 'source = "frames/"\nrate = -1'))
    out = io.StringIO()
    # an endpoint where no router runs: the launcher would start one if it got that far
    launcher = Launcher(load_manifest(path), BusConfig(connect=("tcp/127.0.0.1:9",)), out=out)
    assert launcher.run() == 1
    assert "error: module camera (camera): bad configuration: rate must be positive" in out.getvalue()
    assert launcher.router is None and all(c.proc is None for c in launcher.children)
    assert "starting router" not in out.getvalue()


def test_without_a_router_the_launcher_starts_one_and_stops_it_after(tmp_path):
    frames = make_frames(tmp_path / "frames")
    path = tmp_path / "one.toml"
    path.write_text(f'[app]\nname = "one"\n\n[[modules]]\nkind = "camera"\n[modules.config]\nsource = "{frames}"\n')
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = BusConfig(connect=(endpoint,), namespace="test")
    out = io.StringIO()
    launcher = Launcher(load_manifest(path), bus, out=out)
    try:
        launcher.start()
        assert f"starting router on {endpoint}" in out.getvalue()
        with Node("probe", bus) as node:  # the module is a client of the router the launcher started
            assert node.rpc_client("/camera/rpc", timeout=10).ask("status")["module"] == "camera"
    finally:
        launcher.stop()
    assert launcher.router is None and not connectable(int(endpoint.rsplit(":", 1)[1])), out.getvalue()


def test_a_module_is_running_only_once_its_own_process_answers(bus, node):
    """A killed module's RPC port may stay listed until the router notices; the launcher must not take it for
    the restarted process (whose connections would be made before its ports exist): it asks ``status`` for
    the ``pid`` of the process it started."""
    import subprocess

    from r1det.launcher import ModuleSpec, _Child

    answer = {"pid": 1}  # the killed process's
    node.rpc_server("/camera/rpc", lambda line: "ok " + json.dumps(answer) if line == "status" else "fail")
    launcher = Launcher(load_manifest("demo"), bus, out=io.StringIO(), start_timeout=2.0)
    child = _Child(ModuleSpec("camera", "camera", {}))
    child.proc = subprocess.Popen(["sleep", "60"])
    try:
        launcher.node = Node("launcher-test", bus)
        with pytest.raises(RuntimeError, match="not alive after 2 s: camera"):
            launcher.wait_alive([child])
        answer["pid"] = child.proc.pid  # now served by the process the launcher started
        launcher.wait_alive([child])
        assert child.state == "running"
    finally:
        child.proc.kill()
        child.proc.wait()
        launcher.node.close()
