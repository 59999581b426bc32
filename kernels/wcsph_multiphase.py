"""Kernels of the multiphase WCSPH model (:mod:`pntwrks_warp.models.wcsph` with ``physics.densities``):
several fluids told apart by the particles' ``phase`` id k, each with its rest density rho0_k,
Tait constants B_k = c_k^2 rho0_k / gamma_k, gamma_k, dynamic viscosity eta_k = rho0_k nu_k, and a
common background pressure p_b. Per-phase constants come as small arrays indexed by phase id.
The single-phase model keeps its own kernels (:mod:`pntwrks_warp.kernels.wcsph_model`): one fluid
pays nothing for these. The density gradient, the continuity's walk and the watch are one body
with the single-phase kernels (:func:`~pntwrks_warp.kernels.wcsph_model.model_pair_funcs`, the
phase filter a compile-time switch); EOS, wall state and momentum differ in their formulas. With V_i = m_i / rho_i (the particle's volume, 1 / sum_j W_ij in the
number-density view), x_ij = x_i - x_j, r = |x_ij| < R, grad_i W_ij = W'(r) x_ij / r:

  EOS          p_i = B_k ((rho_i / rho0_k)^gamma_k - 1) + p_b
  continuity   d rho_i/dt = m_i sum_j v_ij . grad_i W_ij + delta h c_k D_i
               (Hu & Adams 2006, J. Comput. Phys. 213:844: the time derivative of the number
               density sigma_i = sum_j W_ij times m_i, so that a particle's rate does not depend on
               its neighbours' masses: valid across a density jump, where m_j v_ij . grad W_ij
               of the single-phase form would let a water neighbour compress an air particle
               1000x too fast)
  delta-SPH    D_i as in :mod:`~pntwrks_warp.kernels.wcsph_model` (Molteni & Colagrossi 2009,
               Antuono et al. 2010, Fourtakas et al. 2019 with phase k's rho0_k, B_k, gamma_k), its
               sums over the neighbours j of the same phase only: no density is diffused across
               the interface (where rho jumps by design)
  momentum     d v_i/dt = -(1/m_i) sum_j (V_i^2 + V_j^2) (p~_ij + q_ij) grad_i W_ij
                          + (1/m_i) sum_j eta_ij (V_i^2 + V_j^2) (x_ij . grad_i W_ij) / (r^2 + 0.01 h^2) v_ij + g
               p~_ij = (rho_j p_i + rho_i p_j) / (rho_i + rho_j)  (the density-weighted inter-particle
               pressure), eta_ij = 2 eta_i eta_j / (eta_i + eta_j) (harmonic, so the interface's
               shear stress is continuous): the inter-particle-averaged form of Hu & Adams (2006),
               with p~_ij of Hu & Adams (2007, J. Comput. Phys. 227:264) and Adami, Hu & Adams
               (2013, J. Comput. Phys. 241:292). The force on i is a volume-weighted pressure
               difference divided by m_i: the light phase beside the heavy one sees the pressure
               gradient, not the heavy phase's mass. q_ij = -(rho_i rho_j / (rho_i + rho_j))
               (alpha h c_ij) min(v_ij . x_ij, 0) / (r^2 + 0.01 h^2), c_ij = (c_i + c_j) / 2:
               Monaghan's artificial viscosity recast as a pair pressure (for one fluid it is
               exactly Monaghan's m_j Pi_ij term).
  walls        p_w,k from the fluid of phase k around it as in the single-phase model (Adami, Hu &
               Adams 2012, with the hydrostatic term), one per phase; in the momentum of a fluid
               particle i of phase k the wall is a particle of phase k at p_w = p_w,k:
               rho_w = rho0_k ((p_w - p_b) / B_k + 1)^(1/gamma_k), V_w = m_i / rho_w, eta_w = eta_k.

Every kernel takes ``start`` first (see :func:`pntwrks_warp.runtime.launch`).
"""

import functools
import types

import warp as wp

from .common import VEC3, min_image
from .wcsph import KERNEL_DR, pair_funcs
from .wcsph_model import model_pair_funcs


