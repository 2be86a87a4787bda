"""Module configuration: a TOML table into a frozen dataclass, with ``--set key=value`` overrides, and
the same checks for a setting changed at run time (``set <param> <value>`` on a module's RPC port).

Values given with ``--set`` are parsed as TOML values (``3``, ``0.5``, ``true``, ``[1, 2]``,
``"text"``); anything that does not parse as TOML is taken as a plain string, so
``--set source=/data/frames`` works without quotes. Every value is then checked against the type of its
dataclass field (``_coerce``: an int where a float is expected is fine, ``"false"`` for a bool is not a
string but False, 2.5 for an int is an error), and the dataclass's ``__post_init__`` checks the rest.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar("T", bound="DataclassInstance")


def parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``["a=1", "b=x"]`` → ``{"a": 1, "b": "x"}``."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set expects key=value, got {item!r}")
        out[key.strip()] = parse_value(value.strip())
    return out


def _coerce(name: str, hint: Any, value: Any) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin is typing.Union or str(origin) == "<class 'types.UnionType'>":
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _coerce(name, inner[0], value) if len(inner) == 1 else value
    if hint is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        if not math.isfinite(value):  # TOML reads nan and inf; no setting means them
            raise ValueError(f"setting {name!r} expects a finite number, got {value!r}")
        return float(value)
    if hint is str and isinstance(value, (int, float)) and not isinstance(value, bool):
        return str(value)
    if origin in (tuple, list) and isinstance(value, (list, tuple)):
        elem = args[0] if args else Any
        items = [_coerce(name, elem, v) for v in value] if elem is not Any and elem is not Ellipsis else list(value)
        return tuple(items) if origin is tuple else items
    if origin in (tuple, list) and isinstance(value, str):
        return _coerce(name, hint, [parse_value(v.strip()) for v in value.split(",") if v.strip()])
    if hint in (int, float, str, bool) and not isinstance(value, hint):
        raise ValueError(f"setting {name!r} expects {hint.__name__}, got {value!r}")
    if hint is int and isinstance(value, bool):
        raise ValueError(f"setting {name!r} expects int, got {value!r}")
    return value


def build_config(cls: type[T], values: Mapping[str, Any]) -> T:
    """Instantiate dataclass ``cls`` from a mapping, checking names and types."""
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = set(values) - known
    if unknown:
        raise ValueError(f"unknown settings {sorted(unknown)} for {cls.__name__}; known: {sorted(known)}")
    kwargs = {k: _coerce(k, hints[k], v) for k, v in values.items()}
    return cls(**kwargs)


class SettingError(ValueError):
    """A setting that does not exist, may not change at run time, or has a value of the wrong type."""


def _accepts_text(hint: Any) -> bool:
    if hint is str or hint is Any:
        return True
    return any(_accepts_text(a) for a in typing.get_args(hint)
               if typing.get_origin(hint) in (typing.Union, types.UnionType))


def replace_setting(cfg: T, name: str, value: Any, settable: Sequence[str] | None = None) -> T:
    """A copy of the frozen dataclass ``cfg`` with ``name`` set to ``value``, checked as at start-up.

    ``value`` is what a command line gave: a number, a list, or a word (``"0.3"``, ``"false"``, parsed as a
    TOML value unless the field is a string). ``settable``: the fields that may change at run time (None:
    all). Raises :class:`SettingError` naming the parameter and what is accepted.
    """
    fields = [f.name for f in dataclasses.fields(cfg) if f.init]
    allowed = fields if settable is None else [f for f in settable if f in fields]
    if name not in fields:
        raise SettingError(f"unknown parameter {name!r}; settable: {', '.join(allowed) or 'none'}")
    if name not in allowed:
        raise SettingError(f"parameter {name!r} cannot change at run time (give it at start with --set "
                           f"{name}=...); settable: {', '.join(allowed) or 'none'}")
    hint = typing.get_type_hints(type(cfg))[name]
    if isinstance(value, str) and not _accepts_text(hint):
        value = parse_value(value)
    try:
        return dataclasses.replace(cfg, **{name: _coerce(name, hint, value)})
    except (ValueError, TypeError) as e:
        raise SettingError(f"{name}: {str(e).removeprefix(f'setting {name!r} ')}") from None


def load_section(path: str | Path | None, section: str) -> dict[str, Any]:
    """The ``[section]`` table of a TOML file (the whole file if it has no such table).

    Raises FileNotFoundError if missing, :class:`~r1det.files.FileError` (a ValueError naming the file) if it
    is not UTF-8 TOML or has tables but not this one."""
    if path is None:
        return {}
    from r1det.files import FileError, read_toml

    data = read_toml(path, "config")
    if section in data and isinstance(data[section], dict):
        return dict(data[section])
    if any(isinstance(v, dict) for v in data.values()):
        raise FileError(path, f"has no [{section}] table")
    return dict(data)


def library_config(cls: type[T], source: Any) -> T:
    """The ``cls`` dataclass built from the same-named fields of ``source``.

    A module's config extends the library configs it wires (``class BlobberConfig(ModuleConfig,
    BlobConfig)``), so each library setting is also a module setting (TOML section, ``--set``) without
    being declared twice; this takes the library's slice back out for the library object.
    """
    return cls(**{f.name: getattr(source, f.name) for f in dataclasses.fields(cls) if f.init})


def config_to_dict(cfg: Any) -> dict[str, Any]:
    return {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}
