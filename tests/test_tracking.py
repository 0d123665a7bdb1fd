"""Frame-to-frame tracks (estimate/tracking.py) against synthetic targets with known motion and noise."""

from __future__ import annotations

import numpy as np
import pytest

from seaeye_calib.estimate.tracking import Tracker, TrackerSettings, _predict, _update


def _targets(n_frames=60, dt=2.0):
    """Three vessels: (range m, bearing deg) at each frame time, straight-line relative motion."""
    t = np.arange(n_frames) * dt
    s = np.stack([800.0 - 4.0 * t, 2500.0 + 6.0 * t, 4200.0 - 3.0 * t], 1)
    b = np.stack([-20.0 + 0.05 * t, 5.0 - 0.1 * t, 12.0 + 0.02 * t], 1)
    return t, s, b


def _run(tracker, t, s, b, sig_s, sig_b, rng, drop=None):
    out = []
    for k in range(len(t)):
        keep = np.ones(s.shape[1], bool) if drop is None else ~drop[k]
        zs = s[k] * (1.0 + sig_s * rng.standard_normal(s.shape[1]))
        zb = b[k] + sig_b * rng.standard_normal(s.shape[1])
        order = rng.permutation(np.flatnonzero(keep))   # detections come in any order
        est = tracker.update(t[k], zs[order], sig_s * s[k][order], zb[order], np.full(order.size, sig_b))
        row = [None] * s.shape[1]
        for j, e in zip(order, est):
            row[j] = e
        out.append(row)
    return out


def test_filter_steps_are_the_kalman_equations():
    x, P = np.array([1.0, 0.5]), np.array([[0.2, 0.05], [0.05, 0.1]])
    xp, Pp = _predict(tuple(x), (0.2, 0.05, 0.1), 2.0, 0.01)
    F = np.array([[1, 2.0], [0, 1]])
    Q = 0.01 * np.array([[8 / 3, 2], [2, 2]])
    P_ref = F @ P @ F.T + Q
    np.testing.assert_allclose(xp, F @ x, rtol=1e-14)
    np.testing.assert_allclose(Pp, [P_ref[0, 0], P_ref[0, 1], P_ref[1, 1]], rtol=1e-14)
    xu, Pu = _update(xp, Pp, 3.0, 0.3)
    H = np.array([[1.0, 0.0]])
    K = P_ref @ H.T / (H @ P_ref @ H.T + 0.3)
    P_upd = (np.eye(2) - K @ H) @ P_ref
    np.testing.assert_allclose(xu, F @ x + (K * (3.0 - (F @ x)[0]))[:, 0], rtol=1e-14)
    np.testing.assert_allclose(Pu, [P_upd[0, 0], P_upd[0, 1], P_upd[1, 1]], rtol=1e-12, atol=1e-15)


def test_tracks_keep_their_numbers_and_average_the_noise():
    rng = np.random.default_rng(3)
    t, s, b = _targets()
    out = _run(Tracker(), t, s, b, 0.05, 0.05, rng)
    ids = np.array([[e.track for e in row] for row in out])
    assert all(len(set(ids[:, j])) == 1 for j in range(3)), ids   # one number per vessel, throughout
    assert len(set(ids[0])) == 3
    est = np.array([[e.range_m for e in row] for row in out])
    sig = np.array([[e.range_sigma_m for e in row] for row in out])
    late = slice(15, None)
    rel = est[late] / s[late] - 1.0
    assert np.sqrt(np.mean(rel ** 2)) < 0.5 * 0.05, np.sqrt(np.mean(rel ** 2))   # raw: 5 % per frame
    z = np.abs(est[late] - s[late]) / sig[late]
    # its σ covers the error as stated, and is not inflated (σ twice too large: 0.9999 within 2 σ)
    assert 0.85 <= np.mean(z <= 2.0) <= 0.99, np.mean(z <= 2.0)
    brg = np.array([[e.rel_bearing_deg for e in row] for row in out])
    # the bearing filter follows the own ship's yaw (a real change of every relative bearing, not
    # noise: its process noise is large), so it smooths little; it must not be worse than a frame
    assert np.sqrt(np.mean((brg[late] - b[late]) ** 2)) < 0.05
    rate = np.array([[e.range_rate_mps for e in row] for row in out])
    np.testing.assert_allclose(np.median(rate[late], 0), [-4.0, 6.0, -3.0], atol=1.5)


