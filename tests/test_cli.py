"""``r1det`` as a new user meets it: every command answers ``--help``/``-h`` with its choices, quickly (no
torch, no MuJoCo), and a wrong call ends in one clean ``error:`` line with exit code 2, never a traceback.

The commands are discovered from the parser (``build_parser``) and the module table, so a new command or
module kind is walked without editing this file.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import pytest

from r1det.cli import build_parser
from r1det.cli_commands import DELEGATED
from r1det.modules import MODULES
from tests.helpers import free_port

HEAVY = ("torch", "mujoco")


def command_paths(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """Every command path of the parser tree, the root ``()`` included."""
    paths = [prefix]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                paths += command_paths(sub, prefix + (name,))
    return paths


PATHS = command_paths(build_parser())
OWN = [p for p in PATHS if p not in DELEGATED]      # parsed by r1det/cli.py itself
LEAVES = [p for p in PATHS if p in DELEGATED]       # delegated to their own main(argv)
KINDS = [("module", kind) for kind in sorted(MODULES)]  # `r1det module KIND --help`: KIND's settings

# One process walks every path: r1det/cli.py's own commands first, so that the modules loaded after them
# show what their help imported; then the delegated commands and the module kinds (these import their code).
WALK = """
import contextlib, io, json, sys
from r1det.cli import main
out = {}
for path in json.loads(sys.argv[1]):
    for flag in ("--help", "-h"):
        stdout, stderr = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            try:
                code = main(path + [flag])
            except SystemExit as e:
                code = e.code
        out[" ".join(path + [flag])] = {"code": code, "stdout": stdout.getvalue(), "stderr": stderr.getvalue(),
                                       "heavy": [m for m in %r if m in sys.modules]}
