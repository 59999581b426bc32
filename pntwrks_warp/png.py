"""PNG snapshots of a 2D field (or the mid-plane z slice of a 3D one).

Each pixel shows the value of its nearest particle within the neighbour radius (a Voronoi
picture: no smoothing hides the resolution), through a colormap; pixels with no particle
nearby are background grey. A colour bar with its end and middle values stands on the right.
The colour range is the same in every frame of a run (the scene's, else the first frame's, kept
in ``range.json`` beside the images so a restarted run keeps it too): decay and growth show.
The encoder is the PNG format itself (zlib + CRC from the standard library), so snapshots need
no imaging package. Files are written to a temporary name and renamed, so an interrupted run
never leaves a truncated image.
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from pathlib import Path

import numpy as np
import warp as wp

from .colormaps import colormap
from .kernels import implicit as KI
from .runtime import launch

__all__ = ["encode_png", "write_png", "colorbar", "SnapshotPNG"]

_BACKGROUND = (200, 200, 200)
_WHITE = (255, 255, 255)

# 5x7 glyphs of the characters a number label needs ('#' = ink), drawn at an integer scale
_GLYPHS = {
    "0": ("01110", "10001", "10011", "10101", "11001", "10001", "01110"),
    "1": ("00100", "01100", "00100", "00100", "00100", "00100", "01110"),
    "2": ("01110", "10001", "00001", "00010", "00100", "01000", "11111"),
    "3": ("11110", "00001", "00001", "01110", "00001", "00001", "11110"),
    "4": ("00010", "00110", "01010", "10010", "11111", "00010", "00010"),
    "5": ("11111", "10000", "11110", "00001", "00001", "10001", "01110"),
    "6": ("00110", "01000", "10000", "11110", "10001", "10001", "01110"),
    "7": ("11111", "00001", "00010", "00100", "01000", "01000", "01000"),
    "8": ("01110", "10001", "10001", "01110", "10001", "10001", "01110"),
    "9": ("01110", "10001", "10001", "01111", "00001", "00010", "01100"),
    ".": ("00000", "00000", "00000", "00000", "00000", "01100", "01100"),
    "-": ("00000", "00000", "00000", "11111", "00000", "00000", "00000"),
    "+": ("00000", "00100", "00100", "11111", "00100", "00100", "00000"),
    "e": ("00000", "00000", "01110", "10001", "11111", "10000", "01110"),
    "n": ("00000", "00000", "10110", "11001", "10001", "10001", "10001"),
    "a": ("00000", "00000", "01110", "00001", "01111", "10001", "01111"),
    "i": ("00100", "00000", "01100", "00100", "00100", "00100", "01110"),
    "f": ("00110", "01001", "01000", "11100", "01000", "01000", "01000"),
    " ": ("00000",) * 7,
}


def _label(text: str, scale: int) -> np.ndarray:
    """Boolean ink mask ``(7 s, 6 s len)`` of ``text`` in the 5x7 font at scale ``s``."""
    cols = []
    for ch in text:
        g = np.array([[c == "1" for c in row] for row in _GLYPHS.get(ch, _GLYPHS[" "])], dtype=bool)
        cols += [g, np.zeros((7, 1), dtype=bool)]
    mask = np.concatenate(cols, 1) if cols else np.zeros((7, 0), dtype=bool)
    return np.kron(mask, np.ones((scale, scale), dtype=bool))


def colorbar(height: int, vmin: float, vmax: float, colormap_name: str) -> np.ndarray:
    """An ``(height, W, 3)`` uint8 panel: a vertical colour bar (vmax at the top) with the values
    of its ends and middle written beside it."""
    scale = max(1, height // 256)
    pad, bar_w = 4 * scale, 12 * scale
    labels = [f"{v:.3g}" for v in (vmax, 0.5 * (vmin + vmax), vmin)]
    masks = [_label(t, scale) for t in labels]
    text_w = max(m.shape[1] for m in masks)
    panel = np.empty((height, pad + bar_w + pad + text_w + pad, 3), dtype=np.uint8)
    panel[:] = _WHITE
    top, bottom = 4 * scale, height - 4 * scale
    n = max(bottom - top, 1)
    t = vmax - (np.arange(n) + 0.5) / n * (vmax - vmin)
    rgb = np.clip(colormap(colormap_name, t, vmin, vmax) * 255 + 0.5, 0, 255).astype(np.uint8)
    panel[top:top + n, pad:pad + bar_w] = rgb[:, None, :]
    x0 = pad + bar_w + pad
    for m, row in zip(masks, (top, top + n // 2, top + n - 1)):
        r0 = int(np.clip(row - m.shape[0] // 2, 0, height - m.shape[0]))
        region = panel[r0:r0 + m.shape[0], x0:x0 + m.shape[1]]
        region[m[: region.shape[0], : region.shape[1]]] = 0
    return panel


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
        colormap_name: a :mod:`pntwrks_warp.colormaps` name; value_range: fixed (vmin, vmax), or
            None for the first frame's range, kept for the rest of the run (``range.json``; with
            ``resume``, a restart, the range an earlier part of the run kept).
    """

    def __init__(self, directory, lo, hi, *, pixels: int = 512, colormap_name: str = "viridis", value_range=None,
                 resume: bool = False):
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
        self.cmap = colormap_name
        self._range_file = self.dir / "range.json"
        if not resume:
            self._range_file.unlink(missing_ok=True)  # an earlier run's range
        elif value_range is None and self._range_file.exists():  # a restarted run keeps the first run's range
            try:
                value_range = tuple(float(v) for v in json.loads(self._range_file.read_text())["range"])
            except (ValueError, KeyError, TypeError):
                value_range = None  # unreadable: taken from the next frame again
        self.range = None if value_range is None else tuple(float(v) for v in value_range)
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
        if self.range is None:
            self.range = self._first_range(v)
        vmin, vmax = self.range
        rgb = np.empty((len(nearest), 3), dtype=np.uint8)
        rgb[:] = _BACKGROUND
        hit = nearest >= 0
        rgb[hit] = np.clip(colormap(self.cmap, v[nearest[hit]], vmin, vmax) * 255 + 0.5, 0, 255).astype(np.uint8)
        image = np.concatenate([rgb.reshape(self.h, self.w, 3), colorbar(self.h, vmin, vmax, self.cmap)], 1)
        path = self.dir / f"frame_{frame:04d}.png"
        write_png(path, image)
        return path

    def _first_range(self, v: np.ndarray) -> tuple:
        finite = v[np.isfinite(v)]
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        if not hi > lo:  # a constant field: a range around it
            pad = max(abs(lo), 1.0) * 1e-6
            lo, hi = lo - pad, hi + pad
        tmp = self._range_file.with_suffix(".json.tmp")
        tmp.write_text(json.dumps({"range": [lo, hi], "source": "first frame"}))
        os.replace(tmp, self._range_file)
        return lo, hi
