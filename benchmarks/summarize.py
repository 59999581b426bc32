"""Print the benchmark tables (docs/benchmarks.md) and the README's headline figures (Markdown)
from the JSON records in benchmarks/results/.

    python benchmarks/summarize.py [--write]     # --write replaces them in docs/benchmarks.md and README.md
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

HERE = Path(__file__).resolve().parent
START, END = "<!-- bench:start -->", "<!-- bench:end -->"


def neighbors_table(rec: dict, path: Path | None = None) -> str:
    m = rec["machine"]
    dev = m.get("device_name") or m.get("device")
    where = f"{m.get('cpu')}, {rec.get('cpu_threads')} threads" if m.get("device") == "cpu" else dev
    lines = [
        f"Neighbour lists ({where}; Warp {m['warp']}, {rec['dtype']}, uniform random points, "
        f"r = {rec['radius_factor']} h; medians; `"
        + (_rel(path) if path else f"benchmarks/results/neighbors_{m.get('device', 'cpu').replace(':', '')}.json") + "`):",
        "",
        "| dim | N | neighbours | CSR build (grid) | pairs/s | hash grid | cell list, r | cell list, r/2 | kernel sum | "
        "cKDTree lists→CSR | ×build | cKDTree count only | ×count | ×sum |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rec["rows"]:
        o = r["ours"]
        c = r.get("ckdtree")
        cells = [str(r["dim"]), _n(r["n"]), f"{o['mean_neighbors']:.1f}",
                 f"{o['build']['median_s'] * 1e3:.1f} ms ({_grid_name(o)})", f"{o['pairs_per_s']:.2e}",
                 *(f"{o[k]['median_s'] * 1e3:.1f} ms" if k in o else "—"
                   for k in ("build_hash", "build_cells", "build_cells_split2")),
                 f"{o['kernel_sum']['median_s'] * 1e3:.2f} ms"]
        if c:
            cells += [f"{c['build_csr']['median_s'] * 1e3:.0f} ms", f"{r['build_speedup']:.1f}",
                      f"{c['count_only']['median_s'] * 1e3:.0f} ms", f"{r['count_only_ratio']:.1f}",
                      f"{r['kernel_sum_speedup']:.1f}"]
        else:
            cells += ["—"] * 5
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _grid_name(o: dict) -> str:
    """The default grid of a neighbours row (rows before the cell list: the hash grid)."""
    g = o.get("grid", "hash")
    return f"cells r/{o.get('cell_split', 1)}" if g == "cells" else g


def advection_table(rec: dict) -> str:
    m = rec["machine"]
    lines = [
        f"Moving particles, run time against error ({m.get('device_name') or m.get('device')}; N = {rec['n']}, "
        f"single vortex with T = {rec['period']} s, one neighbour update per 1/20 of the run; reference: "
        f"{rec['reference']}; `benchmarks/results/advection_{m.get('device', 'cpu').replace(':', '')}.json`):",
        "",
        "| scheme | dtype | steps | run time | max return error |",
        "|---|---|---|---|---|",
    ]
    for r in rec["rows"]:
        if r["steps"] in (100, 400, 1600):
            lines.append(f"| {r['scheme']} | {r['dtype']} | {r['steps']} | {r['wall_s']:.2f} s | {r['error_max']:.2e} |")
    return "\n".join(lines)


def operators_table(rec: dict) -> str:
    m = rec["machine"]
    rows = rec["rows"]
    lines = [
        f"Operators, run time against error ({m.get('device_name') or m.get('device')}; {rec['dtype']} storage, "
        f"weights built in float64; {rec['points']}; u = {rec['function']}; interior max error; "
        f"`benchmarks/results/operators_{m.get('device', 'cpu').replace(':', '')}.json`). At the finest "
        "resolution per case:",
        "",
        "| dim | N | kind | method | neighbours | build | apply | max error |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for dim in (2, 3):
        for kind in ("gradient", "laplacian"):
            sel = [r for r in rows if r["dim"] == dim and r["kind"] == kind]
            if not sel:
                continue
            n = max(r["n"] for r in sel)
            for r in sorted((r for r in sel if r["n"] == n), key=lambda r: r["error_max"]):
                lines.append(f"| {dim} | {n} | {kind} | {r['method']} | {r['mean_neighbors']:.0f} | "
                             f"{r['build_s'] * 1e3:.1f} ms | {r['apply_s'] * 1e3:.2f} ms | {r['error_max']:.2e} |")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------- helpers of the
# tables below: every key read with .get, so a record missing a field renders "—" instead of failing
DASH = "—"


def _get(d, *keys):
    """d[k0][k1]... or None where any level is missing."""
    for k in keys:
        if not isinstance(d, dict):
            return None
        d = d.get(k)
    return d


def _where(rec: dict) -> str:
    """The machine a record ran on: the CPU model and threads, or the GPU's card name."""
    m = rec.get("machine") or {}
    dev = str(m.get("device") or "cpu")
    if dev == "cpu":
        threads = rec.get("cpu_threads")
        where = m.get("cpu") or "CPU"
        where = f"{where}, {threads} threads" if threads else where
    else:
        name = m.get("device_name")
        where = f"{name} ({dev})" if name else dev
    return where + (f"; Warp {m['warp']}" if m.get("warp") else "")


