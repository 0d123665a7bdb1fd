"""The detector interface: what every vessel detector takes and gives back.

A detector is any object with a ``name`` and ``detect(image, scene) -> list[Detection]``. The runner
(``seaeye estimate``) builds one ``FrameScene`` per frame from the camera and that frame's horizon,
so a detector can use the geometry (where the sea is, how tall a vessel of so many metres appears at
a given pixel) without importing JAX or knowing the camera model.

Pixel coordinates everywhere: (0, 0) is the centre of the top-left pixel; u to the right, v down.
A box ``(x0, y0, x1, y1)`` is the extent of the object in those coordinates, so a box covering the
whole W×H frame is (−0.5, −0.5, W − 0.5, H − 0.5).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np


@dataclass(frozen=True)
class Detection:
    """One detected object.

    box: (x0, y0, x1, y1) in pixels (see the module docstring), x0 < x1, y0 < y1.
    score: detector confidence in [0, 1].
    label: class name ("boat" for vessels; COCO names for ONNX models).
    """

    box: tuple[float, float, float, float]
    score: float
    label: str = "boat"

    @property
    def bottom_centre(self) -> tuple[float, float]:
        """(u, v) of the middle of the box's bottom edge: the fall-back waterline point."""
        x0, _, x1, y1 = self.box
        return 0.5 * (x0 + x1), y1


@dataclass(frozen=True)
class FrameScene:
    """What a detector may know about one frame besides its pixels.

    horizon_v: (W,) float64, the horizon row at each integer column for this frame (from the
        frame's detected horizon, or the camera model at the attitude used); NaN where the horizon
        is outside the image. None when nothing is known (no camera, no horizon).
    px_per_m: callable (u, v) → pixels per metre of height of an upright object standing on the
        sea at the waterline pixel (u, v) (arrays broadcast; NaN at or above the horizon). For a
        vessel of air draft A metres whose waterline is at (u, v), its image is about
        A · px_per_m(u, v) pixels tall. None when no camera is known.
    range_m: callable (u, v) → sea range in metres of the waterline pixel (u, v) (NaN above the
        horizon). None when no camera is known.
    """

    horizon_v: np.ndarray | None = None
    px_per_m: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
    range_m: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None


class Detector(Protocol):
    """A vessel detector. ``detect`` must not keep per-frame state that changes its answer."""

    name: str

    def detect(self, image: np.ndarray, scene: FrameScene) -> list[Detection]:
        """Detections in ``image`` ((H, W) grey or (H, W, 3) BGR, uint8 or uint16)."""
        ...
