"""One frame named two ways: a DATASET's frames.csv path (``frames/frame_0000.jpg``) and what another
tool wrote for it (``frame_0000.jpg`` from ``seaeye horizon DATASET/frames``, a Windows path, a
``./`` prefix). The readers that pair frames across files (detections.jsonl → frames.csv, horizon.csv
↔ matches.csv, detections → truth.json) share these rules. Pure string work, no I/O.
"""

from __future__ import annotations

import os
from pathlib import PurePosixPath
from typing import Callable, Iterable, TypeVar

T = TypeVar("T")


def norm(name: str) -> str:
    """``name`` with ``/`` separators, ``..`` and ``.`` folded, and no leading ``./``."""
    p = os.path.normpath(name.replace("\\", "/")).replace("\\", "/")
    return p[2:] if p.startswith("./") else p


def base_name(name: str) -> str:
    """The file name of ``name`` without its folders (either separator)."""
    return PurePosixPath(norm(name)).name


def unique_by_base(items: Iterable[T], name: Callable[[T], str] = str) -> dict[str, T]:
    """{base name: item} for the base names that exactly one item has: a base name two frames share
    (``a/f1.jpg``, ``b/f1.jpg``) says nothing about which one is meant, so it pairs none."""
    seen: dict[str, list[T]] = {}
    for it in items:
        seen.setdefault(base_name(name(it)), []).append(it)
    return {b: its[0] for b, its in seen.items() if len(its) == 1}
