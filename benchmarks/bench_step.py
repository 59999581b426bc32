"""Whole explicit steps: (1) heat equation on fixed points, (2) advection of moving particles.

(1) u_t = beta Lap u on N fixed points (jittered lattice in the unit box, GFDM Laplacian weights
built once in float64, stored in the run's dtype, radius 2.5 h / 2.2 h), three ways:
    integrator  IntegratorAB (order 2) with rhs = the stored-weight Laplacian (allocates its
                stages each step; beta folded into dt);
    euler       preallocated: apply_scalar (u -> L u), then combine (u += dt beta L u in place);
    graph       (CUDA) the euler step captured once with wp.ScopedCapture and replayed;
                also two IntegratorAB steps (its fixed buffers repeat every 2 steps for AB2).
  Split: the apply and the update kernel timed alone.
    model       the product path: the built-in ``heat`` scene at this spacing (GFDM, Dirichlet
                boundary, AB2, blow-up watch) stepped by ``Simulation.model.step``; the gap to
                ``integrator`` is what boundary conditions and watching cost; also replayed as
                graphs by ``FieldModel.capture`` (``time.graph``: one launch per 2 AB2 steps).
                Again with walls and a source that depend on t (evaluated on the device at the
                integrator's device clock), and one evaluation of that source on the device
                against the host evaluation + upload that each stage cost before.
(2) N moving particles (uniform random in the unit box, LeVeque's 3D deformation field or Rider &
Kothe's 2D vortex, AB2) with a NeighborList of radius 2.4 x spacing and skin 0.3 R:
    Advection.step with the list attached (advection, NaN check, skin test, rebuild when due);
    dt is chosen so a rebuild falls due about every ``--rebuild-every`` steps.
  Split: advection kernel alone, skin test (``max_displacement``) alone, full rebuild alone.
  Sync-free: the same loop with ``step(dt, sync=False)`` (skin test on the device, rebuild under
  ``wp.capture_if``, fixed buffers, ``check()`` every 10 steps), and on CUDA that step recorded
  once by ``Advection.capture`` and replayed (conditional graph node for the rebuild).
  Host synchronisations per step are counted by wrapping ``wp.array.numpy`` (every host read of
  device data in these code paths goes through it) and ``wp.synchronize*``; kernel launches by
  wrapping ``wp.launch`` (a launch split over CPU threads counted once). Native operations
  (HashGrid build, radix sort, scan, copies) are not launches of ours and are not counted.

    python benchmarks/bench_step.py [--device cpu|cuda:0] [--n 1e6] [--dims 2 3] [--dtype float32]

Writes benchmarks/results/step_<device>.json and .png.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import warp as wp
from common import RESULTS, machine, pyplot, timed, write_json
from pntwrks_warp.kernels import advect as KA
from pntwrks_warp.kernels import integrate as KI
from pntwrks_warp.kernels import stencil as KS

from pntwrks_warp.geometry import Box, generate
from pntwrks_warp.integrators import IntegratorAB
from pntwrks_warp.models.field import spectral_radius
from pntwrks_warp.motion import Advection
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.operators.gfdm import OperatorGFDM
from pntwrks_warp.particles import Domain, ParticleSet
from pntwrks_warp.runtime import cpu_threads, init, launch

GFDM_FACTORS = {2: 2.5, 3: 2.2}


@contextlib.contextmanager
def counting():
    """Count host reads (``wp.array.numpy``), explicit synchronisations and kernel launches
    (``wp.launch`` and ``wp.launch_tiled``: Warp's tiled launch does not go through ``wp.launch``)."""
    counts = {"host_reads": 0, "synchronize": 0, "launches": 0, "graph_launches": 0}
    arr = wp.array
    orig_numpy, orig_launch, orig_graph, orig_tiled = arr.numpy, wp.launch, wp.capture_launch, wp.launch_tiled
    orig_sync = {k: getattr(wp, k) for k in ("synchronize", "synchronize_device", "synchronize_stream")}

    def numpy(self, *a, **kw):
        counts["host_reads"] += 1
        return orig_numpy(self, *a, **kw)

    def launch_(kernel, dim=None, inputs=(), *a, **kw):
        start = inputs[0] if inputs else 0
        if not isinstance(start, int) or start == 0:  # split CPU launches: only the first chunk starts at 0
            counts["launches"] += 1
        return orig_launch(kernel, dim, inputs, *a, **kw)

    def tiled_(*a, **kw):
        counts["launches"] += 1
        return orig_tiled(*a, **kw)

    def graph_(*a, **kw):
        counts["graph_launches"] += 1
        return orig_graph(*a, **kw)

    def wrap(f):
        def g(*a, **kw):
            counts["synchronize"] += 1
            return f(*a, **kw)
        return g

    arr.numpy, wp.launch, wp.capture_launch, wp.launch_tiled = numpy, launch_, graph_, tiled_
    for k, f in orig_sync.items():
        setattr(wp, k, wrap(f))
    try:
        yield counts
    finally:
        arr.numpy, wp.launch, wp.capture_launch, wp.launch_tiled = orig_numpy, orig_launch, orig_graph, orig_tiled
        for k, f in orig_sync.items():
            setattr(wp, k, f)


# ---------------------------------------------------------------------------- (1) heat equation
def heat(dim, n_target, dtype, device, repeat, steps):
    sync = lambda: wp.synchronize_device(device)
    h = n_target ** (-1.0 / dim)
    cloud = generate(Box([0.0] * dim, [1.0] * dim), h, method="jittered", boundary=True, seed=0)
    ps = ParticleSet.from_cloud(cloud, dtype=dtype, device=device)
    nl = NeighborList(ps, GFDM_FACTORS[dim] * h)
    op = OperatorGFDM(nl, needs=("laplacian",))
    n, s = ps.n, ps.dtype
    beta = 1.0
    # Boundary rows held at their initial values by zero weights: their one-sided stencils
    # have eigenvalues with positive real part, so over hundreds of timed steps u would grow
    # without bound. The same bytes are read as before.
    bnd = ps.tags.numpy() != 0
    rows = np.repeat(np.arange(n), np.diff(nl.offsets.numpy()))
    col = op.columns[KS.LAPLACIAN]
    W = op.W.numpy()[:, col]
    W[bnd[rows]] = 0.0
    W = wp.array(W, dtype=s, device=device)
    apply_args = [nl.offsets, nl.indices, W, op.Ws[:, col], 1]

    def lap(y):
        out = wp.empty_like(y)
        launch(KS.apply_scalar, n, [*apply_args, y, out], device)
        return out

    rho = spectral_radius(lap, n, device, s, mask_rows=np.flatnonzero(bnd), iterations=30)
    dt = 0.5 / (beta * rho)  # explicit Euler: |lambda dt| <= 0.5, inside its stability disc
    x = ps.x.numpy().astype(np.float64)
    u0 = np.sin(np.pi * x[:, 0]) * np.sin(np.pi * x[:, 1])
    u = wp.array(u0, dtype=s, device=device)
    lu = wp.empty_like(u)

    def apply(y, out):
        launch(KS.apply_scalar, n, [*apply_args, y, out], device)

    def update():  # u += dt beta L u (combine's unused terms get c = 0)
        launch(KI.combine, n, [u, lu, lu, lu, lu, s(beta), s(0.0), s(0.0), s(0.0), s(dt), u], device)

    def euler():
        apply(u, lu)
        update()

    res = {"dim": dim, "n": n, "dtype": dtype, "nnz": nl.nnz, "mean_neighbors": nl.nnz / n, "dt": dt,
           "beta": beta, "steps_per_timing": steps}
    res["apply"] = timed(lambda: [apply(u, lu) for _ in range(steps)], repeat=repeat, sync=sync)
    res["update"] = timed(lambda: [update() for _ in range(steps)], repeat=repeat, sync=sync)
    res["euler"] = timed(lambda: [euler() for _ in range(steps)], repeat=repeat, sync=sync)
    with counting() as c:
        euler()
    res["euler_counts"] = c
    integ = IntegratorAB(lambda t, y, out: apply(y, out), u, order=2)
    res["integrator"] = timed(lambda: [integ.step(beta * dt) for _ in range(steps)], repeat=repeat, sync=sync)
    with counting() as c:
        integ.step(beta * dt)
    res["integrator_counts"] = c
    if wp.get_device(device).is_cuda:
        with wp.ScopedCapture(device=device) as cap:
            euler()
        res["graph"] = timed(lambda: [wp.capture_launch(cap.graph) for _ in range(steps)], repeat=repeat, sync=sync)
        # IntegratorAB's buffers repeat every lcm(2, 2) = 2 steps: two steps recorded, replayed
        # (device work only: the host's t and step count do not advance on replay)
        with wp.ScopedCapture(device=device) as cap2:
            integ.step(beta * dt)
            integ.step(beta * dt)
        res["integrator_graph"] = timed(lambda: [wp.capture_launch(cap2.graph) for _ in range(steps // 2)],
                                        repeat=repeat, sync=sync)
        res["integrator_graph"]["median_s"] *= steps / (2 * (steps // 2))  # per `steps` steps
    sync()
    res["u_max_end"] = float(np.abs(u.numpy()).max())
    res["integrator_u_max_end"] = float(np.abs(integ.y.numpy()).max())
    for k in ("apply", "update", "euler", "integrator", "graph", "integrator_graph"):
        if k in res:
            res[k + "_ms_per_step"] = res[k]["median_s"] / steps * 1e3
    res["h"] = h
    msg = (f"heat {dim}D N={n} {dtype}: euler {res['euler_ms_per_step']:.3f} ms/step (apply "
           f"{res['apply_ms_per_step']:.3f} + update {res['update_ms_per_step']:.3f}), integrator AB2 "
           f"{res['integrator_ms_per_step']:.3f}")
    if "graph" in res:
        msg += f", graph {res['graph_ms_per_step']:.3f}, integrator graph {res['integrator_graph_ms_per_step']:.3f}"
    print(msg + f"; launches/step {c['launches']} (AB2), host reads {c['host_reads']}", flush=True)
    return res


HEAT_SCENE = """
[scene]
model = "heat"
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
diffusivity = 1.0
source = "{source}"
[initial]
u = "sin(pi*x)*sin(pi*y)"
[[boundary]]
tags = ["boundary"]
type = "dirichlet"
value = "{bc}"
[time]
t_end = 1.0
order = 2
[output]
frames = 1
fields = ["u"]
png = false
"""


# the manufactured u = (1 + x^2 + 2 y^2) e^-t (beta = 1): Dirichlet values and a source of t
MANUFACTURED = {"bc": "(1 + x**2 + 2*y**2)*exp(-t)", "source": "-(1 + x**2 + 2*y**2)*exp(-t) - 6*exp(-t)"}


def heat_model(dim, h, dtype, device, repeat, steps, manufactured=False):
    """ms/step of the heat model on the same kind of points (jittered, GFDM radius, Dirichlet
    walls, AB2, blow-up watch), stepped as ``Simulation`` steps it; set-up excluded.
    ``manufactured``: boundary values and source depend on t (evaluated on the device per stage)."""
    from pntwrks_warp.scene import parse_scene
    from pntwrks_warp.simulation import Simulation

    terms = MANUFACTURED if manufactured else {"bc": "0.0", "source": "0.0"}
    scene = parse_scene(HEAT_SCENE.format(dim=dim, dtype=dtype, lo=[0.0] * dim, hi=[1.0] * dim, h=h,
                                          support=GFDM_FACTORS[dim], **terms))
    scene.output.usd = scene.output.hdf5 = False
    t0 = time.perf_counter()
    sim = Simulation(scene, device=device, out="/tmp/bench_step_model", progress=False)
    setup = time.perf_counter() - t0
    m, dt = sim.model, sim.dt
    sync = lambda: wp.synchronize_device(device)
    m.step(dt)  # warm-up (compilation)
    t = timed(lambda: [m.step(dt) for _ in range(steps)], repeat=repeat, sync=sync)
    with counting() as c:
        m.step(dt)
    m.check()
    out = {"n": sim.particles.n, "setup_s": setup, "dt": dt, "dt_limit_reason": sim.dt_limit_reason,
           "timing": t, "ms_per_step": t["median_s"] / steps * 1e3, "counts": c}
    # the same steps replayed as graphs (what time.graph = "auto" does on CUDA); on the CPU the
    # recorded launches are not split over threads, so there it measures that cost instead
    g = m.capture(dt)
    k = g.period * max(1, steps // g.period)
    g.run(2 * g.period)  # records the graph(s)
    tg = timed(lambda: g.run(k), repeat=repeat, sync=sync)
    with counting() as cg:
        g.run(g.period)
    m.check()
    out.update(graph_timing=tg, graph_ms_per_step=tg["median_s"] / k * 1e3, graph_period=g.period,
               graph_counts_per_period=cg)
    if manufactured:  # one evaluation of the source at all points: on the device vs the host path it replaced
        from pntwrks_warp.expressions import DeviceExpression, Expression

        e, p = Expression(terms["source"], "physics.source"), sim.particles
        x64, arr = p.x.numpy().astype(np.float64), wp.empty(p.n, dtype=p.dtype, device=device)
        dx = DeviceExpression(e, p.x)
        out["source_eval_device"] = timed(lambda: dx(0.5, arr), repeat=repeat, sync=sync)
        out["source_eval_host"] = timed(lambda: arr.assign(e(x64, 0.5)), repeat=repeat, sync=sync)
    return out


# ---------------------------------------------------------------------------- (2) moving particles
def moving(dim, n, dtype, device, repeat, rebuild_every, steps):
    sync = lambda: wp.synchronize_device(device)
    rng = np.random.default_rng(0)
    pts = rng.random((n, dim))
    R = 2.4 * n ** (-1.0 / dim)
    skin = 0.3 * R
    ps = ParticleSet.from_numpy(pts, domain=Domain((0.0,) * dim, (1.0,) * dim, (False,) * dim), device=device,
                                dtype=dtype)
    field = KA.deformation_3d(2.0) if dim == 3 else KA.single_vortex(2.0)
    nl = NeighborList(ps, R, skin=skin)
    adv = Advection(ps, field, scheme="ab2", neighbors=nl)
    free = Advection(ps, field, scheme="ab2")  # same field, no list: the advection kernel alone
    vmax = float(np.linalg.norm(adv.velocity().numpy(), axis=1).max())
    dt = 0.5 * skin / (rebuild_every * vmax)
    res = {"dim": dim, "n": n, "dtype": dtype, "radius": R, "skin": skin, "dt": dt, "v_max": vmax,
           "nnz": nl.nnz, "mean_list_entries": nl.nnz / n, "rebuild_every_target": rebuild_every,
           "grid": nl.grid, "cell_split": nl.cell_split}
    free.step(dt)  # warm-up (compilation) of every piece
    nl.max_displacement()
    adv.step(dt)
    sync()
    res["advection"] = timed(lambda: free.step(dt), repeat=repeat, sync=sync)
    res["skin_check"] = timed(nl.max_displacement, repeat=repeat, sync=sync)
    res["rebuild"] = timed(nl.build, repeat=repeat, sync=sync)
    # the real loop: per-step times, rebuild flags and sync counts
    per_step, flags, counts = [], [], []
    for _ in range(steps):
        sync()
        with counting() as c:
            t0 = time.perf_counter()
            rebuilt = adv.step(dt)
        sync()
        per_step.append(time.perf_counter() - t0)
        flags.append(bool(rebuilt))
        counts.append(c)
    per_step = np.array(per_step)
    flags = np.array(flags)
    res["steps"] = steps
    res["rebuilds"] = int(flags.sum())
    res["step_ms_mean"] = float(per_step.mean() * 1e3)
    res["step_ms_median_no_rebuild"] = float(np.median(per_step[~flags]) * 1e3) if (~flags).any() else None
    res["step_ms_median_rebuild"] = float(np.median(per_step[flags]) * 1e3) if flags.any() else None
    res["step_ms"] = (per_step * 1e3).round(4).tolist()  # each step, to see outliers the mean hides
    res["step_rebuilt"] = flags.tolist()
    pick = lambda want: next((c for c, f in zip(counts, flags) if f == want), None)
    res["counts_no_rebuild_step"] = pick(False)
    res["counts_rebuild_step"] = pick(True)
    for k in ("advection", "skin_check", "rebuild"):
        res[k + "_ms"] = res[k]["median_s"] * 1e3
    res.update(sync_free(adv, dt, steps, sync))
    nr, rb = res["counts_no_rebuild_step"], res["counts_rebuild_step"]
    print(f"moving {dim}D N={n} {dtype}: {res['step_ms_mean']:.3f} ms/step mean over {steps} steps "
          f"({res['rebuilds']} rebuilds); advection {res['advection_ms']:.3f}, skin check {res['skin_check_ms']:.3f}, "
          f"rebuild {res['rebuild_ms']:.3f} ms; host reads per step {nr and nr['host_reads']} "
          f"(rebuild step {rb and rb['host_reads']})", flush=True)
    return res


def device_split(graph, adv, steps, check_every):
    """Device time of each replayed step, after the timed run: a pair of CUDA events around each
    replay (a fresh start event, so the host's checks between steps are not counted). Steps with
    a rebuild are the longest ``rebuilds`` of them (the count comes from the checks)."""
    ev = [(wp.Event(enable_timing=True), wp.Event(enable_timing=True)) for _ in range(steps)]
    r0 = adv.rebuilds
    for k, (a, b) in enumerate(ev):
        wp.record_event(a)
        graph.run(1)
        wp.record_event(b)
        if (k + 1) % check_every == 0:
            adv.check()
    adv.check()
    ms = np.sort([wp.get_event_elapsed_time(a, b) for a, b in ev])
    r = min(adv.rebuilds - r0, steps)
    return {"rebuilds": r, "plain_ms_median": float(np.median(ms[: steps - r])) if r < steps else None,
            "rebuild_ms_mean": float(ms[steps - r:].mean()) if r else None, "step_ms_sorted": ms.tolist()}


def sync_free(adv, dt, steps, sync, check_every=10):
    """Mean ms/step of ``steps`` sync-free steps (checks every ``check_every`` included), directly
    and (CUDA) replayed from a captured graph; rebuild counts from the checks."""
    out = {}
    grid0 = adv.neighbors.grid, adv.neighbors.cell_split
    for mode in ("deferred", "graph", "graph_cells", "graph_cells2"):
        if mode != "deferred" and not adv.particles.device.is_cuda:
            continue
        try:
            if mode != "deferred":  # graph: wp.HashGrid (built at every recorded step, outside the
                # conditional body); graph_cells(2): the cell list, built inside it (cells of r, r/2)
                grid = {"graph": ("hash", grid0[1]), "graph_cells": ("cells", 1), "graph_cells2": ("cells", 2)}[mode]
                adv.neighbors.grid, adv.neighbors.cell_split = grid
                adv.neighbors.build()
            graph = adv.capture(dt) if mode != "deferred" else None
            step = (lambda: graph.run(1)) if graph is not None else (lambda: adv.step(dt, sync=False))

            def run():  # the steps, checked every check_every
                for k in range(steps):
                    step()
                    if (k + 1) % check_every == 0:
                        adv.check()
                adv.check()

            if graph is None:  # warm-up: the deferred steps' kernels (rebuild ones too) load untimed
                run()
            adv.check()  # rebuilds so far (a capture may take a step first)
            rebuilds0 = adv.rebuilds
            with counting() as c:
                sync()
                t0 = time.perf_counter()
                run()
                sync()
                t = time.perf_counter() - t0
            out[mode] = {"step_ms_mean": t / steps * 1e3, "rebuilds": adv.rebuilds - rebuilds0, "steps": steps,
                         "check_every": check_every, "host_reads_per_step": c["host_reads"] / steps,
                         "launches_per_step": c["launches"] / steps,
                         "captured": graph is not None and graph.graph is not None,
                         "capture_error": graph.error if graph is not None else None}
            split = ""
            if graph is not None and graph.graph is not None:
                try:  # a failure here must not lose the timing above
                    out[mode]["device_split"] = sp = device_split(graph, adv, steps, check_every)
                    split = (f"; device: plain {sp['plain_ms_median']:.3f}"
                             + (f", rebuild {sp['rebuild_ms_mean']:.3f}" if sp["rebuild_ms_mean"] is not None else "")
                             + " ms")
                except Exception as e:
                    out[mode]["device_split"] = {"error": f"{type(e).__name__}: {e}"}
                    split = f"; device split failed: {type(e).__name__}: {e}"
            print(f"  sync-free {mode}: {out[mode]['step_ms_mean']:.3f} ms/step mean ({out[mode]['rebuilds']} rebuilds, "
                  f"{out[mode]['host_reads_per_step']:.2f} host reads/step){split}"
                  + (f"; capture failed: {graph.error}" if graph is not None and graph.error else ""), flush=True)
        except Exception as e:  # record and go on: the rest of the suite must still run
            out[mode] = {"error": f"{type(e).__name__}: {e}"}
            print(f"  sync-free {mode} failed: {out[mode]['error']}", flush=True)
    adv.neighbors.grid, adv.neighbors.cell_split = grid0
    return {"sync_free": out}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--n", type=float, default=1e6)
    ap.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    ap.add_argument("--dtype", default="float32")
    ap.add_argument("--repeat", type=int, default=None)
    ap.add_argument("--steps", type=int, default=None, help="heat steps per timing (default 20 CUDA, 2 CPU)")
    ap.add_argument("--move-steps", type=int, default=None, help="moving-particle steps (default 40 CUDA, 12 CPU)")
    ap.add_argument("--rebuild-every", type=int, default=10)
    ap.add_argument("--skip-heat", action="store_true")
    ap.add_argument("--skip-moving", action="store_true")
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args()
    init()
    load0 = os.getloadavg()
    cuda = wp.get_device(args.device).is_cuda
    repeat = args.repeat or (10 if cuda else 3)
    steps = args.steps or (20 if cuda else 2)
    move_steps = args.move_steps or (40 if cuda else 12)
    rebuild_every = args.rebuild_every if cuda or args.move_steps else min(args.rebuild_every, 5)
    n = int(args.n)
    dev = args.device.replace(":", "")
    record = {"benchmark": "step", "machine": machine(args.device), "cpu_threads": cpu_threads(),
              "dtype": args.dtype, "heat": [], "moving": []}

    def save():  # after every part: a run cut short keeps what it measured
        record["loadavg_start_end"] = [load0, os.getloadavg()]
        return write_json(f"step_{dev}", record, args.out)

    for d in [] if args.skip_heat else args.dims:
        record["heat"].append(heat(d, n, args.dtype, args.device, repeat, steps))
        save()
    for d in [] if args.skip_moving else args.dims:
        record["moving"].append(moving(d, n, args.dtype, args.device, repeat, rebuild_every, move_steps))
        save()
    for r in record["heat"]:  # last: a cold start compiles the model's many kernels
        try:
            r["model"] = heat_model(r["dim"], r["h"], args.dtype, args.device, repeat, steps)
        except Exception as e:  # record and go on
            r["model"] = {"error": f"{type(e).__name__}: {e}"}
        r["model_ms_per_step"] = r["model"].get("ms_per_step")
        r["model_graph_ms_per_step"] = r["model"].get("graph_ms_per_step")
        try:
            r["model_manufactured"] = heat_model(r["dim"], r["h"], args.dtype, args.device, repeat, steps, True)
        except Exception as e:
            r["model_manufactured"] = {"error": f"{type(e).__name__}: {e}"}
        mm = r["model_manufactured"]
        print(f"heat model, t-dependent walls and source, {r['dim']}D: {mm.get('ms_per_step')} ms/step, replayed "
              f"{mm.get('graph_ms_per_step')}; one source evaluation on the device "
              f"{_get_ms(mm, 'source_eval_device')} ms, host + upload {_get_ms(mm, 'source_eval_host')} ms", flush=True)
        print(f"heat model {r['dim']}D N={r['model'].get('n')}: {r['model_ms_per_step']} ms/step, "
              f"counts {r['model'].get('counts')}; replayed as graphs {r['model_graph_ms_per_step']} ms/step, "
              f"counts per {r['model'].get('graph_period')} steps {r['model'].get('graph_counts_per_period')}",
              flush=True)
        save()
    path = save()
    plot(record, Path(args.out) / f"step_{dev}.png")
    print(f"wrote {path}")


def _get_ms(d, key):
    return d[key]["median_s"] * 1e3 if key in d else None


def plot(record, path):
    plt = pyplot()
    if plt is None:  # plots are optional
        return
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    ax = axes[0]
    for k, r in enumerate(record["heat"]):
        keys = [x for x in ("apply", "update", "euler", "integrator", "graph") if x + "_ms_per_step" in r]
        ax.bar(np.arange(len(keys)) + 0.4 * k, [r[x + "_ms_per_step"] for x in keys], 0.4,
               label=f"{r['dim']}D N={r['n']:.1e}")
        ax.set_xticks(np.arange(len(keys)) + 0.2)
        ax.set_xticklabels(keys, fontsize=8)
    ax.set_ylabel("ms per step (median)")
    ax.set_title("heat step (GFDM Laplacian)", fontsize=9)
    ax.legend(fontsize=7)
    ax = axes[1]
    keys = ["advection_ms", "skin_check_ms", "rebuild_ms", "step_ms_mean"]
    for k, r in enumerate(record["moving"]):
        ax.bar(np.arange(len(keys)) + 0.4 * k, [r[x] for x in keys], 0.4,
               label=f"{r['dim']}D N={r['n']:.1e}, {r['rebuilds']} rebuilds / {r['steps']} steps")
    ax.set_xticks(np.arange(len(keys)) + 0.2)
    ax.set_xticklabels(["advection", "skin check", "rebuild", "step (mean)"], fontsize=8)
    ax.set_yscale("log")
    ax.set_title("moving particles (AB2 + NeighborList.update)", fontsize=9)
    ax.legend(fontsize=7)
    fig.suptitle(f"{record['machine'].get('device_name', '')}, {record['dtype']}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
