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

Shifting (optional, before the drift): d_i = -A h |v_i| dt grad C_i, grad C_i = sum_j V_j grad_i W_ij,
at most 0.2 dx; phi_i += d_i . sum_{j fluid} V_j (phi_j - phi_i) grad_i W_ij for phi = v, rho
(Skillen et al. 2013, Comput. Methods Appl. Mech. Engrg. 265:163; Lind et al. 2012, JCP 231:1499).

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

The Verlet scheme (``physics.integrator = 'verlet'``; Verlet 1967, as DualSPHysics' default,
Crespo et al. 2015, Comput. Phys. Commun. 187:204) takes both rates from one state in one
neighbour walk (``rates``) and steps v and rho over 2 dt, central in time, which is neutral
(not growing) on the acoustic oscillator for omega dt < 1::

  a^n = a_p^n + a_d^n, Drho^n = C^n + D^n = rates(x^n, v^n, rho^n)
  x^{n+1} = x^n + dt v^n + dt^2/2 a^n
  v^{n+1} = v^{n-1} + 2 dt (a_p^n + a_d^{n-1}),   rho^{n+1} = rho^{n-1} + 2 dt (C^n + D^{n-1})

with a_p the pressure and gravity, a_d the viscous terms, C the continuity and D the density
diffusion. The dissipative parts are lagged to step n-1 (kept from the last step's walk): a
central step of a diffusion grows for any dt (measured: the hydrostatic tank with nu = 10 m^2/s
blew up at 0.5x the viscous limit, with delta = 20 at 0.2x the diffusion limit), a lagged one is
forward Euler over 2 dt. Every N_s-th step (the first included) is the Euler step v^{n+1} = v^n +
dt a^n, rho^{n+1} = rho^n + dt Drho^n instead: it joins the leapfrog's two interleaved sequences,
which otherwise drift apart.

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
def model_pair_funcs(dim: int, dtype, kernel: str, phases: bool):
    """The neighbour walks that the one-phase model and the multiphase model
    (:mod:`~pntwrks_warp.kernels.wcsph_multiphase`) share, one body each. ``phases`` is a
    compile-time switch: with it the density gradient and the diffusion take the neighbours of
    i's own phase only (``phase[j] == phase[i]``) and the continuity sums v_ij . grad_i W_ij
    without m_j (the number-density form); without it no phase is read (the one-phase kernels
    pass any int array for ``phase``), so one fluid pays nothing for the multiphase form.
    ``density_gradient``, ``continuity`` and ``kick_watch`` as in the kernels of the same names."""
    s = dtype
    vec = VEC3[dtype]
    mat = wp.types.matrix(shape=(3, 3), dtype=dtype)
    F = pair_funcs(dim, dtype, kernel)

    @wp.func
    def own_phase(i: int, phase: wp.array(dtype=wp.int32)):
        """Phase id of particle i (0 without ``phases``: not read)."""
        if wp.static(phases):
            return phase[i]
        return wp.int32(0)

    @wp.func
    def diffusing(j: int, tags: wp.array(dtype=int), wall: int, phase: wp.array(dtype=wp.int32), ki: wp.int32):
        """Whether neighbour j enters the density gradient and the diffusion: a fluid particle (of phase ki)."""
        if wp.static(phases):
            return tags[j] != wall and phase[j] == ki
        return tags[j] != wall

    @wp.func
    def density_gradient(i: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int), x: wp.array(dtype=vec),
                         rho: wp.array(dtype=s), mass: wp.array(dtype=s), tags: wp.array(dtype=int), wall: int,
                         phase: wp.array(dtype=wp.int32), period: vec, support: s):
        """Renormalised density gradient <grad rho>^L_i of fluid particle i (0 where singular)."""
        xi = x[i]
        rho_i = rho[i]
        ki = own_phase(i, phase)
        r_max2 = support * support
        m = mat()
        g = vec()
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            if diffusing(j, tags, wall, phase, ki):
                x_ij = min_image(xi - x[j], period)
                r2 = wp.dot(x_ij, x_ij)
                if r2 < r_max2 and r2 > s(0.0):
                    gw = F.grad_kernel(x_ij, r2, support)
                    vj = mass[j] / rho[j]
                    m -= vj * wp.outer(x_ij, gw)  # x_ji (x) grad_i W_ij
                    g += (vj * (rho[j] - rho_i)) * gw
        if wp.static(dim == 2):
            m[2, 2] = s(1.0)
        out = vec()
        # ~1 in the bulk; a particle with too few fluid neighbours keeps the plain form
        if wp.abs(wp.determinant(m)) > s(1e-2):
            out = wp.inverse(wp.transpose(m)) * g
        return out

    @wp.func
    def continuity_terms(x_ij: vec, r2: s, gw: vec, v_ij: vec, m_j: s, rho_i: s, rho_j: s, diffuses: bool, g_i: vec,
                         grad: wp.array(dtype=vec), j: int, diffusion: int, gravity: vec, rho0: s, B: s,
                         inv_gamma: s):
        """Neighbour j's share of the continuity's two sums (see ``continuity``; v_ij = v_i - v_j,
        ``grad`` read only for Antuono's form)."""
        if wp.static(phases):
            d = wp.dot(v_ij, gw)
        else:
            d = m_j * wp.dot(v_ij, gw)
        dd = s(0.0)
        if diffusion != 0 and diffuses:
            diff = rho_j - rho_i
            if diffusion == 2:
                diff += s(0.5) * wp.dot(g_i + grad[j], x_ij)
            elif diffusion == 3:  # less the hydrostatic rho_j - rho_i (p_j - p_i = -rho0 g . x_ij)
                diff -= rho0 * (wp.pow(s(1.0) - rho0 * wp.dot(gravity, x_ij) / B, inv_gamma) - s(1.0))
            dd = -(m_j / rho_j) * s(2.0) * diff * wp.dot(x_ij, gw) / r2
        return d, dd

    @wp.func
    def continuity(i: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int), x: wp.array(dtype=vec),
                   v: wp.array(dtype=vec), rho: wp.array(dtype=s), mass: wp.array(dtype=s), tags: wp.array(dtype=int),
                   wall: int, phase: wp.array(dtype=wp.int32), grad: wp.array(dtype=vec), period: vec, support: s,
                   diffusion: int, gravity: vec, rho0: s, B: s, inv_gamma: s):
        """The continuity's two sums over fluid particle i's neighbours: sum_j m_j v_ij . grad_i W_ij
        (with ``phases`` without m_j) and the diffusion's D_i (``diffusion`` as ``DIFFUSION``;
        rho0, B, 1/gamma of i's phase)."""
        xi = x[i]
        vi = v[i]
        rho_i = rho[i]
        g_i = grad[i]
        ki = own_phase(i, phase)
        r_max2 = support * support
        d = s(0.0)
        dd = s(0.0)
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            x_ij = min_image(xi - x[j], period)
            r2 = wp.dot(x_ij, x_ij)
            if r2 < r_max2 and r2 > s(0.0):
                gw = F.grad_kernel(x_ij, r2, support)
                dj, ddj = continuity_terms(x_ij, r2, gw, vi - v[j], mass[j], rho_i, rho[j],
                                           diffusing(j, tags, wall, phase, ki), g_i, grad, j, diffusion, gravity,
                                           rho0, B, inv_gamma)
                d += dj
                dd += ddj
        return d, dd

    @wp.func
    def watch(vn: vec, ai: vec, r: s, v2_limit: s, a2_limit: s, rho0: s, dev_limit: s, clock: wp.array(dtype=int),
              first: wp.array(dtype=int)):
        """The watch of a fluid particle's new velocity, its acceleration and density (rho0: of its phase)."""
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

    @wp.func
    def kick_watch(i: int, v: wp.array(dtype=vec), rho: wp.array(dtype=s), a: wp.array(dtype=vec), half_dt: s,
                   v2_limit: s, a2_limit: s, rho0: s, dev_limit: s, clock: wp.array(dtype=int),
                   first: wp.array(dtype=int)):
        """Second half kick of fluid particle i and the watch (rho0: of i's phase)."""
        ai = a[i]
        vn = v[i] + half_dt * ai
        v[i] = vn
        watch(vn, ai, rho[i], v2_limit, a2_limit, rho0, dev_limit, clock, first)

    return types.SimpleNamespace(density_gradient=density_gradient, continuity_terms=continuity_terms,
                                 continuity=continuity, watch=watch, kick_watch=kick_watch)


