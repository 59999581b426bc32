"""Interface geometry and surface tension (pntwrks_warp.interface): the curvature operator's
exactness and convergence, curvature and normals of a circle and a sphere from the particles'
phases, the CSF force against the Young-Laplace jump, the capillary time-step limit of Brackbill
et al. (1992), and the refusals. Point sets and error measures: ``interface_cases.py``; the
resolution study is ``benchmarks/bench_interface.py``."""

import math

import numpy as np
import pytest
import warp as wp

from interface_cases import R, curvature_errors, droplet, droplet_points, laplace_jump, normal_errors, poisson_jump
from pntwrks_warp.errors import InvalidInputError, StabilityError, TooFewNeighborsError
from pntwrks_warp.interface import InterfaceGeometry
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.particles import ParticleSet
from pntwrks_warp.stability import capillary_dt, check_dt


def _set_normals(geo, fn):
    """Replace the valid normals by ``fn(x)`` (internal order) and recompute the curvature only."""
    p = geo.particles
    x = p.x.numpy().astype(np.float64)
    n = fn(x) * geo.valid.numpy()[:, None]
    geo.n.assign(wp.array(n, dtype=p.x.dtype, device=p.device))
    geo._curvature()
    geo.check()
    return x


@pytest.mark.parametrize("method", ["gfdm", "sph"])
def test_curvature_exact_for_linear_normal_fields(device, dim, dtype, method):
    """The band divergence with the first-order correction ``grad n = B^-1 G`` over the neighbours
    with a valid normal is exact for a linear field n = A x + b, truncated support or not:
    kappa = -tr(A) on every band particle (reference: the linear field's divergence)."""
    geo, _, _ = droplet(dim, 5, jitter=0.25, support=3.0, method=method, dtype=dtype, device=device)
    geo._compute()
    A = np.array([[0.3, -0.7, 0.2], [0.5, 1.1, -0.4], [0.1, 0.6, -0.9]])
    if dim == 2:
        A[2, :], A[:, 2] = 0.0, 0.0
    _set_normals(geo, lambda x: x @ A.T + np.array([0.2, -0.1, 0.3 if dim == 3 else 0.0]))
    sel = (geo.band.numpy() > 0) & (geo.valid.numpy() > 0)
    assert sel.sum() > 50
    tol = 1e-9 if dtype == "float64" else 2e-4
    np.testing.assert_allclose(geo.kappa.numpy()[sel], -np.trace(A), atol=tol)


def test_curvature_of_exact_normals_converges_first_order():
    """Exact normals ``-x/|x|`` on the band of a circle: kappa against 1/R (analytic). At a fixed
    support/h the band is a few h wide and there div n = 1/r, so the error against 1/R is O(h/R):
    measured slope of the band RMS error against R/h (2D lattice, R/h = 8, 16, 32)."""
    rms = []
    for r_h in (8, 16, 32):
        geo, _, _ = droplet(2, r_h, support=3.0)
        geo._compute()
        _set_normals(geo, lambda x: -x / np.linalg.norm(x, axis=1, keepdims=True))
        sel = (geo.band.numpy() > 0) & (geo.valid.numpy() > 0)
        rms.append(np.sqrt(np.mean((geo.kappa.numpy()[sel] * R - 1.0) ** 2)))
    slope = -np.polyfit(np.log([8, 16, 32]), np.log(rms), 1)[0]
    assert slope > 0.8, (rms, slope)


CASES = [(2, 8, 0.0), (2, 16, 0.0), (2, 8, 0.25), (2, 16, 0.25), (3, 6, 0.0), (3, 6, 0.25)]


