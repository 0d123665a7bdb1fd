"""Vessel detection with a YOLO-family ONNX model through OpenCV DNN (``--detector onnx:PATH``).

SYNOPSIS
    from seaeye_calib.vision.detection import FrameScene
    from seaeye_calib.vision.detector_onnx import OnnxDetector, parse_detector_spec

    det = OnnxDetector("yolov8n.onnx")                  # COCO class "boat" by default
    det.name, det.layout, det.input_size                # 'onnx:yolov8n.onnx', 'yolov8', (640, 640)
    dets = det.detect(frame, FrameScene())              # (H, W) grey or (H, W, 3) BGR, uint8/uint16
    dets[0].box, dets[0].score, dets[0].label           # (x0, y0, x1, y1) px, in (0, 1], 'boat'

    parse_detector_spec("onnx:yolov8n.onnx")            # an OnnxDetector, built (and checked) now
    parse_detector_spec("classical")                    # None: the runner builds its own default

Pipeline (docs/detector_onnx.md has the details and the reasons):

1. letterbox as Ultralytics does for a fixed-size export: scale r = min(Wi/W, Hi/H), resize to
   (round(W·r), round(H·r)) with bilinear interpolation, pad centred with grey 114 to the model's
   input Wi×Hi; BGR → RGB; divide by 255 (uint8) or 65535 (uint16); NCHW float32;
2. one forward pass; the output is decoded as YOLOv5 (1, N, 5+C) — cx, cy, w, h, objectness, C class
   scores; score = objectness × class score — or YOLOv8/YOLO11 (1, 4+C, N) — cx, cy, w, h, C class
   scores, no objectness. Box coordinates are model-input pixels with the pixel *edge* at 0;
3. each candidate takes its best class (as Ultralytics does: a box that is more "car" than "boat"
   is not a boat), keeps it if score > ``conf_threshold`` and the class is wanted, then per-class
   non-maximum suppression (IoU > ``nms_iou`` suppresses the lower score) in model-input pixels;
4. boxes map back through the exact inverse of the letterbox into frame pixels in the project
   convention ((0, 0) is the centre of the top-left pixel, so a whole W×H frame is
   (−0.5, −0.5, W − 0.5, H − 0.5)) and are clipped to the frame; boxes left with no area (wholly in
   the padding) are dropped.

Model checks happen in the constructor (header read, OpenCV load, one forward pass on a grey
image), so a bad model fails at start-up with an ``InputFileError`` naming the file and the problem,
not on the first frame.

``auto`` layout rule, with C the number of class names: the output is YOLOv8 if its shape is
(1, 4+C, N), YOLOv5 if it is (1, N, 5+C). Both fit only when N = 5+C for YOLOv8 or N = 4+C for
YOLOv5 — never at the input sizes real models are exported at (N = 8400 or 25200 at 640 px) — and
then the constructor refuses and asks for ``layout="yolov5"`` or ``"yolov8"``.
"""

from __future__ import annotations

import ast
import os
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from seaeye_calib.errors import InputFileError, SeaeyeError
from seaeye_calib.vision.detection import Detection, FrameScene

COCO80_NAMES: tuple[str, ...] = (
    "person", "bicycle", "car", "motorcycle", "airplane", "bus", "train", "truck", "boat",
    "traffic light", "fire hydrant", "stop sign", "parking meter", "bench", "bird", "cat", "dog",
    "horse", "sheep", "cow", "elephant", "bear", "zebra", "giraffe", "backpack", "umbrella",
    "handbag", "tie", "suitcase", "frisbee", "skis", "snowboard", "sports ball", "kite",
    "baseball bat", "baseball glove", "skateboard", "surfboard", "tennis racket", "bottle",
    "wine glass", "cup", "fork", "knife", "spoon", "bowl", "banana", "apple", "sandwich", "orange",
    "broccoli", "carrot", "hot dog", "pizza", "donut", "cake", "chair", "couch", "potted plant",
    "bed", "dining table", "toilet", "tv", "laptop", "mouse", "remote", "keyboard", "cell phone",
    "microwave", "oven", "toaster", "sink", "refrigerator", "book", "clock", "vase", "scissors",
    "teddy bear", "hair drier", "toothbrush",
)
"""The 80 COCO class names in YOLO index order ("boat" is index 8)."""

