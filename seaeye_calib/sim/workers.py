"""Render frames in worker processes (frames are independent given the scenario).

The parent computes everything that needs JAX (pixel rays, every frame's horizon rows) and hands
it to ``workers`` spawned processes, which render and encode frames with NumPy/OpenCV only and send
back the encoded bytes and a slim per-frame truth record, in frame order. Each frame draws its
randomness from its own stream, so the bytes do not depend on the number of workers.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from concurrent.futures import ProcessPoolExecutor
from typing import Iterator

import cv2
import numpy as np

_STATE: dict = {}


def encode_image(img: np.ndarray, fmt: str, jpeg_quality: int) -> bytes:
    """Frame bytes with fixed encoder settings (deterministic)."""
    if fmt == "jpg":
        params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality), cv2.IMWRITE_JPEG_OPTIMIZE, 0,
                  cv2.IMWRITE_JPEG_PROGRESSIVE, 0]
        ok, buf = cv2.imencode(".jpg", img, params)
    elif fmt == "png":
        ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 3])
    else:
        raise ValueError(f"unknown image format {fmt!r}")
    if not ok:
        raise RuntimeError(f"OpenCV could not encode a {fmt} image")
    return buf.tobytes()


def default_workers(n_frames: int) -> int:
    """Two processes for runs long enough to pay for their start-up (≈ 1 s each), else one."""
    return 1 if n_frames < 12 else max(1, min(2, os.cpu_count() or 1))


def _init(scn, rays, fmt, quality, keep):
    from seaeye_calib.sim.frames import FrameRenderer
    _STATE.update(fr=FrameRenderer(scn, rays=rays), fmt=fmt, quality=quality, keep=keep)


def _task(job):
    from seaeye_calib.sim.frames import slim
    i, hv = job
    rf = _STATE["fr"].render(i, horizon_v=hv)
    data = encode_image(rf.image_bgr, _STATE["fmt"], _STATE["quality"])
    return i, data, slim(rf, keep_image=i in _STATE["keep"])


def render_frames(fr_renderer, fmt: str, quality: int, keep: set, workers: int) -> Iterator[tuple]:
    """(index, encoded bytes, slim RenderedFrame) for every frame, in order."""
    scn = fr_renderer.scn
    hvs = [fr_renderer.horizon_rows(scn.frame(i)) for i in range(scn.n_frames)]
    if workers <= 1:
        _STATE.update(fr=fr_renderer, fmt=fmt, quality=quality, keep=keep)
        try:
            for i in range(scn.n_frames):
                yield _task((i, hvs[i]))
        finally:
            _STATE.clear()
        return
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init,
                             initargs=(scn, fr_renderer.rays, fmt, quality, keep)) as ex:
        yield from ex.map(_task, [(i, hvs[i]) for i in range(scn.n_frames)])
