"""Lens models against mrcal (the reference implementation), round trips, gradients, valid region."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mrcal
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import LENSES, field_pixels
from seaeye_calib.geometry import lens


def _directions_spanning_field(lensmodel, intrinsics, imagersize, n=2000, seed=1):
    """Directions whose pixels cover the image: mrcal's own unprojection of random pixels."""
    q = field_pixels(imagersize, n, seed)
    v = mrcal.unproject(q, lensmodel, intrinsics, normalize=True)
    return v[np.all(np.isfinite(v), axis=-1)]


@pytest.mark.parametrize("lensmodel", list(LENSES))
def test_project_equals_mrcal(lensmodel):
    intrinsics, size = LENSES[lensmodel]
    v = _directions_spanning_field(lensmodel, intrinsics, size)
    assert len(v) > 1000
    q_ref = mrcal.project(v, lensmodel, intrinsics)
    q = np.asarray(lens.project(jnp.asarray(v), lensmodel, jnp.asarray(intrinsics)))
    assert np.max(np.abs(q - q_ref)) <= 1e-9


@pytest.mark.parametrize("lensmodel", list(LENSES))
def test_unproject_round_trip_and_agrees_with_mrcal(lensmodel):
    intrinsics, size = LENSES[lensmodel]
    q = field_pixels(size, 5000, seed=2)
    v = np.asarray(lens.unproject(jnp.asarray(q), lensmodel, jnp.asarray(intrinsics)))
    ok = np.all(np.isfinite(v), axis=-1)
    assert ok.mean() > 0.999, "these lenses are invertible over their whole image"
    q2 = mrcal.project(v[ok], lensmodel, intrinsics)
    assert np.max(np.abs(q2 - q[ok])) <= 1e-9
    # the same ray as mrcal's unproject (compare unit vectors)
    vm = mrcal.unproject(q[ok], lensmodel, intrinsics, normalize=True)
    vn = v[ok] / np.linalg.norm(v[ok], axis=-1, keepdims=True)
    assert np.max(np.abs(vm - vn)) < 1e-8


@settings(max_examples=40, deadline=None)
@given(k1=st.floats(-0.45, 0.3), k2=st.floats(-0.05, 0.1), p1=st.floats(-2e-3, 2e-3),
       p2=st.floats(-2e-3, 2e-3), seed=st.integers(0, 10_000))
def test_round_trip_property(k1, k2, p1, p2, seed):
    """For any lens: every pixel gets either the exact ray or NaN, never a wrong ray."""
    intrinsics = jnp.array([500.0, 500.0, 352.0, 288.0, k1, k2, p1, p2])
    q = field_pixels((704, 576), 400, seed)
    v = np.asarray(lens.unproject(jnp.asarray(q), "LENSMODEL_OPENCV4", intrinsics))
    ok = np.all(np.isfinite(v), axis=-1)
    q2 = mrcal.project(v[ok], "LENSMODEL_OPENCV4", np.asarray(intrinsics))
    assert np.all(np.abs(q2 - q[ok]) <= 1e-9)
    # a returned ray lies inside the invertible region
    r = np.hypot(v[ok, 0], v[ok, 1])
    assert np.all(r < float(lens.fold_radius("LENSMODEL_OPENCV4", intrinsics)))


def test_beyond_fold_is_nan():
    """Strong barrel distortion folds the lens map: pixels past the fold get NaN, never a ray."""
    intrinsics = jnp.array([500.0, 500.0, 352.0, 288.0, -0.45, 0.0, 0.0, 0.0])
    r_fold = float(lens.fold_radius("LENSMODEL_OPENCV4", intrinsics))
    assert r_fold == pytest.approx(np.sqrt(1 / (3 * 0.45)), rel=1e-3)  # d/dr (r + k1 r³) = 0
    rd_max = r_fold * (1 - 0.45 * r_fold ** 2)
    u_in, u_out = 352.0 + 500 * 0.98 * rd_max, 352.0 + 500 * 1.02 * rd_max
    v = np.asarray(lens.unproject(jnp.array([[u_in, 288.0], [u_out, 288.0]]), "LENSMODEL_OPENCV4", intrinsics))
    assert np.all(np.isfinite(v[0])) and np.all(np.isnan(v[1]))
    # and a direction past the fold does not project (mrcal would return the folded pixel)
    q = np.asarray(lens.project(jnp.array([[1.1 * r_fold, 0.0, 1.0], [0.0, 0.0, -1.0]]), "LENSMODEL_OPENCV4",
                                intrinsics))
    assert np.all(np.isnan(q))


@pytest.mark.parametrize("lensmodel", ["LENSMODEL_OPENCV5", "LENSMODEL_OPENCV8"])
def test_gradients_match_finite_differences(lensmodel):
    intrinsics, size = LENSES[lensmodel]
    intrinsics = jnp.asarray(intrinsics)
    q0 = jnp.asarray(field_pixels(size, 1, seed=5, margin=50)[0])
    v0 = lens.unproject(q0, lensmodel, intrinsics)

    def fd(f, x, eps):
        cols = []
        for i in range(x.shape[0]):
            e = jnp.zeros_like(x).at[i].set(eps[i])
            cols.append((f(x + e) - f(x - e)) / (2 * eps[i]))
        return jnp.stack(cols, axis=-1)

    eps_i = jnp.maximum(jnp.abs(intrinsics) * 1e-6, 1e-7)
    for f, x, eps in [
        (lambda i: lens.project(v0, lensmodel, i), intrinsics, eps_i),
        (lambda vv: lens.project(vv, lensmodel, intrinsics), v0, jnp.full(3, 1e-6)),
        (lambda i: lens.unproject(q0, lensmodel, i)[:2], intrinsics, eps_i),
        (lambda qq: lens.unproject(qq, lensmodel, intrinsics)[:2], q0, jnp.full(2, 1e-3)),
    ]:
        J = np.asarray(jax.jacfwd(f)(x))
        Jr = np.asarray(jax.jacrev(f)(x))
        Jfd = np.asarray(fd(f, x, eps))
        scale = np.maximum(np.abs(Jfd), 1e-6 * np.abs(Jfd).max())
        assert np.max(np.abs(J - Jfd) / scale) < 2e-4
        np.testing.assert_allclose(J, Jr, rtol=1e-10, atol=1e-14)


def test_broadcasting_shapes():
    intrinsics, _ = LENSES["LENSMODEL_OPENCV4"]
    q = jnp.zeros((3, 4, 2)) + jnp.array([300.0, 200.0])
    assert lens.unproject(q, "LENSMODEL_OPENCV4", jnp.asarray(intrinsics)).shape == (3, 4, 3)
    assert lens.project(jnp.ones((5, 1, 3)), "LENSMODEL_OPENCV4", jnp.asarray(intrinsics)).shape == (5, 1, 2)


def test_unknown_lens_model_is_refused():
    with pytest.raises(ValueError, match="unknown lens model"):
        lens.project(jnp.ones(3), "LENSMODEL_CAHVOR", jnp.ones(4))
    with pytest.raises(ValueError, match="takes 9 intrinsics"):
        lens.project(jnp.ones(3), "LENSMODEL_OPENCV5", jnp.ones(8))
