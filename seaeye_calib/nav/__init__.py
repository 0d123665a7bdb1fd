"""Navigation: NMEA/CSV readers, AIS tracks, own ship, GeographicLib range/bearing, matching.

Data flow (one module per step)::

    framing → nmea (+ ais, ownship_sentences)  ─┐
    ais_csv ────────────────────────────────────┴→ records.NavLog
    NavLog → tracks (per MMSI) + ownship → targets (hull, sigma, geodesy) → visibility → associate
    matching (per frame) → matches_csv; job = the whole command on files

Conventions: metres; degrees at interfaces (latitude/longitude, azimuth clockwise from true north,
relative bearing in (−180, 180] clockwise from the bow); UNIX seconds (float, UTC) inside; ISO 8601
in files. See docs/match.md.
"""

from seaeye_calib.nav.ais_csv import read_ais_csv as read_ais_csv, read_ais_csv_files as read_ais_csv_files
from seaeye_calib.nav.linereport import LineReport as LineReport
from seaeye_calib.nav.nmea import read_nmea as read_nmea, read_nmea_files as read_nmea_files
from seaeye_calib.nav.nmea import read_nmea_lines as read_nmea_lines
from seaeye_calib.nav.ownship import OwnShipTrack as OwnShipTrack
from seaeye_calib.nav.records import (AisPosition as AisPosition, AisStatic as AisStatic, NavLog as NavLog,
                                      OwnFix as OwnFix, OwnHeading as OwnHeading)
from seaeye_calib.nav.targets import (geolocate_reports as geolocate_reports, latest_statics as latest_statics,
                                      own_state_at as own_state_at, targets_at as targets_at)
from seaeye_calib.nav.tracks import TargetTrack as TargetTrack, build_tracks as build_tracks
