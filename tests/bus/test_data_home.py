"""Where modules keep their data (r1det.bus.config.data_home): $R1DET_DATA, else platformdirs' user data folder."""
import sys
from pathlib import Path

import platformdirs
import pytest

from r1det.bus.config import data_home


def test_r1det_data_overrides_everything(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    assert data_home({"R1DET_DATA": str(tmp_path / "d")}) == tmp_path / "d"
    monkeypatch.setenv("R1DET_DATA", str(tmp_path / "e"))
    assert data_home() == tmp_path / "e"


def test_otherwise_the_platforms_user_data_folder(tmp_path, monkeypatch):
    monkeypatch.delenv("R1DET_DATA", raising=False)
    assert data_home() == platformdirs.user_data_path("r1det", appauthor=False)
    assert data_home({"R1DET_DATA": ""}) == data_home()  # empty: not set


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="XDG is the Linux convention")
def test_linux_follows_xdg(tmp_path, monkeypatch):
    monkeypatch.delenv("R1DET_DATA", raising=False)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    assert data_home() == tmp_path / "xdg" / "r1det"
    monkeypatch.delenv("XDG_DATA_HOME")
    assert data_home() == Path.home() / ".local" / "share" / "r1det"
