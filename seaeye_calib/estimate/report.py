"""What ``seaeye estimate`` says on stderr beyond its summary line: the frames it skipped, and why
detections got no range. Pure functions of what the run tallied.

* Skipped frames: one line each (``  NAME: skipped: PROBLEM``), except a run of frames of one video
  skipped for one problem — a truncated video's missing tail, a video of another size than the
  camera's — which is its first frame's line and one line with the count.
* Detections without a range (``range_m`` null): counted by why, with what to do, in one line.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass


@dataclass(frozen=True)
class Skip:
    """A skipped frame: its name, why, and where it lies (video frames: the video as given and the
    frame's index; ``clip``: its sequence, so that one video given twice is two runs)."""

    name: str
    problem: str
    video: str | None = None
    index: int | None = None
    clip: str = ""
    unreadable: bool = False   # the frame could not be read at all (not: wrong size, failed stage)


def _runs(skips: list[Skip]) -> list[list[Skip]]:
    """Consecutive skips of one video's consecutive frames for one problem, grouped."""
    runs: list[list[Skip]] = []
    for s in skips:
        last = runs[-1][-1] if runs else None
        if (last is not None and s.video is not None and last.video == s.video and last.clip == s.clip
                and s.index == last.index + 1 and s.problem == last.problem):
            runs[-1].append(s)
        else:
            runs.append([s])
    return runs


def skipped_lines(skips: list[Skip], video_frames: dict[str, int]) -> list[str]:
    """The lines for the skipped frames. ``video_frames``: {clip: frame count} of each video INPUT
    (the count its container gives), to say when a run of unreadable frames is the video's end."""
    out = []
    for run in _runs(skips):
        first, last = run[0], run[-1]
        out.append(f"  {first.name}: skipped: {first.problem}")
        if len(run) == 1:
            continue
        total = video_frames.get(first.clip)
        of = f"{len(run)} of its {total}" if total else f"{len(run)} frames"
        if first.unreadable:
            tail = " (video truncated?)" if total and last.index == total - 1 else ""
            out.append(f"  {first.video}: frames {first.index}–{last.index} ({of}) could not be read: "
                       f"skipped{tail}")
        else:
            out.append(f"  {first.video}: frames {first.index}–{last.index} ({of}) skipped: {first.problem}")
    return out


# why a detection has no range: (what, what to do or None). The ranging (estimate/ranging.py) gives
# no range where the waterline pixel's ray does not meet the sea — at or above the horizon of the
# camera at the frame's attitude — and where the lens model has no ray at all (then no bearing
# either); the rest says which attitude put the horizon there.
NO_RANGE = {
    "lens": ("outside the lens model's valid field (no ray for the pixel, no bearing either)",
             "calibrate the camera (seaeye calibrate): its distortion does not reach those pixels"),
    "hull-down": ("hull-down (the box ends at or above the image's horizon: no waterline in view)", None),
    "above-fitted": ("waterline on or above its frame's fitted horizon (vessels near the horizon, "
                     "docs/estimate.md step 4)", None),
    "above-last": ("waterline above the camera's horizon at the last fitted frame's attitude (its own "
                   "horizon not found, or not fitting the camera)", None),
    "above-unfitted": ("waterline above the camera's horizon at its nominal attitude (the frames' "
                       "horizons do not fit the camera)",
                       "calibrate the camera (seaeye calibrate): a datasheet INIT or another mount's "
                       "camera does not fit these frames"),
    "above-no-horizon": ("waterline above the camera's horizon at its nominal attitude (no horizon found)",
                         "if the horizon is in view, calibrate the camera (seaeye calibrate): the horizon "
                         "is searched where the camera puts it"),
    "above-nominal": ("waterline above the camera's horizon at the nominal mount (--no-horizon-correction)",
                      "run without --no-horizon-correction to fit each frame's pitch and roll to its "
                      "horizon, or calibrate the camera"),
}


def no_range_reason(record: dict, waterline, *, image_horizon: bool, horizon_rejected: bool,
                    horizon_correction: bool) -> str | None:
    """Why ``record`` (a detections.jsonl record) has no range: a key of ``NO_RANGE``, None when it
    has one. ``waterline``: the record's vision.Waterline (its ``reason`` "hull-down": the box ends
    at or above the horizon the frame's waterlines were given); ``image_horizon``: that horizon was
    the one found in the image (else the camera's, at the attitude used); ``horizon_rejected``: the
    frame's horizon was found but did not fit the camera; ``horizon_correction``: the run fits each
    frame's attitude to its horizon."""
    if record.get("range_m") is not None:
        return None
    if record.get("rel_bearing_deg") is None:
        return "lens"
    if getattr(waterline, "reason", "") == "hull-down" and image_horizon:
        # (measured against the camera's horizon it is the camera's attitude that put it there: below)
        return "hull-down"
    attitude = record.get("attitude")
    if attitude == "horizon":
        return "above-fitted"
    if not horizon_correction:
        return "above-nominal"
    if attitude == "last-horizon":
        # (the camera did fit an earlier frame: this frame's horizon is what is wrong or missing)
        return "above-last"
    return "above-unfitted" if horizon_rejected else "above-no-horizon"


class NoRangeTally:
    """Detections without a range, by ``no_range_reason``, over a run's frames (``add`` each
    runner.FrameResult)."""

    def __init__(self, *, horizon_correction: bool):
        self.horizon_correction = horizon_correction
        self.counts: collections.Counter = collections.Counter()

    def add(self, result) -> None:
        hz = result.horizon
        found = hz is not None and bool(getattr(hz, "found", False))
        rejected = found and "attitude_rejected" in (getattr(hz, "features", None) or {})
        for rec, wl in zip(result.records, result.waterlines):
            why = no_range_reason(rec, wl, image_horizon=found, horizon_rejected=rejected,
                                  horizon_correction=self.horizon_correction)
            if why is not None:
                self.counts[why] += 1


def no_range_line(counts: dict[str, int], detections: int) -> str | None:
    """One line: how many of ``detections`` got no range, why (most first), and what to do; None
    when every detection got one."""
    n = sum(counts.values())
    if not n:
        return None
    order = sorted(counts, key=lambda k: (-counts[k], k))
    why = "; ".join(f"{counts[k]} {NO_RANGE[k][0]}" for k in order)
    todo = list(dict.fromkeys(NO_RANGE[k][1] for k in order if NO_RANGE[k][1]))
    return (f"seaeye estimate: {n} of {detections} detections got no range (range_m null): {why}"
            + (f" — {'; '.join(todo)}" if todo else ""))
