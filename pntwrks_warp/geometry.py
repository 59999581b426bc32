"""Point clouds that fill shapes in 2D and 3D, for strong-form meshfree solvers.

A shape knows its dimension, its bounding box, a signed distance function (negative inside)
and its measure (area or volume). :func:`generate` fills a shape with interior points at a
nominal spacing ``h`` and, if asked, puts boundary points at spacing about ``h`` on its surface
with unit outward normals and per-surface tags. One code path serves 2D and 3D: the dimension
comes from the shape.

Three interior methods:

- ``"lattice"``: the grid of spacing ``h`` over the bounding box, points with
  :math:`\\phi(x) < -h/2` (the margin keeps them from crowding the boundary layer).
- ``"jittered"``: lattice points moved by a uniform :math:`\\pm` ``jitter`` :math:`h` per axis,
  kept where :math:`\\phi < -h/2`.
- ``"scattered"``: one random point per lattice cell, then relaxed by a short-range repulsion
  on a cell grid with the boundary points held fixed (the node-repulsion idea of Slak & Kosec,
  "On generation of node distributions for meshless PDE discretizations", SIAM J. Sci. Comput.
  41, 2019). The count stays that of the lattice, so ``n_interior + n_boundary / 2`` is close to
  ``measure / h**dim``, and relaxation opens the minimum spacing to about ``0.8 h``.

Boundary points: exact on :class:`Box` faces (the face lattice) and :class:`Ball` (circle at arc
spacing ``h``, Fibonacci sphere), and for any other shape candidates near the surface projected
onto it by Newton steps along the numerical gradient, thinned by a maximal independent set and
relaxed along the surface.

This module is plain NumPy host code (no Warp).

Example:
    >>> from pntwrks_warp.geometry import Box, generate
    >>> cloud = generate(Box([0.0, 0.0], [1.0, 1.0]), 0.1)
    >>> len(cloud), len(cloud.select("interior")), len(cloud.select("boundary"))
    (121, 81, 40)
    >>> sorted(cloud.tag_names, key=cloud.tag_names.get)
    ['interior', 'xmin', 'xmax', 'ymin', 'ymax']
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .errors import InvalidInputError

__all__ = ["Shape", "Box", "Ball", "SDFShape", "PointCloud", "generate", "METHODS"]

METHODS = ("lattice", "jittered", "scattered")
"""Interior point methods accepted by :func:`generate`."""

_MAX_POINTS = 50_000_000  # a guard against a spacing typo filling all memory
_MARGIN = 0.5  # interior points keep phi < -_MARGIN * h
_RELAX_RADIUS = 1.25  # repulsion range, in units of h
_RELAX_SKIN = 0.3  # Verlet skin of the pair list, in units of h


# --------------------------------------------------------------------------------------------
# validation helpers


def _as_vector(value, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be a sequence of 2 or 3 numbers, got {value!r}") from exc
    if arr.ndim != 1 or arr.shape[0] not in (2, 3):
        raise InvalidInputError(f"{name} must have length 2 or 3, got shape {arr.shape} ({value!r})")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{name} must be finite, got {value!r}")
    return arr


def _as_box(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = _as_vector(lo, "lo"), _as_vector(hi, "hi")
    if lo.shape != hi.shape:
        raise InvalidInputError(f"lo and hi must have the same length, got {lo.tolist()} and {hi.tolist()}")
    if not np.all(lo < hi):
        raise InvalidInputError(f"lo must be < hi on every axis, got lo={lo.tolist()}, hi={hi.tolist()}")
    return lo, hi


def _as_points(points, dim: int) -> np.ndarray:
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise InvalidInputError(f"points must have shape (M, {dim}), got {arr.shape}")
    return arr


# --------------------------------------------------------------------------------------------
# shapes


class Shape:
    """Base class of shapes: a signed distance function in a bounding box.

    Subclasses set ``dim`` and ``_lo``/``_hi`` and implement :meth:`sdf` and :attr:`measure`.
    Boundary points default to the generic surface sampler (Newton projection, thinning,
    relaxation); :class:`Box` and :class:`Ball` override it with exact constructions.

    Attributes:
        dim: spatial dimension, 2 or 3.
    """

    dim: int
    _lo: np.ndarray
    _hi: np.ndarray

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)``: float64 arrays of shape (dim,), a box that contains the shape."""
        return self._lo.copy(), self._hi.copy()

    def sdf(self, points) -> np.ndarray:
        """Signed distance, negative inside.

        Args:
            points: array of shape (M, dim).

        Returns:
            float64 array of shape (M,).
        """
        raise NotImplementedError

    @property
    def measure(self) -> float:
        """Area (2D) or volume (3D)."""
        raise NotImplementedError

    def _lattice_axes(self, h: float) -> list[np.ndarray]:
        """Lattice coordinates per axis: spacing exactly ``h``, symmetric about the centre of the
        bounding box and covering it."""
        n = np.ceil((self._hi - self._lo) / h - 1e-9).astype(np.int64)
        c = 0.5 * (self._lo + self._hi)
        return [c[k] + (np.arange(n[k] + 1) - 0.5 * n[k]) * h for k in range(self.dim)]

    def _gradient(self, x: np.ndarray) -> np.ndarray:
        """Central-difference gradient of the SDF at ``x`` (M, dim)."""
        eps = 1e-6 * float(np.max(self._hi - self._lo))
        g = np.empty_like(x)
        for k in range(self.dim):
            xp, xm = x.copy(), x.copy()
            xp[:, k] += eps
            xm[:, k] -= eps
            g[:, k] = (self.sdf(xp) - self.sdf(xm)) / (2.0 * eps)
        return g

    def _boundary(self, h: float, rng: np.random.Generator):
        """Boundary points, unit outward normals, tags and tag names (interior is tag 0)."""
        points = _surface_points(self, h, rng)
        return points, _unit(self._gradient(points)), np.ones(len(points), np.int32), {"boundary": 1}


