"""Implicit surfaces from scattered oriented points: evaluate the function and its normal
anywhere, extract the zero level set as a triangle mesh, write it to USD; and the interface of
one phase of a particle set as a mesh (:func:`phase_surface`).

The function is the IMLS signed distance of :mod:`pntwrks_warp.kernels.implicit`; the mesh comes
from ``warp.geometry.IsoSurfaceMarchingCubes`` on a regular grid (it runs on the CPU backend and
on CUDA alike).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import warp as wp
from warp.geometry import IsoSurfaceMarchingCubes

from .errors import InvalidInputError, OutputError
from .kernels import implicit as KI
from .kernels import smoothing as KW
from .neighbors import NeighborList
from .particles import Domain, ParticleSet
from .runtime import launch, resolve_device, scalar

__all__ = ["ImplicitSurface", "phase_surface", "write_mesh_usd"]


class ImplicitSurface:
    """Signed distance-like function of a surface given by points and outward unit normals.

    Args:
        points: ``(M, 3)`` surface points (or ``(M, 2)``: a curve in the plane).
        normals: ``(M, dim)`` outward unit normals.
        radius: support radius of the weight; a few point spacings (default 3 x the mean spacing).
        weight: ``"mls_gaussian"`` (with ``alpha``) or ``"quartic"``.
    """

    def __init__(self, points, normals, *, radius: float | None = None, weight: str = "mls_gaussian",
                 alpha: float = 0.5, device=None):
        pts = np.asarray(points, dtype=np.float64)
        nrm = np.asarray(normals, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] not in (2, 3) or len(pts) == 0:
            raise InvalidInputError(f"points must have shape (M, 2) or (M, 3) with M > 0, got {pts.shape}")
        if nrm.shape != pts.shape:
            raise InvalidInputError(f"normals must have the shape of points {pts.shape}, got {nrm.shape}")
        lens = np.linalg.norm(nrm, axis=1)
        if not np.all(np.abs(lens - 1.0) < 1e-3):
            raise InvalidInputError(f"normals must be unit vectors ({int(np.sum(np.abs(lens - 1) >= 1e-3))} are not)")
        kinds = {"mls_gaussian": KW.WEIGHT_MLS_GAUSSIAN, "quartic": KW.WEIGHT_QUARTIC}
        if weight not in kinds:
            raise InvalidInputError(f"weight must be one of {', '.join(kinds)}, got {weight!r}")
        self.dim = pts.shape[1]
        dev = resolve_device(device)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        pad = np.maximum(hi - lo, 1e-12) * 0.5
        self.points = ParticleSet.from_numpy(pts, normals=nrm, domain=Domain(tuple(lo - pad), tuple(hi + pad),
                                             (False,) * self.dim), device=dev, dtype="float64")
        if radius is None:
            radius = 3.0 * self._spacing()
        self.radius = float(radius)
        self.neighbors = NeighborList(self.points, self.radius, reorder=False)
        self.wkind, self.alpha = kinds[weight], float(alpha)

    def _spacing(self) -> float:
        """Median nearest-neighbour distance of the points (a curve or a surface, so the volume
        estimate of ParticleSet does not apply), searched within a bounding-box guess."""
        ps = self.points
        pts = ps.positions()
        ext = np.maximum(pts.max(axis=0) - pts.min(axis=0), 1e-12)
        measure = 2.0 * ext.sum() if self.dim == 2 else 2.0 * (ext[0] * ext[1] + ext[1] * ext[2] + ext[0] * ext[2])
        guess = 2.0 * (measure / len(pts)) ** (1.0 / (self.dim - 1))
        off, idx = NeighborList(ps, guess, reorder=False).to_numpy(original=False)
        rows = np.repeat(np.arange(len(pts)), np.diff(off))
        dmin = np.full(len(pts), np.inf)
        np.minimum.at(dmin, rows, np.linalg.norm(pts[idx] - pts[rows], axis=1))
        found = dmin[np.isfinite(dmin) & (dmin > 0)]
        return float(np.median(found)) if found.size else guess

    def evaluate(self, q) -> tuple[np.ndarray, np.ndarray]:
        """``f`` (M,) and its gradient (M, dim) at query points ``q`` (M, dim)."""
        q = np.asarray(q, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] != self.dim:
            raise InvalidInputError(f"query points must have shape (M, {self.dim}), got {q.shape}")
        nl, ps = self.neighbors, self.points
        dev = ps.device
        offsets, indices = nl.query(q)
        nearest = _nearest(ps, q, offsets, indices, self.radius)
        q3 = np.zeros((len(q), 3))
        q3[:, : self.dim] = q
        f = wp.empty(len(q), dtype=wp.float64, device=dev)
        g = wp.empty(len(q), dtype=wp.vec3d, device=dev)
        launch(KI.imls_evaluate, len(q),
               [offsets, indices, wp.array(q3, dtype=wp.vec3d, device=dev), ps.x, ps.normals,
                wp.array(nearest.astype(np.int32), dtype=wp.int32, device=dev), scalar(wp.float64, self.radius),
                self.dim, self.wkind, scalar(wp.float64, self.alpha), f, g], dev)
        return f.numpy(), g.numpy()[:, : self.dim]

    def normal(self, q) -> np.ndarray:
        """Unit normals (gradient direction of f) at query points."""
        _, g = self.evaluate(q)
        return g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)

    def mesh(self, resolution: int = 64, lo=None, hi=None) -> tuple[np.ndarray, np.ndarray]:
        """Zero level set as a triangle mesh: ``(vertices (V, 3), triangles (T, 3))``, by marching
        cubes on a ``resolution^3`` grid over the points' bounding box (plus a margin)."""
        if self.dim != 3:
            raise InvalidInputError("mesh extraction needs 3D points")
        pts = self.points.positions()
        lo = np.asarray(lo if lo is not None else pts.min(axis=0) - self.radius, dtype=np.float64)
        hi = np.asarray(hi if hi is not None else pts.max(axis=0) + self.radius, dtype=np.float64)
        n = int(resolution)
        if n < 4:
            raise InvalidInputError(f"resolution must be >= 4, got {resolution}")
        axes = [np.linspace(lo[a], hi[a], n) for a in range(3)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        f, _ = self.evaluate(grid)
        field = wp.array(f.reshape(n, n, n).astype(np.float32), dtype=wp.float32, device=self.points.device)
        verts, tris = IsoSurfaceMarchingCubes.extract(field, 0.0, lower=tuple(lo), upper=tuple(hi))
        return verts.numpy().astype(np.float64), tris.numpy().reshape(-1, 3)


_CHUNK = 1 << 17  # grid nodes per neighbour query: bounds the lists' memory (~75 entries a node in 3D)


def phase_surface(positions, phase, phase_id: int, *, spacing: float, resolution: int = 64,
                  support: float = 2.6, device=None) -> tuple[np.ndarray, np.ndarray]:
    """The interface of phase ``phase_id`` of a particle set: a closed triangle mesh in 3D,
    closed polylines in 2D.

    The level 0.5 of the phase's colour function c (the cubic-spline average of the indicator of
    the phase, :func:`pntwrks_warp.kernels.implicit.phase_colour`, volume ``spacing^dim`` a
    particle), by marching cubes (``warp.geometry.IsoSurfaceMarchingCubes``) on a grid of square
    cells over the phase's particles plus a margin of one support and one cell, where c = 0: the
    surface is closed (a watertight droplet), wound right-handed with outward normals. In 2D the
    grid is two identical layers (z = 0 and 1): marching cubes then gives a vertical ribbon whose
    edges in the layer z = 0 are the contour c = 0.5 (the same linear interpolation along the
    cell edges as marching squares), chained into polylines. A colour function, not
    :class:`ImplicitSurface`, because the phase is a filled region with no surface points or
    normals to fit; at a flat interface between uniformly spaced particles c = 0.5 halfway
    between the last particle of the phase and the first of the other. Periodic images are not
    searched: a phase cut by a periodic boundary gives a surface closed at the cut.

    Args:
        positions: ``(N, dim)`` particle positions [m], dim 2 or 3.
        phase: ``(N,)`` integer phase ids.
        phase_id: the phase whose surface is built.
        spacing: mean particle spacing h [m].
        resolution: grid nodes along the longest side of the grid box (>= 4).
        support: kernel support radius, in units of h (2.6: h_SPH = 1.3 h).

    Returns:
        3D: ``(vertices (V, 3) float64 [m], triangles (T, 3) int32)``; 2D: ``(points (P, 2)
        float64 [m], counts (C,) int32)``, polyline k the next ``counts[k]`` points, each closed
        (its last point repeats its first). Empty arrays when no particle has the phase.
    """
    x = np.asarray(positions, dtype=np.float64)
    ph = np.asarray(phase)
    if x.ndim != 2 or x.shape[1] not in (2, 3) or ph.shape != (len(x),):
        raise InvalidInputError(f"phase_surface needs positions (N, 2|3) and phase (N,), got {x.shape} and {ph.shape}")
    dim = x.shape[1]
    n = int(resolution)
    if n < 4:
        raise InvalidInputError(f"resolution must be >= 4, got {resolution}")
    if not (spacing > 0 and support > 0):
        raise InvalidInputError(f"spacing and support must be > 0, got {spacing} and {support}")
    mine = x[ph == phase_id]
    if len(mine) == 0:
        return np.zeros((0, dim)), np.zeros((0, 3) if dim == 3 else 0, dtype=np.int32)
    radius = support * spacing
    ext = mine.max(axis=0) - mine.min(axis=0) + 2 * radius
    cell = float(ext.max()) / (n - 3)  # n - 1 cells: the box plus one cell of margin each side
    lo = mine.min(axis=0) - radius - cell
    shape = np.ceil((ext + 2 * cell) / cell).astype(int) + 1
    dev = resolve_device(device)
    top = lo + (shape - 1) * cell
    near = np.all((x >= lo - radius) & (x <= top + radius), axis=1)  # the only particles the grid sees
    x, ph = x[near], ph[near]
    plo, phi = np.minimum(x.min(axis=0), lo) - radius, np.maximum(x.max(axis=0), top) + radius
    ps = ParticleSet.from_numpy(x, phase=ph.astype(np.int32), spacing=spacing, device=dev, dtype="float64",
                                domain=Domain(tuple(plo), tuple(phi), (False,) * dim))
    nl = NeighborList(ps, radius, reorder=False)  # internal order = the given order
    axes = [lo[a] + cell * np.arange(shape[a]) for a in range(dim)]
    grid = np.zeros((int(np.prod(shape)), 3))
    grid[:, :dim] = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, dim)
    field = wp.empty(len(grid), dtype=wp.float32, device=dev)
    for s in range(0, len(grid), _CHUNK):
        q = wp.array(grid[s: s + _CHUNK], dtype=wp.vec3d, device=dev)
        offsets, indices = nl.query(q)
        part = field[s: s + q.shape[0]]
        launch(KI.phase_colour, q.shape[0], [offsets, indices, q, ps.x, ps.phase, int(phase_id),
               scalar(wp.float64, radius), dim, scalar(wp.float64, spacing ** dim), part], dev)
    if dim == 3:
        verts, tris = IsoSurfaceMarchingCubes.extract(field.reshape(tuple(int(k) for k in shape)), 0.0,
                                                      lower=tuple(lo), upper=tuple(top))
        return verts.numpy().astype(np.float64), tris.numpy().reshape(-1, 3).astype(np.int32)
    layers = np.repeat(field.numpy().reshape(int(shape[0]), int(shape[1]), 1), 2, axis=2)
    verts, tris = IsoSurfaceMarchingCubes.extract(wp.array(layers, dtype=wp.float32, device=dev), 0.0,
                                                  lower=(lo[0], lo[1], 0.0), upper=(top[0], top[1], 1.0))
    v, t = verts.numpy().astype(np.float64), tris.numpy().reshape(-1, 3)
    bottom = v[:, 2] < 0.5
    pairs = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    segments = np.unique(np.sort(pairs[bottom[pairs].all(axis=1)], axis=1), axis=0)
    order, counts = _chain(segments)
    return v[order, :2], counts


