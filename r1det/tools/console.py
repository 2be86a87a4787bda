"""``r1det rpc /port``: the interactive RPC console (``yarp rpc``), also usable with piped stdin."""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import TextIO

from r1det.bus import Node, RpcError

HISTORY = Path(os.path.expanduser("~")) / ".r1det_rpc_history"


def print_reply(reply: str, out: TextIO) -> None:
    lines = reply.split("\n")
    print(f"Response: {lines[0]}", file=out)
    for extra in lines[1:]:
        print(extra, file=out)
    out.flush()


def rpc_console(node: Node, port: str, command: list[str] | None = None, timeout: float = 10.0,
                stdin: TextIO = sys.stdin, out: TextIO = sys.stdout) -> int:
    """Send ``command`` once, or read commands from ``stdin`` (prompt ``>>`` and history on a tty)."""
    client = node.rpc_client(port, timeout=timeout)
    if command:
        try:
            print_reply(client.call(" ".join(command)), out)
            return 0
        except RpcError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    interactive = stdin.isatty()
    if interactive:
        import readline

        try:
            readline.read_history_file(HISTORY)
        except OSError:
            pass
        print(f"RPC console for {port}; 'help' lists its commands, Ctrl-D leaves.", file=out)
    failures = 0
    try:
        while True:
            try:
                line = input(">> ") if interactive else stdin.readline()
            except EOFError:
                break
            if not interactive and line == "":
                break
            line = line.strip()
            if not line:
                continue
            try:
                print_reply(client.call(line), out)
            except RpcError as e:
                failures += 1
                print(f"error: {e}", file=sys.stderr if not interactive else out)
    except KeyboardInterrupt:
        print(file=out)
    finally:
        if interactive:
            import readline

            try:
                readline.write_history_file(HISTORY)
            except OSError:
                pass
    return 2 if failures and not interactive else 0
