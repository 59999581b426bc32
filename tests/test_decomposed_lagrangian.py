"""The moving-particle incompressible model ``lagrangian_ns`` decomposed over ranks
(pntwrks_warp.decomposed_lagrangian): thread ranks and 2 MPI processes against the one-process
run, restarts across rank counts, and what is refused.

Reference: the one-process run itself. The ranks start from its initial projection and take its
dt; their pressure solves are distributed (BiCGSTAB or GMRES over the ranks, the one process's
Warp BiCGSTAB or GMRES), which stop at other iterates within physics.tol, so the runs agree to what the solver
tolerance allows, not to round-off: the differences scale with the tolerance (measured below at
tol 1e-10 and 1e-12) and the bounds are tied to it. Missing one halo refresh is far outside them
(test_a_missing_halo_refresh_is_seen)."""

import faulthandler
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from pntwrks_warp.decomposition import DecomposedSimulation
from pntwrks_warp.errors import InvalidSceneError
from pntwrks_warp.scene import load_scene, parse_scene
from pntwrks_warp.simulation import Simulation
from pntwrks_warp.writers import read_frame

sys.path.insert(0, str(Path(__file__).parent))

STEPS = 20
# the periodic Taylor-Green vortex on moving, shifted particles (20 x 20), 20 steps of dt = 0.01:
# a particle moves up to 3 spacings, the vortex cells' particles cross the cuts at 1/3 and 2/3
TG = ["particles.spacing=0.05", "time.t_end=1.0", "output.frames=2", f"time.max_steps={STEPS}", "time.dt=0.01",
      "output.png=false", "output.usd=false", "scene.dtype=float64"]

# the lid-driven box (the cavity scene on moving particles, 26 x 26 points) with a free-slip floor
# (du/dn = 0, v = 0: Neumann rows, swept with a halo refresh after each sweep) and no-slip side walls
BOX = (Path(__file__).resolve().parents[1] / "pntwrks_warp" / "scenes" / "cavity.toml").read_text().replace(
    'model = "navier_stokes"', 'model = "lagrangian_ns"').replace(
    'tags = ["xmin", "xmax", "ymin"]', 'tags = ["xmin", "xmax"]') + """
[[boundary]]
tags = ["ymin"]
field = "u"
type = "neumann"
value = 0.0
"""
BOX_SETS = ["particles.spacing=0.04", "time.t_end=1.0", "output.frames=2", f"time.max_steps={STEPS}",
            "time.dt=0.01", "output.png=false", "output.usd=false", "physics.tol=1e-10"]


def _scene(name, sets):
    if name == "species":
        return _species_scene(sets)
    return parse_scene(BOX, "box.toml", sets) if name == "box" else load_scene(name, sets)


def _rel(a, b, steps=STEPS):
    """Positions [m] and the largest difference of each field relative to its largest value, of
    the last frames (at step ``steps``) of two run.h5 files."""
    fa, fb = read_frame(a), read_frame(b)
    assert fa.step == fb.step == steps and sorted(fa.fields) == sorted(fb.fields)
    rel = {k: float(np.abs(fa.fields[k] - fb.fields[k]).max() / max(np.abs(fa.fields[k]).max(), 1e-300))
           for k in fa.fields if k != "tags"}
    return float(np.abs(fa.positions - fb.positions).max()), rel


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    """One-process runs, cached by (scene, sets)."""
    root, runs = tmp_path_factory.mktemp("lagrangian_single"), {}

    def run(name, sets):
        key = (name, tuple(sets))
        if key not in runs:
            out = root / f"run{len(runs)}"
            runs[key] = (out / "run.h5", Simulation(_scene(name, sets), out=out, progress=False).run())
        return runs[key]

    return run


