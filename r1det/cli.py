"""The ``r1det`` command: YARP-like tools, the router, modules, the launcher, benchmarks, the demo.

Bus flags (``--connect``, ``--listen``, ``--namespace``, ``--mode``, ``--bus-config``) follow the
sub-command (``r1det name list --connect tcp/10.0.0.2:7447``); without them the environment and
``~/.config/r1det/bus.toml`` decide
(see :mod:`r1det.bus.config`).

Every command and sub-command answers ``-h``/``--help``; help imports neither torch nor MuJoCo (each
command imports what it needs when it runs). Exit codes: 0 done, 1 failed, 2 wrong call (unknown command,
bad option or setting, missing file), 3 the bus cannot be joined (is ``r1det server`` running?), 130
interrupted.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from collections.abc import Callable

from r1det.cli_commands import DELEGATED, GROUPS
from r1det.process import prepare_process


class UsageError(Exception):
    """A wrong call found after parsing (a bad setting, a missing file): one line, exit code 2."""


def _bus_flags() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group("bus")
    g.add_argument("--connect", help="endpoints to connect to, comma-separated (default tcp/127.0.0.1:7447)")
    g.add_argument("--listen", help="endpoints to listen on, comma-separated")
    g.add_argument("--namespace", help="bus namespace (default 'default')")
    g.add_argument("--mode", choices=["client", "peer", "router"], help="Zenoh session mode")
    g.add_argument("--bus-config", help="bus TOML file (default $R1DET_BUS_CONFIG or ~/.config/r1det/bus.toml)")
    return p


def bus_config_from(args: argparse.Namespace):
    """The bus settings of the flags, the environment and the bus file; a missing or damaged file, or a bad
    value, is a :class:`UsageError` (the message names the file)."""
    from r1det.bus.config import load_bus_config

    try:
        return load_bus_config(args.bus_config, connect=args.connect, listen=args.listen,
                               namespace=args.namespace, mode=args.mode)
    except (ValueError, OSError) as e:
        raise UsageError(str(e)) from None


def _node(args: argparse.Namespace, who: str):
    from r1det.bus import Node

    return Node(f"{who}-{os.getpid()}", bus_config_from(args))


# ---------------------------------------------------------------- sub-commands
def cmd_server(args: argparse.Namespace) -> int:
    from r1det.bus.config import DEFAULT_ENDPOINT
    from r1det.bus.router import router_config, run_router

    cfg = bus_config_from(args)
    # Without --listen a router listens where the configuration's clients connect (by default the local
    # endpoint). It federates with every other router it is told to connect to: all --connect endpoints, and
    # those of the file or environment except the default loopback one (where its own clients would connect).
    if args.connect:
        cfg = cfg.replace(listen=cfg.listen or (DEFAULT_ENDPOINT,))
    else:
        cfg = cfg.replace(listen=cfg.listen or cfg.connect,
                          connect=tuple(e for e in cfg.connect if e != DEFAULT_ENDPOINT))
    try:
        cfg = router_config(cfg)
    except ValueError as e:
        print(f"r1det server: {e}", file=sys.stderr)
        return 2
    joined = f"; connected to {', '.join(cfg.connect)}" if cfg.connect else ""
    auth = "; sessions need a user of " + cfg.users_file if cfg.users_file else ""
    print(f"r1det server: router listening on {', '.join(cfg.listen)}{joined}{auth} (namespace-agnostic); "
          "Ctrl-C stops", flush=True)
    run_router(cfg)
    return 0


def cmd_name(args: argparse.Namespace) -> int:
    from r1det.bus import list_ports

    with _node(args, "name") as node:
        ports = [p for p in list_ports(node) if not p.module.startswith(("name-",))]
    rows = [("PORT", "KIND", "TYPE", "MODULE")] + [(p.name, p.kind, p.msg_type, p.module) for p in ports]
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
    print(f"{len(ports)} ports")
    return 0


def cmd_read(args: argparse.Namespace) -> int:
    from r1det.tools.portio import read_port

    with _node(args, "read") as node:
        try:
            return read_port(node, args.port, count=args.count, as_json=args.json, timeout=args.timeout)
        except KeyboardInterrupt:
            return 0


def cmd_write(args: argparse.Namespace) -> int:
    from r1det.tools.portio import write_port

    with _node(args, "write") as node:
        return write_port(node, args.port)


def cmd_rpc(args: argparse.Namespace) -> int:
    from r1det.tools.console import rpc_console

    if not args.command and sys.stdin.isatty():
        # readline must be loaded before the Zenoh session starts its threads: imported later, the
        # process hangs at exit (a Zenoh runtime thread outlives the main thread).
        import readline  # noqa: F401
    with _node(args, "rpc") as node:
        return rpc_console(node, args.port, args.command, timeout=args.timeout)


def cmd_connect(args: argparse.Namespace) -> int:
    from r1det.bus import connect, disconnect

    with _node(args, args.cmd) as node:
        fn = connect if args.cmd == "connect" else disconnect
        result = fn(node, args.source, args.target)
    if result.get("ok"):
        print(f"ok {args.cmd}ed {args.source} -> {args.target}")
        return 0
    print(f"fail {result.get('error')}", file=sys.stderr)
    return 1


def cmd_ping(args: argparse.Namespace) -> int:
    import json
    import time

    from r1det.bus import admin, find_port

    with _node(args, "ping") as node:
        info = find_port(node, args.port)
        if info is None:
            print(f"fail no port {args.port} on the bus", file=sys.stderr)
            return 1
        times = []
        for _ in range(args.count):
            t0 = time.perf_counter()
            result = admin(node, args.port, "info")
            times.append((time.perf_counter() - t0) * 1e3)
    if not result.get("ok"):
        print(f"fail {result.get('error')}", file=sys.stderr)
        return 1
    result.pop("ok")
    print(f"{args.port}: {info.kind} port of module {info.module}, type {info.msg_type}")
    print(f"round trip: min {min(times):.3f} ms, median {sorted(times)[len(times) // 2]:.3f} ms over {len(times)}")
    print(json.dumps(result))
    return 0


def cmd_module(args: argparse.Namespace) -> int:
    from r1det.config import build_config, load_section, parse_overrides
    from r1det.module import run_module
    from r1det.modules import load_module_class

    cls = load_module_class(args.kind)
    try:
        values = load_section(args.config, args.section or args.kind)
        values.update(parse_overrides(args.set or []))
        if args.name:
            values["name"] = args.name
        config = build_config(cls.Config, values)
    except (ValueError, TypeError, OSError) as e:
        raise UsageError(f"bad configuration for module {args.kind}: {e}") from None
    return run_module(cls, config, bus_config_from(args))


def cmd_run(args: argparse.Namespace) -> int:
    from r1det.launcher import Launcher, load_manifest

    try:
        manifest = load_manifest(args.manifest)
        launcher = Launcher(manifest, bus_config_from(args))
    except (ValueError, OSError) as e:
        raise UsageError(str(e)) from None
    return launcher.run(duration=args.duration)


# ---------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    bus = _bus_flags()
    p = argparse.ArgumentParser(prog="r1det",
                                description="On-line object detection for the R1 robot, over Zenoh ports.")
    p.add_argument("-v", "--verbose", action="store_true", help="log debug messages (must come first)")
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = p.add_subparsers(dest="cmd", metavar="COMMAND")

    s = sub.add_parser("server", parents=[bus],
                       help="run the bus router (like `yarp server`); --connect routers to federate with")
    s.set_defaults(func=cmd_server)

    s = sub.add_parser("name", parents=[bus], help="`r1det name list`: live ports")
    s.add_argument("what", choices=["list"])
    s.set_defaults(func=cmd_name)

    s = sub.add_parser("read", parents=[bus], help="print the messages of an output port")
    s.add_argument("port")
    s.add_argument("--count", type=int, default=0, help="stop after N messages (0: never)")
    s.add_argument("--timeout", type=float, default=None, help="stop after T seconds")
    s.add_argument("--json", action="store_true", help="one JSON object per message")
    s.set_defaults(func=cmd_read)

    s = sub.add_parser("write", parents=[bus], help="send typed lines from stdin to an input port")
    s.add_argument("port")
    s.set_defaults(func=cmd_write)

    s = sub.add_parser("rpc", parents=[bus], help="RPC console of a port (interactive or piped)")
    s.add_argument("port")
    s.add_argument("command", nargs="*", help="send this one command and exit")
    s.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for each reply")
    s.set_defaults(func=cmd_rpc)

    for name in ("connect", "disconnect"):
        s = sub.add_parser(name, parents=[bus], help=f"{name} an output port and an input port")
        s.add_argument("source")
        s.add_argument("target")
        s.set_defaults(func=cmd_connect)

    s = sub.add_parser("ping", parents=[bus], help="check that a port is alive and time a round trip")
    s.add_argument("port")
    s.add_argument("--count", type=int, default=5)
    s.set_defaults(func=cmd_ping)

    s = sub.add_parser("module", parents=[bus], add_help=False, help="run one module as this process",
                       description="Run one module as this process. `r1det module KIND --help` lists KIND's "
                                   "settings (for --set and the config file).")
    s.add_argument("-h", "--help", action=_ModuleHelp, help="show this help message (and KIND's settings) and exit")
    s.add_argument("kind", metavar="KIND", choices=_module_kinds(), help="one of: %(choices)s")
    s.add_argument("--config", help="TOML file; its [<kind>] table (or --section) configures the module")
    s.add_argument("--section", help="table of the config file to use")
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="override one setting (repeatable)")
    s.add_argument("--name", help="instance name (default: the module kind)")
    s.set_defaults(func=cmd_module)

    s = sub.add_parser("run", parents=[bus], help="launch an application manifest (ports/<app>.toml)")
    s.add_argument("manifest")
    s.add_argument("--duration", type=float, default=None, help="stop everything after T seconds")
    s.set_defaults(func=cmd_run)

    groups: dict[str, argparse._SubParsersAction] = {}
    for words, entry in DELEGATED.items():
        if len(words) == 1:
            sub.add_parser(words[0], add_help=False, help=entry.help)
            continue
        group, what = words
        if group not in groups:
            g = sub.add_parser(group, help=GROUPS.get(group, ""), description=GROUPS.get(group),
                               epilog=f"`r1det {group} WHAT --help` shows the options of each.")
            groups[group] = g.add_subparsers(dest="what", metavar="WHAT", required=True)
        groups[group].add_parser(what, add_help=False, help=entry.help)
    return p


def _module_kinds() -> list[str]:
    from r1det.modules import MODULES  # a table of names: imports no module

    return sorted(MODULES)


class _ModuleHelp(argparse._HelpAction):
    """``r1det module --help``; with a kind before it, that module's settings too (this imports the module)."""

    def __call__(self, parser, namespace, values, option_string=None):
        kind = getattr(namespace, "kind", None)
        if kind not in _module_kinds():
            super().__call__(parser, namespace, values, option_string)
        from r1det.modules import load_module_class

        parser.print_help()
        print(f"\nsettings of {kind} (--set KEY=VALUE, or the [{kind}] table of --config):")
        print(settings_table(load_module_class(kind).Config))
        parser.exit()


