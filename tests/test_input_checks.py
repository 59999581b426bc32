"""Bad arguments to the Python API end in one clear error naming the argument (InvalidInputError,
or a NeighborError for lists the machine cannot hold), never a bare ValueError/OverflowError from
NumPy or Python, a negative array shape, or silent acceptance (issue 21)."""

import warnings

import numpy as np
import pytest

from pntwrks_warp.errors import InvalidInputError, NeighborOverflowError, TooFewNeighborsError
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.particles import Domain, ParticleSet

P2 = np.random.default_rng(3).random((6, 2))

# (keyword arguments of from_numpy on top of points=P2, text the error must contain)
BAD_SETS = [
    (dict(points=[["a", "b"]] * 3), "points must hold real numbers"),
    (dict(points=P2 + 1j), "points must hold real numbers.*complex"),
    (dict(points=[[0.0, 1.0], [2.0]]), "points: not an array of real numbers"),
    (dict(points=np.ones((4, 2), bool)), "points must hold real numbers.*bool"),
    (dict(points=None), "points"),
    (dict(points=np.full((3, 2), np.nan)), r"points contains NaN or infinity at rows \[0, 1, 2\]"),
    (dict(points=P2 * 1e39), "points has values beyond the range of float32"),
    (dict(volume=np.nan), "volume contains NaN"),
    (dict(volume=-1.0), "volume must be > 0"),
    (dict(volume=0.0), "volume must be > 0"),
    (dict(volume=1e-50), "volume must be > 0 in float32"),  # underflows to 0
    (dict(volume="x"), "volume must hold real numbers"),
    (dict(mass=[np.nan] * 6), r"mass contains NaN or infinity at rows \[0, 1, 2, 3, 4, 5\]"),
    (dict(mass=-2.0), "mass must be > 0"),
    (dict(density="x"), "density must be a real number"),
    (dict(density=np.nan), "density must be finite"),
    (dict(density=-1.0), "mass must be > 0"),
    (dict(spacing="0.1"), "spacing must be a real number"),
    (dict(spacing=np.inf), "spacing must be finite"),
    (dict(spacing=0.0), "spacing must be > 0"),
    (dict(spacing=1e300), r"spacing\*\*2 finite"),
    (dict(tags=0.5), "tags must hold whole numbers"),
    (dict(phase=2**40), "phase must lie within int32"),
    (dict(normals=np.full((6, 2), np.inf)), "normals contains NaN or infinity"),
    (dict(domain=((0, 0), (1, 1))), "domain must be a Domain"),
]


@pytest.mark.parametrize("kwargs, match", BAD_SETS, ids=[f"{'-'.join(k)}{i}" for i, (k, _) in enumerate(BAD_SETS)])
def test_from_numpy_refuses_bad_arguments(kwargs, match):
    kwargs = {"points": P2, **kwargs}
    with pytest.raises(InvalidInputError, match=match):
        ParticleSet.from_numpy(kwargs.pop("points"), device="cpu", **kwargs)


def test_from_numpy_accepts_what_it_should():
    # integer positions, integral float tags/phase, boolean phase masks, numpy scalars
    ps = ParticleSet.from_numpy(np.arange(12).reshape(6, 2), tags=np.zeros(6), phase=P2[:, 0] > 0.5,
                                volume=np.float32(0.1), density=np.float64(2.0), device="cpu")
    assert ps.n == 6 and np.allclose(ps.get("mass"), 0.2)
    assert ParticleSet.from_numpy(P2 * 1e39, device="cpu", dtype="float64").n == 6  # fits float64


def _set(points, dtype="float32", **kw):
    return ParticleSet.from_numpy(np.asarray(points, dtype=float), device="cpu", dtype=dtype, **kw)


# (NeighborList keyword arguments, text of the InvalidInputError)
BAD_LISTS = [
    (dict(radius=1e-30), r"radius 1e-30 is .* times smaller than the domain.*overflow int32"),
    (dict(radius="abc"), "radius must be a real number, got 'abc'"),
    (dict(radius=None), "radius must be a real number, got None"),
    (dict(radius=True), "radius must be a real number"),
    (dict(radius=np.nan), "radius must be a finite number > 0, got nan"),
    (dict(radius=np.inf), "radius must be a finite number > 0"),
    (dict(radius=-0.1), "radius must be a finite number > 0"),
    (dict(radius=0.0), "radius must be a finite number > 0"),
    (dict(radius=1e300), "radius 1e.300 is too large for float32"),
    (dict(skin=np.nan), "skin must be a finite number >= 0"),
    (dict(skin="x"), "skin must be a real number"),
    (dict(skin=-1.0), "skin must be a finite number >= 0"),
    (dict(min_neighbors=2.5), "min_neighbors must be a whole number, got 2.5"),
    (dict(min_neighbors="3"), "min_neighbors must be a whole number, got '3'"),
    (dict(min_neighbors=None), "min_neighbors must be a whole number"),
    (dict(min_neighbors=True), "min_neighbors must be a whole number"),
    (dict(min_neighbors=-1), "min_neighbors must be >= 0"),
    (dict(capacity_margin="x"), "capacity_margin must be a real number"),
    (dict(include_self="no"), "include_self must be True or False"),
    (dict(reorder=1), "reorder must be True or False"),
]


