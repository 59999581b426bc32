"""Implicit surface from oriented points (Hermite data): the moving-least-squares "IMLS"
function of Kolluri (2005) / Shen, O'Brien & Shewchuk (2004) with a constant fit,

    f(q) = sum_j w_j n_j . (q - p_j) / sum_j w_j,   w_j = w(|q - p_j|),

a signed distance to the weighted tangent planes of the nearby points (negative inside, zero on
the surface), and its exact gradient ((grad N) - f (grad S)) / S with N, S the two sums.
Query points with no surface point within the support use the tangent plane of their nearest
point (``nearest``), so the sign is right everywhere for a closed, consistently oriented set.
"""

import warp as wp

from .smoothing import cubic_spline, grad_w, weight, weight_dr


@wp.kernel
def imls_evaluate(
    start: int,
    offsets: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    q: wp.array(dtype=wp.vec3d),
    p: wp.array(dtype=wp.vec3d),
    n: wp.array(dtype=wp.vec3d),
    nearest: wp.array(dtype=int),
    support: wp.float64,
    dim: int,
    wkind: int,
    wparam: wp.float64,
    f: wp.array(dtype=wp.float64),
    grad: wp.array(dtype=wp.vec3d),
):
    i = wp.tid() + start
    qi = q[i]
    N = wp.float64(0.0)
    S = wp.float64(0.0)
    gN = wp.vec3d()
    gS = wp.vec3d()
    k = offsets[i]
    k_end = offsets[i + 1]
    while k < k_end:
        j = indices[k]
        d = qi - p[j]
        r = wp.length(d)
        if r < support:
            w = weight(wkind, r, support, dim, wparam)
            gw = grad_w(d, weight_dr(wkind, r, support, dim, wparam))
            g = wp.dot(n[j], d)
            N += w * g
            S += w
            gN += gw * g + w * n[j]
            gS += gw
        k += 1
    if S > wp.float64(0.0):
        fi = N / S
        f[i] = fi
        grad[i] = (gN - fi * gS) / S
    else:
        j = nearest[i]
        f[i] = wp.dot(n[j], qi - p[j])
        grad[i] = n[j]


@wp.kernel
def nearest_in_rows(
    start: int,
    offsets: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    q: wp.array(dtype=wp.vec3d),
    p: wp.array(dtype=wp.vec3d),
    out: wp.array(dtype=int),
):
    """``out_i`` = the candidate of row i nearest to q_i (-1 for an empty row)."""
    i = wp.tid() + start
    best = int(-1)
    dmin = wp.float64(0.0)
    k = offsets[i]
    k_end = offsets[i + 1]
    while k < k_end:
        j = indices[k]
        d = wp.length_sq(p[j] - q[i])
        if best < 0 or d < dmin:
            best = j
            dmin = d
        k += 1
    out[i] = best


@wp.kernel
def phase_colour(
    start: int,
    offsets: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    q: wp.array(dtype=wp.vec3d),
    p: wp.array(dtype=wp.vec3d),
    phase: wp.array(dtype=wp.int32),
    phase_id: int,
    support: wp.float64,
    dim: int,
    volume: wp.float64,
    out: wp.array(dtype=wp.float32),
):
    """``out_i = 0.5 - c(q_i)``, c the colour of phase ``phase_id``: the cubic-spline sum
    ``sum_j V W_ij chi_j`` divided by ``max(sum_j V W_ij, 1)`` (Shepard where the particles
    fill the support, the plain sum at the edge of the cloud); negative inside the phase."""
    i = wp.tid() + start
    num = wp.float64(0.0)
    den = wp.float64(0.0)
    k = offsets[i]
    k_end = offsets[i + 1]
    while k < k_end:
        j = indices[k]
        w = volume * cubic_spline(wp.length(p[j] - q[i]), support, dim)
        den += w
        if phase[j] == phase_id:
            num += w
        k += 1
    out[i] = wp.float32(wp.float64(0.5) - num / wp.max(den, wp.float64(1.0)))
