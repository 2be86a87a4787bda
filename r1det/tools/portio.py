"""``r1det read`` and ``r1det write``: print a port's messages, or send typed lines to a port."""
from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import fields
from typing import Any, TextIO

import numpy as np

from r1det.bus import Bottle, Image, Joints, Message, Node, connect, find_port, message_type


def format_message(msg: Message, as_json: bool = False) -> str:
    """One text line: ``[seq stamp] <summary>`` (or a JSON object with arrays summarised)."""
    if not as_json:
        return f"[{msg.seq} {msg.stamp:.6f}] {msg.summary()}"
    d: dict[str, Any] = {"type": msg.TYPE}
    for f in fields(msg):
        v = getattr(msg, f.name)
        if isinstance(v, np.ndarray):
            v = v.tolist() if v.size <= 4096 else f"<{v.dtype} array {list(v.shape)}>"
        elif isinstance(v, Message):
            v = v.summary()
        d[f.name] = v
    return json.dumps(d)


def read_port(node: Node, port: str, count: int = 0, as_json: bool = False, out: TextIO = sys.stdout,
              timeout: float | None = None) -> int:
    """Connect a reader to output port ``port`` and print each message (all of them, FIFO)."""
    info = find_port(node, port)
    if info is None or info.kind != "out":
        print(f"error: no output port {port} on the bus (see `r1det name list`)", file=sys.stderr)
        return 2
    reader = node.in_port(f"/read/{os.getpid()}:i", message_type(info.msg_type), strict=True, connect=[port])
    n = 0
    deadline = None if timeout is None else time.monotonic() + timeout
    while count <= 0 or n < count:
        left = None if deadline is None else deadline - time.monotonic()
        if left is not None and left <= 0:
            break
        msg = reader.read(timeout=0.5 if left is None else min(left, 0.5))
        if msg is None:
            continue
        print(format_message(msg, as_json), file=out, flush=True)
        n += 1
    return 0


def parse_line(cls: type[Message], line: str) -> Message:
    """A typed line → message: Bottle text for ``Bottle``; ``name value ...`` or JSON for ``Joints``;
    a JSON object of fields for others (``{"path": "x.png"}`` loads an Image from a file)."""
    line = line.strip()
    if cls is Bottle:
        return Bottle.parse(line)
    if cls is Joints and not line.startswith("{"):
        words = line.split()
        if len(words) % 2:
            raise ValueError("Joints lines are 'name value name value ...'")
        return Joints(names=words[0::2], positions=np.array([float(v) for v in words[1::2]]))
    d = json.loads(line)
    if not isinstance(d, dict):
        raise ValueError("expected a JSON object of message fields")
    if cls is Image and "path" in d:
        import cv2

        img = cv2.imread(d["path"], cv2.IMREAD_COLOR)
        if img is None:
            raise ValueError(f"cannot read image {d['path']}")
        return Image.rgb(img[:, :, ::-1].copy())
    known = {f.name for f in fields(cls)}
    bad = set(d) - known
    if bad:
        raise ValueError(f"unknown fields {sorted(bad)} for {cls.TYPE}; known: {sorted(known)}")
    return cls(**d)


def write_port(node: Node, port: str, lines: TextIO = sys.stdin, wait: float = 3.0) -> int:
    """Open a writer, connect it to input port ``port`` and send one message per line."""
    info = find_port(node, port)
    if info is None or info.kind != "in":
        print(f"error: no input port {port} on the bus (see `r1det name list`)", file=sys.stderr)
        return 2
    cls = message_type(info.msg_type)
    writer = node.out_port(f"/write/{os.getpid()}:o", cls, strict=True)
    result = connect(node, writer.name, port)
    if not result.get("ok"):
        print(f"error: {result.get('error')}", file=sys.stderr)
        return 2
    deadline = time.monotonic() + wait
    while not writer.has_readers() and time.monotonic() < deadline:
        time.sleep(0.01)
    interactive = lines.isatty()
    errors = 0
    for line in lines:
        if not line.strip():
            continue
        try:
            seq = writer.write(parse_line(cls, line))
        except (ValueError, TypeError) as e:
            errors += 1
            print(f"error: {e}", file=sys.stderr)
            continue
        if interactive:
            print(f"sent seq {seq}")
    time.sleep(0.2)  # let the last messages leave before the session closes
    return 1 if errors else 0
