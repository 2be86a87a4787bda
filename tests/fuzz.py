"""Hypothesis strategies for fuzzing r1det's ports and RPC ports: wire payloads for a port's message type and
command lines for a module's RPC port.

Data ports (``msg_type`` is a :class:`~r1det.bus.messages.Message` class, as in a module's ``ports()`` table):

* :func:`invalid_payloads` - what :func:`~r1det.bus.messages.decode` must reject, so a port drops and counts
  it: random bytes, framed random bytes and msgpack values that are not messages, valid messages of the
  *other* types, and valid messages of the right type mutated (wrong shapes and dtypes, NaN/inf values,
  inverted boxes, wrong-length label lists, missing keys, wrong field types, bad envelopes, bad buffer
  tables, truncated or padded payloads). Filtered by ``decode`` itself, so every draw is invalid.
* :func:`odd_payloads` - valid but unusual messages of the type, which ``decode`` accepts and the module's
  handler must survive: boxes outside the image, empty and zero-area boxes, many boxes, unknown request ids,
  negative sequence numbers, tiny and elongated images, JPEG images whose bytes are no JPEG, joints with
  unknown names or extreme targets, Bottles of random words or known command words with the wrong arity.
* :func:`huge_payloads` - a few payloads over the 64 MB limit (fixed, not drawn: they are big).

RPC ports (:func:`rpc_lines`, for a module class): random words, known commands with the wrong arity or
argument types, ``set <param> <garbage>`` for every declared setting (a value of the wrong type, NaN and
inf for numbers), unknown and read-only parameters, unbalanced quotes and parentheses, very long lines and
bytes that are not UTF-8. Every line drawn is one a module must answer with ``fail ...``.

:func:`generate` draws ``n`` examples of a strategy reproducibly (``derandomize=True``), with hypothesis's
own search for variety rather than ``.example()``.
"""
from __future__ import annotations

import dataclasses
import json
import struct
import typing
from typing import Any, TypeVar

import msgpack
import numpy as np
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from r1det.bus.messages import (
    REGISTRY,
    Annotation,
    AnnotationRequest,
    Bottle,
    DecodeError,
    Detections,
    GroundTruth,
    Image,
    Joints,
    Message,
    decode,
    encode,
)

T = TypeVar("T")
MAX_PAYLOAD = 64 * 1024 * 1024  # the bus's default limit (BusConfig.max_payload)


def accepts(data: bytes | bytearray, msg_type: type[Message]) -> bool:
    """Whether a port of ``msg_type`` accepts ``data`` (the same :func:`decode` the ports use)."""
    try:
        decode(bytes(data), msg_type)
    except DecodeError:
        return False
    return True


def generate(strategy: st.SearchStrategy[T], n: int, seed: int = 0) -> list[T]:
    """``n`` examples of ``strategy``, the same ones on every run: hypothesis runs a property ``n`` times
    (derandomized, ``seed`` mixed in, no database, no shrinking) and keeps each draw. When the strategy has
    fewer distinct values than ``n`` (hypothesis stops early), the draws repeat in order. Call it from one
    thread at a time: hypothesis is not thread-safe (drawing in the sending threads broke with a SystemError)."""
    out: list[T] = []

    @settings(max_examples=n, derandomize=True, database=None, phases=[Phase.generate], deadline=None,
              suppress_health_check=list(HealthCheck))
    @given(st.just(seed), strategy)
    def collect(_seed: int, value: T) -> None:
        out.append(value)

    collect()
    if not out:
        raise ValueError(f"strategy {strategy!r} produced nothing")
    return [out[i % len(out)] for i in range(n)] if len(out) < n else out[:n]


# ---------------------------------------------------------------- valid messages
_labels = st.lists(st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=12), max_size=4)
_finite = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False, width=32)


