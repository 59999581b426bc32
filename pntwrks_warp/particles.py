"""Particle sets: positions and per-particle attributes on one device, 2D and 3D alike.

Positions are stored as ``vec3`` (2D points carry z = 0), because ``wp.HashGrid`` is 3D and one
kernel then serves both dimensions. Arrays are kept in an internal order that
:class:`~pntwrks_warp.neighbors.NeighborList` may change (cell order, for memory coherence);
``perm`` maps internal to original indices so callers and writers see the original order.

The order contract: every public entry point that takes or returns per-particle values (operators,
interpolators, :meth:`ParticleSet.get`, model fields) takes NumPy in the caller's order (the order
of the points given to :meth:`ParticleSet.from_numpy`, that of :meth:`ParticleSet.positions`) and
returns NumPy in that order. A ``wp.array`` is taken only where the set knows it is in its current
internal order: an array of the set itself (``x``, ``fields``), one made by :meth:`to_internal` /
:meth:`internal_array`, or one an operator returned, and only until the set is next reordered.
Anything else is an error, not a silent permutation of the caller's data.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from .errors import InvalidInputError, OutputError
from .kernels import fields as F
from .runtime import launch, resolve_device, resolve_dtype, vec3_type
from .volumes import voronoi_volumes

__all__ = ["Domain", "ParticleSet"]

_SET_IDS = itertools.count()  # ids of particle sets for the order tags (id() values are reused)
_ORDER_TAG = "_pntwrks_order"  # attribute a wp.array carries: (set id, reorders) of the order it is in


@dataclass(frozen=True)
class Domain:
    """Axis-aligned box that holds the particles.

    Attributes:
        lo, hi: corners, length ``dim`` [m].
        periodic: per axis, whether the box wraps around (length ``dim``).
    """

    lo: tuple
    hi: tuple
    periodic: tuple

    def __post_init__(self):
        lo = tuple(float(v) for v in self.lo)
        hi = tuple(float(v) for v in self.hi)
        per = tuple(bool(v) for v in self.periodic) if self.periodic else (False,) * len(lo)
        if len(lo) not in (2, 3) or len(hi) != len(lo) or len(per) != len(lo):
            raise InvalidInputError(
                f"domain lo, hi and periodic need 2 or 3 entries each, got {len(lo)}, {len(hi)}, {len(per)}"
            )
        for a, (l, h) in enumerate(zip(lo, hi)):
            if not np.isfinite(l) or not np.isfinite(h) or not h >= l:
                raise InvalidInputError(f"domain axis {a}: need finite lo <= hi, got lo={l}, hi={h}")
            if per[a] and not h > l:
                raise InvalidInputError(f"domain axis {a} is periodic but has zero length")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)
        object.__setattr__(self, "periodic", per)

    @property
    def dim(self) -> int:
        return len(self.lo)

    def lo3(self) -> np.ndarray:
        return np.array(list(self.lo) + [0.0] * (3 - self.dim))

    def extent3(self) -> np.ndarray:
        return np.array([h - l for l, h in zip(self.lo, self.hi)] + [0.0] * (3 - self.dim))

    def period3(self) -> np.ndarray:
        """Period per axis, 0 on non-periodic axes (the kernels' convention)."""
        return np.where(np.array(list(self.periodic) + [False] * (3 - self.dim)), self.extent3(), 0.0)

    @staticmethod
    def bounding(points: np.ndarray, periodic=None) -> "Domain":
        dim = points.shape[1]
        if len(points) == 0:
            return Domain((0.0,) * dim, (0.0,) * dim, (False,) * dim)
        return Domain(tuple(points.min(axis=0)), tuple(points.max(axis=0)), periodic or (False,) * dim)


_INT32 = np.iinfo(np.int32)


def _numbers(name: str, a, integer: bool = False) -> np.ndarray:
    """``a`` as a NumPy array of real numbers (float64, or int32 with ``integer``), checked: not
    strings, complex or ragged nesting; finite; integers whole and within int32. The error
    names ``name``."""
    try:
        arr = np.asarray(a)
        if arr.dtype == object:  # a list of Python numbers mixed with other objects
            arr = arr.astype(np.float64)
    except (ValueError, TypeError) as e:
        raise InvalidInputError(f"{name}: not an array of real numbers ({e})") from None
    if arr.dtype.kind not in ("biuf" if integer else "iuf"):
        raise InvalidInputError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        rows = np.flatnonzero(~np.isfinite(arr.reshape(len(arr), -1)).all(axis=1)) if arr.ndim else None
        where = "" if rows is None else f" at rows {rows[:10].tolist()}"
        raise InvalidInputError(f"{name} contains NaN or infinity{where}")
    if integer:
        if arr.dtype.kind == "f" and not np.all(arr == np.round(arr)):
            bad = arr[arr != np.round(arr)].flat[0].item()
            raise InvalidInputError(f"{name} must hold whole numbers, got {bad!r}")
        if arr.size and (arr.min() < _INT32.min or arr.max() > _INT32.max):
            raise InvalidInputError(f"{name} must lie within int32 [{_INT32.min}, {_INT32.max}], got "
                                    f"{arr.min().item()} .. {arr.max().item()}")
        return arr.astype(np.int32)
    return arr.astype(np.float64)


def _scalar(name: str, v) -> float:
    """A finite real number (not a bool or string), else InvalidInputError naming ``name``."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise InvalidInputError(f"{name} must be a real number, got {v!r} ({type(v).__name__})")
    v = float(v)
    if not math.isfinite(v):
        raise InvalidInputError(f"{name} must be finite, got {v}")
    return v


def _pad3(a: np.ndarray) -> np.ndarray:
    out = np.zeros((a.shape[0], 3), dtype=np.float64)
    out[:, : a.shape[1]] = a
    return out


class ParticleSet:
    """Points or particles with their attributes, on one device, in one precision.

    Attributes:
        dim: 2 or 3.
        dtype: Warp scalar type of positions and real-valued fields (float32 or float64).
        device: Warp device holding every array.
        x: positions, ``wp.array(vec3, N)`` [m]; z = 0 in 2D.
        normals: unit outward normals on boundary points, zero inside, ``wp.array(vec3, N)``, or None.
        tags: ``wp.array(int32, N)``, codes named by ``tag_names`` (0 = "interior").
        phase: ``wp.array(int32, N)`` phase id.
        volume: ``wp.array(dtype, N)`` [m^dim]; mass: ``wp.array(dtype, N)`` [kg].
        fields: further per-particle arrays (model state) that move with the particles on reorder.
        perm_wp: ``wp.array(int32, N)``: internal index -> original index (``perm`` in NumPy).
        domain: the :class:`Domain` box.
    """

    _core = ("x", "normals", "tags", "phase", "volume", "mass")

    def __init__(self, dim, x, normals, tags, tag_names, phase, volume, mass, domain, spacing):
        self.dim = dim
        self.x, self.normals, self.tags, self.phase, self._volume, self._mass = x, normals, tags, phase, volume, mass
        self._mass_density = None  # mass = this x volume, made with the volume estimate (from_numpy)
        self.tag_names = dict(tag_names)
        self.domain = domain
        self.spacing = spacing
        self.device = x.device
        self.dtype = x.dtype._wp_scalar_type_
        self.fields: dict[str, wp.array] = {}
        self.perm_wp = wp.array(np.arange(x.shape[0], dtype=np.int32), dtype=wp.int32, device=self.device)
        self._perm_np = None
        self._scratch = {}
        self.n_reorders = 0
        self._id = next(_SET_IDS)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_numpy(
        cls,
        points,
        *,
        normals=None,
        tags=None,
        tag_names=None,
        phase=None,
        volume=None,
        mass=None,
        density: float = 1.0,
        spacing: float | None = None,
        domain: Domain | None = None,
        device=None,
        dtype="float32",
    ) -> "ParticleSet":
        """Build a set from NumPy arrays in the caller's order.

        Args:
            points: ``(N, dim)`` positions, dim 2 or 3.
            normals: ``(N, dim)`` unit outward normals (zero rows inside) or None.
            tags: ``(N,)`` integer codes, named by ``tag_names`` (default all "interior").
            phase: ``(N,)`` phase ids (default 0).
            volume: ``(N,)`` or scalar particle volumes [m^dim]; default estimated from the points
                (:func:`~pntwrks_warp.volumes.voronoi_volumes`: Voronoi cells within the domain box,
                closed by the boundary points' tangent planes; ``spacing**dim`` on a lattice).
            mass: ``(N,)`` masses; default ``density * volume``.
            spacing: mean particle spacing h [m]; default estimated from the bounding box.
            domain: bounding box and periodic axes; default the points' bounding box.
        """
        pts = _numbers("points", points)
        if pts.ndim != 2 or pts.shape[1] not in (2, 3):
            raise InvalidInputError(f"points must have shape (N, 2) or (N, 3), got {pts.shape}")
        n, dim = pts.shape
        device = resolve_device(device)
        dtype = resolve_dtype(dtype)
        npf = np.float64 if dtype == wp.float64 else np.float32
        v3 = vec3_type(dtype)

        def per_particle(name, a, dt, shape=(n,)):
            a = _numbers(name, a, integer=dt == np.int32)
            if a.ndim == 0:
                a = np.full(shape, a, dtype=dt)
            if a.shape != shape:
                raise InvalidInputError(f"{name} must have shape {shape}, got {a.shape}")
            return a

        if domain is not None and not isinstance(domain, Domain):
            raise InvalidInputError(f"domain must be a Domain, got {type(domain).__name__}")
        density = _scalar("density", density)
        domain = domain or Domain.bounding(pts)
        if domain.dim != dim:
            raise InvalidInputError(f"domain is {domain.dim}D but points are {dim}D")
        if spacing is None:
            ext = np.maximum(domain.extent3()[:dim], 0.0)
            meas = float(np.prod(ext[ext > 0])) if np.any(ext > 0) else 0.0
            k = int(np.count_nonzero(ext > 0))
            spacing = (meas / max(n, 1)) ** (1.0 / k) if (n and k) else 1.0
        spacing = _scalar("spacing", spacing)
        if not 0 < spacing < np.finfo(np.float64).max ** (1.0 / dim):  # spacing**dim is a volume
            raise InvalidInputError(f"spacing must be > 0 and spacing**{dim} finite, got {spacing}")
        if normals is not None:
            normals = per_particle("normals", normals, np.float64, (n, dim))
        tags = per_particle("tags", 0 if tags is None else tags, np.int32)
        tag_names = dict(tag_names or {"interior": 0})
        tag_names.setdefault("interior", 0)
        unknown = set(np.unique(tags).tolist()) - set(tag_names.values())
        if unknown:
            raise InvalidInputError(f"tags {sorted(unknown)} have no name in tag_names {tag_names}")
        phase = per_particle("phase", 0 if phase is None else phase, np.int32)
        estimate, mass_default = volume is None, mass is None
        volume = per_particle("volume", spacing**dim if estimate else volume, np.float64)
        mass = per_particle("mass", density * volume if mass_default else mass, np.float64)

        def arr(a, dt):
            return wp.array(a, dtype=dt, device=device)

        def real(name, a):
            """``a`` in the set's precision: still finite (float32 ends at 3.4e38), volumes and masses > 0."""
            with np.errstate(over="ignore"):
                out = a.astype(npf)
            if not np.all(np.isfinite(out)):
                raise InvalidInputError(f"{name} has values beyond the range of {dtype.__name__} "
                                        f"(largest magnitude {np.abs(a).max():g})")
            if name in ("volume", "mass") and not np.all(out > 0):
                bad = a[~(out > 0)].flat[0].item()
                raise InvalidInputError(f"{name} must be > 0 in {dtype.__name__}, got {bad!r}")
            return out

        ps = cls(
            dim,
            arr(_pad3(real("points", pts)), v3),
            None if normals is None else arr(_pad3(real("normals", normals)), v3),
            arr(tags, wp.int32),
            tag_names,
            arr(phase, wp.int32),
            arr(real("volume", volume), dtype),
            arr(real("mass", mass), dtype),
            domain,
            spacing,
        )
        if estimate and n:  # estimated on first use (sets made only to search neighbours never pay for it)
            ps._volume = None
            if mass_default:
                ps._mass, ps._mass_density = None, float(density)
        return ps

    @classmethod
    def from_cloud(cls, cloud, *, phase=None, density=1.0, periodic=None, device=None, dtype="float32"):
        """Build a set from a :class:`~pntwrks_warp.geometry.PointCloud`."""
        per = periodic or (False,) * cloud.dim
        normals = cloud.normals if np.any(cloud.tags != 0) else None
        return cls.from_numpy(
            cloud.points,
            normals=normals,
            tags=cloud.tags,
            tag_names=cloud.tag_names,
            phase=phase,
            density=density,
            spacing=cloud.spacing,
            domain=Domain(tuple(cloud.lo), tuple(cloud.hi), per),
            device=device,
            dtype=dtype,
        )

    # ------------------------------------------------------------------ volume and mass
    @property
    def volume(self) -> wp.array:
        """Particle volumes [m^dim], ``wp.array(dtype, N)``, internal order; unless given,
        estimated from the points on first use (:func:`~pntwrks_warp.volumes.voronoi_volumes`)."""
        if self._volume is None:
            if self.device.is_capturing:
                raise InvalidInputError("the particle volumes are estimated on the host on first use: read "
                                        "ParticleSet.volume once before capturing a graph")
            v = voronoi_volumes(self, self.spacing)
            self._volume = wp.array(v.astype(np.float64 if self.dtype == wp.float64 else np.float32),
                                    dtype=self.dtype, device=self.device)
        return self._volume

    @volume.setter
    def volume(self, a) -> None:
        self._volume = a

    @property
    def mass(self) -> wp.array:
        """Particle masses [kg], ``wp.array(dtype, N)``, internal order; default density x volume."""
        if self._mass is None:
            v = self.volume
            self._mass = wp.array((v.numpy().astype(np.float64) * self._mass_density).astype(v.numpy().dtype),
                                  dtype=self.dtype, device=self.device)
        return self._mass

    @mass.setter
    def mass(self, a) -> None:
        self._mass = a

    # ------------------------------------------------------------------ access
    def __len__(self) -> int:
        return self.x.shape[0]

    @property
    def n(self) -> int:
        return self.x.shape[0]

    def add_field(self, name: str, values, dtype=None) -> wp.array:
        """Attach a per-particle array (NumPy in the caller's order, or a ``wp.array`` in the
        current internal order: :meth:`internal_array`) that is permuted with the particles;
        returns the Warp array."""
        if name in self._core:
            raise InvalidInputError(f"field name {name!r} is reserved")
        if isinstance(values, wp.array):
            a, _ = self.from_user(values, f"field {name!r}")
        else:
            v = np.asarray(values)
            if v.shape[0] != self.n:
                raise InvalidInputError(f"field {name!r} has {v.shape[0]} rows, the set has {self.n} particles")
            v = v[self.perm]
            vector = dtype is None and v.ndim == 2 and v.shape[1] in (self.dim, 3)
            a = self._device_values(v) if vector else wp.array(v, dtype=dtype or self.dtype, device=self.device)
        if a.shape[0] != self.n or a.device != self.device:
            raise InvalidInputError(f"field {name!r} must have {self.n} rows on {self.device}")
        self.fields[name] = a
        return a

    # ------------------------------------------------------------------ the order contract
    @property
    def order(self) -> tuple:
        """Token of the current internal order: changes at every reorder (see the module docstring)."""
        return (self._id, self.n_reorders)

    def _owns(self, a: wp.array) -> bool:
        # the set's own arrays follow every reorder (in place or not): always in the current order
        return a is self.x or a is self.normals or any(a is f for f in self.fields.values())

    def is_internal(self, a) -> bool:
        """Whether ``a`` is a ``wp.array`` known to be in this set's current internal order."""
        return isinstance(a, wp.array) and (self._owns(a) or getattr(a, _ORDER_TAG, None) == self.order)

    def internal_array(self, values, dtype=None) -> wp.array:
        """Declare per-particle ``values`` to be in the set's *current internal* order (e.g.
        computed from ``ps.x.numpy()``, or written by one's own kernel reading ``ps.x``) and return
        them as a ``wp.array`` the operators accept until the next reorder. NumPy values are
        copied to the device (``(N, dim)`` or ``(N, 3)`` as ``vec3``); a ``wp.array`` is tagged
        and returned as it is. Values in the caller's order go through :meth:`to_internal`."""
        if isinstance(values, wp.array):
            a = values
            if a.shape[0] != self.n or a.device != self.device:
                raise InvalidInputError(f"a per-particle array must have {self.n} rows on {self.device}, "
                                        f"got shape {a.shape} on {a.device}")
        else:
            a = self._device_values(np.asarray(values), dtype)
        setattr(a, _ORDER_TAG, self.order)
        return a

    def to_internal(self, values, dtype=None) -> wp.array:
        """Per-particle values in the caller's order (NumPy ``(N,)``, or ``(N, dim)`` / ``(N, 3)``
        vectors) as a ``wp.array`` in the current internal order (vectors as ``vec3``)."""
        v = self._user_values(values, "values")
        return self.internal_array(v[self.perm], dtype)

    def _user_values(self, values, what: str) -> np.ndarray:
        """``values`` as a real NumPy array with one row per particle, or a clear error."""
        if isinstance(values, wp.array):
            raise InvalidInputError(
                f"{what} is a wp.array of unknown order: device arrays are read in the particle set's internal "
                "(cell) order, which differs from the caller's after a neighbour-list reorder. Pass NumPy values "
                "in the caller's order (that of ps.positions()), or an array made by ps.to_internal(values) / "
                "ps.internal_array(values_in_internal_order), or returned by an operator, since the last reorder")
        try:
            v = np.asarray(values)
        except Exception as e:  # ragged lists and the like
            raise InvalidInputError(f"{what} cannot be read as an array: {e}") from None
        if v.dtype.kind not in "biuf":
            raise InvalidInputError(f"{what} must hold real numbers, got dtype {v.dtype}")
        if v.ndim == 0 or v.shape[0] != self.n or v.ndim > 2 or (v.ndim == 2 and v.shape[1] not in (self.dim, 3)):
            raise InvalidInputError(f"{what} must have shape ({self.n},) or ({self.n}, {self.dim}), got {v.shape}")
        return v

    def _device_values(self, v: np.ndarray, dtype=None) -> wp.array:
        if v.ndim == 2:
            return wp.array(_pad3(v).astype(np.float64 if self.dtype == wp.float64 else np.float32),
                            dtype=vec3_type(self.dtype), device=self.device)
        return wp.array(v, dtype=dtype or self.dtype, device=self.device)

    def from_user(self, values, what: str = "field") -> tuple[wp.array, bool]:
        """``(array in the internal order, given as NumPy)`` for a public entry point: NumPy in
        the caller's order is moved to the device; a ``wp.array`` must be in the current internal
        order (:meth:`is_internal`), else :class:`InvalidInputError` says how to pass it."""
        if isinstance(values, wp.array):
            if values.shape[0] != self.n or values.device != self.device:
                raise InvalidInputError(f"{what} must have {self.n} rows on {self.device}, got shape "
                                        f"{values.shape} on {values.device}")
            if not self.is_internal(values):
                tag = getattr(values, _ORDER_TAG, None)
                if tag is not None and tag[0] == self._id:
                    raise InvalidInputError(
                        f"{what} was made in an internal order the particle set has left (it was reordered "
                        f"{self.n_reorders - tag[1]} time(s) since): make it again after the reorder")
                self._user_values(values, what)  # raises, saying how to pass it
            return values, False
        return self.to_internal(self._user_values(values, what)), True

    def to_user(self, out: wp.array, as_numpy: bool):
        """An entry point's result: NumPy in the caller's order (``vec3`` as ``(N, dim)``, 3x3
        matrices as ``(N, dim, dim)``) where the input was NumPy, else the ``wp.array`` tagged with
        the current internal order."""
        if not as_numpy:
            setattr(out, _ORDER_TAG, self.order)
            return out
        v = self.to_original(out)
        if out.ndim == 1 and v.ndim == 2 and v.shape[1] == 3:
            return v[:, : self.dim]
        if out.ndim == 1 and v.ndim == 3 and v.shape[1:] == (3, 3):
            return v[:, : self.dim, : self.dim]
        return v

    def to_original(self, values) -> np.ndarray:
        """Return a per-particle array (Warp or NumPy, internal order) in the original order."""
        v = values.numpy() if isinstance(values, wp.array) else np.asarray(values)
        out = np.empty_like(v)
        out[self.perm] = v
        return out

    def positions(self) -> np.ndarray:
        """Positions ``(N, dim)`` float64 in the original order."""
        return self.to_original(self.x)[:, : self.dim].astype(np.float64)

    def get(self, name: str) -> np.ndarray:
        """A core attribute or field by name, as NumPy in the original order ("x" gives (N, dim))."""
        if name == "x":
            return self.positions()
        a = getattr(self, name) if name in self._core else self.fields.get(name)
        if a is None:
            raise InvalidInputError(f"particle set has no attribute or field {name!r}; fields: {sorted(self.fields)}")
        out = self.to_original(a)
        return out[:, : self.dim] if name == "normals" else out

    def select(self, name: str) -> np.ndarray:
        """Original indices of particles with tag ``name`` ("boundary" = every non-interior tag)."""
        tags = self.to_original(self.tags)
        if name == "boundary":
            return np.flatnonzero(tags != self.tag_names.get("interior", 0))
        if name not in self.tag_names:
            raise InvalidInputError(f"unknown tag {name!r}; tags: {sorted(self.tag_names)} and 'boundary'")
        return np.flatnonzero(tags == self.tag_names[name])

    # ------------------------------------------------------------------ reordering
    def reorder(self, order: wp.array, in_place: bool = False) -> None:
        """Permute every per-particle array so that new index k holds old index ``order[k]``.

        ``in_place`` gathers through persistent scratch buffers and copies back, so every array
        keeps its address (a captured CUDA graph stays valid across reorders) and nothing is
        allocated once :meth:`reserve_scratch` ran; it also skips the host-side bookkeeping, which
        the caller does (``NeighborList.check``), so it needs no host sync.
        """
        names, core = zip(*self._core_items())
        if not in_place:
            out = [None if a is None else wp.empty_like(a) for a in core]
            self._gather_core(order, core, out)
            for name, a in zip(names, out):
                setattr(self, name, a)
            for name, a in self.fields.items():
                self.fields[name] = _gather(a, order)
            self._perm_np = None
            self.n_reorders += 1
            return
        tmp = self._core_scratch()
        self._gather_core(order, core, tmp)
        self._gather_core(None, tmp, core)  # copied back: every array keeps its address
        for name, a in self.fields.items():
            t = self._scratch_for(a, None)
            _gather_into(t, a, order)
            wp.copy(a, t)

    def _core_items(self) -> list:
        """(attribute, array or None) of the arrays :func:`F.gather_particles` permutes, in its order."""
        # volume and mass not estimated yet stay so (estimated later from the reordered points)
        lazy = {"volume": self._volume, "mass": self._mass}
        return [(name, lazy[name] if name in lazy else getattr(self, name)) for name in self._core] + [
            ("perm_wp", self.perm_wp)]

    def _core_scratch(self) -> list:
        """The in-place reorder's buffer of each core array (None where the array is)."""
        return [None if a is None else self._scratch_for(a, name) for name, a in self._core_items()]

    def _gather_core(self, order, src: list, dst: list) -> None:
        # x, normals, tags, phase, volume, mass and perm in one launch and one pass over ``order``,
        # not one gather each
        launch(F.GATHER_PARTICLES[self.dtype], self.n, [order, *src, *dst], self.device)

    def _scratch_for(self, a: wp.array, name: str | None) -> wp.array:
        # core arrays are gathered in one launch, so each needs its own buffer; fields, gathered
        # one at a time, share one per dtype and shape
        key = (name, a.dtype, a.shape)
        if key not in self._scratch:
            self._scratch[key] = wp.empty_like(a)
        return self._scratch[key]

    def reserve_scratch(self) -> None:
        """Allocate the buffers of in-place reorders now (not inside a graph capture)."""
        self._core_scratch()
        for a in self.fields.values():
            self._scratch_for(a, None)

    def restore_order(self, saved) -> None:
        """Put the set back in a saved internal order (``perm`` as a restart stored it), so a
        restarted run's neighbour builds and reductions see the points in the order they had;
        :class:`OutputError` when ``saved`` is not a permutation of this set."""
        saved = np.asarray(saved, dtype=np.int64)
        now = self.perm
        if saved.shape != now.shape or not np.array_equal(np.sort(saved), np.arange(self.n)):
            raise OutputError(f"the restart state holds {saved.shape[0]} particles, the set {self.n}")
        rank = np.empty_like(now)
        rank[now] = np.arange(self.n)
        order = rank[saved]
        if not np.array_equal(order, np.arange(self.n)):
            self.reorder(wp.array(order.astype(np.int32), dtype=wp.int32, device=self.device))

    def reordered_on_device(self, count: int) -> None:
        """Record ``count`` in-place reorders done on the device (drops the cached ``perm``)."""
        if count:
            self._perm_np = None
            self.n_reorders += int(count)

    @property
    def perm(self) -> np.ndarray:
        """Internal index -> original index (NumPy copy of ``perm_wp``, cached until a reorder)."""
        if self._perm_np is None:
            self._perm_np = self.perm_wp.numpy().astype(np.int64)
        return self._perm_np


def _gather(a: wp.array, order: wp.array) -> wp.array:
    out = wp.empty_like(a)
    _gather_into(out, a, order)
    return out


def _gather_into(out: wp.array, a: wp.array, order: wp.array) -> None:
    if a.ndim > 2:
        raise InvalidInputError(f"per-particle arrays must be 1D or 2D to be reordered, got shape {a.shape}")
    kernel = F.gather_rows if a.ndim == 1 else F.gather_rows_2d
    launch(kernel, a.shape[0], [order, a, out], a.device)
