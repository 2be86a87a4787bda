"""Network configuration of a bus session: the one place that reads the environment.

Every r1det process opens one Zenoh session. By default it is a *client* of a local router
(`r1det server`) at ``tcp/127.0.0.1:7447`` with multicast scouting off, because multicast is
unreliable in containers and on robot networks. Everything is configurable, from (later wins):

1. the defaults below;
2. a TOML file: ``$R1DET_BUS_CONFIG`` or ``~/.config/r1det/bus.toml`` (table ``[bus]`` or top level);
3. environment variables ``R1DET_CONNECT`` (comma-separated endpoints), ``R1DET_LISTEN``,
   ``R1DET_MODE`` (client | peer | router), ``R1DET_NAMESPACE``, ``R1DET_USER``, ``R1DET_PASSWORD``,
   ``R1DET_USERS_FILE``;
4. explicit overrides given by the caller (command-line flags ``--connect``/``--namespace``...).

Example file for a robot network with TLS and a password::

    [bus]
    connect = ["tls/r1-head.local:7447"]
    namespace = "r1-lab2"
    user = "annotator"
    password = "secret"
    tls_root_ca = "/etc/r1det/ca.pem"

and for the robot's router (``r1det server --bus-config router.toml``), which admits only the sessions
whose user and password are lines ``user:password`` of its users file::

    [bus]
    listen = ["tls/0.0.0.0:7447"]
    users_file = "/etc/r1det/users.txt"
    tls_cert = "/etc/r1det/r1-head.pem"
    tls_key = "/etc/r1det/r1-head.key"
"""
from __future__ import annotations

import dataclasses
import json
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import platformdirs
import zenoh

from r1det.files import FileError, read_toml

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
_NAMESPACE_RE = re.compile(r"^[A-Za-z0-9_.\-]+$")
_MODES = ("client", "peer", "router")


@dataclass(frozen=True)
class BusConfig:
    """How a process joins the bus.

    Attributes:
        connect: Zenoh endpoints to connect to (``tcp/host:port``, ``tls/host:port``...).
        listen: endpoints to listen on (routers, or peers that accept connections).
        mode: Zenoh session mode: ``client`` (default), ``peer`` or ``router``.
        namespace: first key chunk after ``r1det/``: two robots on one network use two namespaces.
        user, password: Zenoh user/password authentication (both or neither): the credentials this
            session gives the router it connects to.
        users_file: a router's credentials file, one ``user:password`` line per admitted user: with it,
            a session that does not give one of them is refused. A router that connects to a protected
            router gives its own ``user``/``password`` there, and needs a users file too (Zenoh applies
            user/password to every link of a session, so without one it would refuse every client).
        tls_root_ca: path of the CA certificate that authenticates ``tls/`` endpoints.
        tls_cert, tls_key: this side's certificate and key (a TLS listener needs them).
        multicast: enable multicast scouting (off by default).
        max_payload: largest message a port accepts, in bytes; bigger ones are dropped and counted.
    """

    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    listen: tuple[str, ...] = ()
    mode: str = "client"
    namespace: str = "default"
    user: str | None = None
    password: str | None = None
    users_file: str | None = None
    tls_root_ca: str | None = None
    tls_cert: str | None = None
    tls_key: str | None = None
    multicast: bool = False
    max_payload: int = 64 * 1024 * 1024

    def __post_init__(self) -> None:
        if self.mode not in _MODES:
            raise ValueError(f"bus mode must be one of {_MODES}, got {self.mode!r}")
        if not _NAMESPACE_RE.match(self.namespace):
            raise ValueError(f"bus namespace must match [A-Za-z0-9_.-]+, got {self.namespace!r}")
        if (self.user is None) != (self.password is None):
            raise ValueError("bus user and password must be given together")
        if self.max_payload <= 0:
            raise ValueError("max_payload must be positive")
        for ep in (*self.connect, *self.listen):
            if "/" not in ep:
                raise ValueError(f"endpoint {ep!r} must look like tcp/127.0.0.1:7447")

    def replace(self, **changes: Any) -> BusConfig:
        """A copy with some fields changed (None values are ignored)."""
        changes = {k: v for k, v in changes.items() if v is not None}
        for key in ("connect", "listen"):
            if key in changes and isinstance(changes[key], str):
                changes[key] = _split_endpoints(changes[key])
            if key in changes:
                changes[key] = tuple(changes[key])
        return dataclasses.replace(self, **changes)

    def to_zenoh(self) -> zenoh.Config:
        """The zenoh.Config this describes."""
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast))
        usrpwd: dict[str, str] = {}
        if self.user is not None and self.password is not None:
            usrpwd.update(user=self.user, password=self.password)
        if self.users_file:
            usrpwd["dictionary_file"] = self.users_file
        if usrpwd:
            conf.insert_json5("transport/auth/usrpwd", json.dumps(usrpwd))
        tls: dict[str, Any] = {}
        if self.tls_root_ca:
            tls["root_ca_certificate"] = self.tls_root_ca
        if self.tls_cert:
            tls["listen_certificate"] = self.tls_cert
            tls["connect_certificate"] = self.tls_cert
        if self.tls_key:
            tls["listen_private_key"] = self.tls_key
            tls["connect_private_key"] = self.tls_key
        if tls:
            conf.insert_json5("transport/link/tls", json.dumps(tls))
        return conf


