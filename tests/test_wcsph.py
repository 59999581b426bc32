"""WCSPH fluid-fluid interaction: every variant against a NumPy/cKDTree reference, against each
other, and the conservation and rest-state properties of the pairwise form.

Reference (kernels/wcsph.py): p = B((rho/rho0)^7 - 1), d rho_i/dt = sum_j m_j v_ij . grad_i W_ij,
dv_i/dt = -sum_j m_j (p_i/rho_i^2 + p_j/rho_j^2 + Pi_ij) grad_i W_ij + g, Monaghan's Pi_ij.
Tolerances are relative to the sum of absolute pair contributions of each particle (the scale
the rounding error grows with; for the pressure, B (rho/rho0)^7 before the -B cancels):
float64 1e-14, float32 2e-6 (about 16 ulp; measured on the CPU: 9e-16 and 4e-7).
"""

import tempfile

import numpy as np
import pytest
import warp as wp
from pntwrks_warp.kernels.wcsph import make_wcsph_kernels
from scipy.spatial import cKDTree

from pntwrks_warp.errors import InvalidInputError
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.particles import Domain, ParticleSet
from pntwrks_warp.wcsph import VARIANTS, WCSPHInteraction

N = 2000
RHO0, C0, ALPHA = 1000.0, 10.0, 0.1
TOL = {"float32": 2e-6, "float64": 1e-14}


def dwdr_numpy(r, R, dim, kernel):
    if kernel == "cubic_spline":
        h = 0.5 * R
        q = r / h
        sigma = {2: 10.0 / (7.0 * np.pi * h * h), 3: 1.0 / (np.pi * h**3)}[dim]
        return sigma / h * np.where(q < 1, -3 * q + 2.25 * q * q, np.where(q < 2, -0.75 * (2 - q) ** 2, 0.0))
    q = r / R
    sigma = {2: 7.0 / (np.pi * R * R), 3: 21.0 / (2.0 * np.pi * R**3)}[dim]
    return np.where(q < 1, -20.0 * sigma / R * q * (1 - q) ** 3, 0.0)


def reference(x, v, rho, m, R, dim, kernel, g):
    """Rates and, per particle, the sum of absolute pair terms (error scale)."""
    n = x.shape[0]
    pairs = cKDTree(x[:, :dim]).query_pairs(R, output_type="ndarray")
    i = np.concatenate([pairs[:, 0], pairs[:, 1]])
    j = np.concatenate([pairs[:, 1], pairs[:, 0]])
    x_ij, v_ij = x[i] - x[j], v[i] - v[j]
    r2 = np.einsum("ka,ka->k", x_ij, x_ij)
    keep = (r2 < R * R) & (r2 > 0)
    i, j, x_ij, v_ij, r2 = i[keep], j[keep], x_ij[keep], v_ij[keep], r2[keep]
    r = np.sqrt(r2)
    gw = x_ij * (dwdr_numpy(r, R, dim, kernel) / r)[:, None]
    B = C0**2 * RHO0 / 7.0
    p = B * ((rho / RHO0) ** 7 - 1.0)
    h = 0.5 * R
    visc = -ALPHA * C0 * h * np.minimum(np.einsum("ka,ka->k", v_ij, x_ij), 0.0) / (
        (r2 + 0.01 * h * h) * 0.5 * (rho[i] + rho[j]))
    cont = m[j] * np.einsum("ka,ka->k", v_ij, gw)
    coef = m[j] * (p[i] / rho[i] ** 2 + p[j] / rho[j] ** 2 + visc)
    drho = np.bincount(i, cont, minlength=n)
    drho_scale = np.bincount(i, np.abs(cont), minlength=n)
    dv = np.stack([-np.bincount(i, coef * gw[:, a], minlength=n) for a in range(3)], axis=1) + g
    # p = B q^7 - B cancels: its rounding scales with B q^7, not with p
    big = m[j] * (B * (rho[i] / RHO0) ** 7 / rho[i] ** 2 + B * (rho[j] / RHO0) ** 7 / rho[j] ** 2 + np.abs(visc))
    dv_scale = np.bincount(i, big * np.linalg.norm(gw, axis=1), minlength=n) + np.linalg.norm(g)
    return drho, dv, drho_scale, dv_scale


