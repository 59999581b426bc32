"""Tests of pntwrks_warp.geometry: shapes and point clouds in 2D and 3D.

Every shape (box, ball and SDF shapes, in 2D and 3D) is filled by every method once (cached),
then checked for: interior points inside with the h/2 margin, boundary points on the surface
with unit outward normals (against the analytic normal where there is one), no duplicates, a
minimum spacing, coverage (largest empty ball, probed) and the point count. scipy's cKDTree is
the reference for distances.
"""

from __future__ import annotations

import doctest
import functools
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

import pntwrks_warp.geometry as geometry
from pntwrks_warp.errors import InvalidInputError, PntwrksError
from pntwrks_warp.geometry import METHODS, Ball, Box, PointCloud, SDFShape, generate


def ellipse_sdf(x):
    """Scaled implicit ellipse, semi-axes 1 and 0.6: 1-Lipschitz, not a true distance."""
    return (np.linalg.norm(x / np.array([1.0, 0.6]), axis=1) - 1.0) * 0.6


def square_with_hole_sdf(x):
    """[-1, 1]^2 minus the disk of radius 0.5 at the origin (exact inside)."""
    return np.maximum(Box([-1, -1], [1, 1]).sdf(x), 0.5 - np.linalg.norm(x, axis=1))


def torus_sdf(x, big=1.0, small=0.4):
    """Exact torus around the z axis, :math:`|(|x_{xy}| - R, z)| - r`."""
    q = np.stack([np.linalg.norm(x[:, :2], axis=1) - big, x[:, 2]], axis=1)
    return np.linalg.norm(q, axis=1) - small


def cube_minus_ball_sdf(x):
    """[-1, 1]^3 minus the ball of radius 0.8 at the corner (1, 1, 1) (exact inside)."""
    return np.maximum(Box([-1, -1, -1], [1, 1, 1]).sdf(x), 0.8 - np.linalg.norm(x - 1.0, axis=1))


# name -> (shape factory, spacing h); spacings keep each cloud at 1e3 - 1e4 points
CASES = {
    "box2": (lambda: Box([0.0, 0.0], [2.0, 1.0]), 0.05),
    "ball2": (lambda: Ball([0.1, 0.2], 1.0), 0.05),
    "ellipse2": (lambda: SDFShape(ellipse_sdf, [-1.1, -0.7], [1.1, 0.7]), 0.04),
    "holed2": (lambda: SDFShape(square_with_hole_sdf, [-1.05, -1.05], [1.05, 1.05]), 0.05),
    "box3": (lambda: Box([0.0, 0.0, 0.0], [1.0, 1.2, 0.8]), 0.08),
    "ball3": (lambda: Ball([0.0, 0.0, 0.5], 1.0), 0.12),
    "torus3": (lambda: SDFShape(torus_sdf, [-1.5, -1.5, -0.5], [1.5, 1.5, 0.5]), 0.1),
    "holed3": (lambda: SDFShape(cube_minus_ball_sdf, [-1.05] * 3, [1.05] * 3), 0.1),
}
ANALYTIC = ("box2", "ball2", "box3", "ball3")  # exact SDF and normal

# minimum pairwise spacing, in units of h, each method must keep (all points, boundary included).
# lattice/jittered: the h/2 margin bounds interior-to-boundary distances (exact SDFs), and
# jitter 0.25 keeps interior pairs >= h/2. scattered: relaxation, measured 0.79 - 0.87 h.
MIN_SPACING = {"lattice": 0.49, "jittered": 0.49, "scattered": 0.75}
COVERAGE = 1.2  # largest distance, in h, from a probe inside the shape to the nearest point (measured <= 1.02 h)
# |(n_interior + n_boundary / 2) / (measure / h^dim) - 1|. Jittered and scattered average over
# the lattice phase (measured <= 0.02); a fixed lattice next to a flat face of an SDF shape
# keeps or loses a whole layer depending on where the face cuts it (holed3: measured 0.12).
COUNT_TOL = {"lattice": 0.15, "jittered": 0.05, "scattered": 0.05}