def _rel(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(HERE.parent))
    except ValueError:
        return str(path)


def _ms(x, unit: str = " ms") -> str:
    """A time in ms with about 3 significant digits (ms on a GPU, seconds' worth on a CPU)."""
    if not isinstance(x, (int, float)):
        return DASH
    if x >= 1e4 and unit == " ms":
        return f"{x / 1e3:.1f} s"
    d = 0 if x >= 100 else 1 if x >= 10 else 2 if x >= 1 else 3
    return f"{x:.{d}f}{unit}"


def _s(x) -> str:
    """A time given in seconds, shown in ms."""
    return _ms(x * 1e3) if isinstance(x, (int, float)) else DASH


def _f(x, fmt: str) -> str:
    return format(x, fmt) if isinstance(x, (int, float)) and not isinstance(x, bool) else DASH


def _n(n) -> str:
    """N as 1e5 or 1.6e7 where that is exact, else in full."""
    if not isinstance(n, (int, float)):
        return DASH
    for digits in (0, 1, 2):
        short = f"{n:.{digits}e}".replace("e+0", "e").replace("e+", "e")
        if float(short) == n:
            return short
    return str(int(n))


def _row(cells) -> str:
    return "| " + " | ".join(cells) + " |"


def _targets(t) -> str:
    if not isinstance(t, dict) or not t:
        return ""
    fmt = lambda v: "/".join(map(str, v)) if isinstance(v, (list, tuple)) else str(v)
    return "; targets: " + ", ".join(f"{k} = {fmt(v)}" for k, v in t.items())


SPH_KEY = ("csr_fused/stored", "csr_fused/inline", "csr_fused/inline fast-math", "csr_fused/inline (graph)",
           "csr_packed/inline", "csr_split/stored", "grid_fused/inline", "grid_fused/inline (query only)")


