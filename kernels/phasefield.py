"""Phase-field kernels: Cahn-Hilliard, Allen-Cahn (plain and mass-conserving) and Kobayashi's
dendritic solidification.

Double wells (``variable``): 0 = symmetric, psi in [-1, 1], ``f = (psi^2 - 1)^2 / 4``,
``f' = psi^3 - psi``; 1 = concentration, c in [0, 1], ``f = c^2 (1 - c)^2``,
``f' = 2 c (1 - c)(1 - 2 c)``. Both have max |f''| = 2 on their range.

Reductions (mass sums) write float64 terms per point that ``FixedReduce`` sums by tiles: no
atomics on one address (serialised on GPUs, racy across CPU threads).
"""

from typing import Any

import warp as wp

from .stencil import row_start

VARIABLE_SYMMETRIC = 0
VARIABLE_CONCENTRATION = 1
MOBILITY_CONSTANT = 0
MOBILITY_DEGENERATE = 1


@wp.func
def well_derivative(p: Any, variable: int):
    """f'(p) of the double well ``variable``."""
    one = type(p)(1.0)
    if variable == 1:
        return type(p)(2.0) * p * (one - p) * (one - type(p)(2.0) * p)
    return p * p * p - p


@wp.func
def well_root(p: Any):
    """k(psi) = sqrt(2 F(psi)) = |psi^2 - 1| / sqrt(2) of the symmetric well (Brassel-Bretin)."""
    return wp.abs(p * p - type(p)(1.0)) / wp.sqrt(type(p)(2.0))


@wp.kernel
def clear_sums(start: int, sums: wp.array(dtype=wp.float64)):
    i = wp.tid() + start
    sums[i] = wp.float64(0.0)


@wp.kernel
def weighted_terms(start: int, u: wp.array(dtype=Any), w: wp.array(dtype=Any), out: wp.array(dtype=wp.float64)):
    """out_i = w_i u_i in float64 (summed by ``FixedReduce``)."""
    i = wp.tid() + start
    out[i] = wp.float64(w[i]) * wp.float64(u[i])


@wp.kernel
def well_root_terms(start: int, psi: wp.array(dtype=Any), w: wp.array(dtype=Any), out: wp.array(dtype=wp.float64)):
    """out_i = w_i k(psi_i) in float64."""
    i = wp.tid() + start
    out[i] = wp.float64(w[i]) * wp.float64(well_root(psi[i]))


@wp.kernel
def subtract_mean(start: int, du: wp.array(dtype=Any), sums: wp.array(dtype=wp.float64), inv_total: wp.float64):
    """du_i -= sums[0] * inv_total (the volume-weighted mean when sums[0] = sum V du)."""
    i = wp.tid() + start
    du[i] = du[i] - type(du[i])(sums[0] * inv_total)


@wp.kernel
def add_well_root(start: int, psi: wp.array(dtype=Any), sums: wp.array(dtype=wp.float64), du: wp.array(dtype=Any)):
    """du_i += beta k(psi_i), beta = -sums[0] / sums[1] (Brassel & Bretin 2011); no-op without an
    interface (sums[1] = 0)."""
    i = wp.tid() + start
    if sums[1] > wp.float64(0.0):
        beta = -sums[0] / sums[1]
        du[i] = du[i] + type(du[i])(beta) * well_root(psi[i])


@wp.kernel
def ch_potential(start: int, psi: wp.array(dtype=Any), lap: wp.array(dtype=Any), eps2: Any, variable: int,
                 mu: wp.array(dtype=Any)):
    """mu = f'(psi) - eps^2 lap psi."""
    i = wp.tid() + start
    mu[i] = well_derivative(psi[i], variable) - eps2 * lap[i]


@wp.kernel
def ch_mobility(start: int, psi: wp.array(dtype=Any), m0: Any, form: int, variable: int, mob: wp.array(dtype=Any)):
    """M = M0 (constant), M0 max(0, 1 - psi^2) (symmetric) or M0 max(0, c (1 - c)) (concentration):
    clipped at 0 so an overshoot past a pure phase never gives anti-diffusion."""
    i = wp.tid() + start
    p = psi[i]
    zero = type(p)(0.0)
    one = type(p)(1.0)
    m = m0
    if form == 1:
        if variable == 1:
            m = m0 * wp.max(zero, p * (one - p))
        else:
            m = m0 * wp.max(zero, one - p * p)
    mob[i] = m


