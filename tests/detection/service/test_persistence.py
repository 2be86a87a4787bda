"""The detector service and its damaged files: a damaged ``last.json``, ``last`` model or dataset at start is
logged and skipped (the service starts, without that file, and says why in ``last_error``); ``load`` of a
damaged file replies ``fail <file>: <what is wrong>`` and keeps the model it had; ``save`` on a full disk
replies ``fail ... No space left on device: '<file>'`` and keeps the previous file and ``last.json``."""
from __future__ import annotations

import json
import logging
import os
import tempfile

import pytest

from r1det.detection.online.detector import OnlineDetector
from r1det.detection.service.service import DetectorService, DetectorServiceConfig
from r1det.detection.service.store import ModelStore
from tests.detection.fakes import CONFIG, fitted_extractor, frames
from tests.helpers import dev_full_mkstemp


@pytest.fixture(scope="module")
def extractor():
    return fitted_extractor()


@pytest.fixture(scope="module")
def trained(extractor, tmp_path_factory):
    """A data folder with a model (red) and a dataset, both also saved as ``last``."""
    root = tmp_path_factory.mktemp("trained") / "data"
    store = ModelStore(root)
    det = OnlineDetector(extractor, CONFIG)
    det.train("red", frames("red", 8, seed=1))
    for kind, save in (("model", det.save_model), ("dataset", det.save_dataset)):
        for name in ("red", "last"):
            save(store.path(kind, name))
        store.set_last(kind, "last")
    return root


def service(extractor, root) -> DetectorService:
    return DetectorService(OnlineDetector(extractor, CONFIG), ModelStore(root), DetectorServiceConfig())


def copy(src, dst):
    for p in src.rglob("*"):
        if p.is_file():
            (dst / p.relative_to(src)).parent.mkdir(parents=True, exist_ok=True)
            (dst / p.relative_to(src)).write_bytes(p.read_bytes())
    return dst


LAST_JSON = {
    "empty": (b"", "last.json: not a valid last.json: empty file"),
    "half": (b'{"model": "la', "last.json: not a valid last.json: Unterminated string"),
    "garbled": (b'{"model": "\xff\xfe"}', "last.json: not a last.json file: not UTF-8 text (byte 0xff at offset 11"),
    "wrong kind": (b'["last"]', 'last.json: not a valid last.json: expected {"model": "<name>"'),
    "a name outside the folder": (b'{"model": "../../etc/passwd"}', "invalid name '../../etc/passwd'"),
    "a model that is gone": (b'{"model": "gone"}', "no r1det-model file at"),
}


@pytest.mark.parametrize("case", LAST_JSON)
def test_a_damaged_last_json_is_logged_and_the_detector_starts_empty(extractor, trained, tmp_path, case, caplog):
    root = copy(trained, tmp_path / "data")
    data, says = LAST_JSON[case]
    (root / "last.json").write_bytes(data)
    with caplog.at_level(logging.WARNING):
        svc = service(extractor, root)
    assert svc.detector.classes == [] and svc.status()["state"] == "inference"
    assert says in svc.last_error and "starting without" in svc.last_error, svc.last_error
    assert says in caplog.text
    assert svc.command(["load", "model", "red"]) == "ok loaded model red: 1 classes"  # and it goes on
    assert json.loads((root / "last.json").read_text()) == {"model": "red"}  # the damaged pointer replaced


def test_a_damaged_last_model_keeps_the_dataset_and_a_damaged_dataset_keeps_the_model(extractor, trained, tmp_path):
    root = copy(trained, tmp_path / "a")
    model = root / "models" / "last.pt"
    model.write_bytes(model.read_bytes()[:100])
    svc = service(extractor, root)
    assert svc.detector.classes == [] and len(svc.detector.dataset) == 8
    assert svc.last_error.startswith(f"could not reload the last model: {model}: damaged r1det-model file"), \
        svc.last_error
    root = copy(trained, tmp_path / "b")
    dataset = root / "datasets" / "last.pt"
    dataset.write_bytes(b"")
    svc = service(extractor, root)
    assert svc.detector.classes == ["red"] and len(svc.detector.dataset) == 0
    assert svc.last_error == f"could not reload the last dataset: {dataset}: empty file (0 bytes), not an " \
                             "r1det-dataset file; starting without it"


def test_stale_temporaries_are_removed_at_start(extractor, trained, tmp_path):
    root = copy(trained, tmp_path / "data")
    stale, fresh = root / "models" / ".red.pt.x1.tmp", root / "models" / ".red.pt.x2.tmp"
    stale.write_bytes(b"half a model")
    fresh.write_bytes(b"a save in progress")
    os.utime(stale, (0, 0))
    svc = service(extractor, root)
    assert not stale.exists() and fresh.exists()
    assert svc.command(["list", "models"]) == "ok models: last, red; datasets: last, red"


