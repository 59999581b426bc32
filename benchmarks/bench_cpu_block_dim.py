"""CPU only: does Warp's block runner (CPU launches run in blocks of ``block_dim`` lanes) cost the
stencil apply its gap to scipy? ``apply_scalar`` over N rows x K entries (one thread, float32,
indices within +-500 of the row, as after a cell reorder) for several ``block_dim``, beside
scipy's CSR matvec of the same matrix.

    python benchmarks/bench_cpu_block_dim.py [--n 1e6] [--k 19]

Writes benchmarks/results/cpu_block_dim.json.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import scipy.sparse as sp
import warp as wp
from common import RESULTS, machine, timed, write_json
from pntwrks_warp.kernels import stencil as KS

from pntwrks_warp.runtime import init


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=float, default=1e6)
    ap.add_argument("--k", type=int, default=19)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args()
    init()
    n, k = int(args.n), args.k
    rng = np.random.default_rng(0)
    off = np.arange(0, (n + 1) * k, k, dtype=np.int32)
    idx = np.clip(np.arange(n * k) // k + rng.integers(-500, 500, n * k), 0, n - 1).astype(np.int32)
    w = rng.random(n * k).astype(np.float32)
    f = rng.random(n).astype(np.float32)
    a = [wp.array(off), wp.array(idx), wp.array(w), wp.zeros(n, dtype=wp.float32), 1, wp.array(f)]
    out = wp.empty(n, dtype=wp.float32, device="cpu")
    rows = []
    for bd in (256, 64, 16, 1):
        run = lambda: wp.launch(KS.apply_scalar, dim=n, inputs=[0, *a, out], block_dim=bd, device="cpu")
        t = timed(run, repeat=args.repeat, warmup=1)
        rows.append({"block_dim": bd, "median_s": t["median_s"], "ns_per_entry": t["median_s"] / (n * k) * 1e9,
                     "timing": t})
        print(f"block_dim {bd:3d}: {t['median_s'] * 1e3:7.1f} ms ({rows[-1]['ns_per_entry']:.2f} ns per entry)")
    A = sp.csr_matrix((w, idx, off), shape=(n, n))
    ts = timed(lambda: A @ f, repeat=args.repeat, warmup=1)
    print(f"scipy CSR : {ts['median_s'] * 1e3:7.1f} ms ({ts['median_s'] / (n * k) * 1e9:.2f} ns per entry)")
    ref = A @ f - w.reshape(n, k).sum(1) * f  # the difference form ours computes
    err = float(np.abs(out.numpy() - ref).max() / np.abs(ref).max())
    path = write_json("cpu_block_dim", {"benchmark": "cpu_block_dim", "machine": machine("cpu"), "n": n, "k": k,
                                        "rows": rows, "scipy": {"median_s": ts["median_s"], "timing": ts},
                                        "max_rel_diff": err}, args.out)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
