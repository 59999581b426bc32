"""Accuracy and cost of the interface mesh of the USD output (``output.interface_phase``).

Reference: a ball (3D) or disc (2D) of radius R = 0.3 m of phase-1 particles (jittered lattice,
jitter 0.25 h) inside phase 0; the exact interface is the sphere (circle) of radius R. For each
spacing h and grid resolution the output of :func:`pntwrks_warp.implicit.phase_surface` is
measured: max and mean (|x - c| - R) / h over its vertices, the enclosed volume (area) over the
exact one, whether it is closed, and the time to build it (the second of two calls).

    PYTHONPATH=$PWD python3 benchmarks/bench_usd_interface.py [--device cpu]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, write_json  # noqa: E402

from pntwrks_warp.implicit import phase_surface  # noqa: E402

R = 0.3


def ball(h: float, dim: int, seed: int = 0):
    a = np.arange(0.0, 1.0 + 1e-9, h)
    x = np.stack(np.meshgrid(*[a] * dim, indexing="ij"), -1).reshape(-1, dim)
    x = x + np.random.default_rng(seed).uniform(-0.25 * h, 0.25 * h, x.shape)
    return x, (np.linalg.norm(x - 0.5, axis=1) < R).astype(np.int32)


def measure(h: float, resolution: int, dim: int, device: str) -> dict:
    x, phase = ball(h, dim)
    phase_surface(x, phase, 1, spacing=h, resolution=resolution, device=device)
    t0 = time.perf_counter()
    v, tri = phase_surface(x, phase, 1, spacing=h, resolution=resolution, device=device)
    seconds = time.perf_counter() - t0
    e = (np.linalg.norm(v - 0.5, axis=1) - R) / h
    if dim == 3:
        volume = np.einsum("ij,ij->i", v[tri[:, 0]], np.cross(v[tri[:, 1]], v[tri[:, 2]])).sum() / 6
        volume /= 4 / 3 * np.pi * R**3
        edges = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
        closed = bool(np.all(np.unique(edges, axis=0, return_counts=True)[1] == 2))
    else:  # polylines: shoelace area, each closed
        loops = np.split(v, np.cumsum(tri)[:-1])
        volume = abs(sum(0.5 * np.sum(q[:-1, 0] * q[1:, 1] - q[1:, 0] * q[:-1, 1]) for q in loops)) / (np.pi * R**2)
        closed = all(np.array_equal(q[0], q[-1]) for q in loops)
    return {"dim": dim, "h": h, "R_over_h": R / h, "resolution": resolution, "particles": len(x),
            "vertices": len(v), "elements": len(tri), "max_radial_error_h": float(np.abs(e).max()),
            "mean_radial_error_h": float(e.mean()), "volume_ratio": float(volume), "closed": closed,
            "seconds": seconds}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    cases = [(3, 0.05, 32), (3, 0.05, 64), (3, 0.025, 64), (3, 0.025, 128), (3, 0.0125, 128),
             (2, 0.05, 32), (2, 0.025, 64), (2, 0.0125, 128), (2, 0.00625, 256)]
    rows = [measure(h, res, dim, args.device) for dim, h, res in cases]
    for r in rows:
        print(f"{r['dim']}D h={r['h']:<7} res={r['resolution']:<4} max|dr|={r['max_radial_error_h']:.3f} h  "
              f"mean dr={r['mean_radial_error_h']:+.3f} h  V/V0={r['volume_ratio']:.4f}  closed={r['closed']}  "
              f"{r['seconds']:.2f} s")
    write_json(f"usd_interface_{args.device.split(':')[0]}",
               {"machine": machine(args.device), "reference": "sphere of radius R = 0.3 m", "rows": rows})


if __name__ == "__main__":
    main()
