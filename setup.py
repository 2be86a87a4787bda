"""Packaging glue that pyproject.toml cannot express: the top-level data folders ``ports/ fsm/ models/
sim/`` ship inside the wheel as ``r1det/_data/<folder>`` (so a non-editable ``pip install .`` works),
while in a checkout they stay at the top where people look for them (see r1det/resources.py). The annotation
page's files ship as package data of ``r1det.web`` (``r1det/web/static/``)."""
from pathlib import Path

from setuptools import find_packages, setup

DATA = [d for d in ("ports", "fsm", "models", "sim") if Path(d).is_dir()]

setup(
    packages=find_packages(include=["r1det", "r1det.*"]) + [f"r1det._data.{d}" for d in DATA],
    package_dir={f"r1det._data.{d}": d for d in DATA},
    package_data={**{f"r1det._data.{d}": ["*", "**/*"] for d in DATA},
                  "r1det.web": ["static/*"]},  # the annotation page (HTML, JS, CSS)
    include_package_data=True,
)
