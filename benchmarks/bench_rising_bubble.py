"""Rising bubble, Hysing et al. (2009) case 1 or 2, and the 3D test case 1 of Adelsberger et al.
(2014), on moving particles (scenes ``rising_bubble``, ``rising_bubble_case2``, ``rising_bubble_3d``,
model lagrangian_ns): run time against the relative error of max V_c, y_c(3) and min circularity
(case 1: reference TP2D 1/h = 320; case 2: the digitised TP2D curves, its first and second V_c
maxima and y_c(3), no circularity reference; 3d: the mean of the DROPS and NaSt3DGPF series, max
V_c and z_c(3), and the largest V_c and z_c differences from NaSt3DGPF's curve; the sphericity is
recorded, its reference is NaSt3DGPF's 0.9596; ``tests/two_phase_references.py``) at several
resolutions. Records, does not assert; a run that fails is recorded with its error. The case and
its sampling: ``tests/rising_bubble.py``.

    PYTHONPATH=$PWD python3 benchmarks/bench_rising_bubble.py [--case 1|2|3d] [--inv-h 20 30 40 60]
        [--viscosity explicit|implicit|auto] [--viscous-theta 0.5]

Case 1 writes ``results/rising_bubble_cpu.json``, case 2 ``results/rising_bubble_case2_cpu.json``,
3d ``results/rising_bubble_3d_cpu.json`` (default 1/h = 8, 12, 16); with ``--viscosity`` other than
explicit (``physics.viscosity``, the semi-implicit viscous step) the name takes ``_implicit`` (or
``_auto``) and, with ``--viscous-theta`` other than 0.5, ``_theta<value>`` (and, with ``--dt``,
``_dt<value>``) before ``_cpu`` (``--device cuda:0``: ``_cuda0``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))

from common import RESULTS, machine, write_json  # noqa: E402
from rising_bubble import run_bubble  # noqa: E402
from two_phase_references import ADELSBERGER_2014, HYSING_2009  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", choices=("1", "2", "3d"), default="1")
    ap.add_argument("--inv-h", type=int, nargs="+", default=None, help="default 20 30 40 (3d: 8 12 16)")
    ap.add_argument("--t-end", type=float, default=3.0)
    ap.add_argument("--out", default=str(RESULTS))
    ap.add_argument("--viscosity", choices=("explicit", "implicit", "auto"), default="explicit",
                    help="physics.viscosity (implicit: no viscous dt limit; case 2's dt is that limit explicitly)")
    ap.add_argument("--viscous-theta", type=float, default=0.5, help="physics.viscous_theta (with --viscosity)")
    ap.add_argument("--dt", type=float, default=None, help="time.dt [s] (default from the stability limits)")
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    physics = {} if args.viscosity == "explicit" else {"viscosity": args.viscosity}
    if args.viscous_theta != 0.5:
        physics["viscous_theta"] = args.viscous_theta
    case = args.case if args.case == "3d" else int(args.case)
    inv_h = args.inv_h or ([8, 12, 16] if case == "3d" else [20, 30, 40])
    ref = ADELSBERGER_2014 if case == "3d" else HYSING_2009
    record = {"machine": machine(args.device), "case": case, "physics": physics, "reference": ref, "runs": []}
    for n in inv_h:
        try:
            r = run_bubble(1.0 / n, args.t_end, case=case, dt=args.dt, device=args.device, **physics)
        except Exception as e:  # what fails at which resolution is a result
            r = {"h": 1.0 / n, "inv_h": n, "case": case, "error": f"{type(e).__name__}: {e}"[:600]}
        print({k: v for k, v in r.items() if k not in ("series", "curve_error")}, flush=True)
        record["runs"].append(r)
        name = {1: "rising_bubble", 2: "rising_bubble_case2", "3d": "rising_bubble_3d"}[case]
        if args.viscosity != "explicit":
            name += f"_{args.viscosity}" + (f"_theta{args.viscous_theta:g}" if args.viscous_theta != 0.5 else "")
        if args.dt is not None:
            name += f"_dt{args.dt:g}"
        name += "_" + args.device.replace(":", "")
        path = write_json(name, record, Path(args.out))  # kept if a later run is stopped
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
