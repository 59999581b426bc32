"""Static droplet point sets and error measures shared by ``test_interface.py`` and
``benchmarks/bench_interface.py``.

A ball of radius R = 1 (phase 1) in a box of the other phase (phase 0) reaching 4 h past it: a
lattice of spacing h shifted off the centre (0.1234 h per axis, so no particle sits on a symmetry
plane), optionally jittered by a uniform ``[-jitter h, jitter h]`` per axis (seeded). Exact
references: curvature ``(dim - 1) / R`` (1/R for a circle, 2/R for a sphere), inward normal
``-x / |x|``, Laplace jump ``p_in - p_out = sigma (dim - 1) / R``.
"""

import math

import numpy as np

from pntwrks_warp.interface import InterfaceGeometry
from pntwrks_warp.linear import assemble, rhs, solve
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.operators.gfdm import OperatorGFDM
from pntwrks_warp.operators.sph import OperatorSPH
from pntwrks_warp.particles import ParticleSet

R = 1.0


def droplet_points(dim, r_h, jitter=0.0, seed=0, margin=None):
    """``(x (N, dim), phase (N,), h)``: the droplet of the module docstring at R/h = ``r_h``
    (the box reaching ``margin`` past the droplet, default 4 h)."""
    h = R / r_h
    m = 4 * h if margin is None else margin
    ax = np.arange(-(R + m), R + m + 1e-12, h)
    x = np.stack(np.meshgrid(*[ax] * dim, indexing="ij"), -1).reshape(-1, dim) + 0.1234 * h
    if jitter:
        x = x + np.random.default_rng(seed).uniform(-jitter * h, jitter * h, x.shape)
    return x, (np.linalg.norm(x, axis=1) < R).astype(np.int32), h


def droplet(dim, r_h, *, jitter=0.0, support=4.0, method="gfdm", smooth=True, dtype="float64", device="cpu",
            threshold=0.01, seed=0, smooth_curvature=0):
    """``(InterfaceGeometry, x, h)`` on the droplet. ``method``: ``"gfdm"`` (first-order GFDM
    gradient weights), ``"sph"`` (renormalised SPH gradient, Wendland C2) or ``"adami"``. Particle
    volumes h^dim on the lattice, the set's Voronoi estimate on jittered points (the SPH sums of
    the smoothing and of ``"adami"`` use them)."""
    x, phase, h = droplet_points(dim, r_h, jitter, seed)
    ps = ParticleSet.from_numpy(x, phase=phase, volume=None if jitter else h**dim, spacing=h, dtype=dtype,
                                device=device)
    nl = NeighborList(ps, support * h)
    op = {"gfdm": lambda: OperatorGFDM(nl, ("gradient",), order=1), "sph": lambda: OperatorSPH(nl, ("gradient",)),
          "adami": lambda: None}[method]()
    geo = InterfaceGeometry(nl, op, method="adami" if method == "adami" else "operator", smooth=smooth,
                            threshold=threshold, smooth_curvature=smooth_curvature)
    return geo, x, h


def curvature_errors(out, x, h, dim):
    """Relative curvature errors ``kappa / kappa_exact - 1``: max and RMS over the band (particles
    with a curvature), and over the band particles within h of the interface; the band-weighted
    mean ``sum |grad C| kappa / sum |grad C|`` (what the CSF integrates) relative to the exact."""
    exact = (dim - 1) / R
    r = np.linalg.norm(x, axis=1)
    band = out["band"] & out["valid"]
    e = out["curvature"] / exact - 1.0
    near = band & (np.abs(r - R) < h)
    g = np.linalg.norm(out["gradient"], axis=1)
    mean = float(np.sum(g[band] * out["curvature"][band]) / np.sum(g[band]))
    return {"band_particles": int(band.sum()), "max": float(np.abs(e[band]).max()),
            "rms": float(np.sqrt(np.mean(e[band] ** 2))), "near_max": float(np.abs(e[near]).max()),
            "near_rms": float(np.sqrt(np.mean(e[near] ** 2))), "weighted_mean_rel": mean / exact - 1.0}


