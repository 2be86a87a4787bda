"""The one mapping from YARP-style port names to Zenoh key expressions.

A port name looks like YARP's: ``/detection/dets:o``: a leading slash, then one or more
segments of ``[A-Za-z0-9_.:\\-]``. Within namespace ``ns`` it maps to these keys:

====================  =========================================================
``r1det/ns/port/…``   data published by an output port (``/a/b:o`` → ``r1det/ns/port/a/b:o``)
``r1det/ns/rpc/…``    the queryable of an RPC server port
``r1det/ns/admin/…``  each port's admin queryable (``info``, ``connect``, ``disconnect``)
``r1det/ns/live/…``   liveliness tokens: ``live/<kind>/<type>/<module>/<port path>``
====================  =========================================================

Two robots sharing a network use two namespaces, so their ports never meet.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

ROOT = "r1det"
KINDS = ("in", "out", "rpc")
_PORT_RE = re.compile(r"^(/[A-Za-z0-9_.:\-]+)+$")
_TOKEN_RE = re.compile(r"^[A-Za-z0-9_.\-]+$")


def validate_port_name(name: str) -> str:
    """Return ``name`` if it is a valid port name, else raise ValueError."""
    if not isinstance(name, str) or not _PORT_RE.match(name):
        raise ValueError(
            f"invalid port name {name!r}: expected a YARP-style name such as /detection/dets:o "
            "(leading slash, segments of letters, digits and _ . : -)"
        )
    return name


def validate_token(what: str, value: str) -> str:
    if not _TOKEN_RE.match(value):
        raise ValueError(f"invalid {what} {value!r}: use letters, digits and _ . -")
    return value


def _path(name: str) -> str:
    return validate_port_name(name)[1:]


def data_key(namespace: str, port: str) -> str:
    return f"{ROOT}/{namespace}/port/{_path(port)}"


def rpc_key(namespace: str, port: str) -> str:
    return f"{ROOT}/{namespace}/rpc/{_path(port)}"


def admin_key(namespace: str, port: str) -> str:
    return f"{ROOT}/{namespace}/admin/{_path(port)}"


def live_key(namespace: str, kind: str, msg_type: str, module: str, port: str) -> str:
    if kind not in KINDS:
        raise ValueError(f"port kind must be one of {KINDS}, got {kind!r}")
    validate_token("message type", msg_type)
    validate_token("module name", module)
    return f"{ROOT}/{namespace}/live/{kind}/{msg_type}/{module}/{_path(port)}"


def live_selector(namespace: str) -> str:
    return f"{ROOT}/{namespace}/live/**"


@dataclass(frozen=True)
class PortInfo:
    """One live port, as announced by its liveliness token."""

    name: str
    kind: str
    msg_type: str
    module: str


def parse_live_key(key: str) -> PortInfo:
    """Inverse of :func:`live_key` (the namespace is not returned)."""
    parts = str(key).split("/")
    if len(parts) < 7 or parts[0] != ROOT or parts[2] != "live":
        raise ValueError(f"not an r1det liveliness key: {key!r}")
    return PortInfo(name="/" + "/".join(parts[6:]), kind=parts[3], msg_type=parts[4], module=parts[5])
