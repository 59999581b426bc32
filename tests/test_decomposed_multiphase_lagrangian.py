"""Several phases of ``lagrangian_ns`` (``physics.densities``) decomposed over ranks
(pntwrks_warp.decomposed_lagrangian): the rising bubble (Hysing et al. 2009 case 1) and the static
droplet, coarsened, on thread ranks and 2 MPI processes against the one-process run.

Reference: the one-process run itself. The ranks start from its initial projection and take its
dt; their pressure solves are distributed, so the runs agree to the solver tolerance
(physics.tol = 1e-10 here), not to round-off, and the bounds are a few times the measured
differences. What decides the interface is the one process's: the interface geometry (colour
smoothing, gradient, curvature) refreshes the halo after each of its neighbour passes, the
phases of the whole set decide the interface shift, the reference density and the surface
tension, and the benchmark diagnostics (centroid, rise velocity, circularity) come from the
gathered set. Dropping the refreshes is far outside the bounds
(test_the_interface_halo_refreshes_are_needed)."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from pntwrks_warp.decomposition import DecomposedSimulation
from pntwrks_warp.scene import load_scene
from pntwrks_warp.simulation import Simulation
from pntwrks_warp.writers import read_frame

sys.path.insert(0, str(Path(__file__).parent))
from test_decomposed_lagrangian import _decomposed  # noqa: E402  (built-in scenes: its _scene is load_scene)

BASE = ["time.t_end=100", "output.frames=2", "output.png=false", "output.usd=false", "physics.tol=1e-10"]
# 20 x 40 particles (R/h = 5), 20 steps: particles move up to 1.3 spacings, so the set is split
# again; on 3 ranks the cut at y ~ 0.67 crosses the bubble's top
BUBBLE = BASE + ["particles.spacing=0.05", "time.max_steps=20"]
# 20 x 20 periodic particles (R/h = 5), 15 steps at rest: the Laplace pressure and its spurious currents
DROPLET = BASE + ["particles.spacing=0.05", "time.max_steps=15"]


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    """One-process runs, cached by (scene, sets)."""
    root, runs = tmp_path_factory.mktemp("multiphase_single"), {}

    def run(name, sets):
        key = (name, tuple(sets))
        if key not in runs:
            out = root / f"run{len(runs)}"
            runs[key] = (out, Simulation(load_scene(name, sets), out=out, progress=False).run())
        return runs[key]

    return run


def _compare(a: Path, b: Path, steps: int):
    """Positions [m], each field's largest difference relative to its largest value (last frames),
    and the largest difference of the benchmark diagnostics of the last frame relative to their
    size (centroid, rise velocity, circularity, area)."""
    fa, fb = read_frame(a / "run.h5"), read_frame(b / "run.h5")
    assert fa.step == fb.step == steps and sorted(fa.fields) == sorted(fb.fields)
    rel = {k: float(np.abs(fa.fields[k] - fb.fields[k]).max() / max(np.abs(fa.fields[k]).max(), 1e-300))
           for k in fa.fields if k != "tags"}
    da, db = ([json.loads(line) for line in (p / "diagnostics.jsonl").read_text().splitlines()] for p in (a, b))
    assert [set(d) for d in da] == [set(d) for d in db]  # the same diagnostics keys at every frame
    diag = {}
    for k in ("phase_centroid", "phase_velocity", "circularity", "phase_area"):
        va, vb = np.atleast_1d(da[-1][k]), np.atleast_1d(db[-1][k])
        diag[k] = float(np.abs(va - vb).max() / max(np.abs(va).max(), 1e-300))
    return float(np.abs(fa.positions - fb.positions).max()), rel, diag


@pytest.mark.slow
def test_rising_bubble_on_three_thread_ranks(single, tmp_path):
    """The rising bubble (density and viscosity ratio 10, balanced surface tension, the body force's
    pair jumps, the interface-preserving shift; slabs along y) on 3 thread ranks against one
    process, 20 steps. Measured: positions 2.7e-12 m, velocity 8.5e-11, pressure 1.8e-10 relative;
    centroid 2.2e-12, rise velocity 5.9e-11, circularity 7e-14 relative; 2 splits, 5 particles
    changed rank (30 steps: 3.4e-12 m, 1.2e-10, 4.6e-10; 3 splits, 22 migrated). The top rank
    holds particles of phase 0 only: its interface geometry, interface shift and reference density
    are the whole set's (its own phases would build none, and InterfaceGeometry refuses one phase)."""
    a, _ = single("rising_bubble", BUBBLE)
    s = _decomposed("rising_bubble", BUBBLE, 3, tmp_path)
    assert s["splits"] >= 2 and s["migrated"] >= 1
    dx, rel, diag = _compare(a, tmp_path, 20)
    print("rising bubble, 3 ranks:", dx, rel, diag)
    assert dx < 2e-11 and rel["velocity"] < 1e-9 and rel["pressure"] < 3e-9, (dx, rel)
    assert rel["phase"] == 0.0
    assert max(diag.values()) < 1e-9, diag