def _decomposed(name, sets, ranks, out):
    faulthandler.dump_traceback_later(120, exit=True)  # a rank thread stuck at a barrier ends the run, with stacks
    try:
        return DecomposedSimulation(_scene(name, sets), ranks=ranks, out=out, progress=False).run()
    finally:
        faulthandler.cancel_dump_traceback_later()


@pytest.mark.parametrize("ranks, tol", [(2, 1e-10), (3, 1e-10), pytest.param(3, 1e-12, marks=pytest.mark.slow)])
def test_taylor_green_on_thread_ranks_matches_one_process(ranks, tol, single, tmp_path):
    """Every axis periodic (slabs along x, the end slabs meeting through the seam), shifting on:
    20 steps on 2 and 3 thread ranks against one process. Measured at tol 1e-10 (2 / 3 ranks):
    positions 1.0e-11 / 5.7e-12 m, velocity 5.9e-11 / 3.5e-11, pressure 4.4e-10 / 1.3e-9, vorticity
    2.8e-11 / 2.4e-11 relative; at tol 1e-12 (3 ranks) 1.9e-13 m, 1.2e-12, 2.7e-11, 4.4e-13: the
    differences follow the tolerance. 3 ranks: 4 splits, 64 particles changed rank."""
    sets = TG + [f"physics.tol={tol}"]
    a, s1 = single("taylor_green_lagrangian", sets)
    s = _decomposed("taylor_green_lagrangian", sets, ranks, tmp_path)
    assert np.abs(read_frame(a).positions - read_frame(a, 0).positions).max() > 2 * 0.05  # the particles moved
    assert s["splits"] >= 2 and (ranks == 2 or s["migrated"] >= 1)  # (2 ranks: the cuts are the cells' walls)
    dx, rel = _rel(a, tmp_path / "run.h5")
    print(f"taylor_green_lagrangian {ranks} ranks, tol {tol:g}:", dx, rel)
    assert dx < 100 * tol and max(rel.values()) < 100 * tol, (dx, rel)
    assert abs(s["final"]["kinetic_energy"] / s1["final"]["kinetic_energy"] - 1) < 100 * tol
    assert s["pressure_solve"]["solves"] == s1["pressure_solve"]["solves"] == STEPS + 1  # and the initial projection


def test_walled_box_with_a_free_slip_floor_on_three_ranks(single, tmp_path):
    """Walls on every side (the lid-driven box: no-slip sides, moving lid, a free-slip floor whose
    Neumann rows are swept with a halo refresh after each sweep), 3 thread ranks (the middle one
    holds no side wall: the wall stop and the shift's wall images come from the whole box) against
    one process, tol 1e-10. Measured: positions 5.2e-11 m, velocity 8.0e-10, pressure 1.2e-7 (the
    lid corners' singular pressure: 2.8e-10 at tol 1e-12), vorticity 7.9e-10 relative; without the
    refresh after each sweep 4.6e-6 in the velocity."""
    a, _ = single("box", BOX_SETS)
    s = _decomposed("box", BOX_SETS, 3, tmp_path)
    assert s["splits"] >= 2
    dx, rel = _rel(a, tmp_path / "run.h5")
    print("walled box, 3 ranks:", dx, rel)
    assert dx < 1e-9 and rel["velocity"] < 1e-8 and rel["pressure"] < 1e-6, (dx, rel)


# a 3D vortex on the periodic unit cube (10 x 10 x 10 particles): the Taylor-Green field times cos(2 pi z)
TG3 = """
[scene]
name = "Taylor-Green 3D"
model = "lagrangian_ns"
dim = 3
dtype = "float64"
[domain]
lo = [0.0, 0.0, 0.0]
hi = [1.0, 1.0, 1.0]
periodic = [true, true, true]
[particles]
method = "lattice"
spacing = 0.1
[neighbors]
support = 2.5
skin = 0.5
[physics]
nu = 0.01
tol = 1e-10
[initial]
u = "sin(2*pi*x)*cos(2*pi*y)*cos(2*pi*z)"
v = "-cos(2*pi*x)*sin(2*pi*y)*cos(2*pi*z)"
w = "0"
[time]
t_end = 1.0
dt = 0.01
max_steps = 20
[output]
frames = 2
fields = ["velocity", "pressure", "vorticity"]
png = false
usd = false
"""