cases = pytest.mark.parametrize("name", list(CASES))
methods = pytest.mark.parametrize("method", METHODS)


@functools.lru_cache(maxsize=None)
def shape_of(name):
    return CASES[name][0]()


@functools.lru_cache(maxsize=None)
def cloud_of(name, method):
    return generate(shape_of(name), CASES[name][1], method, seed=7)


def probes(shape, n, seed=1):
    lo, hi = shape.bounds
    q = np.random.default_rng(seed).uniform(lo, hi, (n, shape.dim))
    return q[shape.sdf(q) < 0.0]


# ---------------------------------------------------------------------------------- per cloud


@cases
@methods
def test_cloud_layout(name, method):
    shape, cloud = shape_of(name), cloud_of(name, method)
    n, dim = len(cloud), shape.dim
    assert cloud.dim == dim and cloud.points.shape == (n, dim) and cloud.normals.shape == (n, dim)
    assert cloud.points.dtype == np.float64 and cloud.normals.dtype == np.float64 and cloud.tags.dtype == np.int32
    assert cloud.spacing == CASES[name][1]
    np.testing.assert_array_equal(cloud.lo, shape.bounds[0])
    np.testing.assert_array_equal(cloud.hi, shape.bounds[1])
    assert cloud.tag_names["interior"] == 0
    assert set(np.unique(cloud.tags)) <= set(cloud.tag_names.values())
    b = cloud.boundary_mask()
    np.testing.assert_array_equal(cloud.select("boundary"), np.flatnonzero(b))
    np.testing.assert_array_equal(cloud.select("interior"), np.flatnonzero(~b))
    assert 0 < b.sum() < n
    np.testing.assert_array_equal(cloud.normals[~b], 0.0)


@cases
@methods
def test_interior_inside_with_margin(name, method):
    shape, cloud = shape_of(name), cloud_of(name, method)
    h = cloud.spacing
    phi = shape.sdf(cloud.points[~cloud.boundary_mask()])
    assert np.all(phi < -0.5 * h), phi.max() / h


@cases
@methods
def test_boundary_on_surface_with_outward_unit_normals(name, method):
    shape, cloud = shape_of(name), cloud_of(name, method)
    h = cloud.spacing
    b = cloud.boundary_mask()
    p, n = cloud.points[b], cloud.normals[b]
    scale = float(np.max(shape.bounds[1] - shape.bounds[0]))
    tol = 1e-6 * scale if name in ANALYTIC else 1e-6 * h
    assert np.abs(shape.sdf(p)).max() < tol
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    eps = 1e-3 * h
    assert np.all(shape.sdf(p + eps * n) > 0.0)
    assert np.all(shape.sdf(p - eps * n) < 0.0)


@pytest.mark.parametrize("name", ["ball2", "ball3"])
@methods
def test_ball_normals_are_radial(name, method):
    shape, cloud = shape_of(name), cloud_of(name, method)
    b = cloud.boundary_mask()
    radial = (cloud.points[b] - shape.center) / shape.radius
    np.testing.assert_allclose(cloud.normals[b], radial, atol=1e-12)
    assert set(cloud.tag_names) == {"interior", "boundary"}


@pytest.mark.parametrize("name", ["box2", "box3"])
@methods
def test_box_normals_and_face_tags(name, method):
    shape, cloud = shape_of(name), cloud_of(name, method)
    lo, hi = shape.bounds
    b = cloud.boundary_mask()
    p, n, tags = cloud.points[b], cloud.normals[b], cloud.tags[b]
    on_lo, on_hi = np.isclose(p, lo, rtol=0, atol=1e-12), np.isclose(p, hi, rtol=0, atol=1e-12)
    expected = on_hi.astype(float) - on_lo.astype(float)
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    np.testing.assert_allclose(n, expected, atol=1e-12)
    faces = [f"{axis}{side}" for axis in "xyz"[: shape.dim] for side in ("min", "max")]
    assert list(cloud.tag_names) == ["interior", *faces]
    # each point carries the tag of the first face it lies on, in xmin, xmax, ymin, ... order
    on_face = np.stack([(on_lo if f.endswith("min") else on_hi)[:, "xyz".index(f[0])] for f in faces], axis=1)
    first = np.argmax(on_face, axis=1)
    np.testing.assert_array_equal(tags, [cloud.tag_names[faces[k]] for k in first])