def test_static_droplet_on_three_thread_ranks(single, tmp_path):
    """The static droplet (density ratio 10, balanced surface tension; every axis periodic, slabs
    along x through the droplet) on 3 thread ranks against one process, 15 steps. Measured:
    positions 3.5e-13 m, velocity (the spurious currents) 4.5e-11, pressure 3.2e-10 relative (2
    ranks, 30 steps: 1.7e-13 m, 4.7e-11, 3.5e-11; there the cut at x = 0.5 and the halo's rim at
    the droplet's side happen to be where the missing refreshes change nothing)."""
    a, _ = single("static_droplet", DROPLET)
    _decomposed("static_droplet", DROPLET, 3, tmp_path)
    dx, rel, diag = _compare(a, tmp_path, 15)
    print("static droplet, 3 ranks:", dx, rel, diag)
    assert dx < 5e-12 and rel["velocity"] < 3e-10 and rel["pressure"] < 2e-9, (dx, rel)
    assert diag["circularity"] < 1e-12 and diag["phase_area"] == 0.0, diag


def test_the_interface_halo_refreshes_are_needed(single, tmp_path, monkeypatch):
    """The bounds above can fail: without the halo refreshes inside the interface geometry (after
    the colour smoothing, the gradient and the curvature) the 3-rank droplet is off by 8.0e-2 in the
    velocity and 2.2e-3 in the pressure relative (measured; the rising bubble on 3 ranks, 30 steps:
    8.1e-3 in the velocity, and 4.0e-6 / 1.2e-5 / 9.5e-7 without only the curvature's / the
    gradient's / the smoothing's refresh)."""
    from pntwrks_warp.decomposed_lagrangian import _RankLNS

    make = _RankLNS._interface_geometry

    def without_halo(self):
        g = make(self)
        g.halo = None
        return g

    monkeypatch.setattr(_RankLNS, "_interface_geometry", without_halo)
    a, _ = single("static_droplet", DROPLET)
    _decomposed("static_droplet", DROPLET, 3, tmp_path)
    dx, rel, _ = _compare(a, tmp_path, 15)
    assert rel["pressure"] > 1e-5, rel


def test_static_droplet_on_two_mpi_processes(single, tmp_path):
    """``mpiexec -n 2 pntwrks run static_droplet`` against one process (the same files and
    diagnostics keys), 15 steps. Measured: positions 1.5e-13 m, velocity 1.9e-10, pressure
    1.1e-10 relative."""
    pytest.importorskip("mpi4py")
    from test_mpi import _mpiexec, _mpirun

    if _mpiexec() is None:
        pytest.skip("mpiexec is not installed")
    a, _ = single("static_droplet", DROPLET)
    argv = ["-m", "pntwrks_warp", "run", "static_droplet", "--out", "mpi", "--quiet"]
    rc, _, err = _mpirun(2, argv + [x for s in DROPLET for x in ("--set", s)], tmp_path)
    assert rc == 0, err
    b = tmp_path / "mpi"
    assert read_frame(b / "run.h5").metadata["ranks"] == 2
    assert sorted(f.name for f in b.iterdir()) == sorted(f.name for f in a.iterdir())
    dx, rel, diag = _compare(a, b, 15)
    print("static droplet, 2 MPI processes:", dx, rel, diag)
    assert dx < 5e-12 and rel["velocity"] < 1e-9 and rel["pressure"] < 2e-9, (dx, rel)


