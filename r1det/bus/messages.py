"""Typed messages and their msgpack codecs.

Why one file of 580 lines: the wire format is read in one place, every message type beside the one codec
that validates it.

Every message is a msgpack map with a type tag ``_t`` and the envelope ``seq`` (int, set by the
sending port unless the sender chose one, e.g. to match a frame's RGB, depth and ground truth) and
``stamp`` (seconds since the epoch, or simulation time). Arrays travel as raw bytes plus shape, with
a fixed dtype per field. :func:`decode` validates everything (type tag, keys, dtypes, shapes, finite
boxes) and raises :class:`DecodeError` for anything else, so a port can drop and count bad input.

Wire format: ``u32 little-endian N`` · ``N bytes of msgpack map`` · the arrays' raw bytes, in order.
In the map an array is ``{"shape": [...], "oob": i}`` and ``"_oob"`` lists the byte length of each
array. Keeping the arrays out of the msgpack map (instead of msgpack ``bin`` values) saves a copy of
every image on both sides: msgpack would copy a 0.9 MB frame into its buffer when packing and into a
new ``bytes`` when unpacking, which cost 3/4 of the image throughput in ``r1det bench bus``.

Decoded arrays are read-only views on the received bytes (no copy); ``.copy()`` them to modify.
"""
from __future__ import annotations

import math
import numbers
import struct
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar, TypeVar, overload

import msgpack
import numpy as np

from r1det.bus import bottle


class DecodeError(ValueError):
    """A payload that is not a valid message of the expected type."""


def _now() -> float:
    return time.time()


#: a message class, for the functions that return an instance of the class they are given
M = TypeVar("M", bound="Message")

# ---------------------------------------------------------------- array helpers

class _Buffer:
    """An array on its way out: replaced by ``{"shape", "oob"}`` when the message is framed."""

    __slots__ = ("shape", "view")

    def __init__(self, a: np.ndarray) -> None:
        self.shape = list(a.shape)
        self.view = a.data.cast("B") if a.size else memoryview(b"")  # a.data: memoryview(a)


def _pack_array(a: np.ndarray, dtype: str) -> _Buffer:
    return _Buffer(np.ascontiguousarray(a, dtype=dtype))


def _unpack_array(d: Any, dtype: str, what: str, ndim: int | None = None) -> np.ndarray:
    if not isinstance(d, dict) or "shape" not in d or "data" not in d:
        raise DecodeError(f"{what}: expected an array map with shape and data")
    shape, data = d["shape"], d["data"]
    if not isinstance(shape, list) or not all(isinstance(s, int) and s >= 0 for s in shape):
        raise DecodeError(f"{what}: bad shape {shape!r}")
    if ndim is not None and len(shape) != ndim:
        raise DecodeError(f"{what}: expected {ndim} dimensions, got shape {shape}")
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise DecodeError(f"{what}: data must be bytes")
    dt = np.dtype(dtype)
    if len(data) != math.prod(shape) * dt.itemsize:
        raise DecodeError(f"{what}: {len(data)} bytes do not fill shape {shape} of {dtype}")
    return np.frombuffer(data, dtype=dt).reshape(shape)


def _boxes(boxes: Any) -> np.ndarray:
    b = np.asarray(boxes, dtype=np.float32).reshape(-1, 4) if len(boxes) else np.zeros((0, 4), np.float32)
    return b


def _check_boxes(b: np.ndarray, what: str) -> None:
    if b.ndim != 2 or b.shape[1] != 4:
        raise DecodeError(f"{what}: boxes must be N×4, got {b.shape}")
    if b.size and (not np.isfinite(b).all() or (b[:, 2] < b[:, 0]).any() or (b[:, 3] < b[:, 1]).any()):
        raise DecodeError(f"{what}: boxes must be finite [x1, y1, x2, y2] with x1 <= x2, y1 <= y2")


def _image_size(width: Any, height: Any, what: str) -> tuple[int, int]:
    """An image size in pixels as two ints: both positive, or both 0 (unknown); raises ValueError."""
    ok = all(isinstance(v, numbers.Integral) and not isinstance(v, bool) and int(v) >= 0 for v in (width, height))
    if not ok or (width == 0) != (height == 0):
        raise ValueError(f"{what}: width and height must be integers, both > 0 or both 0 (unknown), "
                         f"got {width!r} x {height!r}")
    return int(width), int(height)


