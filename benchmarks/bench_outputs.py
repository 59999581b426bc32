"""What a run writes: bytes of the HDF5 file, the XDMF sidecar and the USD output, per point and
frame, and the run's wall time, for a scene run through the command line.

    python3 benchmarks/bench_outputs.py                        # the default scene (vortex2d), whole run
    python3 benchmarks/bench_outputs.py --spacing 0.005        # the same scene, coarser (4x fewer points)
    python3 benchmarks/bench_outputs.py --repo /path/to/other/checkout --tag before

``--repo`` runs another checkout's ``pntwrks_warp`` (PYTHONPATH) on the same scene, so a change
is measured against the code before it on this machine. Writes ``results/outputs_<tag>.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import machine, write_json


def folder_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) if path.is_dir() else path.stat().st_size


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="vortex2d")
    ap.add_argument("--spacing", type=float, default=None, help="override particles.spacing")
    ap.add_argument("--repo", default=None, help="checkout whose pntwrks_warp runs (default: this one)")
    ap.add_argument("--tag", default="current")
    args = ap.parse_args()
    from pntwrks_warp.scene import load_scene

    own = Path(args.repo or Path(__file__).resolve().parents[1]) / "pntwrks_warp" / "scenes" / f"{args.scene}.toml"
    text = own.read_text() if own.exists() else load_scene(args.scene).source  # the checkout's own copy of a built-in
    if args.spacing is not None:
        text = re.sub(r"(?m)^spacing\s*=.*$", f"spacing = {args.spacing}", text, count=1)
    env = dict(os.environ)
    if args.repo:
        env["PYTHONPATH"] = str(Path(args.repo).resolve())
    with tempfile.TemporaryDirectory() as tmp:
        scene = Path(tmp) / "scene.toml"
        scene.write_text(text)
        out = Path(tmp) / "out"
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "pntwrks_warp.cli", "run", str(scene), "--out", str(out), "--quiet",
                            "--device", "cpu"], capture_output=True, text=True, env=env)
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            raise SystemExit(r.stderr[-3000:])
        summary = json.loads((out / "summary.json").read_text())
        frames = summary["frames_written"]
        import h5py

        with h5py.File(out / "run.h5", "r") as f:
            g = f["frames"][sorted(f["frames"])[0]]
            n = g["positions"].shape[0]
        usd = {p.name: folder_bytes(p) for p in out.iterdir() if p.suffix.startswith(".usd") or p.name == "run_frames"}
        files = {"run.h5": folder_bytes(out / "run.h5"), "run.xdmf": folder_bytes(out / "run.xdmf"), **usd}
    per = {k: v / (n * frames) for k, v in files.items()}
    usd_total = sum(v for k, v in files.items() if k not in ("run.h5", "run.xdmf"))
    record = {"benchmark": "outputs", "tag": args.tag, "scene": args.scene, "spacing": args.spacing,
              "repo": args.repo, "points": n, "frames": frames, "wall_s": wall, "bytes": files,
              "bytes_per_point_frame": per, "usd_bytes_per_point_frame": usd_total / (n * frames), "summary": summary,
              "machine": machine("cpu")}
    print(f"{args.tag}: {n} points x {frames} frames, {wall:.1f} s; "
          + ", ".join(f"{k} {v / 1e6:.1f} MB ({per[k]:.2f} B/pt/frame)" for k, v in files.items()))
    print(write_json(f"outputs_{args.tag}", record))


if __name__ == "__main__":
    main()
