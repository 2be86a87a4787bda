"""Changing one setting of a frozen config at run time: the same type checks as ``--set``, the config's
own checks, and only the settings declared changeable."""
from __future__ import annotations

from dataclasses import dataclass

import pytest

from r1det.config import SettingError, replace_setting


@dataclass(frozen=True)
class Cfg:
    count: int = 3
    ratio: float = 0.5
    flag: bool = True
    label: str = "a"
    sizes: tuple[int, ...] = (1, 2)
    optional: float | None = None

    def __post_init__(self) -> None:
        if self.count < 0:
            raise ValueError("count must be >= 0")


@pytest.mark.parametrize("name, value, expected", [
    ("count", 5, 5), ("count", "7", 7), ("ratio", 1, 1.0), ("ratio", "0.25", 0.25),
    ("flag", "false", False), ("flag", "true", True), ("label", 12, "12"), ("label", "false", "false"),
    ("sizes", [3, 4], (3, 4)), ("sizes", "5,6", (5, 6)), ("optional", 2, 2.0),
])
def test_values_are_coerced_to_the_field_type(name, value, expected):
    new = replace_setting(Cfg(), name, value)
    assert getattr(new, name) == expected and type(getattr(new, name)) is type(expected)


@pytest.mark.parametrize("name, value, message", [
    ("count", 2.5, "count: expects int, got 2.5"),
    ("count", True, "count: expects int, got True"),
    ("flag", "yes", "flag: expects bool, got 'yes'"),
    ("flag", 1, "flag: expects bool, got 1"),
    ("count", -1, "count: count must be >= 0"),
    ("colour", "red", "unknown parameter 'colour'; settable: count, ratio, flag, label, sizes, optional"),
    ("ratio", "nan", "ratio: expects a finite number, got nan"),  # TOML reads nan and inf as floats
    ("ratio", "-inf", "ratio: expects a finite number, got -inf"),
    ("optional", "inf", "optional: expects a finite number, got inf"),
])
def test_wrong_values_and_names_are_clear_errors(name, value, message):
    with pytest.raises(SettingError) as e:
        replace_setting(Cfg(), name, value)
    assert str(e.value) == message


def test_only_declared_settings_may_change():
    cfg = Cfg()
    assert replace_setting(cfg, "ratio", 0.1, settable=("ratio",)).ratio == 0.1
    with pytest.raises(SettingError, match=r"parameter 'count' cannot change at run time .*; settable: ratio$"):
        replace_setting(cfg, "count", 1, settable=("ratio",))
    assert cfg == Cfg()  # frozen: the original is untouched
