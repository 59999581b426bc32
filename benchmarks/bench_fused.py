"""Fused model kernels on fixed points: CSR rows against the SELL-32 copy (``operator.layout``).

The transport, level-set and phase-field models compute their right-hand sides in one loop over
the neighbours each (``kernels/transport.py``, ``levelset.py``, ``phasefield.py``), reading every
derivative column they need; ``Operator.rows()`` hands them either the CSR lists (thread per
row: a warp's 32 threads read 32 separate rows) or the SELL-32 copy (32 rows interleaved: one
coalesced load per column and neighbour). Cases, on a jittered lattice in the unit box with
Dirichlet walls at ~N points:

    advection_diffusion  streamline-diffusion form (gradient, Laplacian and Hessian columns),
                         the default vortex (2D) / deformation (3D) velocity of t;
    level_set            standard form, curvature term and upwind dissipation (gradient,
                         Laplacian and Hessian columns), the same velocities.

For each: ms per model step (AB2, blow-up watch, walls) stepped directly and replayed as graphs
(``FieldModel.capture``), launches and host reads per step, the SELL padding and bytes, and
whether the two layouts gave the same field after the same steps (they should, to the bit).

    python benchmarks/bench_fused.py [--device cpu|cuda:0] [--n 1e6] [--dims 2 3] [--dtype float32]

Writes benchmarks/results/fused_<device>.json.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import warp as wp
from bench_step import GFDM_FACTORS, counting
from common import RESULTS, machine, pyplot, timed, write_json

from pntwrks_warp.runtime import cpu_threads, init
from pntwrks_warp.scene import parse_scene
from pntwrks_warp.simulation import Simulation

SCENE = """
[scene]
model = "{model}"
dim = {dim}
dtype = "{dtype}"
[domain]
lo = {lo}
hi = {hi}
[particles]
method = "jittered"
spacing = {h}
boundary = true
[neighbors]
support = {support}
[physics]
{physics}
[initial]
{initial}
[[boundary]]
tags = ["boundary"]
type = "dirichlet"
value = "{bc}"
[time]
t_end = 1.0
order = 2
[operator]
layout = "{layout}"
[output]
frames = 1
fields = ["{field}"]
png = false
usd = false
hdf5 = false
"""

CASES = {
    "advection_diffusion": dict(field="u", bc="0.0", physics='diffusivity = 1e-3\nstabilization = "streamline"',
                                initial={2: 'u = "exp(-((x-0.5)**2 + (y-0.75)**2) / 0.02)"',
                                         3: 'u = "exp(-((x-0.35)**2 + (y-0.35)**2 + (z-0.35)**2) / 0.02)"'}),
    "level_set": dict(field="phi", bc="0.0", physics='form = "standard"\nupwind = 0.25\ncurvature = 1e-4',
                      initial={2: 'phi = "sqrt((x-0.5)**2 + (y-0.75)**2) - 0.15"',
                               3: 'phi = "sqrt((x-0.35)**2 + (y-0.35)**2 + (z-0.35)**2) - 0.15"'}),
}


def case(model, dim, n_target, dtype, device, layout, repeat, steps):
    c = CASES[model]
    h = 1.0 / round(n_target ** (1.0 / dim))
    text = SCENE.format(model=model, dim=dim, dtype=dtype, lo=[0.0] * dim, hi=[1.0] * dim, h=h,
                        support=GFDM_FACTORS[dim], physics=c["physics"], initial=c["initial"][dim], bc=c["bc"],
                        layout=layout, field=c["field"])
    if model == "level_set":  # a Dirichlet wall on phi is not what a level set wants: no boundary block
        text = text.replace('[[boundary]]\ntags = ["boundary"]\ntype = "dirichlet"\nvalue = "0.0"\n', "")
    scene = parse_scene(text)
    t0 = time.perf_counter()
    sim = Simulation(scene, device=device, out="/tmp/bench_fused", progress=False)
    setup = time.perf_counter() - t0
    m, dt, op = sim.model, sim.dt, sim.model.op
    sync = lambda: wp.synchronize_device(device)
    m.step(dt)  # warm-up: compilation, and the SELL copy made before anything is recorded
    t = timed(lambda: [m.step(dt) for _ in range(steps)], repeat=repeat, sync=sync)
    with counting() as cnt:
        m.step(dt)
    m.check()
    out = {"model": model, "dim": dim, "layout": layout, "uses_sell": op.uses_sell(), "n": sim.particles.n, "h": h,
           "nnz": op.neighbors.nnz, "mean_neighbors": op.neighbors.nnz / max(sim.particles.n, 1),
           "columns": len(op.components), "setup_s": setup, "dt": dt, "timing": t,
           "ms_per_step": t["median_s"] / steps * 1e3, "counts": cnt}
    if op.uses_sell():
        out["sell_padding"] = op._sell.padding
        out["sell_weight_bytes"] = op._sell.stored * len(op.components) * wp.types.type_size_in_bytes(op.Ws.dtype)
    g = m.capture(dt)
    k = g.period * max(1, steps // g.period)
    g.run(2 * g.period)
    tg = timed(lambda: g.run(k), repeat=repeat, sync=sync)
    m.check()
    out.update(graph_ms_per_step=tg["median_s"] / k * 1e3, graph_timing=tg, graph_replays=g.replays)
    return out, m.output([c["field"]])[c["field"]], m.steps


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--n", type=float, default=None, help="points (default 1e6 CUDA, 4e4 CPU)")
    ap.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    ap.add_argument("--models", nargs="+", default=list(CASES))
    ap.add_argument("--dtype", default="float32")
    ap.add_argument("--repeat", type=int, default=None)
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args()
    init()
    cuda = wp.get_device(args.device).is_cuda
    n = args.n or (1e6 if cuda else 4e4)
    repeat, steps = args.repeat or (5 if cuda else 3), args.steps or (10 if cuda else 4)
    dev = args.device.replace(":", "")
    record = {"benchmark": "fused", "machine": machine(args.device), "cpu_threads": cpu_threads(),
              "dtype": args.dtype, "rows": []}
    for model in args.models:
        for dim in args.dims:
            fields = {}
            for layout in ("csr", "sell"):
                try:
                    row, f, nsteps = case(model, dim, n, args.dtype, args.device, layout, repeat, steps)
                    fields[layout] = (f, nsteps)
                except Exception as e:  # record and go on
                    row = {"model": model, "dim": dim, "layout": layout, "error": f"{type(e).__name__}: {e}"}
                record["rows"].append(row)
                print(f"{model} {dim}D {layout}: " + (row["error"] if "error" in row else
                      f"N={row['n']} ({row['mean_neighbors']:.1f} nbrs, {row['columns']} columns): "
                      f"{row['ms_per_step']:.3f} ms/step, replayed {row['graph_ms_per_step']:.3f}, "
                      f"launches {row['counts']['launches']}"), flush=True)
                write_json(f"fused_{dev}", record, args.out)
            if len(fields) == 2 and fields["csr"][1] == fields["sell"][1]:
                same = bool(np.array_equal(fields["csr"][0], fields["sell"][0]))
                record["rows"][-1]["same_as_csr"] = same
                print(f"  same field after {fields['csr'][1]} steps: {same}", flush=True)
    path = write_json(f"fused_{dev}", record, args.out)
    plot(record, Path(args.out) / f"fused_{dev}.png")
    print(f"wrote {path}")


def plot(record, path):
    plt = pyplot()
    if plt is None:  # plots are optional
        return
    rows = [r for r in record["rows"] if "error" not in r]
    cases = sorted({(r["model"], r["dim"]) for r in rows}, key=lambda c: (c[0], c[1]))
    fig, ax = plt.subplots(figsize=(8, 4))
    x = np.arange(len(cases))
    for k, (layout, kind) in enumerate((("csr", "ms_per_step"), ("sell", "ms_per_step"),
                                        ("csr", "graph_ms_per_step"), ("sell", "graph_ms_per_step"))):
        v = [next((r[kind] for r in rows if (r["model"], r["dim"]) == c and r["layout"] == layout), np.nan)
             for c in cases]
        ax.bar(x + 0.2 * k - 0.3, v, 0.2, label=f"{layout}, {'replayed' if 'graph' in kind else 'direct'}")
    ax.set_xticks(x)
    ax.set_xticklabels([f"{m} {d}D" for m, d in cases], fontsize=8)
    ax.set_ylabel("ms per model step (median)")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    ax.set_title(f"fused model kernels, {record['machine'].get('device_name', '')}, {record['dtype']}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