@pytest.mark.slow
def test_three_dimensions_on_three_ranks(tmp_path):
    """The same code path in 3D: 20 steps on 3 thread ranks against one process, tol 1e-10.
    Measured: positions 7.6e-13 m, velocity 2.7e-11, pressure 1.3e-9, vorticity 1.3e-11 relative;
    109 particles changed rank and the slabs were re-cut once (beyond the 10 % imbalance)."""
    Simulation(parse_scene(TG3, "tg3.toml"), out=tmp_path / "single", progress=False).run()
    faulthandler.dump_traceback_later(120, exit=True)
    try:
        s = DecomposedSimulation(parse_scene(TG3, "tg3.toml"), ranks=3, out=tmp_path / "dec", progress=False).run()
    finally:
        faulthandler.cancel_dump_traceback_later()
    assert s["migrated"] >= 1 and s["recuts"] >= 1
    dx, rel = _rel(tmp_path / "single" / "run.h5", tmp_path / "dec" / "run.h5")
    print("3D Taylor-Green, 3 ranks:", dx, rel)
    assert dx < 1e-8 and max(rel.values()) < 1e-8, (dx, rel)


def test_a_missing_halo_refresh_is_seen(single, tmp_path, monkeypatch):
    """The bounds above can fail: without the refresh of the halo's velocity and pressure after
    the corrector and shift (their Taylor corrections are wrong where grad C misses neighbours) the
    3-rank Taylor-Green run is off by 3.5e-5 in the velocity (measured), 3500 x the bound."""
    from pntwrks_warp.decomposed_lagrangian import _RankLNS
    from pntwrks_warp.models.lagrangian_ns import ModelLagrangianNS

    monkeypatch.setattr(_RankLNS, "_after_projection", ModelLagrangianNS._after_projection)
    sets = TG + ["physics.tol=1e-10"]
    a, _ = single("taylor_green_lagrangian", sets)
    _decomposed("taylor_green_lagrangian", sets, 3, tmp_path)
    dx, rel = _rel(a, tmp_path / "run.h5")
    assert rel["velocity"] > 1e-6, rel


def test_restart_across_rank_counts(single, tmp_path):
    """Written on 2 thread ranks, continued at step 10 on 3; written by one process, continued on
    2: the last frame (step 20) against the uninterrupted runs, tol 1e-10. Measured: 2 -> 3 ranks
    against the uninterrupted 2-rank run positions 7.5e-13 m, velocity 9.8e-11, pressure 3.2e-9;
    1 -> 2 against the one-process run 5.0e-13 m, 2.5e-11, 1.1e-9 relative."""
    sets = TG + ["physics.tol=1e-10"]
    half = [s for s in sets if not s.startswith("time.max_steps")] + [f"time.max_steps={STEPS // 2}"]
    full, _ = single("taylor_green_lagrangian", sets)
    _decomposed("taylor_green_lagrangian", sets, 2, tmp_path / "full2")
    _decomposed("taylor_green_lagrangian", half, 2, tmp_path / "half2")
    Simulation(load_scene("taylor_green_lagrangian", half), out=tmp_path / "half1", progress=False).run()
    for src, ranks, ref in (("half2", 3, tmp_path / "full2" / "run.h5"), ("half1", 2, full)):
        sim = DecomposedSimulation.restart(tmp_path / src / "run.h5", ranks=ranks, max_steps=STEPS, progress=False)
        assert any(f"continued on {ranks} ranks from the restart state of frame 1" in n for n in sim.notes)
        sim.resume()
        dx, rel = _rel(ref, tmp_path / src / "run.h5")
        print(f"restart {src} -> {ranks} ranks:", dx, rel)
        assert dx < 1e-8 and max(rel.values()) < 1e-8, (src, dx, rel)