@st.composite
def _boxes(draw: st.DrawFn, n: int, lo: float = 0.0, hi: float = 320.0) -> np.ndarray:
    """float32 [n, 4] valid xyxy boxes (x1 <= x2, y1 <= y2) with coordinates in [lo, hi]."""
    v = draw(st.lists(st.floats(lo, hi, allow_nan=False, width=32), min_size=4 * n, max_size=4 * n))
    b = np.asarray(v, np.float32).reshape(n, 4)
    return np.concatenate([np.minimum(b[:, :2], b[:, 2:]), np.maximum(b[:, :2], b[:, 2:])], axis=1)


@st.composite
def images(draw: st.DrawFn, max_side: int = 8, encodings: tuple[str, ...] = ("rgb8", "depth32f", "jpeg"),
           fake_jpeg: bool = False) -> Image:
    """A small valid Image (each side 1..``max_side``); with ``fake_jpeg`` a jpeg's bytes may be no JPEG."""
    w, h = draw(st.integers(1, max_side)), draw(st.integers(1, max_side))
    enc = draw(st.sampled_from(encodings))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    seq = draw(st.integers(-5, 2**31))
    if enc == "rgb8":
        return Image.rgb(rng.integers(0, 256, (h, w, 3), dtype=np.uint8), seq=seq, stamp=1.0)
    if enc == "depth32f":
        return Image.depth(rng.uniform(0.0, 5.0, (h, w)).astype(np.float32), seq=seq, stamp=1.0)
    if fake_jpeg and draw(st.booleans()):
        return Image(seq, 1.0, w, h, "jpeg", np.frombuffer(draw(st.binary(min_size=1, max_size=64)), np.uint8))
    return Image.jpeg(rng.integers(0, 256, (h, w, 3), dtype=np.uint8), seq=seq, stamp=1.0)


@st.composite
def messages(draw: st.DrawFn, msg_type: type[Message]) -> Message:
    """A plain valid message of ``msg_type`` (a few boxes inside a 320x240 image, short lists)."""
    n = draw(st.integers(0, 3))
    labels = draw(st.lists(st.sampled_from(["mug", "ball", "blob", "x"]), min_size=n, max_size=n))
    seq = draw(st.integers(0, 10_000))
    if msg_type is Image:
        return draw(images())
    if msg_type is Detections:
        return Detections(seq, 1.0, seq, draw(_boxes(n)), np.full(n, 0.5, np.float32), labels, ["mug", "ball"],
                          320, 240)
    if msg_type is GroundTruth:
        return GroundTruth(seq, 1.0, seq, "head", draw(_boxes(n)), labels, np.arange(n, dtype=np.int32))
    if msg_type is Joints:
        return Joints(seq, 1.0, ["neck_pitch", "neck_yaw"][:n] + [f"j{i}" for i in range(max(0, n - 2))],
                      np.zeros(n))
    if msg_type is AnnotationRequest:
        return AnnotationRequest(seq, 1.0, f"ws-{seq}", draw(images(encodings=("rgb8",))), draw(_boxes(n)),
                                 labels, np.full(n, 0.5, np.float32), "low_score")
    if msg_type is Annotation:
        image = draw(st.none() | images(encodings=("rgb8",)))
        return Annotation(seq, 1.0, f"ws-{seq}", seq, draw(_boxes(n)), labels, "teacher", image)
    if msg_type is Bottle:
        return Bottle(seq, 1.0, draw(st.lists(st.sampled_from(["resume", "pause", "done", 1, 2.5]), max_size=3)))
    raise ValueError(f"no generator for {msg_type.__name__}")


# ---------------------------------------------------------------- valid but odd messages
#: first words that some module's Bottle port acts on (explorer, manager, annotator); drawn with the wrong arity
BOTTLE_WORDS = ("pause", "resume", "step", "finished", "failed", "unanswered", "withdraw", "select", "label",
                "add", "delete", "done", "nothing", "skip", "train", "forget", "quit", "stop", "start")
_words = st.text(st.characters(categories=("L", "N"), include_characters="_-."), min_size=1, max_size=10)
_atoms = st.one_of(_words, st.integers(-2**31, 2**31), st.floats(-1e6, 1e6, allow_nan=False))
_bottle_values: st.SearchStrategy[Any] = st.recursive(_atoms, lambda inner: st.lists(inner, max_size=3), max_leaves=8)