@functools.cache
def make_wcsph_multiphase_kernels(dim: int, dtype, kernel: str = "wendland_c2", fast_math: bool = False):
    """The multiphase kernels for one (dim, dtype, smoothing kernel), in one Warp module: ``eos``,
    ``wall_state``, ``density_gradient``, ``continuity``, ``momentum``, ``kick_watch`` (``fast_math``:
    CUDA fast math, as :func:`~pntwrks_warp.kernels.wcsph_model.make_wcsph_model_kernels`)."""
    if dim not in (2, 3) or dtype not in VEC3 or kernel not in KERNEL_DR:
        raise ValueError(f"unsupported multiphase WCSPH configuration {(dim, dtype, kernel)}")
    s = dtype
    vec = VEC3[dtype]
    F = pair_funcs(dim, dtype, kernel)
    M = model_pair_funcs(dim, dtype, kernel, True)
    module = f"pntwrks_wcsph_multiphase_{dim}d_{dtype.__name__}_{kernel}" + ("_fastmath" if fast_math else "")
    wp.get_module(module).options["fast_math"] = bool(fast_math)

    @wp.func
    def tait_density(p: s, rho0: s, B: s, inv_gamma: s, p_b: s):
        """Inverse Tait EOS rho0 ((p - p_b)/B + 1)^(1/gamma) (floored at 1e-3 rho0)."""
        return rho0 * wp.pow(wp.max((p - p_b) / B + s(1.0), s(1e-3)), inv_gamma)

    @wp.kernel(module=module)
    def eos(start: int, tags: wp.array(dtype=int), wall: int, phase: wp.array(dtype=wp.int32),
            rho: wp.array(dtype=s), rho0: wp.array(dtype=s), B: wp.array(dtype=s), gamma: wp.array(dtype=s),
            p_b: s, clamp: int, p: wp.array(dtype=s)):
        """Tait pressure of each fluid particle with its phase's constants (clamped at 0 with ``clamp``)."""
        i = wp.tid() + start
        if tags[i] != wall:
            k = phase[i]
            pi = B[k] * (wp.pow(rho[i] / rho0[k], gamma[k]) - s(1.0)) + p_b
            if clamp != 0:
                pi = wp.max(pi, s(0.0))
            p[i] = pi

    @wp.kernel(module=module)
    def wall_state(start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int), x: wp.array(dtype=vec),
                   v: wp.array(dtype=vec), rho: wp.array(dtype=s), p: wp.array(dtype=s), tags: wp.array(dtype=int),
                   wall: int, phase: wp.array(dtype=wp.int32), n_phases: int, period: vec, support: s, gravity: vec,
                   p_b: s, clamp: int, v_wall: wp.array(dtype=vec), p_phase: wp.array(dtype=s),
                   w_phase: wp.array(dtype=s)):
        """Adami et al. (2012) wall pressure per phase: ``p_phase[i n_phases + k]`` from the fluid of
        phase k around wall particle i alone (the pressure a phase-k particle sees in that wall: a
        wall beside the interface would otherwise hand the air the water's hydrostatic pressure,
        rho_w g dx, a force 1000x the air's weight); ``p`` the Shepard mean over all phases and
        ``rho`` the fluid's mean density (output only), ``v_wall`` the no-slip velocity from all
        phases. Alone (no fluid of a phase within R): p = p_b, v~ = v_w."""
        i = wp.tid() + start
        if tags[i] != wall:
            return
        xi = x[i]
        r_max2 = support * support
        base = i * n_phases
        for k in range(n_phases):
            p_phase[base + k] = s(0.0)
            w_phase[base + k] = s(0.0)
        sw = s(0.0)
        sp = s(0.0)
        sr = s(0.0)
        sv = vec()
        for n in range(offsets[i], offsets[i + 1]):
            j = indices[n]
            if tags[j] != wall:
                x_ij = min_image(xi - x[j], period)
                r2 = wp.dot(x_ij, x_ij)
                if r2 < r_max2:
                    w = F.w(wp.sqrt(r2), support)
                    pj = (p[j] + rho[j] * wp.dot(gravity, x_ij)) * w
                    kj = base + phase[j]
                    p_phase[kj] = p_phase[kj] + pj
                    w_phase[kj] = w_phase[kj] + w
                    sw += w
                    sp += pj
                    sr += rho[j] * w
                    sv += w * v[j]
        pw = p_b
        vt = v[i]
        if sw > s(0.0):
            pw = sp / sw
            vt = s(2.0) * v[i] - sv / sw
            rho[i] = sr / sw
        for k in range(n_phases):
            pk = p_b
            if w_phase[base + k] > s(0.0):
                pk = p_phase[base + k] / w_phase[base + k]
            if clamp != 0:
                pk = wp.max(pk, s(0.0))
            p_phase[base + k] = pk
        if clamp != 0:
            pw = wp.max(pw, s(0.0))
        p[i] = pw
        v_wall[i] = vt

    @wp.kernel(module=module)
    def density_gradient(start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int),
                         x: wp.array(dtype=vec), rho: wp.array(dtype=s), mass: wp.array(dtype=s),
                         tags: wp.array(dtype=int), wall: int, phase: wp.array(dtype=wp.int32), period: vec,
                         support: s, grad: wp.array(dtype=vec)):
        """Renormalised density gradient <grad rho>^L of the fluid particles from the neighbours of
        their own phase (Antuono et al. 2010, restricted to the phase)."""
        i = wp.tid() + start
        out = vec()
        if tags[i] != wall:
            out = M.density_gradient(i, offsets, indices, x, rho, mass, tags, wall, phase, period, support)
        grad[i] = out

    @wp.kernel(module=module)
    def continuity(start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int), x: wp.array(dtype=vec),
                   v: wp.array(dtype=vec), rho: wp.array(dtype=s), mass: wp.array(dtype=s), tags: wp.array(dtype=int),
                   wall: int, phase: wp.array(dtype=wp.int32), grad: wp.array(dtype=vec), period: vec, support: s,
                   delta_hc: wp.array(dtype=s), diffusion: int, gravity: vec, rho0: wp.array(dtype=s),
                   B: wp.array(dtype=s), gamma: wp.array(dtype=s), drho: wp.array(dtype=s)):
        """d rho/dt of the fluid particles in the number-density form, density diffusion within the
        phase (0 for wall particles)."""
        i = wp.tid() + start
        if tags[i] == wall:
            drho[i] = s(0.0)
            return
        ki = phase[i]
        d, dd = M.continuity(i, offsets, indices, x, v, rho, mass, tags, wall, phase, grad, period, support, diffusion,
                             gravity, rho0[ki], B[ki], s(1.0) / gamma[ki])
        drho[i] = mass[i] * d + delta_hc[ki] * dd

    @wp.kernel(module=module)
    def momentum(start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int), x: wp.array(dtype=vec),
                 v: wp.array(dtype=vec), v_wall: wp.array(dtype=vec), rho: wp.array(dtype=s), p: wp.array(dtype=s),
                 mass: wp.array(dtype=s), tags: wp.array(dtype=int), wall: int, phase: wp.array(dtype=wp.int32),
                 period: vec, support: s, c_visc: wp.array(dtype=s), eps_h2: s, eta: wp.array(dtype=s),
                 wall_visc: int, rho0: wp.array(dtype=s), B: wp.array(dtype=s), gamma: wp.array(dtype=s), p_b: s,
                 n_phases: int, p_phase: wp.array(dtype=s), gravity: vec, dv: wp.array(dtype=vec)):
        """dv/dt of the fluid particles in the inter-particle-averaged form (0 for wall particles)."""
        i = wp.tid() + start
        if tags[i] == wall:
            dv[i] = vec()
            return
        xi = x[i]
        vi = v[i]
        rho_i = rho[i]
        p_i = p[i]
        m_i = mass[i]
        ki = phase[i]
        V_i = m_i / rho_i
        eta_i = eta[ki]
        cv_i = c_visc[ki]
        inv_g = s(1.0) / gamma[ki]
        r_max2 = support * support
        acc = vec()
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            x_ij = min_image(xi - x[j], period)
            r2 = wp.dot(x_ij, x_ij)
            if r2 < r_max2 and r2 > s(0.0):
                gw = F.grad_kernel(x_ij, r2, support)
                p_j = p[j]
                v_ij = vi - v[j]
                cv = cv_i
                eta_ij = eta_i
                rho_j = s(0.0)
                V_j = s(0.0)
                if tags[j] == wall:  # a particle of i's own phase at the wall's pressure for that phase
                    p_j = p_phase[j * n_phases + ki]
                    rho_j = tait_density(p_j, rho0[ki], B[ki], inv_g, p_b)
                    V_j = m_i / rho_j
                    v_ij = vi - v_wall[j]
                    if wall_visc == 0:
                        cv = s(0.0)
                        eta_ij = s(0.0)
                else:
                    kj = phase[j]
                    rho_j = rho[j]
                    V_j = mass[j] / rho_j
                    cv = s(0.5) * (cv_i + c_visc[kj])
                    es = eta_i + eta[kj]
                    eta_ij = s(0.0)
                    if es > s(0.0):
                        eta_ij = s(2.0) * eta_i * eta[kj] / es
                vv = V_i * V_i + V_j * V_j
                rr = rho_i + rho_j
                pt = (rho_j * p_i + rho_i * p_j) / rr
                q = -(rho_i * rho_j / rr) * cv * wp.min(wp.dot(v_ij, x_ij), s(0.0)) / (r2 + eps_h2)
                lam = eta_ij * vv * wp.dot(x_ij, gw) / (r2 + eps_h2)
                acc += lam * v_ij - (vv * (pt + q)) * gw
        dv[i] = acc / m_i + gravity

    @wp.kernel(module=module)
    def kick_watch(start: int, tags: wp.array(dtype=int), wall: int, phase: wp.array(dtype=wp.int32),
                   v: wp.array(dtype=vec), rho: wp.array(dtype=s), a: wp.array(dtype=vec), half_dt: s, v2_limit: s,
                   a2_limit: s, rho0: wp.array(dtype=s), dev_limit: s, clock: wp.array(dtype=int),
                   first: wp.array(dtype=int)):
        """The single-phase ``kick_watch`` with each particle's density deviation taken from its
        phase's rho0_k."""
        i = wp.tid() + start
        if tags[i] != wall:
            M.kick_watch(i, v, rho, a, half_dt, v2_limit, a2_limit, rho0[phase[i]], dev_limit, clock, first)

    return types.SimpleNamespace(module=wp.get_module(module), eos=eos, wall_state=wall_state,
                                 density_gradient=density_gradient, continuity=continuity, momentum=momentum,
                                 kick_watch=kick_watch)