# a shallow free-surface tank (wall points on the sides and the floor, 40 x 6 fluid particles) with a
# sloshing start: slabs along x, each rank holds only part of the fluid
TANK = """
[scene]
name = "shallow tank"
model = "lagrangian_ns"
dim = 2
dtype = "float64"
[domain]
lo = [0.0, 0.0]
hi = [1.0, 0.3]
[particles]
spacing = 0.025
[neighbors]
support = 3.1
[physics]
fluid_hi = [1.0, 0.15]
nu = 1e-3
force = [0.0, -9.81]
velocity_scale = 0.5
preconditioner = "none"
tol = 1e-11
[initial]
u = "0.2*sin(pi*x)"
[[boundary]]
tags = ["boundary"]
field = "u"
[[boundary]]
tags = ["boundary"]
field = "v"
[time]
t_end = 1.0
dt = 0.002
max_steps = 10
[output]
frames = 2
fields = ["velocity", "pressure", "speed"]
png = false
usd = false
"""


@pytest.mark.slow
def test_free_surface_tank_on_two_ranks(tmp_path):
    """A free-surface tank (the surface classified every step; the kinds, the surface and dry-wall
    pressures refreshed in the halo after each classification) for 10 steps on 2 thread ranks,
    unpreconditioned (physics.preconditioner = 'none'; Jacobi: the dam break below), tol 1e-11,
    against one process. Measured: positions
    3.0e-12 m, velocity 3.1e-9, pressure 1.8e-8 relative (20 steps: 7.8e-12 m, 2.9e-9, 3.2e-8). (The built-in dam break at 2 x its spacing,
    10 steps, dt 5e-4, tol 1e-11: velocity 2.4e-5, pressure 9.8e-6; there the solve stops at its floor
    ``tol V / (h dt) sqrt(N)``, about 1e-4 of |b|, and 20 steps at tol 1e-10 / 1e-12 give 4.5e-4 /
    2.1e-6: the tolerance, not the decomposition.)"""
    Simulation(parse_scene(TANK, "tank.toml"), out=tmp_path / "single", progress=False).run()
    faulthandler.dump_traceback_later(120, exit=True)
    try:
        DecomposedSimulation(parse_scene(TANK, "tank.toml"), ranks=2, out=tmp_path / "dec", progress=False).run()
    finally:
        faulthandler.cancel_dump_traceback_later()
    dx, rel = _rel(tmp_path / "single" / "run.h5", tmp_path / "dec" / "run.h5", 10)
    print("free-surface tank, 2 ranks:", dx, rel)
    assert dx < 1e-10 and rel["velocity"] < 3e-8 and rel["pressure"] < 3e-7, (dx, rel)


# the built-in dam break at 2 x its spacing (10 x 20 fluid particles, 321 pressure rows), the default
# Jacobi preconditioner
DAM = ["particles.spacing=0.005715", "time.max_steps=20", "output.frames=1", "output.png=false", "output.usd=false"]


