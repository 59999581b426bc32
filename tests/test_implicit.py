"""Implicit surfaces from oriented points: the function approximates the signed distance near the
surface with an error that falls as h^2, its gradient is the normal, the sign is right far away,
and the zero level set comes out as a closed mesh written to USD."""

import numpy as np
import pytest

from pntwrks_warp.errors import InvalidInputError
from pntwrks_warp.geometry import Ball, generate
from pntwrks_warp.implicit import ImplicitSurface, write_mesh_usd

C = np.array([0.1, 0.2, 0.3])


def sphere(h, dim=3):
    cloud = generate(Ball(C[:dim], 0.5), h, method="lattice", boundary=True)
    b = cloud.select("boundary")
    return ImplicitSurface(cloud.points[b], cloud.normals[b])


def test_signed_distance_near_surface_converges():
    # Reference: the exact signed distance |q - c| - R of the sphere. The constant IMLS fit is
    # biased on curved surfaces by O(h^2 / R) at a support of 3 h: measured slope ~2.
    rng = np.random.default_rng(0)
    errs = []
    hs = np.array([0.1, 0.05, 0.025])
    for h in hs:
        s = sphere(h)
        d = rng.normal(size=(2000, 3))
        q = C + (0.5 + rng.uniform(-0.5 * h, 0.5 * h, (2000, 1))) * d / np.linalg.norm(d, axis=1, keepdims=True)
        f, g = s.evaluate(q)
        errs.append(np.abs(f - (np.linalg.norm(q - C, axis=1) - 0.5)).max())
        radial = (q - C) / np.linalg.norm(q - C, axis=1, keepdims=True)
        n = g / np.linalg.norm(g, axis=1, keepdims=True)
        assert np.min(np.sum(n * radial, axis=1)) > 0.98  # gradient direction = outward normal
    assert np.polyfit(np.log(hs), np.log(errs), 1)[0] > 1.7, errs


def test_sign_far_from_the_surface():
    s = sphere(0.05)
    q = np.random.default_rng(1).uniform(-1.5, 1.5, (3000, 3))
    exact = np.linalg.norm(q - C, axis=1) - 0.5
    f, _ = s.evaluate(q)
    far = np.abs(exact) > 0.05
    assert np.all(np.sign(f[far]) == np.sign(exact[far]))


@pytest.mark.usd
def test_mesh_and_usd(tmp_path):
    s = sphere(0.05)
    v, t = s.mesh(40)
    r = np.linalg.norm(v - C, axis=1)
    assert len(t) > 1000 and np.abs(r - 0.5).max() < 0.02
    # closed surface: every edge is shared by exactly two triangles (after merging equal vertices)
    _, inv = np.unique(np.round(v, 9), axis=0, return_inverse=True)
    tt = inv.reshape(-1)[t]
    edges = np.sort(np.concatenate([tt[:, [0, 1]], tt[:, [1, 2]], tt[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2)
    path = write_mesh_usd(tmp_path / "sphere.usd", v, t)
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/surface"))
    assert len(mesh.GetFaceVertexCountsAttr().Get()) == len(t)
    assert len(mesh.GetPointsAttr().Get()) == len(v)


def test_curve_in_2d():
    s = sphere(0.02, dim=2)
    q = np.array([[0.1, 0.2], [0.6, 0.2], [1.5, 1.5]])
    f, _ = s.evaluate(q)
    assert f[0] < -0.4 and abs(f[1]) < 1e-3 and f[2] > 0


def test_bad_input():
    with pytest.raises(InvalidInputError, match="unit"):
        ImplicitSurface(np.zeros((3, 3)), np.ones((3, 3)))
    with pytest.raises(InvalidInputError, match="shape"):
        ImplicitSurface(np.zeros((3, 3)), np.ones((3, 2)))
    with pytest.raises(InvalidInputError, match="3D"):
        sphere(0.05, dim=2).mesh()
