from collections import Counter

import numpy as np
import pytest

from r1det.sim import Catalog
from r1det.sim.textures import make_texture


def test_same_seed_same_catalog(catalog):
    again = Catalog(seed=0)
    assert again.instances == catalog.instances
    assert [[i.name for i in g] for g in again.groups] == [[i.name for i in g] for g in catalog.groups]


def test_different_seed_different_catalog(catalog):
    other = Catalog(seed=1)
    assert [i.name for i in other.instances] == [i.name for i in catalog.instances]  # same naming scheme
    same_shape = sum(a.shape == b.shape for a, b in zip(other.instances, catalog.instances))
    assert same_shape == 0
    assert {i.name for i in other.test} != {i.name for i in catalog.test}


def test_splits_sizes_and_disjoint(catalog):
    assert len(catalog.pretrain) >= 100
    assert len(catalog.test) == 21
    assert [len(g) for g in catalog.groups] == [4, 4, 4, 4, 5]
    pre, test = {i.name for i in catalog.pretrain}, {i.name for i in catalog.test}
    assert not pre & test
    assert pre | test == {i.name for i in catalog.instances}
    assert all(i.group is None for i in catalog.pretrain)
    for g, members in enumerate(catalog.groups):
        assert all(i.split == "test" and i.group == g for i in members)
        assert len({i.category for i in members}) == len(members), "a group repeats a category"


def test_vocabulary_and_instances_per_category(catalog):
    counts = Counter(i.category for i in catalog.instances)
    assert {"sprayer", "mug", "cup", "flower", "bottle", "book", "wallet", "toy", "badge", "phone",
            "sodacan"} <= set(counts)
    assert min(counts.values()) >= 8
    # every category keeps pre-training instances, and test instances come from every category
    assert {i.category for i in catalog.pretrain} == set(counts)
    assert {i.category for i in catalog.test} == set(counts)
    assert len({i.name for i in catalog.instances}) == len(catalog.instances)


def test_instances_of_a_category_differ(catalog):
    mugs = [i for i in catalog.instances if i.category == "mug"]
    assert len({i.shape for i in mugs}) == len(mugs)
    assert len({i.colors for i in mugs}) == len(mugs)


def test_get(catalog):
    assert catalog.get("mug_3").category == "mug"
    with pytest.raises(KeyError, match="unknown object 'mug_99'"):
        catalog.get("mug_99")
    with pytest.raises(KeyError, match="has no shape parameter"):
        catalog.get("mug_3").param("wingspan")


def test_bad_seed():
    with pytest.raises(ValueError, match="non-negative integer"):
        Catalog(seed=-1)


def test_textures_deterministic_and_distinct(catalog):
    a, b = catalog.get("sodacan_0"), catalog.get("sodacan_1")
    ta = make_texture(a)
    assert ta.shape == (128, 256, 3) and ta.dtype == np.uint8
    assert np.array_equal(ta, make_texture(a))
    assert not np.array_equal(ta, make_texture(b))
    assert ta.std() > 5  # decorated, not a flat colour
    with pytest.raises(ValueError, match="at least 32x16"):
        make_texture(a, 8, 8)
