"""The ``pntwrks`` command line.

    pntwrks run [SCENE] [--device cpu|cuda:0] [--out DIR] [--dtype float32|float64] [--max-steps N]
    pntwrks run --restart OUT/run.h5 [--max-steps N]
    pntwrks validate SCENE [--device cpu|cuda:0] [--dtype float32|float64]
    pntwrks scenes
    pntwrks info

``validate`` builds what ``run`` builds (particles, model, time step) without stepping or
writing, so it refuses exactly what ``run`` would refuse before its first step. Every error is
one line on stderr, ``pntwrks: error: <Type>: <message>``, and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys

from . import __version__
from .errors import PntwrksError

__all__ = ["main"]


def _cmd_run(args) -> int:
    from .scene import load_scene
    from .simulation import Simulation

    if args.restart:
        sim = Simulation.restart(args.restart, device=args.device, progress=not args.quiet)
        if args.max_steps is not None:  # this many more steps, not a total counted from the first run's start
            sim.scene.time.max_steps = sim.step_index + args.max_steps
        run = sim.resume
    else:
        scene = load_scene(args.scene)
        if args.max_steps is not None:
            scene.time.max_steps = args.max_steps
        sim = Simulation(scene, device=args.device, dtype=args.dtype, out=args.out, progress=not args.quiet)
        run = sim.run
    p = sim.particles
    print(f"pntwrks {__version__}: scene {sim.scene.scene.name!r}, {p.n} particles ({p.dim}D, "
          f"{sim.scene.scene.dtype}) on {sim.device}, dt = {sim.dt:.4g} s, output in {sim.out_dir}", file=sys.stderr)
    summary = run()
    print(json.dumps(summary, indent=2))
    return 0


def _cmd_validate(args) -> int:
    from .scene import load_scene
    from .simulation import Simulation

    scene = load_scene(args.scene)
    sim = Simulation(scene, device=args.device, dtype=args.dtype, progress=False)  # builds, never steps or writes
    sc = sim.scene.scene
    steps = sim.scene.output.frames * sim.steps_per_frame
    print(f"{args.scene}: valid ({sc.model}, {sc.dim}D, {sc.dtype}, {sim.particles.n} particles on {sim.device}, "
          f"dt = {sim.dt:.4g} s, {steps} steps)")
    return 0


def _cmd_scenes(args) -> int:
    from .scene import DEFAULT_SCENE, builtin_scenes

    for name, path in sorted(builtin_scenes().items()):
        print(f"{name}{' (default)' if name == DEFAULT_SCENE else ''}: {path}")
    return 0


def _cmd_info(args) -> int:
    from .runtime import cpu_threads, init

    init()
    import warp as wp

    print(f"pntwrks_warp {__version__}")
    print(f"warp {wp.__version__}")
    for d in wp.get_devices():
        extra = ""
        if d.is_cuda:
            extra = f", {d.total_memory / 2**30:.1f} GiB, sm_{d.arch}"
        print(f"device {d}: {d.name}{extra}")
    print(f"cpu threads used for CPU launches: {cpu_threads()}")
    return 0


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line and exit status 2, like every other error of the CLI."""

    def error(self, message):
        self.exit(2, f"pntwrks: error: {message} (see {self.prog} --help)\n")


def _steps(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number of steps, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {n}")
    return n


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="pntwrks", description="Meshfree PDE solvers on points and particles (NVIDIA Warp)")
    ap.add_argument("--version", action="version", version=f"pntwrks_warp {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a scene (default: the built-in default scene)")
    run.add_argument("scene", nargs="?", default=None, help="scene TOML file or built-in scene name")
    run.add_argument("--device", default=None, help="cpu, cuda or cuda:N (default: the scene's, else CUDA if present)")
    run.add_argument("--out", default=None, help="output folder (default: the scene's output.dir)")
    run.add_argument("--dtype", default=None, choices=("float32", "float64"), help="override the scene's precision")
    run.add_argument("--restart", default=None, metavar="RUN_H5", help="continue a run from the last frame of its HDF5 file")
    run.add_argument("--max-steps", type=_steps, default=None,
                     help="stop after this many steps (>= 1; with --restart: this many more steps)")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=_cmd_run)
    val = sub.add_parser("validate", help="check a scene file: build what run builds, without stepping or writing")
    val.add_argument("scene")
    val.add_argument("--device", default=None, help="as for run")
    val.add_argument("--dtype", default=None, choices=("float32", "float64"), help="as for run")
    val.set_defaults(func=_cmd_validate)
    sub.add_parser("scenes", help="list the built-in scenes").set_defaults(func=_cmd_scenes)
    sub.add_parser("info", help="Warp version and devices").set_defaults(func=_cmd_info)
    return ap


def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as e:  # usage errors (one line, see _Parser), --help, --version
        return e.code if isinstance(e.code, int) else 2
    try:
        return args.func(args)
    except (PntwrksError, OSError) as e:  # OSError: a file system refusing what the library did not foresee
        print(f"pntwrks: error: {type(e).__name__}: {' '.join(str(e).split())}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
