"""Benchmarks of the toolkit (``python -m benchmarks``; __main__.py says what a row holds) and the
helpers they share."""


def bench_rounds() -> int:
    """How many times the detector's and the runner's timed loops are repeated
    (``SEAEYE_BENCH_ROUNDS``, default 4): the host is shared, another tenant's burst only ever adds
    time, so they print their fastest round (as Python's ``timeit``) and the slowest-to-fastest
    ratio. The other benchmarks repeat a fixed number of times (their docstrings say how often)."""
    import os
    n = int(os.environ.get("SEAEYE_BENCH_ROUNDS", "4"))
    if n < 1:
        raise ValueError(f"SEAEYE_BENCH_ROUNDS must be ≥ 1, got {n}")
    return n


class one_thread:
    """``with one_thread():`` OpenCV (and, with threadpoolctl installed, BLAS/OpenMP) on one thread,
    as the speed goals are stated, restored on exit so that the benchmark run after this one (in
    ``make bench``, one process) sees the settings a ``seaeye`` command has."""

    def __enter__(self):
        import cv2
        self._cv = cv2.getNumThreads()
        cv2.setNumThreads(1)
        try:
            from threadpoolctl import threadpool_limits
            self._pool = threadpool_limits(1)
        except ImportError:  # seaeye_calib pins OpenBLAS to one thread at import already
            self._pool = None
        return self

    def __exit__(self, *exc):
        import cv2
        cv2.setNumThreads(self._cv)
        if self._pool is not None:
            self._pool.restore_original_limits()
        return False
