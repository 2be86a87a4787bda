"""Read detections and call RPC from a plain Zenoh client: no r1det import, only ``zenoh`` and ``msgpack``.

    python examples/plain_zenoh_client.py --port /detection/dets:o --count 5 --call status --rpc /detector/rpc

What a program in another language does to talk to r1det, following docs/bus.md: subscribe to the output
port's key ``r1det/<namespace>/port/<port name without its leading slash>``, decode each payload
(``u32`` little-endian N, N bytes of a msgpack map, then the arrays' raw bytes), and send RPC lines as
Zenoh queries on ``r1det/<namespace>/rpc/<port name>`` (UTF-8 text in, one UTF-8 text reply out).
Prints one line per message, ``seq image_seq n label score x1 y1 x2 y2 ...``, then the RPC reply.
"""
from __future__ import annotations

import argparse
import json
import queue
import struct

import msgpack
import zenoh

FLOAT32 = ("boxes", "scores")


def decode(payload: bytes) -> dict:
    """An r1det message as a dict (``_t`` its type, ``seq``, ``stamp``, the type's fields); the float32 arrays
    become flat lists, row after row."""
    (n,) = struct.unpack_from("<I", payload)
    msg = msgpack.unpackb(payload[4:4 + n])
    buffers, offset = [], 4 + n
    for length in msg.pop("_oob"):  # the arrays' byte lengths, in order after the map
        buffers.append(payload[offset:offset + length])
        offset += length
    for key, value in msg.items():
        if isinstance(value, dict) and "oob" in value:  # an array: {"shape": [...], "oob": buffer index}
            raw = buffers[value["oob"]]
            if key in FLOAT32:  # Detections' boxes [N, 4] and scores [N]
                msg[key] = list(struct.unpack(f"<{len(raw) // 4}f", raw))
            else:  # other types' arrays (docs/bus.md lists each field's dtype), left as bytes here
                msg[key] = raw
    return msg


def session(connect: str) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("client"))  # through the router, like every r1det process
    conf.insert_json5("connect/endpoints", json.dumps(connect.split(",")))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--connect", default="tcp/127.0.0.1:7447", help="router endpoint (r1det's default)")
    p.add_argument("--namespace", default="default", help="the r1det namespace (R1DET_NAMESPACE)")
    p.add_argument("--port", default="/detection/dets:o", help="an output port carrying Detections")
    p.add_argument("--count", type=int, default=5, help="messages to print")
    p.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for each message and the reply")
    p.add_argument("--rpc", default="/detector/rpc", help="an RPC port")
    p.add_argument("--call", default="status", help="the RPC line to send")
    args = p.parse_args(argv)
    root = f"r1det/{args.namespace}"
    with session(args.connect) as s:
        inbox: queue.Queue = queue.Queue()
        sub = s.declare_subscriber(f"{root}/port{args.port}", lambda sample: inbox.put(sample.payload.to_bytes()))
        for _ in range(args.count):
            try:
                msg = decode(inbox.get(timeout=args.timeout))
            except queue.Empty:
                print(f"no message on {args.port} within {args.timeout} s")
                return 1
            b = msg["boxes"]
            dets = " ".join(f"{label} {msg['scores'][i]:.2f} {b[4 * i]:.0f} {b[4 * i + 1]:.0f} {b[4 * i + 2]:.0f} "
                            f"{b[4 * i + 3]:.0f}" for i, label in enumerate(msg["labels"]))
            print(f"{msg['_t']} {msg['seq']} {msg['image_seq']} {len(msg['labels'])} {dets}".rstrip(), flush=True)
        sub.undeclare()
        for reply in s.get(f"{root}/rpc{args.rpc}", payload=args.call, timeout=args.timeout):
            if reply.ok is not None:
                print(reply.ok.payload.to_string())
                return 0
        print(f"no reply from {args.rpc} within {args.timeout} s")
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
