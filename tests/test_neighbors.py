"""Neighbour lists against brute force: random, clustered, duplicate, boundary, empty and periodic
point sets in 2D and 3D, both precisions; skin, reorder, minimum-neighbour and query paths."""

import numpy as np
import pytest

from pntwrks_warp import neighbors as NB
from pntwrks_warp.errors import InvalidInputError, NeighborOverflowError, NonFiniteError, TooFewNeighborsError
from pntwrks_warp.kernels import neighbors as KN
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.particles import Domain, ParticleSet


def brute_pairs(pts, r, period=None, include_self=False, queries=None):
    """Reference: every (i, j) with |x_j - x_i| <= r (minimum image), plus an ambiguity band."""
    q = pts if queries is None else queries
    d = pts[None, :, :] - q[:, None, :]
    if period is not None:
        for a, L in enumerate(period):
            if L > 0:
                d[..., a] -= L * np.round(d[..., a] / L)
    dist = np.sqrt((d * d).sum(-1))
    inside = dist <= r
    if queries is None and not include_self:
        np.fill_diagonal(inside, False)
    return inside, np.abs(dist - r) <= 1e-5 * r


def assert_matches(nl, pts, r, period=None, include_self=False):
    off, idx = nl.to_numpy(original=True)
    n = len(pts)
    assert off.shape == (n + 1,) and off[0] == 0 and off[-1] == idx.size
    got = np.zeros((n, n), dtype=bool)
    rows = np.repeat(np.arange(n), np.diff(off))
    got[rows, idx] = True
    # no duplicates within a row
    assert np.array_equal(np.bincount(rows * n + idx, minlength=n * n).max(initial=0) <= 1, True)
    ref, band = brute_pairs(pts, r, period, include_self)
    mismatch = (got != ref) & ~band
    assert not mismatch.any(), f"{mismatch.sum()} pairs differ from brute force"


def make(pts, dtype, device, periodic=None, lo=None, hi=None):
    dim = pts.shape[1]
    dom = None
    if periodic is not None:
        dom = Domain(lo or (0.0,) * dim, hi or (1.0,) * dim, periodic)
    return ParticleSet.from_numpy(pts, domain=dom, dtype=dtype, device=device)


def point_sets(kind, dim, rng):
    if kind == "random":
        return rng.random((600, dim))
    if kind == "clustered":
        centres = rng.random((4, dim))
        return (centres[rng.integers(0, 4, 600)] + 0.02 * rng.standard_normal((600, dim))).clip(-0.2, 1.2)
    if kind == "duplicates":
        base = rng.random((200, dim))
        return np.concatenate([base, base, base[:50]])
    if kind == "boundary":
        # points on the box faces and corners, where cell indices round
        g = np.linspace(0.0, 1.0, 7 if dim == 3 else 21)
        mesh = np.stack(np.meshgrid(*([g] * dim), indexing="ij"), -1).reshape(-1, dim)
        return mesh[np.any((mesh == 0) | (mesh == 1), axis=1)]
    raise ValueError(kind)


@pytest.mark.parametrize("kind", ["random", "clustered", "duplicates", "boundary"])
def test_matches_brute_force(kind, dim, dtype, device, rng, neighbor_method, neighbor_grid):
    pts = point_sets(kind, dim, rng)
    r = 0.12 if dim == 2 else 0.2
    nl = NeighborList(make(pts, dtype, device), r)
    assert_matches(nl, pts, r)


@pytest.mark.parametrize("reorder", [True, False])
def test_include_self_and_reorder(dim, device, rng, reorder):
    pts = rng.random((400, dim))
    ps = make(pts, "float64", device)
    nl = NeighborList(ps, 0.15, include_self=True, reorder=reorder)
    assert_matches(nl, pts, 0.15, include_self=True)
    # the set's own arrays come back in the caller's order
    np.testing.assert_array_equal(ps.positions(), pts)
    assert (ps.n_reorders > 0) == reorder


def test_periodic(dim, dtype, device, rng, neighbor_method, neighbor_grid):
    lo, hi = (-1.0, 0.5, 2.0)[:dim], (1.5, 2.0, 3.25)[:dim]
    per = (True, False, True)[:dim]
    L = np.array(hi) - np.array(lo)
    pts = np.array(lo) + rng.random((700, dim)) * L
    pts[:20, 0] = lo[0]  # on the periodic seam
    r = 0.3
    nl = NeighborList(make(pts, dtype, device, per, lo, hi), r)
    assert_matches(nl, pts, r, period=np.where(per, L, 0.0))