def _labelled_boxes(labels: list[str], boxes: np.ndarray) -> str:
    """``(mug 10 20 50 80) (cup ...)``: labels with their boxes in whole pixels, for ``summary()``."""
    return " ".join(f"({lab} {b[0]:.0f} {b[1]:.0f} {b[2]:.0f} {b[3]:.0f})" for lab, b in zip(labels, boxes))


def _bottle_values(values: list[Any], depth: int = 0) -> bool:
    """Whether ``values`` holds only what a Bottle line can say: str, int, finite float, lists of them
    (nested at most 32 deep); not bool, None, bytes or maps, which ``format_bottle`` cannot write."""
    for v in values:
        if isinstance(v, list):
            if depth >= 32 or not _bottle_values(v, depth + 1):
                return False
        elif isinstance(v, bool) or not isinstance(v, (str, int, float)):
            return False
        elif isinstance(v, float) and not math.isfinite(v):
            return False
    return True


def _str_list(v: Any, what: str) -> list[str]:
    if not isinstance(v, list) or not all(isinstance(s, str) for s in v):
        raise DecodeError(f"{what}: expected a list of strings")
    return v


# ---------------------------------------------------------------- message types

@dataclass(eq=False)
class Message:
    """Base of all messages: the envelope."""

    TYPE: ClassVar[str] = "Message"
    seq: int = -1
    stamp: float = 0.0

    def _body(self) -> dict[str, Any]:
        raise NotImplementedError

    @classmethod
    def _from_body(cls, d: dict[str, Any], seq: int, stamp: float) -> Message:
        raise NotImplementedError

    def summary(self) -> str:
        """One human-readable line (used by ``r1det read``)."""
        return self.TYPE


REGISTRY: dict[str, type[Message]] = {}


def register(cls: type[Message]) -> type[Message]:
    REGISTRY[cls.TYPE] = cls
    return cls


IMAGE_ENCODINGS = ("rgb8", "depth32f", "jpeg")


