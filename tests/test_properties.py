"""Property-based tests of the Python API (hypothesis): ParticleSet.from_numpy and NeighborList
against brute force for random shapes, float32/float64, and degenerate point sets (duplicates,
collinear, a single point, none); and arbitrary input either builds a finite set or raises the
library's InvalidInputError, nothing else (issue 21). Few examples, small N, derandomized (the
same examples on every run), no deadline (the first example compiles kernels)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from pntwrks_warp.errors import InvalidInputError
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.particles import Domain, ParticleSet

SETTINGS = settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
KINDS = ("random", "duplicates", "collinear", "lattice", "single", "empty")


@st.composite
def point_sets(draw):
    """(points (N, dim) float64, dim, kind): N <= 60 in [0, 1)^dim, or degenerate."""
    dim = draw(st.sampled_from([2, 3]))
    kind = draw(st.sampled_from(KINDS))
    n = draw(st.integers(2, 60))
    unit = st.floats(0.0, 1.0, allow_nan=False, width=32, exclude_max=True)
    if kind == "empty":
        return np.zeros((0, dim)), dim, kind
    if kind == "single":
        return np.array([[draw(unit) for _ in range(dim)]]), dim, kind
    pts = draw(hnp.arrays(np.float64, (n, dim), elements=unit))
    if kind == "duplicates":  # every point several times
        pts = pts[draw(hnp.arrays(np.int64, n, elements=st.integers(0, max(0, n // 4))))]
    elif kind == "collinear":  # on the segment between two of the points
        pts = pts[0] + np.outer(pts[:, 0], pts[1] - pts[0])
    elif kind == "lattice":  # exact ties at the spacing
        k = max(2, int(round(n ** (1.0 / dim))))
        pts = np.stack(np.meshgrid(*[np.arange(k) / k] * dim, indexing="ij"), -1).reshape(-1, dim)
    return pts, dim, kind


def _brute(x, r, period=None, include_self=False):
    """Rows (sets) of the pairs within r, minimum image on axes with period > 0."""
    d = x[:, None, :] - x[None, :, :]
    if period is not None:
        for a, p in enumerate(period):
            if p > 0:
                d[..., a] -= p * np.round(d[..., a] / p)
    dist = np.sqrt((d * d).sum(-1))
    near = dist <= r
    if not include_self:
        np.fill_diagonal(near, False)
    return dist, near


def _check_rows(nl, x, r, period=None, include_self=False, rtol=1e-5):
    """Every pair within r (1 - rtol) is listed, none past r (1 + rtol) (float32 rounding at the
    edge), no row lists a neighbour twice, rows in the caller's order."""
    off, idx = nl.to_numpy(original=True)
    n = len(x)
    assert off.shape == (n + 1,) and off[0] == 0 and off[-1] == idx.size == nl.nnz
    dist, _ = _brute(x, r, period, include_self)
    for i in range(n):
        row = idx[off[i] : off[i + 1]]
        assert len(set(row.tolist())) == row.size, f"row {i} lists a neighbour twice"
        must = set(np.flatnonzero(dist[i] <= r * (1 - rtol)).tolist()) - ({i} if not include_self else set())
        may = set(np.flatnonzero(dist[i] <= r * (1 + rtol)).tolist())
        got = set(row.tolist())
        assert must <= got <= may | ({i} if include_self else set()), (i, sorted(must - got), sorted(got - may))
        assert include_self == (i in got)


@SETTINGS
@given(data=point_sets(), dtype=st.sampled_from(["float32", "float64"]),
       rfrac=st.floats(0.05, 0.6), method=st.sampled_from(["one_pass", "two_pass"]),
       grid=st.sampled_from(["hash", "cells"]), include_self=st.booleans(), reorder=st.booleans())
def test_neighbor_list_matches_brute_force(data, dtype, rfrac, method, grid, include_self, reorder):
    pts, dim, kind = data
    ps = ParticleSet.from_numpy(pts, domain=Domain((0.0,) * dim, (1.0,) * dim, (False,) * dim), device="cpu",
                                dtype=dtype)
    x = ps.positions().astype(np.float64)  # the points as the set stores them (float32 rounding)
    np.testing.assert_array_equal(x, pts.astype(np.float32 if dtype == "float32" else np.float64))
    nl = NeighborList(ps, rfrac, method=method, grid=grid, include_self=include_self, reorder=reorder)
    _check_rows(nl, x, rfrac, include_self=include_self)
    np.testing.assert_array_equal(ps.positions(), x)  # a reorder keeps the caller's view
    # queries at arbitrary points: every particle within the radius, in internal indices
    q = np.vstack([x[:3], np.full((1, dim), 0.5)]) if len(x) else np.full((1, dim), 0.5)
    qo, qi = (a.numpy() for a in nl.query(q))
    perm = ps.perm
    for k in range(len(q)):
        got = set(perm[qi[qo[k] : qo[k + 1]]].tolist())
        d = np.linalg.norm(x - q[k], axis=1) if len(x) else np.zeros(0)
        assert set(np.flatnonzero(d <= rfrac * (1 - 1e-5)).tolist()) <= got <= set(
            np.flatnonzero(d <= rfrac * (1 + 1e-5)).tolist()), kind