def test_periodic_positions_outside_box_are_wrapped(device, rng):
    pts = rng.random((300, 2))
    shifted = pts + np.array([3.0, 0.0])  # three periods to the right
    r = 0.2
    a = NeighborList(make(pts, "float64", device, (True, True)), r, reorder=False).to_numpy()
    b = NeighborList(make(shifted, "float64", device, (True, True)), r, reorder=False).to_numpy()
    np.testing.assert_array_equal(a[0], b[0])
    assert all(set(a[1][a[0][i]:a[0][i + 1]]) == set(b[1][b[0][i]:b[0][i + 1]]) for i in range(300))


def test_periodic_too_short_is_refused(device):
    pts = np.random.default_rng(0).random((50, 2))
    with pytest.raises(InvalidInputError, match="periodic axis x"):
        NeighborList(make(pts, "float32", device, (True, False)), 0.4)


@pytest.mark.parametrize("n", [0, 1])
def test_empty_and_single(n, dim, device, neighbor_method):
    pts = np.zeros((n, dim))
    nl = NeighborList(make(pts, "float32", device), 0.1)
    off, idx = nl.to_numpy()
    assert off.tolist() == [0] * (n + 1) and idx.size == 0


def test_points_far_outside_grid_extent(device, rng):
    # positions beyond the declared domain hash onto wrapped cells: slower, never wrong
    pts = rng.random((300, 3))
    pts[:30] *= 25.0
    ps = ParticleSet.from_numpy(pts, domain=Domain((0,) * 3, (1,) * 3, (False,) * 3), device=device)
    nl = NeighborList(ps, 0.25)
    assert_matches(nl, pts, 0.25)


def test_overflow_retry(device, rng):
    # a dense cluster far above the density-based capacity estimate forces the retry path
    pts = np.concatenate([rng.random((500, 2)), 0.5 + 1e-3 * rng.random((300, 2))])
    nl = NeighborList(make(pts, "float32", device), 0.05, method="one_pass")
    assert nl._cap >= 299
    assert_matches(nl, pts, 0.05)


def test_one_pass_falls_back_to_two_past_the_padded_budget(device, rng, monkeypatch):
    monkeypatch.setenv("PNTWRKS_PADDED_ENTRIES", "10")
    pts = rng.random((500, 3))
    nl = NeighborList(make(pts, "float64", device), 0.2, method="one_pass")
    assert nl.method == "one_pass" and nl._cap == 0  # no padded rows were made
    assert_matches(nl, pts, 0.2)


def test_rows_changed_between_the_two_passes_are_named(device, rng, monkeypatch):
    # the build reads the fill pass's flag after its last launch; it must still raise (the hash
    # grid: the cell list reads its own copy of the positions)
    ps = make(rng.random((300, 3)), "float32", device)
    nl = NeighborList(ps, 0.2, method="two_pass", grid="hash")
    real = NB.launch

    def squeeze(kernel, dim, inputs, device, *args, **kwargs):
        if kernel is nl._fill and inputs[-6] == 1:  # the fill pass: the points draw together first
            ps.x.assign(0.5 * ps.x.numpy())
        return real(kernel, dim, inputs, device, *args, **kwargs)

    monkeypatch.setattr(NB, "launch", squeeze)
    with pytest.raises(NeighborOverflowError, match="count and fill"):
        nl.build()


def test_one_pass_build_reads_the_device_once(device, rng, request):
    # the pair count and the overflow word come back in one read
    nl = NeighborList(make(rng.random((300, 3)), "float32", device), 0.2, method="one_pass")
    reads = request.getfixturevalue("host_reads")  # from here: the first build's reads not counted
    nl.build()
    assert reads == [(2,)]


def test_method_choice(device, monkeypatch):
    ps = make(np.random.default_rng(0).random((40, 2)), "float32", device)
    monkeypatch.delenv("PNTWRKS_NEIGHBOR_METHOD", raising=False)
    auto = NeighborList(ps, 0.3, build=False).method
    assert auto == ("two_pass" if ps.device.is_cuda else "one_pass")
    assert NeighborList(ps, 0.3, build=False, method="two_pass").method == "two_pass"
    with pytest.raises(InvalidInputError, match="one_pass, two_pass"):
        NeighborList(ps, 0.3, method="three_pass")
    monkeypatch.setenv("PNTWRKS_NEIGHBOR_METHOD", "padded")
    with pytest.raises(InvalidInputError, match="'padded'"):
        NeighborList(ps, 0.3)