def _split_endpoints(text: str) -> tuple[str, ...]:
    return tuple(e.strip() for e in text.split(",") if e.strip())


def _from_mapping(base: BusConfig, data: Mapping[str, Any]) -> BusConfig:
    known = {f.name for f in dataclasses.fields(BusConfig)}
    unknown = set(data) - known
    if unknown:
        raise ValueError(f"unknown bus settings {sorted(unknown)}; known: {sorted(known)}")
    return base.replace(**dict(data))


def default_config_path(env: Mapping[str, str] | None = None) -> Path:
    env = os.environ if env is None else env
    if env.get("R1DET_BUS_CONFIG"):
        return Path(env["R1DET_BUS_CONFIG"])
    return Path(env.get("XDG_CONFIG_HOME", Path.home() / ".config")) / "r1det" / "bus.toml"


def load_bus_config(
    path: str | Path | None = None,
    env: Mapping[str, str] | None = None,
    **overrides: Any,
) -> BusConfig:
    """Build the BusConfig from defaults, file, environment and overrides (in that order)."""
    env = os.environ if env is None else env
    cfg = BusConfig()
    file = Path(path) if path else default_config_path(env)
    if file.exists():
        data = read_toml(file, "bus config")
        table = data.get("bus", data)
        if not isinstance(table, dict):
            raise FileError(file, f"not a bus config file: 'bus' must be a table, got {table!r}")
        try:
            cfg = _from_mapping(cfg, table)
        except (ValueError, TypeError) as e:
            raise FileError(file, f"bad bus config: {e}") from None
    elif path:
        raise FileNotFoundError(f"bus config file {file} does not exist")
    env_map = {
        "R1DET_CONNECT": "connect",
        "R1DET_LISTEN": "listen",
        "R1DET_MODE": "mode",
        "R1DET_NAMESPACE": "namespace",
        "R1DET_USER": "user",
        "R1DET_PASSWORD": "password",
        "R1DET_USERS_FILE": "users_file",
    }
    cfg = cfg.replace(**{field_: env[var] for var, field_ in env_map.items() if env.get(var)})
    return cfg.replace(**overrides)


def data_home(env: Mapping[str, str] | None = None) -> Path:
    """Where modules keep models and datasets: ``$R1DET_DATA`` if set, else the platform's user data
    folder from ``platformdirs`` (Linux: ``$XDG_DATA_HOME/r1det``, i.e. ``~/.local/share/r1det``; macOS:
    ``~/Library/Application Support/r1det``; Windows: ``%LOCALAPPDATA%\\r1det``). ``env`` (default
    ``os.environ``) is where ``R1DET_DATA`` is looked up; platformdirs reads the process environment."""
    env = os.environ if env is None else env
    if env.get("R1DET_DATA"):
        return Path(env["R1DET_DATA"])
    return platformdirs.user_data_path("r1det", appauthor=False)
