"""The detector's files under damage: every reader names the file and says what is wrong (empty, truncated,
garbled, of another kind); a writer killed with SIGKILL in the middle of a save leaves the previous version
loadable and a temporary file nobody lists; a full disk (a real ENOSPC, from ``/dev/full``) is an OSError
naming the file, with the previous version kept and no temporary file left."""
from __future__ import annotations

import errno
import json
import os
import select
import subprocess
import sys
import time

import pytest
import torch

from r1det.detection import serialization
from r1det.detection.offline.weights import load_stage
from r1det.detection.serialization import atomic_save, is_temporary, load_checked, read_torch
from r1det.detection.service.store import ModelStore
from r1det.files import FileError
from tests.helpers import ROOT

MODEL = "r1det-model"


def good_payload(n: int = 5000, version: int = 1) -> dict:
    return {"format": MODEL, "version": version, "weights": torch.arange(n, dtype=torch.float32)}


def damage(data: bytes, how: str) -> bytes:
    """``data`` emptied, cut in half, or with bytes flipped in its header or in the middle of its tensors."""
    if how == "empty":
        return b""
    if how == "half":
        return data[: len(data) // 2]
    if how == "garbled header":
        return bytes(b ^ 0x5A for b in data[:64]) + data[64:]
    if how == "garbled data":  # inside the tensor bytes: torch.load alone loads this without a word
        mid = len(data) // 2
        return data[:mid] + bytes(b ^ 0xFF for b in data[mid:mid + 32]) + data[mid + 32:]
    raise ValueError(how)


#: corruption -> what the message says (after "<path>: ")
SAYS = {
    "empty": "empty file (0 bytes)",
    "half": "truncated or garbled archive",
    "garbled header": "not a torch archive",
    "garbled data": "checksum error",
}


@pytest.fixture(scope="module")
def weights_bytes() -> bytes:
    return (ROOT / "models" / "offline_stage.pt").read_bytes()


@pytest.mark.parametrize("how", SAYS)
def test_a_damaged_model_file_is_a_file_error_naming_it(tmp_path, how):
    path = tmp_path / "m.pt"
    atomic_save(good_payload(), path)
    path.write_bytes(damage(path.read_bytes(), how))
    with pytest.raises(FileError) as e:
        load_checked(path, MODEL, 1)
    assert str(e.value).startswith(f"{path}: ") and SAYS[how] in str(e.value), e.value
    assert e.value.path == path and "\n" not in str(e.value)


@pytest.mark.parametrize("how", SAYS)
def test_damaged_off_line_weights_are_a_file_error_naming_them(tmp_path, how, weights_bytes):
    path = tmp_path / "w.pt"
    path.write_bytes(damage(weights_bytes, how))
    with pytest.raises(FileError) as e:
        load_stage(path)
    assert str(e.value).startswith(f"{path}: ") and SAYS[how] in str(e.value), e.value


def test_files_of_another_kind_say_what_they_are(tmp_path):
    dataset, model, js, legacy = (tmp_path / n for n in ("d.pt", "m.pt", "j.pt", "legacy.pt"))
    atomic_save({"format": "r1det-dataset", "version": 1, "feature_dim": 4, "frames": []}, dataset)
    atomic_save(good_payload(), model)
    js.write_text(json.dumps({"model": "last"}))
    torch.save([1, 2], legacy, _use_new_zipfile_serialization=False)  # a legacy (pickle) torch file
    cases = [
        (lambda: load_checked(dataset, MODEL, 1), f"{dataset}: not an r1det-model file (format 'r1det-dataset')"),
        (lambda: load_checked(model, MODEL, 2), f"{model}: r1det-model format version 1; this r1det reads version 2"),
        (lambda: load_checked(js, MODEL, 1),
         f"{js}: not an r1det-model file: not a torch archive (starts with b'{{\"mo')"),
        (lambda: load_checked(legacy, MODEL, 1), f"{legacy}: not an r1det-model file: not a torch archive"),
        (lambda: load_stage(model), f"{model}: not an r1det off-line stage weights file (format 'r1det-model'"),
        (lambda: load_checked(tmp_path, MODEL, 1), f"{tmp_path}: is a folder, not an r1det-model file"),
    ]
    for load, says in cases:
        with pytest.raises(FileError) as e:
            load()
        assert str(e.value).startswith(says), (str(e.value), says)
    with pytest.raises(FileNotFoundError, match=f"no r1det-model file at {tmp_path / 'nope.pt'}"):
        load_checked(tmp_path / "nope.pt", MODEL, 1)
    with pytest.raises(FileNotFoundError, match="off-line stage weights not found at"):
        load_stage(tmp_path / "nope.pt")


def test_weights_with_parameters_that_do_not_fit_are_a_file_error(tmp_path, weights_bytes):
    (tmp_path / "w.pt").write_bytes(weights_bytes)
    payload = read_torch(tmp_path / "w.pt", "weights")
    assert isinstance(payload, dict)
    payload["state_dict"] = {k: v for i, (k, v) in enumerate(payload["state_dict"].items()) if i}  # one missing
    atomic_save(payload, tmp_path / "w.pt")
    with pytest.raises(FileError, match=r"w\.pt: damaged off-line stage weights file \(RuntimeError: Error\(s\) "
                                        "in loading state_dict"):
        load_stage(tmp_path / "w.pt")


# ---------------------------------------------------------------- a writer killed in the middle of a save
WRITER = """
import os, sys, threading, torch
from r1det.detection.serialization import atomic_write
path, ready = sys.argv[1], int(sys.argv[2])

class Stall:  # torch.save writes through this; after 1 MB it says so and blocks for ever
    def __init__(self, fh):
        self.fh, self.n = fh, 0
    def write(self, data):
        self.fh.write(data)
        self.n += len(data)
        if self.n > 1_000_000:
            self.fh.flush()
            os.write(ready, b"x")
            threading.Event().wait()
        return len(data)
    def flush(self):
        self.fh.flush()

payload = {"format": "r1det-model", "version": 1, "weights": torch.ones(2_000_000)}
atomic_write(path, lambda fh: torch.save(payload, Stall(fh)))
"""


def test_a_writer_killed_mid_save_leaves_the_previous_version_and_an_unlisted_temporary(tmp_path):
    store = ModelStore(tmp_path / "data")
    path = store.path("model", "good")
    atomic_save(good_payload(), path)
    before = path.read_bytes()
    ready, ready_w = os.pipe()
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path), str(ready_w)], pass_fds=(ready_w,),
                            stderr=subprocess.PIPE)
    os.close(ready_w)
    try:
        readable, _, _ = select.select([ready], [], [], 180)
        assert readable, "the writer never reached the middle of its save"
        assert os.read(ready, 1) == b"x", proc.communicate(timeout=30)[1].decode()
        temps = [p for p in path.parent.iterdir() if p != path]
        assert len(temps) == 1 and temps[0].stat().st_size > 1_000_000  # half-written, beside the good one
        proc.kill()
        assert proc.wait(timeout=30) == -9
    finally:
        os.close(ready)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert path.read_bytes() == before
    torch.testing.assert_close(load_checked(path, MODEL, 1)["weights"], good_payload()["weights"])
    (temp,) = [p for p in path.parent.iterdir() if p != path]
    assert is_temporary(temp) and temp.name.startswith(".good.pt.")
    assert store.names("model") == ["good"]  # `list models` does not show it; no name can load it (a dot)
    assert store.remove_stale_temporaries(older_than=600) == []  # it might be a live writer's
    old = time.time() - 3600
    os.utime(temp, (old, old))
    assert store.remove_stale_temporaries(older_than=600) == [temp]
    assert sorted(p.name for p in path.parent.iterdir()) == ["good.pt"]