@wp.kernel
def ch_expanded(start: int, mob: wp.array(dtype=Any), lap_mu: wp.array(dtype=Any), g_mob: wp.array(dtype=Any),
                g_mu: wp.array(dtype=Any), du: wp.array(dtype=Any)):
    """du = M lap mu + grad M . grad mu."""
    i = wp.tid() + start
    du[i] = mob[i] * lap_mu[i] + wp.dot(g_mob[i], g_mu[i])


@wp.kernel
def scale_vectors(start: int, a: wp.array(dtype=Any), v: wp.array(dtype=Any), out: wp.array(dtype=Any)):
    """out_i = a_i v_i (the flux M grad mu)."""
    i = wp.tid() + start
    out[i] = a[i] * v[i]


@wp.kernel
def divergence(start: int, offsets: wp.array(dtype=int), slice_ptr: wp.array(dtype=int), indices: wp.array(dtype=int),
               W: wp.array2d(dtype=Any),
               col: int, dim: int, F: wp.array(dtype=Any), out: wp.array(dtype=Any)):
    """out_i = div F_i = sum_k sum_a W[k, col + a] (F_j[a] - F_i[a]) (gradient weights, difference form)."""
    i = wp.tid() + start
    Fi = F[i]
    s = Fi[0] - Fi[0]
    k, dk = row_start(i, offsets, slice_ptr)
    left = offsets[i + 1] - offsets[i]
    while left > 0:
        left -= 1
        d = F[indices[k]] - Fi
        for a in range(3):
            if a < dim:
                s += W[k, col + a] * d[a]
        k += dk
    out[i] = s


@wp.kernel
def ac_rhs(start: int, psi: wp.array(dtype=Any), lap: wp.array(dtype=Any), m: Any, inv_eps2: Any,
           du: wp.array(dtype=Any)):
    """du = M (lap psi - f'(psi) / eps^2), symmetric well."""
    i = wp.tid() + start
    du[i] = m * (lap[i] - well_derivative(psi[i], 0) * inv_eps2)


@wp.func
def kobayashi_eps(gi: Any, eps_bar: Any, delta: Any, j: Any, theta0: Any):
    """(eps, eps') at theta = atan2(phi_y, phi_x): eps = eps_bar (1 + delta cos(j (theta - theta0)))."""
    arg = j * (wp.atan2(gi[1], gi[0]) - theta0)
    return eps_bar * (type(j)(1.0) + delta * wp.cos(arg)), -eps_bar * delta * j * wp.sin(arg)


@wp.kernel
def dendrite_flux(start: int, g: wp.array(dtype=Any), eps_bar: Any, delta: Any, j: Any, theta0: Any, split: int,
                  Q: wp.array(dtype=Any)):
    """From g = grad phi: Q = (eps^2 phi_x - eps eps' phi_y, eps^2 phi_y + eps eps' phi_x, 0) (Kobayashi
    1993, eq. 3), or with ``split`` only its rotational part (-eps eps' phi_y, eps eps' phi_x) and
    eps^2 in the z slot."""
    i = wp.tid() + start
    gi = g[i]
    e, ep = kobayashi_eps(gi, eps_bar, delta, j, theta0)
    a = e * ep
    if split != 0:
        Q[i] = type(gi)(-a * gi[1], a * gi[0], e * e)
    else:
        Q[i] = type(gi)(e * e * gi[0] - a * gi[1], e * e * gi[1] + a * gi[0], gi[2] - gi[2])