class Box(Shape):
    """Axis-aligned box (rectangle in 2D).

    Args:
        lo: lower corner, 2 or 3 numbers.
        hi: upper corner, same length, ``hi > lo`` on every axis.

    Raises:
        InvalidInputError: wrong length, non-finite, or ``lo >= hi`` on some axis.

    Example:
        >>> Box([0, 0, 0], [1, 2, 3]).measure
        6.0
    """

    def __init__(self, lo, hi):
        self._lo, self._hi = _as_box(lo, hi)
        self.dim = len(self._lo)

    def __repr__(self) -> str:
        return f"Box(lo={self._lo.tolist()}, hi={self._hi.tolist()})"

    def sdf(self, points) -> np.ndarray:
        """Exact signed distance to the box surface, :math:`|\\max(q,0)| + \\min(\\max_k q_k, 0)`
        with :math:`q = |x - c| - (hi - lo)/2`. See :meth:`Shape.sdf`."""
        x = _as_points(points, self.dim)
        q = np.abs(x - 0.5 * (self._lo + self._hi)) - 0.5 * (self._hi - self._lo)
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)

    @property
    def measure(self) -> float:
        """Exact area or volume."""
        return float(np.prod(self._hi - self._lo))

    def _lattice_axes(self, h):
        # fitted to the faces: round(L/h) cells of size L/round(L/h) per axis, so the face
        # lattice of the boundary and the interior lattice are one grid
        n = np.maximum(1, np.rint((self._hi - self._lo) / h)).astype(np.int64)
        return [np.linspace(self._lo[k], self._hi[k], n[k] + 1) for k in range(self.dim)]

    def _boundary(self, h, rng):
        # Nodes of the same lattice the interior uses, face by face; a node on several faces
        # (edge, corner) is emitted once, by the first face in xmin, xmax, ymin, ... order.
        axes = self._lattice_axes(h)
        names = {}
        pts, tags = [], []
        for a in range(self.dim):
            for side, label in ((0, "min"), (1, "max")):
                tag = 2 * a + side + 1
                names["xyz"[a] + label] = tag
                tangential = [ax[1:-1] if k < a else ax for k, ax in enumerate(axes)]
                tangential[a] = axes[a][[0 if side == 0 else -1]]
                grid = np.stack(np.meshgrid(*tangential, indexing="ij"), -1).reshape(-1, self.dim)
                pts.append(grid)
                tags.append(np.full(len(grid), tag, np.int32))
        points = np.concatenate(pts)
        # normal: normalised sum of the outward normals of every face the point lies on
        on_lo = points == self._lo
        on_hi = points == self._hi
        normals = _unit(on_hi.astype(np.float64) - on_lo.astype(np.float64))
        return points, normals, np.concatenate(tags), names


