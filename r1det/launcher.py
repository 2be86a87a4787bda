"""``r1det run ports/<app>.toml``: start an application, like yarpmanager.

Why one file of about 420 lines: the manifest's reading and checking and the supervisor that starts, watches
and restarts its processes share the manifest's types and one error style; apart, neither is a whole tool.

A manifest lists modules (kind, optional instance name, config table, restart policy) and the
connections between their ports::

    [app]
    name = "hello"

    [[modules]]
    kind = "camera"
    name = "camera"
    restart = true
    [modules.config]
    source = "frames/"

    [[connections]]
    from = "/camera/rgbImage:o"
    to = "/blobExtractor/depth:i"

Before it starts anything, the launcher checks the manifest against the modules' port tables
(:meth:`r1det.module.Module.ports`, built from each module's config): every connection must go from an
output port to an input port of a module of the manifest, carrying the same message type; each problem is
reported with the manifest line it is on (:func:`check_manifest`). Then it starts the router if none
answers, starts each module as its own process, waits until each module's RPC port is alive (the runtime
declares it last) and served by that process (its ``status`` ``pid``), makes the connections, prints a status
table, restarts modules that die when their manifest says so (re-making the connections), and on Ctrl-C
stops everything: SIGTERM, then SIGKILL for anything still alive after 3 s.
"""
from __future__ import annotations

import difflib
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from r1det.bus import Node, connect, list_ports
from r1det.bus.config import BusConfig
from r1det.bus.rpc import RpcError, parse_reply
from r1det.config import build_config
from r1det.files import FileError, parse_toml, read_text
from r1det.modules import MODULES, load_module_class
from r1det.portspec import PortSpec


class ManifestError(ValueError):
    """A manifest that cannot work: each line of the message names the manifest line of one problem."""


@dataclass(frozen=True)
class ModuleSpec:
    kind: str
    name: str
    config: dict[str, Any] = field(default_factory=dict)
    restart: bool = False

    @property
    def rpc_port(self) -> str:
        return self.config.get("rpc") or f"/{self.name}/rpc"


@dataclass(frozen=True)
class Manifest:
    name: str
    modules: tuple[ModuleSpec, ...]
    connections: tuple[tuple[str, str], ...]
    path: Path | None = None
    #: the line (1-based) of each connection's ``from`` in the file (0: unknown)
    connection_lines: tuple[int, ...] = ()

    def where(self, i: int) -> str:
        """``ports/demo.toml:57`` for connection ``i``."""
        line = self.connection_lines[i] if i < len(self.connection_lines) else 0
        return f"{self.path or self.name}{f':{line}' if line else ''}"


def resolve_manifest_path(path: str | Path) -> Path:
    """A manifest path as given, or one of the manifests shipped in the package's ``ports/``."""
    p = Path(path)
    if p.is_file():
        return p
    from r1det.resources import data_path

    shipped = data_path("ports") / p.name
    if shipped.is_file():
        return shipped
    shipped = data_path("ports") / f"{p.name}.toml"
    if shipped.is_file():
        return shipped
    raise FileNotFoundError(f"no manifest {path} (nor in the shipped ports/ folder)")


def _connection_lines(text: str) -> tuple[int, ...]:
    """The line of each ``[[connections]]`` table's ``from`` key (or of its header), in order."""
    lines, header = [], 0
    for n, line in enumerate(text.splitlines(), 1):
        if re.match(r"\s*\[\[\s*connections\s*\]\]", line):
            if header:
                lines.append(header)
            header = n
        elif header and re.match(r"\s*from\s*=", line):
            lines.append(n)
            header = 0
        elif header and re.match(r"\s*\[", line):  # another table before any 'from'
            lines.append(header)
            header = 0
    if header:
        lines.append(header)
    return tuple(lines)


