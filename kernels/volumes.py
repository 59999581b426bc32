"""Sampled Voronoi volumes: each sample point of a regular grid goes to its nearest particle
(see :mod:`pntwrks_warp.volumes`)."""

import warp as wp


@wp.kernel
def nearest_owner(
    start: int,
    base: int,
    grid: wp.uint64,
    x: wp.array(dtype=wp.vec3d),
    owner: wp.array(dtype=int),
    normal: wp.array(dtype=wp.vec3d),
    lo: wp.vec3d,
    delta: wp.vec3d,
    first: wp.vec3i,
    counts: wp.vec3i,
    radius: wp.float64,
    out: wp.array(dtype=int),
):
    """``out[k - base]`` = the particle (``owner`` of the nearest copy) nearest to sample ``k``
    (grid index ``first + unravel(k, counts)``, centre ``lo + (index + 1/2) delta``) within
    ``radius``, or -1 if there is none or the sample lies outside the tangent plane of the
    nearest boundary copy (``normal != 0``) within ``radius``. Ties go to the lower owner."""
    t = wp.tid() + start
    kz = t % counts[2]
    r = t / counts[2]
    ky = r % counts[1]
    kx = r / counts[1]
    half = wp.float64(0.5)
    s = wp.vec3d(lo[0] + (wp.float64(first[0] + kx) + half) * delta[0],
                 lo[1] + (wp.float64(first[1] + ky) + half) * delta[1],
                 lo[2] + (wp.float64(first[2] + kz) + half) * delta[2])
    r2max = radius * radius
    best = r2max
    bi = int(-1)
    bb = r2max
    bj = int(-1)
    for j in wp.hash_grid_query(grid, s, radius):
        d = x[j] - s
        r2 = wp.dot(d, d)
        if r2 < r2max:
            if r2 < best or (r2 == best and bi >= 0 and owner[j] < owner[bi]):
                best = r2
                bi = j
            nj = normal[j]
            if wp.dot(nj, nj) > wp.float64(0.0) and r2 < bb:
                bb = r2
                bj = j
    o = int(-1)
    if bi >= 0:
        o = owner[bi]
        if bj >= 0:
            if wp.dot(s - x[bj], normal[bj]) > wp.float64(0.0):
                o = -1
    out[t - base] = o
