"""Codecs and Bottle tokenising, without a network."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from r1det.bus import (
    Annotation,
    AnnotationRequest,
    Bottle,
    DecodeError,
    Detections,
    GroundTruth,
    Image,
    Joints,
    bottle,
    decode,
    encode,
)
from tests.helpers import reframe


def roundtrip(msg):
    return decode(encode(msg), type(msg))


def test_image_rgb_roundtrip_keeps_pixels_and_envelope():
    a = np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    m = roundtrip(Image.rgb(a, seq=7, stamp=12.5))
    assert (m.seq, m.stamp, m.width, m.height, m.encoding) == (7, 12.5, 320, 240, "rgb8")
    np.testing.assert_array_equal(m.data, a)


def test_depth_and_jpeg_roundtrip():
    d = np.linspace(0.2, 3.0, 240 * 320, dtype=np.float32).reshape(240, 320)
    np.testing.assert_array_equal(roundtrip(Image.depth(d)).data, d)
    rgb = np.zeros((48, 64, 3), np.uint8)
    rgb[:, 32:] = (200, 30, 10)
    back = roundtrip(Image.jpeg(rgb, quality=95)).to_array()
    assert back.shape == (48, 64, 3) and np.abs(back.astype(int) - rgb).mean() < 4


def test_detections_roundtrip_and_empty_case():
    d = Detections(image_seq=3, boxes=[[1, 2, 30, 40], [5, 5, 6, 6]], scores=[0.9, 0.1], labels=["mug", "cup"],
                   classes=["mug", "cup", "book"])
    m = roundtrip(d)
    np.testing.assert_array_equal(m.boxes, d.boxes)
    assert m.labels == ["mug", "cup"] and m.classes == ["mug", "cup", "book"] and m.image_seq == 3
    empty = roundtrip(Detections(image_seq=1))
    assert empty.boxes.shape == (0, 4) and empty.labels == []


def test_other_types_roundtrip():
    img = Image.rgb(np.zeros((4, 6, 3), np.uint8), seq=9)
    req = roundtrip(AnnotationRequest(request_id="r1", image=img, boxes=[[0, 0, 2, 2]], labels=["mug"], scores=[0.2],
                                      reason="low score"))
    assert req.image.seq == 9 and req.reason == "low score" and req.labels == ["mug"]
    ann = roundtrip(Annotation(request_id="r1", image_seq=9, boxes=[[0, 0, 2, 2]], labels=["mug"],
                               annotator="human:ann"))
    assert ann.annotator == "human:ann" and ann.image is None
    gt = roundtrip(GroundTruth(image_seq=2, camera="torso", boxes=[[1, 1, 3, 3]], labels=["cup_1"], visible_px=[40]))
    assert gt.camera == "torso" and list(gt.visible_px) == [40]
    j = roundtrip(Joints(names=["neck_pitch"], positions=[0.3]))
    assert j.as_dict() == {"neck_pitch": 0.3}
    assert roundtrip(Bottle.parse('train "red mug"')).values == ["train", "red mug"]


@pytest.mark.parametrize("bad", [b"", b"\x00\x01garbage", b"\xc1", encode(Bottle.parse("hello"))])
def test_garbage_and_wrong_type_raise_decode_error(bad):
    with pytest.raises(DecodeError):
        decode(bad, Image)


def test_detections_carry_the_image_size():
    d = roundtrip(Detections(image_seq=3, boxes=[[1, 2, 30, 40]], scores=[0.9], labels=["mug"], width=640, height=480))
    assert (d.width, d.height, d.size) == (640, 480, (640, 480))
    assert roundtrip(Detections(image_seq=1)).size is None  # 0 x 0: not known
    assert Detections(width=np.int64(320), height=np.int64(240)).width.__class__ is int
    # a message from a sender that predates the fields decodes with an unknown size
    old = reframe(encode(Detections(image_seq=2, width=320, height=240)), lambda h: (h.pop("width"), h.pop("height")))
    assert decode(old, Detections).size is None
    for w, h in ((640, 0), (-1, 480), (640.0, 480), (True, 1)):
        with pytest.raises(ValueError, match="width and height"):
            Detections(width=w, height=h)
        with pytest.raises(DecodeError, match="width and height"):
            decode(reframe(encode(Detections()), lambda hd, w=w, h=h: hd.update(width=w, height=h)), Detections)


def test_wrong_shape_nan_boxes_and_oversize_rejected():
    payload = encode(Image.rgb(np.zeros((10, 10, 3), np.uint8)))
    with pytest.raises(DecodeError, match="does not match"):
        decode(reframe(payload, lambda h: h.update(width=11)), Image)  # data no longer fills width × height
    with pytest.raises(DecodeError, match="do not fill"):
        decode(payload[:-1], Image)  # truncated
    with pytest.raises(DecodeError, match="buffer"):
        decode(reframe(payload, lambda h: h["data"].update(oob=5)), Image)
    nan = Detections(image_seq=0, boxes=[[0, 0, 1, 1]], scores=[1.0], labels=["a"])
    nan.boxes[0, 0] = np.nan
    with pytest.raises(DecodeError, match="finite"):
        decode(encode(nan), Detections)
    inverted = Detections(image_seq=0, boxes=[[5, 0, 1, 1]], scores=[1.0], labels=["a"])
    with pytest.raises(DecodeError):
        decode(encode(inverted), Detections)
    with pytest.raises(DecodeError, match="exceeds"):
        decode(b"\x00" * 2000, Image, max_size=1000)


def _nested(depth: int) -> list:
    v: list = ["deep"]
    for _ in range(depth):
        v = [v]
    return v


@pytest.mark.parametrize("values", [[None], [True], [b"\x00"], [{"a": 1}], [1.5, float("nan")], [["a", [float("inf")]]],
                                    _nested(40)])
def test_bottle_values_a_line_cannot_say_are_rejected(values):
    """A Bottle carries strings, ints, finite floats and lists of them (what ``bottle.parse`` makes); a map, None,
    bytes or a bool in it made the readers' ``format_bottle`` or ``str`` handling fail (found by the fuzz)."""
    with pytest.raises(DecodeError, match="Bottle: values"):
        decode(reframe(encode(Bottle(values=["x"])), lambda h: h.update(values=values)), Bottle)
    assert decode(encode(Bottle(values=["a", 1, -2.5, ["b", [3]]])), Bottle).values == ["a", 1, -2.5, ["b", [3]]]


