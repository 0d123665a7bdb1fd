"""OnnxDetector on tiny ONNX graphs whose output is a known constant tensor in each YOLO layout.

Every graph has an image input (1, 3, S, S) and outputs Constant + 0 × ReduceMean(input), so OpenCV
DNN runs a real model while the raw output is exactly what the test wrote; the expected frame boxes
are worked out by hand from the letterbox geometry (written next to each case).
"""

from __future__ import annotations

import numpy as np
import onnx
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from onnx import TensorProto, helper, numpy_helper

from seaeye_calib.errors import InputFileError, SeaeyeError
from seaeye_calib.vision.detection import Detection, FrameScene
from seaeye_calib.vision.detector_onnx import (COCO80_NAMES, DetectorSpecError, Letterbox, OnnxDetector, make_blob,
                                               parse_detector_spec, split_detector_spec, to_bgr)

C = 80
BOAT, CAR = COCO80_NAMES.index("boat"), COCO80_NAMES.index("car")


def const(name, array):
    return helper.make_node("Constant", [], [name], value=numpy_helper.from_array(np.asarray(array), name + "_v"))


def make_model(path, output, *, input_shape=(1, 3, 640, 640), metadata=None, channel_score=None, opset=13):
    """Save an ONNX model whose output is ``output`` (float32 array).

    channel_score = (k, index): that output element becomes the mean of input channel k instead
    (to see the blob the detector feeds the net). Other elements are exact constants.
    """
    output = np.asarray(output, np.float32)
    inp = helper.make_tensor_value_info("images", TensorProto.FLOAT, list(input_shape))
    out = helper.make_tensor_value_info("output0", TensorProto.FLOAT, list(output.shape))
    if channel_score is None:
        nodes = [const("c", output), const("zero", np.float32(0.0)),
                 helper.make_node("ReduceMean", ["images"], ["m"], keepdims=0),
                 helper.make_node("Mul", ["m", "zero"], ["mz"]),
                 helper.make_node("Add", ["c", "mz"], ["output0"])]
    else:
        k, index = channel_score
        mask = np.zeros(output.shape, np.float32)
        mask[index] = 1.0
        base = output.copy()
        base[index] = 0.0
        nodes = [const("c", base), const("mask", mask), const("starts", np.array([k], np.int64)),
                 const("ends", np.array([k + 1], np.int64)), const("axes", np.array([1], np.int64)),
                 helper.make_node("Slice", ["images", "starts", "ends", "axes"], ["ch"]),
                 helper.make_node("ReduceMean", ["ch"], ["m"], keepdims=0),
                 helper.make_node("Mul", ["m", "mask"], ["mm"]),
                 helper.make_node("Add", ["c", "mm"], ["output0"])]
    model = helper.make_model(helper.make_graph(nodes, "g", [inp], [out]),
                              opset_imports=[helper.make_opsetid("", opset)])
    if metadata:
        helper.set_model_props(model, metadata)
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return str(path)


def v8_output(rows, n=None, n_classes=C):
    """rows of (cx, cy, w, h, class, score) → (1, 4+C, N)."""
    out = np.zeros((1, 4 + n_classes, n or len(rows)), np.float32)
    for j, (cx, cy, w, h, k, s) in enumerate(rows):
        out[0, :4, j] = cx, cy, w, h
        out[0, 4 + k, j] = s
    return out


def v5_output(rows, n_classes=C):
    """rows of (cx, cy, w, h, objectness, {class: score}) → (1, N, 5+C)."""
    out = np.zeros((1, len(rows), 5 + n_classes), np.float32)
    for j, (cx, cy, w, h, obj, cls) in enumerate(rows):
        out[0, j, :5] = cx, cy, w, h, obj
        for k, s in cls.items():
            out[0, j, 5 + k] = s
    return out


def assert_detections(got: list[Detection], expected):
    """expected: list of (box, score, label), in order."""
    assert len(got) == len(expected), got
    for d, (box, score, label) in zip(got, expected):
        assert d.box == pytest.approx(box, abs=1e-9), d
        assert d.score == pytest.approx(score, rel=1e-6) and d.label == label