@pytest.mark.parametrize("dim,r_h,jitter", CASES)
def test_curvature_and_normals_from_phases(dim, r_h, jitter):
    """Circle (kappa = 1/R) and sphere (kappa = 2/R) of phase 1 set by the particle position, on
    lattices and jittered lattices, smoothed colour, first-order GFDM gradient, support 4 h:
    the |grad C|-weighted band mean of kappa (what the CSF integrates) within 5 % of the exact
    curvature; the local error near the interface (within h) below 60 % RMS -- the local
    curvature of a colour step does not converge at a fixed support/h (the phase locates the
    interface to O(h) only; see bench_interface.py for the slope); normals within 4 degrees of the
    exact radial normal on average near the interface and 12 degrees at most."""
    geo, x, h = droplet(dim, r_h, jitter=jitter, support=4.0)
    out = geo.compute()
    ce, ne = curvature_errors(out, x, h, dim), normal_errors(out, x, h)
    assert abs(ce["weighted_mean_rel"]) < 0.05, ce
    assert ce["near_rms"] < 0.6, ce
    assert ne["near_mean_deg"] < 4.0 and ne["near_max_deg"] < 12.0, ne
    assert not np.any(out["curvature"][~out["band"]]), "curvature off the band"


def test_adami_form_curvature():
    """Adami, Hu & Adams (2010): their colour gradient and reproducing divergence on the circle
    (R/h = 16, lattice): the band mean curvature within 8 % of 1/R."""
    geo, x, h = droplet(2, 16, support=4.0, method="adami")
    ce = curvature_errors(geo.compute(), x, h, 2)
    assert abs(ce["weighted_mean_rel"]) < 0.08, ce


@pytest.mark.parametrize("dim,r_h,support,tol", [(2, 16, 4.0, 0.03), (3, 8, 3.5, 0.06)])
def test_csf_integrates_to_the_laplace_jump(dim, r_h, support, tol):
    """Static droplet, sigma = 0.07 N/m: the CSF force F = sigma kappa grad C integrated along
    radial lines across the interface (averaged over the directions by the particle quadrature,
    ``interface_cases.laplace_jump``) against the Young-Laplace jump sigma/R (2D) and 2 sigma/R
    (3D)."""
    sigma = 0.07
    geo, x, h = droplet(dim, r_h, jitter=0.25, support=support)
    out = geo.compute(sigma=sigma)
    jump, spread = laplace_jump(out["force"], x, h, dim)
    assert jump == pytest.approx(sigma * (dim - 1) / R, rel=tol), (jump, spread)
    np.testing.assert_allclose(geo.csf(sigma), out["force"])


@pytest.mark.parametrize("dim,r_h,jitter,support,tol", [(2, 16, 0.25, 4.0, 0.03), (3, 8, 0.0, 3.0, 0.06)])
def test_csf_pressure_poisson_gives_the_laplace_jump(dim, r_h, jitter, support, tol):
    """Static droplet: the pressure of ``lap p = div F`` (second-order GFDM Laplacian and
    divergence, assembled and solved with pntwrks_warp.linear, p = 0 on the box's outer layer)
    jumps by sigma/R (2D) and 2 sigma/R (3D) across the interface (Young-Laplace), and is flat
    inside (RMS within 1 % of its mean). Measured in 2D, jittered: +5.9 % at R/h = 8, +0.1 % at 16,
    +1.5 % at 32, +6.9 % at 64 (-0.6 % with smooth_curvature = 4): bench_interface.py."""
    sigma = 0.07
    jump, spread, _ = poisson_jump(dim, r_h, jitter=jitter, support=support, sigma=sigma)
    assert jump == pytest.approx(sigma * (dim - 1) / R, rel=tol)
    assert spread < 0.01


def test_results_in_the_callers_order():
    """The public entry points answer in the caller's order (the lists reorder the set
    internally): a permuted input gives the permuted output."""
    x, phase, h = droplet_points(2, 6)
    perm = np.random.default_rng(1).permutation(len(x))
    outs = []
    for idx in (np.arange(len(x)), perm):
        ps = ParticleSet.from_numpy(x[idx], phase=phase[idx], volume=h * h, spacing=h, dtype="float64")
        outs.append(InterfaceGeometry(NeighborList(ps, 3.0 * h)).compute(sigma=1.0))
    for k in ("curvature", "normals", "force", "band"):
        np.testing.assert_allclose(outs[1][k], outs[0][k][perm], atol=1e-10)


