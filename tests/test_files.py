"""TOML files a user hands to r1det (a manifest, a module's ``--config``, the bus config) under damage:
missing, empty, cut in half, garbled bytes, a file of another kind. Each is an error whose one line starts
with the file's path and says what is wrong (:class:`r1det.files.FileError`, a ValueError), or a
FileNotFoundError naming it."""
from __future__ import annotations

from pathlib import Path

import pytest

from r1det.bus.config import load_bus_config
from r1det.config import load_section
from r1det.files import FileError, read_toml
from r1det.launcher import load_manifest
from r1det.resources import data_path, load_toml

MANIFEST = (data_path("ports") / "demo.toml").read_text()
CONFIG = '[camera]\nsource = "frames/"\nrate = 10.0\n'
BUS = '[bus]\nconnect = ["tcp/127.0.0.1:7447"]\nnamespace = "lab"\n'
PT = (data_path("models") / "offline_stage.pt").read_bytes()[:4096]


def damage(text: str, how: str) -> bytes:
    data = text.encode()
    return {"empty": b"", "half": data[: len(data) // 2], "garbled": data[:20] + b"\xff\xfe\x00\x81" + data[24:],
            "json": b'{"app": {"name": "x"}}', "torch file": PT}[how]


#: corruption -> what the message says after "<path>: "
SAYS = {
    "half": "TOML syntax error:",
    "garbled": "not UTF-8 text (byte 0xff at offset 20; garbled, or a binary file)",
    "json": "TOML syntax error: Invalid statement (at line 1, column 1)",
    "torch file": "not UTF-8 text",
}


def write(tmp_path: Path, text: str, how: str) -> Path:
    path = tmp_path / f"{how.replace(' ', '_')}.toml"
    path.write_bytes(damage(text, how))
    return path


@pytest.mark.parametrize("how", ["empty", *SAYS])
def test_a_damaged_manifest_names_the_file(tmp_path, how):
    path = write(tmp_path, MANIFEST, how)
    with pytest.raises(FileError) as e:
        load_manifest(path)
    says = "not a manifest: no [[modules]]" if how == "empty" else SAYS[how]
    assert str(e.value).startswith(f"{path}: ") and says in str(e.value), e.value
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("text, says", [
    (CONFIG, "not a manifest: no [[modules]] (empty, truncated, or a file of another kind)"),
    ('[modules]\nkind = "camera"\n', "not a manifest: [[modules]] and [[connections]] must be arrays of tables"),
    ('modules = ["camera"]\n', "must be arrays of tables"),
    ('app = 3\n[[modules]]\nkind = "camera"\n', "not a manifest: [app] must be a table"),
    ('[[modules]]\nkind = "camera"\nrestart = "yes"\n', "module #0: name must be a string, config a table"),
    ('[[modules]]\nkind = "camera"\n[[connections]]\nfrom = 1\nto = "/x:i"\n', "a connection needs exactly"),
    ('[[modules]]\nkind = "nosuch"\n', "unknown module kind 'nosuch'"),
])
def test_a_manifest_of_another_kind_or_shape_names_the_file(tmp_path, text, says):
    path = tmp_path / "app.toml"
    path.write_text(text)
    with pytest.raises(FileError, match=f"^{path}: ") as e:
        load_manifest(path)
    assert says in str(e.value), e.value


@pytest.mark.parametrize("how", SAYS)
def test_a_damaged_module_config_names_the_file(tmp_path, how):
    path = write(tmp_path, CONFIG, how)
    with pytest.raises(FileError) as e:
        load_section(path, "camera")
    assert str(e.value).startswith(f"{path}: ") and SAYS[how] in str(e.value), e.value


def test_module_config_edge_cases(tmp_path):
    assert load_section(write(tmp_path, CONFIG, "empty"), "camera") == {}  # an empty config sets nothing
    path = tmp_path / "app.toml"
    path.write_text(MANIFEST)
    with pytest.raises(FileError, match=f"^{path}: has no \\[camera\\] table"):  # a manifest given as config
        load_section(path, "camera")
    with pytest.raises(FileNotFoundError, match=f"no config file at {tmp_path / 'nope.toml'}"):
        load_section(tmp_path / "nope.toml", "camera")
    with pytest.raises(FileError, match=f"^{tmp_path}: cannot read the config file: Is a directory"):
        load_section(tmp_path, "camera")


@pytest.mark.parametrize("how", SAYS)
def test_a_damaged_bus_config_names_the_file(tmp_path, how):
    path = write(tmp_path, BUS, how)
    with pytest.raises(FileError) as e:
        load_bus_config(path, env={})
    assert str(e.value).startswith(f"{path}: ") and SAYS[how] in str(e.value), e.value
    # the default file (~/.config/r1det/bus.toml, or $R1DET_BUS_CONFIG) is read the same way
    with pytest.raises(FileError, match=f"^{path}: "):
        load_bus_config(env={"R1DET_BUS_CONFIG": str(path)})


def test_bus_config_of_another_shape_names_the_file(tmp_path):
    path = tmp_path / "bus.toml"
    assert load_bus_config(write(tmp_path, BUS, "empty"), env={}).namespace == "default"  # empty: defaults
    for text, says in [("bus = 3\n", "not a bus config file: 'bus' must be a table, got 3"),
                       ("[bus]\nnamespace = 3\n", "bad bus config:"),
                       (CONFIG, "bad bus config: unknown bus settings ['camera']")]:
        path.write_text(text)
        with pytest.raises(FileError, match=f"^{path}: ") as e:
            load_bus_config(path, env={})
        assert says in str(e.value), e.value
    with pytest.raises(FileNotFoundError, match="bus config file .*nope.toml does not exist"):
        load_bus_config(tmp_path / "nope.toml", env={})


def test_shipped_tables_given_by_path_name_the_file(tmp_path):
    path = write(tmp_path, "[states]\n", "garbled")  # e.g. a manager's state machine file
    with pytest.raises(FileError, match=f"^{path}: not a manager.toml file: not UTF-8 text"):
        load_toml(path, "fsm", "manager.toml")
    assert read_toml(data_path("fsm") / "manager.toml", "fsm")  # the shipped ones read
