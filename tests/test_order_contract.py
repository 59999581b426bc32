"""The order contract of every public entry point (pntwrks_warp.particles): NumPy in the caller's
order in and out; a wp.array only in the set's current internal order. The defect it closes: a field
evaluated on ``ps.positions()`` (the caller's order) and passed as a wp.array was read in the cell
order the neighbour list had put the set in, and the Laplacian came back as garbage without a word."""

import numpy as np
import pytest
import warp as wp

from pntwrks_warp.errors import InvalidInputError
from pntwrks_warp.geometry import Box, generate
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.operators import OperatorGFDM
from pntwrks_warp.operators.interpolate import Interpolator
from pntwrks_warp.particles import ParticleSet
from reference_fields import quadratic
from small_scenes import HEAT
from small_scenes import scene as small_scene


def setup(dim, device, h=None):
    h = h or (0.1 if dim == 2 else 0.2)
    cloud = generate(Box([0.0] * dim, [1.0] * dim), h, method="scattered", boundary=True, seed=4)
    ps = ParticleSet.from_cloud(cloud, dtype="float64", device=device)
    op = OperatorGFDM(NeighborList(ps, (2.5 if dim == 2 else 2.2) * h), ("gradient", "laplacian", "hessian"))
    assert not np.array_equal(ps.perm, np.arange(ps.n))  # the lists reordered the set: the orders differ
    return ps, op


def test_numpy_in_the_callers_order_gives_the_right_derivatives(dim, device):
    ps, op = setup(dim, device)
    x = ps.positions()  # the caller's order
    x3 = np.pad(x, ((0, 0), (0, 3 - dim)))
    u, grad, hess = quadratic(x3, dim)
    lap = sum(hess[k] for k in ("xx", "yy", "zz") if k in hess)
    np.testing.assert_allclose(op.laplacian(u), lap, atol=1e-9)  # GFDM order 2 is exact on quadratics
    g = op.gradient(u)
    assert g.shape == (ps.n, dim)
    np.testing.assert_allclose(g, grad[:, :dim], atol=1e-9)
    H = op.hessian(u)
    for k, exact in hess.items():
        np.testing.assert_allclose(H[k], exact, atol=1e-9)
    A = np.arange(1.0, 1.0 + dim * dim).reshape(dim, dim)
    J = op.jacobian(x @ A.T)
    assert J.shape == (ps.n, dim, dim)
    np.testing.assert_allclose(J, np.broadcast_to(A, J.shape), atol=1e-9)
    np.testing.assert_allclose(op.divergence(x @ A.T), np.trace(A), atol=1e-9)
    curl = op.curl(x @ A.T)
    if dim == 2:
        np.testing.assert_allclose(curl, A[1, 0] - A[0, 1], atol=1e-9)
    else:
        np.testing.assert_allclose(curl[0], [A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1]], atol=1e-9)


def test_a_device_array_of_unknown_order_is_refused(device):
    ps, op = setup(2, device)
    x = ps.positions()
    f = wp.array(x[:, 0] ** 2, dtype=wp.float64, device=device)  # caller's order, as a device array
    for call in (op.laplacian, op.gradient, op.value if "value" in op.needs else op.laplacian):
        with pytest.raises(InvalidInputError, match="unknown order"):
            call(f)
    with pytest.raises(InvalidInputError, match="unknown order"):
        op.jacobian(wp.array(np.pad(x, ((0, 0), (0, 1))), dtype=wp.vec3d, device=device))
    with pytest.raises(InvalidInputError, match="unknown order"):
        ps.add_field("u", f)


