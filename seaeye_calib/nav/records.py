"""The records the readers produce, shared by NMEA and CSV input.

Conventions: positions WGS84 latitude/longitude in degrees (north, east positive); speeds in knots
as AIS and NMEA give them; courses and headings in degrees true, clockwise from north, [0, 360);
"not available" is NaN (AIS 102.3 kn, 360°, 511°). Times are UNIX seconds (float, UTC); NaN when
unknown. ``source`` names the file and line (``path:line``) for messages to the user.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from seaeye_calib.nav.linereport import LineReport

NAN = math.nan

#: AIS navigational status values meaning the vessel is not under way and keeps its position.
STATIONARY_STATUS = frozenset({1, 5})  # 1 at anchor, 5 moored


@dataclass(slots=True)
class AisPosition:
    """One AIS position report (types 1, 2, 3, 18, 19, or a CSV row)."""

    mmsi: int
    time_s: float        # fix time (DESIGN §6); NaN when no receive time is known
    rx_time_s: float     # receive time (TAG c:, ISO prefix, CSV timestamp, or inferred); NaN if unknown
    lat_deg: float
    lon_deg: float
    sog_kn: float        # NaN when not available
    cog_deg: float       # NaN when not available
    heading_deg: float   # true heading, NaN when not available (511)
    msg_type: int        # 1/2/3/18/19; 0 for CSV rows
    nav_status: int      # 0–15 (15 = not defined); -1 when the report has none (class B)
    accuracy: bool       # True: position accuracy better than 10 m (DGPS)
    second: int          # UTC second field of the report (60 = not available); -1 for CSV rows
    source: str = ""

    @property
    def stationary(self) -> bool:
        """At anchor / moored by status, or speed over ground below 0.5 kn."""
        if self.nav_status in STATIONARY_STATUS and not (self.sog_kn > 1.0):
            return True
        return self.sog_kn < 0.5


@dataclass(slots=True)
class AisStatic:
    """Static data of a vessel (type 5, 24 part A/B, 19, or CSV columns).

    Antenna position: ``to_bow_m`` … ``to_starboard_m`` are the distances from the AIS position
    reference point (the GNSS antenna) to bow, stern, port and starboard; 0 means unknown. Some CSV
    exports give only the hull's length and width: ``hull_length_m``/``hull_beam_m`` (NaN otherwise).
    """

    mmsi: int
    rx_time_s: float
    to_bow_m: float = 0.0
    to_stern_m: float = 0.0
    to_port_m: float = 0.0
    to_starboard_m: float = 0.0
    ship_type: int = 0
    name: str = ""
    source: str = ""
    hull_length_m: float = NAN
    hull_beam_m: float = NAN

    @property
    def has_dimensions(self) -> bool:
        """Antenna offsets known in both directions (the hull reference point can be computed).
        A = C = 0 says the reference point is not available, only the dimensions (B the length, D
        the beam: ITU-R M.1371, message 5): no offsets then, though ``length_m`` and ``beam_m`` are."""
        if self.to_bow_m == 0 and self.to_port_m == 0:
            return False
        return (self.to_bow_m + self.to_stern_m) > 0 and (self.to_port_m + self.to_starboard_m) > 0

    @property
    def length_m(self) -> float:
        """Hull length (m), from the antenna offsets or the CSV length; NaN when unknown."""
        if self.to_bow_m + self.to_stern_m > 0:
            return self.to_bow_m + self.to_stern_m
        return self.hull_length_m if self.hull_length_m > 0 else NAN

    @property
    def beam_m(self) -> float:
        """Hull beam (m); NaN when unknown."""
        if self.to_port_m + self.to_starboard_m > 0:
            return self.to_port_m + self.to_starboard_m
        return self.hull_beam_m if self.hull_beam_m > 0 else NAN


@dataclass(slots=True)
class OwnFix:
    """An own-ship position fix ($--GGA, $--RMC, $--GLL, or !AIVDO)."""

    time_s: float
    lat_deg: float
    lon_deg: float
    kind: str             # "GGA", "RMC", "GLL", "VDO"
    hdop: float = NAN     # GGA only
    source: str = ""


@dataclass(slots=True)
class OwnHeading:
    """Own-ship true heading ($--HDT, $--THS, or !AIVDO true heading)."""

    time_s: float
    heading_deg: float
    kind: str
    source: str = ""


@dataclass(slots=True)
class OwnCourse:
    """Own-ship course and speed over ground ($--RMC, $--VTG)."""

    time_s: float
    cog_deg: float   # NaN when not given
    sog_kn: float    # NaN when not given
    kind: str
    source: str = ""


@dataclass
class NavLog:
    """Everything read from a set of navigation files."""

    positions: list[AisPosition] = field(default_factory=list)
    statics: list[AisStatic] = field(default_factory=list)
    own_fixes: list[OwnFix] = field(default_factory=list)
    own_headings: list[OwnHeading] = field(default_factory=list)
    own_courses: list[OwnCourse] = field(default_factory=list)
    reports: list[LineReport] = field(default_factory=list)

    def extend(self, other: "NavLog") -> None:
        self.positions += other.positions
        self.statics += other.statics
        self.own_fixes += other.own_fixes
        self.own_headings += other.own_headings
        self.own_courses += other.own_courses
        self.reports += other.reports

    @property
    def n_problems(self) -> int:
        return sum(r.n_problems for r in self.reports)
