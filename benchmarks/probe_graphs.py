"""Which operations a CUDA graph with conditional nodes (``wp.capture_if``) can hold: each case
is captured, instantiated and replayed on its own, and its error (if any) recorded.

The sync-free neighbour rebuild is one conditional body holding a hash-grid build (radix sort
with Warp's side-allocated temporary), an in-place reorder (gather kernels), query kernels and a
scan. CUDA forbids memory allocation inside a conditional body, and the second H100 visit saw
the whole step fail at instantiation ("invalid argument") with CUB's scan (which allocates) in
the parent graph. The cases split that up, so one visit says which part fails. The first H200
visit (c445799) found it: ``HashGrid.build`` in a conditional body; the rebuild now builds the
grid in the parent graph. The whole recorded updates run first, the pieces after them, the known
failure last: a failed instantiation can leave later CUDA calls failing too.

    python benchmarks/probe_graphs.py [--device cuda:0] [--n 100000] [--out DIR]

Writes probe_graphs_<device>.json. On the CPU the cases run through Warp's CPU capture.
"""

from __future__ import annotations

import argparse
import sys
import traceback
from pathlib import Path

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, timed, write_json  # noqa: E402

from pntwrks_warp import runtime  # noqa: E402
from pntwrks_warp.neighbors import NeighborList  # noqa: E402
from pntwrks_warp.particles import Domain, ParticleSet  # noqa: E402
from pntwrks_warp.scan import FixedReduce, FixedScan  # noqa: E402


@wp.kernel
def _bump(a: wp.array(dtype=wp.int32)):
    a[wp.tid()] = a[wp.tid()] + 1


def _particles(n, device, seed=0):
    x = np.random.default_rng(seed).random((n, 3))
    return ParticleSet.from_numpy(x, domain=Domain((0.0,) * 3, (1.0,) * 3, (False,) * 3), dtype="float32",
                                  device=device)


def cases(device, n):
    """name -> function(cond) that records one case; each returns a check run after replay."""
    dev = wp.get_device(device)
    counts = wp.array(np.random.default_rng(1).integers(0, 50, n).astype(np.int32), device=dev)
    out = wp.zeros(n, dtype=wp.int32, device=dev)
    ref = np.cumsum(counts.numpy())
    ps = _particles(n, dev)
    grid = wp.HashGrid(64, 64, 64, device=dev)
    order = wp.array(np.random.default_rng(2).permutation(n).astype(np.int32), device=dev)
    ps.reserve_scratch()
    fs = FixedScan(n, dev)
    bump = wp.zeros(1, dtype=wp.int32, device=dev)
    # radix sort of (key, value) pairs: what a cell list of our own would need inside the body
    keys_np = np.random.default_rng(3).integers(0, 1 << 20, n).astype(np.int32)
    keys0 = wp.array(keys_np, device=dev)
    keys, vals = wp.zeros(2 * n, dtype=wp.int32, device=dev), wp.zeros(2 * n, dtype=wp.int32, device=dev)

    disp = wp.array(np.random.default_rng(4).random(n).astype(np.float32), device=dev)
    dmax = wp.zeros(1, dtype=wp.float32, device=dev)
    red = FixedReduce(n, wp.float32, "max", dev)

    def body_kernel():
        wp.launch(_bump, dim=1, inputs=[bump], device=dev)

    return {
        "kernel in a conditional body": (lambda c: wp.capture_if(c, on_true=body_kernel), None),
        "CUB scan (array_scan), no conditional": (
            lambda c: wp.utils.array_scan(counts, out, inclusive=True), lambda: np.array_equal(out.numpy(), ref)),
        "CUB scan beside a conditional body": (
            lambda c: (wp.utils.array_scan(counts, out, inclusive=True), wp.capture_if(c, on_true=body_kernel)),
            lambda: np.array_equal(out.numpy(), ref)),
        "FixedScan in a conditional body": (
            lambda c: wp.capture_if(c, on_true=lambda: fs(counts, out)), lambda: np.array_equal(out.numpy(), ref)),
        "in-place reorder (gather kernels) in a conditional body": (
            lambda c: wp.capture_if(c, on_true=lambda: ps.reorder(order, in_place=True)), None),
        "FixedReduce in a conditional body": (
            lambda c: wp.capture_if(c, on_true=lambda: red(disp, dmax)),
            lambda: float(dmax.numpy()[0]) == float(disp.numpy().max())),
        "radix_sort_pairs in a conditional body": (
            lambda c: (wp.copy(keys, keys0, count=n),
                       wp.capture_if(c, on_true=lambda: wp.utils.radix_sort_pairs(keys, vals, n))),
            lambda: np.array_equal(keys.numpy()[:n], np.sort(keys_np))),
        "HashGrid.build beside a conditional body": (
            lambda c: (grid.build(ps.x, 1.0 / 64), wp.capture_if(c, on_true=body_kernel)), None),
        "HashGrid.build in a conditional body": (
            lambda c: wp.capture_if(c, on_true=lambda: grid.build(ps.x, 1.0 / 64)), None),
    }