class Ball(Shape):
    """Disk (2D) or ball (3D).

    Args:
        center: 2 or 3 numbers.
        radius: positive radius.

    Raises:
        InvalidInputError: wrong length, non-finite values, or ``radius <= 0``.

    Example:
        >>> round(Ball([0, 0], 1.0).measure, 6)
        3.141593
    """

    def __init__(self, center, radius):
        self.center = _as_vector(center, "center")
        try:
            r = float(radius)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"radius must be a number, got {radius!r}") from exc
        if not (math.isfinite(r) and r > 0.0):
            raise InvalidInputError(f"radius must be positive and finite, got {radius!r}")
        self.radius = r
        self.dim = len(self.center)
        self._lo, self._hi = self.center - r, self.center + r

    def __repr__(self) -> str:
        return f"Ball(center={self.center.tolist()}, radius={self.radius})"

    def sdf(self, points) -> np.ndarray:
        """Exact signed distance :math:`|x - c| - R`. See :meth:`Shape.sdf`."""
        x = _as_points(points, self.dim)
        return np.linalg.norm(x - self.center, axis=1) - self.radius

    @property
    def measure(self) -> float:
        """Exact area :math:`\\pi R^2` or volume :math:`4\\pi R^3/3`."""
        return math.pi * self.radius**2 if self.dim == 2 else 4.0 / 3.0 * math.pi * self.radius**3

    def _gradient(self, x):
        return _unit(x - self.center)

    def _boundary(self, h, rng):
        r = self.radius
        if self.dim == 2:
            n = max(3, round(2.0 * math.pi * r / h))  # arc spacing 2 pi R / n ~ h
            t = 2.0 * math.pi * np.arange(n) / n
            normals = np.stack([np.cos(t), np.sin(t)], 1)
        else:
            # Fibonacci sphere: n ~ 4 pi R^2 / h^2 points, one per area h^2, nearly uniform
            n = max(4, round(4.0 * math.pi * r * r / (h * h)))
            z = 1.0 - (2.0 * np.arange(n) + 1.0) / n
            phi = np.arange(n) * (math.pi * (3.0 - math.sqrt(5.0)))
            s = np.sqrt(1.0 - z * z)
            normals = np.stack([s * np.cos(phi), s * np.sin(phi), z], 1)
        return self.center + r * normals, normals, np.ones(n, np.int32), {"boundary": 1}


class SDFShape(Shape):
    """Shape given by a vectorised signed distance function.

    Args:
        func: callable mapping an (M, dim) float64 array to an (M,) array, negative inside. A
            true distance (or at least 1-Lipschitz near the surface) keeps the ``h/2`` margin a
            distance; the surface sampler only needs it smooth enough for Newton steps.
        lo: lower corner of a box that contains the shape.
        hi: upper corner.
        measure: exact area/volume if known; otherwise estimated on first use from a grid of
            about a million cells with a smoothed indicator :math:`\\mathrm{clip}(1/2 - \\phi/w, 0, 1)`
            (``w`` the cell width), accurate to a few parts in 10^4 for smooth shapes.

    Raises:
        InvalidInputError: bad box, ``func`` not callable, or returning the wrong shape or
            non-finite values on a probe of points in the box.

    Example:
        >>> import numpy as np
        >>> ring = SDFShape(lambda x: np.abs(np.linalg.norm(x, axis=1) - 1.0) - 0.25, [-2, -2], [2, 2])
        >>> abs(ring.measure - np.pi) < 2e-3  # area of the annulus 0.75 < r < 1.25
        True
    """

    def __init__(self, func: Callable[[np.ndarray], np.ndarray], lo, hi, measure: float | None = None):
        if not callable(func):
            raise InvalidInputError(f"func must be callable, got {type(func).__name__}")
        self._lo, self._hi = _as_box(lo, hi)
        self.dim = len(self._lo)
        self.func = func
        probe = self._lo + (self._hi - self._lo) * np.array(
            [[0.5] * self.dim, [0.0] * self.dim, [1.0] * self.dim, [0.25, 0.75, 0.5][: self.dim]]
        )
        self.sdf(probe)  # raises on a wrong output shape or NaN
        if measure is not None:
            measure = float(measure)
            if not (math.isfinite(measure) and measure > 0.0):
                raise InvalidInputError(f"measure must be positive and finite, got {measure!r}")
        self._measure = measure

    def __repr__(self) -> str:
        return f"SDFShape(func={getattr(self.func, '__name__', self.func)!r}, lo={self._lo.tolist()}, hi={self._hi.tolist()})"

    def sdf(self, points) -> np.ndarray:
        """``func(points)``, checked for shape and finiteness. See :meth:`Shape.sdf`."""
        x = _as_points(points, self.dim)
        f = np.asarray(self.func(x), dtype=np.float64)
        if f.shape != (len(x),):
            raise InvalidInputError(f"SDF func must return shape ({len(x)},) for {len(x)} points, got {f.shape}")
        if not np.all(np.isfinite(f)):
            raise InvalidInputError("SDF func returned NaN or infinity")
        return f

    @property
    def measure(self) -> float:
        """Area/volume: the value given, else a cached grid estimate (see the class docstring)."""
        if self._measure is None:
            self._measure = _estimate_measure(self)
        return self._measure


