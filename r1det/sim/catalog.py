"""Procedural object catalog: instances, splits and test groups, all determined by one seed.

The spec (categories, instance counts, shape parameter ranges, texture patterns) is read from
``sim/catalog.toml``. Each instance gets its own random stream (``numpy`` ``SeedSequence`` keyed by the
catalog seed, the category and the index), so adding a category never changes the others.
"""
from __future__ import annotations

import tomllib
import zlib
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from .assets import asset_dir

Rgb = tuple[float, float, float]


@dataclass(frozen=True)
class ObjectInstance:
    """One catalog object.

    Attributes:
        name: unique instance name ``<category>_<index>``, e.g. ``"mug_3"``.
        category: category name, e.g. ``"mug"``.
        split: ``"pretrain"`` (off-line feature training only) or ``"test"`` (the 21 table-top objects).
        group: test group 0..4, or None for pre-training objects.
        index: index within the category.
        shape: shape parameters as ``(name, value)`` pairs (metres, or counts); see :meth:`param`.
        colors: three RGB colours in 0..1: main, secondary, accent.
        pattern: texture pattern name (``"stripes"``, ``"band"``, ``"noise"``, ...).
        text: word printed on the texture (labels, titles, names).
        style: sub-style within the category (e.g. toy ``"bear"``/``"car"``), "" if none.
        texture_seed: seed of the procedural texture image.
    """

    name: str
    category: str
    split: str
    group: int | None
    index: int
    shape: tuple[tuple[str, float], ...]
    colors: tuple[Rgb, Rgb, Rgb]
    pattern: str
    text: str
    style: str
    texture_seed: int

    def param(self, key: str) -> float:
        """Return the shape parameter ``key``.

        Raises:
            KeyError: if the instance has no such parameter.
        """
        for k, v in self.shape:
            if k == key:
                return v
        raise KeyError(f"{self.name} has no shape parameter {key!r}; it has {[k for k, _ in self.shape]}")


def _random_color(rng: np.random.Generator) -> Rgb:
    """A saturated-ish colour: random hue, saturation 0.35..1, value 0.3..1 (HSV -> RGB)."""
    h, s, v = rng.uniform(0, 1), rng.uniform(0.35, 1.0), rng.uniform(0.3, 1.0)
    i = int(h * 6) % 6
    f = h * 6 - int(h * 6)
    p, q, t = v * (1 - s), v * (1 - f * s), v * (1 - (1 - f) * s)
    rgb = [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i]
    return (round(rgb[0], 4), round(rgb[1], 4), round(rgb[2], 4))


def _category_key(category: str) -> int:
    """A stable integer for a category name (Python's hash() is salted per process)."""
    return zlib.crc32(category.encode())


