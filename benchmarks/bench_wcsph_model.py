"""The wcsph model's whole step on the 2D dam break (Martin & Moyce 1952, scene ``dam_break``).

For each resolution a = N dx (N = ``--sizes``): the scene runs from rest to T = t sqrt(2 g / a) =
``--warm`` (the collapse under way, so the neighbour lists rebuild as often as in the run), then
``--steps`` steps are timed as one block: ms per step and particles per second of the whole step
(kick, continuity with density diffusion, drift, neighbour skin test and the rebuilds that fell in
the block, Tait EOS, Adami wall state, momentum, kick and watch), with the rebuild count; one
list rebuild alone is timed too. With ``--front`` each size then runs on to T = 3 and records the
largest deviation of the surge front Z/a from Martin & Moyce's Fig. 3 data (as
tests/test_models_wcsph.py measures it). Records, does not assert.

    python benchmarks/bench_wcsph_model.py [--device cpu] [--sizes 20 40 80] [--steps 300] [--front]
        [--scene dam_break_3d | dam_break_two_phase_3d] [--graph] [--kernels 20] [--set physics.diffusion=fourtakas]
        [--name NAME]

(--sizes: a / dx.) On a GPU: ``--device cuda:0 --scene dam_break_3d --sizes 20 48 --graph``
(48: about 1M particles); the two-phase tank (water and air, ratio 1000: the air's sound speed
sets dt, 14x the water's) with ``--scene dam_break_two_phase_3d --sizes 20 44 --warm 0.05`` (44:
about 1M fluid particles). ``--kernels K`` (CUDA) then splits K direct steps by kernel (GPU time
per step of each, Warp's activity timing; the list rebuilds in them are their own kernels). Writes benchmarks/results/wcsph_model[_3d|_two_phase_3d]_<device>.json.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import warp as wp
from common import machine, write_json

from pntwrks_warp.runtime import cpu_threads, init
from pntwrks_warp.scene import load_scene
from pntwrks_warp.simulation import Simulation

G, A = 9.81, 0.05715


def kernel_split(m, dt: float, device: str, steps: int) -> dict:
    """GPU time per step of each kernel (and copy/memset) over ``steps`` direct steps (not replayed:
    a graph is timed as one activity), from Warp's CUDA activity timing (``wp.timing_begin``):
    ``{name: ms per step}``, largest first, with the sum and the wall time of the same steps."""
    wp.synchronize_device(device)
    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL | wp.TIMING_MEMCPY | wp.TIMING_MEMSET)
    t0 = time.perf_counter()
    for _ in range(steps):
        m.step(dt)
    wp.synchronize_device(device)
    wall = time.perf_counter() - t0
    acts = wp.timing_end()
    per: dict[str, list] = {}
    for a in acts:
        e = per.setdefault(a.name, [0.0, 0])
        e[0] += a.elapsed
        e[1] += 1
    rows = sorted(((k, v[0] / steps, v[1] / steps) for k, v in per.items()), key=lambda r: -r[1])
    return {"steps": steps, "gpu_ms_per_step": sum(r[1] for r in rows), "wall_ms_per_step": 1e3 * wall / steps,
            "kernels": [{"name": k, "ms_per_step": ms, "launches_per_step": c} for k, ms, c in rows]}


def run_size(nper: int, device: str, steps: int, warm: float, front: bool, scene: str = "dam_break",
             graph: bool = False, kernels: int = 0, sets: tuple = ()) -> dict:
    from test_models_wcsph import MM_A225, MM_A1125  # the reference data, one copy

    fac = float(np.sqrt(2 * G / A))
    sc = load_scene(scene, [f"particles.spacing={A / nper!r}", f"time.t_end={3.0 / fac!r}", "output.hdf5=false",
                                  "output.usd=false", "output.frames=30", *sets])
    sim = Simulation(sc, device=device, progress=False)
    m, dt = sim.model, sim.dt
    sync = lambda: wp.synchronize_device(device)
    T, Z = [0.0], [1.0]

    def frame():
        m.check()
        x = sim.particles.x.numpy()[m._fluid_mask()]
        T.append(m.t * fac)
        Z.append((x[:, 0].max() + 0.5 * A / nper) / A)

    warm_steps = int(round(warm / fac / dt))
    for k in range(warm_steps):
        m.step(dt)
        if (k + 1) % sim.steps_per_frame == 0:
            frame()
    sync()
    builds0 = m.neighbors.n_builds
    if graph:  # one recorded sync-free step replayed (CUDA graph; on the CPU the same launches)
        g = m.capture(dt)
        g.run(2)  # the first call steps directly (buffers, loading), the second records
        sync()
    t0 = time.perf_counter()
    if graph:
        g.run(steps)
    else:
        for _ in range(steps):
            m.step(dt)
    sync()
    if graph:
        m.check()  # the sync-free rebuilds counted
    wall = time.perf_counter() - t0
    rebuilds = m.neighbors.n_builds - builds0
    t1 = time.perf_counter()
    m.neighbors.build()
    sync()
    build_s = time.perf_counter() - t1
    n = sim.particles.n
    split = kernel_split(m, dt, device, kernels) if kernels and wp.get_device(device).is_cuda else None
    out = {"scene": scene, "a_over_dx": nper, "graph": graph and getattr(g, "graph", None) is not None,
           "particles": n, "fluid_particles": m.n_fluid, "dt_s": dt, "steps_timed": steps,
           "T_start": warm, "ms_per_step": 1e3 * wall / steps, "particles_per_s": n * steps / wall,
           "rebuilds_in_timed_steps": rebuilds, "ms_per_rebuild": 1e3 * build_s,
           "pairs_per_particle": m.neighbors.nnz / n, "overrides": list(sets)}
    if split:
        out["kernel_split"] = split
    if front and scene == "dam_break":
        done = warm_steps + steps + (2 if graph else 0)
        total = sim.steps_per_frame * 30
        t2 = time.perf_counter()
        for k in range(done, total):
            m.step(dt)
            if (k + 1) % sim.steps_per_frame == 0:
                frame()
        if total % sim.steps_per_frame:
            frame()
        pts = np.concatenate([MM_A1125, MM_A225])
        pts = pts[pts[:, 0] <= T[-1]]
        out["front_max_deviation_Z_over_a"] = float(np.abs(np.interp(pts[:, 0], T, Z) - pts[:, 1]).max())
        out["front_points"] = int(len(pts))
        out["run_to_T3_s"] = time.perf_counter() - t2 + wall
        out["max_density_deviation"] = m.diagnostics()["max_density_deviation"]
    print({k: v for k, v in out.items() if k != "kernel_split"}, flush=True)
    if split:
        print(f"  kernels: {split['gpu_ms_per_step']:.3f} ms GPU, {split['wall_ms_per_step']:.3f} ms wall per direct step")
        for r in split["kernels"][:15]:
            print(f"    {r['ms_per_step']:8.4f} ms  x{r['launches_per_step']:5.1f}  {r['name']}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", type=int, nargs="+", default=[20, 40, 80])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--warm", type=float, default=1.0, help="T = t sqrt(2 g / a) at which timing starts")
    ap.add_argument("--front", action="store_true", help="run on to T = 3 and record the front deviation")
    ap.add_argument("--scene", default="dam_break", choices=("dam_break", "dam_break_3d", "dam_break_two_phase_3d"))
    ap.add_argument("--graph", action="store_true", help="time replayed sync-free steps (CUDA graphs)")
    ap.add_argument("--kernels", type=int, default=0, help="CUDA: then time each kernel over this many direct steps")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="scene override, e.g. physics.diffusion=fourtakas (repeatable)")
    ap.add_argument("--name", help="JSON name (default wcsph_model[_3d|_two_phase_3d]_<device>)")
    args = ap.parse_args()
    init()
    rows = [run_size(n, args.device, args.steps, args.warm, args.front, args.scene, args.graph, args.kernels,
                     tuple(args.sets)) for n in args.sizes]
    record = {"benchmark": "wcsph_model", "scene": args.scene, "device": args.device,
              "cpu_threads": cpu_threads(), "machine": machine(args.device), "rows": rows}
    suffix = {"dam_break": "", "dam_break_3d": "_3d", "dam_break_two_phase_3d": "_two_phase_3d"}[args.scene]
    write_json(args.name or "wcsph_model" + suffix + "_" + args.device.replace(":", ""), record)


if __name__ == "__main__":
    main()