def sync_free_case(device, n, method, reorder, grid="hash"):
    """The whole recorded ``update(sync=False)`` replayed, against host-synchronised updates."""
    results = []
    for mode in ("sync", "graph"):
        ps = _particles(n, device, seed=3)
        r = 2.4 * n ** (-1.0 / 3.0)
        nl = NeighborList(ps, r, skin=0.3 * r, method=method, reorder=reorder, grid=grid)
        nl.update(sync=False)
        graph = None
        if mode == "graph":
            with wp.ScopedCapture(device=device) as cap:
                nl.update(sync=False)
            graph = cap.graph
        rng = np.random.default_rng(4)
        for _ in range(6):
            x = ps.x.numpy()
            x += (0.05 * r) * rng.standard_normal(x.shape).astype(x.dtype)
            ps.x.assign(x)
            if graph is not None:
                wp.capture_launch(graph)
            else:
                nl.update()
        nl.check()
        results.append((nl.n_builds, nl.nnz))
    return {"builds_sync_graph": [results[0][0], results[1][0]], "nnz_sync_graph": [results[0][1], results[1][1]],
            "match": results[0] == results[1]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    runtime.init()
    dev = wp.get_device(args.device)
    rows = []

    def record(name, fn):
        row = {"case": name}
        try:
            row.update(fn() or {})
            row["ok"] = row.get("match", True)
        except Exception as e:  # the point of the probe: keep going, keep the message
            row["ok"] = False
            row["error"] = f"{type(e).__name__}: {e}"
            row["trace"] = traceback.format_exc(limit=4)
        rows.append(row)
        print(f"{'ok  ' if row['ok'] else 'FAIL'} {name}" + (f": {row.get('error', '')}" if not row["ok"] else ""))

    for method in ("two_pass", "one_pass"):
        for reorder in (False, True):
            if dev.is_cpu and reorder:
                continue  # a CPU capture replays the reorder from capture-time positions (NOTES.md)
            record(f"recorded sync-free update, {method}, reorder={reorder}",
                   lambda m=method, r=reorder: sync_free_case(dev, args.n, m, r))
    # the cell list builds inside the conditional body (the hash grid cannot)
    for reorder in (False, True):
        if not (dev.is_cpu and reorder):
            record(f"recorded sync-free update, cell list, two_pass, reorder={reorder}",
                   lambda r=reorder: sync_free_case(dev, args.n, "two_pass", r, grid="cells"))
    # what the allocation-free scan costs against CUB's, at the sizes of the list builds
    scans = []
    for m in (args.n, 1_000_000, 16_000_000):
        a = wp.array(np.random.default_rng(m).integers(0, 60, m).astype(np.int32), device=dev)
        b = wp.empty(m, dtype=wp.int32, device=dev)
        fs = FixedScan(m, dev)
        sync = lambda: wp.synchronize_device(dev)  # noqa: E731
        try:
            t_fixed = timed(lambda: fs(a, b), repeat=20, warmup=2, sync=sync)["median_s"]
            t_cub = timed(lambda: wp.utils.array_scan(a, b, inclusive=True), repeat=20, warmup=2, sync=sync)["median_s"]
        except Exception as e:  # after a failed instantiation CUDA calls may keep failing
            scans.append({"n": m, "error": f"{type(e).__name__}: {e}"})
            break
        scans.append({"n": m, "fixed_scan_s": t_fixed, "array_scan_s": t_cub})
        print(f"scan n={m:.1e}: FixedScan {t_fixed * 1e3:.3f} ms, array_scan {t_cub * 1e3:.3f} ms")
    for name, (rec, check) in cases(dev, args.n).items():
        def run(rec=rec, check=check):
            cond = wp.ones(1, dtype=wp.int32, device=dev)
            with wp.ScopedCapture(device=dev) as cap:
                rec(cond)
            wp.capture_launch(cap.graph)
            wp.synchronize_device(dev)
            return {"match": bool(check())} if check else {}
        record(name, run)
    path = write_json(f"probe_graphs_{str(dev).replace(':', '')}", {"machine": machine(str(dev)), "n": args.n,
                                                                      "rows": rows, "scans": scans}, args.out)
    print("wrote", path)


if __name__ == "__main__":
    main()
