"""plot_map_table writes a readable PNG."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from r1det.eval.figures import plot_map_table


def test_writes_png(tmp_path):
    out = tmp_path / "map.png"
    plot_map_table({"before": {"mug": 0.144, "cup": 0.58}, "after": {"mug": 0.906, "cup": 0.93, "book": 0.5}}, out)
    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape[0] > 300 and img.shape[1] > 300
    assert (img < 250).any(axis=2).mean() > 0.02  # something was drawn, not a blank canvas


def test_empty_model_and_errors(tmp_path):
    plot_map_table({"none": {}}, tmp_path / "empty.png")  # a model with no classes still plots
    assert (tmp_path / "empty.png").stat().st_size > 0
    with pytest.raises(ValueError, match="at least one model"):
        plot_map_table({}, tmp_path / "x.png")
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        plot_map_table({"m": {"mug": 90.6}}, tmp_path / "x.png")
