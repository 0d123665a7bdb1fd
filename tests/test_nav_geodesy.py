"""Geodesy wrappers: Karney's GeodTest geodesics end to end, GeographicLib directly, angle conventions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from geographiclib.geodesic import Geodesic
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import SHARED_DATA
from seaeye_calib.nav import geodesy
from seaeye_calib.nav.ownship import OwnShipTrack
from seaeye_calib.nav.records import AisPosition
from seaeye_calib.nav.targets import geolocate_reports

GEOD = SHARED_DATA / "geodesic" / "GeodTest-100.dat"
needs_geod = pytest.mark.skipif(not GEOD.exists(), reason=f"shared reference data not found: {GEOD}")


@pytest.fixture(scope="module")
def geodtest():
    return np.loadtxt(GEOD)   # lat1 lon1 azi1 lat2 lon2 azi2 s12 a12 m12 S12


def _antipodal(row) -> bool:
    # a12 ≈ 180° with reduced length m12 ≈ 0: the azimuth of the inverse problem is ill-conditioned
    # (a whole fan of geodesics of equal length joins the points); check those by the direct problem
    return row[7] > 179.9 and abs(row[8]) < 0.05


@needs_geod
def test_geodtest_inverse_direct_and_interpolation(geodtest):
    n_azi = 0
    for lat1, lon1, azi1, lat2, lon2, azi2, s12, a12, m12, S12 in geodtest:
        s, azi = geodesy.range_azimuth(lat1, lon1, lat2, lon2)
        assert s == pytest.approx(s12, abs=1e-6)
        if _antipodal((lat1, lon1, azi1, lat2, lon2, azi2, s12, a12, m12)):
            la, lo = geodesy.direct(lat1, lon1, azi, s)
            assert geodesy.inverse(la, lo, lat2, lon2)[0] < 1e-6
        else:
            assert abs(geodesy.wrap180(azi - azi1)) < 1e-9
            n_azi += 1
        la, lo = geodesy.direct(lat1, lon1, azi1, s12)
        assert geodesy.inverse(la, lo, lat2, lon2)[0] < 1e-6   # (degrees of longitude mean little at a pole)
        # interpolation along the segment = points of the reference geodesic; near-antipodal pairs
        # (a12 > 179.5°) amplify 1e-11° of azimuth into µm, so there the geodesic our inverse chose
        seg = geodesy.Segment(lat1, lon1, lat2, lon2)
        start = azi1 if a12 < 179.5 else azi
        for w in (0.0, 0.25, 0.5, 1.0):
            ref = Geodesic.WGS84.Direct(lat1, lon1, start, w * s12)
            la, lo = seg.point(w)
            assert Geodesic.WGS84.Inverse(la, lo, ref["lat2"], ref["lon2"])["s12"] < 1e-6
    assert n_azi >= 80


@needs_geod
def test_geodtest_through_the_report_geolocation_path(geodtest):
    # own ship at point 1 (fix at t), target report at point 2 at the same time, heading 0
    out = []
    for k, (lat1, lon1, azi1, lat2, lon2, *_rest) in enumerate(geodtest):
        t = 1.6e9 + 100.0 * k
        own = OwnShipTrack([(t, lat1, lon1, math.nan)], [(t, 0.0)], [])
        rep = AisPosition(1, t, t, lat2, lon2, 0.0, 0.0, 0.0, 1, 0, True, 0)
        (g,) = geolocate_reports([rep], own)
        out.append(g)
        ref = Geodesic.WGS84.Inverse(lat1, lon1, lat2, lon2)
        assert g.range_m == pytest.approx(ref["s12"], abs=1e-6)
        assert abs(geodesy.wrap180(g.azimuth_deg - ref["azi1"])) < 1e-9
        assert g.rel_bearing_deg == pytest.approx(geodesy.wrap180(ref["azi1"]), abs=1e-9)
        assert -180.0 < g.rel_bearing_deg <= 180.0 and 0.0 <= g.azimuth_deg < 360.0
    assert len(out) == len(geodtest)


@settings(max_examples=300, deadline=None)
@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrapping(x):
    w = geodesy.wrap180(x)
    assert -180.0 < w <= 180.0
    assert math.isclose(math.cos(math.radians(w)), math.cos(math.radians(x)), abs_tol=1e-9)
    v = geodesy.wrap360(x)
    assert 0.0 <= v < 360.0 and math.isclose(geodesy.wrap180(v - x), 0.0, abs_tol=1e-9)


def test_relative_bearing_convention():
    assert geodesy.relative_bearing_deg(10.0, 350.0) == pytest.approx(20.0)     # across 0°
    assert geodesy.relative_bearing_deg(350.0, 10.0) == pytest.approx(-20.0)    # to port
    assert geodesy.relative_bearing_deg(190.0, 10.0) == 180.0                   # dead astern: +180
    assert geodesy.wrap180(-180.0) == 180.0


@settings(max_examples=100, deadline=None)
@given(st.floats(-80, 80), st.floats(-180, 180), st.floats(0, 360), st.floats(-300, 300), st.floats(-60, 60))
def test_offset_is_a_geodesic_at_the_stated_angle(lat, lon, heading, fwd, stbd):
    la, lo = geodesy.offset(lat, lon, heading, fwd, stbd)
    s, azi = geodesy.range_azimuth(lat, lon, la, lo)
    assert s == pytest.approx(math.hypot(fwd, stbd), abs=1e-6)
    if s > 1.0:
        assert abs(geodesy.wrap180(azi - heading - math.degrees(math.atan2(stbd, fwd)))) < 1e-7
