"""Kernels of the full WCSPH model (:mod:`pntwrks_warp.models.wcsph`): the interaction of
:mod:`pntwrks_warp.kernels.wcsph` (its Tait EOS, kernel gradient and momentum coefficient, reused
through :func:`~pntwrks_warp.kernels.wcsph.pair_funcs`) extended by walls, density diffusion,
laminar viscosity and the kick-drift-kick integrator. Fluid particles and wall particles share
the arrays; ``tags[i] == wall`` marks a wall particle. With x_ij = x_i - x_j, r = |x_ij| < R,
grad_i W_ij = W'(r) x_ij / r, V_j = m_j / rho_j:

  continuity   d rho_i/dt = sum_j m_j v_ij . grad_i W_ij + delta h c0 D_i
  delta-SPH    D_i = sum_{j fluid} 2 [(rho_j - rho_i) + 1/2 (<grad rho>_i + <grad rho>_j) . x_ij]
                      (x_ji . grad_i W_ij) / r^2 V_j                       (Antuono et al. 2010)
               without the bracket's gradient term: Molteni & Colagrossi (2009); with, instead of it,
               minus the hydrostatic density difference rho0 [(1 - rho0 g . x_ij / B)^(1/7) - 1]:
               Fourtakas et al. (2019, Comput. Fluids 190:346);
               <grad rho>_i = L_i sum_{j fluid} (rho_j - rho_i) grad_i W_ij V_j with the
               renormalisation L_i = [sum_{j fluid} x_ji (x) grad_i W_ij V_j]^-1 (0 where singular)
  momentum     d v_i/dt = -sum_j m_j (p_i/rho_i^2 + p_j/rho_j^2 + Pi_ij) grad_i W_ij
                          + sum_j m_j nu (rho_i + rho_j)/(rho_i rho_j) (x_ij . grad_i W_ij)
                            / (r^2 + 0.01 h^2) v_ij + g               (Morris et al. 1997)
  walls        p_w = [sum_f p_f W_wf + g . sum_f rho_f x_wf W_wf] / sum_f W_wf,
               rho_w = rho0 (p_w / B + 1)^(1/7),  v~_w = 2 v_w - sum_f v_f W_wf / sum_f W_wf
                                                        (Adami, Hu & Adams 2012, JCP 231:7057)

Walls enter the continuity with their own velocity v_w and the viscous terms (Pi_ij and the
laminar term) with v~_w for a no-slip wall; a free-slip wall has no viscous terms. The wall's
acceleration a_w in Adami's eq. 27 is 0 (walls do not move).

Kick-drift-kick (velocity Verlet) with the density drifting beside the positions, two neighbour
passes per step (continuity, momentum) and the momentum rates of a step's end starting the next::

  v^{n+1/2} = v^n + dt/2 a^n
  rho^{n+1} = rho^n + dt Drho(x^n, v^{n+1/2}, rho^n),   x^{n+1} = x^n + dt v^{n+1/2}
  a^{n+1}   = a(x^{n+1}, v^{n+1/2}, rho^{n+1}),         v^{n+1} = v^{n+1/2} + dt/2 a^{n+1}

For the acoustic part (rho and v coupled through the EOS and the continuity) this is the
velocity Verlet scheme itself, stable for omega dt < 2; updating rho from the same state as v
(a one-pass scheme) would be forward Euler on that oscillator, which grows at every step. The
continuity's geometry is taken at x^n (the lists are valid there), the viscous terms at v^{n+1/2}.

The watch in ``kick_watch`` records, per kind, the first step at which a fluid particle's
speed or acceleration passed what the step's dt allows, its density left rho0 by more than the
blow-up bound, or a value became NaN/infinite (``first[k]``, 2**31 - 1 when never).
Every kernel takes ``start`` first (see :func:`pntwrks_warp.runtime.launch`).
"""

import functools
import types

import warp as wp

from .common import VEC3, min_image, wrap_periodic
from .wcsph import KERNEL_DR, pair_funcs

WATCH_NONFINITE, WATCH_SPEED, WATCH_ACCEL, WATCH_DENSITY = 0, 1, 2, 3
DIFFUSION = {"none": 0, "molteni": 1, "antuono": 2, "fourtakas": 3}


