"""Interface geometry and surface tension on particles (two or more phases).

Colour of phase k: C_i = 1 where phase_i = k, else 0. With the gradient g = grad C (from an
operator's gradient weights, or Adami's pair sum below):
  band         band_i = 1 where C takes another value within the support of i (the sharp colour:
               phase k and another phase both there; a smoothed one: one support wider per pass)
  normals      n_i = g_i / |g_i| where |g_i| > threshold (valid_i = 1), else n_i = 0 (valid_i = 0)
  curvature    kappa_i = -div n_i on band particles with a valid normal, 0 elsewhere; optionally
               averaged over them, weighted by W_ij |g_j| (smooth_curvature)
  CSF          F_i = sigma kappa_i g_i   (Brackbill, Kothe & Zemach 1992, per unit volume)

Divergence of the normals, sums over the neighbours j with a valid normal only (Morris 2000's
restriction: the normals are undefined off the band), renormalised for that truncated support:
  "operator"   corrected restricted gradient: with the operator's gradient weights w_ij,
               B_i = sum_j w_ij (x) x_ji and G_i = sum_j w_ij (x) (n_j - n_i), grad n = B^-1 G
               (exact for linear n whatever neighbours are left; B = I on a full stencil of a
               first-order-consistent operator), kappa = -tr(B^-1 G)
  "adami"      the reproducing divergence of Adami, Hu & Adams 2010 (J. Comput. Phys. 229:5011,
               eq. 20), over the valid neighbours in both sums:
               div n_i = d sum_j (n_j - n_i) . grad_i W_ij V_j / sum_j |x_ij| |grad_i W_ij| V_j,
               with their colour gradient (eqs. 14-15)
               g_i = 1/V_i sum_j (V_i^2 + V_j^2) Ct_ij grad_i W_ij,
               Ct_ij = (rho_j C_i + rho_i C_j) / (rho_i + rho_j)
               (equation numbers as PySPH's pysph/sph/surface_tension.py labels them; there the
               divergence sums run over all neighbours)
x_ji = x_j - x_i (minimum image); grad_i W_ij = W'(r) x_ij / r.
"""

from typing import Any

import warp as wp

from .common import min_image, overload_float
from .flags import FLAG_SINGULAR
from .smoothing import grad_w, weight, weight_dr
from .stencil import row_start

COLOUR_TOL = wp.constant(1.0e-4)  # colour differences below this are round-off (band test)


@wp.kernel
def colour_of_phase(start: int, phase: wp.array(dtype=wp.int32), k: int, c: wp.array(dtype=Any)):
    """C_i = 1 where ``phase_i == k``, else 0."""
    i = wp.tid() + start
    c[i] = type(c[i])(0.0)
    if phase[i] == k:
        c[i] = type(c[i])(1.0)


overload_float(colour_of_phase, lambda s, v: [int, wp.array(dtype=wp.int32), int, wp.array(dtype=s)])


@wp.kernel
def interface_band(start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int), x: wp.array(dtype=Any),
                   period: Any, support: Any, c: wp.array(dtype=Any), band: wp.array(dtype=int)):
    """``band_i = 1`` where the colour ``c`` takes another value within ``support`` of i: for the
    sharp colour, where phase k and another phase are both in the support; a smoothed colour
    varies one support further per pass (so the band holds every particle where grad C may be
    non-zero, and the CSF loses none of its integral). Differences below ``COLOUR_TOL`` do not
    count: the Shepard sums of a uniform colour are 1 only to round-off."""
    i = wp.tid() + start
    xi = x[i]
    ci = c[i]
    tol = type(ci)(COLOUR_TOL)
    b = int(0)
    for q in range(offsets[i], offsets[i + 1]):
        j = indices[q]
        if wp.abs(c[j] - ci) > tol:
            if wp.length(min_image(x[j] - xi, period)) < support:
                b = 1
    band[i] = b


overload_float(interface_band, lambda s, v: [int, wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=v), v, s,
                                             wp.array(dtype=s), wp.array(dtype=int)])


