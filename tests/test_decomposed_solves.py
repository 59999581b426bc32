"""Global solves of decomposed runs (pntwrks_warp.distributed: BiCGSTAB and GMRES over the ranks'
rows, dot products by a global reduction): the implicit viscous (Helmholtz) solves and the
transported scalars of navier_stokes, GMRES chosen as the solver, poisson's GMRES, and the
static elasticity solve, each on 2 (and 3) thread ranks against the single process.

Reference: the single-domain run itself. The two runs solve the same systems but stop at different
iterates within the solver tolerance, so they agree to that tolerance, not to round-off: each test
measures the difference at one tolerance and checks that it falls when the tolerance is tightened
(a difference of discretisation size would not)."""

import sys
from pathlib import Path

import numpy as np
import pytest

from pntwrks_warp.decomposition import DecomposedSimulation
from pntwrks_warp.simulation import Simulation

sys.path.insert(0, str(Path(__file__).parent))
from test_decomposition import _coarse  # noqa: E402


def _compare(name, steps, phys, ranks, tmp_path, fields=None):
    """Built-in scene ``name`` coarsened, ``steps`` steps of the same dt (half the one-process
    limit) on one process and on ``ranks`` thread ranks: ``(max difference per field relative to
    max |field|, the one-process model, the decomposed model)``."""
    ref = Simulation(_coarse(name, steps, phys), progress=False, out=tmp_path / "limit")
    dt = 0.5 * ref.dt
    ref = Simulation(_coarse(name, steps, phys, dt=dt), progress=False, out=tmp_path / "single")
    fields = fields or list(ref.model.fields)
    init = ref.model.output(fields)
    ref.run()
    sim = DecomposedSimulation(_coarse(name, steps, phys, dt=dt), ranks=ranks, out=tmp_path / f"dec{ranks}",
                               progress=False)
    sim.run()
    assert sim.dt == ref.dt and sim.step_index == ref.step_index == steps
    a, b = ref.model.output(fields), sim.model.output(fields)
    assert max(np.abs(a[f] - init[f]).max() for f in fields) > 1e-2  # the run changed the state
    err = {f: float(np.abs(a[f] - b[f]).max() / max(np.abs(a[f]).max(), 1e-300)) for f in fields}
    return err, ref.model, sim.model


@pytest.mark.parametrize("ranks", [2, pytest.param(3, marks=pytest.mark.slow)])
def test_implicit_viscosity_poiseuille_matches_single_domain(ranks, tmp_path):
    """The built-in low-Re Poiseuille start-up (periodic channel, Crank-Nicolson viscosity: one
    Helmholtz solve per component and step, distributed BiCGSTAB + Jacobi; the flow is parallel,
    so the pressure solve is skipped on both), 10 steps, against the single process. Measured u:
    4.1e-11 relative at physics.viscous_tol = 1e-10 (2 ranks); it falls with the tolerance."""
    coarse, ref, dec = _compare("poiseuille_stokes", 10, {}, ranks, tmp_path, ["u"])
    fine, _, _ = _compare("poiseuille_stokes", 10, {"viscous_tol": 1e-13}, ranks, tmp_path / "fine", ["u"])
    print(f"poiseuille_stokes, {ranks} ranks vs one process: viscous_tol 1e-10 {coarse}, 1e-13 {fine}; viscous "
          f"iterations {ref.viscous_iterations} (one process), {dec.ranks[0].model.viscous_iterations} (ranks)")
    assert coarse["u"] < 2e-10, coarse
    assert fine["u"] < 0.1 * coarse["u"], (coarse, fine)
    assert all(r.model.implicit and r.model.viscous_solves == ref.viscous_solves for r in dec.ranks)


