"""Print the README's benchmark tables (Markdown) from the JSON records in benchmarks/results/.

    python benchmarks/summarize.py [--write]     # --write replaces the table in README.md
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

HERE = Path(__file__).resolve().parent
START, END = "<!-- bench:start -->", "<!-- bench:end -->"


def neighbors_table(rec: dict) -> str:
    m = rec["machine"]
    dev = m.get("device_name") or m.get("device")
    where = f"{m.get('cpu')}, {rec.get('cpu_threads')} threads" if m.get("device") == "cpu" else dev
    lines = [
        f"Neighbour lists ({where}; Warp {m['warp']}, {rec['dtype']}, uniform random points, "
        f"r = {rec['radius_factor']} h; medians; `benchmarks/results/neighbors_{m.get('device', 'cpu').replace(':', '')}.json`):",
        "",
        "| dim | N | neighbours | CSR build | pairs/s | kernel sum | cKDTree lists→CSR | ×build | cKDTree count only | ×count | ×sum |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rec["rows"]:
        o = r["ours"]
        c = r.get("ckdtree")
        cells = [str(r["dim"]), f"{r['n']:.0e}".replace("e+0", "e"), f"{o['mean_neighbors']:.1f}",
                 f"{o['build']['median_s'] * 1e3:.1f} ms", f"{o['pairs_per_s']:.2e}",
                 f"{o['kernel_sum']['median_s'] * 1e3:.2f} ms"]
        if c:
            cells += [f"{c['build_csr']['median_s'] * 1e3:.0f} ms", f"{r['build_speedup']:.1f}",
                      f"{c['count_only']['median_s'] * 1e3:.0f} ms", f"{r['count_only_ratio']:.1f}",
                      f"{r['kernel_sum_speedup']:.1f}"]
        else:
            cells += ["—"] * 5
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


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


def render() -> str:
    parts = []
    for path in sorted((HERE / "results").glob("neighbors_*.json")):
        parts.append(neighbors_table(json.loads(path.read_text())))
    for path in sorted((HERE / "results").glob("advection_*.json")):
        parts.append(advection_table(json.loads(path.read_text())))
    for path in sorted((HERE / "results").glob("operators_*.json")):
        parts.append(operators_table(json.loads(path.read_text())))
    return "\n\n".join(parts)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--write", action="store_true", help="replace the table between the markers in README.md")
    args = ap.parse_args()
    text = render()
    if args.write:
        readme = HERE.parent / "README.md"
        src = readme.read_text()
        block = f"{START}\n{text}\n{END}"
        src = re.sub(re.escape(START) + ".*?" + re.escape(END), lambda _: block, src, flags=re.S)
        readme.write_text(src)
    print(text)


if __name__ == "__main__":
    main()