def test_internal_arrays_are_accepted_until_the_next_reorder(device):
    ps, op = setup(2, device)
    x = ps.positions()
    f = ps.to_internal(x[:, 0] ** 2 + x[:, 1])  # caller's order -> internal
    lap = op.laplacian(f)
    assert isinstance(lap, wp.array)
    np.testing.assert_allclose(lap.numpy(), 2.0, atol=1e-9)
    g = op.gradient(op.laplacian(f))  # an operator's result is accepted as it is
    np.testing.assert_allclose(g.numpy()[:, :2], 0.0, atol=1e-7)
    xi = ps.x.numpy()  # the internal order, declared as such
    np.testing.assert_allclose(op.laplacian(ps.internal_array(xi[:, 1] ** 2)).numpy(), 2.0, atol=1e-9)
    # values of the set itself stay valid across reorders
    ps.add_field("u", x[:, 0] ** 2)
    rng = np.random.default_rng(1)
    moved = ps.x.numpy()
    moved[:, :2] += 1e-3 * (rng.random((ps.n, 2)) - 0.5)
    ps.x.assign(moved)
    op.neighbors.build()  # a rebuild reorders the set
    op.update()
    with pytest.raises(InvalidInputError, match="reordered 1 time"):
        op.laplacian(f)
    # a field of the set moved with it: its device array and its NumPy copy give the same answer
    np.testing.assert_array_equal(ps.to_original(op.laplacian(ps.fields["u"])), op.laplacian(ps.get("u")))


def test_wrong_shapes_and_types_are_named(device):
    ps, op = setup(2, device)
    with pytest.raises(InvalidInputError, match=r"shape \(%d,\)" % ps.n):
        op.laplacian(np.zeros(ps.n + 1))
    with pytest.raises(InvalidInputError, match="real numbers"):
        op.laplacian(np.array(["a"] * ps.n))
    with pytest.raises(InvalidInputError, match="real numbers"):
        op.laplacian(np.zeros(ps.n, dtype=complex))
    with pytest.raises(InvalidInputError, match="rows"):
        op.laplacian(wp.zeros(3, dtype=wp.float64, device=device))


def test_interpolator_and_model_fields_follow_the_contract(device):
    ps, op = setup(2, device, h=0.05)
    x = ps.positions()
    q = np.random.default_rng(2).random((50, 2))
    it = Interpolator(op.neighbors, q, order=2)
    np.testing.assert_allclose(it(x[:, 0] ** 2 - x[:, 1]), q[:, 0] ** 2 - q[:, 1], atol=1e-10)
    with pytest.raises(InvalidInputError, match="unknown order"):
        it(wp.array(x[:, 0], dtype=wp.float64, device=device))


def test_model_state_and_set_field_use_the_callers_order(tmp_path):
    from pntwrks_warp.simulation import Simulation

    scene = small_scene(HEAT, "neighbors.support=3.0")
    sim = Simulation(scene, out=tmp_path, progress=False)
    m, ps = sim.model, sim.particles
    x = ps.positions()
    m.set_field("u", x[:, 0] ** 2)  # caller's order
    np.testing.assert_allclose(m.output(["u"])["u"], x[:, 0] ** 2)
    np.testing.assert_allclose(ps.to_original(m.op.laplacian(m.state["u"])), 2.0, atol=1e-8)
    with pytest.raises(InvalidInputError, match="unknown order"):
        m.set_field("u", wp.array(x[:, 0], dtype=wp.float64, device="cpu"))


def test_simulation_on_points_of_ones_own_is_checked():
    from pntwrks_warp.scene import parse_scene
    from pntwrks_warp.simulation import Simulation

    scene = parse_scene('[scene]\nmodel = "heat"\ndtype = "float64"\ndevice = "cpu"\n[[boundary]]\ntags = ["boundary"]\n')
    cloud = generate(Box([0.0] * 3, [1.0] * 3), 0.2, method="lattice", boundary=True)
    for bad, message in ((ParticleSet.from_cloud(cloud, device="cpu", dtype="float64"), "dimension"),
                         (ParticleSet.from_cloud(generate(Box([0, 0], [1, 1]), 0.1, boundary=True), device="cpu",
                                                 dtype="float32"), "precision"),
                         ("points", "must be a ParticleSet")):
        with pytest.raises(InvalidInputError, match=message):
            Simulation(scene, particles=bad, progress=False)
