"""The ``pntwrks`` command line.

    pntwrks run [SCENE] [--device cpu|cuda:0] [--out DIR] [--dtype float32|float64] [--max-steps N]
                [--set KEY=VALUE ...]
    pntwrks run --restart OUT/run.h5 [--frame K] [--max-steps N]
    mpiexec -n R pntwrks run SCENE [...]    (one rank per process: pntwrks_warp.decomposition)
    pntwrks validate SCENE [--device cpu|cuda:0] [--dtype float32|float64] [--set KEY=VALUE ...]
    pntwrks plot OUT
    pntwrks scenes
    pntwrks info

``validate`` builds what ``run`` builds (particles, model, time step) without stepping or
writing, so it refuses exactly what ``run`` would refuse before its first step. Every error is
one line on stderr, ``pntwrks: error: <Type>: <message>``, and exit status 2.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import sys
import warnings

from . import __version__
from .errors import InvalidInputError, PntwrksError

__all__ = ["main"]


def _cmd_run(args) -> int:
    from .scene import load_scene
    from .simulation import Simulation
    from .transport import under_mpi

    if under_mpi():
        return _cmd_run_mpi(args)
    if args.restart:
        if args.scene is not None or args.set:
            what = f"a scene ({args.scene!r})" if args.scene is not None else "--set"
            raise InvalidInputError(f"give either {what} or --restart, not both: a restart continues the run's own scene")
        sim = Simulation.restart(args.restart, frame=-1 if args.frame is None else args.frame, device=args.device, progress=not args.quiet,
                                 max_steps=args.max_steps)
        for note in sim.notes:
            print(f"pntwrks: note: {note}", file=sys.stderr)
        run = sim.resume
    else:
        if args.frame is not None:
            raise InvalidInputError("--frame picks the frame a --restart continues from: it needs --restart")
        scene = load_scene(args.scene, args.set)
        if args.max_steps is not None:
            scene.time.max_steps = args.max_steps
        sim = Simulation(scene, device=args.device, dtype=args.dtype, out=args.out, progress=not args.quiet)
        run = sim.run
    p = sim.particles
    print(f"pntwrks {__version__}: scene {sim.scene.scene.name!r}, {p.n} particles ({p.dim}D, "
          f"{sim.scene.scene.dtype}) on {sim.device}, dt = {sim.dt:.4g} s, output in {sim.out_dir}", file=sys.stderr)
    ctrl_c = _CtrlC()
    sim.stop_requested = ctrl_c.requested
    previous = signal.signal(signal.SIGINT, ctrl_c)
    try:
        summary = run()
    except KeyboardInterrupt:  # Ctrl-C: the frames written are kept (the writers close on the way out)
        print(f"\npntwrks: interrupted at step {sim.step_index} (t = {sim.model.t:.6g} s); {_continue_hint(sim)}",
              file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGINT, previous)
    print(json.dumps(summary, indent=2))
    return 0


def _cmd_run_mpi(args) -> int:
    """``mpiexec -n R pntwrks run SCENE``: one rank per process (DecomposedSimulation over MPI);
    rank 0 prints and writes, the others step and take part in the exchanges and gathers."""
    from .decomposition import DecomposedSimulation, _all_ranks, _check_supported
    from .scene import load_scene

    if args.restart:
        if args.scene is not None or args.set:
            what = f"a scene ({args.scene!r})" if args.scene is not None else "--set"
            raise _all_ranks(InvalidInputError(f"give either {what} or --restart, not both: a restart continues the "
                                               "run's own scene"))
        sim = DecomposedSimulation.restart(args.restart, frame=-1 if args.frame is None else args.frame,
                                           devices=args.device, progress=not args.quiet, max_steps=args.max_steps,
                                           transport="mpi")
        if sim.model.transport.is_root:
            for note in sim.notes:
                print(f"pntwrks: note: {note}", file=sys.stderr)
    else:
        if args.frame is not None:
            raise _all_ranks(InvalidInputError("--frame picks the frame a --restart continues from: it needs "
                                               "--restart"))
        try:  # the same on every rank: each ends with the message, no abort
            scene = load_scene(args.scene, args.set)
            _check_supported(scene)
        except PntwrksError as e:
            raise _all_ranks(e) from None
        if args.max_steps is not None:
            scene.time.max_steps = args.max_steps
        sim = DecomposedSimulation(scene, devices=args.device, dtype=args.dtype, out=args.out,
                                   progress=not args.quiet, transport="mpi")
    root = sim.model.transport.is_root
    if root:
        p = sim.particles
        print(f"pntwrks {__version__}: scene {sim.scene.scene.name!r}, {p.n} particles ({p.dim}D, "
              f"{sim.scene.scene.dtype}) on {sim.model.transport.size} MPI ranks "
              f"({', '.join(sim.model.rank_devices)}), "
              f"dt = {sim.dt:.4g} s, output in {sim.out_dir}", file=sys.stderr)
    summary = sim.run()
    if root:
        print(json.dumps(summary, indent=2))
    return 0


def _main_mpi(args) -> int:
    """A command under an MPI launcher with several processes: an error that every rank raised
    at the same point (a scene refused the same way, a blow-up found by the collective check)
    ends every rank with its message and status 2; an error of one rank alone (or Ctrl-C)
    prints its message and aborts the whole job, so no rank waits forever for it."""
    from .transport import mpi_comm

    comm = mpi_comm()
    who = f"rank {comm.Get_rank()} of {comm.Get_size()}"
    try:
        return args.func(args)
    except BaseException as e:  # noqa: BLE001 - every error ends the job; reported below
        message = " ".join(str(e).split()) or repr(e)
        print(f"pntwrks: error ({who}): {type(e).__name__}: {message}", file=sys.stderr, flush=True)
        if getattr(e, "all_ranks", False):
            return 2
        sys.stdout.flush()
        comm.Abort(130 if isinstance(e, KeyboardInterrupt) else 2)
        return 2  # pragma: no cover - Abort does not return


class _CtrlC:
    """SIGINT during a run: the first asks the run to stop after the step it is in (raised where
    Python would raise it, a KeyboardInterrupt can land in a weak-reference callback and be
    swallowed, and the run goes on); a second one stops at once."""

    def __init__(self):
        self.hit = False

    def __call__(self, signum, frame):
        if self.hit:
            raise KeyboardInterrupt
        self.hit = True

    def requested(self) -> bool:
        return self.hit


def _continue_hint(sim) -> str:
    h5 = sim.out_dir / "run.h5"
    if not (sim.scene.output.hdf5 and h5.exists()):
        return "no HDF5 output to continue from (output.hdf5 = false)"
    return f"the frames written are kept; continue with: pntwrks run --restart {h5}"


def _cmd_validate(args) -> int:
    from .scene import load_scene
    from .simulation import Simulation

    scene = load_scene(args.scene, args.set)
    sim = Simulation(scene, device=args.device, dtype=args.dtype, progress=False)  # builds, never steps or writes
    sc = sim.scene.scene
    steps = sim.scene.output.frames * sim.steps_per_frame
    print(f"{args.scene}: valid ({sc.model}, {sc.dim}D, {sc.dtype}, {sim.particles.n} particles on {sim.device}, "
          f"dt = {sim.dt:.4g} s, {steps} steps)")
    return 0


def _cmd_plot(args) -> int:
    from .plot import plot_run

    for path in plot_run(args.out):
        print(path)
    return 0


def _cmd_scenes(args) -> int:
    from .scene import DEFAULT_SCENE, builtin_scenes, load_scene

    scenes = sorted(builtin_scenes().items())
    width = max(len(name) for name, _ in scenes)
    for name, path in scenes:
        info = load_scene(path).scene
        about = info.description or info.name
        print(f"{name:<{width}}  {about}{' [default]' if name == DEFAULT_SCENE else ''}")
    print(f"\n(files in {scenes[0][1].parent}; run one with: pntwrks run NAME, or copy it and edit)")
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
    run.add_argument("--frame", type=int, default=None,
                     help="with --restart: the frame to continue from (default the last; later frames are dropped)")
    run.add_argument("--max-steps", type=_steps, default=None,
                     help="stop after this many steps (>= 1; counted from the run's start, also with --restart)")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scene key, checked like the file (e.g. --set physics.diffusivity=0.2 "
                          "--set particles.spacing=0.02); repeatable")
    run.set_defaults(func=_cmd_run)
    val = sub.add_parser("validate", help="check a scene file: build what run builds, without stepping or writing")
    val.add_argument("scene")
    val.add_argument("--device", default=None, help="as for run")
    val.add_argument("--dtype", default=None, choices=("float32", "float64"), help="as for run")
    val.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="as for run")
    val.set_defaults(func=_cmd_validate)
    plot = sub.add_parser("plot", help="draw a run's diagnostics.jsonl and summary.json as PNGs (needs matplotlib)")
    plot.add_argument("out", help="the run's output folder")
    plot.set_defaults(func=_cmd_plot)
    sub.add_parser("scenes", help="list the built-in scenes").set_defaults(func=_cmd_scenes)
    sub.add_parser("info", help="Warp version and devices").set_defaults(func=_cmd_info)
    return ap


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"pntwrks: warning: {message}", file=sys.stderr)


def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as e:  # usage errors (one line, see _Parser), --help, --version
        return e.code if isinstance(e.code, int) else 2
    warnings.showwarning = _show_warning  # one line, not the source location
    from .transport import under_mpi

    if args.command == "run" and under_mpi():
        return _main_mpi(args)
    try:
        return args.func(args)
    except KeyboardInterrupt:  # Ctrl-C before a run started (compiling, building)
        print("\npntwrks: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (pntwrks scenes | head): nothing more to say
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except (PntwrksError, OSError) as e:  # OSError: a file system refusing what the library did not foresee
        message = " ".join(str(e).split())  # one line, whatever the libraries' texts hold
        print(f"pntwrks: error: {type(e).__name__}: {message}", file=sys.stderr)
        from .writers import hdf5_failed

        if hdf5_failed():  # HDF5 failed mid-write and may crash while the process exits: leave now
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(2)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