@pytest.mark.parametrize("kwargs, match", BAD_LISTS, ids=[f"{'-'.join(k)}{i}" for i, (k, _) in enumerate(BAD_LISTS)])
def test_neighbor_list_refuses_bad_arguments(kwargs, match):
    kwargs = {"radius": 0.3, **kwargs}
    with pytest.raises(InvalidInputError, match=match):
        NeighborList(_set(P2), kwargs.pop("radius"), **kwargs)


def test_points_far_apart_are_refused_not_a_negative_shape():
    # Before: "Array shapes must be non-negative" (the int64 product of the grid dims wrapped).
    for dtype in ("float32", "float64"):
        with pytest.raises(InvalidInputError, match=r"radius 0.1 is 1e\+13 times smaller than the domain"):
            NeighborList(_set([[0.0, 0.0], [1e12, 1e12]], dtype), 0.1)


def test_radius_below_the_precision_of_the_positions():
    # float32 positions near 1e6 are 0.0625 apart: a radius of 0.1 cannot be resolved there;
    # float64 ones (1.2e-10 apart) resolve it, and the list is the brute-force one
    x = 1e6 + np.random.default_rng(0).random((50, 2))
    with pytest.raises(InvalidInputError, match=r"radius 0.1 is below the resolution of float32 .* 0.0625 apart"):
        NeighborList(_set(x), 0.1)
    nl = NeighborList(_set(x, "float64"), 0.1)
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    assert nl.nnz == int(((d <= 0.1) & (d > 0)).sum())


@pytest.mark.parametrize("method", ["one_pass", "two_pass"])
@pytest.mark.parametrize("dim", [2, 3])
def test_empty_and_single_point_sets(dim, method):
    for n in (0, 1):
        ps = _set(np.zeros((n, dim)))
        nl = NeighborList(ps, 0.1, method=method)
        off, idx = nl.to_numpy()
        assert nl.nnz == 0 and off.tolist() == [0] * (n + 1) and idx.size == 0
        qo, qi = nl.query(np.zeros((2, dim)))
        assert qo.numpy().tolist() == [0, n, 2 * n] and qi.shape[0] == 2 * n
    with pytest.raises(TooFewNeighborsError, match="no radius gives 1 neighbours"):
        NeighborList(_set(np.zeros((1, dim))), 0.1, min_neighbors=1, method=method)


@pytest.mark.parametrize("method", ["one_pass", "two_pass"])
def test_crowded_lists_warn_with_the_count(method):
    # 4200 identical points: 4199 neighbours each, 17,635,800 pairs (past 2**24); plain sets, and
    # 1500 points all within reach of each other (a global-support fit), warn nothing
    with pytest.warns(RuntimeWarning, match=r"17635800 pairs for 4200 points, 4199 per point"):
        nl = NeighborList(_set(np.zeros((4200, 2))), 0.1, method=method)
    assert nl.nnz == 4200 * 4199
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        NeighborList(_set(np.random.default_rng(1).random((2000, 2))), 0.05, method=method)
        NeighborList(_set(np.random.default_rng(1).random((1500, 2))), 2.0, method=method)


@pytest.mark.parametrize("method", ["one_pass", "two_pass"])
def test_pair_budget_refuses_before_allocating_the_lists(method, monkeypatch):
    x = np.random.default_rng(2).random((400, 2))
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    pairs = int(((d <= 0.2) & (d > 0)).sum())
    monkeypatch.setenv("PNTWRKS_MAX_PAIRS", str(pairs - 1))
    import warp as wp

    sizes, empty = [], wp.empty
    monkeypatch.setattr(wp, "empty", lambda shape=0, *a, **k: sizes.append(shape) or empty(shape, *a, **k))
    with pytest.raises(NeighborOverflowError, match=f"{pairs} neighbour pairs for 400 points .* budget of {pairs - 1}"):
        NeighborList(_set(x), 0.2, method=method)
    assert pairs not in sizes  # the refused list's indices were never allocated
    monkeypatch.setenv("PNTWRKS_MAX_PAIRS", str(pairs))
    assert NeighborList(_set(x), 0.2, method=method).nnz == pairs
    monkeypatch.setenv("PNTWRKS_MAX_PAIRS", "lots")
    with pytest.raises(InvalidInputError, match="PNTWRKS_MAX_PAIRS must be a whole number > 0, got 'lots'"):
        NeighborList(_set(x), 0.2, method=method)


def test_domain_must_match():
    with pytest.raises(InvalidInputError, match="domain is 3D but points are 2D"):
        ParticleSet.from_numpy(P2, domain=Domain((0,) * 3, (1,) * 3, (False,) * 3), device="cpu")


def test_queries_refuse_bad_points_and_radii():
    nl = NeighborList(_set(P2), 0.3)
    for q, match in [([["a", "b"]], "query points must hold real numbers"), ([[np.nan, 0.0]], "query points contains NaN"),
                     (np.zeros((2, 3)), r"query points must have shape \(M, 2\)"), (P2 + 1j, "real numbers")]:
        with pytest.raises(InvalidInputError, match=match):
            nl.query(q)
    for r in ("0.1", np.nan, -1.0, True):
        with pytest.raises(InvalidInputError, match="radius must be"):
            nl.counts_within(r)