def test_capillary_dt_against_brackbill():
    """dt <= sqrt(rho_avg h^3 / (2 pi sigma)) (Brackbill, Kothe & Zemach 1992), rho_avg the
    mean of the two phases' densities (of the two lightest with more)."""
    h, sigma = 0.01, 0.0728
    expect = math.sqrt(0.5 * (1000.0 + 1.2) * h**3 / (2 * math.pi * sigma))
    assert capillary_dt(spacing=h, sigma=sigma, densities=(1000.0, 1.2)) == pytest.approx(expect, rel=1e-14)
    assert capillary_dt(spacing=h, sigma=sigma, densities=(1000.0, 1.2, 5000.0)) == pytest.approx(expect, rel=1e-14)
    assert capillary_dt(spacing=h, sigma=sigma, densities=(1000.0, 1.2), safety=0.9) == pytest.approx(0.9 * expect)
    assert capillary_dt(spacing=h, sigma=sigma, densities=1.0) == pytest.approx(
        math.sqrt(h**3 / (2 * math.pi * sigma)))
    assert capillary_dt(spacing=h, sigma=0.0, densities=(1.0, 1.0)) == math.inf
    assert capillary_dt(spacing=np.float32(h), sigma=np.float64(sigma), densities=[1000.0, 1.2]) == \
        pytest.approx(expect, rel=1e-6)
    # a model refuses a step beyond it, naming the limit
    lim = capillary_dt(spacing=h, sigma=sigma, densities=(1000.0, 1.2))
    assert check_dt(0.9 * lim, lim, what="capillary") == 0.9 * lim
    with pytest.raises(StabilityError, match="capillary"):
        check_dt(1.1 * lim, lim, what="capillary")
    # halving h divides the limit by 2^1.5
    assert capillary_dt(spacing=h / 2, sigma=sigma, densities=1.0) == pytest.approx(
        capillary_dt(spacing=h, sigma=sigma, densities=1.0) / 2**1.5)


@pytest.mark.parametrize("kw,word", [(dict(sigma=-1.0), "sigma"), (dict(sigma=float("nan")), "sigma"),
                                     (dict(densities=(1.0, -2.0)), "densities"), (dict(spacing=0.0), "spacing")])
def test_capillary_dt_refuses_bad_input(kw, word):
    args = dict(spacing=0.01, sigma=0.07, densities=(1.0, 1.0)) | kw
    with pytest.raises(InvalidInputError, match=word):
        capillary_dt(**args)


def test_refusals():
    """One phase, an absent phase id, sigma < 0, too few neighbours: clear errors naming them."""
    x, phase, h = droplet_points(2, 4)
    one = ParticleSet.from_numpy(x, phase=np.zeros(len(x), dtype=np.int32), spacing=h, volume=h * h)
    with pytest.raises(InvalidInputError, match="phase: the particles carry one phase"):
        InterfaceGeometry(NeighborList(one, 3 * h))

    def lists(radius):  # a fresh set per list: a list reorders its set
        return NeighborList(ParticleSet.from_numpy(x, phase=phase, spacing=h, volume=h * h), radius * h)

    with pytest.raises(InvalidInputError, match="phase = 7"):
        InterfaceGeometry(lists(3), phase=7)
    geo = InterfaceGeometry(lists(3))
    with pytest.raises(InvalidInputError, match="sigma"):
        geo.csf(-0.1)
    with pytest.raises(TooFewNeighborsError, match="GFDM"):  # the gradient's stencils: 4 neighbours at most
        InterfaceGeometry(lists(0.9))
    # a threshold just below the largest |grad C| h: the few valid normals have no valid neighbours
    top = np.linalg.norm(geo.compute()["gradient"], axis=1).max() * h
    with pytest.raises(TooFewNeighborsError, match="interface curvature of .* band particles"):
        InterfaceGeometry(lists(3), threshold=0.98 * top).compute()


def test_interface_kernels_compile_for_cuda():
    """kernels.interface compiles for CUDA (sm_90 PTX through NVRTC), also on a machine without a
    GPU (as tests/test_cuda_codegen.py does for the other kernel modules)."""
    import tempfile

    import pntwrks_warp.kernels.interface as KI

    with tempfile.TemporaryDirectory() as d:
        assert wp.compile_aot_module(KI, arch=90, use_ptx=True, module_dir=d)