def test_implicit_viscosity_cavity_matches_single_domain(tmp_path):
    """The lid-driven cavity with physics.viscosity = 'implicit' (Helmholtz solves with the lid's
    Dirichlet rows, then the bordered pressure system: BiCGSTAB breaks down, GMRES on both) on 2
    thread ranks, 10 steps. Measured at tol 1e-8 / viscous_tol 1e-10: u, v, pressure 3.0e-7 /
    1.0e-6 / 1.3e-6 relative (2.6e-7 / 9.1e-7 / 1.6e-6 when GMRES stopped on the Jacobi-scaled
    residual), the pressure tolerance's share as with explicit viscosity
    (test_decomposition.py); at tol 1e-11 / viscous_tol 1e-13 (not run here, 2x the time):
    1.9e-10 / 3.3e-10 / 1.6e-9. Viscous iterations: 80 on one process (Warp's count), 60 on the
    ranks, 20 solves each."""
    err, ref, dec = _compare("cavity", 10, {"viscosity": "implicit"}, 2, tmp_path)
    print(f"cavity implicit, 2 ranks vs one process: {err}; viscous iterations {ref.viscous_iterations}, "
          f"{dec.ranks[0].model.viscous_iterations}")
    assert max(err.values()) < 1e-5, err
    assert dec.ranks[0].model.viscous_solves == ref.viscous_solves == 20
    assert dec.ranks[0].model.solver == ref.solver == "gmres"


HEAT_KEYS = ("nusselt_hot", "nusselt_cold", "midline_u_max_nd", "midline_v_max_nd")


@pytest.mark.parametrize("name, ranks", [("natural_convection", 2),
                                         pytest.param("natural_convection", 3, marks=pytest.mark.slow),
                                         pytest.param("natural_convection_ra1e5", 2, marks=pytest.mark.slow)])
def test_natural_convection_matches_single_domain(name, ranks, tmp_path):
    """The built-in natural convection cavity (de Vahl Davis, Ra 1e3: temperature transported by
    the flow, Boussinesq buoyancy, the free-fall velocity scale from the global T range; hot and
    cold walls on different slabs, the middle slab of 3 without either) from rest, 20 steps, against
    the single process: the fields, and the Nusselt numbers (sums over the ranks' owned wall points
    with the single process's trapezoidal weights) and midline maxima (samples interpolated on the
    rank owning their nearest point) of the diagnostics, relative differences. Measured at tol 1e-8
    (Ra 1e3, 2 ranks; 3 alike): u, v, T, pressure 9.3e-6 / 4.7e-6 / 1.6e-9 / 3.1e-5 (the velocity is
    small, 0.008, at this early time), Nu 3.6e-9 (of 5.78), the midline maxima 1.5e-5 / 4.9e-6; at
    tol 1e-11: 6.9e-9 / 1.9e-9 / 1.0e-12 / 6.1e-9, Nu 3.7e-13. Ra 1e5 (coarsened to the same points):
    1.5e-5 / 7.3e-6 / 5.0e-9 / 2.4e-4, Nu 3.7e-9 (of 18.6), midlines 6.8e-5 / 5.9e-6 (at tol 1e-11:
    2.9e-8 / 1.8e-8 / 1.2e-11 / 6.9e-7)."""
    def run(phys, out):
        err, ref, dec = _compare(name, 20, phys, ranks, out)
        d1, d2 = ref.diagnostics(), dec.diagnostics()
        err.update({k: abs(d1[k] - d2[k]) / abs(d1[k]) for k in HEAT_KEYS})
        return err, ref, dec

    err, ref, dec = run({}, tmp_path)
    print(f"{name}, {ranks} ranks vs one process, tol 1e-8: {err}")
    assert dec.ranks[0].model._vscale == ref._vscale == 1.0  # the free-fall speed of the global dT = 1
    assert max(err[f] for f in ("u", "v")) < 1e-4 and err["pressure"] < 1e-3 and err["T"] < 2e-8, err
    assert max(err[k] for k in HEAT_KEYS[:2]) < 5e-8 and max(err[k] for k in HEAT_KEYS[2:]) < 3e-4, err
    assert ref.diagnostics()["nusselt_hot"] > 1  # a real wall flux (5.78, Ra 1e5 18.6: early thin layers)
    if (name, ranks) == ("natural_convection", 2):  # the difference is the solver's: it falls with the tolerance
        fine, _, _ = run({"tol": 1e-11}, tmp_path / "fine")
        print(f"natural_convection, 2 ranks, tol 1e-11: {fine}")
        assert all(fine[k] < 1e-2 * err[k] for k in err), (err, fine)