@functools.cache
def make_wcsph_model_kernels(dim: int, dtype, kernel: str = "wendland_c2", fast_math: bool = False):
    """The model's kernels for one (dim, dtype, smoothing kernel), in one Warp module: ``eos``,
    ``wall_state``, ``density_gradient``, ``continuity``, ``momentum``, ``kick``, ``drift``,
    ``kick_watch``."""
    if dim not in (2, 3) or dtype not in VEC3 or kernel not in KERNEL_DR:
        raise ValueError(f"unsupported WCSPH model configuration {(dim, dtype, kernel)}")
    s = dtype
    vec = VEC3[dtype]
    mat = wp.types.matrix(shape=(3, 3), dtype=dtype)
    F = pair_funcs(dim, dtype, kernel)
    module = f"pntwrks_wcsph_model_{dim}d_{dtype.__name__}_{kernel}" + ("_fastmath" if fast_math else "")
    wp.get_module(module).options["fast_math"] = bool(fast_math)

    @wp.kernel(module=module)
    def eos(start: int, tags: wp.array(dtype=int), wall: int, rho: wp.array(dtype=s), rho0: s, B: s, clamp: int,
            p: wp.array(dtype=s)):
        """Tait pressure of the fluid particles (clamped at 0 with ``clamp``)."""
        i = wp.tid() + start
        if tags[i] != wall:
            pi = F.tait(rho[i], rho0, B)
            if clamp != 0:
                pi = wp.max(pi, s(0.0))
            p[i] = pi

    @wp.kernel(module=module)
    def wall_state(start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int), x: wp.array(dtype=vec),
                   v: wp.array(dtype=vec), rho: wp.array(dtype=s), p: wp.array(dtype=s), tags: wp.array(dtype=int),
                   wall: int, period: vec, support: s, gravity: vec, rho0: s, B: s, clamp: int,
                   v_wall: wp.array(dtype=vec)):
        """Adami et al. (2012): a wall particle's pressure, density and no-slip velocity from the
        fluid around it (Shepard sums); alone (no fluid within R): p = 0, rho = rho0, v~ = v_w."""
        i = wp.tid() + start
        if tags[i] != wall:
            return
        xi = x[i]
        r_max2 = support * support
        sw = s(0.0)
        sp = s(0.0)
        srx = vec()
        sv = vec()
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            if tags[j] != wall:
                x_ij = min_image(xi - x[j], period)
                r2 = wp.dot(x_ij, x_ij)
                if r2 < r_max2:
                    w = F.w(wp.sqrt(r2), support)
                    sw += w
                    sp += p[j] * w
                    srx += (rho[j] * w) * x_ij
                    sv += w * v[j]
        pw = s(0.0)
        vt = v[i]
        if sw > s(0.0):
            pw = (sp + wp.dot(gravity, srx)) / sw
            vt = s(2.0) * v[i] - sv / sw
        if clamp != 0:
            pw = wp.max(pw, s(0.0))
        p[i] = pw
        rho[i] = rho0 * wp.pow(wp.max(pw / B + s(1.0), s(1e-3)), s(1.0 / 7.0))
        v_wall[i] = vt

    @wp.kernel(module=module)
    def density_gradient(start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int),
                         x: wp.array(dtype=vec), rho: wp.array(dtype=s), mass: wp.array(dtype=s),
                         tags: wp.array(dtype=int), wall: int, period: vec, support: s, grad: wp.array(dtype=vec)):
        """Renormalised density gradient <grad rho>^L of the fluid particles (fluid neighbours)."""
        i = wp.tid() + start
        out = vec()
        if tags[i] != wall:
            xi = x[i]
            rho_i = rho[i]
            r_max2 = support * support
            m = mat()
            g = vec()
            for k in range(offsets[i], offsets[i + 1]):
                j = indices[k]
                if tags[j] != wall:
                    x_ij = min_image(xi - x[j], period)
                    r2 = wp.dot(x_ij, x_ij)
                    if r2 < r_max2 and r2 > s(0.0):
                        gw = F.grad_kernel(x_ij, r2, support)
                        vj = mass[j] / rho[j]
                        m -= vj * wp.outer(x_ij, gw)  # x_ji (x) grad_i W_ij
                        g += (vj * (rho[j] - rho_i)) * gw
            if wp.static(dim == 2):
                m[2, 2] = s(1.0)
            # ~1 in the bulk; a particle with too few fluid neighbours keeps the plain form
            if wp.abs(wp.determinant(m)) > s(1e-2):
                out = wp.inverse(wp.transpose(m)) * g
        grad[i] = out

    @wp.kernel(module=module)
    def continuity(start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int), x: wp.array(dtype=vec),
                   v: wp.array(dtype=vec), rho: wp.array(dtype=s), mass: wp.array(dtype=s), tags: wp.array(dtype=int),
                   wall: int, grad: wp.array(dtype=vec), period: vec, support: s, delta_hc: s, diffusion: int,
                   gravity: vec, rho0: s, B: s, drho: wp.array(dtype=s)):
        """d rho/dt of the fluid particles, density diffusion included (0 for wall particles)."""
        i = wp.tid() + start
        if tags[i] == wall:
            drho[i] = s(0.0)
            return
        xi = x[i]
        vi = v[i]
        rho_i = rho[i]
        g_i = grad[i]
        r_max2 = support * support
        d = s(0.0)
        dd = s(0.0)
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            x_ij = min_image(xi - x[j], period)
            r2 = wp.dot(x_ij, x_ij)
            if r2 < r_max2 and r2 > s(0.0):
                gw = F.grad_kernel(x_ij, r2, support)
                m_j = mass[j]
                d += m_j * wp.dot(vi - v[j], gw)
                if diffusion != 0 and tags[j] != wall:
                    rho_j = rho[j]
                    diff = rho_j - rho_i
                    if diffusion == 2:
                        diff += s(0.5) * wp.dot(g_i + grad[j], x_ij)
                    elif diffusion == 3:  # less the hydrostatic rho_j - rho_i (p_j - p_i = -rho0 g . x_ij)
                        diff -= rho0 * (wp.pow(s(1.0) - rho0 * wp.dot(gravity, x_ij) / B, s(1.0 / 7.0)) - s(1.0))
                    dd -= (m_j / rho_j) * s(2.0) * diff * wp.dot(x_ij, gw) / r2
        drho[i] = d + delta_hc * dd

    @wp.kernel(module=module)
    def momentum(start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int), x: wp.array(dtype=vec),
                 v: wp.array(dtype=vec), v_wall: wp.array(dtype=vec), rho: wp.array(dtype=s), p: wp.array(dtype=s),
                 mass: wp.array(dtype=s), tags: wp.array(dtype=int), wall: int, period: vec, support: s, c_visc: s,
                 eps_h2: s, nu: s, wall_visc: int, gravity: vec, dv: wp.array(dtype=vec)):
        """dv/dt of the fluid particles (0 for wall particles)."""
        i = wp.tid() + start
        if tags[i] == wall:
            dv[i] = vec()
            return
        xi = x[i]
        vi = v[i]
        rho_i = rho[i]
        a_i = p[i] / (rho_i * rho_i)
        r_max2 = support * support
        acc = vec()
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            x_ij = min_image(xi - x[j], period)
            r2 = wp.dot(x_ij, x_ij)
            if r2 < r_max2 and r2 > s(0.0):
                gw = F.grad_kernel(x_ij, r2, support)
                m_j = mass[j]
                rho_j = rho[j]
                v_ij = vi - v[j]
                cv = c_visc
                nu_ij = nu
                if tags[j] == wall:
                    v_ij = vi - v_wall[j]
                    if wall_visc == 0:
                        cv = s(0.0)
                        nu_ij = s(0.0)
                c = F.momentum_coeff(a_i, rho_i, p[j], rho_j, v_ij, x_ij, r2, cv, eps_h2)
                lam = m_j * nu_ij * (rho_i + rho_j) / (rho_i * rho_j) * wp.dot(x_ij, gw) / (r2 + eps_h2)
                acc += lam * v_ij - (m_j * c) * gw
        dv[i] = acc + gravity

    @wp.kernel(module=module)
    def kick(start: int, tags: wp.array(dtype=int), wall: int, v: wp.array(dtype=vec), a: wp.array(dtype=vec),
             half_dt: s):
        """First half kick v^{n+1/2} = v^n + dt/2 a^n."""
        i = wp.tid() + start
        if tags[i] != wall:
            v[i] = v[i] + half_dt * a[i]

    @wp.kernel(module=module)
    def drift(start: int, tags: wp.array(dtype=int), wall: int, x: wp.array(dtype=vec), v: wp.array(dtype=vec),
              rho: wp.array(dtype=s), drho: wp.array(dtype=s), dt: s, lo: vec, period: vec):
        """Drift of x and rho with v^{n+1/2} (x wrapped on periodic axes)."""
        i = wp.tid() + start
        if tags[i] != wall:
            rho[i] = rho[i] + dt * drho[i]
            x[i] = wrap_periodic(x[i] + dt * v[i], lo, period)

    @wp.kernel(module=module)
    def kick_watch(start: int, tags: wp.array(dtype=int), wall: int, v: wp.array(dtype=vec), rho: wp.array(dtype=s),
                   a: wp.array(dtype=vec), half_dt: s, v2_limit: s, a2_limit: s, rho0: s, dev_limit: s,
                   clock: wp.array(dtype=int), first: wp.array(dtype=int)):
        """Second half kick v^{n+1} = v^{n+1/2} + dt/2 a^{n+1}, and the watch: ``first[k]`` = the
        first step (``clock[0] + 1``) at which kind k (NaN/inf, speed, acceleration, density
        deviation) was seen."""
        i = wp.tid() + start
        if tags[i] == wall:
            return
        ai = a[i]
        vn = v[i] + half_dt * ai
        v[i] = vn
        r = rho[i]
        step = clock[0] + 1
        v2 = wp.dot(vn, vn)
        a2 = wp.dot(ai, ai)
        if not (wp.isfinite(v2) and wp.isfinite(a2) and wp.isfinite(r)):
            wp.atomic_min(first, 0, step)
        if v2 > v2_limit:
            wp.atomic_min(first, 1, step)
        if a2 > a2_limit:
            wp.atomic_min(first, 2, step)
        if wp.abs(r / rho0 - s(1.0)) > dev_limit:
            wp.atomic_min(first, 3, step)

    return types.SimpleNamespace(module=wp.get_module(module), eos=eos, wall_state=wall_state,
                                 density_gradient=density_gradient, continuity=continuity, momentum=momentum,
                                 kick=kick, drift=drift, kick_watch=kick_watch)