DEFAULT_INPUT_SIZE = 640  # for models with a dynamic input shape and no size in their metadata
PAD_GREY = 114  # Ultralytics' letterbox fill (uint8 scale)
LAYOUTS = ("auto", "yolov5", "yolov8")


class DetectorSpecError(SeaeyeError, ValueError):
    """A ``--detector`` value that is not understood (also a ValueError, so argparse ``type=``
    functions turn it into a usage error, exit status 2)."""


# --------------------------------------------------------------------------------------------
# Letterbox geometry


@dataclass(frozen=True)
class Letterbox:
    """Where a frame_w×frame_h frame sits in the model's input_w×input_h image.

    The frame is resized to new_w×new_h and pasted with its top-left corner at (left, top), all in
    pixel-edge coordinates of the model input (the corner of the top-left pixel is 0), the ones YOLO
    boxes are given in. The resize maps edge coordinates linearly (OpenCV's bilinear resize does:
    source centre = (destination centre + ½)·scale − ½), so the inverse is exact per axis.
    """

    frame_w: int
    frame_h: int
    input_w: int
    input_h: int
    new_w: int
    new_h: int
    left: int
    top: int

    @classmethod
    def fit(cls, frame_w: int, frame_h: int, input_w: int, input_h: int) -> Letterbox:
        """Ultralytics' ``LetterBox(auto=False, center=True, scaleup=True)`` placement."""
        r = min(input_h / frame_h, input_w / frame_w)
        new_w, new_h = max(1, int(round(frame_w * r))), max(1, int(round(frame_h * r)))  # ≥ 1 for cv2.resize
        # The ±0.1 makes an odd padding put its extra pixel at the bottom/right, as Ultralytics does.
        left = int(round((input_w - new_w) / 2 - 0.1))
        top = int(round((input_h - new_h) / 2 - 0.1))
        return cls(frame_w, frame_h, input_w, input_h, new_w, new_h, left, top)

    def boxes_to_frame(self, boxes_in: np.ndarray) -> np.ndarray:
        """(N, 4) x0, y0, x1, y1 model-input edge coordinates → frame pixels, (0, 0) = centre of the
        top-left pixel (not clipped)."""
        sx, sy = self.frame_w / self.new_w, self.frame_h / self.new_h
        b = np.array(boxes_in, dtype=np.float64, copy=True).reshape(-1, 4)
        b[:, [0, 2]] = (b[:, [0, 2]] - self.left) * sx - 0.5
        b[:, [1, 3]] = (b[:, [1, 3]] - self.top) * sy - 0.5
        return b

    def apply(self, image: np.ndarray) -> np.ndarray:
        """The letterboxed (input_h, input_w, channels) image, same dtype, grey-114 padding."""
        if (image.shape[1], image.shape[0]) != (self.new_w, self.new_h):
            image = cv2.resize(image, (self.new_w, self.new_h), interpolation=cv2.INTER_LINEAR)
        grey = PAD_GREY * 257 if image.dtype == np.uint16 else PAD_GREY  # 114/255 of full scale
        out = np.full((self.input_h, self.input_w) + image.shape[2:], grey, dtype=image.dtype)
        out[self.top:self.top + self.new_h, self.left:self.left + self.new_w] = image
        return out


def to_bgr(image: np.ndarray) -> np.ndarray:
    """(H, W), (H, W, 1), (H, W, 3) BGR or (H, W, 4) BGRA, uint8/uint16 → (H, W, 3) BGR, same dtype."""
    image = np.asarray(image)
    if image.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"image must be uint8 or uint16, got {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    if image.ndim == 3 and image.shape[2] == 3:
        return image
    raise ValueError(f"image must be (H, W), (H, W, 3) or (H, W, 4), got shape {image.shape}")


def make_blob(bgr_letterboxed: np.ndarray) -> np.ndarray:
    """(Hi, Wi, 3) BGR uint8/uint16 → (1, 3, Hi, Wi) float32 RGB in [0, 1], as YOLO was trained."""
    full_scale = 65535.0 if bgr_letterboxed.dtype == np.uint16 else 255.0
    rgb = bgr_letterboxed[:, :, ::-1].transpose(2, 0, 1)[None]
    return np.ascontiguousarray(rgb, dtype=np.float32) / np.float32(full_scale)


