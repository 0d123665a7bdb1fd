"""Tracks and own ship against a synthetic scene whose true positions are known at every instant."""

from __future__ import annotations

import math

import pytest

from seaeye_calib.nav import geodesy
from seaeye_calib.nav.nmea import read_nmea_lines
from seaeye_calib.nav.ownship import OwnShipOptions, OwnShipTrack
from seaeye_calib.nav.records import AisPosition
from seaeye_calib.nav.synth import make_scene, synth_nmea_lines
from seaeye_calib.nav.tracks import TrackOptions, build_tracks

T0 = 1591005600.0


@pytest.fixture(scope="module")
def world():
    scene = make_scene(12, seed=11, n_anchored=3, n_class_b=3)
    lines = synth_nmea_lines(scene, T0, 900.0, seed=12, shuffle_fraction=0.05)
    log = read_nmea_lines([s.encode() for s in lines])
    tracks, stats = build_tracks(log.positions)
    return scene, log, tracks, stats


def err_m(a, b):
    return geodesy.inverse(a[0], a[1], b[0], b[1])[0]


def test_fix_times_recovered_so_reports_sit_on_the_truth(world):
    scene, log, _, _ = world
    worst = max(err_m((p.lat_deg, p.lon_deg), scene.vessel_at(p.mmsi, p.time_s)) for p in log.positions)
    assert worst < 0.2   # the 1/600000° encoding; a one-second fix-time error would be ≥ 2 m here


def test_interpolation_beats_nearest_report_by_far(world):
    scene, _, tracks, _ = world
    interp, nearest = [], []
    for v in scene.vessels:
        tr = tracks[v.mmsi]
        if v.mover.sog_kn < 1:
            continue
        for k in range(50):
            t = tr.t_first + (k + 0.37) * (tr.t_last - tr.t_first) / 50
            st = tr.at(t)
            assert st.mode in ("interpolated", "report")
            truth = scene.vessel_at(v.mmsi, t)
            interp.append(err_m((st.lat_deg, st.lon_deg), truth))
            r = min(tr.reports, key=lambda r: abs(r.time_s - t))
            nearest.append(err_m((r.lat_deg, r.lon_deg), truth))
    assert max(interp) < 0.3            # geodesic interpolation on a geodesic track: exact but encoding
    assert sum(nearest) / len(nearest) > 10.0   # the thesis's nearest-timestamp pairing: tens of metres


def test_extrapolation_bounded_and_flagged(world):
    scene, _, tracks, _ = world
    v = next(v for v in scene.vessels if v.mover.sog_kn > 5 and v.cls == "A")
    tr = tracks[v.mmsi]
    for dt in (5.0, 29.0):
        st = tr.at(tr.t_last + dt)
        assert st.mode == "extrapolated" and st.extrapolated and st.age_s == dt
        # SOG quantised to 0.1 kn and COG to 0.1°: metres after 30 s, not tens
        assert err_m((st.lat_deg, st.lon_deg), scene.vessel_at(v.mmsi, tr.t_last + dt)) < 3.0
    assert tr.at(tr.t_last + 31.0) is None
    assert tr.at(tr.t_first - 10.0).mode == "extrapolated"


def test_anchored_vessel_holds_its_position_between_3_minute_reports(world):
    scene, _, tracks, _ = world
    v = next(v for v in scene.vessels if v.status == 1)
    tr = tracks[v.mmsi]
    assert all(b - a == 180.0 for a, b in zip(tr.times, tr.times[1:]))
    st = tr.at(tr.t_last + 170.0)
    assert st.mode == "held" and st.age_s == 170.0
    assert err_m((st.lat_deg, st.lon_deg), scene.vessel_at(v.mmsi, tr.t_last)) < 0.2
    assert tr.at(tr.t_last + 401.0) is None


def _rep(t, lat, lon, sog=10.0, cog=90.0, hdg=math.nan, status=0):
    return AisPosition(1, t, t + 0.5, lat, lon, sog, cog, hdg, 1, status, True, int(t) % 60)


