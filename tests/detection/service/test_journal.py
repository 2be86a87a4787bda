"""The refinement round's annotation journal: records read back exactly, a torn tail (a kill mid-append) or a
damaged record ends the reading without losing the records before it, a full disk refuses the annotation
(not acknowledged), and a detector service rebuilt on the same data directory (a restart after ``kill -9``)
updates its model with every annotation the killed one had acknowledged, once."""
from __future__ import annotations

import errno
import os
import time

import numpy as np
import pytest

from r1det.detection.online.detector import OnlineDetector
from r1det.detection.service import persistence
from r1det.detection.service.journal import MAGIC, AnnotationJournal, read_journal
from r1det.detection.service.refinement import RefinementSession
from r1det.detection.service.service import DetectorService, DetectorServiceConfig
from r1det.detection.service.store import ModelStore
from tests.detection.fakes import CONFIG, draw, fitted_extractor
from tests.helpers import run_until


def image(k: int) -> np.ndarray:
    return np.random.default_rng(k).integers(0, 255, (24, 32, 3), dtype=np.uint8)


def write(path, n: int) -> AnnotationJournal:
    j = AnnotationJournal(path)
    for k in range(n):
        j.append(k, image(k), np.array([[1, 2, 10.5, 20], [3, 4, 5, 6]], np.float32), ["mug", "cup"], f"human:{k}")
    j.close()
    return j


def test_records_read_back_exactly(tmp_path):
    j = write(tmp_path / "j", 3)
    got = read_journal(tmp_path / "j")
    assert got.round_id == j.round_id and got.torn == 0 and len(got.records) == 3
    r = got.records[2]
    assert (r.image_seq, r.labels, r.annotator) == (2, ["mug", "cup"], "human:2")
    assert np.array_equal(r.image, image(2)) and r.boxes.tolist() == [[1, 2, 10.5, 20], [3, 4, 5, 6]]


def test_a_torn_tail_keeps_every_whole_record_before_it(tmp_path):
    write(tmp_path / "j", 3)
    data = (tmp_path / "j").read_bytes()
    whole = [len(read_journal(tmp_path / "j").records)]
    record = (len(data) - data.index(b"\n", len(MAGIC)) - 1) // 3  # every record has the same size here
    for cut in (1, 7, record // 2, record - 1, record + 5):
        (tmp_path / "t").write_bytes(data[:-cut])
        got = read_journal(tmp_path / "t")
        assert len(got.records) == 3 - -(-cut // record) and got.torn == 1, cut
    garbled = bytearray(data)
    garbled[-record - 100] ^= 0xFF  # a byte of the second record's image: it fails its CRC
    (tmp_path / "g").write_bytes(bytes(garbled))
    got = read_journal(tmp_path / "g")
    assert len(got.records) == 1 and got.torn == 1 and whole == [3]


def test_a_file_that_is_not_a_journal_is_named_in_the_error(tmp_path):
    (tmp_path / "x").write_bytes(b"PK\x03\x04 a zip")
    with pytest.raises(ValueError, match=r"x is not an annotation journal"):
        read_journal(tmp_path / "x")


def test_a_full_disk_refuses_the_annotation_so_it_is_not_acknowledged(tmp_path, monkeypatch):
    session = RefinementSession(10, AnnotationJournal(tmp_path / "j"))
    assert session.annotate(0, np.array([[1, 1, 9, 9]]), ["mug"], image(0)) is None

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(os, "fsync", full)
    assert session.annotate(1, np.array([[1, 1, 9, 9]]), ["mug"], image(1)) == "not_journalled"
    assert session.status()["annotated"] == 1


@pytest.fixture(scope="module")
def extractor():
    return fitted_extractor()


def service(extractor, root) -> DetectorService:
    return DetectorService(OnlineDetector(extractor, CONFIG), ModelStore(root),
                           DetectorServiceConfig(train_frames=8, min_box_px=4, train_stride=1))


def until_inference(svc: DetectorService) -> None:
    run_until(lambda: svc.status()["state"] == "inference", lambda: svc.work(timeout=0.05), what="back to inference")


def killed_mid_round(extractor, root, n: int) -> int:
    """Teach red, start a round, annotate ``n`` frames with green and red; the service is then dropped
    without ``stop refinement``, as a killed process is. Returns the annotations it acknowledged."""
    svc = service(extractor, root)
    rng = np.random.default_rng(1)
    assert svc.command(["train", "red"]).startswith("ok")
    for seq in range(12):
        img, boxes = draw("red", rng)
        svc.on_image(seq, time.time(), img)
        svc.on_box(seq, boxes["red"])
    until_inference(svc)
    assert svc.command(["start", "refinement"]).startswith("ok refining")
    for seq in range(100, 100 + n):
        img, boxes = draw("green", rng, others=("red",))
        assert svc.on_annotation(seq, np.stack([boxes["green"], boxes["red"]]), ["green", "red"], img, "teacher")
    return svc.status()["refine"]["annotations_total"]


def test_a_restarted_service_updates_the_model_with_every_acknowledged_annotation_once(extractor, tmp_path):
    acknowledged = killed_mid_round(extractor, tmp_path, 5)
    journal = persistence.journal_path(ModelStore(tmp_path))
    assert acknowledged == 5 and journal.exists()

    svc = service(extractor, tmp_path)  # the restart
    st = svc.status()
    assert st["recovered"]["annotations"] == acknowledged and st["recovered"]["applied"] == "now"
    assert st["state"] == "refine"  # the update runs; the manager sees a busy detector
    until_inference(svc)
    st = svc.status()
    assert st["classes"] == ["red", "green"] and st["last_refinement"]["recovered"] is True
    assert st["last_refinement"]["images"] == 5 and not journal.exists()

    again = service(extractor, tmp_path)  # one more restart: nothing left to apply
    assert again.status()["recovered"] == {} and again.status()["classes"] == ["red", "green"]


def test_killed_after_the_save_but_before_the_journal_went_the_round_is_not_applied_twice(extractor, tmp_path):
    killed_mid_round(extractor, tmp_path, 3)
    journal = persistence.journal_path(ModelStore(tmp_path))
    kept = journal.read_bytes()
    svc = service(extractor, tmp_path)
    until_inference(svc)
    journal.write_bytes(kept)  # as if the kill came between the model's save and the journal's removal
    after = service(extractor, tmp_path)
    assert after.status()["recovered"]["applied"] == "already" and after.status()["state"] == "inference"
    assert not journal.exists()


def test_a_round_stopped_without_annotations_leaves_no_journal(extractor, tmp_path):
    killed_mid_round(extractor, tmp_path / "a", 0)
    svc = service(extractor, tmp_path / "a")  # an empty journal: nothing to recover
    assert svc.status()["recovered"]["applied"] == "empty" and svc.status()["state"] == "inference"
    assert svc.command(["start", "refinement"]).startswith("ok refining")
    assert svc.command(["stop", "refinement"]).startswith("ok refinement stopped: no annotated frames")
    assert not persistence.journal_path(svc.store).exists()
