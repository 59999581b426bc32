"""Neighbour-build variants on the same points (1e6, 3D, r = 2.4 h): one padded pass vs count +
fill passes, reorder by cell on/off, CPU threads 1 vs all (these with the hash grid), the hash
grid vs the cell list with cells of r, r/2, r/3. Records what the design choices in
``pntwrks_warp/neighbors.py`` rest on.

    python benchmarks/bench_neighbor_variants.py [--device cpu] [--n 1e6] [--dim 3]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, timed, write_json  # noqa: E402

import warp as wp  # noqa: E402

from pntwrks_warp import runtime  # noqa: E402
from pntwrks_warp.neighbors import NeighborList  # noqa: E402
from pntwrks_warp.particles import Domain, ParticleSet  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--n", type=float, default=1e6)
    ap.add_argument("--dim", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    runtime.init()
    n, dim = int(args.n), args.dim
    pts = np.random.default_rng(0).random((n, dim))
    r = 2.4 * n ** (-1.0 / dim)
    sync = lambda: wp.synchronize_device(args.device)  # noqa: E731
    rows = []
    one, two = {"PNTWRKS_NEIGHBOR_METHOD": "one_pass"}, {"PNTWRKS_NEIGHBOR_METHOD": "two_pass"}
    variants = [
        ("padded one pass, reorder", one, {"reorder": True, "grid": "hash"}, None),
        ("padded one pass, no reorder", one, {"reorder": False, "grid": "hash"}, None),
        ("count + fill passes, reorder", two, {"reorder": True, "grid": "hash"}, None),
        ("count + fill passes, no reorder", two, {"reorder": False, "grid": "hash"}, None),
        ("padded one pass, reorder, 1 CPU thread", one, {"reorder": True, "grid": "hash"}, 1),
    ] + [(f"count + fill passes, no reorder, cell list r/{k}", two, {"reorder": False, "grid": "cells", "cell_split": k},
          None) for k in (1, 2, 3)] + [
        ("padded one pass, reorder, hash grid", one, {"grid": "hash"}, None),
        ("padded one pass, reorder, cell list r", one, {"grid": "cells", "cell_split": 1}, None),
        ("padded one pass, reorder, cell list r/2", one, {"grid": "cells", "cell_split": 2}, None),
    ]
    for name, env, kw, threads in variants:
        if threads is not None and args.device != "cpu":
            continue
        saved = {k: os.environ.get(k) for k in list(env) + ["PNTWRKS_CPU_THREADS"]}
        os.environ.update(env)
        if threads is not None:
            os.environ["PNTWRKS_CPU_THREADS"] = str(threads)
        try:
            ps = ParticleSet.from_numpy(pts, domain=Domain((0.0,) * dim, (1.0,) * dim, (False,) * dim),
                                        device=args.device)
            nl = NeighborList(ps, r, **kw)
            t = timed(nl.build, repeat=args.repeat, sync=sync)
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        rows.append({"variant": name, "build": t, "nnz": int(nl.nnz)})
        print(f"{name:42s} {t['median_s'] * 1e3:9.1f} ms", flush=True)
    dev = args.device.replace(":", "")
    write_json(f"neighbor_variants_{dev}", {"benchmark": "neighbor_variants", "machine": machine(args.device),
                                            "n": n, "dim": dim, "radius": r, "rows": rows})


if __name__ == "__main__":
    main()