def damaged(src: bytes, how: str) -> bytes:
    return {"empty": b"", "half": src[: len(src) // 2], "garbled": src[:-200] + bytes(200)}[how]


def test_loading_a_damaged_file_fails_naming_it_and_keeps_the_model(extractor, trained, tmp_path):
    root = copy(trained, tmp_path / "data")
    models, datasets = root / "models", root / "datasets"
    for how in ("empty", "half", "garbled"):
        (models / f"{how}.pt").write_bytes(damaged((models / "red.pt").read_bytes(), how))
        (datasets / f"{how}.pt").write_bytes(damaged((datasets / "red.pt").read_bytes(), how))
    (models / "data.pt").write_bytes((datasets / "red.pt").read_bytes())  # a dataset where a model is expected
    (models / "json.pt").write_text('{"classes": ["red"]}')
    (datasets / "model.pt").write_bytes((models / "red.pt").read_bytes())  # a model where a dataset is expected
    svc = service(extractor, root)
    assert svc.detector.classes == ["red"] and svc.last_error == ""
    replies = {name: svc.command(["load", "model", name]) for name in ("empty", "half", "garbled", "data", "json")}
    replies["dataset empty"] = svc.command(["load", "dataset", "empty"])
    replies["dataset half"] = svc.command(["load", "dataset", "half"])
    replies["model as dataset"] = svc.command(["load", "dataset", "model"])
    assert replies == {
        "empty": f"fail {models / 'empty.pt'}: empty file (0 bytes), not an r1det-model file",
        "half": replies["half"],
        "garbled": replies["garbled"],
        "data": f"fail {models / 'data.pt'}: not an r1det-model file (format 'r1det-dataset')",
        "json": f"fail {models / 'json.pt'}: not an r1det-model file: not a torch archive (starts with b'{{\"cl'); "
                "a file of another kind, or garbled",
        "dataset empty": f"fail {datasets / 'empty.pt'}: empty file (0 bytes), not an r1det-dataset file",
        "dataset half": replies["dataset half"],
        "model as dataset": f"fail {datasets / 'model.pt'}: not an r1det-dataset file (format 'r1det-model')",
    }
    assert replies["half"].startswith(f"fail {models / 'half.pt'}: damaged r1det-model file")
    assert replies["garbled"].startswith(f"fail {models / 'garbled.pt'}: damaged r1det-model file")
    assert replies["dataset half"].startswith(f"fail {datasets / 'half.pt'}: damaged r1det-dataset file")
    assert svc.detector.classes == ["red"] and len(svc.detector.dataset) == 8  # what it had
    assert svc.status()["state"] == "inference"
    assert json.loads((root / "last.json").read_text()) == {"model": "last", "dataset": "last"}


def test_saving_on_a_full_disk_fails_naming_the_file_and_keeps_the_old_one(extractor, trained, tmp_path, full_disk):
    root = copy(trained, tmp_path / "data")
    old = root / "models" / "full.pt"
    old.write_bytes((root / "models" / "red.pt").read_bytes())  # the previous "full" model
    before, last = old.read_bytes(), (root / "last.json").read_text()
    svc = service(extractor, root)
    assert svc.command(["save", "model", "full"]) == \
        f"fail could not save model full: [Errno 28] No space left on device: '{old}'"
    assert svc.command(["save", "dataset", "full"]) == \
        f"fail could not save dataset full: [Errno 28] No space left on device: '{root / 'datasets' / 'full.pt'}'"
    assert old.read_bytes() == before and (root / "last.json").read_text() == last
    assert sorted(p.name for p in old.parent.iterdir()) == ["full.pt", "last.pt", "red.pt"]  # no temporary
    assert not (root / "datasets" / "full.pt").exists()
    assert svc.command(["load", "model", "full"]) == "ok loaded model full: 1 classes"  # the old one
    assert svc.command(["save", "model", "other"]).startswith("ok saved model other")  # other files save


def test_forgetting_on_a_full_disk_says_the_change_was_not_saved(extractor, trained, tmp_path, monkeypatch):
    root = copy(trained, tmp_path / "data")
    before = (root / "models" / "last.pt").read_bytes()
    svc = service(extractor, root)
    monkeypatch.setattr(tempfile, "mkstemp", dev_full_mkstemp(tempfile.mkstemp, "last"))  # the autosave's file
    assert svc.command(["forget", "red"]) == ("fail forgot red, but could not save the model: [Errno 28] No space "
                                              f"left on device: '{root / 'models' / 'last.pt'}'")
    assert svc.detector.classes == [] and (root / "models" / "last.pt").read_bytes() == before