def load_manifest(path: str | Path) -> Manifest:
    """The manifest in ``path`` (or the shipped ``ports/<path>.toml``).

    Raises:
        FileNotFoundError if there is no such manifest; :class:`~r1det.files.FileError` (a ValueError naming
        the file) if it is empty, truncated, garbled or of another kind (not UTF-8 TOML, no ``[[modules]]``,
        a key of the wrong type), or its modules are not what the launcher can start.
    """
    p = resolve_manifest_path(path)
    text = read_text(p, "manifest")
    data = parse_toml(text, p, "manifest")
    app = data.get("app", {})
    modules, connections = data.get("modules"), data.get("connections", [])
    if not isinstance(app, dict):
        raise FileError(p, "not a manifest: [app] must be a table")
    if not modules:
        raise FileError(p, "not a manifest: no [[modules]] (empty, truncated, or a file of another kind)")
    if not _tables(modules) or not _tables(connections):
        raise FileError(p, "not a manifest: [[modules]] and [[connections]] must be arrays of tables")
    mods = []
    for i, m in enumerate(modules):
        if "kind" not in m:
            raise FileError(p, f"module #{i} has no kind")
        if m["kind"] not in MODULES:
            raise FileError(p, f"unknown module kind {m['kind']!r}; known: {', '.join(sorted(MODULES))}")
        unknown = set(m) - {"kind", "name", "config", "restart"}
        if unknown:
            raise FileError(p, f"module #{i} has unknown keys {sorted(unknown)}")
        if not isinstance(m.get("name", ""), str) or not isinstance(m.get("config", {}), dict) \
                or not isinstance(m.get("restart", False), bool):
            raise FileError(p, f"module #{i}: name must be a string, config a table, restart true or false")
        mods.append(ModuleSpec(m["kind"], m.get("name", m["kind"]), dict(m.get("config", {})),
                               m.get("restart", False)))
    names = [m.name for m in mods]
    if len(set(names)) != len(names):
        raise FileError(p, f"module names must be unique, got {names}")
    conns = []
    for c in connections:
        if set(c) != {"from", "to"} or not all(isinstance(c[k], str) for k in c):
            raise FileError(p, f"a connection needs exactly 'from' and 'to' port names, got {c}")
        conns.append((c["from"], c["to"]))
    name = app.get("name", p.stem)
    return Manifest(name if isinstance(name, str) else p.stem, tuple(mods), tuple(conns), p, _connection_lines(text))


def _tables(value: Any) -> bool:
    return isinstance(value, list) and all(isinstance(v, dict) for v in value)


def module_ports(spec: ModuleSpec) -> tuple[PortSpec, ...]:
    """The port table of one module of a manifest, from its config (a bad config is a ManifestError)."""
    cls = load_module_class(spec.kind)
    try:
        config = build_config(cls.Config, {**spec.config, "name": spec.name})
    except (ValueError, TypeError) as e:
        raise ManifestError(f"module {spec.name} ({spec.kind}): bad configuration: {e}") from None
    return cls.ports(config)


def check_manifest(manifest: Manifest) -> None:
    """Raise :class:`ManifestError` unless every connection goes from an output port to an input port of
    the manifest's modules and both carry the same message type."""
    outs: dict[str, tuple[str, PortSpec]] = {}
    ins: dict[str, tuple[str, PortSpec]] = {}
    for spec in manifest.modules:
        for port in module_ports(spec):
            (outs if port.direction == "out" else ins)[port.name] = (spec.name, port)
    problems = []
    for i, (src, dst) in enumerate(manifest.connections):
        where = f"{manifest.where(i)}: connection {src} -> {dst}"
        bad = [_unknown(src, "output", outs, ins), _unknown(dst, "input", ins, outs)]
        if any(bad):
            problems.append(f"{where}: {'; '.join(b for b in bad if b)}")
            continue
        (src_mod, out), (dst_mod, inp) = outs[src], ins[dst]
        if out.msg_type is not inp.msg_type:
            problems.append(f"{where}: type mismatch: {src} ({src_mod}) writes {out.msg_type.TYPE}, "
                            f"{dst} ({dst_mod}) reads {inp.msg_type.TYPE}")
    if problems:
        raise ManifestError("\n".join(problems))


def _unknown(name: str, role: str, ports: dict, others: dict) -> str:
    if name in ports:
        return ""
    if name in others:
        return f"{name} is an {'input' if role == 'output' else 'output'} port of {others[name][0]}, not an {role}"
    close = difflib.get_close_matches(name, list(ports), n=1)
    hint = f" (did you mean {close[0]}?)" if close else f"; {role} ports: {', '.join(sorted(ports)) or 'none'}"
    return f"no {role} port {name} in the manifest's modules{hint}"