def test_torus_normals_match_analytic():
    cloud = cloud_of("torus3", "lattice")
    p = cloud.points[cloud.boundary_mask()]
    rho = np.linalg.norm(p[:, :2], axis=1, keepdims=True)
    centre = np.concatenate([p[:, :2] / rho, np.zeros((len(p), 1))], axis=1)  # nearest point of the core circle
    expected = (p - centre) / np.linalg.norm(p - centre, axis=1, keepdims=True)
    np.testing.assert_allclose(cloud.normals[cloud.boundary_mask()], expected, atol=1e-6)


@cases
@methods
def test_no_duplicates_and_min_spacing(name, method):
    cloud = cloud_of(name, method)
    h = cloud.spacing
    assert len(np.unique(cloud.points, axis=0)) == len(cloud)
    d, _ = cKDTree(cloud.points).query(cloud.points, 2)
    assert d[:, 1].min() > MIN_SPACING[method] * h, d[:, 1].min() / h


@cases
def test_jittered_interior_spacing_follows_jitter(name):
    shape, h = shape_of(name), CASES[name][1]
    cloud = generate(shape, h, "jittered", boundary=False, jitter=0.1, seed=3)
    # the lattice step is h, except on a box, whose lattice is fitted to the faces
    step = min((hi - lo) / max(1, round((hi - lo) / h)) for lo, hi in zip(*shape.bounds)) if isinstance(shape, Box) else h
    d, _ = cKDTree(cloud.points).query(cloud.points, 2)
    assert d[:, 1].min() >= step - 0.2 * h - 1e-12


@cases
@methods
def test_coverage(name, method):
    shape, cloud = shape_of(name), cloud_of(name, method)
    q = probes(shape, 40_000)
    gap = cKDTree(cloud.points).query(q)[0].max()
    assert gap < COVERAGE * cloud.spacing, gap / cloud.spacing


@cases
@methods
def test_count_matches_measure(name, method):
    # a boundary point owns about half a cell, an interior point a whole one
    shape, cloud = shape_of(name), cloud_of(name, method)
    b = cloud.boundary_mask()
    ratio = ((~b).sum() + 0.5 * b.sum()) / (shape.measure / cloud.spacing**shape.dim)
    assert abs(ratio - 1.0) < COUNT_TOL[method], ratio


@pytest.mark.parametrize(
    "name, surface",
    [
        ("ball2", 2 * math.pi),
        ("ball3", 4 * math.pi),
        ("ellipse2", math.pi * (3 * 1.6 - math.sqrt((3 + 0.6) * (1 + 1.8)))),  # Ramanujan's perimeter
        ("holed2", 8.0 + math.pi),
        ("torus3", 4 * math.pi**2 * 0.4),
    ],
)
def test_boundary_count_matches_surface(name, surface):
    cloud = cloud_of(name, "lattice")
    expected = surface / cloud.spacing ** (cloud.dim - 1)
    tol = 0.01 if name.startswith("ball") else 0.1
    assert abs(len(cloud.select("boundary")) / expected - 1.0) < tol


def test_sdf_boundary_spacing_is_even():
    for name in ("ellipse2", "torus3"):
        cloud = cloud_of(name, "lattice")
        p = cloud.points[cloud.boundary_mask()]
        d = cKDTree(p).query(p, 2)[0][:, 1] / cloud.spacing
        assert d.min() > 0.75 and d.max() < 1.4, (name, d.min(), d.max())


# ---------------------------------------------------------------------------------- options


