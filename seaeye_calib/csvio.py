"""Opening the project's CSV inputs (frames.csv, horizon.csv, matches.csv) with one set of errors.

``csv_rows(path, required)`` checks that the file can be read and that its header has the
``required`` columns, raising ``InputFileError`` naming the file (and line 1 for the header), then
yields ``(line_number, row_dict)`` for each data row. Row-level validation stays with each reader.
"""

from __future__ import annotations

import csv
import os
from typing import Iterator

from seaeye_calib.errors import InputFileError


def csv_rows(path: str | os.PathLike, required: list[str], *, whole_rows: bool = False) -> Iterator[tuple[int, dict]]:
    """``whole_rows``: a row short of a ``required`` column, or with more values than the header has
    columns, is an ``InputFileError`` saying so (a line cut short was reported as a bad value in the
    first missing column, "got None"); empty fields past the header's (trailing commas) are dropped,
    and optional columns left out at the end are None. Without it rows are yielded as
    ``csv.DictReader`` makes them, for readers that count and skip."""
    try:
        f = open(path, newline="", encoding="utf-8")
    except OSError as e:
        raise InputFileError(path, f"cannot read: {e.strerror or e}") from None
    with f:
        reader = csv.DictReader(f)
        missing = [c for c in required if c not in (reader.fieldnames or [])]
        if missing:
            raise InputFileError(path, f"missing column(s) {', '.join(missing)}: expected a header with "
                                       f"{','.join(required)}, got {','.join(reader.fieldnames or []) or 'none'}",
                                 line=1)
        for row in reader:
            if whole_rows:
                extra = [x for x in row.pop(None, None) or () if x.strip()]
                if extra or any(row.get(c) is None for c in required):
                    n = sum(v is not None for v in row.values()) + len(extra)
                    raise InputFileError(path, f"{n} fields, the header has {len(reader.fieldnames)}: a line cut "
                                               "short or merged with another?", line=reader.line_num)
            yield reader.line_num, row