def sph_step_table(rec: dict, path: Path) -> str:
    if not rec.get("rows"):
        return ""
    lines = [
        f"WCSPH fluid–fluid interaction, continuity + momentum ({_where(rec)}; {rec.get('kernel', '')} kernel, "
        f"r = {rec.get('radius_factor')} × spacing, uniform random points; medians{_targets(rec.get('targets'))}; "
        f"`{_rel(path)}`):",
        "",
        "| dim | N | dtype | neighbours | best variant | best | pairs/s | other variants (ms) | NumPy over CSR |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rec.get("rows") or []:
        best = r.get("best") or {}
        variants = {v.get("name"): v for v in r.get("variants") or []}
        others = [f"{k} {_ms(variants[k].get('ms'), '')}" for k in SPH_KEY
                  if k in variants and k != best.get("name")]
        lines.append(_row([str(r.get("dim", DASH)), _n(r.get("n")), str(r.get("dtype", DASH)),
                           _f(r.get("mean_neighbors"), ".1f"), str(best.get("name", DASH)), _ms(best.get("ms")),
                           _f(best.get("pairs_per_s"), ".2e"), ", ".join(others) or DASH,
                           _ms(_get(r, "numpy_csr", "ms"))]))
    return "\n".join(lines)


def stencil_table(rec: dict, path: Path) -> str:
    if not rec.get("rows"):
        return ""
    copy = _get(rec, "copy", "GB_per_s")
    target = rec.get("target_fraction_of_copy")
    lines = [
        f"Stencil apply, {rec.get('operator', 'GFDM Laplacian')}, stored weights ({_where(rec)}; copy "
        f"{_f(copy, '.1f')} GB/s" + (f", target ≥ {target:.0%} of copy" if isinstance(target, float) else "") +
        f"; ×scipy = scipy CSR matvec time / ours; `{_rel(path)}`):",
        "",
        "| dim | N | dtype | neighbours | apply | GB/s ideal | GB/s per-access | of copy ideal | of copy per-access "
        "| SELL-32 apply (padding, of copy ideal) | scipy CSR | ×scipy |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rec.get("rows") or []:
        ours, sc = r.get("apply_s"), _get(r, "scipy", "s")
        ratio = sc / ours if isinstance(sc, (int, float)) and isinstance(ours, (int, float)) and ours else None
        lines.append(_row([str(r.get("dim", DASH)), _n(r.get("n")), str(r.get("dtype", DASH)),
                           _f(r.get("mean_neighbors"), ".1f"), _s(ours), _f(_get(r, "GB_per_s", "ideal"), ".1f"),
                           _f(_get(r, "GB_per_s", "per_access"), ".1f"), _f(_get(r, "fraction_of_copy", "ideal"), ".0%"),
                           _f(_get(r, "fraction_of_copy", "per_access"), ".0%"), _sell(r.get("sell")), _s(sc),
                           _f(ratio, ".2f")]))
    return "\n".join(lines)


def _sell(e) -> str:
    if not isinstance(e, dict):
        return DASH
    g = e.get("graph")
    graph = f"; graph {_f(_get(g, 'fraction_of_copy', 'ideal'), '.0%')}" if isinstance(g, dict) else ""
    return f"{_s(e.get('apply_s'))} (×{_f(e.get('padding'), '.2f')}, {_f(_get(e, 'fraction_of_copy', 'ideal'), '.0%')}{graph})"


def _sync_free(r, mode) -> str:
    v = (r.get("sync_free") or {}).get(mode)
    if not isinstance(v, dict):
        return DASH
    if "error" in v:
        return "failed: " + v["error"][:60]
    note = "" if mode == "deferred" or v.get("captured") else ", not captured"
    return f"{_ms(v.get('step_ms_mean'))} ({v.get('rebuilds', DASH)}{note})"


def _counts(c) -> str:
    return f"{c.get('host_reads', DASH)} / {c.get('launches', DASH)}" if isinstance(c, dict) else DASH


def _seconds_ms(timing):
    return timing["median_s"] * 1e3 if isinstance(timing, dict) and "median_s" in timing else None


def step_tables(rec: dict, path: Path) -> str:
    parts = []
    heat = rec.get("heat") or []
    if heat:
        lines = [
            f"Whole explicit steps, heat equation on GFDM stencils ({_where(rec)}; {rec.get('dtype', '')}; ms per "
            f"step; host reads / launches of one AB2 step; `{_rel(path)}`):",
            "",
            "| dim | N | Euler step | apply | update | IntegratorAB2 | CUDA graph (Euler / AB2) | host reads / launches | heat model "
            "step (host reads / launches) | heat model replayed as graphs | walls and source of t: step / replayed | "
            "one source evaluation: device / host + upload |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in heat:
            lines.append(_row([str(r.get("dim", DASH)), _n(r.get("n")), _ms(r.get("euler_ms_per_step")),
                               _ms(r.get("apply_ms_per_step")), _ms(r.get("update_ms_per_step")),
                               _ms(r.get("integrator_ms_per_step")),
                               f"{_ms(r.get('graph_ms_per_step'))} / {_ms(r.get('integrator_graph_ms_per_step'))}",
                               _counts(r.get("integrator_counts")),
                               f"{_ms(r.get('model_ms_per_step'))} ({_counts(_get(r, 'model', 'counts'))})",
                               _ms(r.get("model_graph_ms_per_step")),
                               f"{_ms(_get(r, 'model_manufactured', 'ms_per_step'))} / "
                               f"{_ms(_get(r, 'model_manufactured', 'graph_ms_per_step'))}",
                               f"{_ms(_seconds_ms(_get(r, 'model_manufactured', 'source_eval_device')))} / "
                               f"{_ms(_seconds_ms(_get(r, 'model_manufactured', 'source_eval_host')))}"]))
        parts.append("\n".join(lines))
    moving = rec.get("moving") or []
    if moving:
        lines = [
            f"Whole explicit steps, moving particles with skin-checked neighbour lists ({_where(rec)}; "
            f"{rec.get('dtype', '')}; host reads / launches per step; `{_rel(path)}`):",
            "",
            "| dim | N | step (mean) | advection | skin check | rebuild | rebuilds / steps | plain step | "
            "rebuild step | sync-free step (mean, rebuilds) | CUDA graph step (mean, rebuilds) | "
            "CUDA graph step, cell list | the same, cells of r/2 |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in moving:
            lines.append(_row([str(r.get("dim", DASH)), _n(r.get("n")), _ms(r.get("step_ms_mean")),
                               _ms(r.get("advection_ms")), _ms(r.get("skin_check_ms")), _ms(r.get("rebuild_ms")),
                               f"{r.get('rebuilds', DASH)} / {r.get('steps', DASH)}",
                               _counts(r.get("counts_no_rebuild_step")), _counts(r.get("counts_rebuild_step")),
                               _sync_free(r, "deferred"), _sync_free(r, "graph"), _sync_free(r, "graph_cells"),
                               _sync_free(r, "graph_cells2")]))
        parts.append("\n".join(lines))
    return "\n\n".join(parts)


SCALING_NAMES = {"neighbor_build": "neighbour build", "stencil_apply": "stencil apply (CSR)",
                 "stencil_apply_sell": "stencil apply (SELL-32)",
                 "sph_interaction": "SPH interaction", "list_bytes": "memory kept by the lists"}


def scaling_table(rec: dict, path: Path) -> str:
    rows = [r for r in rec.get("rows") or [] if isinstance(r, dict) and isinstance(r.get("n"), (int, float))]
    if not rows and not rec.get("slopes"):
        return ""
    lo = min(rows, key=lambda r: r["n"]) if rows else {}
    hi = max(rows, key=lambda r: r["n"]) if rows else {}
    lines = [
        f"Scaling with N ({_where(rec)}; {rec.get('dim', '')}D, {rec.get('dtype', '')}, r = "
        f"{rec.get('radius_factor')} × spacing, N = {_n(lo.get('n'))} … {_n(hi.get('n'))}; slope of log time "
        f"against log N; `{_rel(path)}`):",
        "",
        f"| component | slope, all N | slope, N ≥ 1e5 | slope, N ≥ 1e6 | time at N = {_n(lo.get('n'))} | "
        f"time at N = {_n(hi.get('n'))} |",
        "|---|---|---|---|---|---|",
    ]
    for k, v in (rec.get("slopes") or {}).items():
        v = v if isinstance(v, dict) else {}
        if k == "list_bytes":  # memory, not time
            at = [f"{r[k] / r['n']:.0f} B/particle" if isinstance(r.get(k), (int, float)) else DASH for r in (lo, hi)]
        else:
            at = [_s(_get(lo, k, "median_s")), _s(_get(hi, k, "median_s"))]
        lines.append(_row([SCALING_NAMES.get(k, k), _f(v.get("all"), ".2f"), _f(v.get("n_ge_1e5"), ".2f"),
                           _f(v.get("n_ge_1e6"), ".2f"), *at]))
    return "\n".join(lines)


def _h(h) -> str:
    """A spacing as 1/32 where 1/h is a whole number."""
    if not isinstance(h, (int, float)) or h <= 0:
        return DASH
    inv = 1 / h
    return f"1/{round(inv)}" if abs(inv - round(inv)) < 1e-6 * inv else f"{h:.4g}"


def models_tables(rec: dict, path: Path) -> str:
    records = [r for r in rec.get("records") or [] if isinstance(r, dict)]
    cases = dict(rec.get("cases") or {})
    for r in records:
        cases.setdefault(r.get("case"), None)
    parts = []
    for case, ref in cases.items():
        sel = [r for r in records if r.get("case") == case]
        if not sel:
            continue
        lines = [
            f"Model `{case}`" + (f" against {ref}" if ref else "") + f" ({_where(rec)}; finest resolution per method; "
            f"`{_rel(path)}`):",
            "",
            "| method | h | points | steps | set-up | run | max error |",
            "|---|---|---|---|---|---|---|",
        ]
        out = []
        for method in dict.fromkeys(r.get("method") for r in sel):
            mine = sorted((r for r in sel if r.get("method") == method), key=lambda r: r.get("h") or 0)
            finest = mine[0]
            shown = [finest]
            if "failed" in finest:  # also the finest run that worked, if any
                ok = next((r for r in mine if "failed" not in r), None)
                shown += [ok] if ok else []
            out += shown
        ok = sorted((r for r in out if "failed" not in r), key=lambda r: r.get("error_max", float("inf")))
        for r in ok + [r for r in out if "failed" in r]:
            h = _h(r.get("h"))
            if "failed" in r:
                lines.append(_row([str(r.get("method")), h, f"failed: {str(r['failed'])[:60]}", "", "", "", ""]))
            else:
                lines.append(_row([str(r.get("method")), h, str(r.get("points", DASH)), str(r.get("steps", DASH)),
                                   _s(r.get("setup_s")), _s(r.get("run_s")), _f(r.get("error_max"), ".2e")]))
        parts.append("\n".join(lines))
    return "\n\n".join(parts)


def poisson_table(rec: dict, path: Path) -> str:
    if not rec.get("rows"):
        return ""
    tol = rec.get("tol")
    notes = [_where(rec)]
    if rec.get("openblas_threads"):
        notes.append(f"scipy with OpenBLAS on {rec['openblas_threads']} thread(s)")
    if rec.get("problem"):
        notes.append(str(rec["problem"]))
    notes += ["Warp/scipy = time ratio, target ≤ 1.5",
              "ms/it of Warp's BiCGSTAB with stock / hooked CPU dot products", f"`{_rel(path)}`"]
    lines = [
        "Poisson solve, BiCGSTAB + Jacobi" + (f" to {tol:g}" if isinstance(tol, (int, float)) else "") +
        f", Warp against scipy ({'; '.join(notes)}):",
        "",
        "| N | nnz/row | Warp | scipy | Warp/scipy | iterations Warp / scipy | ms/it Warp / scipy | true residual | "
        "max error | ms/it stock bsr_mv | hooked bsr_mv | hooked CSR |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rec.get("rows") or []:
        w, sc, mpi = r.get("warp") or {}, r.get("scipy_bicgstab") or {}, r.get("warp_ms_per_iteration") or {}
        ratio = r.get("time_ratio_warp_over_scipy")
        if ratio is None and isinstance(w.get("time_s"), (int, float)) and sc.get("time_s"):
            ratio = w["time_s"] / sc["time_s"]
        wt = _s(w.get("time_s")) + ("" if w.get("converged", True) else " (not converged)")
        st = _s(sc.get("time_s")) + (" (time limit)" if sc.get("hit_time_limit") else "") + \
            ("" if sc.get("converged", True) else " (not converged)")
        lines.append(_row([_n(r.get("n")), _f(r.get("nnz_per_row"), ".1f"), wt, st, _f(ratio, ".2f"),
                           f"{w.get('iterations', DASH)} / {sc.get('iterations', DASH)}",
                           f"{_ms(w.get('ms_per_iteration'), '')} / {_ms(sc.get('ms_per_iteration'), '')}",
                           _f(w.get("residual"), ".1e"), _f(w.get("error_max"), ".2e"),
                           _ms(mpi.get("stock_bsr_mv")), _ms(mpi.get("hooked_bsr_mv")),
                           _ms(mpi.get("hooked_csr_threaded"))]))
    return "\n".join(lines)


def pressure_table(rec: dict, path: Path) -> str:
    rows = [r for r in rec.get("rows") or [] if isinstance(r, dict)]
    if not rows:
        return ""
    tol = rec.get("tol")
    growth = rec.get("iteration_growth_exponent") or {}
    notes = [_where(rec), f"pyamg {rec.get('pyamg', '')}", str(rec.get("problem", "")),
             "iterations, solve time (AMG set-up apart); one-minute load average per row", f"`{_rel(path)}`"]
    lines = [
        "Pressure-type Poisson solve, BiCGSTAB with Jacobi or smoothed-aggregation AMG" +
        (f" to {tol:g}" if isinstance(tol, (int, float)) else "") + f" ({'; '.join(notes)}):",
        "",
        "| N | Warp Jacobi | scipy Jacobi | Warp AMG | Warp AMG set-up | Warp AMG warm start | pyamg SA | pyamg set-up "
        "| Warp AMG theta 0 | load |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]

    def it_t(d, limit=False):
        if not isinstance(d, dict) or "iterations" not in d:
            return DASH
        cap = " (time limit)" if limit and d.get("hit_time_limit") else ""
        return f"{d['iterations']} it, {_s(d.get('time_s'))}{cap}" + ("" if d.get("converged", True) else " (not converged)")

    for r in rows:
        a, p = r.get("warp_amg") or {}, r.get("pyamg") or {}
        lines.append(_row([_n(r.get("n")), it_t(r.get("warp_jacobi")), it_t(r.get("scipy_bicgstab"), True),
                           it_t(a.get("bicgstab")), _s(a.get("setup_s")), it_t(a.get("bicgstab_warm")),
                           it_t(p.get("bicgstab")), _s(p.get("setup_s")), it_t(_get(r, "warp_amg_theta0", "bicgstab")),
                           f"{_f(r.get('loadavg_1min_start'), '.1f')}-{_f(r.get('loadavg_1min_end'), '.1f')}"]))
    if growth:
        lines += ["", "Iterations against N, fitted exponent: " +
                  ", ".join(f"{k.replace('_', ' ')} N^{v:.2f}" for k, v in sorted(growth.items())) + "."]
    return "\n".join(lines)


def fused_table(rec: dict, path: Path) -> str:
    rows = [r for r in rec.get("rows") or [] if isinstance(r, dict)]
    if not rows:
        return ""
    lines = [
        f"Fused model kernels, CSR rows against the SELL-32 copy (`operator.layout`) ({_where(rec)}; "
        f"{rec.get('dtype', '')}; jittered lattice with walls, GFDM, AB2; ms per model step; `{_rel(path)}`):",
        "",
        "| model | dim | N | neighbours | columns | layout | step | replayed | launches / host reads | SELL padding | same field as CSR |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "error" in r:
            lines.append(_row([str(r.get("model")), str(r.get("dim")), DASH, DASH, DASH, str(r.get("layout")), r["error"][:60],
                               DASH, DASH, DASH, DASH]))
            continue
        c = r.get("counts") or {}
        same = r.get("same_as_csr")
        lines.append(_row([r["model"], str(r["dim"]), _n(r["n"]), _f(r.get("mean_neighbors"), ".1f"), str(r.get("columns")),
                           r["layout"], _ms(r.get("ms_per_step")), _ms(r.get("graph_ms_per_step")),
                           f"{c.get('launches', DASH)} / {c.get('host_reads', DASH)}",
                           _f(r.get("sell_padding"), ".2f") if r.get("sell_padding") else DASH,
                           DASH if same is None else ("yes" if same else "no")]))
    return "\n".join(lines)


def operator_memory_table(rec: dict, path: Path) -> str:
    rows = [r for r in rec.get("rows") or [] if isinstance(r, dict)]
    if not rows:
        return ""
    lines = [
        f"Memory an operator keeps (`Operator.nbytes`: weights, SELL-32 copy and its indices, build positions; "
        f"exact sizes; {_where(rec)}; jittered lattice with walls, r = {rec.get('radius_factor')} h; "
        f"B per point; `{_rel(path)}`):",
        "",
        "| dim | N | dtype | method | columns | neighbours | CSR layout | SELL layout (CUDA default) | lists |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(_row([str(r.get("dim")), _n(r.get("n")), str(r.get("dtype")), str(r.get("method")), str(r.get("columns")),
                           _f(r.get("mean_neighbors"), ".1f"), _f(r.get("operator_csr_B_per_point"), ".0f"),
                           _f(r.get("operator_sell_B_per_point"), ".0f"), _f(r.get("lists_B_per_point"), ".0f")]))
    return "\n".join(lines)


def wcsph_model_table(rec: dict, path: Path) -> str:
    rows = [r for r in rec.get("rows") or [] if isinstance(r, dict)]
    if not rows:
        return ""
    sets = rows[0].get("overrides") or []
    lines = [
        f"WCSPH model, whole step of the {rec.get('scene')} scene from T = t sqrt(2 g / a) = {rows[0].get('T_start')} "
        f"(the scene's integrator: its neighbour walks, the update, neighbour maintenance with the rebuilds that "
        f"fell in the timed steps, EOS, Adami walls"
        + (f"; overrides: {', '.join(f'`{o}`' for o in sets)}" if sets else "")
        + f"; {_where(rec)}; `{_rel(path)}`); front: largest |Z/a - Z_exp/a| against Martin & Moyce (1952) up to T = 3:",
        "",
        "| a / dx | particles | pairs per particle | ms per step | particles/s | rebuilds / steps | ms per rebuild | "
        "front deviation |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(_row([str(r.get("a_over_dx")), _n(r.get("particles")), _f(r.get("pairs_per_particle"), ".1f"),
                           _f(r.get("ms_per_step"), ".3g"), _f(r.get("particles_per_s"), ".3g"),
                           f"{r.get('rebuilds_in_timed_steps')} / {r.get('steps_timed')}",
                           _f(r.get("ms_per_rebuild"), ".3g"), _f(r.get("front_max_deviation_Z_over_a"), ".3f")]))
    return "\n".join(lines)


# file pattern -> table; every device's file (*_cpu.json, *_cuda0.json, *_gpu.json) in name order
NEW_TABLES = (("sph_step_*.json", sph_step_table), ("stencil_*.json", stencil_table), ("step_*.json", step_tables),
              ("scaling_*.json", scaling_table), ("models_*.json", models_tables), ("poisson_*.json", poisson_table),
              ("pressure_cpu.json", pressure_table), ("pressure_cuda*.json", pressure_table),
              ("fused_*.json", fused_table), ("operator_memory_*.json", operator_memory_table),
              ("wcsph_model_*.json", wcsph_model_table))


# records of other cards, each rendered after the main folder's with the commit and date it ran
CARD_FOLDERS = ("h200",)


def _records(pattern: str) -> list[Path]:
    res = HERE / "results"
    return sorted(res.glob(pattern)) + [p for sub in CARD_FOLDERS for p in sorted((res / sub).glob(pattern))]


def _provenance(path: Path, rec: dict) -> str:
    """For a record of another card's folder: where it comes from (the main folder's records
    are this README's current figures; these may be older)."""
    if path.parent.name not in CARD_FOLDERS:
        return ""
    m = rec.get("machine", {})
    return f"From `{_rel(path)}` ({m.get('device_name')}, commit {m.get('commit')}, {str(m.get('date', ''))[:16]}):\n\n"


def render() -> str:
    parts = []
    for path in _records("neighbors_*.json"):
        rec = json.loads(path.read_text())
        parts.append(_provenance(path, rec) + neighbors_table(rec, path))
    for path in _records("advection_*.json"):
        parts.append(advection_table(json.loads(path.read_text())))
    for path in _records("operators_*.json"):
        parts.append(operators_table(json.loads(path.read_text())))
    for pattern, table in NEW_TABLES:
        for path in _records(pattern):
            try:
                rec = json.loads(path.read_text())
                text = table(rec, path)
                text = _provenance(path, rec) + text if text else text
            except (OSError, ValueError, TypeError, KeyError, AttributeError) as e:  # a malformed record: say so
                text = f"(`{_rel(path)}` not rendered: {type(e).__name__}: {e})"
            if text:
                parts.append(text)
    return "\n\n".join(parts)


HEAD_START, HEAD_END = "<!-- headline:start -->", "<!-- headline:end -->"


def _load(name: str):
    path = HERE / "results" / name
    return (json.loads(path.read_text()), path) if path.exists() else (None, path)


def headline() -> str:
    """The README's headline figures, each from its results file (named beside it)."""
    out = []
    rec, path = _load("outputs_default.json")
    if rec:
        s = rec["summary"]
        err = s.get("return_error_max")
        usd = sum(v for k, v in rec["bytes"].items() if k not in ("run.h5", "run.xdmf"))
        out.append(f"- Default scene (`pntwrks run`): {rec['points']:,} tracers, {s['steps']} AB2 steps, "
                   f"{rec['frames']} frames in {rec['wall_s']:.0f} s on {rec['machine'].get('cpu_cores_usable')} CPU "
                   f"cores; particles return to within {err:.2g} m of their start (exact: 0) after the flow "
                   f"reverses; it writes {rec['bytes']['run.h5'] / 1e6:.0f} MB of HDF5 and {usd / 1e6:.0f} MB of USD "
                   f"({rec['usd_bytes_per_point_frame']:.1f} B per point per frame; `{_rel(path)}`).")
    rec, path = _load("cold_start_cpu.json")
    if rec:
        c, w = rec["cold"], rec["warm"]
        what = "the default scene" if rec.get("scene") in (None, "default") else f"scene {rec['scene']}"
        steps = f", {rec['max_steps']} steps" if rec.get("max_steps") else ""
        out.append(f"- First run of {what}{steps} on the CPU: {c['wall_s']:.0f} s with an empty kernel cache "
                   f"({c['modules_compiled']} modules compiled, each once, in {c['compile_ms'] / 1e3:.0f} s), "
                   f"{w['wall_s']:.0f} s once cached (`{_rel(path)}`).")
    rec, path = _load("neighbors_cpu.json")
    gpu, gpath = _load("neighbors_cuda0.json")
    if rec and gpu:
        c = next(r for r in rec["rows"] if r["dim"] == 2 and r["n"] == 10**6)
        g = next(r for r in gpu["rows"] if r["dim"] == 3 and r["n"] == 10**6)
        out.append(f"- Neighbour lists of 1e6 points: 2D in {c['ours']['build']['median_s'] * 1e3:.0f} ms on 2 CPU "
                   f"cores ({c['build_speedup']:.0f}x scipy's cKDTree on both), 3D in "
                   f"{g['ours']['build']['median_s'] * 1e3:.1f} ms on an {gpu['machine'].get('device_name')} "
                   f"({g['ours']['pairs_per_s']:.2g} pairs/s; `{_rel(path)}`, `{_rel(gpath)}`).")
    rec, path = _load("sph_step_cuda0.json")
    if rec:
        row = next((r for r in rec["rows"] if r["dim"] == 3 and r["n"] == 10**6 and r["dtype"] == "float32"), None)
        if row:
            best = min(row["variants"], key=lambda v: v["ms"])
            out.append(f"- WCSPH fluid-fluid interaction (continuity + momentum), 3D, 1e6 particles, float32: "
                       f"{best['ms']:.2f} ms per step on an {rec['machine'].get('device_name')} "
                       f"({best['pairs_per_s']:.2g} pairs/s; `{_rel(path)}`).")
    rec, path = _load("navier_stokes_cpu.json")
    if rec:
        peer = rec["peer"]
        best = {}
        for r in rec["taylor_green"]:  # per point set, the fastest run at or below the peer's error
            if r["max_error_speed_decay"] <= peer["max_error_decay"] and (
                    r["method"] not in best or r["total_s"] < best[r["method"]]["total_s"]):
                best[r["method"]] = r
        if best:
            runs = "; ".join(f"{r['max_error_speed_decay'] * 100:.2f} % in {r['total_s']:.1f} s on a {r['method']} "
                             f"{r['n_side']}x{r['n_side']} set" for r in best.values())
            sph, spath = _load("taylor_green_sph_cpu.json")
            moving = ""
            if sph:
                r = max(sph["rows"], key=lambda r: r["n"])
                moving = (f"; WCSPH on moving particles ({r['n']}x{r['n']}): {r['max_speed_decay_error'] * 100:.1f} % "
                          f"in {r['run_s']:.0f} s, {r['kinetic_energy_decay_error'] * 100:.1f} % in the kinetic energy (`{_rel(spath)}`)")
            lag, lpath = _load("lagrangian_ns_cpu.json")
            if lag:
                fits = [r for r in lag["taylor_green"] if r["max_error_speed_decay"] <= peer["max_error_decay"]]
                if fits:
                    r = min(fits, key=lambda r: r["total_s"])
                    moving = (f"; the projection on moving particles (`lagrangian_ns`, {r['n_side']}x{r['n_side']}): "
                              f"{r['max_error_speed_decay'] * 100:.2f} % in {r['total_s']:.0f} s (`{_rel(lpath)}`)" + moving)
            out.append(f"- Taylor-Green vortex, Re 100, to t = 2 on 2 CPU cores, largest error in the decay of max |U|: "
                       f"incompressible projection on fixed points {runs} (`{_rel(path)}`){moving}. The peer, "
                       f"{peer['tool']} on {peer['particles']} particles: {peer['max_error_decay'] * 100:.2f} % in "
                       f"{peer['seconds']:.0f} s on this machine ({peer['source'].split(' (')[0]}, not re-run here).")
    rec, path = _load("navier_stokes_cuda0.json")
    if rec is None or rec.get("kernel_load_s") is None:  # the newest run that timed the kernel loads apart
        rec, path = _load("h200/navier_stokes_h200.json")
    lag, lpath = _load("lagrangian_ns_cuda0.json")
    if rec and lag and rec.get("kernel_load_s") is not None:
        peer = rec["peer"]
        fits = [r for r in rec["taylor_green"] if r["max_error_speed_decay"] <= peer["max_error_decay"]]
        lfits = [r for r in lag["taylor_green"] if r["max_error_speed_decay"] <= peer["max_error_decay"]]
        if fits and lfits:
            load = rec["kernel_load_s"]  # once per process: counted in the comparison with the peer
            r = min(fits, key=lambda r: r["total_s"])
            q = min(lfits, key=lambda r: r["total_s"])
            out.append(f"- The same Taylor-Green runs on a GPU: fixed points {r['max_error_speed_decay'] * 100:.2f} % in "
                       f"{r['total_s']:.1f} s + {load:.1f} s to load the kernels ({r['method']} {r['n_side']}x{r['n_side']}, "
                       f"{peer['seconds'] / (r['total_s'] + load):.0f}x faster than the peer, on an "
                       f"{rec['machine'].get('device_name')}; `{_rel(path)}`); moving particles (`lagrangian_ns`, "
                       f"{q['n_side']}x{q['n_side']}): {q['max_error_speed_decay'] * 100:.2f} % in {q['total_s']:.0f} s "
                       f"on an {lag['machine'].get('device_name')} (`{_rel(lpath)}`).")
    fast, fpath = _load("h200/wcsph_model_3d_62_verlet_fast_725291f_h200.json")
    kdk, kpath = _load("h200/wcsph_model_3d_62_725291f_h200.json")
    if fast and kdk:
        f, k = fast["rows"][0], kdk["rows"][0]
        out.append(f"- WCSPH 3D dam break, {f['particles']:,} particles ({f['fluid_particles']:,} fluid), a whole step "
                   f"with the list rebuilds amortised, on an {fast['machine'].get('device_name')} (tree "
                   f"{fast['machine'].get('commit')}): {f['ms_per_step']:.2f} ms "
                   f"with the Verlet scheme, Fourtakas diffusion and fast math (the `dam_break_3d` scene), "
                   f"{k['ms_per_step']:.2f} ms with the model's default kick-drift-kick and Antuono diffusion "
                   f"(`{_rel(fpath)}`, `{_rel(kpath)}`).")
    rec, path = _load("pressure_cpu.json")
    if rec:
        row = max(rec["rows"], key=lambda r: r["n"])
        a, sc = row.get("warp_amg"), row.get("scipy_bicgstab") or {}
        if a:
            ref = (f"; scipy's Jacobi-BiCGSTAB on the same matrix: {sc['iterations']} iterations in {sc['time_s']:.0f} s"
                   + (f", stopped at relative residual {sc['residual']:.1e}" if not sc.get("converged") else "")
                   if "iterations" in sc else "")
            out.append(f"- Pressure Poisson (2D GFDM, {row['n']:,} points, rtol 1e-8) on 2 CPU cores: "
                       f"{a['bicgstab']['iterations']} BiCGSTAB iterations with the smoothed-aggregation AMG, "
                       f"{a['bicgstab']['time_s']:.1f} s after a {a['setup_s']:.0f} s set-up{ref} (`{_rel(path)}`).")
    return "\n".join(out)


def _replace(src: str, start: str, end: str, text: str) -> str:
    block = f"{start}\n{text}\n{end}"
    return re.sub(re.escape(start) + ".*?" + re.escape(end), lambda _: block, src, flags=re.S)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--write", action="store_true",
                    help="replace the tables in docs/benchmarks.md and the headline figures in README.md")
    args = ap.parse_args()
    text, head = render(), headline()
    if args.write:
        page = HERE.parent / "docs" / "benchmarks.md"
        page.write_text(_replace(page.read_text(), START, END, text))
        readme = HERE.parent / "README.md"
        readme.write_text(_replace(readme.read_text(), HEAD_START, HEAD_END, head))
    print(head + "\n\n" + text)


if __name__ == "__main__":
    main()
