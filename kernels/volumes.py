"""Sampled Voronoi volumes: each sample point of a regular grid goes to its nearest particle
(see :mod:`pntwrks_warp.volumes`)."""

import warp as wp


TIES = 4  # points that can share one sample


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
    tie: wp.float64,
    out: wp.array2d(dtype=int),
):
    """``out[k - base, :]`` = the particles (``owner`` of the nearest copies) nearest to sample
    ``k`` (grid index ``first + unravel(k, counts)``, centre ``lo + (index + 1/2) delta``) within
    ``radius``: the nearest and up to ``TIES - 1`` others as near to within ``tie`` (squared
    distance), which share the sample (so the result does not hang on the rounding of positions),
    -1 in the unused slots; all -1 if there is none or the sample lies outside the tangent plane of
    the nearest boundary copy (``normal != 0``) within ``radius``."""
    t = wp.tid() + start
    row = t - base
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
            if r2 < best:
                best = r2
                bi = j
            nj = normal[j]
            if wp.dot(nj, nj) > wp.float64(0.0) and r2 < bb:
                bb = r2
                bj = j
    for m in range(TIES):
        out[row, m] = -1
    if bi < 0:
        return
    if bj >= 0:
        if wp.dot(s - x[bj], normal[bj]) > wp.float64(0.0):
            return
    count = int(0)
    for j in wp.hash_grid_query(grid, s, radius):
        d = x[j] - s
        if wp.dot(d, d) - best <= tie and count < TIES:
            oj = owner[j]
            seen = int(0)
            for m in range(count):
                if out[row, m] == oj:
                    seen = int(1)
            if seen == 0:
                out[row, count] = oj
                count += 1