class Catalog:
    """All object instances for one seed.

    Args:
        seed: catalog seed; the same seed always gives the same instances, splits and groups.
        spec_path: catalog spec TOML; default ``sim/catalog.toml``.
    """

    def __init__(self, seed: int = 0, spec_path: Path | None = None) -> None:
        if not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"catalog seed must be a non-negative integer, got {seed!r}")
        self.seed = int(seed)
        path = spec_path or asset_dir() / "catalog.toml"
        with open(path, "rb") as f:
            self.spec: dict[str, Any] = tomllib.load(f)
        self._validate_spec()
        self.instances: list[ObjectInstance] = self._build()
        self._by_name = {inst.name: inst for inst in self.instances}

    # ------------------------------------------------------------------ construction
    def _validate_spec(self) -> None:
        cat = self.spec.get("catalog", {})
        cats = self.spec.get("category", {})
        n_total = cat.get("instances_per_category", 0) * len(cats)
        n_test = cat.get("test_instances", 0)
        if sum(cat.get("group_sizes", [])) != n_test:
            raise ValueError(f"catalog spec: group_sizes {cat.get('group_sizes')} must sum to test_instances {n_test}")
        if n_test > 2 * len(cats) or n_total - n_test < 1:
            raise ValueError(
                f"catalog spec: {n_test} test instances need <= 2 per category and leave pre-training ones "
                f"({len(cats)} categories x {cat.get('instances_per_category')})"
            )

    def _build(self) -> list[ObjectInstance]:
        cat = self.spec["catalog"]
        categories = sorted(self.spec["category"])
        per_cat = int(cat["instances_per_category"])
        split_rng = np.random.default_rng([self.seed, 7])
        # test instances: 2 per category for as many categories as needed, 1 for the remainder
        n_test = int(cat["test_instances"])
        order = list(split_rng.permutation(len(categories)))
        n_cat_two = n_test - len(categories) if n_test > len(categories) else 0
        n_per: dict[str, int] = {}
        for rank, ci in enumerate(order):
            if n_test <= len(categories):
                n_per[categories[ci]] = 1 if rank < n_test else 0
            else:
                n_per[categories[ci]] = 2 if rank < n_cat_two else 1
        test_index = {c: set(split_rng.choice(per_cat, size=n_per[c], replace=False).tolist()) for c in categories}
        groups = self._assign_groups(
            [(c, i) for ci in order for c in [categories[ci]] for i in sorted(test_index[c])],
            list(cat["group_sizes"]),
        )
        instances = []
        for c in categories:
            for i in range(per_cat):
                split = "test" if i in test_index[c] else "pretrain"
                instances.append(self._make_instance(c, i, split, groups.get((c, i))))
        return instances

    @staticmethod
    def _assign_groups(test: list[tuple[str, int]], sizes: list[int]) -> dict[tuple[str, int], int]:
        """Deal test instances (sorted so that a category's instances are adjacent) round-robin into
        groups, so one group never holds two instances of a category when there are enough groups."""
        fill = [0] * len(sizes)
        out: dict[tuple[str, int], int] = {}
        g = len(sizes) - 1
        for key in test:
            for _ in range(len(sizes)):
                if fill[g] < sizes[g]:
                    break
                g = (g - 1) % len(sizes)
            out[key] = g
            fill[g] += 1
            g = (g - 1) % len(sizes)
        return out

    def _make_instance(self, category: str, index: int, split: str, group: int | None) -> ObjectInstance:
        spec = self.spec["category"][category]
        rng = np.random.default_rng([self.seed, _category_key(category), index])
        shape: list[tuple[str, float]] = []
        for key, rng_range in spec.items():
            if key in ("patterns", "styles"):
                continue
            lo, hi = rng_range
            value = rng.integers(lo, hi + 1) if isinstance(lo, int) and isinstance(hi, int) else rng.uniform(lo, hi)
            shape.append((key, round(float(value), 5)))
        colors = (_random_color(rng), _random_color(rng), _random_color(rng))
        pattern = str(rng.choice(spec["patterns"]))
        style = str(rng.choice(spec["styles"])) if "styles" in spec else ""
        words = self.spec["catalog"]["words"]
        text = f"{rng.choice(words)}" if rng.uniform() < 0.6 else f"{rng.choice(words)} {int(rng.integers(1, 99))}"
        return ObjectInstance(
            name=f"{category}_{index}", category=category, split=split, group=group, index=index,
            shape=tuple(shape), colors=colors, pattern=pattern, text=text, style=style,
            texture_seed=int(rng.integers(0, 2**31 - 1)),
        )

    # ------------------------------------------------------------------ queries
    @cached_property
    def pretrain(self) -> list[ObjectInstance]:
        """Pre-training instances (used off-line only)."""
        return [i for i in self.instances if i.split == "pretrain"]

    @cached_property
    def test(self) -> list[ObjectInstance]:
        """The test instances, ordered by group."""
        return [i for g in self.groups for i in g]

    @cached_property
    def groups(self) -> list[list[ObjectInstance]]:
        """Test groups (sizes from the spec: 4, 4, 4, 4, 5), instances sorted by name within a group."""
        sizes = self.spec["catalog"]["group_sizes"]
        out: list[list[ObjectInstance]] = [[] for _ in sizes]
        for inst in self.instances:
            if inst.group is not None:
                out[inst.group].append(inst)
        return out

    @property
    def categories(self) -> list[str]:
        """Category names, sorted."""
        return sorted(self.spec["category"])

    def get(self, name: str) -> ObjectInstance:
        """Return the instance called ``name``.

        Raises:
            KeyError: if there is no such instance.
        """
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(
                f"unknown object {name!r}: expected <category>_<index> with category one of "
                f"{self.categories} and index 0..{self.spec['catalog']['instances_per_category'] - 1}"
            ) from None

    def __len__(self) -> int:
        return len(self.instances)