def setup(dim, dtype, device, seed=0, still=False):
    rng = np.random.default_rng(seed)
    pts = rng.random((N, dim))
    R = 2.4 * N ** (-1.0 / dim)
    mass = RHO0 * N ** (-1.0)
    ps = ParticleSet.from_numpy(pts, domain=Domain((0.0,) * dim, (1.0,) * dim, (False,) * dim), mass=mass,
                                device=device, dtype=dtype)
    nl = NeighborList(ps, R)
    n = ps.n
    v = np.zeros((n, 3))
    rho = np.full(n, RHO0)
    if not still:
        v[:, :dim] = rng.normal(scale=0.5, size=(n, dim))
        rho *= 1.0 + 0.01 * rng.normal(size=n)
    npf = np.float64 if dtype == "float64" else np.float32
    v, rho = v.astype(npf), rho.astype(npf)
    g = np.zeros(3)
    g[dim - 1] = -9.81
    arrays = (wp.array(v, dtype=ps.x.dtype, device=device), wp.array(rho, dtype=ps.dtype, device=device))
    host = (ps.x.numpy().astype(np.float64), v.astype(np.float64), rho.astype(np.float64),
            ps.mass.numpy().astype(np.float64))
    return ps, nl, R, g, arrays, host


def run(ps, nl, R, g, arrays, variant, eos="stored", kernel="cubic_spline", fast_math=False):
    sph = WCSPHInteraction(ps, R, neighbors=nl, variant=variant, eos=eos, kernel=kernel, rho0=RHO0, c0=C0,
                           alpha=ALPHA, gravity=g[: ps.dim], fast_math=fast_math)
    drho, dv = sph.compute(*arrays)
    return drho.numpy().astype(np.float64), dv.numpy().astype(np.float64), sph


def check(ours, ref, dtype):
    drho, dv = ours
    rd, rv, sd, sv = ref
    tol = TOL[dtype]
    assert np.all(np.abs(drho - rd) <= tol * sd + 1e-30), np.max(np.abs(drho - rd) / sd)
    assert np.all(np.linalg.norm(dv - rv, axis=1) <= tol * sv), np.max(np.linalg.norm(dv - rv, axis=1) / sv)


def reference_check(dim, dtype, device, kernel):
    ps, nl, R, g, arrays, (x, v, rho, m) = setup(dim, dtype, device)
    ref = reference(x, v, rho, m, R, dim, kernel, g)
    assert nl.nnz / ps.n > (15 if dim == 2 else 40)  # ~18 / ~58 in the bulk, fewer at the walls
    drho, dv, _ = run(ps, nl, R, g, arrays, "csr_fused", kernel=kernel)
    check((drho, dv), ref, dtype)
    assert np.abs(ref[0]).max() > 0 and np.abs(ref[1] - g).max() > 0  # not a trivial case


def test_against_numpy_reference(dim, dtype, device):
    reference_check(dim, dtype, device, "cubic_spline")


@pytest.mark.parametrize("dim,dtype", [(2, "float64"), (3, "float32")])  # one module each: compile time
def test_wendland_against_numpy_reference(dim, dtype, device):
    reference_check(dim, dtype, device, "wendland_c2")


def test_variants_agree(dim, dtype, device):
    ps, nl, R, g, arrays, (x, v, rho, m) = setup(dim, dtype, device, seed=1)
    ref = reference(x, v, rho, m, R, dim, "cubic_spline", g)
    base = run(ps, nl, R, g, arrays, "csr_fused")[:2]
    for variant in VARIANTS:
        for eos in ("stored", "inline"):
            ours = run(ps, nl, R, g, arrays, variant, eos)[:2]
            check(ours, ref, dtype)
            # same neighbour order (hash-cell order) in lists and grid queries: same sums
            check(ours, (*base, *ref[2:]), dtype)


def test_fast_math_within_float32_tolerance(device):
    if device == "cpu":
        pytest.skip("fast math changes CUDA code only")
    ps, nl, R, g, arrays, (x, v, rho, m) = setup(3, "float32", device, seed=4)
    ref = reference(x, v, rho, m, R, 3, "cubic_spline", g)
    for variant in ("csr_fused", "csr_packed"):
        check(run(ps, nl, R, g, arrays, variant, "inline", fast_math=True)[:2], ref, "float32")