@register
@dataclass(eq=False)
class Image(Message):
    """A camera image. ``data``: uint8 [H, W, 3] for rgb8, float32 [H, W] metres for depth32f,
    the JPEG bytes (uint8 [K]) for jpeg."""

    TYPE: ClassVar[str] = "Image"
    width: int = 0
    height: int = 0
    encoding: str = "rgb8"
    data: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3), np.uint8))

    @classmethod
    def rgb(cls, array: np.ndarray, seq: int = -1, stamp: float | None = None) -> Image:
        a = np.asarray(array)
        if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
            raise ValueError(f"an rgb8 image is uint8 [H, W, 3], got {a.dtype} {a.shape}")
        return cls(seq, _now() if stamp is None else stamp, a.shape[1], a.shape[0], "rgb8", a)

    @classmethod
    def depth(cls, array: np.ndarray, seq: int = -1, stamp: float | None = None) -> Image:
        a = np.asarray(array, dtype=np.float32)
        if a.ndim != 2:
            raise ValueError(f"a depth32f image is float32 [H, W] metres, got shape {a.shape}")
        return cls(seq, _now() if stamp is None else stamp, a.shape[1], a.shape[0], "depth32f", a)

    @classmethod
    def jpeg(cls, array: np.ndarray, quality: int = 90, seq: int = -1, stamp: float | None = None) -> Image:
        import cv2

        a = np.asarray(array)
        ok, buf = cv2.imencode(".jpg", a[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
        if not ok:
            raise ValueError("JPEG encoding failed")
        return cls(seq, _now() if stamp is None else stamp, a.shape[1], a.shape[0], "jpeg", buf.reshape(-1))

    def to_array(self) -> np.ndarray:
        """uint8 [H, W, 3] RGB (JPEG decoded) or float32 [H, W] depth in metres."""
        if self.encoding != "jpeg":
            return self.data
        import cv2

        img = cv2.imdecode(np.asarray(self.data, np.uint8), cv2.IMREAD_COLOR)
        if img is None or img.shape[:2] != (self.height, self.width):
            raise DecodeError("JPEG payload does not decode to the announced size")
        return img[:, :, ::-1]

    def _body(self) -> dict[str, Any]:
        if self.encoding not in IMAGE_ENCODINGS:
            raise ValueError(f"image encoding must be one of {IMAGE_ENCODINGS}")
        dtype = "float32" if self.encoding == "depth32f" else "uint8"
        return {"width": self.width, "height": self.height, "encoding": self.encoding,
                "data": _pack_array(self.data, dtype)}

    @classmethod
    def _from_body(cls, d: dict[str, Any], seq: int, stamp: float) -> Image:
        w, h, enc = d.get("width"), d.get("height"), d.get("encoding")
        if not (isinstance(w, int) and isinstance(h, int) and w > 0 and h > 0):
            raise DecodeError(f"Image: width/height must be positive integers, got {w!r}×{h!r}")
        if enc not in IMAGE_ENCODINGS:
            raise DecodeError(f"Image: encoding must be one of {IMAGE_ENCODINGS}, got {enc!r}")
        if enc == "rgb8":
            data = _unpack_array(d.get("data"), "uint8", "Image", 3)
            expect: tuple[int, ...] = (h, w, 3)
        elif enc == "depth32f":
            data = _unpack_array(d.get("data"), "float32", "Image", 2)
            expect = (h, w)
        else:
            data = _unpack_array(d.get("data"), "uint8", "Image", 1)
            expect = data.shape
        if data.shape != expect:
            raise DecodeError(f"Image: data shape {data.shape} does not match {w}×{h} {enc}")
        return cls(seq, stamp, w, h, enc, data)

    def summary(self) -> str:
        return f"Image {self.width}x{self.height} {self.encoding}"


@register
@dataclass(eq=False)
class Detections(Message):
    """Boxes found on one image. boxes: float32 [N, 4] (x1, y1, x2, y2) 0-based pixels;
    scores: float32 [N]; labels: N class names; classes: the detector's full class list;
    width, height: size in pixels of the image the boxes are on (0, 0: not known, as in messages from
    senders written before the fields existed; readers then fall back to their configured size)."""

    TYPE: ClassVar[str] = "Detections"
    image_seq: int = -1
    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))
    scores: np.ndarray = field(default_factory=lambda: np.zeros((0,), np.float32))
    labels: list[str] = field(default_factory=list)
    classes: list[str] = field(default_factory=list)
    width: int = 0
    height: int = 0

    def __post_init__(self) -> None:
        self.boxes = _boxes(self.boxes)
        self.scores = np.asarray(self.scores, dtype=np.float32).reshape(-1)
        if not (len(self.boxes) == len(self.scores) == len(self.labels)):
            raise ValueError(
                f"Detections: {len(self.boxes)} boxes, {len(self.scores)} scores and "
                f"{len(self.labels)} labels must have the same length"
            )
        self.width, self.height = _image_size(self.width, self.height, "Detections")

    @property
    def size(self) -> tuple[int, int] | None:
        """(width, height) of the image in pixels, or None when the sender did not say."""
        return (self.width, self.height) if self.width else None

    def _body(self) -> dict[str, Any]:
        return {"image_seq": self.image_seq, "boxes": _pack_array(self.boxes, "float32"),
                "scores": _pack_array(self.scores, "float32"), "labels": list(self.labels),
                "classes": list(self.classes), "width": self.width, "height": self.height}

    @classmethod
    def _from_body(cls, d: dict[str, Any], seq: int, stamp: float) -> Detections:
        boxes = _unpack_array(d.get("boxes"), "float32", "Detections.boxes", 2)
        _check_boxes(boxes, "Detections")
        scores = _unpack_array(d.get("scores"), "float32", "Detections.scores", 1)
        if not np.isfinite(scores).all():
            raise DecodeError("Detections: scores must be finite")
        image_seq = d.get("image_seq")
        if not isinstance(image_seq, int):
            raise DecodeError("Detections: image_seq must be an integer")
        try:
            return cls(seq, stamp, image_seq, boxes, scores, _str_list(d.get("labels"), "labels"),
                       _str_list(d.get("classes", []), "classes"), d.get("width", 0), d.get("height", 0))
        except ValueError as e:
            raise DecodeError(str(e)) from None

    def summary(self) -> str:
        items = " ".join(
            f"({lab} {s:.2f} {b[0]:.0f} {b[1]:.0f} {b[2]:.0f} {b[3]:.0f})"
            for lab, s, b in zip(self.labels, self.scores, self.boxes)
        )
        return f"Detections image_seq={self.image_seq} n={len(self.labels)} {items}".rstrip()