def test_sorting_duplicates_conflicts_outliers():
    reps = [_rep(T0 + 10, 52.0, 5.001), _rep(T0, 52.0, 5.0), _rep(T0 + 10, 52.0, 5.001),   # out of order, dup
            _rep(T0 + 20, 52.0, 5.002), _rep(T0 + 20, 52.1, 5.002),                            # conflict
            _rep(T0 + 30, 52.5, 5.003),                                                         # a 50-km jump
            _rep(T0 + 40, 52.0, 5.004), _rep(T0 + 50, 52.0, 5.005)]
    tracks, stats = build_tracks(reps)
    tr = tracks[1]
    assert tr.times == [T0, T0 + 10, T0 + 20, T0 + 40, T0 + 50]
    assert (stats.duplicates, stats.conflicts, stats.outliers) == (1, 1, 1)
    assert tr.at(T0 + 30).mode == "interpolated"


def test_gap_too_long_is_not_interpolated():
    tracks, _ = build_tracks([_rep(T0, 52.0, 5.0), _rep(T0 + 1000, 52.0, 5.1)], )
    tr = tracks[1]
    assert tr.at(T0 + 500) is None
    assert tr.at(T0 + 20).mode == "extrapolated"


def test_target_heading_interpolated_across_north():
    reps = [_rep(T0, 52.0, 5.0, hdg=350.0), _rep(T0 + 10, 52.0, 5.001, hdg=10.0)]
    tr = build_tracks(reps, TrackOptions())[0][1]
    assert tr.at(T0 + 5).heading_deg == pytest.approx(0.0, abs=1e-9)   # not 180°: the short way round
    assert tr.at(T0 + 7.5).heading_deg == pytest.approx(5.0)


# ----------------------------------------------------------------------------------- own ship

def test_own_ship_position_and_heading_from_the_log(world):
    scene, log, _, _ = world
    own = OwnShipTrack.from_log(log)
    assert len(own) == 901   # GGA and RMC of each epoch are one fix
    for t in (T0 + 0.5, T0 + 100.25, T0 + 899.9):
        assert err_m(own.position_at(t), scene.own_at(t)[:2]) < 0.05   # NMEA prints 1e-5 minutes
        hdg, src = own.heading_at(t)
        assert src == "heading" and abs(geodesy.wrap180(hdg - scene.own_at(t)[2])) < 0.06


def test_own_heading_interpolates_across_north_and_falls_back_to_cog():
    own = OwnShipTrack([(T0, 52.0, 5.0, 1.0), (T0 + 1, 52.0, 5.0001, 1.0)], [(T0, 359.0), (T0 + 1, 1.0)],
                       [(T0 + 10, 123.0, 8.0), (T0 + 20, 124.0, 1.0)])
    hdg, src = own.heading_at(T0 + 0.5)
    assert src == "heading" and hdg == pytest.approx(0.0, abs=1e-9)
    assert own.heading_at(T0 + 0.75)[0] == pytest.approx(0.5)
    assert own.heading_at(T0 + 10) == (123.0, "cog")
    hdg, src = own.heading_at(T0 + 20)   # 1 kn: too slow for COG to stand in for the heading
    assert src is None and math.isnan(hdg)
    fixed = OwnShipTrack([(T0, 52.0, 5.0, 1.0)], [], [], OwnShipOptions(fixed_heading_deg=-90.0))
    assert fixed.heading_at(T0 + 1e6) == (270.0, "fixed")


def test_own_position_gaps_and_extrapolation():
    own = OwnShipTrack([(T0, 52.0, 5.0, 1.0), (T0 + 60, 52.0, 5.01, 1.0)], [], [(T0, 90.0, 10.0)])
    assert own.position_at(T0 + 30) is None          # 60 s gap: not interpolated
    lat, lon = own.position_at(T0 + 2)               # extrapolated 2 s at 10 kn east
    s, azi = geodesy.range_azimuth(52.0, 5.0, lat, lon)
    assert s == pytest.approx(2 * 10 * 1852 / 3600, rel=1e-9) and azi == pytest.approx(90.0, abs=1e-6)
    assert own.position_at(T0 - 6) is None


def test_fixed_position_and_heading_for_a_shore_camera():
    own = OwnShipTrack([], [], [], OwnShipOptions(fixed_heading_deg=212.5, fixed_position_deg=(55.7, 12.6)))
    assert own.position_at(T0) == (55.7, 12.6) and own.heading_at(T0) == (212.5, "fixed")
