"""What keeps the fit fast: one compiled solver for every stage of a fit and for datasets of similar
size (tracing and compiling an LM costs seconds in every new process; benchmarks/bench_calibrate.py
measures the times themselves)."""

from __future__ import annotations

from seaeye_calib.fit import Settings, fit_camera
from seaeye_calib.fit.problem import PAD_MINIMUM
from seaeye_calib.jaxconfig import padded_size
from seaeye_calib.fit.solve import _lm_solve_jit, default_free
from seaeye_calib.fit.synthetic import make_scene


def test_padded_sizes_are_few_and_close():
    sizes = {padded_size(n, 16) for n in range(1, 4097)}
    assert len(sizes) <= 4 * 12 + 2             # ≤ 4 per octave
    for n in (1, 17, 100, 200, 1000, 3200, 5000):
        assert n <= padded_size(n, 16) <= max(16, 1.25 * n)
    assert padded_size(0, 16) == 0


def test_one_compiled_solver_for_all_stages_and_similar_datasets():
    """All four stages of a fit (horizon attitude, core lens, all names, final robust scale) run
    the same compiled LM, and so does a second dataset whose counts fall in the same buckets."""
    a = make_scene(frames=22, ais_points=50, seed=7, horizon_columns=8)
    b = make_scene(frames=23, ais_points=52, seed=8, horizon_columns=8)
    for kind, n_a, n_b in (("frames", a.obs.n_frames, b.obs.n_frames),
                           ("horizon", len(a.obs.h_frame), len(b.obs.h_frame)),
                           ("ais", len(a.obs.a_frame), len(b.obs.a_frame))):
        assert n_a != n_b and padded_size(n_a, PAD_MINIMUM[kind]) == padded_size(n_b, PAD_MINIMUM[kind])
    names = default_free(a.init.lensmodel)
    assert "k3" in names   # so that the core stage holds a name
    settings = Settings(detection_sigma_px=0.3)
    n0 = _lm_solve_jit._cache_size()
    ra = fit_camera(a.init, a.obs, names, settings=settings)
    assert [s["stage"] for s in ra.steps][0] == "horizon attitude" and len(ra.steps) == 4
    rb = fit_camera(b.init, b.obs, names, settings=settings)
    assert _lm_solve_jit._cache_size() - n0 <= 1   # 0 when another test compiled this shape first
    for r in (ra, rb):
        assert r.residual_scale < 1.5 and all(s["result"] == "converged" for s in r.steps)