def normal_errors(out, x, h):
    """Angle [deg] between the normals and the exact inward ``-x/|x|``: max and mean over the
    particles with a valid normal within h of the interface, and max over all valid normals."""
    r = np.linalg.norm(x, axis=1)
    cos = np.sum(out["normals"] * (-x / r[:, None]), axis=1)
    ang = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    near = out["valid"] & (np.abs(r - R) < h)
    return {"near_max_deg": float(ang[near].max()), "near_mean_deg": float(ang[near].mean()),
            "valid_max_deg": float(ang[out["valid"]].max())}


def laplace_jump(force, x, h, dim):
    """``p_in - p_out`` from the CSF force ``F`` (N, dim) [N/m^3]: the integral of ``-F . r^``
    along a radial line through the interface, averaged over all directions by the particle
    quadrature (volume h^dim each): ``1/(2 pi) sum_i V_i (-F_i . r^_i) / r_i`` in 2D and
    ``1/(4 pi) sum_i V_i (-F_i . r^_i) / r_i^2`` in 3D. Also the spread of the line integral over
    directions (RMS over angular sectors, relative), which the angular average hides."""
    r = np.linalg.norm(x, axis=1)
    fr = -np.sum(force * x, axis=1) / r
    w = h**dim * fr / r ** (dim - 1)
    jump = float(np.sum(w) / (2 * math.pi if dim == 2 else 4 * math.pi))
    if dim == 2:  # 16 sectors of 2 pi / 16
        sector = np.floor((np.arctan2(x[:, 1], x[:, 0]) + math.pi) / (2 * math.pi) * 16).astype(int) % 16
        per = np.array([np.sum(w[sector == s]) / (2 * math.pi / 16) for s in range(16)])
    else:  # 6 cones around the axes (the largest |component| of r^)
        ax = np.argmax(np.abs(x), axis=1) * 2 + (np.take_along_axis(x, np.argmax(np.abs(x), axis=1)[:, None], 1)[:, 0] > 0)
        per = np.array([np.sum(w[ax == s]) / (4 * math.pi / 6) for s in range(6)])
    return jump, float(np.sqrt(np.mean((per / jump - 1.0) ** 2)))


def poisson_jump(dim, r_h, *, jitter=0.0, support=4.0, sigma=1.0, margin=0.6, seed=0, smooth_curvature=0):
    """The Laplace jump from a pressure Poisson solve ``lap p = div F`` of the CSF force: p = 0 on
    the outermost layer of a box reaching ``margin`` R past the droplet; the Laplacian and the
    divergence from a second-order GFDM operator on the same lists (the interface from the
    first-order gradient, one smoothing pass); Jacobi-BiCGSTAB. Returns ``(p_in - p_out, rms of p inside / p_in - 1,
    solve info)`` with p_in the mean over r < R/2 and p_out over r > R + (margin R) / 2."""
    x, phase, h = droplet_points(dim, r_h, jitter, seed, margin=margin * R)
    ps = ParticleSet.from_numpy(x, phase=phase, volume=None if jitter else h**dim, spacing=h, dtype="float64")
    nl = NeighborList(ps, support * h)
    geo = InterfaceGeometry(nl, OperatorGFDM(nl, ("gradient",), order=1), smooth=1, smooth_curvature=smooth_curvature)
    lap = OperatorGFDM(nl, ("gradient", "laplacian"), order=2)
    geo._compute()
    geo.check()
    div_f = lap._divergence(geo._csf(sigma))
    xi = ps.x.numpy()[:, :dim].astype(np.float64)
    lo, hi = x.min(axis=0), x.max(axis=0)  # the outermost layer on every side
    bc = np.flatnonzero(np.any((xi < lo + 0.5 * h) | (xi > hi - 0.5 * h), axis=1))
    p, info = solve(assemble(lap, bc_rows=bc), rhs(div_f, bc, 0.0))
    p = p.numpy()
    r = np.linalg.norm(xi, axis=1)
    inside, outside = r < 0.5 * R, r > R + 0.5 * margin * R
    p_in = float(p[inside].mean())
    jump = p_in - float(p[outside].mean())
    return jump, float(np.sqrt(np.mean((p[inside] / p_in - 1.0) ** 2))), info
