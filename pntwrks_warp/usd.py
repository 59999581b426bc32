"""USD output: a run as an animated ``UsdGeom.Points`` that usdview, Omniverse, Houdini and Blender
play, written frame by frame without ever rewriting what is on disk.

Layout (``run.usd`` and the folder ``run_frames/`` beside it; keep them together)::

    run.usd                       the root layer (crate): the prim, its static attributes as plain
                                  values, and value-clip metadata naming one clip per frame
    run_frames/frame_000000.usdc  frame 0: the time samples of everything that changes
    run_frames/manifest.usda      the attributes the clips carry

With ``mesh_prim_path`` the stage also holds a ``UsdGeom.Mesh`` (3D; a ``UsdGeom.BasisCurves``
of linear polylines in 2D), e.g. a phase interface, whose points and topology change every frame: its values go into the same per-frame clips (a second
prim in each clip layer, a second clip set on the mesh prim), so it keeps the same guarantees.

Each frame's clip is written once, to a temporary name renamed into place, and the small root
layer is then rewritten the same way, so a frame costs its own bytes (the whole-stage saves this
replaces grew quadratically with the run) and an interrupted run keeps a playable animation of
every frame saved. Attributes that never change (``widths``, the fields a model names static such
as ``phase``, and ``points`` of fixed points) are stored once in the root layer; each frame checks
they did not change. USD resolves clip values exactly like time samples (``attr.Get(code)``,
``attr.GetTimeSamples()``), interpolating between frames as usual.
"""

from __future__ import annotations

import contextlib
import math
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .colormaps import CATEGORICAL, COLORMAPS, NAN_COLOR, categorical_table
from .colormaps import colormap as apply_colormap
from .errors import InvalidInputError, OutputError
from .writers import _check_dim, _check_fields, _check_names, _check_positions, _check_step_time

__all__ = ["WriterUSD"]

_COLORS = 256  # palette entries of displayColor (8-bit colour), plus one for NaN


