"""PNG snapshots: one colour range over a run (the first frame's, or the scene's), kept by a
restart, and a colour bar beside the picture."""

import struct
import zlib

import numpy as np

from pntwrks_warp.colormaps import colormap
from pntwrks_warp.geometry import Box, generate
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.particles import ParticleSet
from pntwrks_warp.png import SnapshotPNG


def decode(path):
    """RGB pixels of a PNG written by pntwrks_warp.png (8-bit RGB, filter 0 on every row)."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, w, h = 8, b"", None, None
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            w, h = struct.unpack(">II", body[:8])
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    raw = np.frombuffer(zlib.decompress(idat), dtype=np.uint8).reshape(h, 1 + 3 * w)
    assert np.all(raw[:, 0] == 0)
    return raw[:, 1:].reshape(h, w, 3)


def rgb(v, lo, hi):
    return np.clip(colormap("viridis", np.array([v]), lo, hi)[0] * 255 + 0.5, 0, 255).astype(np.uint8)


def setup(tmp_path, **kw):
    ps = ParticleSet.from_cloud(generate(Box([0, 0], [1, 1]), 0.05, method="lattice"), device="cpu")
    nl = NeighborList(ps, 0.075, reorder=False)
    u = np.sin(np.pi * ps.x.numpy()[:, 0]) * np.sin(np.pi * ps.x.numpy()[:, 1])  # internal order
    return SnapshotPNG(tmp_path / "png", [0, 0], [1, 1], pixels=64, **kw), nl, u


def test_decay_shows_against_the_first_frames_range(tmp_path):
    png, nl, u = setup(tmp_path)
    a = decode(png.write(0, u, nl))
    b = decode(png.write(1, 0.25 * u, nl))  # a decaying field, e.g. heat
    assert a.shape[1] > 64  # the colour bar stands beside the 64-pixel picture
    i = np.argmax(u)
    lo, hi = u.min(), u.max()
    assert png.range == (lo, hi)
    # the pixel of the hottest particle: viridis of its own value in the first frame's range
    x, y = nl.particles.x.numpy()[i, :2]
    px = (min(int(x * 64), 63), min(int((1 - y) * 64), 63))
    np.testing.assert_array_equal(a[px[1], px[0]], rgb(u[i], lo, hi))
    np.testing.assert_array_equal(b[px[1], px[0]], rgb(0.25 * u[i], lo, hi))
    assert not np.array_equal(a[:, :64], b[:, :64])  # a per-frame range would draw both alike


def test_colour_bar_spans_the_range(tmp_path):
    png, nl, u = setup(tmp_path, value_range=(-1.0, 3.0))
    img = decode(png.write(0, u, nl))
    bar = img[:, 64 + 8]  # a column through the bar
    inked = np.flatnonzero(np.any(bar != 255, axis=1))
    top, bottom = bar[inked[0]], bar[inked[-1]]
    half_row = 0.5 * 4.0 / inked.size  # each row shows the value at its centre
    np.testing.assert_array_equal(top, rgb(3.0 - half_row, -1.0, 3.0))  # vmax at the top
    np.testing.assert_array_equal(bottom, rgb(-1.0 + half_row, -1.0, 3.0))
    assert np.any(np.all(img[:, 64 + 20:] == 0, axis=2))  # labels are drawn in black


def test_restart_keeps_the_range_and_a_new_run_does_not(tmp_path):
    png, nl, u = setup(tmp_path)
    png.write(0, u, nl)
    resumed = SnapshotPNG(tmp_path / "png", [0, 0], [1, 1], pixels=64, resume=True)
    resumed.write(5, 0.1 * u, nl)
    assert resumed.range == png.range
    fresh = SnapshotPNG(tmp_path / "png", [0, 0], [1, 1], pixels=64)
    fresh.write(0, 0.1 * u, nl)
    assert fresh.range == (0.1 * u.min(), 0.1 * u.max())