def settings_table(config_cls: type) -> str:
    """One line per field of a config dataclass: name, type, default."""
    import dataclasses
    import typing

    hints = typing.get_type_hints(config_cls)
    rows = []
    for f in dataclasses.fields(config_cls):
        if not f.init:
            continue
        default = f.default if f.default is not dataclasses.MISSING else (
            f.default_factory() if f.default_factory is not dataclasses.MISSING else "(required)")
        hint = hints.get(f.name, f.type)
        rows.append((f.name, getattr(hint, "__name__", None) or str(hint).replace("typing.", ""), repr(default)))
    widths = [max(len(r[i]) for r in rows) for i in range(2)]
    return "\n".join(f"  {n:<{widths[0]}}  {t:<{widths[1]}}  {d}" for n, t, d in rows)


def _delegate(argv: list[str]) -> int | None:
    """Run a delegated command if argv starts with its words. A file it was given that is missing or
    damaged (e.g. ``--weights``) ends it with one line naming the file and exit code 2."""
    from r1det.files import FileError

    for words, entry in DELEGATED.items():
        if tuple(argv[: len(words)]) == words:
            mod, _, fn = entry.target.partition(":")
            main: Callable[[list[str]], int] = getattr(importlib.import_module(mod), fn)
            try:
                return main(argv[len(words):])
            except (FileError, FileNotFoundError) as e:
                print(f"r1det {' '.join(words)}: error: {e}", file=sys.stderr)
                return 2
    return None


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("r1det")
    except PackageNotFoundError:
        return "unknown"


def main(argv: list[str] | None = None) -> int:
    prepare_process()  # before any command imports mujoco or torch (see r1det.process)
    argv = list(sys.argv[1:] if argv is None else argv)
    verbose = "-v" in argv[:1] or "--verbose" in argv[:1]
    if verbose:
        argv = argv[1:]
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger("OpenGL").setLevel(logging.WARNING)  # PyOpenGL announces its optional modules at INFO
    logging.getLogger("transitions").setLevel(logging.WARNING)  # one INFO line per callback of every transition
    delegated = _delegate(argv)
    if delegated is not None:
        return delegated
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from r1det.files import FileError

    try:
        return args.func(args)
    except (UsageError, FileError) as e:
        print(f"r1det {args.cmd}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `r1det read ... | head`: the reader left; not an error
        sys.stderr.close()
        return 0
    except Exception as e:
        from r1det.bus import BusError  # here, not at the top: help must not import Zenoh

        if not isinstance(e, BusError):
            raise
        print(f"r1det {args.cmd}: error: {e}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