TG_SPECIES = {"u": "sin(2*pi*x)*cos(2*pi*y)", "v": "-cos(2*pi*x)*sin(2*pi*y)",
              "pressure": "0.25*(cos(4*pi*x) + cos(4*pi*y))", "c1": "exp(-20*((x-0.5)**2+(y-0.3)**2))",
              "c2": "sin(2*pi*x)"}


def test_species_and_gmres_match_single_domain(tmp_path):
    """Two passive species carried by the periodic Taylor-Green vortex (BiCGSTAB), and the
    Taylor-Green vortex with physics.solver = 'gmres' (the distributed left-Jacobi GMRES(50) from
    the first step), 10 steps on 2 thread ranks against the single process. Measured (tol 1e-8):
    species 4.4e-10 / 6.1e-10 relative (the velocity 3.5e-8, as without them); GMRES: velocity
    8.1e-8, pressure 1.1e-5, falling to 3.2e-11 / 9.2e-10 at tol 1e-11; pressure iterations 190
    distributed, 550 by Warp's count on one process (a multiple of check_every and restart)."""
    phys = {"species": ["c1", "c2"], "diffusivity": [0.01, 0.001]}
    ref = Simulation(_coarse("taylor_green", 1, phys, TG_SPECIES), progress=False, out=tmp_path / "limit")
    dt = 0.5 * ref.dt
    ref = Simulation(_coarse("taylor_green", 10, phys, TG_SPECIES, dt), progress=False, out=tmp_path / "single")
    init = ref.model.output(["c1", "c2"])
    ref.run()
    sim = DecomposedSimulation(_coarse("taylor_green", 10, phys, TG_SPECIES, dt), ranks=2, out=tmp_path / "dec",
                               progress=False)
    sim.run()
    a, b = ref.model.output(["c1", "c2", "u"]), sim.model.output(["c1", "c2", "u"])
    assert min(np.abs(a[c] - init[c]).max() for c in ("c1", "c2")) > 0.03  # carried and diffused
    sp = {c: float(np.abs(a[c] - b[c]).max() / np.abs(a[c]).max()) for c in a}
    g, ref_g, dec_g = _compare("taylor_green", 10, {"solver": "gmres"}, 2, tmp_path / "gmres")
    g_fine, _, _ = _compare("taylor_green", 10, {"solver": "gmres", "tol": 1e-11}, 2, tmp_path / "gmres_fine")
    print(f"taylor_green species, 2 ranks vs one process: {sp}; gmres tol 1e-8 {g}, 1e-11 {g_fine}; pressure "
          f"iterations {ref_g.solve_iterations} (one process, Warp's count), {dec_g.ranks[0].model.solve_iterations}")
    assert max(sp[c] for c in ("c1", "c2")) < 5e-9 and sp["u"] < 3e-7, sp
    assert max(g[f] for f in ("u", "v")) < 5e-7 and g["pressure"] < 1e-4, g
    assert all(g_fine[f] < 1e-2 * g[f] for f in g), (g, g_fine)
    assert ref_g.solver == "gmres" and all(r.model.solver == "gmres" for r in dec_g.ranks)


POISSON_SETS = ["particles.spacing=0.04", "output.png=false", "output.usd=false"]