@register
@dataclass(eq=False)
class GroundTruth(Message):
    """True visible boxes of one rendered frame (evaluation and the simulated teacher only).
    boxes: float32 [N, 4] xyxy pixels; visible_px: int32 [N] visible pixel counts."""

    TYPE: ClassVar[str] = "GroundTruth"
    image_seq: int = -1
    camera: str = "head"
    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))
    labels: list[str] = field(default_factory=list)
    visible_px: np.ndarray = field(default_factory=lambda: np.zeros((0,), np.int32))

    def __post_init__(self) -> None:
        self.boxes = _boxes(self.boxes)
        self.visible_px = np.asarray(self.visible_px, dtype=np.int32).reshape(-1)
        if not (len(self.boxes) == len(self.labels) == len(self.visible_px)):
            raise ValueError("GroundTruth: boxes, labels and visible_px must have the same length")

    def _body(self) -> dict[str, Any]:
        return {"image_seq": self.image_seq, "camera": self.camera,
                "boxes": _pack_array(self.boxes, "float32"), "labels": list(self.labels),
                "visible_px": _pack_array(self.visible_px, "int32")}

    @classmethod
    def _from_body(cls, d: dict[str, Any], seq: int, stamp: float) -> GroundTruth:
        boxes = _unpack_array(d.get("boxes"), "float32", "GroundTruth.boxes", 2)
        _check_boxes(boxes, "GroundTruth")
        vis = _unpack_array(d.get("visible_px"), "int32", "GroundTruth.visible_px", 1)
        if not isinstance(d.get("image_seq"), int) or not isinstance(d.get("camera"), str):
            raise DecodeError("GroundTruth: image_seq must be an integer and camera a string")
        try:
            return cls(seq, stamp, d["image_seq"], d["camera"], boxes, _str_list(d.get("labels"), "labels"), vis)
        except ValueError as e:
            raise DecodeError(str(e)) from None

    def summary(self) -> str:
        items = _labelled_boxes(self.labels, self.boxes)
        return f"GroundTruth {self.camera} image_seq={self.image_seq} n={len(self.labels)} {items}".rstrip()


@register
@dataclass(eq=False)
class Joints(Message):
    """Joint positions (state) or targets (command): names and values (metres or radians)."""

    TYPE: ClassVar[str] = "Joints"
    names: list[str] = field(default_factory=list)
    positions: np.ndarray = field(default_factory=lambda: np.zeros((0,), np.float64))

    def __post_init__(self) -> None:
        self.positions = np.asarray(self.positions, dtype=np.float64).reshape(-1)
        if len(self.names) != len(self.positions):
            raise ValueError("Joints: names and positions must have the same length")

    def as_dict(self) -> dict[str, float]:
        return {n: float(p) for n, p in zip(self.names, self.positions)}

    def _body(self) -> dict[str, Any]:
        return {"names": list(self.names), "positions": _pack_array(self.positions, "float64")}

    @classmethod
    def _from_body(cls, d: dict[str, Any], seq: int, stamp: float) -> Joints:
        pos = _unpack_array(d.get("positions"), "float64", "Joints.positions", 1)
        if not np.isfinite(pos).all():
            raise DecodeError("Joints: positions must be finite")
        try:
            return cls(seq, stamp, _str_list(d.get("names"), "names"), pos)
        except ValueError as e:
            raise DecodeError(str(e)) from None

    def summary(self) -> str:
        return "Joints " + " ".join(f"{n}={p:.4f}" for n, p in zip(self.names, self.positions))


@register
@dataclass(eq=False)
class AnnotationRequest(Message):
    """An image to annotate, with proposed boxes (float32 [N, 4] xyxy pixels) and why it is asked."""

    TYPE: ClassVar[str] = "AnnotationRequest"
    request_id: str = ""
    image: Image = field(default_factory=Image)
    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))
    labels: list[str] = field(default_factory=list)
    scores: np.ndarray = field(default_factory=lambda: np.zeros((0,), np.float32))
    reason: str = ""

    def __post_init__(self) -> None:
        self.boxes = _boxes(self.boxes)
        self.scores = np.asarray(self.scores, dtype=np.float32).reshape(-1)
        if not (len(self.boxes) == len(self.labels) == len(self.scores)):
            raise ValueError("AnnotationRequest: boxes, labels and scores must have the same length")

    def _body(self) -> dict[str, Any]:
        return {"request_id": self.request_id, "image": _encode_map(self.image),
                "boxes": _pack_array(self.boxes, "float32"), "labels": list(self.labels),
                "scores": _pack_array(self.scores, "float32"), "reason": self.reason}

    @classmethod
    def _from_body(cls, d: dict[str, Any], seq: int, stamp: float) -> AnnotationRequest:
        image = _decode_map(d.get("image"), Image)
        boxes = _unpack_array(d.get("boxes"), "float32", "AnnotationRequest.boxes", 2)
        _check_boxes(boxes, "AnnotationRequest")
        scores = _unpack_array(d.get("scores"), "float32", "AnnotationRequest.scores", 1)
        if not isinstance(d.get("request_id"), str) or not isinstance(d.get("reason"), str):
            raise DecodeError("AnnotationRequest: request_id and reason must be strings")
        try:
            return cls(seq, stamp, d["request_id"], image, boxes, _str_list(d.get("labels"), "labels"),
                       scores, d["reason"])
        except ValueError as e:
            raise DecodeError(str(e)) from None

    def summary(self) -> str:
        return (f"AnnotationRequest id={self.request_id} image_seq={self.image.seq} "
                f"n={len(self.labels)} reason={self.reason!r}")