def test_stale_temporaries_are_only_those_of_atomic_write(tmp_path):
    names = [".m.pt.abc.tmp", "m.pt", ".hidden", "x.tmp"]
    for n in names:
        (tmp_path / n).write_bytes(b"x")
        os.utime(tmp_path / n, (0, 0))
    assert serialization.remove_stale_temporaries(tmp_path, older_than=1) == [tmp_path / ".m.pt.abc.tmp"]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names[1:])
    assert serialization.remove_stale_temporaries(tmp_path / "missing") == []


# ---------------------------------------------------------------- a full disk
@pytest.mark.parametrize("size", [10, 2_000_000], ids=["small (fails at flush)", "large (fails in torch.save)"])
def test_a_full_disk_is_an_os_error_naming_the_file_and_keeps_the_old_one(tmp_path, full_disk, size):
    path = tmp_path / "full.pt"  # see the full_disk fixture
    path.write_bytes(b"the previous version")  # written before the disk filled up
    with pytest.raises(OSError) as e:
        atomic_save(good_payload(size), path)
    assert e.value.errno == errno.ENOSPC and e.value.filename == str(path)
    assert str(e.value) == f"[Errno 28] No space left on device: '{path}'"
    assert path.read_bytes() == b"the previous version"
    assert os.listdir(path.parent) == ["full.pt"]  # no temporary left