@wp.kernel
def normals_from_gradient(start: int, g: wp.array(dtype=Any), threshold: Any, n: wp.array(dtype=Any),
                          valid: wp.array(dtype=int)):
    """n = g / |g| where |g| > ``threshold`` [1/m] (valid = 1), else n = 0 (valid = 0)."""
    i = wp.tid() + start
    gi = g[i]
    mag = wp.length(gi)
    if mag > threshold:
        n[i] = gi / mag
        valid[i] = 1
    else:
        n[i] = gi * type(mag)(0.0)
        valid[i] = 0


overload_float(normals_from_gradient, lambda s, v: [int, wp.array(dtype=v), s, wp.array(dtype=v), wp.array(dtype=int)])


@wp.func
def _solve_trace(B: Any, G: Any, dim: int):
    """tr(B^-1 G) and whether B could be inverted (2D: the z row and column are padded with 1/0)."""
    zero = type(B[0, 0])(0.0)
    M = B
    if dim == 2:
        M[2, 2] = type(B[0, 0])(1.0)
    det = wp.determinant(M)
    scale = wp.abs(M[0, 0] * M[1, 1] * M[2, 2])
    ok = wp.abs(det) > type(det)(1e-6) * scale and scale > zero
    tr = zero
    if ok:
        J = wp.inverse(M) * G
        tr = J[0, 0] + J[1, 1] + J[2, 2]
    return tr, ok


@wp.kernel
def curvature_operator(start: int, offsets: wp.array(dtype=int), slice_ptr: wp.array(dtype=int),
                       indices: wp.array(dtype=int), W: wp.array2d(dtype=Any), col: int, dim: int,
                       x: wp.array(dtype=Any), period: Any, n: wp.array(dtype=Any), valid: wp.array(dtype=int),
                       band: wp.array(dtype=int), kappa: wp.array(dtype=Any), status: wp.array(dtype=int),
                       flags: wp.array(dtype=int)):
    """kappa_i = -tr(B^-1 G) over the neighbours with a valid normal (module docstring,
    "operator"), on band particles with a valid normal; 0 elsewhere. ``status_i = 1`` (and
    FLAG_SINGULAR) where B cannot be inverted: too few such neighbours, or all on one line."""
    i = wp.tid() + start
    zero = type(kappa[i])(0.0)
    kappa[i] = zero
    status[i] = 0
    if band[i] == 0 or valid[i] == 0:
        return
    xi = x[i]
    ni = n[i]
    B = wp.outer(ni, ni) * zero
    G = B
    wv = ni * zero
    q, dq = row_start(i, offsets, slice_ptr)
    m = offsets[i + 1] - offsets[i]
    while m > 0:
        j = indices[q]
        if valid[j] != 0:
            wv[0] = W[q, col]
            wv[1] = W[q, col + 1]
            if dim == 3:
                wv[2] = W[q, col + 2]
            B += wp.outer(wv, min_image(x[j] - xi, period))
            G += wp.outer(wv, n[j] - ni)
        q += dq
        m -= 1
    tr, ok = _solve_trace(B, G, dim)
    if ok:
        kappa[i] = -tr
    else:
        status[i] = 1
        wp.atomic_or(flags, 0, FLAG_SINGULAR)


overload_float(curvature_operator, lambda s, v: [
    int, wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=int), wp.array2d(dtype=s), int, int,
    wp.array(dtype=v), v, wp.array(dtype=v), wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=s),
    wp.array(dtype=int), wp.array(dtype=int)])


@wp.kernel
def colour_gradient_adami(start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int),
                          x: wp.array(dtype=Any), period: Any, support: Any, kernel: int, dim: int,
                          c: wp.array(dtype=Any), vol: wp.array(dtype=Any), rho: wp.array(dtype=Any),
                          g: wp.array(dtype=Any)):
    """Adami et al. 2010's colour gradient (module docstring), [1/m]."""
    i = wp.tid() + start
    xi = x[i]
    zero = type(support)(0.0)
    vi = vol[i]
    out = xi * zero
    for q in range(offsets[i], offsets[i + 1]):
        j = indices[q]
        xij = min_image(xi - x[j], period)
        r = wp.length(xij)
        if r < support and r > zero:
            ct = (rho[j] * c[i] + rho[i] * c[j]) / (rho[i] + rho[j])
            out += (vi * vi + vol[j] * vol[j]) * ct * grad_w(xij, weight_dr(kernel, r, support, dim, zero))
    g[i] = out / vi


