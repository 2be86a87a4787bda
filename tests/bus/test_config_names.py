"""Bus configuration (defaults, file, environment, overrides), the name→key mapping, module config parsing."""
from dataclasses import dataclass

import pytest

from r1det.bus import names
from r1det.bus.config import BusConfig, load_bus_config
from r1det.bus.router import router_config
from r1det.config import build_config, load_section, parse_overrides


def test_defaults_connect_to_local_router_without_multicast(tmp_path):
    cfg = load_bus_config(env={"HOME": str(tmp_path)})
    assert cfg.connect == ("tcp/127.0.0.1:7447",) and cfg.mode == "client" and not cfg.multicast
    z = cfg.to_zenoh()
    assert '"tcp/127.0.0.1:7447"' in z.get_json("connect/endpoints")
    assert z.get_json("scouting/multicast/enabled") == "false"


def test_file_then_environment_then_overrides(tmp_path):
    f = tmp_path / "bus.toml"
    f.write_text('[bus]\nconnect = ["tcp/10.0.0.2:7447"]\nnamespace = "lab"\nuser = "ann"\npassword = "pw"\n')
    env = {"R1DET_BUS_CONFIG": str(f)}
    cfg = load_bus_config(env=env)
    assert cfg.connect == ("tcp/10.0.0.2:7447",) and cfg.namespace == "lab" and cfg.user == "ann"
    assert '"ann"' in cfg.to_zenoh().get_json("transport/auth/usrpwd/user")
    cfg = load_bus_config(env={**env, "R1DET_CONNECT": "tcp/10.0.0.3:7447,tcp/10.0.0.4:7447",
                               "R1DET_NAMESPACE": "r1b"})
    assert cfg.connect == ("tcp/10.0.0.3:7447", "tcp/10.0.0.4:7447") and cfg.namespace == "r1b"
    assert load_bus_config(env=env, namespace="cli").namespace == "cli"


def test_a_routers_users_file_and_federation_endpoints(tmp_path):
    cfg = load_bus_config(env={"HOME": str(tmp_path), "R1DET_USERS_FILE": "/etc/r1det/users.txt"})
    assert cfg.users_file == "/etc/r1det/users.txt"
    assert cfg.to_zenoh().get_json("transport/auth/usrpwd/dictionary_file") == '"/etc/r1det/users.txt"'
    own, other = "tcp/127.0.0.1:7447", "tcp/10.0.0.2:7447"
    routed = router_config(BusConfig(listen=(own,), connect=(own, other)))
    assert routed.mode == "router" and routed.connect == (other,)  # never a connection to itself
    with pytest.raises(ValueError, match="also needs users_file"):
        router_config(BusConfig(listen=(own,), connect=(other,), user="laptop", password="pw"))
    assert router_config(BusConfig(connect=(other,), user="laptop", password="pw", users_file="u.txt")).user == "laptop"


def test_bad_settings_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="namespace"):
        BusConfig(namespace="a/b")
    with pytest.raises(ValueError, match="mode"):
        BusConfig(mode="server")
    with pytest.raises(ValueError, match="together"):
        BusConfig(user="x")
    f = tmp_path / "bus.toml"
    f.write_text('colour = "red"\n')
    with pytest.raises(ValueError, match="unknown bus settings"):
        load_bus_config(f, env={})
    with pytest.raises(FileNotFoundError):
        load_bus_config(tmp_path / "missing.toml", env={})


def test_name_mapping_is_one_documented_scheme():
    assert names.data_key("default", "/detection/dets:o") == "r1det/default/port/detection/dets:o"
    assert names.rpc_key("r1b", "/manager/rpc") == "r1det/r1b/rpc/manager/rpc"
    key = names.live_key("ns", "out", "Image", "sim", "/r1sim/head/rgbImage:o")
    assert names.parse_live_key(key) == names.PortInfo("/r1sim/head/rgbImage:o", "out", "Image", "sim")
    for bad in ("detection/dets:o", "/a b", "/a/*", "/", "/a//b", ""):
        with pytest.raises(ValueError):
            names.validate_port_name(bad)


@dataclass(frozen=True)
class _Cfg:
    rate: float = 1.0
    count: int = 2
    source: str = "0"
    flags: tuple[str, ...] = ()
    on: bool = False


def test_module_config_from_toml_and_overrides(tmp_path):
    f = tmp_path / "m.toml"
    f.write_text('[camera]\nrate = 5\nsource = "frames/"\n')
    values = load_section(f, "camera")
    values.update(parse_overrides(["count=7", "flags=a,b", "on=true", "source=/data/x"]))
    cfg = build_config(_Cfg, values)
    assert cfg == _Cfg(rate=5.0, count=7, source="/data/x", flags=("a", "b"), on=True)
    with pytest.raises(ValueError, match="expects int"):
        build_config(_Cfg, {"count": "many"})
    with pytest.raises(ValueError, match="unknown settings"):
        build_config(_Cfg, {"colour": 1})
    with pytest.raises(ValueError, match="key=value"):
        parse_overrides(["novalue"])
    with pytest.raises(ValueError, match="no \\[blobber\\] table"):
        load_section(f, "blobber")


@pytest.mark.parametrize("module_cls, library_cls, key, value", [
    ("r1det.modules.blobber:BlobberConfig", "r1det.perception.blob:BlobConfig", "max_area", "12000"),
    ("r1det.modules.gaze:GazeModuleConfig", "r1det.perception.gaze:GazeConfig", "gain", "0.3"),
    ("r1det.modules.manager:ManagerModuleConfig", "r1det.manager.dialogue:DialogueConfig", "max_age", "1.5"),
    ("r1det.modules.detector:DetectorModuleConfig", "r1det.detection.service.service:DetectorServiceConfig",
     "train_frames", "90"),
])
def test_module_config_extends_its_library_config(module_cls, library_cls, key, value):
    """Every library setting is a module setting (same default), reaches the library object through
    ``library_config``, and is checked by the library's own rules when the module config is built."""
    import dataclasses
    import importlib

    from r1det.config import library_config

    def load(target):
        mod, _, name = target.partition(":")
        return getattr(importlib.import_module(mod), name)

    module, library = load(module_cls), load(library_cls)
    defaults = {f.name: f.default for f in dataclasses.fields(module)}
    for f in dataclasses.fields(library):
        assert defaults[f.name] == f.default, f.name
    cfg = build_config(module, parse_overrides([f"{key}={value}", "period=0.2"]))
    lib = library_config(library, cfg)
    assert type(lib) is library and getattr(lib, key) == type(getattr(lib, key))(value)
    assert cfg.period == 0.2
    with pytest.raises(ValueError):                       # the library's check
        build_config(module, {key: "-1"})
    with pytest.raises(ValueError, match="period"):       # the module's check
        build_config(module, {"period": "0"})