@register
@dataclass(eq=False)
class Annotation(Message):
    """The boxes (float32 [N, 4] xyxy pixels) and labels given for a request, and who gave them
    (``human:<name>``, ``tracker``, ``teacher``, ``self``). ``image`` is attached when the
    receiver needs it (refinement)."""

    TYPE: ClassVar[str] = "Annotation"
    request_id: str = ""
    image_seq: int = -1
    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))
    labels: list[str] = field(default_factory=list)
    annotator: str = ""
    image: Image | None = None

    def __post_init__(self) -> None:
        self.boxes = _boxes(self.boxes)
        if len(self.boxes) != len(self.labels):
            raise ValueError("Annotation: boxes and labels must have the same length")

    def _body(self) -> dict[str, Any]:
        return {"request_id": self.request_id, "image_seq": self.image_seq,
                "boxes": _pack_array(self.boxes, "float32"), "labels": list(self.labels),
                "annotator": self.annotator,
                "image": None if self.image is None else _encode_map(self.image)}

    @classmethod
    def _from_body(cls, d: dict[str, Any], seq: int, stamp: float) -> Annotation:
        boxes = _unpack_array(d.get("boxes"), "float32", "Annotation.boxes", 2)
        _check_boxes(boxes, "Annotation")
        image = None if d.get("image") is None else _decode_map(d["image"], Image)
        if not isinstance(d.get("request_id"), str) or not isinstance(d.get("annotator"), str) \
                or not isinstance(d.get("image_seq"), int):
            raise DecodeError("Annotation: request_id/annotator must be strings, image_seq an integer")
        try:
            return cls(seq, stamp, d["request_id"], d["image_seq"], boxes,
                       _str_list(d.get("labels"), "labels"), d["annotator"], image)
        except ValueError as e:
            raise DecodeError(str(e)) from None

    def summary(self) -> str:
        items = _labelled_boxes(self.labels, self.boxes)
        return f"Annotation id={self.request_id} by={self.annotator} image_seq={self.image_seq} {items}".rstrip()


@register
@dataclass(eq=False)
class Bottle(Message):
    """A text command or sentence, tokenised like a YARP Bottle (see :mod:`r1det.bus.bottle`)."""

    TYPE: ClassVar[str] = "Bottle"
    values: list[Any] = field(default_factory=list)

    @classmethod
    def parse(cls, line: str, seq: int = -1, stamp: float | None = None) -> Bottle:
        return cls(seq, _now() if stamp is None else stamp, bottle.parse(line))

    @property
    def text(self) -> str:
        return bottle.format_bottle(self.values)

    def _body(self) -> dict[str, Any]:
        return {"values": self.values}

    @classmethod
    def _from_body(cls, d: dict[str, Any], seq: int, stamp: float) -> Bottle:
        values = d.get("values")
        if not isinstance(values, list) or not _bottle_values(values):
            raise DecodeError("Bottle: values must be a list of strings, integers, finite floats and such lists")
        return cls(seq, stamp, values)

    def summary(self) -> str:
        return self.text


# ---------------------------------------------------------------- codec

def _encode_map(msg: Message) -> dict[str, Any]:
    body = msg._body()
    body["_t"] = msg.TYPE
    body["seq"] = int(msg.seq)
    body["stamp"] = float(msg.stamp)
    return body