def test_crossing_bearings_at_different_ranges_do_not_swap():
    t = np.arange(40) * 2.0
    s = np.stack([1000.0 + 0 * t, 3000.0 + 0 * t], 1)
    b = np.stack([-5.0 + 0.125 * t, 5.0 - 0.125 * t], 1)   # they cross at t = 40 s
    out = _run(Tracker(), t, s, b, 0.02, 0.02, np.random.default_rng(0))
    ids = np.array([[e.track for e in row] for row in out])
    assert len(set(ids[:, 0])) == 1 and len(set(ids[:, 1])) == 1 and ids[0, 0] != ids[0, 1], ids


def test_a_gap_longer_than_the_coast_time_starts_a_new_track():
    t, s, b = _targets(30)
    drop = np.zeros((30, 3), bool)
    drop[10:12, 0] = True   # 4 s unseen: within max_coast_s (10 s)
    drop[15:22, 1] = True   # 14 s unseen: dropped, a new number afterwards
    out = _run(Tracker(TrackerSettings(max_coast_s=10.0)), t, s, b, 0.02, 0.02, np.random.default_rng(1), drop)
    ids0 = {row[0].track for row in out if row[0] is not None}
    ids1 = [row[1].track for row in out if row[1] is not None]
    assert len(ids0) == 1
    assert len(set(ids1)) == 2 and ids1[0] != ids1[-1]
    assert out[22][1].updates == 1


def test_unranged_detections_are_not_tracked_and_calibration_sigma_stays():
    tr = Tracker()
    est = tr.update(0.0, [np.nan, 2000.0], [1.0, 50.0], [1.0, 2.0], [0.05, 0.05], sigma_kept_m=[0.0, 300.0],
                    bearing_sigma_kept_deg=[0.0, 0.2])
    assert est[0] is None and est[1].track == 1
    for k in range(1, 30):
        est = tr.update(2.0 * k, [np.nan, 2000.0], [1.0, 50.0], [1.0, 2.0], [0.05, 0.05], sigma_kept_m=[0.0, 300.0],
                        bearing_sigma_kept_deg=[0.0, 0.2])
    # the per-frame share averages down; the calibration's (300 m, 0.2°) is the same in every frame
    assert 300.0 <= est[1].range_sigma_m < np.hypot(300.0, 50.0)
    assert 0.2 <= est[1].bearing_sigma_deg < np.hypot(0.2, 0.05)
    assert est[1].updates == 30 and tr.n_tracks == 1


def test_kept_sigma_is_the_weighted_mean_of_the_measurements():
    """The kept share of a track's σ: the mean of its measurements' kept σ (relative to their range)
    weighted as the filter weighs them (1 / per-frame variance in log-range), not the last one's."""
    def run(kept):
        tr = Tracker()
        for k, (sf, sk) in enumerate([(20.0, kept[0]), (40.0, kept[1])]):
            est = tr.update(2.0 * k, [2000.0], [sf], [5.0], [0.05], sigma_kept_m=[sk], bearing_sigma_kept_deg=[0.0])
        return est[0]
    with_kept, without = run((100.0, 300.0)), run((0.0, 0.0))
    w = np.array([1 / 0.01 ** 2, 1 / 0.02 ** 2])
    rel = (w @ np.array([0.05, 0.15])) / w.sum()
    assert with_kept.range_m == pytest.approx(without.range_m, rel=1e-12)
    kept_part = np.sqrt(with_kept.range_sigma_m ** 2 - without.range_sigma_m ** 2)
    assert kept_part == pytest.approx(rel * with_kept.range_m, rel=1e-9)
    assert abs(kept_part - 300.0) > 100.0   # not the last detection's


@pytest.mark.parametrize("n", [0, 1])
def test_empty_and_single_frames(n):
    tr = Tracker()
    est = tr.update(0.0, np.full(n, 1500.0), np.full(n, 30.0), np.zeros(n), np.full(n, 0.05))
    assert len(est) == n and all(e.updates == 1 for e in est)


def test_vessels_at_one_range_are_told_apart_by_bearing():
    t = np.arange(30) * 2.0
    s = np.full((30, 2), 2000.0)
    b = np.stack([-3.0 + 0.02 * t, 3.0 + 0.02 * t], 1)
    out = _run(Tracker(), t, s, b, 0.02, 0.05, np.random.default_rng(5))
    ids = np.array([[e.track for e in row] for row in out])
    assert len(set(ids[:, 0])) == 1 and len(set(ids[:, 1])) == 1 and ids[0, 0] != ids[0, 1], ids