@st.composite
def odd_messages(draw: st.DrawFn, msg_type: type[Message]) -> Message:
    """A valid ``msg_type`` message with unusual content (see the module doc)."""
    n = draw(st.sampled_from([0, 1, 2, 50]))
    lo, hi = draw(st.sampled_from([(-1e6, -1.0), (300.0, 1e6), (-1e6, 1e6), (5.0, 5.0), (0.0, 320.0)]))
    boxes = draw(_boxes(n, lo, hi))
    labels = draw(st.lists(st.sampled_from(["", "mug", "é" * 70, "blob", "\x00"]), min_size=n, max_size=n))
    seq = draw(st.sampled_from([-7, 0, 2**31, 2**62]))
    scores = np.asarray(draw(st.lists(st.floats(-1e3, 1e3, width=32), min_size=n, max_size=n)), np.float32)
    rid = draw(st.sampled_from(["", "unknown", "ws-999999", "x" * 300, "self-1"]))
    if msg_type is Image:
        return draw(images(max_side=draw(st.sampled_from([2, 40])), fake_jpeg=True))
    if msg_type is Detections:
        w, h = draw(st.sampled_from([(0, 0), (1, 1), (320, 240), (100_000, 3)]))
        return Detections(seq, 1.0, draw(st.sampled_from([-1, 0, seq])), boxes, scores, labels,
                          draw(_labels), w, h)
    if msg_type is GroundTruth:
        return GroundTruth(seq, 1.0, seq, draw(st.sampled_from(["head", "torso", "", "nope"])), boxes, labels,
                           np.full(n, draw(st.integers(-2**31, 2**31 - 1)), np.int32))
    if msg_type is Joints:
        names = draw(st.lists(st.sampled_from(["neck_pitch", "neck_yaw", "torso_heave", "torso_roll", "torso_pitch",
                                               "torso_yaw", "nope", ""]), max_size=8))
        return Joints(seq, 1.0, names, draw(st.lists(st.floats(-1e6, 1e6, allow_nan=False),
                                                     min_size=len(names), max_size=len(names))))
    if msg_type is AnnotationRequest:
        return AnnotationRequest(seq, 1.0, rid, draw(images(max_side=12, encodings=("rgb8", "depth32f", "jpeg"),
                                                            fake_jpeg=True)),
                                 boxes, labels, scores, draw(st.sampled_from(["", "no_box", "??"])))
    if msg_type is Annotation:
        image = draw(st.none() | images(max_side=12, fake_jpeg=True))
        return Annotation(seq, 1.0, rid, draw(st.sampled_from([-1, 0, 10**12])), boxes, labels,
                          draw(st.sampled_from(["", "human:x", "tracker", "teacher", "self"])), image)
    if msg_type is Bottle:
        head = draw(st.sampled_from(BOTTLE_WORDS) | _words)
        args = draw(st.lists(_bottle_values, min_size=3, max_size=6))  # more than any Bottle command takes
        return Bottle(seq, 1.0, draw(st.sampled_from([[head, *args], args, [], [[head]]])))
    raise ValueError(f"no generator for {msg_type.__name__}")


def odd_payloads(msg_type: type[Message]) -> st.SearchStrategy[bytes]:
    """Encoded :func:`odd_messages`, each accepted by ``decode``."""
    return odd_messages(msg_type).map(encode).filter(lambda b: accepts(b, msg_type))


# ---------------------------------------------------------------- invalid payloads
_HEADER = struct.Struct("<I")


def split(payload: bytes) -> tuple[dict, list[bytes]]:
    """A valid payload's msgpack map (with ``_oob``) and its buffers."""
    (n,) = _HEADER.unpack_from(payload)
    header = msgpack.unpackb(payload[4:4 + n], raw=False)
    buffers, offset = [], 4 + n
    for length in header["_oob"]:
        buffers.append(payload[offset:offset + length])
        offset += length
    return header, buffers


