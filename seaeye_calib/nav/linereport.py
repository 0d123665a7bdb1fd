"""Per-file accounting of input lines: how many were used, ignored, or had a problem, and where.

Every line of every input file ends in exactly one of three outcomes:

* **used** — it contributed to a record (an AIS report, static data, an own-ship fix or heading);
* **ignored** — it is valid but carries nothing ``match`` needs (a comment, a blank line, a GSV
  sentence, an AIS base-station report …), counted per reason;
* **dropped** — it had a problem and nothing could be taken from it.

Problems are counted per *kind* with the first few line numbers, so that a user can open the file
at the right place. Three kinds are notices on lines that are still used: ``bad_tag_block`` (the
sentence is kept, its receive time is inferred from its neighbours), ``out_of_order`` (the line's
time is earlier than an earlier line's; it is kept and sorted) and ``no_time`` (the record is kept
with a NaN time, which tracks skip). Therefore
``used + sum(ignored) + dropped == lines`` always holds, while a problem count may include used
lines.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

#: Problem kinds, in the order they are reported.
PROBLEM_KINDS = (
    "malformed",             # not an NMEA sentence / CSV row at all, or a field that cannot be parsed
    "no_checksum",           # sentence without a *hh checksum
    "bad_checksum",          # checksum does not match
    "bad_tag_block",         # TAG block malformed, wrong checksum or implausible time (line kept)
    "truncated",             # too few fields, or an AIS payload too short for its message type
    "empty_payload",         # AIS sentence with no payload
    "unknown_type",          # AIS message type or part that pyais cannot decode
    "decode_error",          # pyais failed on the payload for another reason
    "incomplete_multipart",  # a fragment of a multi-sentence AIS message whose other parts never came
    "bad_value",             # a field out of its physical range (latitude 95°, month 13, …)
    "no_time",               # a valid record whose time cannot be determined
    "out_of_order",          # time earlier than an earlier line of the same file (line kept)
)

#: Problem kinds whose lines are still used.
NOTICE_KINDS = frozenset({"bad_tag_block", "out_of_order", "no_time"})

FIRST_LINES_KEPT = 5


@dataclass
class LineReport:
    """Counts for one input file. Line numbers are 1-based, as editors show them."""

    path: str
    lines: int = 0
    used: int = 0
    ignored: Counter = field(default_factory=Counter)
    problems: Counter = field(default_factory=Counter)
    first_lines: dict = field(default_factory=dict)
    dropped: int = 0

    def problem(self, kind: str, line_no: int) -> None:
        """Count a problem on a line (does not decide the line's outcome)."""
        if kind not in PROBLEM_KINDS:
            raise ValueError(f"unknown problem kind {kind!r}")
        self.problems[kind] += 1
        first = self.first_lines.setdefault(kind, [])
        if len(first) < FIRST_LINES_KEPT:
            first.append(line_no)

    def drop(self, kind: str, line_no: int) -> None:
        """A line with a problem that yields nothing."""
        self.problem(kind, line_no)
        self.dropped += 1

    def ignore(self, reason: str, n: int = 1) -> None:
        self.ignored[reason] += n

    def use(self, n: int = 1) -> None:
        self.used += n

    @property
    def n_problems(self) -> int:
        return sum(self.problems.values())

    @property
    def balanced(self) -> bool:
        """The accounting invariant: every line has exactly one outcome."""
        return self.used + sum(self.ignored.values()) + self.dropped == self.lines

    @property
    def unusable(self) -> bool:
        """No line could be used and some were dropped as bad: the wrong file, most likely."""
        return bool(self.lines and not self.used and self.dropped)

    def summary_line(self) -> str:
        """One line for humans: ``path: N lines, U used, I ignored, D dropped; kind ×n (lines …)``."""
        return f"{self.path}: {self.counts()}"

    def counts(self) -> str:
        """``summary_line`` without the path."""
        text = (f"{self.lines} lines, {self.used} used, {sum(self.ignored.values())} ignored, "
                f"{self.dropped} dropped")
        parts = []
        for kind in PROBLEM_KINDS:
            if self.problems.get(kind):
                lines = ", ".join(str(n) for n in self.first_lines.get(kind, []))
                more = ", …" if self.problems[kind] > len(self.first_lines.get(kind, [])) else ""
                parts.append(f"{kind} ×{self.problems[kind]} (line {lines}{more})")
        if parts:
            text += "; " + "; ".join(parts)
        return text

    def as_dict(self) -> dict:
        return {"path": self.path, "lines": self.lines, "used": self.used, "dropped": self.dropped,
                "ignored": dict(self.ignored), "problems": dict(self.problems),
                "first_lines": {k: list(v) for k, v in self.first_lines.items()}}