def test_a_detection_outside_the_gate_starts_a_track():
    tr = Tracker()
    for k in range(10):
        tr.update(2.0 * k, [3000.0], [30.0], [10.0], [0.05])
    # twice the range (a wrong edge, another vessel behind): not this track
    est = tr.update(20.0, [6000.0], [60.0], [10.0], [0.05])
    assert est[0].track == 2 and est[0].updates == 1
    # the same bearing off by 5° (100 σ): not this track either
    est = tr.update(22.0, [3000.0], [30.0], [15.0], [0.05])
    assert est[0].track == 3
    est = tr.update(24.0, [3000.0], [30.0], [10.0], [0.05])
    assert est[0].track == 1 and est[0].updates == 11


def test_bearing_across_180_keeps_the_track():
    t = np.arange(20) * 2.0
    s = np.full((20, 1), 1500.0)
    b = ((179.0 + 0.1 * t + 180.0) % 360.0 - 180.0)[:, None]   # 179° … −177.2°
    out = _run(Tracker(), t, s, b, 0.01, 0.02, np.random.default_rng(2))
    assert len({row[0].track for row in out}) == 1
    brg = np.array([row[0].rel_bearing_deg for row in out])
    err = (brg - b[:, 0] + 180.0) % 360.0 - 180.0
    assert np.all(np.abs(err) < 0.1) and np.all((brg > -180.0) & (brg <= 180.0))


def test_time_going_back_starts_afresh():
    tr = Tracker()
    for k in range(5):
        tr.update(1000.0 + 2.0 * k, [3000.0], [30.0], [10.0], [0.05])
    est = tr.update(1000.0, [2900.0], [30.0], [10.0], [0.05])   # a second clip from the same start time
    assert est[0].track == 2 and est[0].updates == 1 and tr.n_tracks == 1


def test_ttm_numbers_are_unique_and_reused():
    from seaeye_calib.nav.ttm import TargetNumbers
    nums = TargetNumbers()
    assert nums.assign([5, 7], {7: 900.0, 5: 800.0}) == {7: 1, 5: 2}
    assert nums.assign([5, 7, 130], {130: 700.0, 5: 800.0}) == {130: 3, 5: 2}   # a live track keeps its number
    assert nums.assign([130, 131], {131: 600.0}) == {131: 1}   # 7 and 5 gone: the lowest free number
    many = list(range(200, 320))
    got = nums.assign(many, {k: 1000.0 + k for k in many})
    assert len(got) == 99 and len(set(got.values())) == 99 and set(got.values()) == set(range(1, 100))


def test_runner_frame_times():
    from seaeye_calib.estimate.runner import Runner
    r = Runner.__new__(Runner)
    r._last_t = None
    assert r._frame_time("2020-06-01T10:00:00Z", None) == 1591005600.0
    assert r._frame_time("not a time", 5.0) == 5.0   # an unreadable time counts as none
    assert r._frame_time(None, None) == 6.0          # 1 s after the last frame
    assert r._frame_time("2020-06-01 10:00:00 UTC", float("nan")) == 7.0


def test_a_confidently_wrong_start_does_not_hold_the_track():
    # the first waterline is a wrong edge with a small σ (range −50 %), the later ones right but
    # uncertain (σ 30 %): the innovations keep one sign and the track restarts from them
    rng = np.random.default_rng(4)
    tr = Tracker()
    tr.update(0.0, [3000.0], [30.0], [8.0], [0.05])
    for k in range(1, 12):
        est = tr.update(2.0 * k, [6000.0 * (1.0 + 0.1 * rng.standard_normal())], [1800.0], [8.0], [0.05])
    assert est[0].track == 1 and abs(est[0].range_m / 6000.0 - 1.0) < 0.2, est[0]
    plain = Tracker(TrackerSettings(drift_sigma=1e9))   # (without the restart it is still far off)
    plain.update(0.0, [3000.0], [30.0], [8.0], [0.05])
    for k in range(1, 12):
        e2 = plain.update(2.0 * k, [6000.0], [1800.0], [8.0], [0.05])
    assert abs(e2[0].range_m / 6000.0 - 1.0) > 0.25, e2[0]


# ------------------------------------------------------------------ ranges measured as a depression

_H, _R = 20.0, 6_371_000.0 / (1.0 - 0.13)