def join(header: Any, buffers: list[bytes], fix_table: bool = True) -> bytes:
    """Frame ``header`` and ``buffers`` again (``fix_table``: ``_oob`` made to match the buffers)."""
    if fix_table and isinstance(header, dict):
        header = {**header, "_oob": [len(b) for b in buffers]}
    packed = msgpack.packb(header, use_bin_type=True)
    return _HEADER.pack(len(packed)) + packed + b"".join(buffers)


def _arrays(d: Any, path: tuple = ()) -> list[tuple]:
    """Paths (tuples of keys) of the array maps ``{"shape", "oob"}`` in a header."""
    if isinstance(d, dict):
        if "shape" in d and "oob" in d:
            return [path]
        return [p for k, v in d.items() for p in _arrays(v, (*path, k))]
    return []


def _fields(d: Any, path: tuple = ()) -> list[tuple]:
    """Paths of every key of a header and its nested maps (the arrays' maps included)."""
    if not isinstance(d, dict):
        return []
    return [p for k, v in d.items() for p in [(*path, k), *_fields(v, (*path, k))]]


def _get(d: Any, path: tuple) -> Any:
    for k in path:
        d = d[k]
    return d


def _set(d: Any, path: tuple, value: Any) -> None:
    _get(d, path[:-1])[path[-1]] = value


_WRONG_VALUES = st.sampled_from([None, "x", -1, 2**40, 1.5, float("nan"), float("inf"), [], [1, "a"], {}, True,
                                 b"\x00\x01", {"shape": [1], "oob": 0}])


