"""Host cost of one launch, and what one neighbour build asks of the host.

Host-synced steps on a GPU are bound by host time per operation (the skin test was 0.31 ms at
1e6 points, mostly not kernel time). This measures, on a kernel of 100 items (its own run time
negligible), the host time of ``wp.launch``, of ``pntwrks_warp.runtime.launch`` (overload cache,
CPU thread split) and of a recorded ``wp.Launch`` (``record_cmd=True``) replayed; the same three
for a kernel that is generic over its array types; and the launches, host reads and time
(median of 20) of one ``NeighborList.build`` at 200 points (host time only) and 1e4, both
grids, both methods, 2D and 3D (``bench_step.counting``: a CPU launch split over threads
counts once).

    python benchmarks/probe_launch.py [--device cpu|cuda:0] [--out DIR]

Writes launch_<device>.json. Prints only: no targets.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_step import counting  # noqa: E402
from common import machine, write_json  # noqa: E402

from pntwrks_warp import runtime  # noqa: E402
from pntwrks_warp.neighbors import NeighborList  # noqa: E402
from pntwrks_warp.particles import Domain, ParticleSet  # noqa: E402


@wp.kernel
def _copy(start: int, a: wp.array(dtype=float), b: wp.array(dtype=float)):
    i = wp.tid() + start
    b[i] = a[i]


@wp.kernel
def _copy_generic(start: int, a: wp.array(dtype=Any), b: wp.array(dtype=Any)):
    i = wp.tid() + start
    b[i] = a[i]


def per_call_us(fn, device, calls=2000) -> float:
    """Host time per call [us], the device drained before and after (launches are queued)."""
    fn()
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    for _ in range(calls):
        fn()
    t = time.perf_counter() - t0
    wp.synchronize_device(device)
    return 1e6 * t / calls


def launch_costs(device) -> dict:
    n = 100
    a = wp.zeros(n, dtype=float, device=device)
    b = wp.zeros_like(a)
    res = {}
    for name, k in (("plain", _copy), ("generic", _copy_generic)):
        concrete = runtime._concrete(k, [0, a, b])
        cmd = wp.launch(concrete, dim=n, inputs=[0, a, b], device=device, record_cmd=True)
        res[name] = {
            "wp_launch_us": per_call_us(lambda: wp.launch(k, dim=n, inputs=[0, a, b], device=device), device),
            "runtime_launch_us": per_call_us(lambda: runtime.launch(k, n, [a, b], device), device),
            "recorded_launch_us": per_call_us(cmd.launch, device),
        }
        print(f"{name} kernel: wp.launch {res[name]['wp_launch_us']:.1f} us, runtime.launch "
              f"{res[name]['runtime_launch_us']:.1f} us, recorded Launch {res[name]['recorded_launch_us']:.1f} us",
              flush=True)
    return res


def build_counts(device, sizes=(200, 10_000), repeat=20) -> list:
    rows = []
    for n in sizes:
        for dim in (2, 3):
            pts = np.random.default_rng(0).random((n, dim))
            ps = ParticleSet.from_numpy(pts, domain=Domain((0.0,) * dim, (1.0,) * dim, (False,) * dim),
                                        device=device, dtype="float32")
            for grid in ("cells", "hash"):
                for method in ("one_pass", "two_pass"):
                    nl = NeighborList(ps, 2.4 * n ** (-1.0 / dim), grid=grid, method=method)
                    nl.build()  # warm-up: compilation, buffers
                    wp.synchronize_device(device)
                    with counting() as c:
                        nl.build()
                        wp.synchronize_device(device)
                    c["synchronize"] -= 1  # the count's own
                    times = []
                    for _ in range(repeat):
                        t0 = time.perf_counter()
                        nl.build()
                        wp.synchronize_device(device)
                        times.append(time.perf_counter() - t0)
                    t = float(np.median(times))
                    rows.append({"dim": dim, "n": n, "grid": grid, "method": method, **c, "build_ms": 1e3 * t})
                    print(f"{dim}D N={n} {grid} {method}: {c['launches']} launches, {c['host_reads']} host reads, "
                          f"{c['synchronize']} synchronisations, {1e3 * t:.3f} ms (median of {repeat})", flush=True)
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    runtime.init()
    dev = args.device
    record = {"machine": machine(dev), "cpu_threads": runtime.cpu_threads() if wp.get_device(dev).is_cpu else None,
              "launch": launch_costs(dev), "build": build_counts(dev)}
    path = write_json(f"launch_{dev.replace(':', '')}", record, Path(args.out) if args.out else None)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