@pytest.mark.slow
@pytest.mark.parametrize("name, sets", [
    ("rising_bubble_3d", BASE + ["time.max_steps=10", "particles.spacing=0.1"]),
    ("rayleigh_taylor_he1999", BASE + ["time.max_steps=30", "particles.spacing=0.0625"]),
    ("rising_bubble_case2", BASE + ["time.max_steps=20", "particles.spacing=0.05"])])
def test_other_multiphase_scenes_on_three_thread_ranks(name, sets, tmp_path):
    """The 3D rising bubble (10 steps, h = 0.1), the Rayleigh-Taylor instability of He et al. 1999
    (the phases from physics.phase_expression; 30 steps, h = W/16) and the rising bubble case 2
    (density ratio 1000; 20 steps) on 3 thread ranks against one process. Measured: positions
    3.2e-12 / 5.8e-11 / 1.8e-12 m, velocity 1.4e-11 / 2.4e-8 / 4.3e-10, pressure 7.7e-12 /
    1.4e-7 / 6.8e-10 relative (Rayleigh-Taylor at tol 1e-12: 4.9e-11 and 6.8e-10, so the
    tolerance). Rayleigh-Taylor's interface (y = 2 +- 0.1) crosses no cut on 3 ranks, and its
    bottom and top ranks hold one phase each (the reference density of the body force's
    hydrostatic is that of the whole set's lowest phase id, not theirs); on 4 ranks (a cut at
    y = 2) 7.4e-9 and 1.8e-8, and there dropping the interface's halo refreshes changed nothing in
    30 steps (the colour is uniform near the halo's rim)."""
    steps = int(next(s for s in sets if s.startswith("time.max_steps")).split("=")[1])
    Simulation(load_scene(name, sets), out=tmp_path / "single", progress=False).run()
    _decomposed(name, sets, 3, tmp_path / "dec")
    fa, fb = read_frame(tmp_path / "single" / "run.h5"), read_frame(tmp_path / "dec" / "run.h5")
    assert fa.step == fb.step == steps
    rel = {k: float(np.abs(fa.fields[k] - fb.fields[k]).max() / max(np.abs(fa.fields[k]).max(), 1e-300))
           for k in fa.fields if k != "tags"}
    dx = float(np.abs(fa.positions - fb.positions).max())
    print(name, dx, rel)
    assert dx < 3e-10 and rel["velocity"] < 1e-7 and rel["pressure"] < 5e-7, (dx, rel)


@pytest.mark.slow
def test_rising_bubble_restart_across_rank_counts(tmp_path):
    """The rising bubble written at step 10 on 2 thread ranks and continued on 3, and written by
    one process and continued on 2 (the phases travel with the rows of the new split), against
    the uninterrupted runs at step 20. Measured: 2 -> 3 ranks positions 1.1e-12 m, velocity
    1.1e-10, pressure 2.1e-10; 1 -> 2 ranks 2.4e-12 m, 2.1e-10, 4.7e-10 relative; phases equal."""
    sets = BASE + ["particles.spacing=0.05", "output.restart_data=true"]
    full, half = sets + ["time.max_steps=20"], sets + ["time.max_steps=10"]
    _decomposed("rising_bubble", full, 2, tmp_path / "full2")
    _decomposed("rising_bubble", half, 2, tmp_path / "half2")
    Simulation(load_scene("rising_bubble", full), out=tmp_path / "full1", progress=False).run()
    Simulation(load_scene("rising_bubble", half), out=tmp_path / "half1", progress=False).run()
    for src, ranks, ref in (("half2", 3, "full2"), ("half1", 2, "full1")):
        sim = DecomposedSimulation.restart(tmp_path / src / "run.h5", ranks=ranks, max_steps=20, progress=False)
        sim.resume()
        fa, fb = read_frame(tmp_path / ref / "run.h5"), read_frame(tmp_path / src / "run.h5")
        assert fa.step == fb.step == 20
        rel = {k: float(np.abs(fa.fields[k] - fb.fields[k]).max() / np.abs(fa.fields[k]).max())
               for k in ("velocity", "pressure")}
        dx = float(np.abs(fa.positions - fb.positions).max())
        print(f"restart {src} -> {ranks} ranks:", dx, rel)
        assert np.array_equal(fa.fields["phase"], fb.fields["phase"])
        assert dx < 1e-10 and max(rel.values()) < 3e-9, (src, dx, rel)