def _tcp_endpoint(endpoint: str) -> tuple[str, int] | None:
    proto, _, addr = endpoint.partition("/")
    if proto != "tcp":
        return None
    host, _, port = addr.rpartition(":")
    return host.strip("[]"), int(port)


def router_reachable(endpoint: str, timeout: float = 0.3) -> bool:
    hp = _tcp_endpoint(endpoint)
    if hp is None:
        return True  # not TCP: let Zenoh decide
    try:
        with socket.create_connection(hp, timeout=timeout):
            return True
    except OSError:
        return False


class _Child:
    def __init__(self, spec: ModuleSpec) -> None:
        self.spec = spec
        self.proc: subprocess.Popen | None = None
        self.restarts = 0
        self.state = "starting"


class Launcher:
    """Starts, watches and stops the processes of one manifest."""

    def __init__(self, manifest: Manifest, bus: BusConfig, out: TextIO = sys.stdout,
                 start_timeout: float = 120.0) -> None:
        self.manifest = manifest
        self.bus = bus
        self.out = out
        self.start_timeout = start_timeout
        self.children = [_Child(s) for s in manifest.modules]
        self.router: subprocess.Popen | None = None
        self.node: Node | None = None
        self._stop = threading.Event()
        self._print_lock = threading.Lock()

    # ------------------------------------------------------------ output
    def say(self, text: str) -> None:
        with self._print_lock:
            print(text, file=self.out, flush=True)

    def _pump(self, name: str, stream) -> None:
        for line in iter(stream.readline, ""):
            self.say(f"[{name}] {line.rstrip()}")
        stream.close()

    def _env(self) -> dict[str, str]:
        env = dict(os.environ)
        env["R1DET_CONNECT"] = ",".join(self.bus.connect)
        env["R1DET_NAMESPACE"] = self.bus.namespace
        env["R1DET_MODE"] = self.bus.mode
        env["PYTHONUNBUFFERED"] = "1"
        return env

    def _spawn(self, argv: list[str], name: str) -> subprocess.Popen:
        proc = subprocess.Popen([sys.executable, "-m", "r1det", *argv], env=self._env(), stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True,
                                start_new_session=True)
        threading.Thread(target=self._pump, args=(name, proc.stdout), daemon=True).start()
        return proc

    # ------------------------------------------------------------ start
    def ensure_router(self) -> None:
        endpoint = self.bus.connect[0] if self.bus.connect else None
        if endpoint is None or router_reachable(endpoint):
            return
        hp = _tcp_endpoint(endpoint)
        if hp is None or hp[0] not in ("127.0.0.1", "localhost", "::1", "0.0.0.0"):
            raise RuntimeError(f"no router answers at {endpoint}; start `r1det server` there")
        self.say(f"starting router on {endpoint}")
        self.router = self._spawn(["server", "--listen", endpoint], "server")
        deadline = time.monotonic() + 15
        while not router_reachable(endpoint):
            if self.router.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the router did not start on {endpoint}")
            time.sleep(0.05)

    def start_child(self, child: _Child) -> None:
        argv = ["module", child.spec.kind, "--name", child.spec.name]
        for key, value in child.spec.config.items():
            argv += ["--set", f"{key}={json.dumps(value)}"]
        child.proc = self._spawn(argv, child.spec.name)
        child.state = "starting"

    def wait_alive(self, children: list[_Child]) -> None:
        assert self.node is not None
        pending = {c.spec.rpc_port: c for c in children}
        deadline = time.monotonic() + self.start_timeout
        while pending:
            alive = {p.name for p in list_ports(self.node, timeout=1.0) if p.kind == "rpc"}
            for port in list(pending):
                child = pending[port]
                if port in alive and self._answers_as(child):
                    child.state = "running"
                    del pending[port]
                elif child.proc is not None and child.proc.poll() is not None:
                    child.state = f"exited({child.proc.returncode})"
                    raise RuntimeError(f"module {child.spec.name} exited with code {child.proc.returncode} "
                                       "while starting")
            if pending and time.monotonic() > deadline:
                raise RuntimeError(f"modules not alive after {self.start_timeout:g} s: "
                                   f"{', '.join(c.spec.name for c in pending.values())}")
            if pending:
                time.sleep(0.1)

    def _answers_as(self, child: _Child) -> bool:
        """Whether ``child``'s RPC port is served by its current process (``status`` names its ``pid``). A
        killed module's port may still be listed for a moment, until the router notices its session died:
        taken as the restarted module's, its connections were made before the new one's ports existed."""
        assert self.node is not None and child.proc is not None
        try:
            reply = parse_reply(self.node.rpc_client(child.spec.rpc_port, timeout=2.0).call("status"))
            return reply.ok and reply.json().get("pid") == child.proc.pid
        except (RpcError, ValueError, AttributeError):
            return False

    def make_connections(self) -> bool:
        assert self.node is not None
        ok = True
        for src, dst in self.manifest.connections:
            result = connect(self.node, src, dst)
            if not result.get("ok"):
                ok = False
                self.say(f"connection {src} -> {dst} failed: {result.get('error')}")
        return ok

    def status_table(self) -> str:
        rows = [("MODULE", "KIND", "PID", "STATE", "RESTARTS", "RPC")]
        for c in self.children:
            rows.append((c.spec.name, c.spec.kind, str(c.proc.pid if c.proc else "-"), c.state,
                         str(c.restarts), c.spec.rpc_port))
        widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        return "\n".join("  ".join(v.ljust(w) for v, w in zip(r, widths)).rstrip() for r in rows)

    def start(self) -> None:
        check_manifest(self.manifest)  # before anything is started
        self.ensure_router()
        self.node = Node(f"launcher-{os.getpid()}", self.bus)
        for child in self.children:
            self.start_child(child)
        self.wait_alive(self.children)
        conns_ok = self.make_connections()
        self.say(f"application {self.manifest.name}: {len(self.children)} modules, "
                 f"{len(self.manifest.connections)} connections{'' if conns_ok else ' (some failed)'}")
        self.say(self.status_table())

    # ------------------------------------------------------------ watch
    def watch_once(self) -> None:
        for child in self.children:
            if child.proc is None or child.proc.poll() is None or child.state.startswith("exited"):
                continue
            code = child.proc.returncode
            child.state = f"exited({code})"
            self.say(f"module {child.spec.name} exited with code {code}")
            if child.spec.restart and not self._stop.is_set():
                child.restarts += 1
                self.say(f"restarting {child.spec.name} (restart #{child.restarts})")
                self.start_child(child)
                try:
                    self.wait_alive([child])
                    self.make_connections()
                    self.say(self.status_table())
                except RuntimeError as e:
                    self.say(str(e))

    # ------------------------------------------------------------ stop
    def stop(self) -> None:
        self._stop.set()
        procs = [c.proc for c in self.children if c.proc is not None and c.proc.poll() is None]
        for p in procs:
            p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 3.0
        for p in procs:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for c in self.children:
            if c.proc is not None:
                c.state = f"stopped({c.proc.returncode})"
        if self.node is not None:
            self.node.close()
            self.node = None
        if self.router is not None:
            self.router.send_signal(signal.SIGTERM)
            try:
                self.router.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                self.router.kill()
                self.router.wait()
            self.router = None

    def watch(self, duration: float | None = None) -> None:
        """Restart dead modules (see :meth:`watch_once`) until Ctrl-C / SIGTERM or ``duration`` seconds."""
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: self._stop.set())
        t_end = None if duration is None else time.monotonic() + duration
        while not self._stop.wait(0.5):
            self.watch_once()
            if t_end is not None and time.monotonic() > t_end:
                break

    def run(self, duration: float | None = None) -> int:
        """Start, watch until Ctrl-C / SIGTERM / ``duration`` seconds, stop. Returns an exit code."""
        code = 0
        try:
            self.start()
            self.watch(duration)
        except (RuntimeError, ManifestError) as e:
            self.say(f"error: {e}")
            code = 1
        finally:
            self.say("stopping...")
            self.stop()
            self.say(self.status_table())
        return code