def test_unit_square_lattice_counts():
    cloud = generate(Box([0, 0], [1, 1]), 0.1)
    assert len(cloud.select("interior")) == 81 and len(cloud.select("boundary")) == 40
    assert [len(cloud.select(f)) for f in ("xmin", "xmax", "ymin", "ymax")] == [11, 11, 9, 9]
    corner = np.flatnonzero(np.all(cloud.points == 0.0, axis=1))
    assert len(corner) == 1 and cloud.tags[corner[0]] == cloud.tag_names["xmin"]
    np.testing.assert_allclose(cloud.normals[corner[0]], [-math.sqrt(0.5)] * 2)
    np.testing.assert_allclose(np.sort(np.unique(cloud.points[cloud.tags == 0])), np.arange(1, 10) / 10)


def test_unit_cube_lattice_counts():
    cloud = generate(Box([0, 0, 0], [1, 1, 1]), 0.1)
    assert len(cloud.select("interior")) == 9**3 and len(cloud.select("boundary")) == 11**3 - 9**3
    assert [len(cloud.select(f)) for f in ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax")] == [121, 121, 99, 99, 81, 81]
    corner = np.flatnonzero(np.all(cloud.points == 1.0, axis=1))
    np.testing.assert_allclose(cloud.normals[corner[0]], [math.sqrt(1 / 3)] * 3)


@pytest.mark.parametrize("name", ["ball2", "torus3"])
@methods
def test_without_boundary(name, method):
    shape, h = shape_of(name), CASES[name][1]
    cloud = generate(shape, h, method, boundary=False, seed=7)
    assert cloud.tag_names == {"interior": 0}
    assert not cloud.boundary_mask().any() and len(cloud.select("boundary")) == 0
    np.testing.assert_array_equal(cloud.normals, 0.0)
    # the interior does not depend on whether boundary points are returned
    full = cloud_of(name, method)
    np.testing.assert_array_equal(cloud.points, full.points[~full.boundary_mask()])


@pytest.mark.parametrize("name", ["holed2", "ball3"])
@methods
def test_seeding_is_deterministic(name, method):
    shape, h = shape_of(name), CASES[name][1]
    a, b = generate(shape, h, method, seed=11), generate(shape, h, method, seed=11)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.normals, b.normals)
    np.testing.assert_array_equal(a.tags, b.tags)
    c = generate(shape, h, method, seed=12)
    random_part = method != "lattice" or isinstance(shape, SDFShape)  # SDF surfaces are sampled at random
    assert random_part == (len(a) != len(c) or not np.array_equal(a.points, c.points))


# ---------------------------------------------------------------------------------- shapes


def test_measures():
    assert Box([0, 0], [2, 3]).measure == 6.0
    assert Ball([0, 0], 2.0).measure == pytest.approx(4 * math.pi)
    assert Ball([0, 0, 0], 2.0).measure == pytest.approx(32 * math.pi / 3)
    assert shape_of("ellipse2").measure == pytest.approx(math.pi * 0.6, rel=1e-3)
    assert shape_of("torus3").measure == pytest.approx(2 * math.pi**2 * 0.16, rel=2e-3)
    assert SDFShape(torus_sdf, [-1.5, -1.5, -0.5], [1.5, 1.5, 0.5], measure=3.0).measure == 3.0


def test_sdf_values():
    box = Box([0, 0, 0], [1, 2, 3])
    x = np.array([[0.5, 1.0, 1.5], [0.5, 1.0, -1.0], [2.0, 3.0, 1.5], [0.1, 1.0, 1.5]])
    np.testing.assert_allclose(box.sdf(x), [-0.5, 1.0, math.sqrt(2.0), -0.1])
    ball = Ball([1, 1], 0.5)
    np.testing.assert_allclose(ball.sdf([[1, 1], [2, 1]]), [-0.5, 0.5])
    lo, hi = ball.bounds
    np.testing.assert_array_equal(lo, [0.5, 0.5])
    np.testing.assert_array_equal(hi, [1.5, 1.5])


