"""The annotations of a refinement round, journalled to disk as the detector accepts them, so that a detector
killed mid-round (``kill -9``, a power cut) loses none of the annotations it acknowledged.

A refinement round keeps its annotated frames in memory until ``stop refinement`` updates the model. The
journal is the round's copy on disk: each accepted annotation is appended and ``fsync``-ed *before* it is
counted (the count in ``status`` is the acknowledgement), and at start-up a detector that finds a journal
recovers its annotations into an update of the model (:meth:`DetectorService.recover`). The journal is
removed once the updated model is saved; the round id it carries is written into ``last.json`` with that
model, so a detector killed between the two does not apply the round twice.

Why a format of our own: the records must be appendable one at a time and readable after a kill cut the last
one short. ``torch.save`` / ``np.savez`` write whole files. A record here is ``<u32 length><u32 crc32>`` then
``length`` bytes: a ``<u32>``-prefixed JSON header (image_seq, annotator, labels, boxes xyxy pixels, image
shape) and the raw RGB bytes. Reading stops at the first record that is short or fails its CRC (the torn tail
of a kill) and counts it. The file starts with :data:`MAGIC` and one JSON line with the round id.
"""
from __future__ import annotations

import json
import os
import struct
import uuid
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np

MAGIC = b"R1DET-ANNOTATION-JOURNAL 1\n"
_RECORD = struct.Struct("<II")  # payload length (bytes), crc32 of the payload
_HEADER = struct.Struct("<I")   # JSON header length (bytes)
#: a record larger than this is taken as corruption (a 4K RGB frame is 25 MB)
MAX_RECORD = 64 * 1024 * 1024


@dataclass
class JournalRecord:
    """One acknowledged annotation: the frame (RGB uint8 [H, W, 3]) and its boxes float32 [K, 4] xyxy pixels."""

    image_seq: int
    image: np.ndarray
    boxes: np.ndarray
    labels: list[str]
    annotator: str


@dataclass
class JournalContents:
    """What :func:`read_journal` found: the round id, the whole records, and how many torn ones ended it."""

    round_id: str
    records: list[JournalRecord] = field(default_factory=list)
    torn: int = 0


class AnnotationJournal:
    """Appends one round's accepted annotations to ``path`` (created, or truncated if it exists).

    Not thread-safe: the caller holds the refinement session's lock.
    """

    def __init__(self, path: str | os.PathLike[str], round_id: str | None = None, resume: bool = False) -> None:
        """``resume``: append to the journal of round ``round_id`` already at ``path`` (recovered at start-up)
        instead of starting one."""
        self.path = Path(path)
        self.records = 0  # appended by this object
        if resume:
            if round_id is None:
                raise ValueError("resuming a journal needs its round id")
            self.round_id = round_id
            self._file: BinaryIO | None = open(self.path, "ab")
            return
        self.round_id = round_id or uuid.uuid4().hex
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        self._file.write(MAGIC + json.dumps({"round": self.round_id}).encode() + b"\n")
        self._sync()

    def append(self, image_seq: int, image: np.ndarray, boxes: np.ndarray, labels: list[str],
               annotator: str) -> None:
        """Write one annotation and ``fsync`` it; raises OSError (e.g. a full disk) if it is not on disk."""
        if self._file is None:
            raise ValueError(f"journal {self.path} is closed")
        img = np.ascontiguousarray(image, np.uint8)
        header = json.dumps({"image_seq": int(image_seq), "annotator": annotator, "labels": list(labels),
                             "boxes": np.asarray(boxes, np.float32).reshape(-1, 4).tolist(),
                             "shape": list(img.shape)}).encode()
        payload = _HEADER.pack(len(header)) + header + img.tobytes()
        self._file.write(_RECORD.pack(len(payload), zlib.crc32(payload)) + payload)
        self._sync()
        self.records += 1

    def _sync(self) -> None:
        assert self._file is not None
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def remove(self) -> None:
        """Close and delete the file (the round's update is saved)."""
        self.close()
        self.path.unlink(missing_ok=True)


def read_journal(path: str | os.PathLike[str]) -> JournalContents:
    """The records of the journal at ``path``, up to the first torn one.

    Raises:
        FileNotFoundError: no journal there.
        ValueError: the file is not a journal (its first line), naming the file.
    """
    path = Path(path)
    data = path.read_bytes()
    if not data.startswith(MAGIC):
        raise ValueError(f"{path} is not an annotation journal (it does not start with {MAGIC!r})")
    end = data.find(b"\n", len(MAGIC))
    try:
        round_id = str(json.loads(data[len(MAGIC):end])["round"])
    except (ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{path}: the journal's round line is unreadable ({e})") from None
    out = JournalContents(round_id)
    pos = end + 1
    while pos < len(data):
        record = _record_at(data, pos)
        if record is None:
            out.torn += 1  # a kill cut it short, or the bytes are damaged: nothing after it is trusted
            break
        out.records.append(record[0])
        pos = record[1]
    return out


def _record_at(data: bytes, pos: int) -> tuple[JournalRecord, int] | None:
    """The record at ``pos`` and the position after it; None if it is short, fails its CRC or is malformed."""
    if pos + _RECORD.size > len(data):
        return None
    length, crc = _RECORD.unpack_from(data, pos)
    start, stop = pos + _RECORD.size, pos + _RECORD.size + length
    if length > MAX_RECORD or stop > len(data) or zlib.crc32(data[start:stop]) != crc:
        return None
    try:
        (hlen,) = _HEADER.unpack_from(data, start)
        h = json.loads(data[start + _HEADER.size:start + _HEADER.size + hlen])
        shape = tuple(int(v) for v in h["shape"])
        pixels = data[start + _HEADER.size + hlen:stop]
        if len(shape) != 3 or shape[2] != 3 or len(pixels) != shape[0] * shape[1] * 3:
            return None
        image = np.frombuffer(pixels, np.uint8).reshape(shape).copy()
        boxes = np.asarray(h["boxes"], np.float32).reshape(-1, 4)
        return JournalRecord(int(h["image_seq"]), image, boxes, [str(v) for v in h["labels"]],
                             str(h["annotator"])), stop
    except (ValueError, KeyError, TypeError, struct.error):
        return None