@overload
def _decode_map(d: Any, expected: type[M]) -> M: ...
@overload
def _decode_map(d: Any, expected: None) -> Message: ...
def _decode_map(d: Any, expected: type[Message] | None) -> Message:
    if not isinstance(d, dict):
        raise DecodeError("payload is not a msgpack map")
    tag = d.get("_t")
    cls = REGISTRY.get(tag) if isinstance(tag, str) else None
    if cls is None:
        raise DecodeError(f"unknown message type {tag!r}")
    if expected is not None and expected is not Message and cls is not expected:
        raise DecodeError(f"expected a {expected.TYPE} message, got {tag}")
    seq, stamp = d.get("seq"), d.get("stamp")
    if not isinstance(seq, int) or not isinstance(stamp, (int, float)) or not math.isfinite(stamp):
        raise DecodeError("envelope: seq must be an integer and stamp a finite number")
    try:
        return cls._from_body(d, seq, float(stamp))
    except DecodeError:
        raise
    except (KeyError, TypeError, ValueError) as e:
        raise DecodeError(f"{tag}: {e}") from None


def _extract_buffers(obj: Any, buffers: list[memoryview]) -> Any:
    if isinstance(obj, _Buffer):
        buffers.append(obj.view)
        return {"shape": obj.shape, "oob": len(buffers) - 1}
    if isinstance(obj, dict):
        return {k: _extract_buffers(v, buffers) for k, v in obj.items()}
    return obj


def _attach_buffers(obj: Any, buffers: list[memoryview]) -> Any:
    if isinstance(obj, dict):
        if "oob" in obj and "shape" in obj:
            i = obj["oob"]
            if not isinstance(i, int) or not 0 <= i < len(buffers):
                raise DecodeError(f"array refers to buffer {i!r} of {len(buffers)}")
            return {"shape": obj["shape"], "data": buffers[i]}
        return {k: _attach_buffers(v, buffers) for k, v in obj.items()}
    return obj


_HEADER = struct.Struct("<I")


def encode(msg: Message) -> bytes:
    """Serialise a message: length-prefixed msgpack map followed by its arrays' bytes."""
    buffers: list[memoryview] = []
    header = _extract_buffers(_encode_map(msg), buffers)
    header["_oob"] = [b.nbytes for b in buffers]
    packed = msgpack.packb(header, use_bin_type=True)
    return b"".join([_HEADER.pack(len(packed)), packed, *buffers])


@overload
def decode(payload: bytes, expected: type[M], max_size: int = ...) -> M: ...
@overload
def decode(payload: bytes, expected: None = None, max_size: int = ...) -> Message: ...
def decode(payload: bytes, expected: type[Message] | None = None, max_size: int = 64 * 1024 * 1024) -> Message:
    """Parse and validate a payload; raise DecodeError for anything not a valid ``expected``."""
    if len(payload) > max_size:
        raise DecodeError(f"payload of {len(payload)} bytes exceeds the {max_size}-byte limit")
    if len(payload) < _HEADER.size:
        raise DecodeError(f"payload of {len(payload)} bytes is too short for a message")
    (n,) = _HEADER.unpack_from(payload)
    if n > len(payload) - _HEADER.size or n > 1 << 20:
        raise DecodeError(f"header length {n} does not fit a {len(payload)}-byte payload")
    view = memoryview(payload)
    try:
        d = msgpack.unpackb(view[_HEADER.size:_HEADER.size + n], raw=False, strict_map_key=True,
                            max_bin_len=1 << 20, max_str_len=1 << 20, max_array_len=1 << 16, max_map_len=1 << 10)
    except Exception as e:  # msgpack raises several unrelated types on garbage
        raise DecodeError(f"not msgpack: {type(e).__name__}: {e}") from None
    if not isinstance(d, dict):
        raise DecodeError("payload is not a msgpack map")
    lengths = d.pop("_oob", None)
    if not isinstance(lengths, list) or not all(isinstance(x, int) and x >= 0 for x in lengths):
        raise DecodeError("missing or bad buffer table")
    offset = _HEADER.size + n
    if offset + sum(lengths) != len(payload):
        raise DecodeError(f"buffers of {sum(lengths)} bytes do not fill the {len(payload) - offset} bytes "
                          "after the header")
    buffers = []
    for length in lengths:
        buffers.append(view[offset:offset + length])
        offset += length
    return _decode_map(_attach_buffers(d, buffers), expected)


def message_type(name: str) -> type[Message]:
    """The message class for a type name (``Image``, ``Detections``...)."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown message type {name!r}; known: {sorted(REGISTRY)}") from None


__all__ = ["Message", "Image", "Detections", "GroundTruth", "Joints", "AnnotationRequest", "Annotation",
           "Bottle", "DecodeError", "encode", "decode", "message_type", "REGISTRY"]
