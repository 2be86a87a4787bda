"""A real detector process and its damaged files: damaged off-line weights end it at once with exit code 2
and one line naming the file (so do commands that take ``--weights``); a damaged ``last`` model at start is
logged and the detector starts empty (no crash loop); over RPC, ``load`` of a damaged file replies ``fail``
naming it and keeps the model, ``save`` on a full disk (a real ENOSPC, see ``FULL_DISK_PROCESS``) replies
``fail`` naming the file and keeps the old one, ``list models`` shows no temporary file."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from r1det.bus import list_ports
from r1det.detection.online.detector import OnlineDetector
from r1det.detection.service.store import ModelStore
from tests.detection.fakes import CONFIG, PatchExtractor, frames
from tests.helpers import FULL_DISK_PROCESS, ROOT, wait_until

#: the shipped off-line stage's feature dimension: a model file the real detector can load
FEATURE_DIM = 1024


def test_damaged_weights_end_the_detector_and_pretrain_with_one_line_naming_them(procs, node, tmp_path):
    weights = (ROOT / "models" / "offline_stage.pt").read_bytes()
    half, model = tmp_path / "half.pt", tmp_path / "model.pt"
    half.write_bytes(weights[: len(weights) // 2])
    OnlineDetector(PatchExtractor(), CONFIG).save_model(model)  # a detector model given as weights
    detector = procs.start("module", "detector", "--set", f"weights={half}", "--set", f"data_dir={tmp_path / 'd'}",
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    pretrain = procs.start("pretrain", "--eval-only", "--weights", str(model), "--out", str(tmp_path / "out"),
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    for proc, says in [(detector, f"detection: cannot start: {half}: damaged r1det off-line stage weights file"),
                       (pretrain, f"r1det pretrain: error: {model}: not an r1det off-line stage weights file "
                                  "(format 'r1det-model', expected 'r1det-offline-stage')")]:
        err = proc.communicate(timeout=600)[1]
        assert proc.returncode == 2, err
        assert "Traceback" not in err and says in err.strip().splitlines()[-1], err


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full")
def test_a_real_detector_with_damaged_files_answers_fail_and_keeps_its_model(procs, node, tmp_path):
    root = tmp_path / "detector"
    store, models = ModelStore(root), root / "models"
    det = OnlineDetector(PatchExtractor(pooled=2, channels=FEATURE_DIM // 4), CONFIG)
    det.train("red", frames("red", 8, seed=1))
    det.save_model(store.path("model", "red"))
    det.save_dataset(store.path("dataset", "red"))
    good = (models / "red.pt").read_bytes()
    (models / "full.pt").write_bytes(good)          # saving "full" hits a full disk (FULL_DISK_PROCESS)
    (models / "last.pt").write_bytes(good[: len(good) // 2])  # the last model, damaged
    (models / "garbled.pt").write_bytes(good[:40] + b"\x00" * 64 + good[104:])
    (models / "data.pt").write_bytes((root / "datasets" / "red.pt").read_bytes())
    (root / "datasets" / "empty.pt").write_bytes(b"")
    (root / "last.json").write_text(json.dumps({"model": "last"}))
    stale = models / ".red.pt.k1ll3d.tmp"  # a save killed long ago
    stale.write_bytes(good[:100])
    os.utime(stale, (0, 0))

    proc = procs.spawn([sys.executable, "-c", FULL_DISK_PROCESS, "module", "detector", "--set",
                        f"data_dir={root}", "--set", "threads=1"])

    def alive():
        assert proc.poll() is None, proc.log_path.read_text()  # type: ignore[attr-defined]
        return any(p.name == "/detection/rpc" for p in list_ports(node, timeout=0.5))
    wait_until(alive, 300, what="the detector's RPC port")
    rpc = node.rpc_client("/detection/rpc", timeout=60)
    status = rpc.ask("status")
    assert status["classes"] == [] and status["state"] == "inference"
    assert status["last_error"].startswith(f"could not reload the last model: {models / 'last.pt'}: damaged "
                                           "r1det-model file"), status["last_error"]
    log = proc.log_path.read_text()  # type: ignore[attr-defined]
    assert f"WARNING r1det.detection.service.persistence: could not reload the last model: {models}" in log, log
    assert not stale.exists() and "Traceback" not in log
    assert rpc.call("list models") == "ok models: data, full, garbled, last, red; datasets: empty, red"

    assert rpc.call("load model red") == "ok loaded model red: 1 classes"
    assert rpc.call("load model last").startswith(f"fail {models / 'last.pt'}: damaged r1det-model file")
    assert rpc.call("load model garbled").startswith(f"fail {models / 'garbled.pt'}: ")
    assert rpc.call("load model data") == f"fail {models / 'data.pt'}: not an r1det-model file (format 'r1det-dataset')"
    assert rpc.call("load dataset empty") == \
        f"fail {root / 'datasets' / 'empty.pt'}: empty file (0 bytes), not an r1det-dataset file"
    assert rpc.ask("status")["classes"] == ["red"]  # what it had

    assert rpc.call("save model full") == \
        f"fail could not save model full: [Errno 28] No space left on device: '{models / 'full.pt'}'"
    assert (models / "full.pt").read_bytes() == good
    assert json.loads((root / "last.json").read_text()) == {"model": "red"}
    assert rpc.call("save model other").startswith("ok saved model other")
    assert rpc.call("list models") == "ok models: data, full, garbled, last, other, red; datasets: empty, red"
    assert sorted(p.name for p in models.iterdir()) == ["data.pt", "full.pt", "garbled.pt", "last.pt", "other.pt",
                                                        "red.pt"]  # no temporary file
    assert rpc.call("quit") == "ok bye"
    assert proc.wait(timeout=60) == 0
    assert "Traceback" not in proc.log_path.read_text()  # type: ignore[attr-defined]
