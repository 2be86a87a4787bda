"""``r1det bench bus``: raw zenoh-python against r1det ports, between two processes, in one run.

Both sides are clients of the same router (``r1det server`` on a free loopback port, started here),
which is the default topology of an r1det application. A second process (``--role remote``) publishes
and serves; this process subscribes and measures:

* image throughput: 640×480 RGB (921,600 bytes) as fast as the publisher can send, FIFO, nothing lost;
* small-message latency p50/p99: one-way (a ~100-byte message at 200 Hz, stamped at send);
* image latency p50: one-way, 640×480 RGB at 30 Hz;
* RPC round trip p50: a short text request and reply.

Raw zenoh gets the same payloads and the same congestion control (BLOCK for images). Like the r1det
port, the raw publisher turns each numpy frame into bytes (``tobytes``), and the raw subscriber hands
samples to the application thread through Zenoh's own FIFO channel, where they become arrays
(``to_bytes`` + ``np.frombuffer``): both sides deliver a usable image to the application thread.
"""
from __future__ import annotations

import argparse
import json
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from r1det.bus import Detections, Image, Node
from r1det.bus.config import BusConfig

W, H = 640, 480
IMAGE_BYTES = W * H * 3
SMALL_BYTES = 100
RAW = "bench/raw"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _small_detections() -> Detections:
    return Detections(image_seq=0, boxes=np.array([[10, 20, 30, 40]], np.float32), scores=np.array([0.9], np.float32),
                      labels=["mug"], classes=["mug"])


# ------------------------------------------------------------------ remote side
def remote(bus: BusConfig) -> None:
    """Publishes and serves on command; runs until told to quit."""
    node = Node("bench-remote", bus)
    s = node.session
    raw_img = s.declare_publisher(f"{RAW}/img", congestion_control=zenoh.CongestionControl.BLOCK)
    raw_small = s.declare_publisher(f"{RAW}/small", congestion_control=zenoh.CongestionControl.BLOCK, express=True)
    r1_img = node.out_port("/bench/img:o", Image, strict=True)
    r1_small = node.out_port("/bench/small:o", Detections, strict=True)

    def echo(q: zenoh.Query) -> None:
        assert q.payload is not None  # the bench's queries carry a payload
        q.reply(q.key_expr, b"ok " + q.payload.to_bytes())
    raw_q = s.declare_queryable(f"{RAW}/rpc", echo)
    node.rpc_server("/bench/rpc", lambda line: "ok " + line)
    frame = np.random.default_rng(0).integers(0, 255, (H, W, 3), dtype=np.uint8)
    done = threading.Event()

    def control(query: zenoh.Query) -> None:
        assert query.payload is not None  # every control query names a command
        cmd, _, arg = query.payload.to_string().partition(" ")
        n = int(arg or 0)
        if cmd == "raw_images":
            for _ in range(n):
                raw_img.put(frame.tobytes())  # a raw user must turn each numpy frame into bytes
        elif cmd == "r1_images":
            for _ in range(n):
                r1_img.write(Image.rgb(frame))
        elif cmd in ("raw_small", "raw_image_latency"):
            period = 1 / 200 if cmd == "raw_small" else 1 / 30
            pad = b"\0" * ((SMALL_BYTES if cmd == "raw_small" else IMAGE_BYTES) - 8)
            pub = raw_small if cmd == "raw_small" else raw_img
            for _ in range(n):
                pub.put(struct.pack("d", time.time()) + pad)
                time.sleep(period)
        elif cmd == "r1_small":
            for _ in range(n):
                r1_small.write(_small_detections())
                time.sleep(1 / 200)
        elif cmd == "r1_image_latency":
            for _ in range(n):
                r1_img.write(Image.rgb(frame))
                time.sleep(1 / 30)
        elif cmd == "quit":
            done.set()
        query.reply(query.key_expr, b"done")

    ctl = s.declare_queryable(f"{RAW}/ctl", control)
    done.wait()
    time.sleep(0.1)
    ctl.undeclare()
    raw_q.undeclare()
    node.close()


