"""Weakly-compressible SPH (WCSPH) fluid-fluid interaction, one thread per particle.

With x_ij = x_i - x_j, v_ij = v_i - v_j, r = |x_ij| < R and grad_i W_ij = W'(r) x_ij / r:

  Tait equation of state     p_i = B ((rho_i / rho0)^7 - 1),  B = c0^2 rho0 / 7   (Monaghan 1994)
  continuity                 d rho_i/dt = sum_j m_j v_ij . grad_i W_ij
  momentum                   d v_i/dt = -sum_j m_j (p_i/rho_i^2 + p_j/rho_j^2 + Pi_ij) grad_i W_ij + g
  artificial viscosity       Pi_ij = -alpha c0 h min(v_ij . x_ij, 0) / ((r^2 + 0.01 h^2) rho_bar_ij),
                             rho_bar_ij = (rho_i + rho_j) / 2                      (Monaghan 1992, beta = 0)

The pressure term is pairwise antisymmetric, so sum_i m_i dv_i/dt = g sum_i m_i to round-off.

:func:`make_wcsph_kernels` builds, for one (dim, dtype, smoothing kernel, EOS mode, fast math),
the variants:

- ``csr_*``: loop over stored CSR rows (``NeighborList.offsets/indices``; rows built with a skin
  are filtered by R here), thread i = particle i (particles are kept in cell order);
- ``grid_*``: on-the-fly ``wp.hash_grid_query`` on a grid of cell width R, threads in cell order
  through ``hash_grid_point_id``; candidates are filtered by R;
- ``*_fused`` computes continuity and momentum in one neighbour pass; ``*_continuity`` and
  ``*_momentum`` are the two separate passes;
- ``csr_packed``: ``csr_fused`` over per-particle records packed by ``pack`` into two vec4
  arrays, (x, m) and (v, rho): a neighbour's data then sits in 2 cache sectors, not 5.

EOS mode "stored": an ``eos`` launch writes p and the interaction gathers p_j; "inline": the
interaction evaluates p_j from rho_j (a few multiplies instead of a load, and one launch less).
Every kernel takes ``start`` first (see :func:`pntwrks_warp.runtime.launch`).
"""

import functools
import types

import warp as wp

from .common import VEC3, min_image
from .smoothing import cubic_spline, cubic_spline_dr, wendland_c2, wendland_c2_dr

#: Smoothing-kernel name -> dW/dr (both written with the support radius R).
KERNEL_DR = {"cubic_spline": cubic_spline_dr, "wendland_c2": wendland_c2_dr}
KERNEL_W = {"cubic_spline": cubic_spline, "wendland_c2": wendland_c2}
EOS_MODES = ("stored", "inline")


@functools.cache
def pair_funcs(dim: int, dtype, kernel: str = "cubic_spline"):
    """The pair terms shared by the interaction's variants and the full model
    (:func:`make_wcsph_model_kernels`): ``tait(rho, rho0, B)``, ``grad_kernel(x_ij, r2, R)``
    (grad_i W_ij), ``momentum_coeff(...)`` (p_i/rho_i^2 + p_j/rho_j^2 + Pi_ij) and ``w(r, R)``."""
    s = dtype
    vec = VEC3[dtype]
    dwdr = KERNEL_DR[kernel]
    wfun = KERNEL_W[kernel]

    @wp.func
    def tait(rho: s, rho0: s, B: s):
        q = rho / rho0
        q3 = q * q * q
        return B * (q3 * q3 * q - s(1.0))  # q^7 by multiplies: cheaper than pow, same to round-off

    @wp.func
    def grad_kernel(x_ij: vec, r2: s, support: s):
        r = wp.sqrt(r2)
        return x_ij * (dwdr(r, support, dim) / r)

    @wp.func
    def kernel_value(r: s, support: s):
        return wfun(r, support, dim)

    @wp.func
    def momentum_coeff(a_i: s, rho_i: s, p_j: s, rho_j: s, v_ij: vec, x_ij: vec, r2: s, c_visc: s, eps_h2: s):
        """m_j-less factor of grad_i W_ij: p_i/rho_i^2 + p_j/rho_j^2 + Pi_ij."""
        vx = wp.min(wp.dot(v_ij, x_ij), s(0.0))
        visc = -c_visc * vx / ((r2 + eps_h2) * s(0.5) * (rho_i + rho_j))
        return a_i + p_j / (rho_j * rho_j) + visc

    return types.SimpleNamespace(tait=tait, grad_kernel=grad_kernel, momentum_coeff=momentum_coeff, w=kernel_value)


