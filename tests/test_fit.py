"""The commissioning fit on synthetic scenes with known truth: accuracy, honest σ, robustness, refusals."""

from __future__ import annotations

import numpy as np
import pytest

from seaeye_calib.errors import RefusedError
from seaeye_calib.fit import Settings, fit_camera
from seaeye_calib.fit.synthetic import make_scene
from seaeye_calib.geometry import lens
from seaeye_calib.geometry.parameters import get_params

NAMES = ("f", "cx", "cy", "k1", "k2", "height", "pitch", "roll", "yaw")
HONEST = Settings(detection_sigma_px=0.3)


def look_error_px(fit_cam, true_cam, n=3000):
    """Where each pixel looks: max over the sea part of the image of |project_true(ray_fit(q)) − q| (px).

    Lens and mount together — cx trades with yaw and cy with pitch (DESIGN §5), so the lens alone
    is not what the data determine; the direction each pixel sees is.
    """
    from seaeye_calib.geometry import R_level_cam
    from seaeye_calib.geometry import pixel_to_range_bearing
    w, h = true_cam.imagersize
    rng = np.random.default_rng(9)
    q = np.c_[rng.uniform(0, w - 1, n), rng.uniform(0, h - 1, n)]
    q = q[np.isfinite(np.asarray(pixel_to_range_bearing(true_cam, q)[0]))]  # the sea, where ranges are made
    v_level = np.asarray(lens.unproject(q, fit_cam.lensmodel, fit_cam.intrinsics)) @ np.asarray(R_level_cam(fit_cam)).T
    v_true_cam = v_level @ np.asarray(R_level_cam(true_cam))
    q2 = np.asarray(lens.project(v_true_cam, true_cam.lensmodel, true_cam.intrinsics))
    return float(np.nanmax(np.linalg.norm(q2 - q, axis=1))), float(np.nanmedian(np.linalg.norm(q2 - q, axis=1)))


@pytest.fixture(scope="module")
def clean_fit():
    scene = make_scene(frames=30, ais_points=150, seed=1)
    return scene, fit_camera(scene.init, scene.obs, NAMES, settings=HONEST)


def test_recovers_the_truth_within_its_sigma(clean_fit):
    scene, r = clean_fit
    truth = np.asarray(get_params(scene.truth, NAMES))
    got = np.asarray(get_params(r.camera, NAMES))
    z = (got - truth) / np.sqrt(np.diag(r.covariance))
    print("z-scores:", dict(zip(NAMES, np.round(z, 2))))
    assert np.all(np.abs(z) < 4.0)
    assert abs(got[NAMES.index("height")] - 30.0) < 0.5
    # the per-frame ship attitude is found too (horizon: a small fraction of a pixel)
    assert np.degrees(np.max(np.abs(r.attitude_rad - scene.attitude_rad))) < 0.05
    assert r.stats["residual_scale"] < 1.3


def test_where_each_pixel_looks_is_reproduced(clean_fit):
    scene, r = clean_fit
    worst, median = look_error_px(r.camera, scene.truth)
    print(f"where-each-pixel-looks error: max {worst:.3f} px, median {median:.3f} px")
    assert median < 0.5 and worst < 1.5  # 30 frames, 150 points; the slow acceptance runs 100 frames


def test_covariance_is_symmetric_positive_definite(clean_fit):
    _, r = clean_fit
    np.testing.assert_allclose(r.covariance, r.covariance.T, rtol=1e-9, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(r.covariance) > 0)


def test_wrong_vessels_are_rejected_and_do_not_drag_the_fit(clean_fit):
    scene = make_scene(frames=30, ais_points=150, seed=1, wrong_fraction=0.1)
    r = fit_camera(scene.init, scene.obs, NAMES, settings=HONEST)
    _, clean = clean_fit
    got, ref = np.asarray(get_params(r.camera, NAMES)), np.asarray(get_params(clean.camera, NAMES))
    sig = np.sqrt(np.diag(clean.covariance))
    assert np.all(np.abs(got - ref) < 3 * sig)
    # most wrong matches are flagged, and few right ones
    flagged = r.ais_outlier
    assert flagged[scene.wrong].mean() > 0.7
    assert flagged[~scene.wrong].mean() < 0.03


def test_no_observations_is_refused():
    scene = make_scene(frames=3, ais_points=3, seed=2)
    empty = scene.obs.select_ais(np.zeros(3, bool))
    empty.h_frame, empty.h_q, empty.h_sigma_px = np.zeros(0, int), np.zeros((0, 2)), np.zeros(0)
    with pytest.raises(RefusedError, match="no observations"):
        fit_camera(scene.init, empty, NAMES)


