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
    """``whole_rows``: a row with another number of fields than the header is an ``InputFileError``
    saying so (a line cut short was reported as a bad value in the first missing column, "got None");
    without, such rows are yielded as ``csv.DictReader`` makes them, for readers that count and skip."""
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
            if whole_rows and (None in row or None in row.values()):
                n = sum(v is not None for k, v in row.items() if k is not None) + len(row.get(None) or ())
                raise InputFileError(path, f"{n} fields, the header has {len(reader.fieldnames)}: a line cut short "
                                           "or merged with another?", line=reader.line_num)
            yield reader.line_num, row