# ---- YOLOv8 layout, 1920×1080 frame into a fixed 640×640 input
# Letterbox: r = min(640/1080, 640/1920) = 1/3 → 640×360, top = (640 − 360)/2 = 140, left = 0.
# A model edge coordinate X maps to frame edge 3X, i.e. frame pixel 3X − 0.5; Y → 3(Y − 140) − 0.5.
V8_ROWS = [
    (320, 320, 100, 50, BOAT, 0.9),   # a: (270, 295, 370, 345) → (809.5, 464.5, 1109.5, 614.5)
    (330, 320, 100, 50, BOAT, 0.8),   # b: IoU with a = 90·50/(2·5000 − 4500) = 0.82 > 0.45: suppressed
    (365, 320, 100, 50, BOAT, 0.7),   # c: IoU with a = 55/145 = 0.38: kept → (944.5, 464.5, 1244.5, 614.5)
    (320, 320, 100, 50, CAR, 0.95),   # d: a car on a: filtered; kept with classes=None (NMS is per class)
    (100, 200, 20, 10, BOAT, 0.25),   # e: score == threshold: dropped (score must exceed it)
    (100, 250, 20, 10, BOAT, 0.26),   # f: (90, 245, 110, 255) → (269.5, 314.5, 329.5, 344.5)
    (600, 150, 40, 40, BOAT, 0.6),    # g: (580, 130, 620, 170) → y0 = 3·(−10) − 0.5 clipped to −0.5
    (320, 550, 40, 20, BOAT, 0.5),    # h: y 540…560, wholly in the bottom padding: dropped
    (630, 400, 40, 20, BOAT, 0.4),    # i: x 610…650 → 1829.5…1949.5, clipped to 1919.5
    (200, 300, 30, 30, BOAT, 0.1),    # j: below the threshold
]
V8_BOATS = [
    ((809.5, 464.5, 1109.5, 614.5), 0.9, "boat"),
    ((944.5, 464.5, 1244.5, 614.5), 0.7, "boat"),
    ((1739.5, -0.5, 1859.5, 89.5), 0.6, "boat"),
    ((1829.5, 749.5, 1919.5, 809.5), 0.4, "boat"),
    ((269.5, 314.5, 329.5, 344.5), 0.26, "boat"),
]


@pytest.fixture(scope="module")
def v8_model(tmp_path_factory):
    return make_model(tmp_path_factory.mktemp("v8") / "v8.onnx", v8_output(V8_ROWS))


def test_yolov8_boxes_threshold_class_filter_nms(v8_model):
    det = OnnxDetector(v8_model)
    assert (det.layout, det.input_size, det.name) == ("yolov8", (640, 640), f"onnx:{v8_model}")
    frame = np.zeros((1080, 1920, 3), np.uint8)
    assert_detections(det.detect(frame, FrameScene()), V8_BOATS)


def test_yolov8_all_classes_nms_is_per_class(v8_model):
    det = OnnxDetector(v8_model, classes=None)
    got = det.detect(np.zeros((1080, 1920, 3), np.uint8), FrameScene())
    assert_detections(got, [((809.5, 464.5, 1109.5, 614.5), 0.95, "car")] + V8_BOATS)


def test_settings_change_the_answer(v8_model):
    frame = np.zeros((1080, 1920, 3), np.uint8)
    # conf 0.65 keeps a and c; nms_iou 0.9 no longer suppresses b (IoU 0.82); max_detections cuts
    got = OnnxDetector(v8_model, conf_threshold=0.65, nms_iou=0.9).detect(frame)
    assert [d.score for d in got] == pytest.approx([0.9, 0.8, 0.7])
    assert got[1].box == pytest.approx((839.5, 464.5, 1139.5, 614.5))  # b: (280, 295, 380, 345)
    assert len(OnnxDetector(v8_model, max_detections=2).detect(frame)) == 2