def test_mismatched_lengths_rejected_at_construction():
    with pytest.raises(ValueError, match="same length"):
        Detections(image_seq=0, boxes=[[0, 0, 1, 1]], scores=[], labels=["a"])


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=2048))
def test_decode_never_raises_anything_but_decode_error(data):
    try:
        decode(data, Detections)
    except DecodeError:
        pass


def test_bottle_tokenising():
    assert bottle.parse("set th_low 0.3") == ["set", "th_low", 0.3]
    assert bottle.parse('say "hello robot" 3') == ["say", "hello robot", 3]
    assert bottle.parse("look (10 20) x") == ["look", [10, 20], "x"]
    assert bottle.parse("   ") == []
    assert bottle.parse('"nan"') == ["nan"] and bottle.parse("nan") == ["nan"]
    with pytest.raises(bottle.BottleSyntaxError):
        bottle.parse('say "unterminated')
    with pytest.raises(bottle.BottleSyntaxError):
        bottle.parse("look (1 2")


@given(st.lists(st.one_of(st.integers(-1000, 1000), st.text(max_size=8),
                          st.floats(allow_nan=False, allow_infinity=False, width=32)), max_size=6))
def test_bottle_format_parse_roundtrip(values):
    assert bottle.parse(bottle.format_bottle(values)) == values