# --------------------------------------------------------------------------------------------
# Output decoding


def decode_yolo(output: np.ndarray, layout: str, n_classes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Raw YOLO output → candidate boxes, their best-class score and class index.

    output: (1, N, 5+C) for ``layout="yolov5"``, (1, 4+C, N) for ``"yolov8"`` (the batch axis may be
        absent). Boxes are cx, cy, w, h in model-input pixels.
    Returns boxes (N, 4) x0, y0, x1, y1 (float64, model-input edge coordinates), scores (N,) —
    objectness × class score for YOLOv5, the class score for YOLOv8 — and class ids (N,) int.
    """
    out = np.asarray(output, dtype=np.float64)
    if out.ndim == 3:
        out = out[0]
    pred = out if layout == "yolov5" else out.T  # → (N, attributes)
    n_box_attrs = 5 if layout == "yolov5" else 4
    if pred.ndim != 2 or pred.shape[1] != n_box_attrs + n_classes:
        raise ValueError(f"output shape {np.shape(output)} does not fit {layout} with {n_classes} classes")
    cls_scores = pred[:, n_box_attrs:]
    if layout == "yolov5":
        cls_scores = cls_scores * pred[:, 4:5]
    class_ids = np.argmax(cls_scores, axis=1) if n_classes else np.zeros(len(pred), int)
    scores = cls_scores[np.arange(len(pred)), class_ids]
    cx, cy, w, h = pred[:, 0], pred[:, 1], pred[:, 2], pred[:, 3]
    boxes = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1)
    return boxes, scores, class_ids


def guess_layout(shape: Sequence[int], n_classes: int) -> str | None:
    """The layout an output of this shape has, "ambiguous" when both fit, None when neither does."""
    if len(shape) == 3 and shape[0] == 1:
        shape = shape[1:]
    if len(shape) != 2:
        return None
    v8, v5 = shape[0] == 4 + n_classes, shape[1] == 5 + n_classes
    return "ambiguous" if (v8 and v5) else "yolov8" if v8 else "yolov5" if v5 else None


def nms_per_class(boxes: np.ndarray, scores: np.ndarray, class_ids: np.ndarray, iou: float) -> np.ndarray:
    """Indices kept by per-class NMS (cv2.dnn.NMSBoxes per class), by decreasing score.

    A box is suppressed when its IoU with a higher-scoring kept box of its class is > ``iou``
    (strictly; areas are w·h, no +1 pixel convention).
    """
    keep = []
    for c in np.unique(class_ids):
        idx = np.flatnonzero(class_ids == c)
        xywh = np.column_stack([boxes[idx, :2], boxes[idx, 2:] - boxes[idx, :2]])
        # NMSBoxes asserts score_threshold >= 0 and keeps only score > threshold; the caller has
        # already thresholded, so 0 lets every candidate through. It returns () for no boxes.
        kept = cv2.dnn.NMSBoxes(xywh, scores[idx].astype(np.float32), 0.0, float(iou))
        keep.extend(idx[np.asarray(kept, dtype=int).reshape(-1)])
    keep = np.asarray(keep, dtype=int)
    return keep[np.argsort(-scores[keep], kind="stable")]


# --------------------------------------------------------------------------------------------
# The detector


class OnnxDetector:
    """A YOLOv5 / YOLOv8 / YOLO11 detection model (ONNX export, no NMS inside) run by OpenCV DNN.

    ARGUMENTS
        path: the .onnx file.
        conf_threshold: keep candidates with score > this (in [0, 1)).
        nms_iou: per-class NMS threshold: IoU > this suppresses the lower score (in [0, 1]).
        classes: class names to keep (default ("boat",)); None keeps every class.
        class_names: the model's class names in index order. None (default): the names stored in the
            model by Ultralytics/YOLOv5 export (metadata "names") if present, else COCO80_NAMES.
        input_size: model input (width, height) px, or one int for a square. Only for a model with a
            dynamic input shape (a fixed one is read from the file; a different value is refused).
            None: metadata "imgsz" if present, else 640.
        layout: "auto", "yolov5" or "yolov8" (also YOLO11): see the module docstring.
        max_detections: keep at most this many boxes per frame (highest scores).
        max_candidates: at most this many candidates (highest scores) enter NMS (Ultralytics: 30000).

    ATTRIBUTES name ("onnx:PATH"), path, layout (resolved), input_size ((width, height)),
    class_names, class_ids (kept class indices, None for all), metadata (the model's
    metadata_props as a dict).

    RAISES InputFileError (naming the file) for a missing, unreadable or incompatible model;
    ValueError for settings out of range. Not thread-safe (one OpenCV Net per detector).
    """

    def __init__(self, path: str | os.PathLike, *, conf_threshold: float = 0.25, nms_iou: float = 0.45,
                 classes: Sequence[str] | None = ("boat",), class_names: Sequence[str] | None = None,
                 input_size: int | tuple[int, int] | None = None, layout: str = "auto",
                 max_detections: int = 300, max_candidates: int = 30000):
        self.path = os.fspath(path)
        self.name = f"onnx:{self.path}"
        if not 0.0 <= conf_threshold < 1.0:
            raise ValueError(f"conf_threshold must be in [0, 1), got {conf_threshold}")
        if not 0.0 <= nms_iou <= 1.0:
            raise ValueError(f"nms_iou must be in [0, 1], got {nms_iou}")
        if layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
        if isinstance(classes, str):
            classes = (classes,)  # a bare "boat" would otherwise be read as 4 one-letter names
        if max_detections < 1 or max_candidates < 1:
            raise ValueError("max_detections and max_candidates must be >= 1")
        self.conf_threshold, self.nms_iou = float(conf_threshold), float(nms_iou)
        self.max_detections, self.max_candidates = int(max_detections), int(max_candidates)

        header = _read_header(self.path)
        self.metadata = header.metadata
        task = self.metadata.get("task")
        if task is not None and task != "detect":
            raise InputFileError(self.path, f"an Ultralytics '{task}' model; seaeye needs a detection "
                                            "model (task 'detect')")
        self.class_names = tuple(class_names) if class_names is not None else (
            _names_from_metadata(self.metadata) or COCO80_NAMES)
        self.class_ids = None if classes is None else self._class_ids(classes)
        self.input_size = self._input_size(header, input_size)

        try:
            self._net = cv2.dnn.readNetFromONNX(self.path)
        except cv2.error as e:
            raise InputFileError(self.path, f"OpenCV DNN cannot load this model: {_cv_message(e)}") from None
        # One pass on a grey frame checks that the model runs and what its output looks like.
        w, h = self.input_size
        out_shape = self._forward(np.full((1, 3, h, w), PAD_GREY / 255.0, np.float32)).shape
        self.layout = self._resolve_layout(layout, out_shape)

    # -- construction helpers

    def _class_ids(self, classes: Sequence[str]) -> tuple[int, ...]:
        if len(classes) == 0:
            raise ValueError("classes names no class (None keeps them all)")
        missing = [c for c in classes if c not in self.class_names]
        if missing:
            shown = ", ".join(self.class_names[:12]) + (", …" if len(self.class_names) > 12 else "")
            raise InputFileError(self.path, f"class {missing[0]!r} is not among the model's "
                                            f"{len(self.class_names)} classes ({shown}); pass classes= "
                                            "(None for all) or class_names=")
        return tuple(sorted({self.class_names.index(c) for c in classes}))

    def _input_size(self, header: _OnnxHeader, requested) -> tuple[int, int]:
        if requested is not None:
            req = (int(requested), int(requested)) if np.isscalar(requested) else tuple(int(x) for x in requested)
            if len(req) != 2 or min(req) < 1:
                raise ValueError(f"input_size must be an int or (width, height), got {requested!r}")
        else:
            req = None
        dims = header.input_dims
        if len(dims) != 4:
            raise InputFileError(self.path, f"model input '{header.input_name}' has shape "
                                            f"{_dims_text(dims)}; expected an image (1, 3, H, W)")
        if isinstance(dims[0], int) and dims[0] != 1:
            raise InputFileError(self.path, f"model input has batch size {dims[0]}; export with batch 1")
        if isinstance(dims[1], int) and dims[1] != 3:
            raise InputFileError(self.path, f"model input has {dims[1]} channels; expected 3 (RGB)")
        static = isinstance(dims[2], int) and isinstance(dims[3], int) and dims[2] > 0 and dims[3] > 0
        if static:
            size = (dims[3], dims[2])
            if req is not None and req != size:
                raise InputFileError(self.path, f"model input is fixed at {size[0]}×{size[1]} (width×height); "
                                                f"input_size {req[0]}×{req[1]} cannot be used")
            return size
        size = req or _imgsz_from_metadata(self.metadata) or (DEFAULT_INPUT_SIZE, DEFAULT_INPUT_SIZE)
        # one side fixed, the other dynamic: the fixed side is the model's (it was fed 640 there)
        fixed_w = dims[3] if isinstance(dims[3], int) and dims[3] > 0 else None
        fixed_h = dims[2] if isinstance(dims[2], int) and dims[2] > 0 else None
        if req is not None and ((fixed_w and req[0] != fixed_w) or (fixed_h and req[1] != fixed_h)):
            raise InputFileError(self.path, f"model input is {_dims_text(dims)}: its "
                                            f"{'width' if fixed_w else 'height'} is fixed at {fixed_w or fixed_h}; "
                                            f"input_size {req[0]}×{req[1]} cannot be used")
        return (fixed_w or size[0], fixed_h or size[1])

    def _resolve_layout(self, layout: str, shape: tuple[int, ...]) -> str:
        c = len(self.class_names)
        expected = (f"expected (1, {4 + c}, N) (YOLOv8/YOLO11) or (1, N, {5 + c}) (YOLOv5) for "
                    f"{c} classes")
        found = guess_layout(shape, c)
        if layout == "auto":
            if found == "ambiguous":
                raise InputFileError(self.path, f"output shape {tuple(shape)} fits both YOLOv8 and YOLOv5 "
                                                "layouts; pass layout='yolov8' or layout='yolov5'")
            if found is None:
                raise InputFileError(self.path, f"output shape {tuple(shape)} is not a YOLO detection layout: "
                                                f"{expected} (class_names= if the model has other classes; "
                                                "models with NMS inside, output (1, K, 6), are not supported)")
            w, h = self.input_size
            n = shape[-2]
            if found == "yolov5" and c == 1 and n != 63 * w * h // 1024:
                # one class: NMS inside, (1, K, 6) rows x1 y1 x2 y2 score class, has the shape of a
                # YOLOv5 head; read as one, its class ids were the scores (0: no detection, no error)
                raise InputFileError(self.path, f"output shape {tuple(shape)}: a one-class model whose {n} rows "
                                                f"are not a YOLOv5 head's {63 * w * h // 1024} at {w}×{h} — "
                                                "likely NMS inside (x1, y1, x2, y2, score, class), which is not "
                                                "supported: export without NMS, or pass layout='yolov5' if it "
                                                "is a YOLOv5 head")
            return found
        if found not in (layout, "ambiguous"):
            raise InputFileError(self.path, f"output shape {tuple(shape)} is not a {layout} layout: {expected}")
        return layout

    def _forward(self, blob: np.ndarray) -> np.ndarray:
        try:
            self._net.setInput(blob)
            out = self._net.forward()
        except cv2.error as e:
            raise InputFileError(self.path, f"OpenCV DNN cannot run this model: {_cv_message(e)}") from None
        return np.asarray(out)

    # -- the Detector protocol

    def detect(self, image: np.ndarray, scene: FrameScene | None = None) -> list[Detection]:
        """Detections in one frame, by decreasing score.

        image: (H, W) grey, (H, W, 3) BGR or (H, W, 4) BGRA; uint8 or uint16. scene: not used
        (the model sees pixels only). Boxes are frame pixels, (0, 0) the centre of the top-left
        pixel, clipped to (−0.5, −0.5, W − 0.5, H − 0.5); labels are class names.
        """
        bgr = to_bgr(image)
        frame_h, frame_w = bgr.shape[:2]
        lb = Letterbox.fit(frame_w, frame_h, *self.input_size)
        out = self._forward(make_blob(lb.apply(bgr)))
        c = len(self.class_names)
        if guess_layout(out.shape, c) not in (self.layout, "ambiguous"):  # a dynamic model gone odd
            raise InputFileError(self.path, f"output shape changed to {out.shape} on a {frame_w}×{frame_h} frame")
        boxes, scores, cls = decode_yolo(out, self.layout, c)

        ok = scores > self.conf_threshold
        if self.class_ids is not None:
            ok &= np.isin(cls, self.class_ids)
        # a box with a NaN or infinite side, or no width or height, is no box: given to NMSBoxes
        # at the top, it suppressed every other box of its class in the frame
        with np.errstate(invalid="ignore"):
            ok &= np.isfinite(boxes).all(axis=1) & (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
        idx = np.flatnonzero(ok)
        if len(idx) > self.max_candidates:
            idx = idx[np.argsort(-scores[idx], kind="stable")[:self.max_candidates]]
        # NMS in model-input pixels, before clipping, as Ultralytics does.
        keep = idx[nms_per_class(boxes[idx], scores[idx], cls[idx], self.nms_iou)]

        b = lb.boxes_to_frame(boxes[keep])
        b[:, [0, 2]] = np.clip(b[:, [0, 2]], -0.5, frame_w - 0.5)
        b[:, [1, 3]] = np.clip(b[:, [1, 3]], -0.5, frame_h - 0.5)
        dets = [Detection(box=(float(x0), float(y0), float(x1), float(y1)), score=float(s),
                          label=self.class_names[int(k)])
                for (x0, y0, x1, y1), s, k in zip(b, scores[keep], cls[keep])
                if x1 > x0 and y1 > y0]  # nothing left of a box wholly in the padding
        return dets[:self.max_detections]   # (after that: a box in the padding takes no place)

    def __repr__(self) -> str:
        return (f"OnnxDetector({self.path!r}, layout={self.layout!r}, input_size={self.input_size}, "
                f"classes={None if self.class_ids is None else [self.class_names[i] for i in self.class_ids]})")


# --------------------------------------------------------------------------------------------
# --detector specs


def split_detector_spec(spec: str) -> tuple[str, str | None]:
    """Check a ``--detector`` value's syntax only: "classical" → ("classical", None),
    "onnx:PATH" → ("onnx", PATH). Raises DetectorSpecError (a SeaeyeError and ValueError)."""
    text = str(spec).strip()
    kind, sep, rest = text.partition(":")  # only the first ':' — PATH may contain more
    kind = kind.strip().lower()
    if kind == "classical" and not sep:
        return "classical", None
    if kind == "onnx":
        if not rest.strip():
            raise DetectorSpecError(f"detector {spec!r}: 'onnx:' needs a model file, e.g. onnx:yolov8n.onnx")
        return "onnx", rest.strip()
    hint = " (write onnx:PATH for an ONNX model)" if text.lower().endswith(".onnx") else ""
    raise DetectorSpecError(f"unknown detector {spec!r}: expected 'classical' or 'onnx:PATH'{hint}")


def parse_detector_spec(spec: str, **options) -> OnnxDetector | None:
    """The detector a ``--detector`` value names.

    "onnx:PATH" → ``OnnxDetector(PATH, **options)``, built now (so a bad model fails before any
    frame is read: InputFileError). "classical" → None: the built-in classical detector is the
    runner's to build. Anything else → DetectorSpecError.
    """
    kind, path = split_detector_spec(spec)
    if kind == "classical":
        return None
    return OnnxDetector(path, **options)


# --------------------------------------------------------------------------------------------
# Reading the ONNX header. OpenCV 5 does not expose a model's declared input shape (and runs a
# fixed-size model on any blob size without complaint), and the onnx package is only a test
# dependency, so the few fields needed are read from the protobuf wire format directly.


@dataclass
class _OnnxHeader:
    input_name: str
    input_dims: list  # int (static), str (symbolic) or None (unknown) per axis
    metadata: dict


class _ProtoError(Exception):
    pass


def _varint(buf: memoryview, i: int) -> tuple[int, int]:
    result = shift = 0
    while True:
        if i >= len(buf):
            raise _ProtoError("truncated varint")
        byte = buf[i]
        i += 1
        result |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return result, i
        shift += 7
        if shift > 63:
            raise _ProtoError("varint too long")


def _fields(buf: memoryview):
    """(field number, value) of a protobuf message: int for varints, memoryview for bytes."""
    i, n = 0, len(buf)
    while i < n:
        key, i = _varint(buf, i)
        field, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(buf, i)
        elif wire == 2:
            length, i = _varint(buf, i)
            value, i = buf[i:i + length], i + length
        elif wire in (1, 5):
            value, i = None, i + (8 if wire == 1 else 4)
        else:
            raise _ProtoError(f"wire type {wire}")
        if i > n or field == 0:
            raise _ProtoError("truncated message")
        yield field, value


def _text(v) -> str:
    return bytes(v).decode("utf-8", errors="replace")


def _value_info(buf) -> tuple[str, list | None]:
    """ValueInfoProto → (name, dims); dims None when the type is not a tensor with a shape."""
    name, dims = "", None
    for f, v in _fields(buf):
        if f == 1:
            name = _text(v)
        elif f == 2:  # TypeProto
            for f2, v2 in _fields(v):
                if f2 == 1:  # TypeProto.Tensor
                    for f3, v3 in _fields(v2):
                        if f3 == 2:  # TensorShapeProto
                            dims = []
                            for f4, v4 in _fields(v3):
                                if f4 == 1:  # Dimension: dim_value = 1 (int64), dim_param = 2
                                    d = None
                                    for f5, v5 in _fields(v4):
                                        if f5 == 1:
                                            d = v5 - (1 << 64) if v5 >= 1 << 63 else v5
                                        elif f5 == 2:
                                            d = _text(v5)
                                    dims.append(d)
    return name, dims


def _read_header(path: str) -> _OnnxHeader:
    try:
        with open(path, "rb") as f:
            data = memoryview(f.read())
    except OSError as e:
        raise InputFileError(path, f"cannot read the model file: {e.strerror or e}") from None
    try:
        graph, metadata = None, {}
        for f, v in _fields(data):
            if f == 7:  # ModelProto.graph
                graph = v
            elif f == 14:  # ModelProto.metadata_props: StringStringEntryProto key = 1, value = 2
                entry = dict((f2, _text(v2)) for f2, v2 in _fields(v) if f2 in (1, 2))
                metadata[entry.get(1, "")] = entry.get(2, "")
        if graph is None:
            raise _ProtoError("no graph")
        inputs, initializers = [], set()
        for f, v in _fields(graph):
            if f == 11:  # GraphProto.input
                inputs.append(_value_info(v))
            elif f == 5:  # GraphProto.initializer (TensorProto.name = 8); old models list them as inputs
                initializers.update(_text(v2) for f2, v2 in _fields(v) if f2 == 8)
    except (_ProtoError, TypeError, ValueError) as e:
        raise InputFileError(path, f"not an ONNX model ({e})") from None
    inputs = [(n, d) for n, d in inputs if n not in initializers]
    if len(inputs) != 1:
        raise InputFileError(path, f"model has {len(inputs)} inputs; expected one image input")
    name, dims = inputs[0]
    return _OnnxHeader(name, dims if dims is not None else [], metadata)


def _names_from_metadata(metadata: dict) -> tuple[str, ...] | None:
    """Ultralytics/YOLOv5 exports store str(names): "{0: 'person', 1: 'bicycle', …}" or a list."""
    text = metadata.get("names")
    if not text:
        return None
    try:
        names = ast.literal_eval(text)  # literals only: safe on untrusted files
    except (ValueError, SyntaxError, MemoryError, RecursionError):
        return None
    if isinstance(names, dict):
        try:
            keys = sorted(int(k) for k in names)
        except (TypeError, ValueError):
            return None
        if keys != list(range(len(keys))):
            return None
        names = [names[k] if k in names else names[str(k)] for k in keys]
    if isinstance(names, (list, tuple)) and names and all(isinstance(n, str) for n in names):
        return tuple(names)
    return None


def _imgsz_from_metadata(metadata: dict) -> tuple[int, int] | None:
    """Ultralytics "imgsz" is "[h, w]" → (w, h)."""
    try:
        v = ast.literal_eval(metadata.get("imgsz", ""))
    except (ValueError, SyntaxError, MemoryError, RecursionError):
        return None
    if isinstance(v, int):
        v = [v, v]
    if isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(x, int) and x > 0 for x in v):
        return int(v[1]), int(v[0])
    return None


def _dims_text(dims) -> str:
    return "(" + ", ".join("?" if d is None else str(d) for d in dims) + ")"


def _cv_message(e: cv2.error) -> str:
    """The useful part of an OpenCV error on one line ("Can't read ONNX file: …")."""
    text = " ".join(str(e).split())
    if ") " in text and "error: (" in text:
        text = text.split("error: (", 1)[1]
        text = text.split(") ", 1)[1] if ") " in text else text
    return text.split(" in function ")[0]