def test_skin_rebuild_rule(dim, device, rng):
    pts = rng.random((500, dim))
    ps = make(pts, "float64", device, (False,) * dim, (0.0,) * dim, (1.0,) * dim)
    r, skin = 0.12, 0.04
    nl = NeighborList(ps, r, skin=skin)
    assert nl.n_builds == 1
    x = ps.x.numpy()
    # move everyone by 0.4 * skin: no rebuild, and the list still holds every pair within r
    step = np.zeros(3)
    step[0] = 0.4 * skin
    ps.x.assign(x + step)
    assert not nl.update()
    moved = ps.positions()
    ref, _ = brute_pairs(moved, r)
    off, idx = nl.to_numpy()
    listed = np.zeros_like(ref)
    listed[np.repeat(np.arange(len(moved)), np.diff(off)), idx] = True
    assert not (ref & ~listed).any()
    # beyond half the skin: rebuild
    ps.x.assign(ps.x.numpy() + 0.2 * skin * np.array([1.0, 0.0, 0.0]))
    assert nl.update() and nl.n_builds == 2
    assert_matches(nl, ps.positions(), r + skin)


def test_max_displacement_uses_minimum_image(device):
    pts = np.array([[0.01, 0.5], [0.5, 0.5], [0.7, 0.2], [0.2, 0.8]])
    ps = make(pts, "float64", device, (True, True))
    nl = NeighborList(ps, 0.1, skin=0.05, reorder=False)
    x = ps.x.numpy()
    x[0, 0] = 0.995  # crossed the seam: moved 0.015, not 0.985
    ps.x.assign(x)
    assert nl.max_displacement() == pytest.approx(0.015, abs=1e-9)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_max_displacement_over_many_blocks(device, rng, dtype):
    # three blocks of the one-launch reduction, the last one partial: each block's maximum must
    # reach the total, and a second call must not keep the first call's maximum
    pts = rng.random((2 * KN.DISP_BLOCK + 123, 3))
    ps = make(pts, dtype, device)
    nl = NeighborList(ps, 0.05, skin=0.01, reorder=False)
    x0 = ps.x.numpy().copy()  # numpy() of a CPU array is a view
    for moved, shift in ((2 * KN.DISP_BLOCK + 100, 3e-3), (KN.DISP_BLOCK - 1, 2e-3), (5, 1e-3)):
        x = x0.copy()
        x += 1e-4 * rng.standard_normal(x.shape)
        x[moved] += shift
        ps.x.assign(x)
        ref = np.sqrt(((x.astype(np.float64) - x0) ** 2).sum(axis=1).max())
        assert nl.max_displacement() == pytest.approx(ref, rel=1e-5)
    x[17, 1] = np.nan
    ps.x.assign(x)
    assert nl.max_displacement() == np.inf  # a NaN position is not skipped by the maximum
    with pytest.raises(NonFiniteError, match="NaN or infinite"):
        nl.update()


def test_min_neighbors_error_names_particles_and_radius(device, rng):
    pts = rng.random((300, 2))
    pts[7] = [3.0, 3.0]  # an isolated particle
    ps = make(pts, "float64", device)
    with pytest.raises(TooFewNeighborsError) as err:
        NeighborList(ps, 0.1, min_neighbors=6)
    e = err.value
    assert 7 in e.particles and e.required == 6
    assert "original indices" in str(e) and "support radius of at least" in str(e)
    # the suggested radius really gives every particle 6 neighbours
    NeighborList(make(pts, "float64", device), e.suggested_radius, min_neighbors=6)
    # and it is tight: the isolated particle's 6th neighbour sits just inside it
    d = np.sort(np.linalg.norm(pts - pts[7], axis=1))[6]
    assert d <= e.suggested_radius <= d * (1 + 1e-5)


def test_query_arbitrary_points(dim, dtype, device, rng):
    pts = rng.random((500, dim))
    nl = NeighborList(make(pts, dtype, device), 0.15, skin=0.02)
    q = rng.random((80, dim)) * 1.2 - 0.1
    off, idx = nl.query(q)
    off, idx = off.numpy(), idx.numpy()
    perm = nl.particles.perm
    ref, band = brute_pairs(pts, 0.15, queries=q)
    got = np.zeros_like(ref)
    got[np.repeat(np.arange(len(q)), np.diff(off)), perm[idx]] = True
    assert not ((got != ref) & ~band).any()


def test_bad_arguments(device):
    ps = make(np.random.default_rng(0).random((10, 2)), "float32", device)
    for kw in ({"radius": 0.0}, {"radius": float("nan")}, {"radius": 0.1, "skin": -1.0},
               {"radius": 0.1, "min_neighbors": -2}):
        with pytest.raises(InvalidInputError):
            NeighborList(ps, **kw)
    nl = NeighborList(ps, 0.1)
    with pytest.raises(InvalidInputError, match="shape"):
        nl.query(np.zeros((4, 3)))
