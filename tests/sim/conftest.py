"""Shared fixtures: one simulator (real MuJoCo, EGL renders) for the whole folder."""
from __future__ import annotations

import pytest

from r1det.sim import Catalog, SimConfig, Simulator


@pytest.fixture(scope="session")
def catalog() -> Catalog:
    return Catalog(seed=0)


@pytest.fixture(scope="session")
def sim(catalog: Catalog):
    s = Simulator(SimConfig(width=320, height=240), catalog=catalog)
    yield s
    s.close()