@functools.cache
def make_wcsph_kernels(dim: int, dtype, kernel: str = "cubic_spline", eos: str = "stored", fast_math: bool = False):
    """Kernels of one configuration, all in one Warp module (one compilation).

    Returns an object with attributes ``eos``, ``pack``, ``csr_fused``, ``csr_packed``,
    ``csr_continuity``, ``csr_momentum``, ``grid_fused``, ``grid_continuity``, ``grid_momentum``,
    ``vec4`` and ``module``. Shared arguments, in order, after the neighbour source
    (``offsets, indices`` or ``grid``): ``x, v, rho, p, mass`` (``csr_packed``: ``xm, vr, p``),
    ``period, support, c_visc = alpha c0 h, eps_h2 = 0.01 h^2, rho0, B``; then ``gravity`` and
    the outputs. ``p`` is not read with ``eos="inline"``. ``fast_math`` compiles the module
    with CUDA fast math (approximate division and square root; no effect on the CPU).
    """
    if dim not in (2, 3) or dtype not in VEC3 or kernel not in KERNEL_DR or eos not in EOS_MODES:
        raise ValueError(f"unsupported WCSPH configuration {(dim, dtype, kernel, eos)}")
    s = dtype
    vec = VEC3[dtype]
    vec4 = wp.types.vector(length=4, dtype=dtype)
    inline = eos == "inline"
    module = f"pntwrks_wcsph_{dim}d_{dtype.__name__}_{kernel}_{eos}" + ("_fastmath" if fast_math else "")
    wp.get_module(module).options["fast_math"] = bool(fast_math)

    F = pair_funcs(dim, dtype, kernel)
    tait, grad_kernel, momentum_coeff = F.tait, F.grad_kernel, F.momentum_coeff

    @wp.func
    def pressure(p: wp.array(dtype=s), j: int, rho_j: s, rho0: s, B: s):
        """p_j: evaluated from rho_j ("inline") or gathered ("stored")."""
        if wp.static(inline):
            return tait(rho_j, rho0, B)
        return p[j]

    @wp.kernel(module=module)
    def eos_kernel(start: int, rho: wp.array(dtype=s), rho0: s, B: s, p: wp.array(dtype=s)):
        i = wp.tid() + start
        p[i] = tait(rho[i], rho0, B)

    # ---------------------------------------------------------------- one body per pair term
    # The CSR and hash-grid kernels differ only in how they walk i's neighbours j; what they do
    # with i and with each pair is here once.
    @wp.func
    def own_state(i: int, x: wp.array(dtype=vec), v: wp.array(dtype=vec), rho: wp.array(dtype=s),
                  p: wp.array(dtype=s), rho0: s, B: s):
        """x_i, v_i, rho_i and a_i = p_i / rho_i^2."""
        rho_i = rho[i]
        return x[i], v[i], rho_i, pressure(p, i, rho_i, rho0, B) / (rho_i * rho_i)

    @wp.func
    def fused_terms(d: s, acc: vec, x_ij: vec, r2: s, v_ij: vec, m_j: s, rho_j: s, p_j: s, rho_i: s, a_i: s,
                    support: s, c_visc: s, eps_h2: s):
        """d + m_j v_ij . grad_i W_ij and acc - m_j (p_i/rho_i^2 + p_j/rho_j^2 + Pi_ij) grad_i W_ij."""
        gw = grad_kernel(x_ij, r2, support)
        d += m_j * wp.dot(v_ij, gw)
        c = momentum_coeff(a_i, rho_i, p_j, rho_j, v_ij, x_ij, r2, c_visc, eps_h2)
        acc -= (m_j * c) * gw
        return d, acc

    @wp.func
    def fused_pair(j: int, xi: vec, vi: vec, rho_i: s, a_i: s, x: wp.array(dtype=vec), v: wp.array(dtype=vec),
                   rho: wp.array(dtype=s), p: wp.array(dtype=s), mass: wp.array(dtype=s), period: vec, support: s,
                   r_max2: s, c_visc: s, eps_h2: s, rho0: s, B: s, d: s, acc: vec):
        """Neighbour j's continuity and momentum terms added to d and acc (none beyond R)."""
        x_ij = min_image(xi - x[j], period)
        r2 = wp.dot(x_ij, x_ij)
        if r2 < r_max2 and r2 > s(0.0):
            rho_j = rho[j]
            d, acc = fused_terms(d, acc, x_ij, r2, vi - v[j], mass[j], rho_j, pressure(p, j, rho_j, rho0, B), rho_i,
                                 a_i, support, c_visc, eps_h2)
        return d, acc

    @wp.func
    def continuity_pair(j: int, xi: vec, vi: vec, x: wp.array(dtype=vec), v: wp.array(dtype=vec),
                        mass: wp.array(dtype=s), period: vec, support: s, r_max2: s, d: s):
        """d + m_j v_ij . grad_i W_ij (d beyond R)."""
        x_ij = min_image(xi - x[j], period)
        r2 = wp.dot(x_ij, x_ij)
        if r2 < r_max2 and r2 > s(0.0):
            d += mass[j] * wp.dot(vi - v[j], grad_kernel(x_ij, r2, support))
        return d

    @wp.func
    def momentum_pair(j: int, xi: vec, vi: vec, rho_i: s, a_i: s, x: wp.array(dtype=vec), v: wp.array(dtype=vec),
                      rho: wp.array(dtype=s), p: wp.array(dtype=s), mass: wp.array(dtype=s), period: vec,
                      support: s, r_max2: s, c_visc: s, eps_h2: s, rho0: s, B: s, acc: vec):
        """acc - m_j (p_i/rho_i^2 + p_j/rho_j^2 + Pi_ij) grad_i W_ij (acc beyond R)."""
        x_ij = min_image(xi - x[j], period)
        r2 = wp.dot(x_ij, x_ij)
        if r2 < r_max2 and r2 > s(0.0):
            rho_j = rho[j]
            c = momentum_coeff(a_i, rho_i, pressure(p, j, rho_j, rho0, B), rho_j, vi - v[j], x_ij, r2, c_visc, eps_h2)
            acc -= (mass[j] * c) * grad_kernel(x_ij, r2, support)
        return acc

    # ---------------------------------------------------------------- stored CSR lists
    @wp.kernel(module=module)
    def csr_fused(
        start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int),
        x: wp.array(dtype=vec), v: wp.array(dtype=vec), rho: wp.array(dtype=s), p: wp.array(dtype=s),
        mass: wp.array(dtype=s), period: vec, support: s, c_visc: s, eps_h2: s, rho0: s, B: s,
        gravity: vec, drho: wp.array(dtype=s), dv: wp.array(dtype=vec),
    ):
        i = wp.tid() + start
        xi, vi, rho_i, a_i = own_state(i, x, v, rho, p, rho0, B)
        r_max2 = support * support
        d = s(0.0)
        acc = vec()
        k = offsets[i]
        k_end = offsets[i + 1]
        while k < k_end:
            d, acc = fused_pair(indices[k], xi, vi, rho_i, a_i, x, v, rho, p, mass, period, support, r_max2, c_visc,
                                eps_h2, rho0, B, d, acc)
            k += 1
        drho[i] = d
        dv[i] = acc + gravity

    @wp.kernel(module=module)
    def pack(start: int, x: wp.array(dtype=vec), v: wp.array(dtype=vec), rho: wp.array(dtype=s),
             mass: wp.array(dtype=s), xm: wp.array(dtype=vec4), vr: wp.array(dtype=vec4)):
        i = wp.tid() + start
        xi = x[i]
        vi = v[i]
        xm[i] = vec4(xi[0], xi[1], xi[2], mass[i])
        vr[i] = vec4(vi[0], vi[1], vi[2], rho[i])

    @wp.kernel(module=module)
    def csr_packed(
        start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int),
        xm: wp.array(dtype=vec4), vr: wp.array(dtype=vec4), p: wp.array(dtype=s),
        period: vec, support: s, c_visc: s, eps_h2: s, rho0: s, B: s,
        gravity: vec, drho: wp.array(dtype=s), dv: wp.array(dtype=vec),
    ):
        i = wp.tid() + start
        a = xm[i]
        b = vr[i]
        xi = vec(a[0], a[1], a[2])
        vi = vec(b[0], b[1], b[2])
        rho_i = b[3]
        a_i = pressure(p, i, rho_i, rho0, B) / (rho_i * rho_i)
        r_max2 = support * support
        d = s(0.0)
        acc = vec()
        k = offsets[i]
        k_end = offsets[i + 1]
        while k < k_end:
            j = indices[k]
            aj = xm[j]
            x_ij = min_image(xi - vec(aj[0], aj[1], aj[2]), period)
            r2 = wp.dot(x_ij, x_ij)
            if r2 < r_max2 and r2 > s(0.0):  # the second record only for a neighbour within R
                bj = vr[j]
                rho_j = bj[3]
                d, acc = fused_terms(d, acc, x_ij, r2, vi - vec(bj[0], bj[1], bj[2]), aj[3], rho_j,
                                     pressure(p, j, rho_j, rho0, B), rho_i, a_i, support, c_visc, eps_h2)
            k += 1
        drho[i] = d
        dv[i] = acc + gravity

    @wp.kernel(module=module)
    def csr_continuity(
        start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int),
        x: wp.array(dtype=vec), v: wp.array(dtype=vec), mass: wp.array(dtype=s), period: vec, support: s,
        drho: wp.array(dtype=s),
    ):
        i = wp.tid() + start
        xi = x[i]
        vi = v[i]
        r_max2 = support * support
        d = s(0.0)
        k = offsets[i]
        k_end = offsets[i + 1]
        while k < k_end:
            d = continuity_pair(indices[k], xi, vi, x, v, mass, period, support, r_max2, d)
            k += 1
        drho[i] = d

    @wp.kernel(module=module)
    def csr_momentum(
        start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int),
        x: wp.array(dtype=vec), v: wp.array(dtype=vec), rho: wp.array(dtype=s), p: wp.array(dtype=s),
        mass: wp.array(dtype=s), period: vec, support: s, c_visc: s, eps_h2: s, rho0: s, B: s,
        gravity: vec, dv: wp.array(dtype=vec),
    ):
        i = wp.tid() + start
        xi, vi, rho_i, a_i = own_state(i, x, v, rho, p, rho0, B)
        r_max2 = support * support
        acc = vec()
        k = offsets[i]
        k_end = offsets[i + 1]
        while k < k_end:
            acc = momentum_pair(indices[k], xi, vi, rho_i, a_i, x, v, rho, p, mass, period, support, r_max2, c_visc,
                                eps_h2, rho0, B, acc)
            k += 1
        dv[i] = acc + gravity

    # ---------------------------------------------------------------- on-the-fly hash-grid queries
    @wp.kernel(module=module)
    def grid_fused(
        start: int, grid: wp.uint64,
        x: wp.array(dtype=vec), v: wp.array(dtype=vec), rho: wp.array(dtype=s), p: wp.array(dtype=s),
        mass: wp.array(dtype=s), period: vec, support: s, c_visc: s, eps_h2: s, rho0: s, B: s,
        gravity: vec, drho: wp.array(dtype=s), dv: wp.array(dtype=vec),
    ):
        i = wp.hash_grid_point_id(grid, wp.tid() + start)
        xi, vi, rho_i, a_i = own_state(i, x, v, rho, p, rho0, B)
        r_max2 = support * support
        d = s(0.0)
        acc = vec()
        for j in wp.hash_grid_query(grid, xi, support):
            d, acc = fused_pair(j, xi, vi, rho_i, a_i, x, v, rho, p, mass, period, support, r_max2, c_visc, eps_h2,
                                rho0, B, d, acc)
        drho[i] = d
        dv[i] = acc + gravity

    @wp.kernel(module=module)
    def grid_continuity(
        start: int, grid: wp.uint64,
        x: wp.array(dtype=vec), v: wp.array(dtype=vec), mass: wp.array(dtype=s), period: vec, support: s,
        drho: wp.array(dtype=s),
    ):
        i = wp.hash_grid_point_id(grid, wp.tid() + start)
        xi = x[i]
        vi = v[i]
        r_max2 = support * support
        d = s(0.0)
        for j in wp.hash_grid_query(grid, xi, support):
            d = continuity_pair(j, xi, vi, x, v, mass, period, support, r_max2, d)
        drho[i] = d

    @wp.kernel(module=module)
    def grid_momentum(
        start: int, grid: wp.uint64,
        x: wp.array(dtype=vec), v: wp.array(dtype=vec), rho: wp.array(dtype=s), p: wp.array(dtype=s),
        mass: wp.array(dtype=s), period: vec, support: s, c_visc: s, eps_h2: s, rho0: s, B: s,
        gravity: vec, dv: wp.array(dtype=vec),
    ):
        i = wp.hash_grid_point_id(grid, wp.tid() + start)
        xi, vi, rho_i, a_i = own_state(i, x, v, rho, p, rho0, B)
        r_max2 = support * support
        acc = vec()
        for j in wp.hash_grid_query(grid, xi, support):
            acc = momentum_pair(j, xi, vi, rho_i, a_i, x, v, rho, p, mass, period, support, r_max2, c_visc, eps_h2,
                                rho0, B, acc)
        dv[i] = acc + gravity

    return types.SimpleNamespace(
        module=wp.get_module(module), vec4=vec4, eos=eos_kernel, pack=pack, csr_fused=csr_fused,
        csr_packed=csr_packed, csr_continuity=csr_continuity, csr_momentum=csr_momentum, grid_fused=grid_fused,
        grid_continuity=grid_continuity, grid_momentum=grid_momentum)
