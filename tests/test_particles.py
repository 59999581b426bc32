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
    cloud = generate(Ball([0.0, 0.0], 1.0), 0.1, method="lattice")
    ps = ParticleSet.from_cloud(cloud, density=1000.0, device=device)
    np.testing.assert_allclose(ps.get("volume"), 0.01, rtol=1e-6)
    np.testing.assert_allclose(ps.get("mass"), 10.0, rtol=1e-6)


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
