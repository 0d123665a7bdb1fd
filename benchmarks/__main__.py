"""Run every benchmark of the toolkit and print one table.

Each ``benchmarks/bench_*.py`` module exposes ``run() -> list[dict]``; a row has the keys
``figure`` (what was measured), ``value`` and ``unit``, ``goal`` (text, e.g. "< 50 ms"),
``peer`` (what it is compared against, measured in the same run), ``peer_value`` and ``ratio``
(peer / value for times, value / peer for rates: > 1 means we are better), and ``ok`` (goal met,
or None when the row has no goal). ``python -m benchmarks [NAME…]`` runs a subset (NAME: calibrate, detector, …, the module's
name without ``bench_``).
"""

from __future__ import annotations

# first, before numpy: the benchmarks measure the configuration every ``seaeye`` command runs in
# (one OpenBLAS thread, float64 JAX, the compilation cache; seaeye_calib/__init__.py)
import seaeye_calib  # noqa: F401,I001

import importlib
import pkgutil
import sys
import time
import traceback
from pathlib import Path


def _fmt(x, unit=""):
    if x is None:
        return "-"
    if isinstance(x, float):
        s = f"{x:.4g}"
    else:
        s = str(x)
    return f"{s} {unit}".strip()


def main(argv: list[str]) -> int:
    here = Path(__file__).parent
    names = sorted(m.name for m in pkgutil.iter_modules([str(here)]) if m.name.startswith("bench_"))
    short = [n.removeprefix("bench_") for n in names]
    if any(a in ("-h", "--help") for a in argv):
        print(f"usage: python -m benchmarks [NAME ...]   (from the repository root)\n"
              f"runs the named benchmarks, or all; NAME is one of: {', '.join(short)}\n"
              f"SEAEYE_BENCH_ROUNDS (default 4): repeats of the detector's and the runner's timed loops; "
              f"SEAEYE_BENCH_VIDEO_FRAMES (default 10000, >= 3500): the runner's memory run")
        return 0
    unknown = [a for a in argv if a not in short]
    if unknown:
        print(f"python -m benchmarks: unknown benchmark {', '.join(map(repr, unknown))}; "
              f"expected one of: {', '.join(short)}", file=sys.stderr)
        return 2
    if argv:
        names = [n for n in names if n.removeprefix("bench_") in argv]
    rows, failed = [], []
    for name in names:
        t0 = time.perf_counter()
        print(f"[bench] {name} …", file=sys.stderr, flush=True)
        try:
            mod = importlib.import_module(f"benchmarks.{name}")
            for r in mod.run():
                r.setdefault("bench", name.removeprefix("bench_"))
                rows.append(r)
        except Exception:
            traceback.print_exc()
            failed.append(name)
        print(f"[bench] {name} done in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    header = ["bench", "figure", "value", "goal", "ok", "peer", "peer value", "ratio"]
    table = [[r["bench"], r["figure"], _fmt(r.get("value"), r.get("unit", "")), r.get("goal") or "-",
              {True: "yes", False: "NO", None: "-"}[r.get("ok")], r.get("peer") or "-",
              _fmt(r.get("peer_value"), r.get("peer_unit", r.get("unit", ""))),
              _fmt(r.get("ratio"), "x") if r.get("ratio") is not None else "-"] for r in rows]
    widths = [max(len(str(c)) for c in col) for col in zip(header, *table)] if table else [len(h) for h in header]
    line = lambda cells: "  ".join(str(c).ljust(w) for c, w in zip(cells, widths))
    print(line(header))
    print(line(["-" * w for w in widths]))
    for t in table:
        print(line(t))
    if failed:
        print(f"benchmarks that failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
