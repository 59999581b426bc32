"""Point sets made independently of :func:`pntwrks_warp.geometry.generate`, for tests that must
not share the library's assumptions about its own points.

``min_distance`` fills a ball or a box with uniform random points kept at least ``dmin h``
apart (random sequential adsorption, stopped at the target count ``measure / h^dim`` less half the
boundary points): at ``dmin = 0.55`` the nearest-neighbour distances spread over about 0.55-1.4 h,
the irregularity the level-set blow-up of issue 21 was found on. Boundary points sit on the
surface at spacing about h (a circle, a Fibonacci sphere, or a face lattice of a box) with
outward normals and tag 1 (``"boundary"``).
"""

import itertools
import math

import numpy as np

TAG_NAMES = {"interior": 0, "boundary": 1}


def _sphere_points(n, rng):
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = math.pi * (1.0 + math.sqrt(5.0)) * k + rng.uniform(0, 2 * math.pi)
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _ball_boundary(center, radius, h, rng):
    dim = len(center)
    if dim == 2:
        m = int(round(2 * math.pi * radius / h))
        th = 2 * math.pi * (np.arange(m) + rng.uniform()) / m
        nrm = np.stack([np.cos(th), np.sin(th)], axis=1)
    else:
        nrm = _sphere_points(int(round(4 * math.pi * radius**2 / h**2)), rng)
    return center + radius * nrm, nrm


def _box_boundary(lo, hi, h):
    """Face lattices of the box at spacing ~h; edges and corners once, normal = mean of the faces'."""
    dim = len(lo)
    n = np.maximum(1, np.rint((hi - lo) / h)).astype(int)
    axes = [np.linspace(lo[a], hi[a], n[a] + 1) for a in range(dim)]
    x = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, dim)
    on_lo, on_hi = np.isclose(x, lo), np.isclose(x, hi)
    keep = (on_lo | on_hi).any(axis=1)
    nrm = on_hi.astype(float) - on_lo.astype(float)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    return x[keep], nrm[keep]


def min_distance(shape, h, *, center=(0.5, 0.5), radius=0.5, lo=None, hi=None, dmin=0.55, seed=0,
                 boundary=True):
    """``(points, normals, tags, measure)`` of a ``"ball"`` (centre, radius) or ``"box"`` (lo, hi)
    filled with minimum-distance random points (module docstring)."""
    rng = np.random.default_rng(seed)
    if shape == "ball":
        c = np.asarray(center, float)
        dim = c.size
        lo_, hi_ = c - radius, c + radius
        measure = math.pi * radius**2 if dim == 2 else 4.0 / 3.0 * math.pi * radius**3
        bpts, bnrm = _ball_boundary(c, radius, h, rng)

        def inside(p, margin):
            return np.linalg.norm(p - c) < radius - margin
    else:
        lo_, hi_ = np.asarray(lo, float), np.asarray(hi, float)
        dim = lo_.size
        measure = float(np.prod(hi_ - lo_))
        bpts, bnrm = _box_boundary(lo_, hi_, h)

        def inside(p, margin):
            return bool(np.all(p > lo_ + margin) and np.all(p < hi_ - margin))
    if not boundary:
        bpts, bnrm = np.empty((0, dim)), np.empty((0, dim))
    target = int(round(measure / h**dim - 0.5 * len(bpts)))
    d = dmin * h
    cell = d / math.sqrt(dim)  # at most one point per cell
    reach = int(math.ceil(d / cell))
    offsets = list(itertools.product(range(-reach, reach + 1), repeat=dim))
    grid = {}

    def key(p):
        return tuple(np.floor(p / cell).astype(int))

    def free(p):
        k = key(p)
        for o in offsets:
            q = grid.get(tuple(a + b for a, b in zip(k, o)))
            if q is not None and np.dot(q - p, q - p) < d * d:
                return False
        return True

    for p in bpts:
        grid[key(p)] = p
    pts = []
    for _ in range(10000):
        for p in rng.uniform(lo_, hi_, (4096, dim)):
            if inside(p, 0.5 * d) and free(p):
                grid[key(p)] = p
                pts.append(p)
                if len(pts) == target:
                    break
        if len(pts) == target:
            break
    else:  # pragma: no cover - the target density is far below saturation at dmin = 0.55
        raise RuntimeError("random sequential adsorption did not reach the target count")
    x = np.concatenate([bpts, np.asarray(pts).reshape(-1, dim)])
    normals = np.concatenate([bnrm, np.zeros((len(pts), dim))])
    tags = np.concatenate([np.ones(len(bpts), np.int32), np.zeros(len(pts), np.int32)])
    return x, normals, tags, measure
