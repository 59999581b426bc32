"""Cold and warm first runs of a scene: the wall time of ``pntwrks run`` with an empty Warp kernel
cache (every kernel module compiled) and again with the cache it left (every module loaded),
with each module load Warp reports (name, hash, ms, compiled or cached).

    python3 benchmarks/bench_cold_start.py                       # the default scene, whole run
    python3 benchmarks/bench_cold_start.py --max-steps 50        # start-up only
    python3 benchmarks/bench_cold_start.py --scene heat --device cpu
    python3 benchmarks/bench_cold_start.py --repo ../other-checkout --tag cold_start_before

Writes ``results/cold_start_<device>.json``. A module compiled more than once in a run (a new
overload after its first load, or a block_dim variant) is listed under ``recompiled``.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from common import machine, write_json

_LOAD = re.compile(r"Module (\S+) (\w+) load on device '([^']+)'(?: \(block_dim=(\d+)\))? took ([\d.]+) ms\s+\((\w+)\)")


def run_once(args, cache: str, out: str) -> dict:
    cmd = [sys.executable, "-m", "pntwrks_warp", "run", *([args.scene] if args.scene else []), "--out", out,
           "--quiet", "--device", args.device, *(["--max-steps", str(args.max_steps)] if args.max_steps else [])]
    env = {**os.environ, "WARP_CACHE_PATH": cache, "PNTWRKS_VERBOSE": "1"}  # VERBOSE: Warp logs each load
    if args.repo:
        env["PYTHONPATH"] = str(Path(args.repo).resolve())
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stderr[-2000:]}")
    loads = [{"module": m[0], "hash": m[1], "device": m[2], "block_dim": int(m[3]) if m[3] else None,
              "ms": float(m[4]), "how": m[5]} for m in _LOAD.findall(r.stdout + r.stderr)]
    compiled = [x for x in loads if x["how"] == "compiled"]
    per_module = Counter(x["module"] for x in compiled)
    return {"wall_s": wall, "modules_compiled": len(compiled), "compile_ms": sum(x["ms"] for x in compiled),
            "load_ms": sum(x["ms"] for x in loads), "recompiled": {m: c for m, c in per_module.items() if c > 1},
            "loads": loads}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default=None, help="scene file or built-in name (default: the default scene)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--max-steps", type=int, default=None)
    ap.add_argument("--repo", default=None, help="another checkout whose pntwrks_warp runs (PYTHONPATH)")
    ap.add_argument("--tag", default=None, help="name of the record (default cold_start_<device>)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out:
        cold = run_once(args, cache, out + "/cold")
        warm = run_once(args, cache, out + "/warm")
    for name, r in (("cold", cold), ("warm", warm)):
        print(f"{name}: {r['wall_s']:.1f} s wall, {r['modules_compiled']} modules compiled in {r['compile_ms'] / 1e3:.1f} s, "
              f"recompiled: {r['recompiled'] or 'none'}")
    record = {"benchmark": "cold_start", "scene": args.scene or "default", "max_steps": args.max_steps,
              "repo": args.repo, "machine": machine(args.device), "cold": cold, "warm": warm}
    print(write_json(args.tag or f"cold_start_{args.device.replace(':', '')}", record))


if __name__ == "__main__":
    main()