@pytest.mark.parametrize("ranks", [2, 3])
def test_poisson_gmres_matches_single_domain(ranks, tmp_path):
    """The built-in poisson scene (manufactured solution) with physics.solver = 'gmres': the
    distributed left-Jacobi GMRES(50) against linear.solve's GMRES on one process. Its solution
    satisfies the globally assembled matrix to the tolerance (tol 1e-10; GMRES stops on the true
    residual: measured 7.4e-11 in 82 iterations, Warp's GMRES on one process 100 by its count; a
    6.3e-11 relative difference to the one-process solution, 2 and 3 ranks alike. When it stopped
    on the preconditioned residual: 3.3e-10 in 78, 4.1e-10) and has the one-process error against
    the exact solution."""
    import warp as wp

    from pntwrks_warp import linear
    from pntwrks_warp.scene import load_scene

    sets = POISSON_SETS + ["physics.solver=gmres"]
    ref = Simulation(load_scene("poisson", sets), out=tmp_path / "single", progress=False)
    s_ref = ref.run()
    sim = DecomposedSimulation(load_scene("poisson", sets), ranks=ranks, out=tmp_path / "dec", progress=False)
    s = sim.run()
    u0, u = ref.model.output(["u"])["u"], sim.model.output(["u"])["u"]
    kw, b = ref.model._system()
    rn, bn = linear.true_residual(linear.assemble(ref.model.op, **kw),
                                  wp.array(u[ref.particles.perm].astype(np.float64), dtype=wp.float64), b)
    diff = float(np.abs(u - u0).max() / np.abs(u0).max())
    print(f"poisson gmres, {ranks} ranks: true residual {rn / bn:.3g}, difference {diff:.3g}, iterations "
          f"{s['solve']['iterations']} (one process {s_ref['solve']['iterations']}), error_max {s['error_max']:.6g}")
    assert s["solve"]["method"] == "gmres" and s["solve"]["distributed"]
    assert rn / bn <= ref.model.params.tol and abs(rn / bn - s["solve"]["residual"]) < 1e-3 * ref.model.params.tol
    assert diff < 5e-10, diff
    assert abs(s["error_max"] - s_ref["error_max"]) < 1e-8


def _plate_hole(phys):
    from pntwrks_warp.scene import load_scene

    sc = load_scene("plate_hole")
    sc.physics = {**sc.physics, **phys}
    sc.particles.spacing = 0.125  # 1038 points
    sc.output.usd = sc.output.png = False
    return sc


@pytest.mark.parametrize("ranks", [2, 3])
def test_static_elasticity_matches_single_domain(ranks, tmp_path):
    """The Kirsch plate (built-in plate_hole, static: one solve of the global stiffness system,
    2 x N unknowns, traction rows on the hole, the outer faces and the symmetry faces crossing the
    cuts), coarsened to h = 1/8, with physics.preconditioner = 'diag' on both (the scene's AMG is
    refused decomposed: test_static_elasticity_with_amg_is_refused), against the single process.
    Measured at tol 1e-10: displacement 3.4e-11, stress 3.0e-11 relative (2 ranks; 3 ranks 4.3e-11 /
    3.3e-11), BiCGSTAB + Jacobi 250 iterations on one process (Warp's count, checked every 10)
    and 250 (258 on 3 ranks) distributed; with the scene's AMG one process needs 100. At tol 1e-12:
    5.1e-13 / 4.6e-13."""
    def run(phys, out):
        ref = Simulation(_plate_hole(phys), progress=False, out=out / "single")
        s_ref = ref.run()
        sim = DecomposedSimulation(_plate_hole(phys), ranks=ranks, out=out / "dec", progress=False)
        s = sim.run()
        f = ["displacement", "stress"]
        a, b = ref.model.output(f), sim.model.output(f)
        return {k: float(np.abs(a[k] - b[k]).max() / np.abs(a[k]).max()) for k in f}, s_ref, s, a

    err, s_ref, s, a = run({"preconditioner": "diag"}, tmp_path)
    print(f"plate_hole static, {ranks} ranks vs one process, tol 1e-10: {err}; iterations {s_ref['solve']} (one "
          f"process), {s['solve']} (ranks)")
    assert s["solve"]["distributed"] and s["solve"]["residual"] < 1e-9
    assert np.abs(a["displacement"]).max() > 1e-3  # a real deformation (0.03 m)
    assert max(err.values()) < 2e-10, err
    if ranks == 2:
        fine, _, _, _ = run({"preconditioner": "diag", "tol": 1e-12}, tmp_path / "fine")
        print(f"plate_hole static, 2 ranks, tol 1e-12: {fine}")
        assert all(fine[k] < 0.1 * err[k] for k in err), (err, fine)


