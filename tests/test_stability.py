"""Stability limits: the formulas, their scheme dependence, refusal with the numbers, and a
heat-equation run that is stable at 0.9x the limit and blows up beyond it."""

import numpy as np
import pytest
import warp as wp

from pntwrks_warp.errors import InvalidInputError, StabilityError
from pntwrks_warp.geometry import Box, generate
from pntwrks_warp.integrators import IntegratorAB
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.operators import OperatorGFDM
from pntwrks_warp.particles import ParticleSet
from pntwrks_warp.runtime import launch
from pntwrks_warp.stability import check_dt, diffusion_number_limit, stable_dt


def test_formulas():
    assert stable_dt(spacing=0.1, diffusivities=[2.0], safety=1.0) == pytest.approx(0.5 * 0.01 / 2.0)
    assert stable_dt(spacing=0.1, velocity=4.0, cfl=0.5, safety=1.0) == pytest.approx(0.5 * 0.1 / 4.0)
    assert stable_dt(spacing=0.1, diffusivities=[1.0, 1.0], velocity=0.01, safety=0.9) == pytest.approx(0.9 * 0.0025)
    assert [diffusion_number_limit(k) for k in (1, 2, 3, 4)] == pytest.approx([0.5, 0.25, 3 / 22, 0.075])
    assert stable_dt(spacing=1.0) == float("inf")


def test_refusal_names_the_numbers():
    with pytest.raises(StabilityError, match=r"dt = 0.2 s exceeds the stability limit 0.1 s \(diffusion"):
        check_dt(0.2, 0.1, what="diffusion number")
    assert check_dt(0.2, 0.1, what="x", force=True) == 0.2
    with pytest.raises(InvalidInputError):
        stable_dt(spacing=-1.0)


def heat_run(factor, order=1, steps=400):
    # du/dt = beta lap u on a lattice, u = sin(pi x) sin(pi y) with u = 0 held on the boundary
    h = 0.05
    cloud = generate(Box([0.0, 0.0], [1.0, 1.0]), h, method="lattice", boundary=True)
    ps = ParticleSet.from_cloud(cloud, dtype="float64")
    op = OperatorGFDM(NeighborList(ps, 2.5 * h), "laplacian")
    x = ps.x.numpy()
    interior = (ps.tags.numpy() == 0).astype(np.float64)
    mask = wp.array(interior, dtype=wp.float64)
    beta = 1.0

    def rhs(t, u, out):
        lap = op.laplacian(ps.internal_array(u))  # the state is in the set's internal order
        launch(_masked_scale, u.shape[0], [wp.float64(beta), lap, mask, out], "cpu")

    u0 = wp.array(np.sin(np.pi * x[:, 0]) * np.sin(np.pi * x[:, 1]) * interior, dtype=wp.float64)
    dt = factor * stable_dt(spacing=h, diffusivities=[beta], order=order, safety=1.0)
    integ = IntegratorAB(rhs, u0, order=order)
    for _ in range(steps):
        integ.step(dt)
    return np.abs(integ.y.numpy()).max(), integ.t, u0.numpy(), x


@wp.kernel
def _masked_scale(start: int, beta: wp.float64, lap: wp.array(dtype=wp.float64), mask: wp.array(dtype=wp.float64),
                  out: wp.array(dtype=wp.float64)):
    i = wp.tid() + start
    out[i] = beta * lap[i] * mask[i]


@pytest.mark.parametrize("order", [1, 2])
def test_heat_stable_below_limit_and_blows_up_above(order):
    # Reference: the eigenmode decays as exp(-2 pi^2 beta t) (Dirichlet boundary).
    amp, t, u0, x = heat_run(0.9, order)
    assert amp <= 1.0 and amp == pytest.approx(np.exp(-2 * np.pi**2 * t), rel=0.05)
    amp_bad, _, _, _ = heat_run(1.5, order, steps=400)
    assert not np.isfinite(amp_bad) or amp_bad > 1e3