def test_grey_and_uint16_frames_give_the_same_boxes(v8_model):
    det = OnnxDetector(v8_model)
    assert_detections(det.detect(np.zeros((1080, 1920), np.uint8)), V8_BOATS)
    assert_detections(det.detect(np.zeros((1080, 1920, 1), np.uint16)), V8_BOATS)
    assert_detections(det.detect(np.zeros((1080, 1920, 4), np.uint8)), V8_BOATS)
    with pytest.raises(ValueError):
        det.detect(np.zeros((1080, 1920, 3), np.float32))


# ---- YOLOv5 layout, 704×576 (thesis SD) frame into 640×640
# r = min(640/576, 640/704) = 640/704 → 640 × round(523.64) = 640×524; top = (640 − 524)/2 = 58.
# x: frame edge = X·704/640 = 1.1·X; y: frame edge = (Y − 58)·576/524 (the exact inverse of the
# 576 → 524 resize; one r for both axes would be off by up to 0.05 px here).
SY = 576 / 524
V5_ROWS = [
    (320, 300, 64, 32, 0.8, {BOAT: 0.9}),             # a: 0.72; (288, 284, 352, 316)
    (324, 300, 64, 32, 0.8, {BOAT: 0.8}),             # 0.64; IoU with a = 60/68: suppressed
    (100, 400, 20, 20, 0.5, {BOAT: 0.6}),             # c: 0.30; (90, 390, 110, 410)
    (200, 200, 20, 20, 0.9, {BOAT: 0.2}),             # 0.18: dropped (objectness high, product low)
    (300, 200, 20, 20, 0.2, {BOAT: 0.95}),            # 0.19: dropped
    (400, 200, 20, 20, 1.0, {CAR: 0.7, BOAT: 0.5}),   # best class car: not a boat, though 0.5 > 0.25
]
V5_BOATS = [
    ((1.1 * 288 - 0.5, (284 - 58) * SY - 0.5, 1.1 * 352 - 0.5, (316 - 58) * SY - 0.5), 0.72, "boat"),
    ((1.1 * 90 - 0.5, (390 - 58) * SY - 0.5, 1.1 * 110 - 0.5, (410 - 58) * SY - 0.5), 0.30, "boat"),
]


def test_yolov5_objectness_times_class(tmp_path):
    det = OnnxDetector(make_model(tmp_path / "v5.onnx", v5_output(V5_ROWS)))
    assert det.layout == "yolov5"
    assert_detections(det.detect(np.zeros((576, 704, 3), np.uint8)), V5_BOATS)
    assert_detections(det.detect(np.zeros((576, 704), np.uint8)), V5_BOATS)
    got = OnnxDetector(det.path, classes=("car", "boat")).detect(np.zeros((576, 704), np.uint8))
    assert [d.label for d in got] == ["boat", "car", "boat"]
    assert got[1].box == pytest.approx((1.1 * 390 - 0.5, (190 - 58) * SY - 0.5, 1.1 * 410 - 0.5, (210 - 58) * SY - 0.5))


def test_non_square_fixed_input(tmp_path):
    # A 640×384 (w×h) export; 1920×1080 → r = min(384/1080, 640/1920) = 1/3 → 640×360, top = 12.
    path = make_model(tmp_path / "rect.onnx", v8_output([(320, 192, 60, 30, BOAT, 0.5)]), input_shape=(1, 3, 384, 640))
    det = OnnxDetector(path)
    assert det.input_size == (640, 384)
    # (290, 177, 350, 207) → (869.5, 3·165 − 0.5, 1049.5, 3·195 − 0.5)
    assert_detections(det.detect(np.zeros((1080, 1920, 3), np.uint8)), [((869.5, 494.5, 1049.5, 584.5), 0.5, "boat")])
    with pytest.raises(InputFileError, match="fixed at 640×384"):
        OnnxDetector(path, input_size=640)


