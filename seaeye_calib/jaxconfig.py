"""JAX set-up shared by the library and the CLI: float64 everywhere, persistent compilation cache.

Imported by ``seaeye_calib/__init__.py`` so that every entry point gets the same numerics. float64
matters: near the horizon a 1e-7 rad error in depression is metres of range.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_platforms", os.environ.get("JAX_PLATFORMS", "cpu"))

_cache = os.environ.get("SEAEYE_JAX_CACHE", str(Path.home() / ".cache" / "seaeye_calib" / "jax"))
if _cache and _cache.lower() != "off":
    jax.config.update("jax_compilation_cache_dir", _cache)
    # small functions compile fast; caching every one of them costs more than it saves
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)


def padded_length(n: int, minimum: int) -> int:
    """Length to pad a batch of ``n`` points to: a power of two, at least ``minimum``.

    Jitted functions compile once per input shape; padding per-frame batches to a few shapes keeps a
    long run from compiling again for every new count.
    """
    return max(minimum, 1 << (max(n, 1) - 1).bit_length())


def pad_to(a, shape, fill) -> np.ndarray:
    """``a`` in the corner of a new array of ``shape`` (an int: 1-D) filled with ``fill`` (a's dtype).

    The padding a jitted call gets so that its shape is one of a few (``padded_length``,
    ``padded_size``); the caller masks or drops what lies beyond ``a``.
    """
    a = np.asarray(a)
    out = np.full(shape, fill, a.dtype)
    out[tuple(slice(0, k) for k in a.shape)] = a
    return out


def pad_rows(a, n: int) -> np.ndarray:
    """``a`` extended along axis 0 to length ``n`` with copies of its first row: padding that is a
    valid input (finite results; the caller's weights make it count 0)."""
    a = np.asarray(a)
    if len(a) == n or len(a) == 0:
        return a
    return np.concatenate([a, np.repeat(a[:1], n - len(a), axis=0)])


def padded_size(n: int, minimum: int) -> int:
    """``n`` rounded up to one of 4 sizes per octave (…, 64, 80, 96, 112, 128, 160, …), at least
    ``minimum``; 0 stays 0.

    Every array length is part of a compiled function's signature; rounding counts up to a few
    sizes lets data of similar size reuse one compilation (in the process, and from JAX's
    persistent cache in the next one) at ≤ 25 % extra work — a power of two (``padded_length``)
    costs up to 100 %, for batches whose work is small next to a call's overhead.
    """
    if n <= 0:
        return 0
    m = max(n, minimum)
    step = 1 << max((m - 1).bit_length() - 3, 0)
    return -(-m // step) * step