def test_static_elasticity_with_amg_is_refused(tmp_path):
    """The built-in plate_hole's default AMG preconditioner: refused decomposed with the reason
    (the hierarchy is built from the whole matrix on one process), not silently replaced."""
    from pntwrks_warp.errors import InvalidSceneError

    with pytest.raises(InvalidSceneError, match="preconditioner = 'amg'.*Jacobi.*AMG hierarchy"):
        DecomposedSimulation(_plate_hole({}), ranks=2, out=tmp_path, progress=False)


def test_natural_convection_on_two_mpi_processes(tmp_path):
    """``mpiexec -n 2 pntwrks run natural_convection`` (the buoyant cavity, Ra 1e3, 20 steps of
    the same dt, tol 1e-11) against the single process: the fields of the written frames and the
    Nusselt numbers of summary.json (reductions by MPI allgather). Measured: 1.6e-10 relative, the
    worst field of the frames; Nu 1.3e-12 absolute (of 5.43)."""
    import json

    mpi = pytest.importorskip("test_mpi")
    if mpi._mpiexec() is None or __import__("importlib").util.find_spec("mpi4py") is None:
        pytest.skip("mpi4py or mpiexec is not installed")
    sets = ["time.max_steps=20", "time.dt=0.00390625", "physics.tol=1e-11", "output.frames=1", "output.png=false",
            "output.usd=false"]
    s_ref = Simulation(__import__("pntwrks_warp.scene", fromlist=["load_scene"]).load_scene("natural_convection", sets),
                       out=tmp_path / "single", progress=False).run()
    argv = ["-m", "pntwrks_warp", "run", "natural_convection", "--out", "mpi", "--quiet"]
    rc, out, err = mpi._mpirun(2, argv + [a for s in sets for a in ("--set", s)], tmp_path)
    assert rc == 0, err
    s = json.loads(out)
    worst = mpi._compare(tmp_path / "single" / "run.h5", tmp_path / "mpi" / "run.h5", 1e-9)
    print(f"natural_convection, 2 MPI processes: {worst:.3g}; Nu {s_ref['nusselt_hot']!r} {s['nusselt_hot']!r}")
    assert s["ranks"] == 2 and s["transport"] == "mpi"
    assert abs(s["nusselt_hot"] - s_ref["nusselt_hot"]) < 1e-11 and abs(s["nusselt_cold"] - s_ref["nusselt_cold"]) < 1e-11


@pytest.mark.parametrize("ranks", [2, 3])
def test_random_initial_field_is_the_single_domain_draw(ranks, tmp_path):
    """The built-in spinodal decomposition (Cahn-Hilliard) starts from rand() noise: rank 0 draws
    it as the single-domain model does (the scene's seed, one draw per point in the internal order
    of the same neighbour build) and sends each rank its rows, so the decomposed start is the
    single domain's bit for bit (measured difference 0.0) and 30 steps later the fields agree to
    round-off (measured 2.4e-16 relative, 2 ranks), where a draw per rank would differ at O(1)."""
    ref = Simulation(_coarse("spinodal", 30), progress=False, out=tmp_path / "limit")
    dt = 0.2 * ref.dt
    ref = Simulation(_coarse("spinodal", 30, dt=dt), progress=False, out=tmp_path / "single")
    sim = DecomposedSimulation(_coarse("spinodal", 30, dt=dt), ranks=ranks, out=tmp_path / "dec", progress=False)
    a0, b0 = ref.model.output(["psi"])["psi"], sim.model.output(["psi"])["psi"]
    assert np.array_equal(a0, b0) and a0.std() > 1e-3  # noise, the same noise
    ref.run()
    sim.run()
    a, b = ref.model.output(["psi"])["psi"], sim.model.output(["psi"])["psi"]
    err = float(np.abs(a - b).max() / np.abs(a).max())
    print(f"spinodal rand() start, {ranks} ranks vs one process after 30 steps: {err:.3g}")
    assert np.abs(a - a0).max() > 1e-2 and err < 1e-13, err