def test_all_points_on_one_row_without_horizon_is_refused():
    scene = make_scene(frames=5, ais_points=30, seed=3, with_horizon=False)
    obs = scene.obs
    obs.a_q[:, 1] = 300.0 + 0.5 * np.random.default_rng(0).random(len(obs.a_q))
    with pytest.raises(RefusedError, match="one image row"):
        fit_camera(scene.init, obs, NAMES)


def test_too_few_points_for_the_free_parameters_is_refused():
    scene = make_scene(frames=2, ais_points=3, seed=4, with_horizon=False)
    with pytest.raises(RefusedError, match="too few observations"):
        fit_camera(scene.init, scene.obs, NAMES)


def test_degenerate_parameters_are_refused():
    """fx and fy and height from AIS points at one range only: refused with the trading parameters named."""
    scene = make_scene(frames=4, ais_points=40, seed=5, with_horizon=False)
    obs = scene.obs
    obs.a_range_m[:] = 2000.0
    with pytest.raises(RefusedError, match="degenerate|one image row|cannot"):
        fit_camera(scene.init, obs, ("fx", "fy", "cy", "height", "pitch"))


def test_ais_from_too_few_vessels_is_refused():
    """Lens and height from one vessel seen from one place: refused, with what to do instead."""
    scene = make_scene(frames=6, ais_points=40, seed=2)
    obs = scene.obs
    obs.a_mmsi[:] = 123456789
    with pytest.raises(RefusedError, match="only 1 vessel"):
        fit_camera(scene.init, obs, ("f", "k1", "height", "pitch", "roll", "yaw"))
    # the attitude alone is still a well-posed question (from a camera whose lens is right)
    res = fit_camera(scene.truth, obs, ("pitch", "roll", "yaw"))
    assert np.isfinite(res.covariance).all()


def test_structured_jacobian_equals_plain_forward_mode():
    """The custom JVP (globals + own-frame attitude + own-vessel offsets) against jacfwd of the same
    residuals without it, at a random point, with repeated vessels and single-report ones."""
    import jax
    import jax.numpy as jnp
    from seaeye_calib.fit.problem import _obs_parts, _other_parts, make_problem, residuals
    scene = make_scene(frames=12, ais_points=80, seed=4)
    obs = scene.obs.thin_horizon(8)
    obs.a_mmsi[:] = obs.a_mmsi % 7
    obs.a_mmsi[:2] = [900000001, 900000002]  # vessels too small for an offset
    pr = make_problem(scene.init, ("f", "cx", "k1", "height", "pitch", "roll", "yaw"), obs)
    assert pr.n_vessels == 7
    x = jnp.asarray(np.random.default_rng(1).normal(0, 0.3, pr.n_unknowns))
    plain = lambda xx: jnp.concatenate([_obs_parts(xx, pr), _other_parts(xx, pr)])
    J = np.asarray(jax.jacfwd(residuals)(x, pr))
    J0 = np.asarray(jax.jacfwd(plain)(x))
    np.testing.assert_allclose(J, J0, rtol=0, atol=1e-12 * np.abs(J0).max())
    np.testing.assert_array_equal(np.asarray(residuals(x, pr)), np.asarray(plain(x)))


def test_horizon_detector_bias_is_fitted_not_paid_for_with_the_height():
    """A horizon detected 0.25 px below the geometric one (as in haze): fitted as the bias, the
    height and pitch stay within their σ of the truth; held at zero, the bias moves the height."""
    scene = make_scene(frames=30, ais_points=150, seed=1)
    obs = scene.obs
    obs.h_q[:, 1] += 0.25
    names = NAMES
    r = fit_camera(scene.init, obs, names, settings=Settings(detection_sigma_px=0.3, horizon_bias_sigma_px=1.0))
    sig = r.sigma()
    b, sb = r.stats["horizon_bias_px"], r.stats["horizon_bias_sigma_px"]
    dh = float(r.camera.height_m - scene.truth.height_m)
    print(f"bias {b:+.3f} ± {sb:.3f} px, height error {dh:+.3f} ± {sig['height']:.3f} m")
    assert abs(b - 0.25) < 3 * sb and sb < 0.1
    assert abs(dh) < 3 * sig["height"]
    assert abs(np.degrees(float(r.camera.pitch_rad - scene.truth.pitch_rad))) < 3 * sig["pitch"]
    r0 = fit_camera(scene.init, obs, names, settings=Settings(detection_sigma_px=0.3, horizon_bias_sigma_px=0.0))
    assert "horizon_bias_px" not in r0.stats
    assert abs(float(r0.camera.height_m - scene.truth.height_m)) > 2 * abs(dh)