def test_dynamic_input_size(tmp_path):
    path = make_model(tmp_path / "dyn.onnx", v8_output([(160, 160, 60, 30, BOAT, 0.5)]),
                      input_shape=("batch", 3, "height", "width"))
    assert OnnxDetector(path).input_size == (640, 640)
    det = OnnxDetector(path, input_size=320)
    assert det.input_size == (320, 320)
    # 1920×1080 into 320: r = 1/6 → 320×180, top = 70; (130, 145, 190, 175) → (6X − 0.5, 6(Y − 70) − 0.5)
    assert_detections(det.detect(np.zeros((1080, 1920, 3), np.uint8)), [((779.5, 449.5, 1139.5, 629.5), 0.5, "boat")])


def test_names_and_size_from_ultralytics_metadata(tmp_path):
    meta = {"names": "{0: 'ship', 1: 'buoy'}", "imgsz": "[320, 320]", "task": "detect", "stride": "32"}
    path = make_model(tmp_path / "ships.onnx", v8_output([(160, 160, 60, 30, 0, 0.5), (60, 100, 10, 10, 1, 0.9)],
                                                          n_classes=2),
                      input_shape=(1, 3, "height", "width"), metadata=meta)
    det = OnnxDetector(path, classes=("ship",))
    assert det.class_names == ("ship", "buoy") and det.input_size == (320, 320)
    assert_detections(det.detect(np.zeros((1080, 1920, 3), np.uint8)), [((779.5, 449.5, 1139.5, 629.5), 0.5, "ship")])
    everything = OnnxDetector(path, classes=None).detect(np.zeros((1080, 1920), np.uint8))
    assert [d.label for d in everything] == ["buoy", "ship"]
    with pytest.raises(InputFileError, match="'boat' is not among the model's 2 classes"):
        OnnxDetector(path)  # default classes=("boat",)
    # explicit class_names override the metadata; a wrong count is caught by the layout check
    with pytest.raises(InputFileError, match="not a YOLO detection layout"):
        OnnxDetector(path, classes=None, class_names=COCO80_NAMES)


def test_blob_is_letterboxed_rgb_over_255(tmp_path):
    """The net sees RGB/255 with grey-114 padding: box 0's score is made the mean of one input
    channel. OpenCV's float32 ReduceMean is off by up to ~1.5e-5 (the blob itself is exact to
    1e-9); the cases differ by > 0.1. 1920×1080 → r = 1/30 → 64×36 content, top = 14, and 28
    padding rows of 114/255."""
    pad = 28 * (114 / 255) / 64
    red = np.zeros((1080, 1920, 3), np.uint8)
    red[..., 2] = 255  # BGR
    for channel, frame, expected in [
        (0, red, 36 / 64 + pad),                           # R after the swap: full in the content
        (2, red, pad),                                     # B: padding only
        (1, np.full((1080, 1920), 200, np.uint8), 36 / 64 * 200 / 255 + pad),  # grey → 3 channels
        (0, np.full((1080, 1920, 3), 65535, np.uint16), 36 / 64 + pad),        # uint16 over 65535
    ]:
        path = make_model(tmp_path / f"ch{channel}.onnx", v8_output([(32, 32, 10, 6, BOAT, 0.0)]),
                          input_shape=(1, 3, 64, 64), channel_score=(channel, (0, 4 + BOAT, 0)))
        got = OnnxDetector(path, conf_threshold=0.0).detect(frame)
        assert len(got) == 1 and got[0].score == pytest.approx(expected, abs=3e-5)
        # (27, 29, 37, 35) → (30·27 − 0.5, 30·(29 − 14) − 0.5, …)
        assert got[0].box == pytest.approx((809.5, 449.5, 1109.5, 629.5))
    # and the blob itself, exactly
    blob = make_blob(Letterbox.fit(1920, 1080, 64, 64).apply(to_bgr(red)))
    assert blob.shape == (1, 3, 64, 64) and blob.dtype == np.float32
    assert blob[0, :, 14:50].reshape(3, -1).min(axis=1).tolist() == [1.0, 0.0, 0.0]
    assert blob[0, :, 14:50].reshape(3, -1).max(axis=1).tolist() == [1.0, 0.0, 0.0]
    assert (blob[0, :, :14] == np.float32(114 / 255)).all() and (blob[0, :, 50:] == np.float32(114 / 255)).all()


