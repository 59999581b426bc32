"""Particle volumes estimated from the points: Voronoi cells, measured by sampling.

Each point's volume is the measure of its Voronoi cell (the region nearer to it than to any
other point) within the region the set fills, counted on a grid of sample points of spacing
``delta = step / s`` (``step = L / round(L / h)`` per axis, the lattice step of
:func:`pntwrks_warp.geometry.generate` and of periodic lattices, ``s = SAMPLES_PER_AXIS``). A
sample belongs to the region when it lies

- inside the domain box (periodic axes wrap: the points near a periodic face are copied across
  it for the search),
- within ``CUT h`` of a point (an interior gap wider than ``2 CUT h`` would be cut out; at an
  edge of the set without boundary points, inside the domain box, the edge points' cells reach
  out to this distance: such an edge has no defined position), and
- on the inner side of the tangent plane of its nearest boundary point (a point given a
  non-zero normal), if one lies within ``CUT h``.

The volumes then sum to the measure of that region up to the sampling error of its edge, and on
a lattice of step ``step`` every whole cell holds exactly ``s^dim`` samples, so interior lattice
points get exactly ``step^dim`` (boundary points on a flat face exactly half of it). A uniform
``spacing^dim`` does not follow the actual density: on the minimum-distance random sets of the
tests it summed to 1.06-1.43 of the domain. A sample equidistant (to 1e-9 |delta|^2) to several
points is shared by them (up to 4), so the estimate does not hang on the rounding of positions
(translating a set changes no volume); coincident points share their cell likewise.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from .kernels import volumes as KV
from .runtime import launch

__all__ = ["CUT", "SAMPLES_PER_AXIS", "voronoi_volumes"]

SAMPLES_PER_AXIS = 4
CUT = 1.5
_CHUNK = 1 << 22  # samples per launch (bounds the owner array: 64 MiB)
_TIE = 1e-9  # squared distances this close (x |delta|^2) tie: the sample is shared


def voronoi_volumes(particles, spacing: float, samples_per_axis: int = SAMPLES_PER_AXIS) -> np.ndarray:
    """Volumes [m^dim] of the points of ``particles`` (a :class:`~pntwrks_warp.particles.ParticleSet`,
    internal order) by the sampled Voronoi cells of the module docstring; float64 ``(N,)``."""
    p = particles
    n, dim, dev = p.n, p.dim, p.device
    h = float(spacing)
    dom = p.domain
    lo, hi = np.asarray(dom.lo, float), np.asarray(dom.hi, float)
    per = np.asarray(dom.periodic, bool)
    L = hi - lo
    if n == 0 or not np.all(L > 0):  # a flat set (a line in 2D, a plane in 3D) has no dim-volume to share
        return np.full(n, h**dim)
    x = p.x.numpy().astype(np.float64)[:, :dim]
    nrm = p.normals.numpy().astype(np.float64)[:, :dim] if p.normals is not None else np.zeros((n, dim))
    reach = CUT * h
    # copies of the points within reach of a periodic face, shifted across it
    owner = np.arange(n)
    for a in np.flatnonzero(per):
        sides = [(x[:, a] < lo[a] + reach, L[a]), (x[:, a] > hi[a] - reach, -L[a])]  # (corners: the earlier copies too)
        y = [x[m] + shift * np.eye(dim)[a] for m, shift in sides]
        x = np.concatenate([x, *y])
        nrm = np.concatenate([nrm, *[nrm[m] for m, _ in sides]])
        owner = np.concatenate([owner, *[owner[m] for m, _ in sides]])
    step = L / np.maximum(1.0, np.rint(L / h))
    delta = step / samples_per_axis
    # sample indices along each axis, centres lo + (k + 1/2) delta, covering the points' reach
    first = np.where(per, 0, np.floor((np.maximum(x.min(axis=0) - reach, lo) - lo) / delta))
    last = np.where(per, np.rint(L / delta) - 1, np.ceil((np.minimum(x.max(axis=0) + reach, hi) - lo) / delta) - 1)
    first, last = first.astype(np.int64), np.maximum(last.astype(np.int64), first.astype(np.int64))
    counts = np.ones(3, np.int64)
    counts[:dim] = last - first + 1
    total = int(np.prod(counts))

    def pad(a, fill=0.0):
        out = np.full(3, fill)
        out[:dim] = a
        return out

    x3 = np.zeros((len(x), 3))
    x3[:, :dim] = x
    n3 = np.zeros((len(x), 3))
    n3[:, :dim] = nrm
    extent = x3.max(axis=0) - x3.min(axis=0)
    dims = [max(1, min(int(math.ceil(e / reach)) + 1, 256)) if a < dim else 1 for a, e in enumerate(extent)]
    grid = wp.HashGrid(*dims, device=dev, dtype=wp.float64)
    xw = wp.array(x3, dtype=wp.vec3d, device=dev)
    grid.build(xw, reach)
    args = [grid.id, xw, wp.array(owner.astype(np.int32), dtype=wp.int32, device=dev),
            wp.array(n3, dtype=wp.vec3d, device=dev), wp.vec3d(*pad(lo)), wp.vec3d(*pad(delta)),
            wp.vec3i(*[int(v) for v in pad(first, 0)]), wp.vec3i(*[int(v) for v in counts]), wp.float64(reach),
            wp.float64(_TIE * float(np.dot(delta, delta)))]
    out = wp.empty((min(total, _CHUNK), KV.TIES), dtype=wp.int32, device=dev)
    hits = np.zeros(n)
    for base in range(0, total, _CHUNK):
        m = min(_CHUNK, total - base)
        launch(KV.nearest_owner, m, [base, *args, out], dev, base=base)
        o = out.numpy()[:m]
        used = o >= 0
        share = np.repeat(1.0 / np.maximum(used.sum(axis=1), 1), KV.TIES).reshape(o.shape)
        hits += np.bincount(o[used], share[used], minlength=n)
    return hits * float(np.prod(delta))