class WriterUSD:
    """Write a run as an animated ``UsdGeom.Points`` (see the module docstring for the files).

    Each frame gives, at time code ``time * time_codes_per_second``: ``points`` (2D positions get
    z = 0), ``widths`` (one per particle), ``extent``, the custom ``pntwrks:step``, a primvar per
    requested field (vertex interpolation; (N,) float -> ``float[]``, (N,) int/bool -> ``int[]``,
    (N, 3) -> ``float3[]``, other (N, k) -> ``float[]`` with element size k; values are stored as
    float32/int32) and, with ``color_by``, ``displayColor`` as an indexed primvar: a palette of 256
    colours of the colormap over the colour range (stored once) and an index per point (what a
    renderer shows is 8-bit colour anyway; ``primvar.ComputeFlattened(code)`` gives the colours).

    Args:
        path: ``.usd`` / ``.usdc`` (binary crate, recommended) or ``.usda`` (text). An existing
            run there (root layer and frames folder) is replaced.
        dim: spatial dimension, 2 or 3.
        fields: names of the fields to write as primvars (valid USD identifiers).
        color_by: field that colours the points; one of the requested fields or any other field
            passed to every :meth:`write_frame` (e.g. ``"phase"``); (N, k) fields are coloured by
            their Euclidean norm. None writes no ``displayColor``.
        colormap: one of :data:`pntwrks_warp.colormaps.COLORMAPS`. A categorical map (``tab10``)
            colours an integer label (a phase id) k with its colour k mod 10: the palette is the
            map's colours, ``color_range`` is not used, and ``color_by`` must be a 1-D field.
        color_range: ``(vmin, vmax)``; None takes the finite range of the first frame, so colours
            mean the same at every frame.
        width: particle width used when :meth:`write_frame` gets no ``widths`` [m].
        time_codes_per_second: time codes per second of simulated time; also the stage's
            timeCodesPerSecond and framesPerSecond (``metersPerUnit`` is 1: lengths in metres).
        prim_path: absolute path of the Points prim; its ancestors become Xforms and the top one
            the default prim.
        save_every: rewrite the root layer every this many frames (and at close); each frame's
            clip is written at once, but only frames the root names play.
        metadata: run metadata (str, bool, int, float values) stored as the layer's customLayerData.
        static: names that never change during the run, stored once: ``"positions"`` (fixed
            points), field names; ``widths`` are static unless the first frame passes them.
        mesh_prim_path: absolute path of a ``UsdGeom.Mesh`` written every frame (points,
            faceVertexCounts, faceVertexIndices, extent all time-varying; ``subdivisionScheme``
            none, right-handed winding); in 2D a ``UsdGeom.BasisCurves`` (linear, non-periodic;
            points, curveVertexCounts, extent time-varying; constant ``widths`` = ``width``);
            every :meth:`write_frame` then passes ``mesh``. None: no mesh. It must not be the
            points prim, nor its ancestor or descendant.
        mesh_color: RGB in [0, 1] of the mesh's constant ``displayColor``, or None for none.

    Raises:
        InvalidInputError: a bad argument (named in the message).
        OutputError: the files cannot be written.
    """

    def __init__(self, path, *, dim: int, fields: Sequence[str], color_by: str | None = None,
                 colormap: str = "viridis", color_range: tuple[float, float] | None = None,
                 width: float = 0.01, time_codes_per_second: float = 24.0,
                 prim_path: str = "/World/particles", save_every: int = 1,
                 metadata: Mapping[str, Any] | None = None, static: Sequence[str] = (),
                 mesh_prim_path: str | None = None, mesh_color: Sequence[float] | None = None):
        try:
            from pxr import Sdf, Tf  # imported here so HDF5-only runs don't load USD
        except ImportError as e:
            raise OutputError(f"USD output needs usd-core, which cannot be imported here ({e}): install it "
                              "(pip install usd-core) or set output.usd = false") from None

        self.path = Path(path)
        if self.path.suffix not in (".usd", ".usdc", ".usda"):
            raise InvalidInputError(f"WriterUSD path must end in .usd, .usdc or .usda, got {str(path)!r}")
        self.dim = _check_dim(dim)
        self.fields = _check_names(fields, "WriterUSD")
        bad = [name for name in self.fields if not Tf.IsValidIdentifier(name)]
        if bad:
            raise InvalidInputError(f"WriterUSD: field names {bad} are not valid USD identifiers")
        if colormap not in COLORMAPS:
            raise InvalidInputError(f"unknown colormap {colormap!r}; valid names: {', '.join(COLORMAPS)}")
        if color_by is not None and (not isinstance(color_by, str) or not color_by):
            raise InvalidInputError(f"color_by must be a field name or None, got {color_by!r}")
        if color_range is not None:
            try:
                lo, hi = (float(v) for v in color_range)
            except (TypeError, ValueError):
                raise InvalidInputError(f"color_range must be (vmin, vmax), got {color_range!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise InvalidInputError(f"color_range must be finite with vmin <= vmax, got {color_range!r}")
            color_range = (lo, hi)
        if not (isinstance(width, (int, float)) and math.isfinite(width) and width >= 0):
            raise InvalidInputError(f"width must be a finite number >= 0, got {width!r}")
        if not (isinstance(time_codes_per_second, (int, float)) and math.isfinite(time_codes_per_second)
                and time_codes_per_second > 0):
            raise InvalidInputError(f"time_codes_per_second must be > 0, got {time_codes_per_second!r}")
        if isinstance(save_every, bool) or not isinstance(save_every, int) or save_every < 1:
            raise InvalidInputError(f"save_every must be an integer >= 1, got {save_every!r}")
        if not (isinstance(prim_path, str) and Sdf.Path.IsValidPathString(prim_path)
                and Sdf.Path(prim_path).IsAbsolutePath() and Sdf.Path(prim_path).IsPrimPath()):
            raise InvalidInputError(
                f"prim_path must be an absolute prim path such as '/World/particles', got {prim_path!r}")
        if mesh_prim_path is not None:
            if not (isinstance(mesh_prim_path, str) and Sdf.Path.IsValidPathString(mesh_prim_path)
                    and Sdf.Path(mesh_prim_path).IsAbsolutePath() and Sdf.Path(mesh_prim_path).IsPrimPath()):
                raise InvalidInputError(f"mesh_prim_path must be an absolute prim path such as '/World/interface', "
                                        f"got {mesh_prim_path!r}")
            a, b = Sdf.Path(prim_path), Sdf.Path(mesh_prim_path)
            if a.HasPrefix(b) or b.HasPrefix(a):  # clips of a prim apply to its descendants too
                raise InvalidInputError(f"mesh_prim_path {mesh_prim_path!r} must not be prim_path {prim_path!r}, "
                                        "nor its ancestor or descendant")
        if mesh_color is not None:
            c = np.asarray(mesh_color, dtype=np.float64) if np.ndim(mesh_color) == 1 else np.zeros(0)
            if c.shape != (3,) or not np.all((c >= 0) & (c <= 1)):
                raise InvalidInputError(f"mesh_color must be 3 numbers in [0, 1], got {mesh_color!r}")
            mesh_color = tuple(float(v) for v in c)
        custom = {}
        for key, value in (metadata or {}).items():
            if not isinstance(key, str) or not isinstance(value, (str, bool, int, float)):
                raise InvalidInputError(
                    f"USD metadata[{key!r}] must be str, bool, int or float, got {type(value).__name__}")
            custom[key] = value
        self.color_by, self.colormap, self.color_range = color_by, colormap, color_range
        self.width = float(width)
        self.time_codes_per_second = float(time_codes_per_second)
        self.save_every = save_every
        self.prim_path = prim_path
        self.mesh_prim_path, self.mesh_color = mesh_prim_path, mesh_color
        self.static_names = frozenset(static)
        self.custom = custom
        self.frames_dir = self.path.with_name(self.path.stem + "_frames")
        self.frames_written = 0
        self._codes: list[float] = []  # time code of each frame whose clip is on disk
        self._static: dict[str, np.ndarray] | None = None  # attribute -> the value stored once
        self._kinds: dict[str, Any] = {}  # attribute the clips carry -> (value type name, element size)
        self._mesh_kinds: dict[str, Any] = {}  # the same for the mesh prim
        self._static_kinds: dict[str, Any] = {}
        self._open = True
        try:
            self.frames_dir.mkdir(parents=True, exist_ok=True)
            for old in self.frames_dir.glob("frame_*.usd*"):  # an earlier run's frames
                old.unlink()
            self.path.unlink(missing_ok=True)
        except OSError as e:
            raise OutputError(f"cannot prepare the USD output {self.path}: {e}") from None

    # ------------------------------------------------------------------ a frame's values
    def _values(self, pos: np.ndarray, data: dict, widths, fields) -> dict[str, tuple]:
        """Attribute name -> (numpy value, Sdf type name, element size) of one frame."""
        from pxr import Sdf

        t = Sdf.ValueTypeNames
        n = pos.shape[0]
        p3 = np.zeros((n, 3), dtype=np.float32)
        p3[:, : self.dim] = pos
        w = np.asarray(self.width if widths is None else widths, dtype=np.float64)
        if w.ndim == 0:
            w = np.full(n, float(w))
        if w.shape != (n,) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise InvalidInputError(f"widths must be a scalar or shape ({n},), finite and >= 0, got shape {w.shape}")
        half = float(w.max()) / 2 if n else 0.0
        lo, hi = (p3.min(axis=0) - half, p3.max(axis=0) + half) if n else (np.zeros(3), np.zeros(3))
        out = {"points": (p3, t.Point3fArray, 1), "widths": (w.astype(np.float32), t.FloatArray, 1),
               "extent": (np.stack([lo, hi]).astype(np.float32), t.Float3Array, 1)}
        for name, a in data.items():
            if a.dtype.kind in "biu" and a.ndim == 1:
                if a.size and (a.min() < -2**31 or a.max() >= 2**31):
                    raise InvalidInputError(f"field {name!r} has integers outside the int32 range USD stores")
                out[f"primvars:{name}"] = (np.ascontiguousarray(a, dtype=np.int32), t.IntArray, 1)
            elif a.ndim == 2 and a.shape[1] == 3:
                out[f"primvars:{name}"] = (np.ascontiguousarray(a, dtype=np.float32), t.Float3Array, 1)
            else:
                k = 1 if a.ndim == 1 else a.shape[1]
                out[f"primvars:{name}"] = (np.ascontiguousarray(a, dtype=np.float32).ravel(), t.FloatArray, k)
        if self.color_by is not None:
            if self.color_by not in (fields or {}):
                raise InvalidInputError(
                    f"color_by field {self.color_by!r} not among the given fields {sorted(fields or {})}")
            c = np.asarray(fields[self.color_by])
            if c.ndim not in (1, 2) or c.shape[0] != n or c.dtype.kind not in "biuf":
                raise InvalidInputError(
                    f"color_by field {self.color_by!r} must have shape ({n},) or ({n}, k), got {c.shape}")
            if self.colormap in CATEGORICAL:
                if c.ndim != 1:
                    raise InvalidInputError(f"color_by field {self.color_by!r} has shape {c.shape}: the "
                                            f"categorical colormap {self.colormap!r} colours labels, shape ({n},)")
                table = categorical_table(self.colormap)
                c = c.astype(np.float64)
                ok = np.isfinite(c)
                idx = np.full(n, len(table), dtype=np.int32)  # NaN, inf: the last (grey) entry
                idx[ok] = np.mod(np.rint(c[ok]), len(table)).astype(np.int32)
                out["primvars:displayColor"] = (np.concatenate([table, [NAN_COLOR]]).astype(np.float32),
                                                t.Color3fArray, 1)
                out["primvars:displayColor:indices"] = (idx, t.IntArray, 1)
                return out
            c = np.linalg.norm(c.astype(np.float64), axis=1) if c.ndim == 2 else c.astype(np.float64)
            if self.color_range is None:
                finite = c[np.isfinite(c)]
                self.color_range = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
            # an indexed primvar: a palette of the colormap (stored once) and an index per point
            # (4 B, and crate compresses runs of equal indices) instead of 12 B of colour per point
            lo, hi = self.color_range
            pal = np.linspace(lo, hi, _COLORS)
            palette = np.concatenate([apply_colormap(self.colormap, pal, lo, hi), [NAN_COLOR]]).astype(np.float32)
            scale = (_COLORS - 1) / (hi - lo) if hi > lo else 0.0
            with np.errstate(invalid="ignore"):
                idx = np.clip(np.rint((c - lo) * scale), 0, _COLORS - 1)
            idx = np.where(np.isnan(c), _COLORS, idx).astype(np.int32)
            out["primvars:displayColor"] = (palette, t.Color3fArray, 1)
            out["primvars:displayColor:indices"] = (idx, t.IntArray, 1)
        return out

    def _static_set(self, widths_given: bool) -> set[str]:
        names = {f"primvars:{f}" for f in self.static_names if f in self.fields}
        if "positions" in self.static_names:
            names.add("points")
        if not widths_given:
            names.add("widths")
        if {"points", "widths"} <= names:
            names.add("extent")
        if self.color_by is not None:
            names.add("primvars:displayColor")  # the palette: the colour range is fixed by the first frame
            if self.color_by in self.static_names:
                names.add("primvars:displayColor:indices")
        return names

    def _mesh_values(self, mesh) -> dict[str, tuple]:
        """Attribute name -> (numpy value, Sdf type name, element size) of the mesh of one frame."""
        from pxr import Sdf

        t = Sdf.ValueTypeNames
        try:
            v, tri = (np.asarray(a) for a in mesh)
        except (TypeError, ValueError):
            raise InvalidInputError("mesh must be (vertices (V, 3), triangles (T, 3)), in 2D (points (P, 2), "
                                    "counts (C,))") from None
        if self.dim == 2:  # polylines
            if v.ndim != 2 or v.shape[1] != 2 or tri.ndim != 1 or tri.dtype.kind not in "iu" or \
                    (tri.size and tri.min() < 2) or int(tri.sum()) != len(v) or not np.all(np.isfinite(v)):
                raise InvalidInputError(f"2D mesh must be finite points (P, 2) and integer counts (C,) >= 2 summing "
                                        f"to P, got {v.shape} and {tri.shape} {tri.dtype}")
            p3 = np.zeros((len(v), 3), dtype=np.float32)
            p3[:, :2] = v
            box = np.stack([p3.min(axis=0), p3.max(axis=0)]) if len(v) else np.zeros((2, 3), dtype=np.float32)
            return {"points": (p3, t.Point3fArray, 1), "curveVertexCounts": (tri.astype(np.int32), t.IntArray, 1),
                    "extent": (box, t.Float3Array, 1)}
        if v.ndim != 2 or v.shape[1] != 3 or tri.ndim != 2 or tri.shape[1] != 3 or tri.dtype.kind not in "iu":
            raise InvalidInputError(f"mesh must be vertices (V, 3) and integer triangles (T, 3), got {v.shape} and "
                                    f"{tri.shape} {tri.dtype}")
        if tri.size and (tri.min() < 0 or tri.max() >= len(v)):
            raise InvalidInputError("mesh triangle indices out of range of its vertices")
        if not np.all(np.isfinite(v)):
            raise InvalidInputError("mesh vertices must be finite")
        v = v.astype(np.float32)
        box = np.stack([v.min(axis=0), v.max(axis=0)]) if len(v) else np.zeros((2, 3), dtype=np.float32)
        return {"points": (v, t.Point3fArray, 1), "faceVertexCounts": (np.full(len(tri), 3, np.int32), t.IntArray, 1),
                "faceVertexIndices": (tri.astype(np.int32).ravel(), t.IntArray, 1), "extent": (box, t.Float3Array, 1)}

    def write_frame(self, step: int, time: float, positions, fields: Mapping[str, Any] | None = None,
                    widths=None, mesh=None) -> None:
        """Add one frame at time code ``time * time_codes_per_second``.

        Args:
            step: solver step number (stored as ``pntwrks:step``).
            time: simulated time [s]; must increase from frame to frame.
            positions: array of shape (N, dim).
            fields: dict name -> array of shape (N,) or (N, k); every requested field (and
                ``color_by``) must be present, other entries are ignored.
            widths: None (use ``width``), a scalar, or an array of shape (N,).
            mesh: with ``mesh_prim_path``: ``(vertices (V, 3) [m], triangles (T, 3))`` of this
                frame (may be empty); without it: None.

        Raises:
            InvalidInputError: wrong shapes, a missing field, non-increasing time, a static
                attribute that changed.
            OutputError: the writer is closed or writing failed (the frames saved before stay).
        """
        if not self._open:
            raise OutputError(f"WriterUSD for {self.path} is closed")
        step, time = _check_step_time(step, time)
        code = time * self.time_codes_per_second
        if self._codes and code <= self._codes[-1]:
            last = self._codes[-1] / self.time_codes_per_second
            raise InvalidInputError(f"time must increase between frames: got {time} after {last}")
        pos = _check_positions(positions, self.dim)
        values = self._values(pos, _check_fields(fields, self.fields, pos.shape[0]), widths, fields)
        if (mesh is None) != (self.mesh_prim_path is None):
            raise InvalidInputError("write_frame needs mesh exactly when the writer has a mesh_prim_path "
                                    f"({self.mesh_prim_path!r})")
        mesh_values = None if mesh is None else self._mesh_values(mesh)
        if self._static is None:  # the first frame fixes what is stored once
            self._static = {k: values[k][0] for k in self._static_set(widths is not None)}
            self._static_kinds = {k: values[k][1:] for k in self._static}
            self._kinds = {k: v[1:] for k, v in values.items() if k not in self._static}
            self._kinds["pntwrks:step"] = None
            self._mesh_kinds = {k: v[1:] for k, v in (mesh_values or {}).items()}
            self._write_manifest()
        for k, v in self._static.items():
            if not np.array_equal(values[k][0], v):
                what = "positions" if k == "points" else k.removeprefix("primvars:")
                raise InvalidInputError(f"USD attribute {k} is stored once ({what} was declared static) but "
                                        f"changed at step {step}")
        self._write_clip(len(self._codes), code, step, values, mesh_values)
        self._codes.append(code)
        self.frames_written += 1
        if self.frames_written % self.save_every == 0 or self.frames_written == 1:
            self._save()

    # ------------------------------------------------------------------ files
    def _clip_name(self, index: int) -> str:
        return f"frame_{index:06d}.usdc"

    def _export(self, layer, path: Path, what: str) -> None:
        """``layer`` to ``path`` through a temporary file renamed into place (a full disk or a
        kill leaves the previous file whole: Sdf's own save was measured to truncate it)."""
        from pxr import Tf

        tmp = path.with_name(f".{path.name}.tmp{os.getpid()}{path.suffix}")
        try:
            ok = layer.Export(str(tmp))
            if ok:
                os.replace(tmp, path)
        except (Tf.ErrorException, OSError, RuntimeError) as e:
            text = str(e).strip()
            ok, why = False, f": {text.splitlines()[0][:200] if text else type(e).__name__}"
        else:
            why = ""
        if not ok:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise OutputError(f"writing {what} ({path}) failed{why}; the frames saved before are kept, and "
                              "pntwrks run --restart rebuilds the USD output from the HDF5 frames")

    def _over(self, layer):
        from pxr import Sdf

        return Sdf.CreatePrimInLayer(layer, self.prim_path)

    def _attr_spec(self, prim_spec, name: str, kind):
        from pxr import Sdf

        if kind is None:  # pntwrks:step
            return Sdf.AttributeSpec(prim_spec, name, Sdf.ValueTypeNames.Int64, Sdf.VariabilityVarying, True)
        spec = Sdf.AttributeSpec(prim_spec, name, kind[0])
        if name.startswith("primvars:") and not name.endswith(":indices"):
            spec.SetInfo("interpolation", "vertex")
            if kind[1] != 1:
                spec.SetInfo("elementSize", kind[1])
        return spec

    def _write_manifest(self) -> None:
        from pxr import Sdf

        layer = Sdf.Layer.CreateAnonymous(".usda")
        prim = self._over(layer)
        for name, kind in self._kinds.items():
            self._attr_spec(prim, name, kind)
        if self.mesh_prim_path is not None:
            mesh = Sdf.CreatePrimInLayer(layer, self.mesh_prim_path)
            for name, kind in self._mesh_kinds.items():
                self._attr_spec(mesh, name, kind)
        self._export(layer, self.frames_dir / "manifest.usda", "the USD clip manifest")

    def _write_clip(self, index: int, code: float, step: int, values: dict, mesh_values) -> None:
        from pxr import Sdf

        layer = Sdf.Layer.CreateAnonymous(".usdc")
        prim = self._over(layer)
        for name, kind in self._kinds.items():
            spec = self._attr_spec(prim, name, kind)
            layer.SetTimeSample(spec.path, code, step if kind is None else _vt(values[name][0], kind[0]))
        if mesh_values is not None:
            mesh = Sdf.CreatePrimInLayer(layer, self.mesh_prim_path)
            for name, kind in self._mesh_kinds.items():
                spec = self._attr_spec(mesh, name, kind)
                layer.SetTimeSample(spec.path, code, _vt(mesh_values[name][0], kind[0]))
        self._export(layer, self.frames_dir / self._clip_name(index), f"USD frame {index}")

    def _save(self) -> None:
        """The root layer: the prim, the static values, the clips of every frame written. Made with
        Sdf alone (a Usd.Stage would compose the clips, opening every frame file at each save)."""
        from pxr import Sdf, Vt

        layer = Sdf.Layer.CreateAnonymous(self.path.suffix)
        layer.timeCodesPerSecond = layer.framesPerSecond = self.time_codes_per_second
        layer.pseudoRoot.SetInfo("upAxis", "Z")
        layer.pseudoRoot.SetInfo("metersPerUnit", 1.0)  # lengths in metres
        if self.custom:
            layer.customLayerData = self.custom
        names = Sdf.Path(self.prim_path).GetPrefixes()
        layer.defaultPrim = names[0].name
        parent = layer
        for k, path in enumerate(names):
            parent = Sdf.PrimSpec(parent, path.name, Sdf.SpecifierDef, "Points" if k == len(names) - 1 else "Xform")
        for name, kind in self._kinds.items():  # declared here, valued by the clips
            self._attr_spec(parent, name, kind)
        for name, value in (self._static or {}).items():  # stored once, as plain values
            kind = self._static_kinds[name]
            self._attr_spec(parent, name, kind).default = _vt(value, kind[0])
        mesh = None
        if self.mesh_prim_path is not None:
            mesh = _define(layer, self.mesh_prim_path, "Mesh" if self.dim == 3 else "BasisCurves")
            for name, kind in self._mesh_kinds.items():
                self._attr_spec(mesh, name, kind)
            t = Sdf.ValueTypeNames
            if self.dim == 3:  # marching-cubes triangles are the surface itself: a renderer must not subdivide them
                Sdf.AttributeSpec(mesh, "subdivisionScheme", t.Token, Sdf.VariabilityUniform).default = "none"
                Sdf.AttributeSpec(mesh, "orientation", t.Token, Sdf.VariabilityUniform).default = "rightHanded"
            else:
                Sdf.AttributeSpec(mesh, "type", t.Token, Sdf.VariabilityUniform).default = "linear"
                Sdf.AttributeSpec(mesh, "wrap", t.Token, Sdf.VariabilityUniform).default = "nonperiodic"
                widths = Sdf.AttributeSpec(mesh, "widths", t.FloatArray)
                widths.SetInfo("interpolation", "constant")
                widths.default = Vt.FloatArray([self.width])
            if self.mesh_color is not None:
                color = Sdf.AttributeSpec(mesh, "primvars:displayColor", t.Color3fArray)
                color.SetInfo("interpolation", "constant")
                color.default = Vt.Vec3fArray([self.mesh_color])
        if self._codes:
            frames = os.path.relpath(self.frames_dir, self.path.parent)
            for spec, path in ((parent, self.prim_path), (mesh, self.mesh_prim_path)):
                if spec is None:
                    continue
                spec.SetInfo("clips", {"default": {
                    "assetPaths": Sdf.AssetPathArray([Sdf.AssetPath(f"./{frames}/{self._clip_name(k)}")
                                                      for k in range(len(self._codes))]),
                    "primPath": path,
                    "active": Vt.Vec2dArray([(c, k) for k, c in enumerate(self._codes)]),
                    "times": Vt.Vec2dArray([(c, c) for c in self._codes]),
                    "manifestAssetPath": Sdf.AssetPath(f"./{frames}/manifest.usda")}})
            layer.startTimeCode, layer.endTimeCode = self._codes[0], self._codes[-1]
        self._export(layer, self.path, "the USD root layer")

    def close(self) -> None:
        """Write the root layer naming every frame written (idempotent)."""
        if self._open:
            self._open = False
            if self._codes:
                self._save()

    def __enter__(self) -> WriterUSD:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _define(layer, path: str, type_name: str):
    """A ``def`` prim spec of ``type_name`` at ``path``, with ``def Xform`` ancestors where the layer
    has none yet."""
    from pxr import Sdf

    parent = layer.pseudoRoot
    names = Sdf.Path(path).GetPrefixes()
    for k, p in enumerate(names):
        spec = layer.GetPrimAtPath(p)
        if spec is None:
            spec = Sdf.PrimSpec(parent, p.name, Sdf.SpecifierDef, type_name if k == len(names) - 1 else "Xform")
        parent = spec
    return parent


def _vt(a: np.ndarray, type_name):
    """A NumPy array as the Vt array of USD value type ``type_name``."""
    from pxr import Sdf, Vt

    t = Sdf.ValueTypeNames
    if type_name == t.IntArray:
        return Vt.IntArray.FromNumpy(np.ascontiguousarray(a, dtype=np.int32))
    if type_name in (t.Point3fArray, t.Float3Array, t.Color3fArray):
        return Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(a, dtype=np.float32).reshape(-1, 3))
    return Vt.FloatArray.FromNumpy(np.ascontiguousarray(a, dtype=np.float32).ravel())