def test_depression_and_its_slope_are_the_earth_models():
    import jax
    from seaeye_calib.estimate.tracking import depression_rad
    from seaeye_calib.geometry import earth
    s = np.array([150.0, 1000.0, 5000.0, 12000.0, 17000.0])
    d, slope = depression_rad(s, _H, _R)
    np.testing.assert_allclose(d, np.asarray(earth.depression_of_range(s, _H, _R)), rtol=1e-12)
    grad = jax.vmap(jax.grad(lambda x: earth.depression_of_range(x, _H, _R)))(s)
    np.testing.assert_allclose(slope, np.asarray(grad), rtol=1e-9, atol=1e-16)
    s_h = float(earth.horizon_distance_m(_H, _R))
    assert abs(depression_rad(s_h, _H, _R)[1]) < 1e-14   # no range information at the horizon


def test_extended_update_is_the_kalman_equations_with_a_slope():
    from seaeye_calib.estimate.tracking import _update
    x, P3 = (1.0, 0.5), (0.2, 0.05, 0.1)
    Pm = np.array([[0.2, 0.05], [0.05, 0.1]])
    H, r, z, zp = -0.3, 0.02, 0.7, 0.4
    xu, Pu = _update(x, P3, z, r, H, zp)
    Hm = np.array([[H, 0.0]])
    K = Pm @ Hm.T / (Hm @ Pm @ Hm.T + r)
    np.testing.assert_allclose(xu, np.array(x) + K[:, 0] * (z - zp), rtol=1e-14)
    P_ref = (np.eye(2) - K @ Hm) @ Pm
    np.testing.assert_allclose(Pu, [P_ref[0, 0], P_ref[0, 1], P_ref[1, 1]], rtol=1e-12)


def test_far_tracks_are_not_pulled_near_by_the_range_sigma_asymmetry():
    """A vessel at 7 km seen from 20 m, f = 1400 px (1.4 px below the horizon), waterline rows with
    0.4 px noise: a row too
    high (towards the horizon) gives a range much too far with a large σ, a row too low a range a
    little too near with a small one. Weighted by those σ a log-range track leans near; measured
    as the ray's depression (the pixel's own, symmetric error) it does not."""
    from seaeye_calib.estimate.tracking import depression_rad
    from seaeye_calib.geometry import earth
    rng = np.random.default_rng(11)
    f_px, sig_v = 1400.0, 0.4
    n_runs, n_frames = 200, 30
    t = 2.0 * np.arange(n_frames)
    s_true = 7000.0 - 3.0 * t
    err = {"log-range": [], "depression": []}
    for run in range(n_runs):
        dv = sig_v * rng.standard_normal(n_frames)
        d_true, _ = depression_rad(s_true, _H, _R)
        s_meas = np.asarray(earth.range_of_depression(d_true + dv / f_px, _H, _R))
        _, slope = depression_rad(s_meas, _H, _R)
        sig_s = sig_v / f_px / np.abs(slope)   # the linearised range σ at the measured range
        for name, tr in (("log-range", Tracker()), ("depression", Tracker(height_m=_H, r_eff_m=_R))):
            last = None
            for k in range(n_frames):   # (a row at or above the horizon has no range: not tracked)
                est = tr.update(t[k], [s_meas[k]], [sig_s[k]], [3.0], [0.05])
                last = (est[0], k) if est[0] is not None else last
            err[name].append(last[0].range_m / s_true[last[1]] - 1.0)
            assert last[0].track == 1
    bias = {k: float(np.median(v)) for k, v in err.items()}
    spread = {k: float(np.median(np.abs(v))) for k, v in err.items()}
    print(f"\nafter 30 frames at 7 km: median error {bias}, median |error| {spread}")
    assert bias["log-range"] < -0.012                     # the asymmetry's pull (≈ −2 % here)
    assert abs(bias["depression"]) < 0.01                 # (the median's standard error ≈ 0.2 %)
    assert spread["depression"] < spread["log-range"]


