"""Particle sets: construction checks, attributes in the caller's order after reordering, tags."""

import numpy as np
import pytest
import warp as wp

from pntwrks_warp.errors import InvalidInputError
from pntwrks_warp.geometry import Ball, Box, generate
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.particles import Domain, ParticleSet


def test_from_cloud_keeps_normals_tags_and_order(dim, dtype, device):
    cloud = generate(Box([0.0] * dim, [1.0] * dim), 0.1 if dim == 2 else 0.2, method="jittered", seed=3)
    ps = ParticleSet.from_cloud(cloud, phase=np.arange(len(cloud)) % 2, device=device, dtype=dtype)
    assert ps.dim == dim and ps.n == len(cloud)
    NeighborList(ps, 0.3)  # reorders the set by cell
    assert ps.n_reorders == 1 and not np.array_equal(ps.perm, np.arange(ps.n))
    tol = 1e-6 if dtype == "float32" else 0
    np.testing.assert_allclose(ps.positions(), cloud.points, atol=tol)
    np.testing.assert_allclose(ps.get("normals"), cloud.normals, atol=tol)
    np.testing.assert_array_equal(ps.get("tags"), cloud.tags)
    np.testing.assert_array_equal(ps.get("phase"), np.arange(len(cloud)) % 2)
    np.testing.assert_array_equal(ps.select("boundary"), cloud.select("boundary"))
    np.testing.assert_array_equal(ps.select("xmin"), cloud.select("xmin"))
    assert ps.tag_names == cloud.tag_names


def test_fields_follow_reorder(device, rng):
    pts = rng.random((500, 3))
    ps = ParticleSet.from_numpy(pts, device=device, dtype="float64")
    ps.add_field("u", np.sin(pts[:, 0]))
    NeighborList(ps, 0.2)
    np.testing.assert_allclose(ps.get("u"), np.sin(pts[:, 0]))
    np.testing.assert_allclose(ps.fields["u"].numpy(), np.sin(ps.x.numpy()[:, 0]))


@pytest.mark.parametrize("in_place", [False, True])
@pytest.mark.parametrize("with_normals", [False, True])
def test_reorder_permutes_every_array(device, rng, dtype, in_place, with_normals):
    """All core arrays go through one launch: each must land in its own output, in the new order
    (in place: at the same address), and a missing one (no normals) must stay missing."""
    n = 300
    pts = rng.random((n, 3))
    nrm = rng.normal(size=(n, 3)) if with_normals else None
    vol, mass = rng.random(n) + 0.5, rng.random(n) + 2.0
    tags, phase = rng.integers(0, 3, n), rng.integers(0, 4, n)
    names = {"interior": 0, "a": 1, "b": 2}
    ps = ParticleSet.from_numpy(pts, normals=nrm, tags=tags, tag_names=names, phase=phase, volume=vol, mass=mass,
                                device=device, dtype=dtype)
    ps.add_field("u", pts[:, 1] * 3.0)
    before = {name: getattr(ps, name) for name in ("x", "tags", "mass")}
    order = rng.permutation(n)
    ps.reorder(wp.array(order.astype(np.int32), device=device), in_place=in_place)
    if in_place:
        ps.reordered_on_device(1)
        assert all(getattr(ps, name).ptr == a.ptr for name, a in before.items())
    np.testing.assert_array_equal(ps.perm, order)
    tol = 1e-6 if dtype == "float32" else 0
    np.testing.assert_allclose(ps.x.numpy(), pts[order], rtol=tol)
    np.testing.assert_allclose(ps.volume.numpy(), vol[order], rtol=tol)
    np.testing.assert_allclose(ps.mass.numpy(), mass[order], rtol=tol)
    np.testing.assert_array_equal(ps.tags.numpy(), tags[order])
    np.testing.assert_array_equal(ps.phase.numpy(), phase[order])
    np.testing.assert_allclose(ps.fields["u"].numpy(), 3.0 * pts[order, 1], rtol=tol)
    if with_normals:
        np.testing.assert_allclose(ps.normals.numpy(), nrm[order], rtol=tol)
    else:
        assert ps.normals is None
    np.testing.assert_allclose(ps.get("mass"), mass, rtol=tol)  # back in the caller's order


def test_volume_and_mass_defaults(device):
    # (issue 21: this test used to require spacing^dim on every point, boundary points included,
    # which summed to 3.56 for a disc of area pi.) Interior lattice points whose cell is whole
    # get exactly spacing^dim; masses default to density x volume.
    cloud = generate(Ball([0.0, 0.0], 1.0), 0.1, method="lattice")
    ps = ParticleSet.from_cloud(cloud, density=1000.0, device=device)
    vol = ps.get("volume")
    deep = np.linalg.norm(cloud.points, axis=1) < 0.8
    np.testing.assert_allclose(vol[deep], 0.01, rtol=1e-6)
    np.testing.assert_allclose(ps.get("mass"), 1000.0 * vol, rtol=1e-6)
    assert vol.sum() == pytest.approx(np.pi, rel=2e-3)