def test_float32_agrees_with_float64():
    """One code path for both precisions: the float32 curvature, normals and band of the circle
    (R/h = 12, jittered) match the float64 ones (band identical; curvature within 1e-3 of 1/R)."""
    outs = [droplet(2, 12, jitter=0.25, support=4.0, dtype=dt)[0].compute(sigma=1.0) for dt in ("float64", "float32")]
    np.testing.assert_array_equal(outs[0]["band"], outs[1]["band"])
    np.testing.assert_array_equal(outs[0]["valid"], outs[1]["valid"])
    np.testing.assert_allclose(outs[1]["curvature"], outs[0]["curvature"], atol=1e-3 / R)
    np.testing.assert_allclose(outs[1]["normals"], outs[0]["normals"], atol=1e-4)


def test_periodic_droplet_across_the_boundary():
    """Minimum image in every sum: a droplet centred on the corner of a periodic box (split over
    four images) has the same curvature, to round-off, as the same droplet centred in the box
    (the particles' positions relative to the centre are the same lattice)."""
    from pntwrks_warp.particles import Domain

    h, m = R / 8, 14  # box of 2 m h = 3.5 R: the droplet is 12 h from its images
    period = 2 * m * h
    ax = -period / 2 + (np.arange(2 * m) + 0.6234) * h
    x = np.stack(np.meshgrid(ax, ax, indexing="ij"), -1).reshape(-1, 2)
    dom = Domain((-period / 2,) * 2, (period / 2,) * 2, (True, True))
    kappas = []
    for c in (np.zeros(2), np.full(2, period / 2)):
        d = x - c
        d -= period * np.round(d / period)
        phase = (np.linalg.norm(d, axis=1) < R).astype(np.int32)
        ps = ParticleSet.from_numpy(x, phase=phase, volume=h * h, spacing=h, domain=dom, dtype="float64")
        out = InterfaceGeometry(NeighborList(ps, 4 * h), smooth=1).compute()
        kappas.append(np.sort(out["curvature"][out["band"] & out["valid"]]))
    assert kappas[0].size > 100
    np.testing.assert_allclose(kappas[1], kappas[0], atol=1e-9)


def test_curvature_smoothing_reduces_the_local_error():
    """The W_ij |grad C_j|-weighted averaging of kappa over the band (4 passes) on the circle
    (R/h = 16, jittered, kappa = 1/R): the near-interface RMS error falls to under half (measured
    0.45 -> 0.17) and the band mean stays within 2 % of 1/R. (A circle's curvature is constant,
    so averaging cannot bias it here; on a general shape it smears kappa over about 2 supports.)"""
    errs = []
    for passes in (0, 4):
        geo, x, h = droplet(2, 16, jitter=0.25, support=4.0, smooth_curvature=passes)
        errs.append(curvature_errors(geo.compute(), x, h, 2))
    assert errs[1]["near_rms"] < 0.5 * errs[0]["near_rms"], errs
    assert abs(errs[1]["weighted_mean_rel"]) < 0.02, errs


def test_adami_density_weighting():
    """Adami et al. 2010's density-weighted pair colour: equal densities give the unweighted
    result (to round-off); a density map must name every phase."""
    x, phase, h = droplet_points(2, 8)

    def geo(**kw):
        ps = ParticleSet.from_numpy(x, phase=phase, volume=h * h, spacing=h, dtype="float64")
        return InterfaceGeometry(NeighborList(ps, 4 * h), method="adami", **kw)

    a, b = geo().compute(sigma=1.0), geo(density={0: 3.0, 1: 3.0}).compute(sigma=1.0)
    np.testing.assert_allclose(a["curvature"], b["curvature"], rtol=1e-12, atol=1e-12)
    c = geo(density={0: 1.0, 1: 1000.0}).compute(sigma=1.0)
    assert np.all(np.isfinite(c["force"])) and not np.allclose(c["gradient"], a["gradient"])
    with pytest.raises(InvalidInputError, match="density must map every phase"):
        geo(density={1: 1000.0})
    with pytest.raises(InvalidInputError, match="method='adami' only"):
        InterfaceGeometry(NeighborList(ParticleSet.from_numpy(x, phase=phase, spacing=h), 4 * h), density={0: 1, 1: 2})