# ------------------------------------------------------------------ measuring side
class _Bench:
    def __init__(self, bus: BusConfig) -> None:
        self.node = Node("bench", bus)
        self.s = self.node.session

    def ctl(self, command: str, timeout: float = 120.0) -> None:
        for r in self.s.get(f"{RAW}/ctl", payload=command, timeout=timeout):
            if r.ok is not None:
                return
        raise RuntimeError(f"remote did not answer {command!r}")

    def _raw_collect(self, key: str, n: int, command: str, stamp: bool) -> list[float]:
        # The raw user's own hand-off: Zenoh's FIFO channel, drained by the application thread, which
        # turns each payload into the array it needs (as the r1det port does).
        sub = self.s.declare_subscriber(key, zenoh.handlers.FifoChannel(max(n, 16)))
        time.sleep(0.3)  # subscription reaches the router; the remote's publisher then matches
        threading.Thread(target=self.ctl, args=(f"{command} {n}",), daemon=True).start()
        out: list[float] = []
        watchdog = threading.Timer(120, sub.undeclare)  # ends a blocked recv() if samples were lost
        watchdog.start()
        while len(out) < n:
            try:
                sample = sub.recv()
            except Exception:
                break
            data = sample.payload.to_bytes()
            if stamp:
                out.append(time.time() - struct.unpack_from("d", data)[0])
            else:
                _ = np.frombuffer(data, np.uint8).reshape(H, W, 3)
                out.append(time.perf_counter())
        watchdog.cancel()
        try:
            sub.undeclare()
        except Exception:  # already undeclared by the watchdog
            pass
        return out

    def _r1_collect(self, port: str, cls, n: int, command: str, stamp: bool) -> list[float]:
        inp = self.node.in_port(f"/bench/{command}:i", cls, strict=True, queue_size=max(n, 16), connect=[port])
        time.sleep(0.3)
        threading.Thread(target=self.ctl, args=(f"{command} {n}",), daemon=True).start()
        out: list[float] = []
        for _ in range(n):
            msg = inp.read(timeout=30)
            if msg is None:
                break
            out.append(time.time() - msg.stamp if stamp else time.perf_counter())
        inp.close()
        self.node.forget(inp)
        return out

    @staticmethod
    def rate(times: list[float]) -> float:
        return (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 else 0.0

    def rpc_raw(self, n: int) -> list[float]:
        out = []
        for i in range(n):
            t0 = time.perf_counter()
            for r in self.s.get(f"{RAW}/rpc", payload=f"ping {i}", timeout=5):
                assert r.ok is not None  # the echo server answers ok
                _ = r.ok.payload.to_bytes()
            out.append(time.perf_counter() - t0)
        return out

    def rpc_r1(self, n: int) -> list[float]:
        client = self.node.rpc_client("/bench/rpc", timeout=5)
        out = []
        for i in range(n):
            t0 = time.perf_counter()
            client.call(f"ping {i}")
            out.append(time.perf_counter() - t0)
        return out


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q)) if values else float("nan")