def test_ais_points_beyond_the_horizon_keep_the_cost_continuous_in_height():
    """A far AIS point past the horizon distance of a lower camera is seen at the horizon: its
    residual stays finite and the cost changes smoothly as the height crosses that distance."""
    import jax.numpy as jnp
    from seaeye_calib.fit.problem import INVALID_RESIDUAL, make_problem, residual_parts
    from seaeye_calib.geometry import horizon_distance_m
    scene = make_scene(frames=6, ais_points=30, seed=2)
    obs = scene.obs
    d_h = float(horizon_distance_m(scene.truth))
    obs.a_range_m[0] = 1.001 * d_h   # beyond the horizon by 0.1 %
    pr = make_problem(scene.truth, ("height",), obs, settings=Settings(vessel_offset_sigma_m=0.0))
    costs = []
    for dh_m in np.linspace(-0.3, 0.3, 13):
        x = np.zeros(pr.n_unknowns)
        x[0] = dh_m / float(pr.scales[0])
        ais = np.asarray(residual_parts(jnp.asarray(x), pr, robust=False)["ais"])
        assert np.all(np.abs(ais) < INVALID_RESIDUAL)
        costs.append(float(ais @ ais))
    steps = np.abs(np.diff(costs))
    assert steps.max() < 5 * np.median(steps) + 1e-9


def test_intrinsics_prior_pins_pitch_and_yaw():
    """cy trades with pitch and cx with yaw (DESIGN §5): with the lens free the mount angles are
    known to a few tenths of a degree; a chessboard prior on the intrinsics (σ 0.3 px, as
    ``--prior-intrinsics`` gives) pins them (here σ(pitch) 0.26° → 0.04°; on a simulated thesis-sd
    recording, 100 frames: pitch −0.002°, yaw +0.010°)."""
    scene = make_scene(frames=30, ais_points=150, seed=1)
    truth = np.asarray(get_params(scene.truth, NAMES))
    lens_names = ("f", "cx", "cy", "k1", "k2")
    sig = {"f": 0.3, "cx": 0.3, "cy": 0.3, "k1": 0.005, "k2": 0.005}
    rng = np.random.default_rng(5)
    priors = {n: (float(truth[NAMES.index(n)]) + rng.normal(0, sig[n]), sig[n]) for n in lens_names}
    free = fit_camera(scene.init, scene.obs, NAMES, settings=HONEST)
    held = fit_camera(scene.init, scene.obs, NAMES, priors=priors, settings=HONEST)
    err = lambda r, n: abs(float(np.asarray(get_params(r.camera, (n,)))[0]) - truth[NAMES.index(n)])
    print({n: (round(err(free, n), 4), round(free.sigma()[n], 4), round(err(held, n), 4), round(held.sigma()[n], 4))
           for n in ("pitch", "yaw", "height")})
    assert held.sigma()["pitch"] < 0.3 * free.sigma()["pitch"]
    assert held.sigma()["yaw"] < 0.5 * free.sigma()["yaw"]
    for n in ("pitch", "yaw", "height"):
        assert err(held, n) < 3 * held.sigma()[n]


def _small_problem(pad=False, **kw):
    """A small problem with every kind of unknown: globals, frames, vessel offsets (repeated
    vessels and single-report ones), the horizon bias."""
    from seaeye_calib.fit.problem import make_problem
    scene = make_scene(frames=11, ais_points=75, seed=4)
    obs = scene.obs.thin_horizon(8)
    obs.a_mmsi[:] = obs.a_mmsi % 7
    obs.a_mmsi[:2] = [900000001, 900000002]  # vessels too small for an offset
    settings = Settings(horizon_bias_sigma_px=1.0, horizon_bias_min_ais=10)
    pr = make_problem(scene.init, ("f", "cx", "k1", "height", "pitch", "roll", "yaw"), obs, settings=settings,
                      priors={"height": (30.0, 1.0)}, pad=pad, **kw)
    return scene, obs, pr