@wp.kernel
def dendrite_split_divergence(start: int, offsets: wp.array(dtype=int), slice_ptr: wp.array(dtype=int),
                              indices: wp.array(dtype=int),
                              W: wp.array2d(dtype=Any), gcol: int, lcol: int, phi: wp.array(dtype=Any),
                              g: wp.array(dtype=Any), Q: wp.array(dtype=Any), out: wp.array(dtype=Any)):
    """div Q of the split form: eps^2 lap phi + grad(eps^2) . grad phi + div(eps eps' (-phi_y, phi_x)),
    the Laplacian from its own (compact) weights, the rest from the gradient weights; Q as written
    by ``dendrite_flux`` with ``split`` (eps^2 in Q.z)."""
    i = wp.tid() + start
    Qi = Q[i]
    gi = g[i]
    pi = phi[i]
    lap = pi - pi
    div = lap
    ge = gi - gi
    k, dk = row_start(i, offsets, slice_ptr)
    left = offsets[i + 1] - offsets[i]
    while left > 0:
        left -= 1
        jj = indices[k]
        d = Q[jj] - Qi
        wx = W[k, gcol]
        wy = W[k, gcol + 1]
        lap += W[k, lcol] * (phi[jj] - pi)
        div += wx * d[0] + wy * d[1]
        ge = ge + type(gi)(wx * d[2], wy * d[2], pi - pi)
        k += dk
    out[i] = Qi[2] * lap + wp.dot(ge, gi) + div


@wp.kernel
def dendrite_rhs(start: int, phi: wp.array(dtype=Any), T: wp.array(dtype=Any), inv_tau: Any, alpha_pi: Any,
                 gamma: Any, t_eq: Any, latent: Any, div_q: wp.array(dtype=Any), lap_t: wp.array(dtype=Any)):
    """In place: div_q <- dphi/dt = (div Q + phi (1 - phi)(phi - 1/2 + m(T))) / tau,
    m = (alpha / pi) atan(gamma (T_eq - T)); lap_t <- dT/dt = lap T + K dphi/dt."""
    i = wp.tid() + start
    p = phi[i]
    one = type(p)(1.0)
    m = alpha_pi * wp.atan(gamma * (t_eq - T[i]))
    dp = (div_q[i] + p * (one - p) * (p - type(p)(0.5) + m)) * inv_tau
    div_q[i] = dp
    lap_t[i] = lap_t[i] + latent * dp


def make_advection_term(velocity, dtype):
    """Kernel ``du_i -= v(x_i, t) . g_i`` for the ``@wp.func`` velocity field (g = grad psi)."""
    vec = wp.vec3d if dtype == wp.float64 else wp.vec3f

    @wp.kernel(module="unique")
    def subtract_advection(start: int, x: wp.array(dtype=vec), t_base: wp.array(dtype=wp.float64),
                           t_shift: wp.float64, g: wp.array(dtype=vec), du: wp.array(dtype=dtype)):
        i = wp.tid() + start
        du[i] = du[i] - wp.dot(velocity(x[i], dtype(t_base[0] + t_shift)), g[i])

    return subtract_advection


for _s, _v in ((wp.float32, wp.vec3f), (wp.float64, wp.vec3d)):
    _a, _va, _d = wp.array(dtype=_s), wp.array(dtype=_v), wp.array(dtype=wp.float64)
    _i = wp.array(dtype=int)
    wp.overload(weighted_terms, [int, _a, _a, _d])
    wp.overload(well_root_terms, [int, _a, _a, _d])
    wp.overload(subtract_mean, [int, _a, _d, wp.float64])
    wp.overload(add_well_root, [int, _a, _d, _a])
    wp.overload(ch_potential, [int, _a, _a, _s, int, _a])
    wp.overload(ch_mobility, [int, _a, _s, int, int, _a])
    wp.overload(ch_expanded, [int, _a, _a, _va, _va, _a])
    wp.overload(scale_vectors, [int, _a, _va, _va])
    wp.overload(divergence, [int, _i, _i, _i, wp.array2d(dtype=_s), int, int, _va, _a])
    wp.overload(ac_rhs, [int, _a, _a, _s, _s, _a])
    wp.overload(dendrite_flux, [int, _va, _s, _s, _s, _s, int, _va])
    wp.overload(dendrite_split_divergence, [int, _i, _i, _i, wp.array2d(dtype=_s), int, int, _a, _va, _va, _a])
    wp.overload(dendrite_rhs, [int, _a, _a, _s, _s, _s, _s, _s, _a, _a])