def test_jacobi_gmres_on_a_tank_system_stops_on_the_true_residual(monkeypatch):
    """The pressure system of the dam break's first step (captured from the one-process run: its
    BiCGSTAB breaks down, Warp's GMRES converges) solved by pntwrks_warp.distributed on one rank
    (all rows owned). Its Jacobi diagonal spans 1 (free-surface rows) to 1.8e2 (wall rows) and
    -6.6e4 (interior rows): when the left-preconditioned GMRES stopped on ``|M^-1 r| <= tol |M^-1 b|`` it stopped
    after 9 iterations with a true residual of 5.4e2 x |b| (measured); stopping on the true
    residual it reaches 3.96e-3 at tol 8.8e-3 (the model's floor) in 37 iterations (Warp's GMRES:
    7.0e-8 after its full 50-iteration cycle)."""
    from pntwrks_warp import distributed, linear

    caps, orig = [], linear.solve

    def capture(A, b, x0=None, **kw):
        if kw.get("method") == "gmres" and not caps:
            caps.append((linear.to_scipy(A).tocsr(), b.numpy().copy(), x0.numpy().copy(), kw["tol"]))
        return orig(A, b, x0, **kw)

    monkeypatch.setattr(linear, "solve", capture)
    sets = [s for s in DAM if "max_steps" not in s] + ["time.max_steps=1"]
    sim = Simulation(load_scene("dam_break_lagrangian", sets), out=None, progress=False)
    sim.run()
    assert sim.model.solver_switched == "step 1"  # Warp's BiCGSTAB broke down on it
    A, b, x0, tol = caps[0]
    d = A.diagonal()
    assert np.abs(d).max() / np.abs(d).min() > 1e4
    x, info = distributed.solve(lambda v: A @ v, lambda v: v, np.ones(len(b)), b, x0, 1.0 / d,
                                methods=("bicgstab", "gmres"), tol=tol, maxiter=5000)
    assert info.method == "gmres" and info.extra["tried"] == ["bicgstab", "gmres"]  # BiCGSTAB breaks down here too
    assert info.converged and info.residual <= tol, info
    assert np.linalg.norm(b - A @ x) <= tol * np.linalg.norm(b)


def test_dam_break_with_jacobi_on_two_ranks(single, tmp_path):
    """The built-in dam break (free surface, walls, the default Jacobi preconditioner: BiCGSTAB
    breaks down at step 1 on both runs, both go on with GMRES) at 2 x its spacing, 20 steps on 2
    thread ranks against one process, physics.tol 1e-10 (the solves' own tolerance, from the floor
    ``tol V / (h dt) sqrt(N)``, is 5e-7 to 9e-5 of |b|). Measured: positions 4.5e-12 m, velocity
    4.0e-9, pressure 4.4e-8 relative (tol 1e-12: 5.6e-14 m, 4.0e-11, 1.7e-10: the differences follow
    the tolerance; 2 MPI processes, ``mpiexec -n 2 pntwrks run``, alike: not run here); GMRES
    iterations 787 on the ranks, 1000 on one process (Warp's full cycles)."""
    sets = DAM + ["physics.tol=1e-10"]
    a, s1 = single("dam_break_lagrangian", sets)
    s = _decomposed("dam_break_lagrangian", sets, 2, tmp_path)
    assert s1["pressure_solve"]["method"] == s["pressure_solve"]["method"] == "gmres"
    assert s["pressure_solve"]["solves"] == s1["pressure_solve"]["solves"] == 21
    dx, rel = _rel(a, tmp_path / "run.h5")
    print("dam break with Jacobi, 2 ranks:", dx, rel, "iterations", s["pressure_solve"]["iterations"],
          s1["pressure_solve"]["iterations"])
    assert dx < 3e-11 and rel["velocity"] < 2e-8 and rel["pressure"] < 2e-7, (dx, rel)



