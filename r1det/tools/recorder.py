"""``r1det record`` / ``r1det play``: streams to a folder and back, like yarpdatadumper/yarpdataplayer.

Layout of a recording ``D``::

    D/<port>/info.json      {"port": "/r1sim/head/rgbImage:o", "type": "Image"}
    D/<port>/data.log       one JSON line per message: {"n", "seq", "stamp", "t", "file" | "offset"+"size"}
    D/<port>/000000.png     rgb8 images, lossless PNG (a folder ``r1det module camera`` can play too)
    D/<port>/000000.depth.npy   depth32f images, float32 metres, lossless
    D/<port>/messages.bin   every other message, as its wire payload

``t`` is the receive time in seconds since the recording started; playback sleeps to reproduce those
intervals (divided by ``--rate``) and sends each message with its original ``seq`` and ``stamp`` on
its original port name.
"""
from __future__ import annotations

import argparse
import heapq
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, BinaryIO

import cv2
import numpy as np

from r1det.bus import Image, Message, Node, decode, encode, find_port, message_type


def port_dir_name(port: str) -> str:
    return port.strip("/").replace("/", "__")


class PortRecorder:
    """Writes the messages of one port into its folder (called on the port's callback thread)."""

    def __init__(self, root: Path, port: str, msg_type: str, t0: float) -> None:
        self.dir = root / port_dir_name(port)
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / "info.json").write_text(json.dumps({"port": port, "type": msg_type}))
        self.log = open(self.dir / "data.log", "a")
        self.bin: BinaryIO | None = None
        self.t0 = t0
        self.n = 0
        self.lock = threading.Lock()

    def write(self, msg: Message) -> None:
        with self.lock:
            entry: dict[str, Any] = {"n": self.n, "seq": msg.seq, "stamp": msg.stamp, "t": time.monotonic() - self.t0}
            if isinstance(msg, Image) and msg.encoding == "rgb8":
                name = f"{self.n:06d}.png"
                cv2.imwrite(str(self.dir / name), np.ascontiguousarray(msg.data[:, :, ::-1]))
                entry["file"] = name
            elif isinstance(msg, Image) and msg.encoding == "depth32f":
                name = f"{self.n:06d}.depth.npy"
                np.save(self.dir / name, np.asarray(msg.data))
                entry["file"] = name
            else:
                if self.bin is None:
                    self.bin = open(self.dir / "messages.bin", "ab")
                payload = encode(msg)
                entry["offset"], entry["size"] = self.bin.tell(), len(payload)
                self.bin.write(payload)
            self.log.write(json.dumps(entry) + "\n")
            self.n += 1

    def close(self) -> None:
        with self.lock:
            self.log.close()
            if self.bin is not None:
                self.bin.close()


def record(node: Node, ports: list[str], folder: Path, duration: float | None = None,
           stop: threading.Event | None = None, out=sys.stdout) -> dict[str, int]:
    """Record ``ports`` into ``folder`` until ``stop`` is set or ``duration`` seconds pass."""
    stop = stop or threading.Event()
    t0 = time.monotonic()
    recorders, inputs = [], []
    for i, port in enumerate(ports):
        info = find_port(node, port)
        if info is None or info.kind != "out":
            raise ValueError(f"no output port {port} on the bus (see `r1det name list`)")
        rec = PortRecorder(folder, port, info.msg_type, t0)
        inputs.append(node.in_port(f"/record/{os.getpid()}/{i}:i", message_type(info.msg_type), strict=True,
                                   connect=[port], callback=rec.write))
        recorders.append(rec)
    print(f"recording {len(ports)} ports into {folder}; Ctrl-C stops", file=out, flush=True)
    last = time.monotonic()
    while not stop.wait(0.2):
        if duration is not None and time.monotonic() - t0 >= duration:
            break
        if time.monotonic() - last > 2.0:
            last = time.monotonic()
            print("  " + "  ".join(f"{r.dir.name}: {r.n}" for r in recorders), file=out, flush=True)
    for inp in inputs:  # stop the callbacks before the files close
        inp.close()
        node.forget(inp)
    for r in recorders:
        r.close()
    return {r.dir.name: r.n for r in recorders}