def run(images: int = 2000, small: int = 1000, image_latency: int = 120, rpc: int = 500,
        progress=print) -> dict:
    port = _free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    bus = BusConfig(connect=(endpoint,), namespace="bench")
    router = subprocess.Popen([sys.executable, "-m", "r1det", "server", "--listen", endpoint],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    remote_proc = None
    try:
        deadline = time.monotonic() + 15
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise RuntimeError("router did not start") from None
                time.sleep(0.05)
        remote_proc = subprocess.Popen([sys.executable, "-m", "r1det.bench.bus", "--role", "remote",
                                        "--connect", endpoint])
        b = _Bench(bus)
        deadline = time.monotonic() + 30
        while not any(r.ok for r in b.s.get(f"{RAW}/ctl", payload="noop", timeout=1)):
            if time.monotonic() > deadline:
                raise RuntimeError("remote did not start")
        res: dict = {"machine": {"cpus": __import__("os").cpu_count()},
                     "topology": "2 clients via 1 router, loopback TCP"}
        progress(f"[1/4] image throughput: {images} × 640x480 RGB, raw zenoh then r1det ports")
        raw_t = b._raw_collect(f"{RAW}/img", images, "raw_images", stamp=False)
        r1_t = b._r1_collect("/bench/img:o", Image, images, "r1_images", stamp=False)
        res["images_per_s"] = {"raw": b.rate(raw_t), "r1det": b.rate(r1_t), "received_raw": len(raw_t),
                               "received_r1det": len(r1_t), "sent": images}
        progress(f"[2/4] small-message latency: {small} messages at 200 Hz")
        raw_l = b._raw_collect(f"{RAW}/small", small, "raw_small", stamp=True)
        r1_l = b._r1_collect("/bench/small:o", Detections, small, "r1_small", stamp=True)
        res["small_latency_ms"] = {"raw_p50": _pct(raw_l, 50) * 1e3, "raw_p99": _pct(raw_l, 99) * 1e3,
                                   "r1det_p50": _pct(r1_l, 50) * 1e3, "r1det_p99": _pct(r1_l, 99) * 1e3}
        progress(f"[3/4] image latency: {image_latency} images at 30 Hz")
        raw_il = b._raw_collect(f"{RAW}/img", image_latency, "raw_image_latency", stamp=True)
        r1_il = b._r1_collect("/bench/img:o", Image, image_latency, "r1_image_latency", stamp=True)
        res["image_latency_ms"] = {"raw_p50": _pct(raw_il, 50) * 1e3, "r1det_p50": _pct(r1_il, 50) * 1e3}
        progress(f"[4/4] RPC round trip: {rpc} calls")
        b.rpc_raw(20), b.rpc_r1(20)  # warm-up
        res["rpc_ms"] = {"raw_p50": _pct(b.rpc_raw(rpc), 50) * 1e3, "r1det_p50": _pct(b.rpc_r1(rpc), 50) * 1e3}
        b.ctl("quit")
        b.node.close()
        ips = res["images_per_s"]
        res["ratio_images"] = ips["r1det"] / ips["raw"] if ips["raw"] else float("nan")
        res["targets"] = {
            "images_ratio>=0.7": res["ratio_images"] >= 0.7,
            "images_per_s>=1000": ips["r1det"] >= 1000,
            "rpc_p50<=1ms": res["rpc_ms"]["r1det_p50"] <= 1.0,
        }
        return res
    finally:
        if remote_proc is not None:
            try:
                remote_proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                remote_proc.kill()
        router.terminate()
        router.wait(timeout=5)


def format_table(res: dict) -> str:
    ips, sl, il, rpc = res["images_per_s"], res["small_latency_ms"], res["image_latency_ms"], res["rpc_ms"]
    rows = [
        ("measure", "raw zenoh", "r1det", "r1det/raw"),
        ("640x480 RGB images/s", f"{ips['raw']:.0f}", f"{ips['r1det']:.0f}", f"{res['ratio_images']:.2f}"),
        ("small msg latency p50 (ms)", f"{sl['raw_p50']:.3f}", f"{sl['r1det_p50']:.3f}",
         f"{sl['r1det_p50'] / sl['raw_p50']:.2f}"),
        ("small msg latency p99 (ms)", f"{sl['raw_p99']:.3f}", f"{sl['r1det_p99']:.3f}",
         f"{sl['r1det_p99'] / sl['raw_p99']:.2f}"),
        ("image latency p50 (ms)", f"{il['raw_p50']:.3f}", f"{il['r1det_p50']:.3f}",
         f"{il['r1det_p50'] / il['raw_p50']:.2f}"),
        ("RPC round trip p50 (ms)", f"{rpc['raw_p50']:.3f}", f"{rpc['r1det_p50']:.3f}",
         f"{rpc['r1det_p50'] / rpc['raw_p50']:.2f}"),
    ]
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(c.rjust(w) if j else c.ljust(w) for j, (c, w) in enumerate(zip(r, widths))) for r in rows]
    lines.insert(1, "-" * len(lines[0]))
    lines.append("")
    lines.append("targets: " + ", ".join(f"{k} {'PASS' if v else 'FAIL'}" for k, v in res["targets"].items()))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="r1det bench bus", description=__doc__.split("\n\n")[0])
    p.add_argument("--json", help="write the results to this JSON file")
    p.add_argument("--images", type=int, default=2000, help="images for the throughput test")
    p.add_argument("--small", type=int, default=1000, help="small messages for the latency test")
    p.add_argument("--latency-images", type=int, default=120, help="images for the image latency test")
    p.add_argument("--rpc", type=int, default=500, help="RPC calls")
    p.add_argument("--role", choices=["measure", "remote"], default="measure", help=argparse.SUPPRESS)
    p.add_argument("--connect", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.role == "remote":
        remote(BusConfig(connect=(args.connect,), namespace="bench"))
        return 0
    res = run(images=args.images, small=args.small, image_latency=args.latency_images, rpc=args.rpc)
    print(format_table(res))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))
        print(f"wrote {args.json}")
    return 0 if all(res["targets"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
