"""The registry of live ports (``yarp name list``) and remote connection management.

Each port declares a liveliness token whose key carries its kind, message type and owning module
(see :mod:`r1det.bus.names`); a process that dies loses its tokens as soon as its session's transport
closes (at once for a killed process on TCP, at most one lease later otherwise).
"""
from __future__ import annotations

import json

from r1det.bus import names
from r1det.bus.names import PortInfo


def list_ports(node, timeout: float = 2.0) -> list[PortInfo]:
    """All live ports in the node's namespace, sorted by name."""
    found: dict[tuple[str, str], PortInfo] = {}
    for reply in node.session.liveliness().get(names.live_selector(node.namespace), timeout=timeout):
        if reply.ok is None:
            continue
        try:
            info = names.parse_live_key(str(reply.ok.key_expr))
        except ValueError:
            continue
        found[(info.name, info.kind)] = info
    return sorted(found.values(), key=lambda p: (p.name, p.kind))


def find_port(node, name: str, timeout: float = 2.0) -> PortInfo | None:
    names.validate_port_name(name)
    for info in list_ports(node, timeout):
        if info.name == name:
            return info
    return None


def admin(node, port: str, command: str, timeout: float = 3.0) -> dict:
    """Send an admin command (``info``, ``connect /a:o``, ``disconnect /a:o``) to a data port."""
    for reply in node.session.get(names.admin_key(node.namespace, port), payload=command, timeout=timeout):
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_string())
    return {"ok": False, "error": f"no port {port} on the bus (namespace {node.namespace!r})"}


def connect(node, source: str, target: str, timeout: float = 3.0) -> dict:
    """Make input port ``target`` listen to output port ``source`` (like ``yarp connect``).

    Checks that both exist and carry the same message type."""
    ports = {(p.name, p.kind): p for p in list_ports(node, timeout)}
    src, dst = ports.get((source, "out")), ports.get((target, "in"))
    if src is None:
        return {"ok": False, "error": f"no output port {source} on the bus"}
    if dst is None:
        return {"ok": False, "error": f"no input port {target} on the bus"}
    if src.msg_type != dst.msg_type:
        return {"ok": False, "error": f"{source} carries {src.msg_type} but {target} expects {dst.msg_type}"}
    return admin(node, target, f"connect {source}", timeout)


def disconnect(node, source: str, target: str, timeout: float = 3.0) -> dict:
    return admin(node, target, f"disconnect {source}", timeout)