overload_float(colour_gradient_adami, lambda s, v: [
    int, wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=v), v, s, int, int, wp.array(dtype=s),
    wp.array(dtype=s), wp.array(dtype=s), wp.array(dtype=v)])


@wp.kernel
def curvature_adami(start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int), x: wp.array(dtype=Any),
                    period: Any, support: Any, kernel: int, dim: int, vol: wp.array(dtype=Any),
                    n: wp.array(dtype=Any), valid: wp.array(dtype=int), band: wp.array(dtype=int),
                    kappa: wp.array(dtype=Any), status: wp.array(dtype=int), flags: wp.array(dtype=int)):
    """kappa_i = -div n_i by Adami et al. 2010's reproducing divergence over the neighbours with
    a valid normal (module docstring), on band particles with a valid normal; 0 elsewhere."""
    i = wp.tid() + start
    zero = type(support)(0.0)
    kappa[i] = zero
    status[i] = 0
    if band[i] == 0 or valid[i] == 0:
        return
    xi = x[i]
    ni = n[i]
    num = zero
    den = zero
    for q in range(offsets[i], offsets[i + 1]):
        j = indices[q]
        xij = min_image(xi - x[j], period)
        r = wp.length(xij)
        if valid[j] != 0 and r < support and r > zero:
            gw = grad_w(xij, weight_dr(kernel, r, support, dim, zero))
            num += wp.dot(n[j] - ni, gw) * vol[j]
            den += r * wp.length(gw) * vol[j]
    if den > zero:
        kappa[i] = -type(support)(dim) * num / den
    else:
        status[i] = 1
        wp.atomic_or(flags, 0, FLAG_SINGULAR)


overload_float(curvature_adami, lambda s, v: [
    int, wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=v), v, s, int, int, wp.array(dtype=s),
    wp.array(dtype=v), wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=s), wp.array(dtype=int),
    wp.array(dtype=int)])


@wp.kernel
def smooth_curvature(start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int), x: wp.array(dtype=Any),
                     period: Any, support: Any, kernel: int, dim: int, g: wp.array(dtype=Any),
                     valid: wp.array(dtype=int), band: wp.array(dtype=int), kappa: wp.array(dtype=Any),
                     out: wp.array(dtype=Any)):
    """kappa~_i = sum_j W_ij |g_j| kappa_j / sum_j W_ij |g_j| over i and its neighbours with a
    curvature (band, valid normal): the |grad C|-weighted Shepard mean, on those particles only."""
    i = wp.tid() + start
    zero = type(support)(0.0)
    out[i] = kappa[i]
    if band[i] == 0 or valid[i] == 0:
        return
    xi = x[i]
    w0 = weight(kernel, zero, support, dim, zero) * wp.length(g[i])
    num = w0 * kappa[i]
    den = w0
    for q in range(offsets[i], offsets[i + 1]):
        j = indices[q]
        if band[j] != 0 and valid[j] != 0:
            r = wp.length(min_image(x[j] - xi, period))
            if r < support:
                w = weight(kernel, r, support, dim, zero) * wp.length(g[j])
                num += w * kappa[j]
                den += w
    if den > zero:
        out[i] = num / den


overload_float(smooth_curvature, lambda s, v: [
    int, wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=v), v, s, int, int, wp.array(dtype=v),
    wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=s), wp.array(dtype=s)])


@wp.kernel
def csf_force(start: int, sigma: Any, kappa: wp.array(dtype=Any), g: wp.array(dtype=Any), f: wp.array(dtype=Any)):
    """F_i = sigma kappa_i g_i [N/m^3] (Brackbill et al. 1992); kappa is 0 off the band."""
    i = wp.tid() + start
    f[i] = (sigma * kappa[i]) * g[i]


overload_float(csf_force, lambda s, v: [int, s, wp.array(dtype=s), wp.array(dtype=v), wp.array(dtype=v)])
