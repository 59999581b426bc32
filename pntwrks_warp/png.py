"""PNG snapshots of a 2D field (or the mid-plane z slice of a 3D one).

Each pixel shows the value of its nearest particle within the neighbour radius (a Voronoi
picture: no smoothing hides the resolution), through a colormap; pixels with no particle
nearby are background grey. The encoder is the PNG format itself (zlib + CRC from the
standard library), so snapshots need no imaging package. Files are written to a temporary
name and renamed, so an interrupted run never leaves a truncated image.
"""

from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path

import numpy as np
import warp as wp

from .colormaps import colormap
from .kernels import implicit as KI
from .runtime import launch

__all__ = ["encode_png", "write_png", "SnapshotPNG"]

_BACKGROUND = (200, 200, 200)


def encode_png(rgb: np.ndarray) -> bytes:
    """PNG bytes of an ``(H, W, 3)`` uint8 image (row 0 at the top)."""
    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[r].tobytes() for r in range(h))  # filter type 0 per row

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))


def write_png(path, rgb: np.ndarray) -> None:
    """Write ``rgb`` to ``path`` atomically (temporary file, then rename)."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_bytes(encode_png(rgb))
    os.replace(tmp, path)


class SnapshotPNG:
    """Writes ``<dir>/frame_XXXX.png`` of one field at each frame.

    Args:
        directory: output folder (created).
        lo, hi: the domain box (2 or 3 entries) the image spans (x right, y up).
        pixels: pixels along the longer side.
        colormap_name: a :mod:`pntwrks_warp.colormaps` name; value_range: fixed (vmin, vmax) or
            None for each frame's own range.
    """

    def __init__(self, directory, lo, hi, *, pixels: int = 512, colormap_name: str = "viridis", value_range=None):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        ext = hi[:2] - lo[:2]
        scale = pixels / ext.max()
        self.w, self.h = max(1, int(round(ext[0] * scale))), max(1, int(round(ext[1] * scale)))
        xs = lo[0] + (np.arange(self.w) + 0.5) / self.w * ext[0]
        ys = hi[1] - (np.arange(self.h) + 0.5) / self.h * ext[1]  # row 0 is the top
        gx, gy = np.meshgrid(xs, ys)
        self.pixels_xy = np.stack([gx.ravel(), gy.ravel()], 1)
        if len(lo) == 3:
            self.pixels_xy = np.concatenate([self.pixels_xy, np.full((len(self.pixels_xy), 1), 0.5 * (lo[2] + hi[2]))], 1)
        self.cmap, self.range = colormap_name, value_range
        self._nearest = None
        self._key = None

    def _map(self, neighbors) -> np.ndarray:
        """Nearest particle (internal index) of each pixel, -1 where none is within the radius."""
        p = neighbors.particles
        key = (neighbors.n_builds, p.n_reorders)
        if self._nearest is not None and key == self._key and getattr(neighbors, "skin", 0) == 0:
            return self._nearest
        offsets, indices = neighbors.query(self.pixels_xy)
        q = np.zeros((len(self.pixels_xy), 3))
        q[:, : self.pixels_xy.shape[1]] = self.pixels_xy
        dev = p.device
        out = wp.empty(len(q), dtype=int, device=dev)
        x64 = wp.array(p.x.numpy().astype(np.float64), dtype=wp.vec3d, device=dev)
        launch(KI.nearest_in_rows, len(q), [offsets, indices, wp.array(q, dtype=wp.vec3d, device=dev), x64, out], dev)
        nearest = out.numpy().astype(np.int64)
        self._nearest, self._key = nearest, key
        return nearest

    def write(self, frame: int, values_internal: np.ndarray, neighbors) -> Path:
        """Write frame ``frame`` of a field given in the particles' internal order."""
        nearest = self._map(neighbors)
        v = np.asarray(values_internal, dtype=np.float64)
        vmin, vmax = self.range if self.range is not None else (np.nanmin(v), np.nanmax(v))
        rgb = np.empty((len(nearest), 3), dtype=np.uint8)
        rgb[:] = _BACKGROUND
        hit = nearest >= 0
        rgb[hit] = np.clip(colormap(self.cmap, v[nearest[hit]], vmin, vmax) * 255 + 0.5, 0, 255).astype(np.uint8)
        path = self.dir / f"frame_{frame:04d}.png"
        write_png(path, rgb.reshape(self.h, self.w, 3))
        return path