def test_momentum_conservation(dim, dtype, device):
    ps, nl, R, g, arrays, (x, v, rho, m) = setup(dim, dtype, device, seed=2)
    _, _, _, sv = reference(x, v, rho, m, R, dim, "cubic_spline", g)
    for variant in ("csr_fused", "csr_packed", "grid_split"):
        _, dv, _ = run(ps, nl, R, g, arrays, variant)
        total = (m[:, None] * dv).sum(axis=0)
        expect = m.sum() * g
        # pair terms cancel: the residue is rounding (measured 1e-9 / 2e-17 of the summed magnitudes)
        assert np.all(np.abs(total - expect) <= 1e-2 * TOL[dtype] * (m * sv).sum()), (total, expect)


def test_rest_state(dim, dtype, device):
    ps, nl, R, g, arrays, _ = setup(dim, dtype, device, still=True)
    for variant in ("csr_fused", "csr_split", "csr_packed", "grid_fused"):
        drho, dv, sph = run(ps, nl, R, g, arrays, variant)
        assert np.all(drho == 0.0)  # v_ij = 0 exactly
        # rho = rho0: p = 0, Pi = 0, so only gravity remains
        np.testing.assert_array_equal(dv, np.broadcast_to(g.astype(dtype), dv.shape))
    np.testing.assert_array_equal(sph.p.numpy(), 0.0)


def test_skin_rows_filtered(device):
    """Lists built with a skin hold pairs beyond R; the kernel must ignore them."""
    ps, nl, R, g, arrays, (x, v, rho, m) = setup(3, "float64", device, seed=3)
    wide = NeighborList(ps, R, skin=0.3 * R, reorder=False)
    assert wide.nnz > 1.5 * nl.nnz
    a = run(ps, nl, R, g, arrays, "csr_fused")[:2]
    b = run(ps, wide, R, g, arrays, "csr_fused")[:2]
    check(b, (*a, *reference(x, v, rho, m, R, 3, "cubic_spline", g)[2:]), "float64")


def test_invalid_arguments():
    ps, nl, R, _, arrays, _ = setup(2, "float32", "cpu")
    with pytest.raises(InvalidInputError, match="variant"):
        WCSPHInteraction(ps, R, neighbors=nl, variant="fast")
    with pytest.raises(InvalidInputError, match="NeighborList"):
        WCSPHInteraction(ps, R, variant="csr_fused")
    with pytest.raises(InvalidInputError, match="less than the support"):
        WCSPHInteraction(ps, 2 * R, neighbors=nl)
    with pytest.raises(InvalidInputError, match="gravity"):
        WCSPHInteraction(ps, R, neighbors=nl, gravity=(0.0, 0.0, -9.81))
    per = ParticleSet.from_numpy(np.random.default_rng(0).random((100, 2)),
                                 domain=Domain((0.0, 0.0), (1.0, 1.0), (True, False)))
    with pytest.raises(InvalidInputError, match="periodic"):
        WCSPHInteraction(per, 0.3, variant="grid_fused")
    sph = WCSPHInteraction(ps, R, neighbors=nl)
    with pytest.raises(InvalidInputError, match="rho"):
        sph.compute(arrays[0], wp.zeros(ps.n, dtype=wp.float64))


@pytest.mark.parametrize("dim,dtype,kernel,eos,fast_math", [(3, wp.float32, "cubic_spline", "stored", False),
                                                            (2, wp.float64, "wendland_c2", "inline", False),
                                                            (3, wp.float32, "cubic_spline", "inline", True)])
def test_kernels_compile_for_cuda(dim, dtype, kernel, eos, fast_math):
    """CUDA code generation (sm_90 PTX through NVRTC) without a GPU, as tests/test_cuda_codegen.py."""
    module = make_wcsph_kernels(dim, dtype, kernel, eos, fast_math).module
    with tempfile.TemporaryDirectory() as d:
        assert wp.compile_aot_module(module, arch=90, use_ptx=True, module_dir=d)