def test_iterated_update_reaches_the_posterior_mode():
    """A track at 12 km (σ 30 %) meets a range of 6 km (σ 25 %): far apart on the depression's
    curve, where one linearised update at the prediction lands 14 % off the posterior's mode.
    The iterated update is Gauss–Newton on (ℓ − ℓ_pred)² / P + (δ − δ(ℓ))² / R: it reaches the
    mode to < 1 %."""
    from scipy.optimize import minimize_scalar

    from seaeye_calib.estimate.tracking import _predict, depression_rad
    tr = Tracker(height_m=_H, r_eff_m=_R)
    tr.update(0.0, [12000.0], [3600.0], [2.0], [0.05])
    Lp, Pp = _predict(tuple(tr.L[0]), tuple(tr.PL[0]), 2.0, (tr.settings.accel_mps2 / 12000.0) ** 2)
    s2, sig2 = 6000.0, 1500.0
    z, slope = depression_rad(s2, _H, _R)
    r = (sig2 * slope) ** 2
    est = tr.update(2.0, [s2], [sig2], [2.0], [0.05])[0]
    assert est.track == 1 and est.updates == 2

    def cost(ell):
        return (ell - Lp[0]) ** 2 / Pp[0] + (z - depression_rad(np.exp(ell), _H, _R)[0]) ** 2 / r
    mode = float(np.exp(minimize_scalar(cost, bounds=(np.log(3000.0), np.log(16000.0)), method="bounded",
                                        options={"xatol": 1e-10}).x))
    g0, h0 = depression_rad(np.exp(Lp[0]), _H, _R)
    h0 = h0 * np.exp(Lp[0])
    once = float(np.exp(Lp[0] + Pp[0] * h0 / (h0 * h0 * Pp[0] + r) * (z - g0)))
    assert abs(est.range_m / mode - 1.0) < 0.01, (est.range_m, mode)
    assert abs(once / mode - 1.0) > 0.05, (once, mode)   # why it iterates


def test_a_range_beyond_the_horizon_is_not_tracked_as_a_depression():
    """δ(s) turns back beyond the horizon (17 km at 20 m): a 25 km range would read as a nearer one
    on the visible side. The runner never gives one (no ray below the dip meets the sea there);
    the tracker leaves it out."""
    tr = Tracker(height_m=_H, r_eff_m=_R)
    for k in range(5):
        est = tr.update(2.0 * k, [12000.0], [600.0], [2.0], [0.05])
    est = tr.update(10.0, [12000.0, 25700.0], [600.0, 3000.0], [2.0, 2.1], [0.05, 0.05])
    assert est[1] is None and est[0].updates == 6
    assert est[0].range_m == pytest.approx(12000.0, rel=0.02)


def test_the_runner_tracks_with_its_camera(thesis_camera):
    from seaeye_calib.camera_file import CameraFile
    from seaeye_calib.estimate.runner import Runner
    r = Runner(CameraFile(thesis_camera), lambda img, scene: [])
    assert r.tracker.height_m == pytest.approx(float(thesis_camera.height_m))
    assert r.tracker.r_eff_m == pytest.approx(float(thesis_camera.r_eff_m))


# ------------------------------------------------------------------ the per-track float forms

def test_depression_of_one_range_is_the_array_form():
    """The tracker calls ``depression_rad`` per track on a float (math): the numbers of its numpy
    form (which the tests of the formula against geometry.earth use) to an ulp."""
    from seaeye_calib.estimate.tracking import depression_rad
    s = np.random.default_rng(4).uniform(100.0, 15000.0, 50)   # (short of the horizon, where the slope is a cancellation)
    d, slope = depression_rad(s, _H, _R)
    one = np.array([depression_rad(float(v), _H, _R) for v in s])
    np.testing.assert_allclose(one[:, 0], d, rtol=1e-15)
    np.testing.assert_allclose(one[:, 1], slope, rtol=1e-13)


def test_gate_without_rival_candidates_is_the_solvers_assignment():
    """Where no track and no detection has two candidates within the gate the tracker pairs them
    without the solver: the same pairs as nav.assignment.gated_pairs, rivals or not."""
    from seaeye_calib.estimate.tracking import _gated_pairs
    from seaeye_calib.nav.assignment import gated_pairs
    rng = np.random.default_rng(8)
    fast = 0
    for trial in range(300):
        n_tr, n_det = rng.integers(1, 12, 2)
        d2 = rng.uniform(0.0, 40.0, (n_tr, n_det)) * rng.uniform(0.2, 5.0)
        d2[rng.random(d2.shape) < 0.05] = np.nan
        within = d2 <= 16.0
        fast += bool((within.sum(0) <= 1).all() and (within.sum(1) <= 1).all())
        assert sorted(_gated_pairs(d2, 16.0)) == sorted(gated_pairs(d2, 16.0)), trial
    assert 30 < fast < 270   # both branches taken
