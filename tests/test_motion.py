"""Moving particles: measured orders of Euler and AB2 on the time-reversed single vortex,
per-particle velocity fields, periodic wrap-around, skin-driven neighbour rebuilds."""

import numpy as np
import pytest
import warp as wp

from pntwrks_warp.errors import InvalidInputError, NonFiniteError
from pntwrks_warp.kernels.advect import deformation_3d, rigid_rotation, single_vortex
from pntwrks_warp.motion import Advection
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.particles import Domain, ParticleSet


def return_error(scheme, nsteps, dtype, device, velocity, dim, T=2.0):
    rng = np.random.default_rng(1)
    pts = 0.1 + 0.8 * rng.random((400, dim))
    ps = ParticleSet.from_numpy(pts, dtype=dtype, device=device)
    adv = Advection(ps, velocity, scheme=scheme)
    for _ in range(nsteps):
        adv.step(T / nsteps)
    assert adv.t == pytest.approx(T)
    return np.abs(ps.positions() - pts).max()


@pytest.mark.parametrize("scheme,order", [("euler", 1.0), ("ab2", 2.0)])
def test_observed_order_single_vortex(scheme, order, device):
    # Reference: the exact solution returns each particle to its start at t = T (Rider & Kothe 1998).
    errs = [return_error(scheme, n, "float64", device, single_vortex(2.0), 2) for n in (40, 80, 160)]
    slopes = np.diff(np.log(errs)) / np.diff(np.log([40, 80, 160])) * -1
    assert np.all(slopes > order - 0.25), (errs, slopes)
    assert np.all(slopes < order + 0.6), (errs, slopes)


def test_observed_order_deformation_3d(device):
    errs = [return_error("ab2", n, "float64", device, deformation_3d(2.0), 3) for n in (40, 80, 160)]
    slopes = -np.diff(np.log(errs)) / np.log(2.0)
    assert np.all(slopes > 1.75), (errs, slopes)


def test_float32_close_to_float64(device):
    e32 = return_error("ab2", 200, "float32", device, single_vortex(2.0), 2)
    e64 = return_error("ab2", 200, "float64", device, single_vortex(2.0), 2)
    assert abs(e32 - e64) < 1e-4 and e64 < 1e-3


def test_rigid_rotation_keeps_radii(device):
    rng = np.random.default_rng(2)
    pts = rng.random((300, 2))
    ps = ParticleSet.from_numpy(pts, dtype="float64", device=device)
    adv = Advection(ps, rigid_rotation(2.0 * np.pi, 0.5, 0.5), scheme="ab2")
    for _ in range(400):
        adv.step(1.0 / 400)  # one full turn
    r0 = np.linalg.norm(pts - 0.5, axis=1)
    r1 = np.linalg.norm(ps.positions() - 0.5, axis=1)
    np.testing.assert_allclose(r1, r0, rtol=2e-3)
    np.testing.assert_allclose(ps.positions(), pts, atol=5e-3)


def test_field_velocity_and_periodic_wrap(device):
    pts = np.array([[0.95, 0.5], [0.05, 0.2], [0.5, 0.99]])
    dom = Domain((0.0, 0.0), (1.0, 1.0), (True, True))
    ps = ParticleSet.from_numpy(pts, domain=dom, dtype="float64", device=device)
    v = np.array([[0.2, 0.0, 0.0], [-0.2, 0.0, 0.0], [0.0, 0.1, 0.0]])
    ps.add_field("v", v)  # NumPy in the caller's order
    adv = Advection(ps, "v", scheme="euler")
    for _ in range(5):
        adv.step(0.1)
    expected = (pts + 0.5 * v[:, :2]) % 1.0
    np.testing.assert_allclose(ps.positions(), expected, atol=1e-12)


def test_neighbors_rebuilt_only_when_skin_exceeded(device):
    rng = np.random.default_rng(3)
    pts = rng.random((2000, 2))
    ps = ParticleSet.from_numpy(pts, domain=Domain((0, 0), (1, 1), (True, True)), dtype="float32", device=device)
    v = np.zeros((2000, 3), np.float32)
    v[:, 0] = 1.0
    ps.add_field("v", v)  # NumPy in the caller's order
    nl = NeighborList(ps, 0.05, skin=0.02)
    adv = Advection(ps, "v", scheme="euler", neighbors=nl)
    for _ in range(20):
        adv.step(0.0035)  # a rebuild once travel passes skin/2 = 0.01: every third step
    assert adv.rebuilds == 6 and nl.n_builds == 7
    # after the moves (and reorders) the lists still hold every pair within the radius
    x = ps.positions()
    d = x[None] - x[:, None]
    d -= np.round(d)
    ref = np.sqrt((d ** 2).sum(-1)) <= 0.05 * (1 - 1e-5)
    np.fill_diagonal(ref, False)
    off, idx = nl.to_numpy()
    got = np.zeros_like(ref)
    got[np.repeat(np.arange(2000), np.diff(off)), idx] = True
    assert not (ref & ~got).any()


@wp.func
def nan_velocity(x: wp.vec3f, t: wp.float32):
    return wp.vec3f(wp.sqrt(-1.0 - x[0]), 0.0, 0.0)


@pytest.mark.parametrize("sync", [True, False])
def test_nan_positions_are_named(sync, device):
    ps = ParticleSet.from_numpy(np.random.default_rng(0).random((100, 2)), device=device)
    nl = NeighborList(ps, 0.2, skin=0.05)
    adv = Advection(ps, nan_velocity, scheme="euler", neighbors=nl)
    if not sync:
        adv.step(0.01, sync=False)  # nothing is read back: the error waits for check()
    # named by the advection's flag (step and time), though with a skin the host-synced step reads
    # only the skin test, which sees the NaN as an infinite move
    with pytest.raises(NonFiniteError, match="NaN or infinity produced during advection up to step"):
        adv.step(0.01) if sync else adv.check()


def test_host_synced_step_reads_the_device_once(device, request):
    # with a skin and no rebuild due, the skin test's word is the step's one host read
    ps = ParticleSet.from_numpy(np.random.default_rng(0).random((400, 2)), device=device)
    nl = NeighborList(ps, 0.15, skin=0.05)
    adv = Advection(ps, single_vortex(2.0), scheme="ab2", neighbors=nl)
    adv.step(1e-4)
    reads = request.getfixturevalue("host_reads")  # from here on
    assert adv.step(1e-4) is False
    assert len(reads) == 1


def test_bad_arguments(device):
    ps = ParticleSet.from_numpy(np.zeros((4, 2)), device=device)
    with pytest.raises(InvalidInputError, match="scheme"):
        Advection(ps, single_vortex(1.0), scheme="rk4")
    with pytest.raises(InvalidInputError, match="velocity field"):
        Advection(ps, "nope")
    with pytest.raises(InvalidInputError, match="dt"):
        Advection(ps, single_vortex(1.0)).step(-1.0)