def load_recording(folder: Path) -> list[tuple[float, int, str, str, dict, Path]]:
    """All entries of a recording, as (t, order, port, type, entry, port_dir), sorted by time."""
    items = []
    dirs = sorted(d for d in folder.iterdir() if (d / "info.json").is_file())
    if not dirs:
        raise ValueError(f"{folder} holds no recording (no */info.json)")
    for k, d in enumerate(dirs):
        info = json.loads((d / "info.json").read_text())
        with open(d / "data.log") as f:
            for line in f:
                e = json.loads(line)
                items.append((e["t"], k, info["port"], info["type"], e, d))
    heapq.heapify(items)
    return [heapq.heappop(items) for _ in range(len(items))]


def load_message(msg_type: str, entry: dict, port_dir: Path) -> Message:
    if "file" in entry:
        path = port_dir / entry["file"]
        if entry["file"].endswith(".npy"):
            msg: Message = Image.depth(np.load(path), seq=entry["seq"], stamp=entry["stamp"])
        else:
            bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if bgr is None:
                raise ValueError(f"cannot read {path}")
            msg = Image.rgb(np.ascontiguousarray(bgr[:, :, ::-1]), seq=entry["seq"], stamp=entry["stamp"])
        return msg
    with open(port_dir / "messages.bin", "rb") as f:
        f.seek(entry["offset"])
        return decode(f.read(entry["size"]), message_type(msg_type))


def play(node: Node, folder: Path, rate: float = 1.0, loop: bool = False, stop: threading.Event | None = None,
         wait_readers: float = 0.0, out=sys.stdout) -> int:
    """Publish a recording with its original timing (scaled by ``rate``). Returns messages sent."""
    if rate <= 0:
        raise ValueError("rate must be positive")
    stop = stop or threading.Event()
    entries = load_recording(folder)
    ports = {}
    for _, _, port, typ, _, _ in entries:
        if port not in ports:
            ports[port] = node.out_port(port, message_type(typ), strict=True)
    deadline = time.monotonic() + wait_readers
    while wait_readers and time.monotonic() < deadline and not all(p.has_readers() for p in ports.values()):
        time.sleep(0.02)
    print(f"playing {len(entries)} messages on {len(ports)} ports from {folder} at ×{rate:g}", file=out, flush=True)
    sent = 0
    while True:
        start = time.monotonic()
        t_first = entries[0][0]
        for t, _, port, typ, entry, d in entries:
            delay = start + (t - t_first) / rate - time.monotonic()
            if delay > 0 and stop.wait(delay):
                return sent
            if stop.is_set():
                return sent
            ports[port].write(load_message(typ, entry, d))
            sent += 1
        if not loop:
            return sent


def _bus_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--connect", help="bus endpoints, comma-separated")
    p.add_argument("--namespace", help="bus namespace")


def _node(args, who: str) -> Node:
    from r1det.bus.config import load_bus_config

    return Node(f"{who}-{os.getpid()}", load_bus_config(connect=args.connect, namespace=args.namespace))


def _stop_on_signals() -> threading.Event:
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


def record_main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="r1det record", description="Record output ports into a folder.")
    p.add_argument("--ports", nargs="+", required=True, help="output ports to record")
    p.add_argument("--dir", required=True, type=Path, help="folder to write")
    p.add_argument("--duration", type=float, help="stop after T seconds")
    _bus_args(p)
    args = p.parse_args(argv)
    stop = _stop_on_signals()
    with _node(args, "record") as node:
        try:
            counts = record(node, args.ports, args.dir, args.duration, stop)
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    print("recorded " + ", ".join(f"{k}: {v}" for k, v in counts.items()))
    return 0


def play_main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="r1det play", description="Play a recording back on its ports.")
    p.add_argument("--dir", required=True, type=Path, help="recording folder")
    p.add_argument("--rate", type=float, default=1.0, help="speed factor (2: twice as fast)")
    p.add_argument("--loop", action="store_true", help="play again and again")
    p.add_argument("--wait", type=float, default=2.0, help="seconds to wait for readers before starting")
    _bus_args(p)
    args = p.parse_args(argv)
    stop = _stop_on_signals()
    with _node(args, "play") as node:
        try:
            n = play(node, args.dir, args.rate, args.loop, stop, wait_readers=args.wait)
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    print(f"played {n} messages")
    return 0