@pytest.mark.slow
def test_taylor_green_on_two_mpi_processes(single, tmp_path):
    """``mpiexec -n 2 pntwrks run taylor_green_lagrangian`` (its dt from the one-process model on
    rank 0: the same as one process chooses) against one process, tol 1e-10. Measured: positions
    2.0e-11 m, velocity 5.8e-11, pressure 8.6e-10 relative."""
    pytest.importorskip("mpi4py")
    from test_mpi import _mpiexec, _mpirun

    if _mpiexec() is None:
        pytest.skip("mpiexec is not installed")
    sets = [s for s in TG if not s.startswith("time.dt")] + ["physics.tol=1e-10"]
    a, _ = single("taylor_green_lagrangian", sets)
    argv = ["-m", "pntwrks_warp", "run", "taylor_green_lagrangian", "--out", "mpi", "--quiet"]
    rc, _, err = _mpirun(2, argv + [a for s in sets for a in ("--set", s)], tmp_path)
    assert rc == 0, err
    b = tmp_path / "mpi" / "run.h5"
    assert read_frame(b).metadata["ranks"] == 2 and read_frame(b).metadata["transport"] == "mpi"
    assert read_frame(b).time == read_frame(a).time  # the same dt
    assert sorted(f.name for f in b.parent.iterdir()) == sorted(f.name for f in a.parent.iterdir())  # the same files
    keys = [set(json.loads(line)) for line in (b.parent / "diagnostics.jsonl").read_text().splitlines()]
    assert keys == [set(json.loads(line)) for line in (a.parent / "diagnostics.jsonl").read_text().splitlines()]
    dx, rel = _rel(a, b)
    print("taylor_green_lagrangian, 2 MPI processes:", dx, rel)
    assert dx < 1e-8 and max(rel.values()) < 1e-8, (dx, rel)


def _species_scene(sets):
    """The Taylor-Green vortex (TG) carrying two species (physics.species, diffusivities 0.01 and
    0.03): c = sin(2 pi x) sin(2 pi y) (the stream function: U . grad c = 0) and d = cos(2 pi x)
    cos(4 pi y), and a buoyant temperature T = sin(2 pi x) sin(4 pi y) (kappa 0.01, g beta = (0,
    -1): the free-fall velocity scale 1.41 m/s of the global T range sets the CFL dt limit, 8.9e-3
    s), all carried by the particles, diffused and Taylor-corrected at each shift."""
    sc = load_scene("taylor_green_lagrangian", sets)
    sc.physics.update({"species": ["c", "d"], "diffusivity": [0.01, 0.03], "energy": True, "kappa": 0.01,
                       "buoyancy": [0.0, -1.0], "T_ref": 0.0})
    sc.initial.update({"c": "sin(2*pi*x)*sin(2*pi*y)", "d": "cos(2*pi*x)*cos(4*pi*y)", "T": "sin(2*pi*x)*sin(4*pi*y)"})
    sc.output.fields = ["velocity", "pressure", "T", "c", "d"]
    return sc


@pytest.mark.parametrize("drop", [False, True])
def test_species_on_three_thread_ranks_match_one_process(drop, single, tmp_path, monkeypatch):
    """Two species and a buoyant temperature on the moving particles (:func:`_species_scene`), 20
    steps of dt = 8e-3 on 3 thread ranks against one process, tol 1e-10: the scalars travel with
    the rows at every split (4 splits, 60 particles changed rank) and their halo rows are refreshed
    wherever a neighbour pass reads them (after the explicit update and after the shift's Taylor
    correction); every rank takes rank 0's free-fall velocity scale. Measured: velocity 2.9e-10,
    pressure 8.8e-9, T 9.0e-11, c 8.4e-11, d 1.1e-10 relative, positions 4.9e-11 m (2 ranks: 2.4e-10,
    1.8e-8, T 9.7e-11). Without T (passive species only): velocity 3.5e-11, c 2.1e-11, d 2.9e-11.
    ``drop``: without the scalars' halo refresh after the shift (velocity and pressure still
    refreshed) T is off by 2.1e-5, c by 1.1e-5, d by 5.9e-5, and through the buoyancy the velocity
    by 1.1e-6 (passive species alone: c 6.0e-6, d 3.4e-5, the velocity untouched)."""
    from pntwrks_warp.decomposed_lagrangian import _RankLNS
    from pntwrks_warp.models.lagrangian_ns import ModelLagrangianNS

    if drop:
        def after_projection(self, dt, y):
            ModelLagrangianNS._after_projection(self, dt, y)
            v = self.views(y)
            self.halo([v[k] for k in (*self.vel, "pressure")])

        monkeypatch.setattr(_RankLNS, "_after_projection", after_projection)
    sets = TG + ["physics.tol=1e-10", "time.dt=0.008"]
    a, _ = single("species", sets)
    s = _decomposed("species", sets, 3, tmp_path)
    dx, rel = _rel(a, tmp_path / "run.h5")
    print(f"species on 3 ranks (drop {drop}):", dx, rel)
    assert s["splits"] >= 2 and s["migrated"] >= 1
    if drop:  # (the buoyancy carries T's error into the velocity)
        assert min(rel[k] for k in ("T", "c", "d")) > 1e-7, rel
    else:
        assert dx < 5e-10 and rel["velocity"] < 2e-9 and rel["pressure"] < 4e-8, (dx, rel)
        assert max(rel[k] for k in ("T", "c", "d")) < 1e-9, rel