@pytest.mark.parametrize(
    "make",
    [
        lambda: Box([0], [1]),
        lambda: Box([0, 0, 0, 0], [1, 1, 1, 1]),
        lambda: Box([0, 0], [1, 1, 1]),
        lambda: Box([0, 0], [0, 1]),
        lambda: Box([0, 1], [1, 0]),
        lambda: Box([0, np.nan], [1, 1]),
        lambda: Box("ab", [1, 1]),
        lambda: Ball([0, 0], 0.0),
        lambda: Ball([0, 0], -1.0),
        lambda: Ball([0, 0], float("inf")),
        lambda: Ball([0, 0], "one"),
        lambda: Ball([0], 1.0),
        lambda: SDFShape("not callable", [0, 0], [1, 1]),
        lambda: SDFShape(lambda x: np.zeros((len(x), 1)), [0, 0], [1, 1]),
        lambda: SDFShape(lambda x: np.full(len(x), np.nan), [0, 0], [1, 1]),
        lambda: SDFShape(ellipse_sdf, [0, 0], [1, 1], measure=-1.0),
        lambda: Ball([0, 0], 1.0).sdf(np.zeros((4, 3))),
        lambda: Ball([0, 0], 1.0).sdf(np.zeros(2)),
        lambda: generate("box", 0.1),
        lambda: generate(Box([0, 0], [1, 1]), 0.0),
        lambda: generate(Box([0, 0], [1, 1]), -0.1),
        lambda: generate(Box([0, 0], [1, 1]), float("nan")),
        lambda: generate(Box([0, 0], [1, 1]), 1.5),
        lambda: generate(Box([0, 0], [1, 1]), "small"),
        lambda: generate(Box([0, 0], [1, 1]), 1e-5),  # 1e10 points
        lambda: generate(Box([0, 0], [1, 1]), 0.1, method="hexagonal"),
        lambda: generate(Box([0, 0], [1, 1]), 0.1, jitter=0.6),
        lambda: generate(Box([0, 0], [1, 1]), 0.1, jitter=-0.1),
        lambda: generate(Box([0, 0], [1, 1]), 0.1, seed=-1),
        lambda: generate(Box([0, 0], [1, 1]), 0.1, seed=1.5),
        lambda: generate(Box([0, 0], [1, 1]), 0.1).select("xmid"),
        lambda: PointCloud(np.zeros((3, 2)), np.zeros((3, 3)), np.zeros(3), {"interior": 0}, 0.1, [0, 0], [1, 1]),
        lambda: PointCloud(np.zeros((3, 2)), np.zeros((3, 2)), np.zeros(3), {"interior": 0}, 0.1, [0, 0], [1, 1], dim=3),
    ],
)
def test_invalid_inputs_raise(make):
    with pytest.raises(InvalidInputError) as info:
        make()
    assert isinstance(info.value, ValueError) and isinstance(info.value, PntwrksError)
    assert str(info.value)


def test_docstring_examples():
    result = doctest.testmod(geometry, raise_on_error=False)
    assert result.attempted > 0 and result.failed == 0


# ---------------------------------------------------------------------------------- large


@pytest.mark.slow
def test_scattered_million_points_3d():
    # about 1e6 points (40-60 s on two cores); asserts the result, not the time
    shape = Ball([0.0, 0.0, 0.0], 1.0)
    h = (shape.measure / 1e6) ** (1 / 3)
    cloud = generate(shape, h, "scattered", seed=0)
    b = cloud.boundary_mask()
    assert abs(((~b).sum() + 0.5 * b.sum()) / (shape.measure / h**3) - 1.0) < 0.02
    assert np.all(shape.sdf(cloud.points[~b]) < -0.5 * h)
    assert np.abs(shape.sdf(cloud.points[b])).max() < 1e-9
    tree = cKDTree(cloud.points)
    assert tree.query(cloud.points, 2)[0][:, 1].min() > MIN_SPACING["scattered"] * h
    assert tree.query(probes(shape, 200_000))[0].max() < COVERAGE * h
