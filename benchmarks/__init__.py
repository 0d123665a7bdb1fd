


def bench_rounds() -> int:
    """How many times a timed loop is repeated (``SEAEYE_BENCH_ROUNDS``, default 4): the host is
    shared, another tenant's burst only ever adds time, so a benchmark prints its fastest round
    (as Python's ``timeit``) and the slowest-to-fastest ratio."""
    import os
    n = int(os.environ.get("SEAEYE_BENCH_ROUNDS", "4"))
    if n < 1:
        raise ValueError(f"SEAEYE_BENCH_ROUNDS must be ≥ 1, got {n}")
    return n