HEAT_KEYS = ("nusselt_hot", "nusselt_cold", "midline_u_max", "midline_v_max")


def test_heated_cavity_on_two_thread_ranks_matches_one_process(tmp_path):
    """The natural convection cavity (de Vahl Davis, Ra 1e3: T carried by the particles,
    Boussinesq buoyancy, the free-fall velocity scale of the global dT) on moving particles at h =
    1/16 from rest, 20 steps on 2 thread ranks (the hot and cold walls on different slabs) against
    one process, tol 1e-10: the fields and the heat diagnostics (Nusselt sums over the ranks' owned
    wall points on their stencils of x*; midline samples on the rank owning their nearest point).
    Measured: velocity 7.6e-9, pressure 6.1e-8, T 9.9e-11 relative, positions 1.7e-11 m, Nu
    4.1e-11 (of 2.88), midline maxima 1.3e-9 / 9.9e-10 (3 ranks: 4.6e-9, 3.0e-8, 3.9e-11, Nu
    5.0e-11); at tol 1e-12: 4.8e-11, 2.1e-9, 4.0e-13, Nu 1.2e-12: the solver's. (The gathered
    one-process model's own Nusselt numbers, on its stale stencils, were 15 % and 3 % off.) The
    flow is slow this early (max |U| 0.027): the particles move up to 0.13 h, none changes rank."""
    sets = ["particles.spacing=0.0625", f"time.max_steps={STEPS}", "time.t_end=100", "output.frames=2",
            "output.png=false", "output.usd=false", "physics.tol=1e-10"]

    def scene():
        sc = load_scene("natural_convection", sets)
        sc.scene.model = "lagrangian_ns"
        return sc

    one = Simulation(scene(), out=tmp_path / "one", progress=False)
    s1 = one.run()
    faulthandler.dump_traceback_later(120, exit=True)
    try:
        dec = DecomposedSimulation(scene(), ranks=2, out=tmp_path / "dec", progress=False)
        s = dec.run()
    finally:
        faulthandler.cancel_dump_traceback_later()
    dx, rel = _rel(tmp_path / "one" / "run.h5", tmp_path / "dec" / "run.h5")
    d1, d2 = one.model.diagnostics(), dec.model.diagnostics()
    heat = {k: abs(d1[k] - d2[k]) / abs(d1[k]) for k in HEAT_KEYS}
    print("heated cavity, 2 ranks:", dx, rel, heat)
    assert dec.model.models[0]._vscale == one.model._vscale == 1.0  # the free-fall speed of dT = 1
    assert d1["nusselt_hot"] > 1  # a real wall flux
    assert dx < 1e-9 and rel["velocity"] < 5e-8 and rel["pressure"] < 3e-7 and rel["T"] < 1e-9, (dx, rel)
    assert max(heat[k] for k in HEAT_KEYS[:2]) < 1e-9 and max(heat[k] for k in HEAT_KEYS[2:]) < 1e-8, heat
    assert abs(s["final"]["nusselt_hot"] / s1["final"]["nusselt_hot"] - 1) < 1e-9  # the summary's too