def _chain(segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertex order and lengths of the closed polylines made by ``segments`` (S, 2), each vertex
    in two segments (a contour of a field that is positive on the grid's border)."""
    nbr: dict[int, list[int]] = {}
    for a, b in segments.tolist():
        nbr.setdefault(a, []).append(b)
        nbr.setdefault(b, []).append(a)
    seen: set[int] = set()
    order, counts = [], []
    for start in nbr:
        if start in seen:
            continue
        loop, prev, cur = [start], -1, start
        seen.add(start)
        while True:
            nxt = [w for w in nbr[cur] if w != prev and (w not in seen or (w == start and len(loop) > 2))]
            if not nxt:
                break
            prev, cur = cur, nxt[0]
            loop.append(cur)
            if cur == start:
                break
            seen.add(cur)
        order += loop
        counts.append(len(loop))
    return np.asarray(order, dtype=np.int64), np.asarray(counts, dtype=np.int32)


def _nearest(ps: ParticleSet, q: np.ndarray, offsets, indices, radius: float) -> np.ndarray:
    """Index of the nearest surface point of each query point with none within ``radius``
    (others get 0), from lists of a doubling radius."""
    nearest = np.zeros(len(q), dtype=np.int64)
    missing = np.flatnonzero(np.diff(offsets.numpy()) == 0)
    r = 2.0 * radius
    while missing.size:
        qm = np.zeros((missing.size, 3))
        qm[:, : q.shape[1]] = q[missing]
        qw = wp.array(qm, dtype=wp.vec3d, device=ps.device)
        po, pi = NeighborList(ps, r, reorder=False).query(qw)
        best = wp.empty(missing.size, dtype=wp.int32, device=ps.device)
        launch(KI.nearest_in_rows, missing.size, [po, pi, qw, ps.x, best], ps.device)
        best = best.numpy()
        found = best >= 0
        nearest[missing[found]] = best[found]
        missing = missing[~found]
        r *= 2.0
    return nearest


def write_mesh_usd(path, vertices: np.ndarray, triangles: np.ndarray, prim_path: str = "/World/surface") -> Path:
    """Write a triangle mesh as ``UsdGeom.Mesh`` (crate file), returning the path."""
    from pxr import Usd, UsdGeom, Vt

    path = Path(path)
    if path.suffix not in (".usd", ".usdc", ".usda"):
        raise InvalidInputError(f"USD path must end in .usd, .usdc or .usda, got {str(path)!r}")
    v = np.asarray(vertices, dtype=np.float32)
    t = np.asarray(triangles, dtype=np.int32)
    if v.ndim != 2 or v.shape[1] != 3 or t.ndim != 2 or t.shape[1] != 3:
        raise InvalidInputError(f"need vertices (V, 3) and triangles (T, 3), got {v.shape} and {t.shape}")
    if t.size and (t.min() < 0 or t.max() >= len(v)):
        raise InvalidInputError("triangle indices out of range of the vertices")
    path.parent.mkdir(parents=True, exist_ok=True)
    stage = Usd.Stage.CreateNew(str(path))
    if stage is None:  # pragma: no cover
        raise OutputError(f"cannot create {path}")
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    mesh = UsdGeom.Mesh.Define(stage, prim_path)
    mesh.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(v))
    mesh.GetFaceVertexCountsAttr().Set(Vt.IntArray.FromNumpy(np.full(len(t), 3, dtype=np.int32)))
    mesh.GetFaceVertexIndicesAttr().Set(Vt.IntArray.FromNumpy(t.ravel()))
    stage.SetDefaultPrim(stage.GetPrimAtPath(prim_path).GetParent() if "/" in prim_path[1:] else mesh.GetPrim())
    stage.GetRootLayer().Save()
    return path