def _measure_error_bound(shape, h, dim):
    # a box is closed by its domain box: exact up to float32 round-off; a ball by the tangent
    # planes of its boundary points, a circumscribed polygon / polyhedron: a relative excess of
    # O((h / R)^2) (pi^2 / (3 m^2) for a polygon of m = 2 pi R / h sides)
    return 1e-5 if shape == "box" else 0.5 * (h / 0.4) ** 2


@pytest.mark.parametrize("method", ["lattice", "jittered", "scattered", "min_distance"])
@pytest.mark.parametrize("shape", ["box", "ball"])
def test_default_volumes_sum_to_the_domain_measure(dim, shape, method):
    """Issue 21: volumes defaulted to spacing^dim whatever the point density. Reference: the
    exact area / volume of the domain (the unit square / cube, or a ball of radius 0.4), which the
    estimated volumes must sum to, boundary points included, on the library's lattice, jittered
    and scattered sets and on minimum-distance random sets (tests/point_sets.py); and interior
    lattice volumes must be spacing^dim exactly. spacing^dim summed to 1.06-1.43 here."""
    from point_sets import TAG_NAMES, min_distance

    h = 1 / 32 if dim == 2 else 1 / 10
    lo, hi, c = (0.0,) * dim, (1.0,) * dim, (0.5,) * dim
    if method == "min_distance":
        x, nrm, tags, measure = min_distance(shape, h, center=c, radius=0.4, lo=lo, hi=hi, seed=1)
        ps = ParticleSet.from_numpy(x, normals=nrm, tags=tags, tag_names=TAG_NAMES, spacing=h,
                                    domain=Domain(lo, hi, (False,) * dim), device="cpu")
    else:
        geom = Box(lo, hi) if shape == "box" else Ball(c, 0.4)
        measure = geom.measure
        ps = ParticleSet.from_cloud(generate(geom, h, method=method, seed=1), device="cpu")
    vol = ps.get("volume").astype(np.float64)
    bound = _measure_error_bound(shape, h, dim)
    assert abs(vol.sum() / measure - 1.0) < bound, (vol.sum() / measure, ps.n * h**dim / measure)
    assert np.all(vol > 0)
    if method == "lattice" and shape == "box":
        inner = np.all(np.abs(ps.positions() - 0.5) < 0.5 - 1.5 * h, axis=1)
        np.testing.assert_allclose(vol[inner], h**dim, rtol=1e-6)


def test_default_volumes_of_a_periodic_set_fill_the_box():
    # Reference: a periodic box is tiled by the Voronoi cells of its points and their images, so
    # the volumes sum to the box's measure exactly (up to round-off) however the points sit.
    rng = np.random.default_rng(4)
    n = 24
    x = (np.stack(np.meshgrid(*[np.arange(n) + 0.5] * 2, indexing="ij"), -1).reshape(-1, 2)
         + rng.uniform(-0.3, 0.3, (n * n, 2))) / n % 1.0
    ps = ParticleSet.from_numpy(x, spacing=1 / n, domain=Domain((0.0, 0.0), (1.0, 1.0), (True, True)),
                                device="cpu", dtype="float64")
    vol = ps.get("volume")
    assert vol.sum() == pytest.approx(1.0, abs=1e-12) and vol.min() > 0.2 / n**2


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"points": np.zeros((5, 4))}, "shape"),
        ({"points": np.array([[0.0, np.nan]])}, "NaN"),
        ({"points": np.zeros((5, 2)), "phase": np.zeros(4)}, "phase"),
        ({"points": np.zeros((5, 2)), "tags": np.full(5, 3)}, "no name"),
        ({"points": np.zeros((5, 2)), "domain": Domain((0, 0, 0), (1, 1, 1), (False,) * 3)}, "3D"),
        ({"points": np.zeros((5, 2)), "dtype": "float16"}, "dtype"),
    ],
)
def test_bad_input(kwargs, match, device):
    with pytest.raises(InvalidInputError, match=match):
        ParticleSet.from_numpy(device=device, **kwargs)


def test_domain_checks():
    with pytest.raises(InvalidInputError, match="lo <= hi"):
        Domain((0.0, 1.0), (1.0, 0.0), (False, False))
    with pytest.raises(InvalidInputError, match="2 or 3"):
        Domain((0.0,), (1.0,), (False,))
    assert Domain((0, 0), (2, 1), (True, False)).period3().tolist() == [2.0, 0.0, 0.0]


def test_unknown_field_and_tag(device):
    ps = ParticleSet.from_numpy(np.zeros((3, 2)), device=device)
    with pytest.raises(InvalidInputError, match="no attribute or field"):
        ps.get("pressure")
    with pytest.raises(InvalidInputError, match="unknown tag"):
        ps.select("inlet")
    with pytest.raises(InvalidInputError, match="reserved"):
        ps.add_field("x", np.zeros(3))
    with pytest.raises(InvalidInputError, match="rows"):
        ps.add_field("u", wp.zeros(4, dtype=float, device=device))