@functools.cache
def make_wcsph_model_kernels(dim: int, dtype, kernel: str = "wendland_c2", fast_math: bool = False):
    """The model's kernels for one (dim, dtype, smoothing kernel), in one Warp module: ``eos``,
    ``fluid_first``, ``wall_state``, ``density_gradient``, ``continuity``, ``momentum``, ``shift_displacement``,
    ``shift``, ``kick``, ``drift``, ``kick_watch``; the Verlet scheme's ``pack``, ``rates`` and ``verlet``."""
    if dim not in (2, 3) or dtype not in VEC3 or kernel not in KERNEL_DR:
        raise ValueError(f"unsupported WCSPH model configuration {(dim, dtype, kernel)}")
    s = dtype
    vec = VEC3[dtype]
    vec4 = wp.types.vector(length=4, dtype=dtype)
    F = pair_funcs(dim, dtype, kernel)
    M = model_pair_funcs(dim, dtype, kernel, False)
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
    def fluid_first(start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int),
                    tags: wp.array(dtype=int), wall: int, n_fluid: wp.array(dtype=int)):
        """After each list build: a wall particle's fluid neighbours moved to the front of its row
        (in place) and counted in ``n_fluid[i]``, so that ``wall_state`` walks those alone (most
        wall particles of a tank have none: a wall's row is mostly walls)."""
        i = wp.tid() + start
        a = offsets[i]
        m = a
        if tags[i] == wall:
            for k in range(a, offsets[i + 1]):
                j = indices[k]
                if tags[j] != wall:
                    indices[k] = indices[m]
                    indices[m] = j
                    m += 1
        n_fluid[i] = m - a

    @wp.kernel(module=module)
    def wall_state(start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int),
                   n_fluid: wp.array(dtype=int), x: wp.array(dtype=vec), v: wp.array(dtype=vec),
                   rho: wp.array(dtype=s), p: wp.array(dtype=s), tags: wp.array(dtype=int), wall: int, period: vec,
                   support: s, gravity: vec, rho0: s, B: s, clamp: int, v_wall: wp.array(dtype=vec)):
        """Adami et al. (2012): a wall particle's pressure, density and no-slip velocity from the
        fluid around it (Shepard sums over the first ``n_fluid[i]`` entries of its row, its fluid
        neighbours: ``fluid_first``); alone (no fluid within R): p = 0, rho = rho0, v~ = v_w."""
        i = wp.tid() + start
        if tags[i] != wall:
            return
        xi = x[i]
        r_max2 = support * support
        sw = s(0.0)
        sp = s(0.0)
        srx = vec()
        sv = vec()
        a = offsets[i]
        for k in range(a, a + n_fluid[i]):
            j = indices[k]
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
            out = M.density_gradient(i, offsets, indices, x, rho, mass, tags, wall, tags, period, support)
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
        d, dd = M.continuity(i, offsets, indices, x, v, rho, mass, tags, wall, tags, grad, period, support, diffusion,
                             gravity, rho0, B, s(1.0 / 7.0))
        drho[i] = d + delta_hc * dd

    @wp.func
    def momentum_terms(x_ij: vec, r2: s, gw: vec, v_ij: vec, a_i: s, rho_i: s, m_j: s, rho_j: s, p_j: s,
                       viscous: bool, c_visc: s, eps_h2: s, nu: s):
        """Neighbour j's share of dv_i/dt (a_i = p_i / rho_i^2; v_ij with a wall's v~_w; no viscous
        terms unless ``viscous``; gravity not included), as its pressure part and its dissipative
        part (Monaghan's Pi_ij and the laminar term)."""
        pres = -(m_j * (a_i + p_j / (rho_j * rho_j))) * gw
        diss = vec()
        if viscous:
            pi_ij = F.momentum_coeff(s(0.0), rho_i, s(0.0), rho_j, v_ij, x_ij, r2, c_visc, eps_h2)
            lam = m_j * nu * (rho_i + rho_j) / (rho_i * rho_j) * wp.dot(x_ij, gw) / (r2 + eps_h2)
            diss = lam * v_ij - (m_j * pi_ij) * gw
        return pres, diss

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
                v_ij = vi - v[j]
                viscous = True
                if tags[j] == wall:
                    v_ij = vi - v_wall[j]
                    viscous = wall_visc != 0
                pres, diss = momentum_terms(x_ij, r2, gw, v_ij, a_i, rho_i, mass[j], rho[j], p[j], viscous, c_visc,
                                            eps_h2, nu)
                acc += pres + diss
        dv[i] = acc + gravity

    @wp.kernel(module=module)
    def pack(start: int, x: wp.array(dtype=vec), v: wp.array(dtype=vec), rho: wp.array(dtype=s),
             mass: wp.array(dtype=s), tags: wp.array(dtype=int), wall: int, xm: wp.array(dtype=vec4),
             vr: wp.array(dtype=vec4)):
        """(x, m) and (v, rho) of each particle in one 16-byte word each for ``rates`` (m < 0: a wall)."""
        i = wp.tid() + start
        xi = x[i]
        vi = v[i]
        m = mass[i]
        if tags[i] == wall:
            m = -m
        xm[i] = vec4(xi[0], xi[1], xi[2], m)
        vr[i] = vec4(vi[0], vi[1], vi[2], rho[i])

    @wp.kernel(module=module)
    def rates(start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int), xm: wp.array(dtype=vec4),
              vr: wp.array(dtype=vec4), v_wall: wp.array(dtype=vec), p: wp.array(dtype=s), grad: wp.array(dtype=vec),
              period: vec, support: s, c_visc: s, eps_h2: s, nu: s, wall_visc: int, delta_hc: s, diffusion: int,
              gravity: vec, rho0: s, B: s, dv: wp.array(dtype=vec), dv_diss: wp.array(dtype=vec),
              drho: wp.array(dtype=s), drho_diss: wp.array(dtype=s)):
        """``continuity`` and ``momentum`` in one neighbour walk, both at the same (x, v, rho): the
        rates of the Verlet scheme (module docstring), from ``pack``'s words (two 16-byte loads a
        neighbour where the separate arrays took six). Each rate in two parts: dv = pressure and
        gravity, dv_diss = the viscous terms; drho = the continuity, drho_diss = the diffusion."""
        i = wp.tid() + start
        qi = xm[i]
        if qi[3] < s(0.0):
            dv[i] = vec()
            dv_diss[i] = vec()
            drho[i] = s(0.0)
            drho_diss[i] = s(0.0)
            return
        xi = vec(qi[0], qi[1], qi[2])
        wi = vr[i]
        vi = vec(wi[0], wi[1], wi[2])
        rho_i = wi[3]
        g_i = grad[i]
        a_i = p[i] / (rho_i * rho_i)
        r_max2 = support * support
        acc = vec()
        acc_d = vec()
        d = s(0.0)
        dd = s(0.0)
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            qj = xm[j]
            x_ij = min_image(xi - vec(qj[0], qj[1], qj[2]), period)
            r2 = wp.dot(x_ij, x_ij)
            if r2 < r_max2 and r2 > s(0.0):
                gw = F.grad_kernel(x_ij, r2, support)
                wj = vr[j]
                v_ij = vi - vec(wj[0], wj[1], wj[2])
                rho_j = wj[3]
                m_j = wp.abs(qj[3])
                fluid_j = qj[3] > s(0.0)
                dj, ddj = M.continuity_terms(x_ij, r2, gw, v_ij, m_j, rho_i, rho_j, fluid_j, g_i, grad, j, diffusion,
                                             gravity, rho0, B, s(1.0 / 7.0))
                d += dj
                dd += ddj
                viscous = True
                if not fluid_j:
                    v_ij = vi - v_wall[j]
                    viscous = wall_visc != 0
                pres, diss = momentum_terms(x_ij, r2, gw, v_ij, a_i, rho_i, m_j, rho_j, p[j], viscous, c_visc,
                                            eps_h2, nu)
                acc += pres
                acc_d += diss
        dv[i] = acc + gravity
        dv_diss[i] = acc_d
        drho[i] = d
        drho_diss[i] = delta_hc * dd

    @wp.kernel(module=module)
    def verlet(start: int, tags: wp.array(dtype=int), wall: int, x: wp.array(dtype=vec), v: wp.array(dtype=vec),
               rho: wp.array(dtype=s), a: wp.array(dtype=vec), a_diss: wp.array(dtype=vec), drho: wp.array(dtype=s),
               drho_diss: wp.array(dtype=s), v_prev: wp.array(dtype=vec), rho_prev: wp.array(dtype=s),
               a_diss_prev: wp.array(dtype=vec), drho_diss_prev: wp.array(dtype=s), dt: s, euler_every: int, lo: vec,
               period: vec, v2_limit: s, a2_limit: s, rho0: s, dev_limit: s, clock: wp.array(dtype=int),
               first: wp.array(dtype=int)):
        """One step of the Verlet scheme from the rates at step n (``rates``): x^{n+1}; v and rho
        over 2 dt from step n-1, their dissipative parts those of step n-1 (module docstring);
        over dt from step n at every ``euler_every``-th step, the first included; step n's v,
        rho and dissipative rates become the previous ones; then the watch."""
        i = wp.tid() + start
        if tags[i] == wall:
            return
        ai = a[i]
        adi = a_diss[i]
        ddi = drho_diss[i]
        vi = v[i]
        ri = rho[i]
        x[i] = wrap_periodic(x[i] + dt * vi + (s(0.5) * dt * dt) * (ai + adi), lo, period)
        vn = vi + dt * (ai + adi)
        rn = ri + dt * (drho[i] + ddi)
        if clock[0] % euler_every != 0:
            vn = v_prev[i] + (s(2.0) * dt) * (ai + a_diss_prev[i])
            rn = rho_prev[i] + (s(2.0) * dt) * (drho[i] + drho_diss_prev[i])
        v_prev[i] = vi
        rho_prev[i] = ri
        a_diss_prev[i] = adi
        drho_diss_prev[i] = ddi
        v[i] = vn
        rho[i] = rn
        M.watch(vn, ai + adi, rn, v2_limit, a2_limit, rho0, dev_limit, clock, first)

    @wp.kernel(module=module)
    def shift_displacement(start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int),
                           x: wp.array(dtype=vec), v: wp.array(dtype=vec), rho: wp.array(dtype=s),
                           mass: wp.array(dtype=s), tags: wp.array(dtype=int), wall: int, period: vec, support: s,
                           a_h_dt: s, max_shift: s, dx: wp.array(dtype=vec), dv: wp.array(dtype=vec),
                           drho: wp.array(dtype=s)):
        """Fickian shifting of the fluid particles (Skillen et al. 2013): the displacement
        d_i = -A h |v_i| dt grad C_i, grad C_i = sum_j V_j grad_i W_ij (all neighbours), at most
        ``max_shift`` long, and the Taylor corrections of velocity and density to the shifted
        position, d_i . grad phi_i with grad phi_i = sum_{j fluid} V_j (phi_j - phi_i) grad_i W_ij."""
        i = wp.tid() + start
        d = vec()
        cv = vec()
        cr = s(0.0)
        if tags[i] != wall:
            xi = x[i]
            r_max2 = support * support
            gc = vec()
            for k in range(offsets[i], offsets[i + 1]):
                j = indices[k]
                x_ij = min_image(xi - x[j], period)
                r2 = wp.dot(x_ij, x_ij)
                if r2 < r_max2 and r2 > s(0.0):
                    gc += (mass[j] / rho[j]) * F.grad_kernel(x_ij, r2, support)
            d = -(a_h_dt * wp.length(v[i])) * gc
            ld = wp.length(d)
            if ld > max_shift:
                d = d * (max_shift / ld)
            vi = v[i]
            rho_i = rho[i]
            for k in range(offsets[i], offsets[i + 1]):
                j = indices[k]
                if tags[j] != wall:
                    x_ij = min_image(xi - x[j], period)
                    r2 = wp.dot(x_ij, x_ij)
                    if r2 < r_max2 and r2 > s(0.0):
                        c = (mass[j] / rho[j]) * wp.dot(d, F.grad_kernel(x_ij, r2, support))
                        cv += c * (v[j] - vi)
                        cr += c * (rho[j] - rho_i)
        dx[i] = d
        dv[i] = cv
        drho[i] = cr

    @wp.kernel(module=module)
    def shift(start: int, tags: wp.array(dtype=int), wall: int, x: wp.array(dtype=vec), v: wp.array(dtype=vec),
              rho: wp.array(dtype=s), dx: wp.array(dtype=vec), dv: wp.array(dtype=vec), drho: wp.array(dtype=s)):
        """Apply :func:`shift_displacement`'s shift and corrections."""
        i = wp.tid() + start
        if tags[i] != wall:
            x[i] = x[i] + dx[i]
            v[i] = v[i] + dv[i]
            rho[i] = rho[i] + drho[i]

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
        if tags[i] != wall:
            M.kick_watch(i, v, rho, a, half_dt, v2_limit, a2_limit, rho0, dev_limit, clock, first)

    return types.SimpleNamespace(module=wp.get_module(module), eos=eos, fluid_first=fluid_first, wall_state=wall_state,
                                 density_gradient=density_gradient, continuity=continuity, momentum=momentum,
                                 shift_displacement=shift_displacement, shift=shift,
                                 kick=kick, drift=drift, kick_watch=kick_watch, pack=pack, rates=rates, verlet=verlet)