def test_structured_normal_equations_equal_the_dense_jacobian_products():
    """JᵀJ and Jᵀr built from the compressed Jacobian's blocks against the dense jacfwd J of the
    same residuals (no custom JVP), at a random point, on a padded problem (padding rows and
    unknowns included); and the prior/gauge part is linear, as the solver assumes when it computes
    its normal matrix once per solve."""
    import jax
    import jax.numpy as jnp
    from seaeye_calib.fit.problem import _obs_parts, _other_parts, normal_equations, other_normal_equations
    _, _, pr = _small_problem(pad=True)
    assert pr.n_vessels == 8 and pr.n_frames == 12 and pr.n_bias == 1
    x = jnp.asarray(np.random.default_rng(1).normal(0, 0.3, pr.n_unknowns))
    plain = lambda xx: jnp.concatenate([_obs_parts(xx, pr), _other_parts(xx, pr)])
    J0, r0 = np.asarray(jax.jacfwd(plain)(x)), np.asarray(plain(x))
    other = other_normal_equations(pr)
    r, H, g = (np.asarray(a) for a in normal_equations(x, pr, other))
    np.testing.assert_allclose(r, r0, rtol=1e-12, atol=0)   # (two XLA programs: rounding may differ)
    np.testing.assert_allclose(H, J0.T @ J0, rtol=0, atol=1e-10 * np.abs(J0.T @ J0).max())
    np.testing.assert_allclose(g, J0.T @ r0, rtol=0, atol=1e-10 * np.abs(J0.T @ r0).max())
    J_other = np.asarray(jax.jacfwd(_other_parts)(x, pr))
    np.testing.assert_allclose(np.asarray(other[0]), J_other, rtol=0, atol=1e-12 * np.abs(J_other).max())


def test_lm_follows_optimistix_levenberg_marquardt():
    """The written-out LM against optimistix's LevenbergMarquardt from the same start (the solver's
    reference, kept in solve.py): the same stop, step counts within 3, the same minimum."""
    import jax.numpy as jnp
    from seaeye_calib.fit.problem import make_problem, residuals
    from seaeye_calib.fit.solve import _lm_solve_jit, _lm_solve_optx_jit, _result_text
    scene = make_scene(frames=8, ais_points=40, seed=3, horizon_columns=8)
    scene.obs.a_mmsi[:] = scene.obs.a_mmsi % 5
    pr = make_problem(scene.init, NAMES, scene.obs, settings=HONEST, cauchy_c=30.0)
    x0 = jnp.zeros(pr.n_unknowns)
    xa, ra, na = _lm_solve_jit(pr, x0, 200)
    xb, rb, nb = _lm_solve_optx_jit(pr, x0, 200)
    assert _result_text(ra) == _result_text(rb) == "converged"
    assert abs(int(na) - int(nb)) <= 3   # the same steps; the endgame is rounding (see _lm_solve)
    # (both stop on the Cauchy test at rtol = atol = 1e-7: their last steps may differ by rounding)
    np.testing.assert_allclose(np.asarray(xa), np.asarray(xb), rtol=1e-8, atol=1e-8)
    ca, cb = (float(residuals(x, pr) @ residuals(x, pr)) for x in (xa, xb))
    assert abs(ca - cb) < 1e-10 * cb


def test_padding_and_held_unknowns_do_not_change_the_solve():
    """Padded observations, frames and vessels (weight 0, held) and held names give the solve of
    the problem without them: same minimum, and the held unknowns do not move."""
    import jax.numpy as jnp
    from seaeye_calib.fit.problem import make_problem
    from seaeye_calib.fit.solve import _lm_solve_jit
    scene, obs, pr = _small_problem(pad=False)
    _, _, pp = _small_problem(pad=True)
    assert pp.n_frames > pr.n_frames and pp.n_vessels > pr.n_vessels and pp.a_q.shape[0] > pr.a_q.shape[0]
    x, _, _ = _lm_solve_jit(pr, jnp.zeros(pr.n_unknowns), 200)
    xp, _, _ = _lm_solve_jit(pp, jnp.zeros(pp.n_unknowns), 200)
    G, F, V = pr.n_globals, pr.n_frames, pr.n_vessels
    xp = np.asarray(xp)
    assert np.all(xp[G + 2 * F:G + 2 * pp.n_frames] == 0) and np.all(xp[G + 2 * pp.n_frames + 2 * V:-1] == 0)
    got = np.r_[xp[:G + 2 * F], xp[G + 2 * pp.n_frames:G + 2 * pp.n_frames + 2 * V], xp[-1:]]
    np.testing.assert_allclose(got, np.asarray(x), rtol=0, atol=1e-7)
    # holding k1 and the offsets: they stay at their start values
    names = pr.names
    ph = make_problem(scene.init, names, obs, settings=Settings(horizon_bias_sigma_px=1.0, horizon_bias_min_ais=10),
                      fit=tuple(n for n in names if n != "k1"), fit_offsets=False, pad=True)
    x0 = np.zeros(ph.n_unknowns)
    x0[names.index("k1")] = 0.5
    xh, _, _ = _lm_solve_jit(ph, jnp.asarray(x0), 200)
    xh = np.asarray(xh)
    assert xh[names.index("k1")] == 0.5 and np.all(xh[G + 2 * ph.n_frames:] == 0)