# ---- letterbox geometry on its own

@pytest.mark.parametrize("frame, size, expected", [
    ((704, 576), (640, 640), (640, 524, 0, 58)),
    ((1920, 1080), (640, 640), (640, 360, 0, 140)),
    ((1080, 1920), (640, 640), (360, 640, 140, 0)),
    ((100, 51), (64, 64), (64, 33, 0, 15)),   # r = 0.64: 32.64 → 33 rows; padding 31 = 15 top + 16 bottom
    ((320, 320), (640, 640), (640, 640, 0, 0)),  # small frames are scaled up, as Ultralytics does
])
def test_letterbox_fit(frame, size, expected):
    lb = Letterbox.fit(*frame, *size)
    assert (lb.new_w, lb.new_h, lb.left, lb.top) == expected


def test_letterbox_image_padding():
    img = np.full((51, 100, 3), 7, np.uint8)
    out = Letterbox.fit(100, 51, 64, 64).apply(img)
    assert out.shape == (64, 64, 3)
    assert (out[:15] == 114).all() and (out[15:48] == 7).all() and (out[48:] == 114).all()


@settings(max_examples=200, deadline=None)
@given(w=st.integers(16, 8000), h=st.integers(16, 8000), iw=st.sampled_from([320, 416, 640, 1280]),
       ih=st.sampled_from([320, 384, 640]))
def test_letterbox_content_maps_to_the_whole_frame(w, h, iw, ih):
    lb = Letterbox.fit(w, h, iw, ih)
    assert 0 <= lb.left and lb.left + lb.new_w <= iw and 0 <= lb.top and lb.top + lb.new_h <= ih
    assert lb.left + lb.new_w == iw or lb.top + lb.new_h == ih or lb.new_w == iw or lb.new_h == ih
    box = lb.boxes_to_frame([[lb.left, lb.top, lb.left + lb.new_w, lb.top + lb.new_h]])[0]
    assert box == pytest.approx((-0.5, -0.5, w - 0.5, h - 0.5), abs=1e-9)


# ---- bad models

def test_missing_and_not_onnx_files(tmp_path):
    with pytest.raises(InputFileError, match="cannot read the model file") as e:
        OnnxDetector(tmp_path / "nope.onnx")
    assert str(tmp_path / "nope.onnx") in str(e.value)
    for name, content in [("garbage.onnx", b"not an onnx file at all\n"), ("empty.onnx", b""),
                          ("zeros.onnx", bytes(64))]:
        (tmp_path / name).write_bytes(content)
        with pytest.raises(InputFileError, match="not an ONNX model") as e:
            OnnxDetector(tmp_path / name)
        assert e.value.path == str(tmp_path / name)


@pytest.mark.parametrize("output, kwargs, message", [
    (np.zeros((1, 10, 7)), {}, r"output shape \(1, 10, 7\) is not a YOLO detection layout"),
    (np.zeros((1, 3, 4, 85)), {}, "not a YOLO detection layout"),
    (np.zeros((1, 84, 20)), dict(class_names=("boat",)), r"expected \(1, 5, N\).*or \(1, N, 6\)"),
    (np.zeros((1, 84, 85)), {}, "fits both YOLOv8 and YOLOv5"),
    (np.zeros((1, 84, 20)), dict(layout="yolov5"), "not a yolov5 layout"),
])
def test_incompatible_outputs(tmp_path, output, kwargs, message):
    path = make_model(tmp_path / "bad.onnx", output)
    with pytest.raises(InputFileError, match=message) as e:
        OnnxDetector(path, **kwargs)
    assert e.value.path == path