print(json.dumps(out))
""" % (HEAVY,)  # noqa: UP031 - the template is Python code full of braces


def r1det(*argv: str, timeout: float = 60) -> subprocess.CompletedProcess:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    env.pop("R1DET_BUS_CONFIG", None)
    return subprocess.run([sys.executable, "-m", "r1det", *argv], capture_output=True, text=True, env=env,
                          timeout=timeout)


@pytest.fixture(scope="module")
def helps() -> dict[str, dict]:
    walk = [list(p) for p in OWN + LEAVES + KINDS]
    done = subprocess.run([sys.executable, "-c", WALK, json.dumps(walk)], capture_output=True, text=True,
                          timeout=300, env=dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl")))
    assert done.returncode == 0, f"the help walk failed:\n{done.stderr[-4000:]}"
    return json.loads(done.stdout)


def test_the_walk_finds_the_commands_a_user_is_told_about():
    assert {("bench",), ("sim",), ("module",), ("bench", "detector"), ("sim", "snapshot"), ("demo",)} <= set(PATHS)
    assert set(DELEGATED) <= set(PATHS), "every delegated command is in the parser, so its group's help lists it"


@pytest.mark.parametrize("flag", ["--help", "-h"])
@pytest.mark.parametrize("path", OWN, ids=lambda p: " ".join(p) or "r1det")
def test_own_commands_answer_help_without_heavy_imports(helps, path, flag):
    got = helps[" ".join(path + (flag,))]
    assert got["code"] == 0, got
    assert got["stdout"].startswith(f"usage: {' '.join(('r1det',) + path)}"), got["stdout"][:200]
    assert "Traceback" not in got["stderr"] and got["stderr"] == "", got["stderr"]
    assert got["heavy"] == [], f"`r1det {' '.join(path)} {flag}` imported {got['heavy']}"
    sub = next((a for a in build_parser_of(path)._actions if isinstance(a, argparse._SubParsersAction)), None)
    for choice in (sub.choices if sub else ()):
        assert choice in got["stdout"], f"`r1det {' '.join(path)} {flag}` does not list {choice!r}"


def build_parser_of(path: tuple[str, ...]) -> argparse.ArgumentParser:
    parser = build_parser()
    for word in path:
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = sub.choices[word]
    return parser


@pytest.mark.parametrize("flag", ["--help", "-h"])
@pytest.mark.parametrize("path", LEAVES, ids=" ".join)
def test_delegated_commands_answer_help_under_their_own_name(helps, path, flag):
    got = helps[" ".join(path + (flag,))]
    assert got["code"] == 0, got
    assert got["stdout"].startswith(f"usage: r1det {' '.join(path)}"), got["stdout"][:200]
    assert "Traceback" not in got["stderr"], got["stderr"]


def test_module_help_lists_the_kinds(helps):
    text = helps["module --help"]["stdout"]
    for kind in MODULES:
        assert kind in text


@pytest.mark.parametrize("path", KINDS, ids=" ".join)
def test_module_kind_help_lists_its_settings(helps, path):
    import dataclasses

    from r1det.modules import load_module_class

    got = helps[" ".join(path + ("--help",))]
    assert got["code"] == 0, got
    assert f"settings of {path[1]}" in got["stdout"]
    for field in dataclasses.fields(load_module_class(path[1]).Config):
        assert f"\n  {field.name} " in got["stdout"], f"{field.name} missing from `r1det module {path[1]} --help`"


WRONG = {
    "unknown command": (["nosuch"], "invalid choice: 'nosuch'"),
    "no command": ([], "COMMAND"),
    "unknown module kind": (["module", "nosuch"], "invalid choice: 'nosuch'"),
    "group without what": (["bench"], "required: WHAT"),
    "unknown benchmark": (["bench", "nosuch"], "invalid choice: 'nosuch'"),
    "unknown sim tool": (["sim", "nosuch"], "invalid choice: 'nosuch'"),
    "missing argument": (["read"], "required: port"),
    "bad option of a delegated command": (["bench", "sim", "--nosuch"], "unrecognized arguments: --nosuch"),
    "--set without =": (["module", "camera", "--set", "foo"], "--set expects key=value"),
    "unknown setting": (["module", "camera", "--set", "nosuch=1"], "unknown settings ['nosuch']"),
    "setting of the wrong type": (["module", "camera", "--set", "width=abc"], "expects int"),
    "missing config file": (["module", "camera", "--config", "/nonexistent/r1det.toml"],
                            "no config file at /nonexistent/r1det.toml"),
    "missing manifest": (["run", "/nonexistent/app.toml"], "no manifest /nonexistent/app.toml"),
}


@pytest.mark.parametrize("case", WRONG)
def test_wrong_calls_end_in_one_clean_line_and_exit_code_2(case):
    argv, says = WRONG[case]
    done = r1det(*argv)
    assert done.returncode == 2, (done.returncode, done.stdout, done.stderr)
    assert "Traceback" not in done.stderr + done.stdout, done.stderr
    if argv:
        last = done.stderr.strip().splitlines()[-1]
        assert last.startswith("r1det") and ": error: " in last, done.stderr
        assert says in last, f"{last!r} does not say {says!r}"
    else:  # no command at all: the overview, listing every command
        assert says in done.stdout and all(c[0] in done.stdout for c in PATHS if c)


def test_unknown_module_kind_names_the_known_ones():
    last = r1det("module", "nosuch").stderr.strip().splitlines()[-1]
    assert all(repr(kind) in last for kind in MODULES), last


def test_no_router_is_one_line_with_exit_code_3():
    done = r1det("name", "list", "--connect", f"tcp/127.0.0.1:{free_port()}")
    assert done.returncode == 3, (done.returncode, done.stderr)
    assert "Traceback" not in done.stderr
    assert done.stderr.strip().splitlines()[-1].startswith("r1det name: error: cannot join the bus"), done.stderr


def test_version():
    done = r1det("--version")
    assert done.returncode == 0 and done.stdout.startswith("r1det "), done


#: a damaged file given on the command line -> what the one error line says after "<file>: "
DAMAGED = {
    "empty manifest": (["run", "{file}"], b"", "not a manifest: no [[modules]]"),
    "half a manifest": (["run", "{file}"], b'[app]\nname = "x"\n\n[[modules]]\nkind = "cam', "TOML syntax error"),
    "garbled manifest": (["run", "{file}"], b'[app]\nname = "\xff\xfe"\n', "not a manifest file: not UTF-8 text"),
    "a model given as manifest": (["run", "{file}"], b"PK\x03\x04\x00\x81", "not a manifest file: not UTF-8 text"),
    "garbled --config": (["module", "camera", "--config", "{file}"], b"[camera]\nrate = \x81\n",
                         "not a config file: not UTF-8 text"),
    "half a --config": (["module", "camera", "--config", "{file}"], b'[camera]\nsource = "fra',
                        "not a config file: TOML syntax error"),
    "garbled --bus-config": (["module", "camera", "--bus-config", "{file}"], b"[bus]\nmode = \xff\n",
                             "not a bus config file: not UTF-8 text"),
    "--bus-config of another kind": (["name", "list", "--bus-config", "{file}"], b'[camera]\nrate = 3\n',
                                     "bad bus config: unknown bus settings ['camera']"),
}


@pytest.mark.parametrize("case", DAMAGED)
def test_a_damaged_file_ends_in_one_line_naming_it_and_exit_code_2(case, tmp_path):
    argv, data, says = DAMAGED[case]
    path = tmp_path / "file.toml"
    path.write_bytes(data)
    done = r1det(*(a.replace("{file}", str(path)) for a in argv))
    assert done.returncode == 2, (done.returncode, done.stdout, done.stderr)
    assert "Traceback" not in done.stderr + done.stdout, done.stderr
    (line,) = done.stderr.strip().splitlines()
    assert line.startswith(f"r1det {argv[0]}: error: ") and f"{path}: " in line and says in line, line


def test_a_missing_bus_config_is_one_line_naming_it():
    done = r1det("module", "camera", "--bus-config", "/nonexistent/bus.toml")
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert done.stderr.strip() == "r1det module: error: bus config file /nonexistent/bus.toml does not exist"