@st.composite
def _mutated(draw: st.DrawFn, msg_type: type[Message]) -> bytes:
    """A valid ``msg_type`` message broken in one way (the kinds of the module doc)."""
    header, buffers = split(encode(draw(messages(msg_type))))
    arrays = _arrays(header)
    how = draw(st.sampled_from(["drop_key", "wrong_value", "shape", "dtype", "nonfinite", "invert", "labels",
                                "envelope", "table", "truncate", "pad", "oob_index"]))
    if how == "drop_key":
        path = draw(st.sampled_from(_fields(header)))
        del _get(header, path[:-1])[path[-1]]
    elif how == "wrong_value":
        _set(header, draw(st.sampled_from(_fields(header))), draw(_WRONG_VALUES))
    elif how == "shape" and arrays:
        a = _get(header, draw(st.sampled_from(arrays)))
        a["shape"] = draw(st.sampled_from([[], [3], [1, 3], [2, 5], [1, 1, 1, 1], [-1, 4], [2**40, 4], ["a"],
                                           [*a["shape"], 1], a["shape"][1:]]))
    elif how == "dtype" and arrays:
        i = _get(header, draw(st.sampled_from(arrays)))["oob"]  # same shape, elements of another size
        buffers[i] = draw(st.sampled_from([buffers[i] * 2 + b"\x00" * 8, buffers[i][: len(buffers[i]) // 2],
                                           buffers[i] + b"\x00\x00\x00"]))
    elif how == "nonfinite":
        bad = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
        numeric = [p for p in arrays if p[-1] in ("boxes", "scores", "positions")]
        if not numeric:
            header["stamp"] = bad
        else:
            path = draw(st.sampled_from(numeric))
            a = _get(header, path)
            dtype = np.float64 if path[-1] == "positions" else np.float32
            a["shape"] = [1, 4] if path[-1] == "boxes" else [1]
            buffers[a["oob"]] = np.full(a["shape"], bad, dtype).tobytes()
    elif how == "invert" and "boxes" in header:
        b = np.array([[draw(_finite), 0, 0, 0]], np.float32)
        b[0, 2] = b[0, 0] - 1 - abs(draw(_finite))  # x2 < x1
        b[0, 1:4:2] = (0, 10)
        if draw(st.booleans()):
            b[0] = (0, 10, 10, 0)  # y2 < y1
        header["boxes"]["shape"] = [1, 4]
        buffers[header["boxes"]["oob"]] = b.tobytes()
    elif how == "labels":
        key = next((k for k in ("labels", "names", "values") if k in header), None)
        if key is None:
            header["extra"] = 1
            del header["seq"]
        else:
            n = len(header[key])
            header[key] = draw(st.sampled_from([list(range(n + 1)), ["a"] * (n + 1), [["a"]], "a", None]))
            if key == "values":  # a Bottle's values: not a list
                header[key] = draw(st.sampled_from(["a", None, 3, {"a": 1}]))
    elif how == "envelope":
        header.update(draw(st.sampled_from([{"_t": "Nope"}, {"_t": 3}, {"seq": "1"}, {"seq": 1.5},
                                            {"stamp": float("nan")}, {"stamp": "now"}, {"seq": None}])))
    elif how == "table":
        return join({**header, "_oob": draw(st.sampled_from([[1], None, "a", [-1], [2**40]]))}, buffers,
                    fix_table=False)
    elif how == "truncate":
        data = join(header, buffers)
        return data[:draw(st.integers(0, len(data) - 1))]
    elif how == "pad":
        return join(header, buffers) + draw(st.binary(min_size=1, max_size=16))
    else:  # "oob_index" (or a kind that does not apply to this type): an array refers to a missing buffer
        if arrays:
            _get(header, arrays[0])["oob"] = draw(st.sampled_from([len(buffers), -1, "0", None]))
        else:
            header["_t"] = "Unknown"
    return join(header, buffers)


_msgpack_values = st.recursive(st.none() | st.booleans() | st.integers(-2**63, 2**63 - 1) | st.floats() |
                               st.text(max_size=8) | st.binary(max_size=8),
                               lambda inner: st.lists(inner, max_size=4) |
                               st.dictionaries(st.text(max_size=6), inner, max_size=4), max_leaves=10)


def _framed(value: Any) -> bytes:
    packed = msgpack.packb(value, use_bin_type=True)
    return _HEADER.pack(len(packed)) + packed


def _other_type(msg_type: type[Message]) -> st.SearchStrategy[bytes]:
    others = [t for t in REGISTRY.values() if t is not msg_type]
    return st.sampled_from(others).flatmap(messages).map(encode)


def invalid_payloads(msg_type: type[Message]) -> st.SearchStrategy[bytes]:
    """Payloads a ``msg_type`` port must drop and count (see the module doc); checked with ``decode``."""
    return st.one_of(
        st.binary(max_size=512),                                              # garbage
        st.binary(max_size=64).map(lambda b: _HEADER.pack(len(b)) + b),       # framed garbage
        _msgpack_values.map(_framed),                                         # msgpack, no message
        st.dictionaries(st.sampled_from(["_t", "seq", "stamp", "_oob", "values", "boxes"]), _msgpack_values,
                        max_size=5).map(_framed),                              # msgpack, message-like keys
        _other_type(msg_type),                                                # another message type
        _mutated(msg_type), _mutated(msg_type), _mutated(msg_type),           # the right type, broken
    ).filter(lambda b: not accepts(b, msg_type))


def huge_payloads(limit: int = MAX_PAYLOAD) -> list[bytes]:
    """Two payloads just over ``limit`` bytes: zeros, and a well-framed Image whose buffer is too big."""
    header = _framed({"_t": "Image", "seq": 0, "stamp": 1.0, "width": 1, "height": 1, "encoding": "jpeg",
                      "data": {"shape": [limit], "oob": 0}, "_oob": [limit]})
    return [bytes(limit + 1), header + bytes(limit)]


# ---------------------------------------------------------------- RPC lines
_BUILTIN_SYNTAX = ("help", "status", "quit", "get [<param>]", "set <param> <value>")
_arg = st.one_of(_words, st.integers(-10**6, 10**6), st.floats(-1e6, 1e6, allow_nan=False).map(repr),
                 st.just("(1 (2 x))"), st.just('"two words"'))


def _syntax(cls: Any) -> list[str]:
    keys = list(_BUILTIN_SYNTAX) + list(getattr(cls, "COMMANDS", {}))
    return [alt.strip() for k in keys for alt in k.split(" | ") if alt.strip()]


def command_arity(cls: Any) -> dict[str, tuple[int, int]]:
    """First word of each command of ``cls`` (``COMMANDS`` and the built-ins) -> (fewest, most) words after
    it, from the syntax strings (``train <label>``: (1, 1); ``pause [cause]``: (0, 1))."""
    out: dict[str, tuple[int, int]] = {}
    for syntax in _syntax(cls):
        head, *rest = syntax.split()
        need = sum(1 for w in rest if not w.startswith("["))
        lo, hi = out.get(head, (need, len(rest)))
        out[head] = (min(lo, need), max(hi, len(rest)))
    return out


def _garbage_for(hint: Any) -> st.SearchStrategy[str]:
    """Bottle text for a value of the wrong type for a config field of type ``hint``."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, __import__("types").UnionType):
        inner = [a for a in args if a is not type(None)]
        return _garbage_for(inner[0]) if len(inner) == 1 else st.just("((1) (2))")
    if hint is bool:
        return st.sampled_from(["2", "maybe", "(1 2)", "1.5", "nan"])
    if hint is int:
        return st.sampled_from(["2.5", "word", "(1 2)", "true", "nan", "inf", '"3.5"', "1e400"])
    if hint is float:
        return st.sampled_from(["word", "(1 2)", "true", "nan", "inf", "-inf", '"x"', "1e400", "-1e400"])
    if hint is str:
        return st.sampled_from(["(1 2)", "((a))", "(x y z)"])
    if origin in (tuple, list):
        return st.sampled_from(["((1 2) (3))", "(((a)))", "true", "((x))"])
    return st.sampled_from(["((1 2) (3))", "(((a)))"])


#: first words of the manager's sentences (fsm/grammar.toml): never drawn as an "unknown command"
SENTENCE_WORDS = ("have", "forget", "explore", "stop", "what", "where", "look", "return", "see", "let", "it",
                  "add", "delete", "annotation")


def rpc_lines(cls: Any) -> st.SearchStrategy[str]:
    """Lines the RPC port of a module of class ``cls`` must answer with ``fail ...`` (module doc); very
    long lines are :func:`long_lines` (a few: they are big)."""
    arity = command_arity(cls)
    known = set(arity) | set(SENTENCE_WORDS)
    fields = {f.name: f for f in dataclasses.fields(cls.Config)}
    hints = typing.get_type_hints(cls.Config)
    settable = [s for s in cls.SETTINGS if s in fields]
    fixed = [name for name in fields if name not in settable]

    def args(k: int) -> st.SearchStrategy[list[str]]:
        return st.lists(_arg, min_size=k, max_size=k)

    unknown = st.tuples(_words.filter(lambda w: w not in known and not w.replace(".", "").isdigit()),
                        st.lists(_arg, max_size=4)).map(lambda t: " ".join([t[0], *map(str, t[1])]))
    too_many = st.sampled_from(sorted(arity)).flatmap(
        lambda h: st.integers(arity[h][1] + 1, arity[h][1] + 4).flatmap(args).map(
            lambda a, h=h: " ".join([h, *map(str, a)])))
    too_few = st.sampled_from(sorted(h for h, (lo, _) in arity.items() if lo > 0) or ["set"])
    strategies = [unknown, too_many, too_few,
                  st.sampled_from(['say "unterminated', "look (1 2", "a ) b", "((((", '"', "set x (1"]),
                  st.sampled_from([f"get {w}" for w in ("nope", "x y")] + ["get a b c"]),
                  st.sampled_from(["set nope 1", "set", "set a", "set a b c d"]),
                  st.sampled_from(["\x00", "\x1b[2J", "\t\n", "é" * 50, "\x7f\x01 help"])]
    if settable:
        strategies.append(st.sampled_from(settable).flatmap(
            lambda s: _garbage_for(hints[s]).map(lambda g, s=s: f"set {s} {g}")))
    if fixed:
        strategies.append(st.sampled_from(fixed).map(lambda s: f"set {s} 1"))
    return st.one_of(strategies)


def long_lines() -> list[str]:
    """Three very long command lines (100 kB to 1 MB): a word, a known command's argument, many words."""
    return ["x" * 100_000, "status " + "word " * 200_000, "set " + "p" * 300_000 + " 1"]


#: RPC payloads that are not UTF-8 text (sent as raw query payloads, not through RpcClient.call)
NON_UTF8 = (b"\xff\xfe\xfd", b"status\x80", b"\xc3\x28 help", b"\xed\xa0\x80")


# ---------------------------------------------------------------- the annotator's HTTP answers
_json = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
                     lambda inner: st.lists(inner, max_size=4) |
                     st.dictionaries(st.text(max_size=6), inner, max_size=4), max_leaves=10)