def test_ambiguous_layout_can_be_given(tmp_path):
    # (1, 84, 85): YOLOv8 with 85 boxes, or YOLOv5 with 84 boxes; the caller says which.
    # As YOLOv8, box 0 is (290, 305, 350, 335) → (3X − 0.5, 3(Y − 140) − 0.5).
    out = np.zeros((1, 84, 85), np.float32)
    out[0, :4, 0] = 320, 320, 60, 30          # as YOLOv8: box 0 is column 0
    out[0, 4 + BOAT, 0] = 0.5
    path = make_model(tmp_path / "amb.onnx", out)
    v8 = OnnxDetector(path, layout="yolov8")
    assert_detections(v8.detect(np.zeros((1080, 1920), np.uint8)), [((869.5, 494.5, 1049.5, 584.5), 0.5, "boat")])
    assert OnnxDetector(path, layout="yolov5").detect(np.zeros((1080, 1920), np.uint8)) == []


@pytest.mark.parametrize("input_shape, metadata, message", [
    ((1, 1, 640, 640), None, "1 channels; expected 3"),
    ((4, 3, 640, 640), None, "batch size 4"),
    ((1, 3, 640), None, "expected an image"),
    ((1, 3, 640, 640), {"task": "segment"}, "'segment' model"),
])
def test_incompatible_inputs(tmp_path, input_shape, metadata, message):
    path = make_model(tmp_path / "bad_in.onnx", v8_output([(1, 1, 1, 1, BOAT, 0.5)]), input_shape=input_shape,
                      metadata=metadata)
    with pytest.raises(InputFileError, match=message):
        OnnxDetector(path)


def test_initializers_listed_as_inputs_are_not_the_image(tmp_path):
    # Old exporters (IR < 4) list every initializer among the graph inputs too.
    constant = numpy_helper.from_array(v8_output([(32, 32, 10, 6, BOAT, 0.5)]), "c")
    inputs = [helper.make_tensor_value_info("c", TensorProto.FLOAT, [1, 84, 1]),
              helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 64, 64])]
    nodes = [helper.make_node("ReduceMean", ["images"], ["m"], keepdims=0),
             helper.make_node("Mul", ["m", "c"], ["mc"]), helper.make_node("Sub", ["c", "mc"], ["d"]),
             helper.make_node("Add", ["d", "mc"], ["output0"])]
    outputs = [helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, 84, 1])]
    graph = helper.make_graph(nodes, "g", inputs, outputs, initializer=[constant])
    path = str(tmp_path / "ir3.onnx")
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)]), path)
    det = OnnxDetector(path)
    assert det.input_size == (64, 64)
    assert_detections(det.detect(np.zeros((1080, 1920), np.uint8)), [((809.5, 449.5, 1109.5, 629.5), 0.5, "boat")])


def test_bad_settings(v8_model):
    for kwargs in [dict(conf_threshold=1.0), dict(conf_threshold=-0.1), dict(nms_iou=1.5), dict(layout="yolov9"),
                   dict(input_size=(0, 640)), dict(max_detections=0)]:
        with pytest.raises(ValueError):
            OnnxDetector(v8_model, **kwargs)


# ---- --detector specs

def test_parse_detector_spec(v8_model, tmp_path):
    det = parse_detector_spec(f"onnx:{v8_model}")
    assert isinstance(det, OnnxDetector) and det.path == v8_model
    assert parse_detector_spec(f"ONNX:{v8_model}", classes=None).class_ids is None
    assert parse_detector_spec("classical") is None
    assert split_detector_spec("onnx:C:/models/y:8.onnx") == ("onnx", "C:/models/y:8.onnx")
    with pytest.raises(InputFileError, match="cannot read"):
        parse_detector_spec(f"onnx:{tmp_path / 'missing.onnx'}")
    for spec, message in [("yolo", "unknown detector"), ("onnx:", "needs a model file"),
                          ("model.onnx", "write onnx:PATH"), ("classical:x", "unknown detector"), ("", "unknown")]:
        with pytest.raises(DetectorSpecError, match=message) as e:
            parse_detector_spec(spec)
        assert isinstance(e.value, SeaeyeError) and isinstance(e.value, ValueError)


