"""Static droplet (2D) on moving particles: the Laplace pressure jump against Young-Laplace
sigma / R and the spurious current as a capillary number Ca = mu_0 max|U| / sigma, at density
ratios 1, 10, 1000 and R/h = 5, 10, 20, to a fixed time; and, at ratio 10, the discrete forms
compared (``physics.surface_force`` balanced / csf, ``physics.pressure_gradient`` pairwise /
local). The case and its measures: ``tests/static_droplet.py`` (scene ``static_droplet``: R =
0.25 in the periodic unit box, sigma = 1, nu = 0.01 in both phases, rho_0 = 1 outside).
Records, does not assert; a run that fails is recorded with its error.

    PYTHONPATH=$PWD python3 benchmarks/bench_static_droplet.py [--quick] [--t-end 0.25]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))

from common import RESULTS, machine, write_json  # noqa: E402
from static_droplet import run_droplet  # noqa: E402


def _run(h, ratio, t_end, **physics):
    try:
        r = run_droplet(h, [1.0, ratio], t_end, **physics)
    except Exception as e:  # recorded: what fails at which ratio and resolution is a result
        r = {"h": h, "R_over_h": 0.25 / h, "densities": [1.0, ratio], "error": f"{type(e).__name__}: {e}"[:500],
             **{f"physics_{k}": v for k, v in physics.items()}}
    keys = ("R_over_h", "densities", "steps", "jump_rel_error", "capillary_number", "max_displacement_h", "step_ms", "error")
    print({k: (round(v, 5) if isinstance(v, float) else v) for k, v in r.items() if k in keys}, flush=True)
    return r


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="R/h = 5 and 10 only")
    ap.add_argument("--t-end", type=float, default=0.25)
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args()
    hs = (1 / 20, 1 / 40) if args.quick else (1 / 20, 1 / 40, 1 / 80)
    record = {"machine": machine("cpu"), "t_end": args.t_end, "reference": "Young-Laplace p_in - p_out = sigma / R",
              "runs": [], "forms": []}
    for ratio in (1.0, 10.0, 1000.0):
        for h in hs:
            record["runs"].append(_run(h, ratio, args.t_end))
            write_json("static_droplet_cpu", record, Path(args.out))  # kept if a later run is stopped
    for form in ({"surface_force": "csf", "pressure_gradient": "local"}, {"surface_force": "csf"},
                 {"pressure_gradient": "local"}):
        for h in hs[:2]:
            record["forms"].append(_run(h, 10.0, args.t_end, **form))
    path = write_json("static_droplet_cpu", record, Path(args.out))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