_bad_box = st.one_of(
    st.lists(st.floats(0, 100), min_size=0, max_size=6).filter(lambda b: len(b) != 4),        # not 4 numbers
    st.tuples(st.floats(10, 100), st.floats(10, 100)).map(lambda t: [t[0], t[1], t[0] - 5, t[1] + 5]),  # x2 < x1
    st.sampled_from([[0, 0, 10, 1e999], [float("nan"), 0, 1, 1], [0, 0, 10**400, 5], [-50, -50, -10, -10],
                     [0, 0, 5000, 10], ["0", 0, 1, 1], [True, 0, 1, 1], [0, 0, 0, 0], None, "box"]))


@st.composite
def answer_bodies(draw: st.DrawFn, open_id: str) -> bytes:
    """HTTP bodies for ``POST /api/answer`` that the annotator must refuse (4xx): not JSON, JSON that is
    not an answer, unknown ids, bad names, and for the open request ``open_id`` boxes that are not four
    finite numbers inside its image with x1 < x2, y1 < y2, wrong label lists, too many boxes."""
    kind = draw(st.sampled_from(["bytes", "json", "unknown_id", "bad_name", "fields", "boxes", "labels", "many"]))
    if kind == "bytes":
        return draw(st.binary(max_size=64).filter(lambda b: not _is_json(b)))
    if kind == "json":
        return json.dumps(draw(_json.filter(lambda v: not isinstance(v, dict)))).encode()
    body: dict[str, Any] = {"request_id": open_id, "annotator": "fuzz", "boxes": [[1, 1, 20, 20]], "labels": ["mug"]}
    if kind == "unknown_id":
        body["request_id"] = draw(st.sampled_from(["", "fuzz-nope", "x" * 1000]) | st.text(max_size=12).map(
            lambda t: "fuzz-" + t))
    elif kind == "bad_name":
        body["annotator"] = draw(st.sampled_from(["", "a b", "../x", "x" * 65, 3, None, ["a"]]))
    elif kind == "fields":
        key = draw(st.sampled_from(["request_id", "annotator", "boxes", "labels", "extra"]))
        body[key] = draw(_json.filter(lambda v: not isinstance(v, str)) if key == "annotator" else _json)
        if key == "request_id" and isinstance(body[key], str):
            body[key] = 3
        if key in ("boxes", "labels") and isinstance(body[key], list):
            body[key] = {"a": body[key]}
    elif kind == "boxes":
        body["boxes"] = [draw(_bad_box)]
    elif kind == "labels":
        body["labels"] = draw(st.sampled_from([[], ["a", "b"], [3], ["a b"], ["../x"], [None], ["x" * 65]]))
    else:
        body["boxes"], body["labels"] = [[1, 1, 2, 2]] * 65, ["mug"] * 65
    return json.dumps(body).encode()


def _is_json(b: bytes) -> bool:
    try:
        json.loads(b)
    except (ValueError, UnicodeDecodeError):
        return False
    return True