@pytest.mark.parametrize("bad", [(float("nan"), 300, 40, 20), (300, 300, float("nan"), 20), (300, 300, -100, 20),
                                 (300, 300, float("inf"), 20)], ids=["nan-cx", "nan-w", "negative-w", "inf-w"])
def test_a_degenerate_box_is_dropped_before_nms_not_suppressing_its_class(tmp_path, bad):
    """A top-scoring box with a NaN or infinite side or a negative width, handed to NMSBoxes,
    suppressed every other box of its class anywhere in the frame (the frame came out empty, or with
    a full-width box): it is no box, and the two real boats stay."""
    rows = [(*bad, BOAT, 0.9), (100, 100, 40, 20, BOAT, 0.8), (500, 500, 40, 20, BOAT, 0.7)]
    det = OnnxDetector(make_model(tmp_path / "m.onnx", v8_output(rows)))
    got = det.detect(np.zeros((640, 640, 3), np.uint8))
    assert [round(d.score, 3) for d in got] == [0.8, 0.7]
    assert got[0].box == pytest.approx((79.5, 89.5, 119.5, 109.5), abs=1e-6)


def test_max_detections_counts_the_boxes_kept_not_one_in_the_padding(tmp_path):
    """The top-scoring box lies wholly in the letterbox padding (dropped); with max_detections 1
    the next box is the answer (the cut came first and left nothing)."""
    rows = [(320, 550, 40, 20, BOAT, 0.9), (320, 320, 40, 20, BOAT, 0.8)]
    det = OnnxDetector(make_model(tmp_path / "m.onnx", v8_output(rows)), max_detections=1)
    got = det.detect(np.zeros((1080, 1920, 3), np.uint8))
    assert len(got) == 1 and got[0].score == pytest.approx(0.8)


def test_a_one_class_model_with_nms_inside_is_refused_not_read_as_yolov5(tmp_path):
    """(1, 300, 6) rows x1 y1 x2 y2 score class of a one-class model have a YOLOv5 head's shape;
    read as one, the class ids (0) were the scores and every frame came out empty without a word.
    Refused unless layout='yolov5' says it is a head (a real one has 63·W·H/1024 rows)."""
    out = np.zeros((1, 300, 6), np.float32)
    out[0, 0] = (100, 100, 140, 120, 0.9, 0)
    path = make_model(tmp_path / "e2e.onnx", out)
    with pytest.raises(InputFileError, match="NMS inside"):
        OnnxDetector(path, classes=None, class_names=["ship"])
    assert OnnxDetector(path, classes=None, class_names=["ship"], layout="yolov5").layout == "yolov5"
    head = np.zeros((1, 63 * 640 * 640 // 1024, 6), np.float32)
    assert OnnxDetector(make_model(tmp_path / "v5.onnx", head), classes=None, class_names=["ship"]).layout == "yolov5"


def test_an_empty_class_filter_is_refused():
    """--classes "" (or ",") kept nothing: a run of no targets and no word why; refused."""
    from seaeye_calib.commands.estimate import _classes
    import argparse
    for text in ("", ",", " "):
        with pytest.raises(argparse.ArgumentTypeError, match="names no class"):
            _classes(text)
    assert _classes("all") is None and _classes("boat, ship") == ("boat", "ship")


def test_a_half_fixed_input_takes_its_fixed_side(tmp_path):
    """Input (1, 3, 384, "width"): the height is the model's, 384 (it was fed 640 × 640); an
    input_size with another height is refused, one with the same height sets the width."""
    path = make_model(tmp_path / "half.onnx", v8_output([(160, 160, 60, 30, BOAT, 0.5)]), input_shape=(1, 3, 384, "width"))
    assert OnnxDetector(path).input_size == (640, 384)
    assert OnnxDetector(path, input_size=(512, 384)).input_size == (512, 384)
    with pytest.raises(InputFileError, match="height is fixed at 384"):
        OnnxDetector(path, input_size=640)