def _estimate_measure(shape: Shape) -> float:
    lo, hi = shape._lo, shape._hi
    n = 1024 if shape.dim == 2 else 100
    w = (hi - lo) / n
    axes = [lo[k] + (np.arange(n) + 0.5) * w[k] for k in range(shape.dim)]
    total = 0.0
    # slab by slab along the first axis to keep memory small
    for x0 in np.array_split(axes[0], 8):
        grid = np.stack(np.meshgrid(x0, *axes[1:], indexing="ij"), -1).reshape(-1, shape.dim)
        total += np.clip(0.5 - shape.sdf(grid) / w.min(), 0.0, 1.0).sum()
    return float(total * np.prod(w))


# --------------------------------------------------------------------------------------------
# point cloud


@dataclass
class PointCloud:
    """Points that fill a domain, with boundary normals and tags.

    Attributes:
        points: positions, float64 array of shape (N, dim) (length unit of the shape).
        normals: unit outward normals on boundary points, zeros on interior points, float64 (N, dim).
        tags: int32 array of shape (N,), 0 for interior points, other values named in ``tag_names``.
        tag_names: map from tag name to tag value, always with ``"interior": 0``.
        spacing: nominal spacing ``h`` the cloud was generated with.
        lo: lower corner of the domain's bounding box, float64 (dim,).
        hi: upper corner, float64 (dim,).
        dim: spatial dimension, 2 or 3 (taken from ``points`` when left out).
    """

    points: np.ndarray
    normals: np.ndarray
    tags: np.ndarray
    tag_names: dict
    spacing: float
    lo: np.ndarray
    hi: np.ndarray
    dim: int | None = None

    def __post_init__(self):
        self.points = np.ascontiguousarray(self.points, dtype=np.float64)
        self.normals = np.ascontiguousarray(self.normals, dtype=np.float64)
        self.tags = np.ascontiguousarray(self.tags, dtype=np.int32)
        self.lo = np.asarray(self.lo, dtype=np.float64)
        self.hi = np.asarray(self.hi, dtype=np.float64)
        if self.points.ndim != 2 or self.points.shape[1] not in (2, 3):
            raise InvalidInputError(f"points must have shape (N, 2) or (N, 3), got {self.points.shape}")
        if self.dim is None:
            self.dim = self.points.shape[1]
        if self.dim != self.points.shape[1]:
            raise InvalidInputError(f"dim={self.dim} does not match points of shape {self.points.shape}")
        if self.normals.shape != self.points.shape or self.tags.shape != (len(self.points),):
            raise InvalidInputError(
                f"normals {self.normals.shape} and tags {self.tags.shape} must match points {self.points.shape}"
            )
        if self.tag_names.get("interior") != 0:
            raise InvalidInputError(f"tag_names must map 'interior' to 0, got {self.tag_names!r}")

    def __len__(self) -> int:
        return len(self.points)

    def boundary_mask(self) -> np.ndarray:
        """Boolean array (N,), True on boundary points (every tag other than interior)."""
        return self.tags != 0

    def select(self, name: str) -> np.ndarray:
        """Indices (int64, ascending) of the points with tag ``name``.

        ``"boundary"`` selects every non-interior point, whatever its tag.

        Raises:
            InvalidInputError: ``name`` is neither ``"boundary"`` nor a key of ``tag_names``.
        """
        if name == "boundary":
            return np.flatnonzero(self.tags != 0)
        if name not in self.tag_names:
            raise InvalidInputError(f"unknown tag {name!r}; known: {['boundary', *self.tag_names]}")
        return np.flatnonzero(self.tags == self.tag_names[name])