@SETTINGS
@given(data=point_sets(), dtype=st.sampled_from(["float32", "float64"]), rfrac=st.floats(0.05, 0.3),
       periodic=st.lists(st.booleans(), min_size=3, max_size=3))
def test_periodic_lists_use_the_minimum_image(data, dtype, rfrac, periodic):
    pts, dim, _ = data
    per = tuple(periodic[:dim])
    ps = ParticleSet.from_numpy(pts, domain=Domain((0.0,) * dim, (1.0,) * dim, per), device="cpu", dtype=dtype)
    x = ps.positions().astype(np.float64)
    nl = NeighborList(ps, rfrac)
    _check_rows(nl, x, rfrac, period=[1.0 if p else 0.0 for p in per])


@SETTINGS
@given(data=point_sets(), dtype=st.sampled_from(["float32", "float64"]), density=st.floats(0.1, 10.0))
def test_from_numpy_keeps_the_callers_data(data, dtype, density):
    pts, dim, _ = data
    n = len(pts)
    rng = np.random.default_rng(n)
    tags, phase, vol = rng.integers(0, 3, n), rng.integers(0, 5, n), rng.uniform(0.5, 2.0, n)
    ps = ParticleSet.from_numpy(pts, tags=tags, tag_names={"interior": 0, "a": 1, "b": 2}, phase=phase, volume=vol,
                                density=density, device="cpu", dtype=dtype)
    f = np.float32 if dtype == "float32" else np.float64
    assert ps.n == n and ps.dim == dim
    np.testing.assert_array_equal(ps.positions(), pts.astype(f))
    np.testing.assert_array_equal(ps.get("tags"), tags)
    np.testing.assert_array_equal(ps.get("phase"), phase)
    np.testing.assert_array_equal(ps.get("volume"), vol.astype(f))
    np.testing.assert_allclose(ps.get("mass"), density * vol, rtol=2e-7 if dtype == "float32" else 1e-15)
    if n:
        x = ps.x.numpy()
        assert x.shape == (n, 3) and np.all(x[:, dim:] == 0)  # 2D points carry z = 0


ANY_ARRAY = st.one_of(
    hnp.arrays(hnp.scalar_dtypes(), hnp.array_shapes(min_dims=0, max_dims=3, max_side=4)),
    st.lists(st.one_of(st.floats(), st.integers(), st.text(max_size=2), st.none(), st.booleans(),
                       st.lists(st.floats(), max_size=3)), max_size=6),
    st.none(), st.text(max_size=3), st.floats(), st.complex_numbers(),
)


@settings(max_examples=120, deadline=None, derandomize=True)
@given(points=ANY_ARRAY, volume=st.one_of(st.none(), ANY_ARRAY), dtype=st.sampled_from(["float32", "float64"]))
def test_any_input_builds_a_finite_set_or_raises_invalid_input(points, volume, dtype):
    try:
        ps = ParticleSet.from_numpy(points, volume=volume, device="cpu", dtype=dtype)
    except InvalidInputError:
        return
    x, v, m = ps.positions(), ps.get("volume"), ps.get("mass")
    assert x.ndim == 2 and x.shape[1] in (2, 3)
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(v)) and np.all(v > 0) and np.all(m > 0)
    # what was accepted is what was given, rounded to the set's dtype (no silent drop of an imaginary
    # part, no truncation); positions() returns float64, so round the input the same way first
    f = np.float32 if dtype == "float32" else np.float64
    np.testing.assert_array_equal(x, np.asarray(points).astype(f).astype(x.dtype))


@settings(max_examples=60, deadline=None, derandomize=True)
@given(radius=st.one_of(st.floats(), st.integers(-10, 10**20), st.text(max_size=3), st.none(), st.booleans()),
       skin=st.one_of(st.floats(0, 1), st.floats(), st.just("x")),
       dtype=st.sampled_from(["float32", "float64"]))
def test_any_radius_builds_correct_lists_or_raises_invalid_input(radius, skin, dtype):
    x = np.random.default_rng(0).random((40, 2))
    ps = ParticleSet.from_numpy(x, domain=Domain((0.0, 0.0), (1.0, 1.0), (False, False)), device="cpu", dtype=dtype)
    try:
        nl = NeighborList(ps, radius, skin=skin)
    except InvalidInputError:
        return
    _check_rows(nl, ps.positions().astype(np.float64), float(radius) + float(skin))


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_identical_points_are_all_neighbours(dtype):
    # the extreme duplicate set, one build each way: every point lists every other one
    ps = ParticleSet.from_numpy(np.full((300, 3), 0.25), device="cpu", dtype=dtype)
    for method in ("one_pass", "two_pass"):
        off, idx = NeighborList(ps, 0.1, method=method).to_numpy()
        assert np.all(np.diff(off) == 299) and all(
            set(idx[off[i] : off[i + 1]].tolist()) == set(range(300)) - {i} for i in range(0, 300, 37))