# --------------------------------------------------------------------------------------------
# generation


def generate(
    shape: Shape,
    spacing: float,
    method: str = "lattice",
    boundary: bool = True,
    jitter: float = 0.25,
    seed: int = 0,
) -> PointCloud:
    """Fill ``shape`` with points at nominal spacing ``h = spacing``.

    Interior points keep :math:`\\phi < -h/2`. The lattice has spacing ``h`` and is centred on
    the bounding box, except for a :class:`Box`, whose lattice is fitted to its faces:
    ``round(L_k / h)`` cells of size ``L_k / round(L_k / h)`` along axis ``k``. Boundary points
    come first in the arrays, interior points after them.

    Args:
        shape: a :class:`Box`, :class:`Ball`, :class:`SDFShape` (or any :class:`Shape`).
        spacing: nominal spacing ``h`` (> 0, below the smallest extent of the bounding box).
        method: ``"lattice"``, ``"jittered"`` or ``"scattered"`` (see the module docstring).
        boundary: also put points on the surface, with normals and tags.
        jitter: half-width of the per-axis displacement of ``"jittered"``, in units of ``h``,
            in [0, 0.5]; the minimum spacing is then at least ``(1 - 2 jitter) h`` (up to the
            lattice adjustment of ``h`` above).
        seed: seed of the random generator; equal seeds give identical clouds.

    Returns:
        A :class:`PointCloud`; ``n_interior + n_boundary / 2`` is close to ``measure / h**dim``.

    Raises:
        InvalidInputError: not a shape, bad spacing, method, jitter or seed, or a spacing so small
            that more than 5e7 points would be made.
    """
    if not isinstance(shape, Shape):
        raise InvalidInputError(f"shape must be a Box, Ball or SDFShape, got {type(shape).__name__}")
    try:
        h = float(spacing)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"spacing must be a number, got {spacing!r}") from exc
    extent = float(np.min(shape._hi - shape._lo))
    if not (math.isfinite(h) and 0.0 < h < extent):
        raise InvalidInputError(f"spacing must be > 0 and below the smallest extent {extent:g} of the shape, got {spacing!r}")
    if method not in METHODS:
        raise InvalidInputError(f"method must be one of {METHODS}, got {method!r}")
    jitter = float(jitter)
    if not 0.0 <= jitter <= 0.5:
        raise InvalidInputError(f"jitter must be in [0, 0.5], got {jitter!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InvalidInputError(f"seed must be a non-negative integer, got {seed!r}")
    n_nodes = float(np.prod(np.maximum(1, np.rint((shape._hi - shape._lo) / h)) + 1))
    if n_nodes > _MAX_POINTS:
        raise InvalidInputError(f"spacing {h:g} gives about {n_nodes:.3g} lattice nodes, more than {_MAX_POINTS:.0e}")

    rng_boundary, rng_interior = (np.random.default_rng(s) for s in np.random.SeedSequence(int(seed)).spawn(2))
    dim = shape.dim
    margin = _MARGIN * h
    empty = np.empty((0, dim))
    if boundary or method == "scattered":
        # scattered needs the boundary layer even when not asked for: it holds the relaxed
        # interior points off the surface at the same density as everywhere else
        b_pts, b_nrm, b_tag, names = shape._boundary(h, rng_boundary)
    else:
        b_pts, b_nrm, b_tag, names = empty, empty, np.empty(0, np.int32), {}

    nodes, step = _lattice(shape, h)
    if method == "lattice":
        interior = nodes[shape.sdf(nodes) < -margin]
    else:
        # nodes that could move inside the margin, so density stays even up to it
        # (scattered starts from one uniform point per lattice cell)
        amp = np.full(dim, jitter * h) if method == "jittered" else 0.5 * step
        reach = float(np.linalg.norm(amp))
        cand = nodes[shape.sdf(nodes) < -margin + reach]
        cand = cand + rng_interior.uniform(-1.0, 1.0, cand.shape) * amp
        interior = cand[shape.sdf(cand) < -margin]
        if method == "scattered":
            interior = _relax(interior, b_pts, h, lambda x, old: _push_inside(shape, x, old, margin, h), n_iter=20)

    if not boundary:
        b_pts, b_nrm, b_tag, names = empty, empty, np.empty(0, np.int32), {}
    points = np.concatenate([b_pts, interior])
    normals = np.concatenate([b_nrm, np.zeros_like(interior)])
    tags = np.concatenate([b_tag, np.zeros(len(interior), np.int32)])
    return PointCloud(points, normals, tags, {"interior": 0, **names}, h, shape._lo.copy(), shape._hi.copy())


# --------------------------------------------------------------------------------------------
# internals


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return v / np.where(n > 0.0, n, 1.0)


def _lattice(shape: Shape, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Lattice nodes (M, dim) of ``shape._lattice_axes(h)`` and the per-axis step (dim,)."""
    axes = shape._lattice_axes(h)
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, shape.dim)
    return nodes, np.array([ax[1] - ax[0] for ax in axes])


def _pairs_within(x: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Every unordered pair (i, j), i < j, with ``|x_i - x_j| <= radius``: the library's own
    hash-grid neighbour lists on the CPU backend, in float64."""
    from .neighbors import NeighborList  # deferred: geometry stays importable without Warp set up
    from .particles import Domain, ParticleSet

    n = len(x)
    if n < 2:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    ps = ParticleSet.from_numpy(x, domain=Domain.bounding(x), spacing=radius, device="cpu", dtype="float64")
    off, idx = NeighborList(ps, radius, reorder=False).to_numpy(original=False)
    i = np.repeat(np.arange(n), np.diff(off))
    keep = i < idx
    return i[keep], idx[keep]


def _relax(x: np.ndarray, fixed: np.ndarray, h: float, confine, n_iter: int) -> np.ndarray:
    """Spread ``x`` by a short-range repulsion, with ``fixed`` points pushing but not moving.

    Each step moves point i by :math:`0.75 h \\sum_j (1 - r_{ij}/R)^2 \\hat x_{ij}` (capped at
    ``h/4``), ``R = 1.25 h``, then ``confine(new, old)`` maps the points back into the domain
    (falling back on the old position where it cannot). The pair
    list has a skin of ``0.3 h`` and is rebuilt when some point moved more than half of it.
    """
    nm = len(x)
    if nm == 0:
        return x
    radius, skin = _RELAX_RADIUS * h, _RELAX_SKIN * h
    allp = np.concatenate([x, fixed])
    n, dim = allp.shape
    ref = None
    for _ in range(n_iter):
        if ref is None or np.max(np.sum((allp[:nm] - ref) ** 2, axis=1)) > (0.5 * skin) ** 2:
            i, j = _pairs_within(allp, radius + skin)
            mobile = (i < nm) | (j < nm)
            i, j = i[mobile], j[mobile]
            ref = allp[:nm].copy()
        cols = allp.T.copy()  # (dim, n): contiguous per axis, faster gathers
        d = [cols[k][i] - cols[k][j] for k in range(dim)]
        r = np.sqrt(sum(dk * dk for dk in d))
        w = np.maximum(1.0 - r / radius, 0.0) ** 2 / np.maximum(r, 1e-12 * h)
        move = np.empty((nm, dim))
        for k in range(dim):
            f = w * d[k]
            move[:, k] = (np.bincount(i, f, minlength=n) - np.bincount(j, f, minlength=n))[:nm]
        move *= 0.75 * h
        length = np.sqrt(np.sum(move * move, axis=1))
        move *= np.minimum(1.0, 0.25 * h / np.maximum(length, 1e-300))[:, None]
        allp[:nm] = confine(allp[:nm] + move, allp[:nm])
    return allp[:nm]


def _newton(shape: Shape, x: np.ndarray, level: float, tol: float, steps: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Newton steps :math:`x \\leftarrow x - (\\phi(x) - c) \\nabla\\phi / |\\nabla\\phi|^2` towards
    :math:`\\phi = c`. Returns the points and a mask of those that converged to ``tol``."""
    x = x.copy()
    active = np.arange(len(x))
    for _ in range(steps):
        f = shape.sdf(x[active]) - level
        done = np.abs(f) < tol
        active, f = active[~done], f[~done]
        if len(active) == 0:
            break
        g = shape._gradient(x[active])
        g2 = np.sum(g * g, axis=1)
        x[active] -= (f / np.where(g2 > 1e-24, g2, np.inf))[:, None] * g
    return x, np.abs(shape.sdf(x) - level) < tol


def _push_inside(shape: Shape, x: np.ndarray, old: np.ndarray, margin: float, h: float) -> np.ndarray:
    """Move points with :math:`\\phi \\ge -m` back to :math:`\\phi = -1.01 m`; a point Newton
    cannot bring back returns to ``old`` (which was inside), so :math:`\\phi < -m` always holds."""
    bad = np.flatnonzero(shape.sdf(x) >= -margin)
    if len(bad):
        y, ok = _newton(shape, x[bad], -1.01 * margin, 1e-3 * h, steps=4)
        x[bad] = np.where(ok[:, None], y, old[bad])
    return x


def _surface_points(shape: Shape, h: float, rng: np.random.Generator) -> np.ndarray:
    """Points at spacing about ``h`` on the zero level set of ``shape.sdf``.

    Candidates: a few random points in each lattice cell near the surface, projected onto it by
    Newton steps. Thinning: a maximal independent set of the graph "closer than r" with random
    priorities (Luby's parallel algorithm; with fixed priorities it equals greedy dart throwing).
    Random sequential packing jams at 0.748/r on a curve and 0.70/r^2 on a surface, but a finite
    candidate set stops short of jamming, so ``r`` (0.68 h, 0.76 h) was tuned until the count
    is within a few per cent of length/h or area/h^2. Then relaxation steps along the surface
    (each followed by Newton steps back onto it) even out the gaps.
    """
    dim = shape.dim
    scale = float(np.max(shape._hi - shape._lo))
    tol = 1e-10 * scale
    nodes, step = _lattice(shape, h)
    near = nodes[np.abs(shape.sdf(nodes)) < 0.5 * float(np.linalg.norm(step)) * 1.01]
    k = 4 if dim == 2 else 6
    cand = np.repeat(near, k, axis=0) + rng.uniform(-0.5, 0.5, (len(near) * k, dim)) * step
    cand, ok = _newton(shape, cand, 0.0, tol)
    cand = cand[ok]
    r = (0.68 if dim == 2 else 0.76) * h
    i, j = _pairs_within(cand, r)
    cand = cand[_maximal_independent_set(len(cand), i, j, rng.permutation(len(cand)))]

    def on_surface(y, old):  # tangential moves are small: two Newton steps keep points on the surface
        z = _newton(shape, y, 0.0, tol, steps=2)[0]
        return np.where((np.abs(shape.sdf(z)) < 0.1 * h)[:, None], z, old)

    cand, ok = _newton(shape, _relax(cand, np.empty((0, dim)), h, on_surface, n_iter=30), 0.0, tol)
    return cand[ok]


def _maximal_independent_set(n: int, i: np.ndarray, j: np.ndarray, priority: np.ndarray) -> np.ndarray:
    """Mask of a maximal independent set: repeatedly accept every undecided node whose
    undecided neighbours all have a larger priority, and drop the neighbours of accepted nodes."""
    state = np.zeros(n, np.int8)  # 0 undecided, 1 in, -1 out
    while True:
        live = (state[i] == 0) & (state[j] == 0)
        i, j = i[live], j[live]
        lose = np.zeros(n, bool)
        pi, pj = priority[i], priority[j]
        lose[i[pj < pi]] = True
        lose[j[pi < pj]] = True
        win = (state == 0) & ~lose
        state[win] = 1
        state[j[win[i]]] = -1
        state[i[win[j]]] = -1
        if not np.any(state == 0):
            return state == 1
