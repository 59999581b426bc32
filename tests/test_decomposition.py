"""Domain decomposition (pntwrks_warp.decomposition): slabs own every point once, halos hold every
stencil neighbour, and decomposed runs on 1, 2 and 4 ranks (threads on the CPU) equal the
single-domain Simulation to round-off, with the same output layout; tracers migrate between
slabs and still equal the single-domain run.

Reference: the single-domain run itself (the decomposition changes only the order in which
stencil terms are summed, so the results differ by float64 rounding, not by discretisation)."""

import faulthandler
import math

import numpy as np
import pytest

from pntwrks_warp.decomposition import (
    DecomposedModel,
    DecomposedSimulation,
    DecomposedTracers,
    decompose,
)
from pntwrks_warp.errors import InvalidSceneError, TooFewNeighborsError
from pntwrks_warp.scene import load_scene, parse_scene
from pntwrks_warp.simulation import Simulation, build_particles
from pntwrks_warp.writers import list_frames, read_frame

BASE = """
[scene]
name = "decomposition"
model = "{model}"
dim = 2
dtype = "float64"
[domain]
lo = [0.0, 0.0]
hi = [{L}, 1.0]
periodic = [{per}, {per}]
[particles]
spacing = 0.03125
method = "jittered"
boundary = {bnd}
[neighbors]
support = 3.1
[time]
t_end = 0.05
order = 2
[output]
frames = 2
fields = ["u"]
usd = false
"""

HEAT = BASE.format(model="heat", L=1.0, per="false", bnd="true") + """
[physics]
diffusivity = 0.1
source = "x*y"
[initial]
u = "sin(pi*x)*sin(pi*y) + x"
[[boundary]]
tags = ["boundary"]
type = "dirichlet"
value = "x*t"
"""

# Dirichlet on one wall only (held by one slab), Neumann on the others: the Jacobi sweeps of
# the boundary rows couple points across the cuts along the y walls.
HEAT_NEUMANN = BASE.format(model="heat", L=1.0, per="false", bnd="true") + """
[physics]
diffusivity = 0.1
[initial]
u = "cos(pi*x) + y*y"
[[boundary]]
tags = ["xmin"]
type = "dirichlet"
value = 1.0
[[boundary]]
tags = ["xmax", "ymax", "ymin"]
type = "neumann"
value = 0.0
"""

# Fisher-KPP on a periodic 2 x 1 strip, the pulse next to the periodic seam at x = 0.
FISHER = BASE.format(model="reaction_diffusion", L=2.0, per="true", bnd="false") + """
[physics]
kind = "fisher_kpp"
diffusivity = 0.01
rate = 2.0
[initial]
u = "exp(-30*((x-0.1)**2+(y-0.5)**2))"
"""


def _single(text, tmp_path):
    sim = Simulation(parse_scene(text), out=tmp_path / "single", progress=False)
    sim.run()
    return sim


def _decomposed(text, tmp_path, ranks):
    sim = DecomposedSimulation(parse_scene(text), ranks=ranks, out=tmp_path / f"r{ranks}", progress=False)
    sim.run()
    return sim


@pytest.mark.parametrize("text, ranks", [(HEAT, 3), (FISHER, 4)], ids=["box", "periodic"])
def test_slabs_own_every_point_once_and_halos_hold_every_stencil_neighbour(text, ranks, tmp_path):
    sc = parse_scene(text)
    single = Simulation(sc, out=tmp_path, progress=False)
    glob = build_particles(parse_scene(text), "cpu", "float64")
    dec = decompose(glob.positions(), glob.domain, ranks, sc.neighbors.support * glob.spacing)
    owned = np.concatenate(dec.owned)
    assert np.array_equal(np.sort(owned), np.arange(glob.n))  # each point owned exactly once
    sizes = [len(o) for o in dec.owned]
    assert max(sizes) - min(sizes) <= 1  # equal counts
    off, idx = single.model.neighbors.to_numpy(original=True)
    model = DecomposedModel(parse_scene(text), glob, ranks)
    for r in model.ranks:
        assert not np.intersect1d(dec.owned[r.q], dec.halo[r.q]).size
        local = set(dec.local(r.q).tolist())
        loff, lidx = r.model.neighbors.to_numpy(original=True)
        for k, g in enumerate(dec.owned[r.q]):
            want = set(idx[off[g]:off[g + 1]].tolist())
            assert want <= local  # the halo holds every stencil neighbour
            assert set(r.gidx[lidx[loff[k]:loff[k + 1]]].tolist()) == want  # and the stencil is the same
    if sc.domain.periodic[0]:  # the first and last slabs meet through the periodic seam
        assert np.isin(dec.owned[ranks - 1], dec.halo[0]).any()
    model.close()


@pytest.mark.parametrize("ranks", [1, 2, 4])
def test_heat_dirichlet_matches_single_domain(ranks, tmp_path):
    ref = _single(HEAT, tmp_path)
    sim = _decomposed(HEAT, tmp_path, ranks)
    assert sim.steps_per_frame == ref.steps_per_frame and sim.dt == ref.dt
    u0, u = ref.model.output(["u"])["u"], sim.model.output(["u"])["u"]
    init = read_frame(tmp_path / "single" / "run.h5", 0).fields["u"]
    assert np.abs(u0 - init).max() > 1e-2  # the run changed the field: the comparison can fail
    err = np.abs(u - u0).max() / np.abs(u0).max()
    assert err < 1e-13, err  # measured 0 (1 rank), 1.5e-16 (2 and 4 ranks)


@pytest.mark.parametrize("text, ranks", [(FISHER, 2), (HEAT_NEUMANN, 2), (HEAT_NEUMANN, 4)],
                         ids=["fisher-periodic-2", "neumann-2", "neumann-4"])
def test_periodic_and_neumann_runs_match_single_domain(text, ranks, tmp_path):
    ref = _single(text, tmp_path)
    sim = _decomposed(text, tmp_path, ranks)
    assert sim.steps_per_frame == ref.steps_per_frame
    # dt limits: each rank's own power iteration; the global minimum is within a few % of the
    # single-domain estimate (measured 0.2-0.5 %)
    assert abs(sim.dt_limit / ref.dt_limit - 1) < 0.05
    u0, u = ref.model.output(["u"])["u"], sim.model.output(["u"])["u"]
    init = read_frame(tmp_path / "single" / "run.h5", 0).fields["u"]
    assert np.abs(u0 - init).max() > 1e-2  # measured 0.18 (Fisher): the comparison can fail
    err = np.abs(u - u0).max() / np.abs(u0).max()
    assert err < 1e-13, err  # measured: Fisher 0, Neumann 2.8e-16 (2 ranks), 5.6e-16 (4 ranks)


def test_hdf5_output_has_the_single_domain_layout(tmp_path):
    ref = _single(HEAT, tmp_path)
    sim = _decomposed(HEAT, tmp_path, 2)
    a, b = tmp_path / "single" / "run.h5", tmp_path / "r2" / "run.h5"
    assert list_frames(a) == list_frames(b)
    for k in range(len(list_frames(a))):
        fa, fb = read_frame(a, k), read_frame(b, k)
        assert np.array_equal(fa.positions, fb.positions)
        assert sorted(fa.fields) == sorted(fb.fields)
        for name in fa.fields:
            assert fa.fields[name].shape == fb.fields[name].shape and fa.fields[name].dtype == fb.fields[name].dtype
            np.testing.assert_allclose(fb.fields[name], fa.fields[name], rtol=0, atol=1e-14)
    assert read_frame(b).metadata["ranks"] == 2
    for name in ("summary.json", "run.xdmf"):
        assert (tmp_path / "r2" / name).exists()
    assert sim.frame_index == ref.frame_index


@pytest.mark.parametrize("model, physics, why", [
    ("navier_stokes", '[physics]\npreconditioner = "amg"', "AMG hierarchy .* built from the whole assembled matrix"),
    ("elasticity", '[physics]\nsolver = "static"\npreconditioner = "amg"', "global stiffness system .* AMG"),
    ("poisson", '[physics]\nsolver = "cg"', "symmetric"),
    ("poisson", '[physics]\npreconditioner = "amg"', "a distributed AMG .* is not implemented"),
])
def test_models_that_need_an_undistributed_solve_are_refused(model, physics, why, tmp_path):
    text = BASE.format(model=model, L=1.0, per="true", bnd="false").replace('fields = ["u"]', "fields = []") + physics
    with pytest.raises(InvalidSceneError, match=f"{model}.*{why}"):
        DecomposedSimulation(parse_scene(text), ranks=2, out=tmp_path, progress=False)


def _ns_errors(name, steps, tol, ranks, tmp_path):
    """navier_stokes scene ``name`` coarsened, ``steps`` steps of the same dt on one process and on
    ``ranks`` thread ranks, pressure tolerance ``tol``: the max difference per field relative to
    max |field|, and both models."""
    phys = {"tol": tol}
    ref = Simulation(_coarse(name, steps, phys), progress=False, out=tmp_path / "s0")
    dt = 0.5 * ref.dt
    ref = Simulation(_coarse(name, steps, phys, dt=dt), progress=False, out=tmp_path / "single")
    fields = list(ref.model.fields)
    init = ref.model.output(fields)
    ref.run()
    sim = DecomposedSimulation(_coarse(name, steps, phys, dt=dt), ranks=ranks, out=tmp_path / f"dec{tol:g}",
                               progress=False)
    sim.run()
    assert sim.dt == ref.dt and sim.step_index == ref.step_index == steps
    a, b = ref.model.output(fields), sim.model.output(fields)
    assert min(np.abs(a[f] - init[f]).max() for f in fields) > 1e-3  # the run changed every field
    return {f: float(np.abs(a[f] - b[f]).max() / np.abs(a[f]).max()) for f in fields}, ref.model, sim.model


def test_navier_stokes_taylor_green_distributed_pressure_solve_matches_single_domain(tmp_path):
    """The periodic Taylor-Green vortex (built-in scene, jittered points, coarsened) on 2 thread
    ranks against the single process: 20 projection steps of the same dt, float64, the pressure
    solved by BiCGSTAB + Jacobi on both (the bordered pure-Neumann system: on the ranks lambda is
    replicated and the mean-value row reduced). Reference: the single process; the two solves
    stop at different iterates within the tolerance, so the difference is the solver's, and it
    must fall with physics.tol (measured: velocity 5.3e-8 / 9.0e-8, pressure 8.7e-6 relative at
    tol 1e-8; 2.1e-11 / 1.4e-11 / 3.6e-9 at tol 1e-11), not stay at a discretisation-size level."""
    coarse, ref, dec = _ns_errors("taylor_green", 20, 1e-8, 2, tmp_path)
    fine, _, _ = _ns_errors("taylor_green", 20, 1e-11, 2, tmp_path)
    print(f"taylor_green, 2 ranks vs one process: tol 1e-8 {coarse}, tol 1e-11 {fine}")
    assert max(coarse[f] for f in ("u", "v")) < 1e-6 and coarse["pressure"] < 1e-4, coarse
    assert all(fine[f] < 1e-2 * coarse[f] for f in coarse), (coarse, fine)  # tol 1000x smaller
    assert all(r.model.solves == ref.solves for r in dec.ranks)


def test_navier_stokes_cavity_runs_decomposed(tmp_path):
    """The lid-driven cavity (walls: Dirichlet velocity rows swept on owned rows with halo
    refreshes; pure-Neumann pressure, bordered) on 2 thread ranks against the single process, 10
    steps of the same dt, tol 1e-8: BiCGSTAB breaks down on the bordered cavity system on both
    (measured at step 1), and both continue with GMRES. Reference: the single process (measured
    u, v, pressure 3.0e-7 / 1.0e-6 / 1.4e-6 relative; 2.6e-7 / 8.9e-7 / 1.7e-6 when the distributed
    GMRES stopped on the Jacobi-scaled residual: now on the true one, 1187 iterations for the 11
    solves instead of 1211, true residual 0.86-0.95 x tol instead of 0.58-0.74)."""
    err, ref, dec = _ns_errors("cavity", 10, 1e-8, 2, tmp_path)
    print(f"cavity, 2 ranks vs one process: {err}")
    assert max(err.values()) < 1e-5, err
    assert ref.solver_switched == "step 1" and all(r.model.solver_switched == "step 1" for r in dec.ranks)
    assert dec.summary()["pressure_solve"]["method"] == "gmres"


def _coarse(name, steps, physics=None, initial=None, dt=None):
    """Built-in scene ``name`` at about 2000 points (as tests/test_scene_limits.py coarsens them),
    float64, ``steps`` steps in one frame, no files but the HDF5 run."""
    sc = load_scene(name)
    ext = [h - lo for lo, h in zip(sc.domain.lo, sc.domain.hi)]
    sc.particles.spacing = max(sc.particles.spacing, min(min(ext) / 12, (math.prod(ext) / 2000) ** 0.5))
    sc.output.usd = sc.output.png = False
    sc.scene.dtype, sc.time.max_steps, sc.output.frames = "float64", steps, 1
    sc.physics = {**(sc.physics or {}), **(physics or {})}
    if initial:
        sc.initial = initial
    if dt:
        sc.time.dt = dt
    return sc


# spinodal's initial psi is rand() noise, drawn per rank: a smooth field instead
SMOOTH_PSI = {"psi": "0.05 * sin(2 * pi * x) * cos(4 * pi * y) + 0.03 * sin(6 * pi * (x + y))"}


@pytest.mark.parametrize("name, ranks, physics, initial, measured", [
    ("level_set_rotation", 2, None, None, 2.3e-17),
    ("level_set_ginzburg_landau", 2, None, None, 0.0),
    ("level_set_conservative", 4, None, None, 2.2e-16),  # the global mass fix; reinitialised every 5 steps
    ("allen_cahn_circle", 2, None, None, 1.1e-16),
    ("allen_cahn_circle", 2, {"conservation": "lagrange"}, None, 2.2e-16),
    ("allen_cahn_circle", 2, {"conservation": "brassel_bretin"}, None, 2.2e-16),
    ("dendrite", 2, None, None, 2.4e-33),
    ("cavity_ac", 2, None, None, 3.2e-17),
    ("taylor_green_ac", 2, None, None, 2.8e-17),  # periodic: the pressure drift removed across ranks
    ("spinodal", 2, None, SMOOTH_PSI, 1.6e-16),
    ("spinodal", 4, None, SMOOTH_PSI, 8.2e-17),
], ids=["level_set", "ginzburg_landau", "conservative-4", "allen_cahn", "allen_cahn-lagrange",
        "allen_cahn-brassel_bretin", "dendrite",
        "cavity_ac", "taylor_green_ac", "cahn_hilliard", "cahn_hilliard-4"])
def test_builtin_field_scenes_match_single_domain(name, ranks, physics, initial, measured, tmp_path):
    """The coarsened built-in scene of each decomposable model (level set, Allen-Cahn, dendrite,
    artificial compressibility, Cahn-Hilliard) on thread ranks against the single process (the
    reference: only the order of the stencil sums differs), 30 steps of the same dt, float64. Halos
    are ``halo_supports`` supports wide where the rhs reads a derivative at the neighbours; global
    maxima and volume sums (mass fixes, Lagrange multiplier, pressure drift) are reduced across
    ranks. ``measured``: the max difference relative to max |field| (comment)."""
    ref = Simulation(_coarse(name, 30, physics, initial), progress=False, out=tmp_path / "single")
    auto = ref.dt
    dt = 0.2 * auto  # the same dt on both (each measures its own spectrum)
    ref = Simulation(_coarse(name, 30, physics, initial, dt), progress=False, out=tmp_path / "single")
    fields = list(ref.model.fields)
    init = ref.model.output(fields)
    ref.run()
    sim = DecomposedSimulation(_coarse(name, 30, physics, initial, dt), ranks=ranks, out=tmp_path / "dec",
                               progress=False)
    dt_auto = sim.dt_limit  # the halo rows are left out of every estimate: the single process's to a few %
    sim.run()
    assert sim.dt == ref.dt and sim.step_index == ref.step_index == 30
    assert abs(dt_auto / ref.dt_limit - 1) < 0.05, (dt_auto, ref.dt_limit)
    a, b = ref.model.output(fields), sim.model.output(fields)
    assert max(np.abs(a[f] - init[f]).max() for f in fields) > 1e-6  # the run changed the state
    err = {f: float(np.abs(a[f] - b[f]).max() / max(np.abs(a[f]).max(), 1e-300)) for f in fields}
    print(f"{name} on {ranks} ranks vs one process: {err} (measured {measured:g})")
    assert max(err.values()) < 1e-13, err


@pytest.mark.parametrize("name, ranks, physics, measured", [
    ("cantilever_plate", 2, None, (1.0e-15, 1.4e-14)),
    ("cantilever_plate", 4, None, (8.4e-16, 1.5e-14)),
    # dynamic relaxation of the Kirsch plate: traction rows on the outer faces, the hole and the
    # symmetry faces, all crossing the cuts
    ("plate_hole", 2, {"solver": "dynamic", "preconditioner": "diag", "damping": 20.0}, (3.5e-16, 1.8e-14)),
], ids=["cantilever-2", "cantilever-4", "plate_hole-dynamic-2"])
def test_elasticity_matches_single_domain(name, ranks, physics, measured, tmp_path):
    """Linear elasticity (velocity Verlet, the traction rows' Jacobi sweeps with the halo refreshed
    after each, Rayleigh damping) on the coarsened built-in scene, 30 steps of the same dt and the
    same Rayleigh beta, float64, on thread ranks against the single process (the reference).
    ``measured``: max difference of the displacement, velocity relative to their largest value.
    The velocity's is the larger because rounding differences sit in the fastest modes (omega_max /
    omega_1 ~ 100 here): the single process itself, started from an initial velocity changed by
    1e-15 relative, differs by 1.7e-14 in the velocity after these 30 steps (measured). The
    energies and the deformed points written are the single process's; the default beta (from
    the largest omega_max of the ranks, halo rows held) is the single process's to a few %."""
    phys = dict(physics or {})
    ref = Simulation(_coarse(name, 30, phys), progress=False, out=tmp_path / "auto")
    dt, beta = ref.dt, ref.model.beta
    auto = DecomposedSimulation(_coarse(name, 30, phys), ranks=ranks, out=tmp_path / "dec_auto", progress=False)
    assert abs(auto.model.ranks[0].model.beta / beta - 1) < 0.05
    assert abs(auto.dt_limit / ref.dt_limit - 1) < 0.05
    auto.model.close()
    phys["rayleigh_beta"] = beta
    ref = Simulation(_coarse(name, 30, phys, dt=dt), progress=False, out=tmp_path / "single")
    names = ["displacement", "velocity"]
    init = ref.model.output(names)
    ref.run()
    sim = DecomposedSimulation(_coarse(name, 30, phys, dt=dt), ranks=ranks, out=tmp_path / "dec", progress=False)
    summary = sim.run()
    assert sim.dt == ref.dt and sim.step_index == ref.step_index == 30
    a, b = ref.model.output(names), sim.model.output(names)
    assert np.abs(a["displacement"] - init["displacement"]).max() > 1e-3 * np.abs(a["displacement"]).max()
    err = [float(np.abs(a[k] - b[k]).max() / np.abs(a[k]).max()) for k in names]
    print(f"{name} on {ranks} ranks vs one process: displacement, velocity {err} (measured {measured})")
    assert err[0] < 1e-13 and err[1] < 1e-12, err
    d = ref.model.diagnostics()
    for k in ("energy", "kinetic_energy", "strain_energy", "max_displacement", "max_von_mises"):
        assert summary["final"][k] == pytest.approx(d[k], rel=1e-12), k
    assert summary["final"]["traction_residual"] == pytest.approx(d["traction_residual"], rel=1e-6, abs=1e-9)
    fa, fb = read_frame(tmp_path / "single" / "run.h5"), read_frame(tmp_path / "dec" / "run.h5")
    moved = np.abs(fb.positions - read_frame(tmp_path / "dec" / "run.h5", 0).positions).max()
    assert moved > 0.5 * np.abs(a["displacement"] - init["displacement"]).max()  # the deformed points x0 + u
    assert np.abs(fa.positions - fb.positions).max() <= 1e-14 * np.abs(fa.positions).max()
    assert sorted(fa.fields) == sorted(fb.fields)


BEAM_3D = """
[scene]
name = "clamped 3D beam"
model = "elasticity"
dim = 3
dtype = "float64"
[domain]
lo = [0.0, 0.0, 0.0]
hi = [1.0, 0.25, 0.25]
[particles]
method = "lattice"
spacing = 0.0625
boundary = true
[physics]
E = 1.0e5
nu = 0.3
rho = 1.0
{beta}
[initial]
vy = "0.01 * x * x"
[[boundary]]
tags = ["xmin"]
field = "ux"
[[boundary]]
tags = ["xmin"]
field = "uy"
[[boundary]]
tags = ["xmin"]
field = "uz"
[time]
t_end = 1.0
max_steps = 20
{dt}
[output]
frames = 1
usd = false
png = false
"""


def test_elasticity_3d_matches_single_domain(tmp_path):
    """The same code path in 3D: a clamped beam (425 points, traction-free faces, the model's
    default output fields), 20 steps on 2 thread ranks against the single process, same dt and
    beta, float64. Measured: 4.6e-16 displacement, 1.0e-14 velocity relative."""
    auto = Simulation(parse_scene(BEAM_3D.format(beta="", dt="")), out=tmp_path / "auto", progress=False)
    text = BEAM_3D.format(beta=f"rayleigh_beta = {auto.model.beta!r}", dt=f"dt = {auto.dt!r}")
    ref = Simulation(parse_scene(text), out=tmp_path / "single", progress=False)
    ref.run()
    sim = DecomposedSimulation(parse_scene(text), ranks=2, out=tmp_path / "dec", progress=False)
    sim.run()
    names = ["displacement", "velocity"]
    a, b = ref.model.output(names), sim.model.output(names)
    assert np.abs(a["displacement"]).max() > 1e-6  # the beam moved
    err = [float(np.abs(a[k] - b[k]).max() / np.abs(a[k]).max()) for k in names]
    assert err[0] < 1e-13 and err[1] < 1e-12, err
    fa, fb = read_frame(tmp_path / "single" / "run.h5"), read_frame(tmp_path / "dec" / "run.h5")
    assert sorted(fa.fields) == sorted(fb.fields)  # the default outputs


def test_mls_rim_halo_stencils_may_fail(tmp_path):
    """With MLS a rim halo row of the coarsened Allen-Cahn circle has a singular moment matrix (4
    neighbours for 6 unknowns; the single process has all of them): allowed there, the run equals
    the single process (measured 3.2e-16 relative, 10 steps)."""
    def scene():
        sc = _coarse("allen_cahn_circle", 10, dt=2e-5)
        sc.operator.method, sc.operator.weight = "mls", None
        return sc

    ref = Simulation(scene(), progress=False, out=tmp_path / "single")
    init = ref.model.output(["psi"])["psi"]
    ref.run()
    sim = DecomposedSimulation(scene(), ranks=2, out=tmp_path / "dec", progress=False)
    assert any(r.model.op.status.numpy().any() for r in sim.model.ranks)  # a rim stencil failed
    sim.run()
    a, b = ref.model.output(["psi"])["psi"], sim.model.output(["psi"])["psi"]
    assert np.abs(a - init).max() > 1e-3
    err = np.abs(a - b).max() / np.abs(a).max()
    print("MLS allen_cahn_circle on 2 ranks vs one process:", err)
    assert err < 1e-13, err


def test_failed_stencils_of_owned_points_are_refused(tmp_path):
    """Rim halo rows may have unsolvable (truncated) stencils; an owned point whose stencil cannot
    be solved is refused as by the single process, naming it."""
    sc = _coarse("allen_cahn_circle", 2)
    sc.neighbors.support, sc.neighbors.min_neighbors = 1.05, 0  # the 4 lattice neighbours: order 2 needs 5
    with pytest.raises(TooFewNeighborsError, match="original indices"):
        Simulation(sc, progress=False, out=tmp_path / "single")
    sc = _coarse("allen_cahn_circle", 2)
    sc.neighbors.support, sc.neighbors.min_neighbors = 1.05, 0
    with pytest.raises(TooFewNeighborsError, match="original indices"):
        DecomposedSimulation(sc, ranks=2, out=tmp_path / "dec", progress=False)


def test_staged_copies_through_receive_buffers_match(tmp_path):
    # staged=True sends halo values through a buffer on the holder's device, the path two devices
    # take (there a peer copy); 3 ranks on two device entries (both the CPU here)
    ref = _single(HEAT_NEUMANN, tmp_path)
    sc = parse_scene(HEAT_NEUMANN)
    model = DecomposedModel(sc, build_particles(sc, "cpu", "float64"), 3, ["cpu", "cpu"], staged=True)
    assert any(recv is not None for r in model.ranks for _, recv, _ in r.recvs)
    for _ in range(2 * ref.steps_per_frame):
        model.step(ref.dt)
    u0, u = ref.model.output(["u"])["u"], model.output(["u"])["u"]
    assert abs(model.t - ref.model.t) < 1e-15
    err = np.abs(u - u0).max() / np.abs(u0).max()
    assert err < 1e-13, err  # measured 5.6e-16
    model.close()


TRACERS = """
[scene]
name = "decomposed vortex"
dim = 2
dtype = "float64"
[domain]
lo = [0.0, 0.0]
hi = [1.0, 1.0]
[particles]
spacing = 0.025
[[phases]]
center = [0.5, 0.75]
radius = 0.15
[motion]
velocity = "single_vortex"
period = 2.0
[time]
t_end = 1.0
cfl = 0.5
[output]
frames = 4
fields = ["phase", "color", "displacement"]
color_by = "color"
usd = false
"""


@pytest.mark.parametrize("ranks", [2, 4])
def test_tracers_migrate_between_slabs_and_match_single_domain(ranks, tmp_path):
    ref = _single(TRACERS, tmp_path)
    sim = _decomposed(TRACERS, tmp_path, ranks)
    assert isinstance(sim.model, DecomposedTracers) and sim.dt == ref.dt
    first = sim.model._owners(read_frame(tmp_path / f"r{ranks}" / "run.h5", 0).positions)
    moved = int((first != sim.model.owner).sum())
    assert moved > 50 and sim.model.migrations >= 1  # measured: particles change slab at every frame
    a, b = tmp_path / "single" / "run.h5", tmp_path / f"r{ranks}" / "run.h5"
    assert list_frames(a) == list_frames(b)
    for k in range(len(list_frames(a))):
        fa, fb = read_frame(a, k), read_frame(b, k)
        assert sorted(fa.fields) == sorted(fb.fields)
        assert np.abs(fa.positions - fb.positions).max() < 1e-14  # measured 0
        assert np.abs(fa.fields["color"] - fb.fields["color"]).max() < 1e-12  # measured 0


POISSON_SETS = ["particles.spacing=0.04", "output.png=false", "output.usd=false"]


# Dirichlet on the x = 0 wall alone, the exact normal derivative on the others: of 3 slabs only
# the first holds a Dirichlet row
ONE_WALL = ['boundary[0].tags=["xmin"]', 'boundary[1].tags=["xmax", "ymin", "ymax"]',
            'boundary[1].value="nx*(pi*cos(pi*x)*sin(2*pi*y) + 2*x) + ny*2*pi*sin(pi*x)*cos(2*pi*y)"']


@pytest.mark.parametrize("extra, ranks", [([], 2), ([], 4), (ONE_WALL, 3)], ids=["2", "4", "one-dirichlet-wall-3"])
def test_poisson_distributed_solve_matches_single_domain(extra, ranks, tmp_path):
    """The built-in poisson scene (manufactured solution, Dirichlet + Neumann) by the distributed
    BiCGSTAB: its solution satisfies the single-domain matrix to the solver tolerance (the true
    residual of the gathered u with the globally assembled matrix) and equals the single-domain
    solve to what that tolerance allows."""
    import warp as wp

    from pntwrks_warp import linear
    from pntwrks_warp.scene import load_scene

    sets = POISSON_SETS + extra
    ref = Simulation(load_scene("poisson", sets), out=tmp_path / "single", progress=False)
    s_ref = ref.run()
    sim = DecomposedSimulation(load_scene("poisson", sets), ranks=ranks, out=tmp_path / "dec", progress=False)
    s = sim.run()
    assert s["solve"]["distributed"] and s["solve"]["iterations"] > 10
    u0, u = ref.model.output(["u"])["u"], sim.model.output(["u"])["u"]
    kw, b = ref.model._system()
    A = linear.assemble(ref.model.op, **kw)
    rn, bn = linear.true_residual(A, wp.array(u[ref.particles.perm].astype(np.float64), dtype=wp.float64), b)
    tol = ref.model.params.tol
    assert rn / bn < 10 * tol, rn / bn  # measured 6.9e-11 (2 ranks), 7.8e-11 (4), 3.0e-11 (one wall): tol 1e-10
    assert abs(rn / bn - s["solve"]["residual"]) < 1e-3 * tol  # the distributed residual is the global one
    assert np.abs(u - u0).max() / np.abs(u0).max() < 1e-8  # measured 5e-11, 8e-11, 7.7e-10
    assert abs(s["error_max"] - s_ref["error_max"]) < 1e-8  # against the exact solution: 0.0183 both


def test_restart_on_another_rank_count_matches_the_single_domain_restart(tmp_path):
    """A 2-rank run stopped after frame 1 continues on 3 ranks from that frame's fields, as the
    single-domain Simulation.restart does from the same file (both restart the AB history)."""
    import shutil

    sc = parse_scene(HEAT)
    sc.time.max_steps = 6  # frames 0 and 1 (6 steps a frame)
    DecomposedSimulation(sc, ranks=2, out=tmp_path / "a", progress=False).run()
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    Simulation.restart(tmp_path / "a" / "run.h5", frame=1, progress=False).resume()
    sim = DecomposedSimulation.restart(tmp_path / "b" / "run.h5", frame=1, ranks=3, progress=False)
    assert any("continued on 3 ranks" in n for n in sim.notes)
    sim.resume()
    a, b = tmp_path / "a" / "run.h5", tmp_path / "b" / "run.h5"
    assert list_frames(a) == list_frames(b) and len(list_frames(b)) == 3
    ua, ub = read_frame(a).fields["u"], read_frame(b).fields["u"]
    assert np.abs(ua - read_frame(a, 1).fields["u"]).max() > 1e-3  # the continuation changed the field
    assert np.abs(ua - ub).max() / np.abs(ua).max() < 1e-13  # measured 1.5e-16
    assert read_frame(b).metadata["ranks"] == 2  # the file keeps its first run's metadata


def _two_ranks_continued_on_three(sc, tmp_path):
    """Run ``sc`` (frames every 10 steps, stopped after 20) on 2 ranks into tmp_path/a, copy it to
    tmp_path/b, continue a from frame 1 by the single-domain Simulation.restart and b on 3 ranks,
    both to step 30; returns the last frames of a and b and frame 1 of a."""
    import shutil

    DecomposedSimulation(sc, ranks=2, out=tmp_path / "a", progress=False).run()
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    Simulation.restart(tmp_path / "a" / "run.h5", frame=1, progress=False, max_steps=30).resume()
    DecomposedSimulation.restart(tmp_path / "b" / "run.h5", frame=1, ranks=3, progress=False, max_steps=30).resume()
    fa, fb = read_frame(tmp_path / "a" / "run.h5"), read_frame(tmp_path / "b" / "run.h5")
    assert fa.step == fb.step == 30 and sorted(fa.fields) == sorted(fb.fields)
    return fa, fb, read_frame(tmp_path / "a" / "run.h5", 1)


@pytest.mark.parametrize("name", ["taylor_green_ac", "level_set_conservative", "cantilever_plate"])
def test_new_models_restart_on_another_rank_count(name, tmp_path):
    """A 2-rank run of the coarsened built-in scene continues from frame 1 on 3 ranks as the
    single-domain Simulation.restart does from the same file; artificial compressibility writes
    'velocity' (no u, v fields), elasticity 'displacement' and 'velocity', which the restart
    splits (elasticity: the boundary rows swept again and the acceleration from the frame, as one
    process restarting from fields). Measured: 1.1e-16 relative (AC, level set); elasticity 2.9e-16
    displacement, 5.9e-15 velocity, 1.0e-13 stress (the rounding of its fastest modes,
    test_elasticity_matches_single_domain)."""
    first = Simulation(_coarse(name, 1), progress=False, out=tmp_path / "x")
    dt = 0.2 * first.dt
    sc = _coarse(name, 20, {"rayleigh_beta": first.model.beta} if name == "cantilever_plate" else None, dt=dt)
    sc.output.frames, sc.time.t_end = 4, 40 * dt  # frames every 10 steps, stopped after 20
    fa, fb, f1 = _two_ranks_continued_on_three(sc, tmp_path)
    field = next(f for f in ("pressure", "psi", "displacement") if f in fa.fields)
    change = np.abs(fa.fields[field] - f1.fields[field]).max() / np.abs(fa.fields[field]).max()
    assert change > 1e-4, change  # the continuation changed the state
    err = {k: float(np.abs(fa.fields[k] - fb.fields[k]).max() / max(np.abs(fa.fields[k]).max(), 1e-300))
           for k in fa.fields}
    print(name, err)
    assert max(err.values()) < (1e-12 if name == "cantilever_plate" else 1e-13), err


# channel flow into a 2 x 1 channel, pressure Dirichlet at the outflow (on the last slab only):
# the pressure system is not bordered
CHANNEL = """
[scene]
name = "channel"
model = "navier_stokes"
dim = 2
dtype = "float64"
[domain]
lo = [0.0, 0.0]
hi = [2.0, 1.0]
[particles]
spacing = 0.0625
method = "jittered"
boundary = true
[neighbors]
support = 3.1
[physics]
nu = 0.05
tol = 1e-10
[initial]
u = "0.0"
v = "0.0"
[time]
t_end = 1.0
max_steps = 10
dt = {dt}
[output]
frames = 1
fields = ["velocity", "pressure"]
usd = false
png = false
[[boundary]]
tags = ["ymin", "ymax"]
type = "dirichlet"
value = 0.0
field = "u"
[[boundary]]
tags = ["ymin", "ymax", "xmin"]
type = "dirichlet"
value = 0.0
field = "v"
[[boundary]]
tags = ["xmin"]
type = "dirichlet"
value = "4*y*(1-y)"
field = "u"
[[boundary]]
tags = ["xmax"]
type = "neumann"
value = 0.0
field = "u"
[[boundary]]
tags = ["xmax"]
type = "neumann"
value = 0.0
field = "v"
[[boundary]]
tags = ["xmax"]
type = "dirichlet"
value = 0.0
field = "pressure"
"""


def test_navier_stokes_outflow_channel_runs_decomposed(tmp_path):
    """Parabolic inflow, no-slip walls, a pressure Dirichlet outflow held by one of the 2 thread
    ranks (the system not bordered on any rank), 10 steps of the same dt, pressure tol 1e-10,
    against the single process (reference; measured velocity 7.7e-10, pressure 2.3e-8 relative)."""
    dt = 0.5 * Simulation(parse_scene(CHANNEL.format(dt=0.001)), progress=False, out=tmp_path / "x").dt_limit
    ref = Simulation(parse_scene(CHANNEL.format(dt=dt)), progress=False, out=tmp_path / "single")
    ref.run()
    sim = DecomposedSimulation(parse_scene(CHANNEL.format(dt=dt)), ranks=2, out=tmp_path / "dec", progress=False)
    sim.run()
    assert sim.step_index == ref.step_index == 10 and not ref.model.bordered
    assert not any(r.model.bordered for r in sim.model.ranks)
    f = ["velocity", "pressure"]
    a, b = ref.model.output(f), sim.model.output(f)
    err = {k: float(np.abs(a[k] - b[k]).max() / np.abs(a[k]).max()) for k in f}
    print("navier_stokes outflow channel, 2 ranks vs one process:", err)
    assert max(err.values()) < 1e-6, err


def test_navier_stokes_restarts_on_another_rank_count(tmp_path):
    """A 2-rank Taylor-Green run (coarsened, pressure tol 1e-11) continues from frame 1 on 3 ranks
    as the single-domain Simulation.restart does from the same file (both restart from the
    frame's velocity and pressure, phi and the history reset), to the solver's tolerance
    (measured 1.3e-8 relative in the pressure, 7e-11 in the velocity; at the default tol 1e-8: 3.7e-5
    and 1.4e-7)."""
    phys = {"tol": 1e-11}
    dt = 0.5 * Simulation(_coarse("taylor_green", 1, phys), progress=False, out=tmp_path / "x").dt
    sc = _coarse("taylor_green", 20, phys, dt=dt)
    sc.output.frames, sc.time.t_end = 4, 40 * dt  # frames every 10 steps, stopped after 20
    fa, fb, f1 = _two_ranks_continued_on_three(sc, tmp_path)
    assert np.abs(fa.fields["velocity"] - f1.fields["velocity"]).max() > 1e-3  # the continuation changed the state
    err = {k: float(np.abs(fa.fields[k] - fb.fields[k]).max() / np.abs(fa.fields[k]).max()) for k in fa.fields}
    print("navier_stokes restart on 3 ranks vs one process:", err)
    assert max(err.values()) < 1e-7, err


def test_poisson_without_any_dirichlet_row_is_refused_across_ranks(tmp_path):
    # each slab is checked together with the others: the first error is the one of the whole scene
    from pntwrks_warp.scene import load_scene

    sc = load_scene("poisson", POISSON_SETS + ['boundary[0].type="neumann"', "boundary[0].value=0.0"])
    with pytest.raises(InvalidSceneError, match="no Dirichlet or Robin condition"):
        DecomposedSimulation(sc, ranks=3, out=tmp_path, progress=False)


def test_tracers_slabs_are_cut_again_beyond_the_imbalance(tmp_path):
    # imbalance = 0: any unequal count re-cuts the slabs at the particles' quantiles; the result
    # is still the single-domain run's, and the slabs hold equal counts after each re-cut
    ref = _single(TRACERS, tmp_path)
    sim = DecomposedSimulation(parse_scene(TRACERS), ranks=3, out=tmp_path / "r3", progress=False, imbalance=0.0)
    s = sim.run()
    assert s["recuts"] >= 1  # measured 4: at every frame
    assert max(s["owned"]) - min(s["owned"]) <= 1
    for k in range(len(list_frames(tmp_path / "single" / "run.h5"))):
        fa, fb = read_frame(tmp_path / "single" / "run.h5", k), read_frame(tmp_path / "r3" / "run.h5", k)
        assert np.abs(fa.positions - fb.positions).max() < 1e-14
        assert np.abs(fa.fields["color"] - fb.fields["color"]).max() < 1e-12
    default = DecomposedSimulation(parse_scene(TRACERS), ranks=3, out=tmp_path / "d3", progress=False)
    assert default.run()["recuts"] == 0  # the incompressible vortex keeps the counts within 10 %


WCSPH_SETS = ["particles.spacing=0.004572", "time.t_end=0.1", "output.frames=2", "time.max_steps=450",
              "output.png=false", "output.usd=false", "scene.dtype=float64"]


def _wcsph_compare(a, b):
    """Largest relative difference of the last frames of two wcsph runs (positions: absolute [m])."""
    fa, fb = read_frame(a), read_frame(b)
    assert fa.step == fb.step == 450 and sorted(fa.fields) == sorted(fb.fields)
    rel = {k: float(np.abs(fa.fields[k] - fb.fields[k]).max() / np.abs(fa.fields[k]).max()) for k in fa.fields}
    print("wcsph decomposed vs single:", float(np.abs(fa.positions - fb.positions).max()), rel)
    return float(np.abs(fa.positions - fb.positions).max()), rel


@pytest.mark.parametrize("ranks", [2, 4])
def test_wcsph_dam_break_matches_single_domain(ranks, tmp_path):
    """The coarsened dam break (the Martin & Moyce scene at 2 x its spacing, 793 particles) for 450
    steps on 2 and 4 thread ranks against the single-process run (the reference: only the order
    of the neighbour sums differs). float64, measured: positions 7e-17 / 1e-16 m, velocity 5e-15 /
    7e-15 and pressure 6e-14 / 5e-14 relative (2 / 4 ranks). The particles move more than dx/2, so
    the ranks split again (2 ranks: 30 splits, 2 particles changed rank)."""
    single = Simulation(load_scene("dam_break", WCSPH_SETS), out=tmp_path / "single", progress=False).run()
    faulthandler.dump_traceback_later(120, exit=True)  # a rank thread stuck at a barrier ends the run, with stacks
    try:
        s = DecomposedSimulation(load_scene("dam_break", WCSPH_SETS), ranks=ranks, out=tmp_path / "dec",
                                 progress=False).run()
    finally:
        faulthandler.cancel_dump_traceback_later()
    assert s["splits"] >= 2 and s["migrated"] >= 1  # measured 4 splits, particles changed rank
    a = tmp_path / "single" / "run.h5"
    assert np.abs(read_frame(a).positions - read_frame(a, 0).positions).max() > 0.5 * 0.004572  # it moved
    dx, rel = _wcsph_compare(a, tmp_path / "dec" / "run.h5")
    assert dx < 1e-14 and max(rel.values()) < 1e-12, (dx, rel)
    assert abs(s["final"]["energy"] - single["final"]["energy"]) <= 1e-12 * abs(single["final"]["energy"])


def test_wcsph_verlet_matches_single_domain_and_restarts_on_another_count(tmp_path):
    """The Verlet scheme (one neighbour walk a step, the dissipative rates lagged a step: its
    previous step travels with the rows) decomposed: the coarsened dam break for 450 steps on 2
    thread ranks against the single process, and the 2-rank run's file of 225 steps restarted on
    3 ranks against the uninterrupted 2-rank run (float64). Measured: positions 4e-17 m, velocity
    3.6e-15 and pressure 3.8e-14 relative (2 ranks against one); the restart 2.8e-17 m, 3.7e-15,
    4.1e-14."""
    sets = WCSPH_SETS + ["physics.integrator='verlet'", "physics.diffusion='fourtakas'"]
    Simulation(load_scene("dam_break", sets), out=tmp_path / "single", progress=False).run()
    s = DecomposedSimulation(load_scene("dam_break", sets), ranks=2, out=tmp_path / "dec", progress=False).run()
    assert s["splits"] >= 2 and s["migrated"] >= 1
    dx, rel = _wcsph_compare(tmp_path / "single" / "run.h5", tmp_path / "dec" / "run.h5")
    assert dx < 1e-14 and max(rel.values()) < 1e-12, (dx, rel)
    half = [a for a in sets if not a.startswith("time.max_steps")] + ["time.max_steps=225"]
    DecomposedSimulation(load_scene("dam_break", half), ranks=2, out=tmp_path / "half", progress=False).run()
    sim = DecomposedSimulation.restart(tmp_path / "half" / "run.h5", ranks=3, max_steps=450, progress=False)
    assert any("continued on 3 ranks" in n for n in sim.notes), sim.notes
    sim.resume()
    dx, rel = _wcsph_compare(tmp_path / "dec" / "run.h5", tmp_path / "half" / "run.h5")
    assert dx < 1e-14 and max(rel.values()) < 1e-11, (dx, rel)


@pytest.mark.parametrize("ranks", [2, 4])
def test_wcsph_periodic_taylor_green_matches_single_domain(ranks, tmp_path):
    """Every axis periodic (the Taylor-Green scene, 20 x 20 particles, with shifting): the slabs
    are cut along a periodic axis, the first and the last meet through the seam (2 ranks: each
    holds the other's particles on both sides), particles wrap through it. 60 steps on 2 and 4
    thread ranks against the single-process run. Measured (2 / 4 ranks): positions 3e-16 / 4e-16
    m, velocity 3e-15, pressure 4e-14 relative; 43 particles changed rank. (Past a few hundred steps the
    run amplifies round-off: at 300 steps 1, 2 and 4 ranks all differ from it by ~1e-12.)"""
    sets = ["particles.spacing=0.05", "time.t_end=1.0", "output.frames=2", "time.max_steps=60",
            "output.png=false", "output.usd=false", "scene.dtype=float64"]
    Simulation(load_scene("taylor_green_sph", sets), out=tmp_path / "single", progress=False).run()
    faulthandler.dump_traceback_later(120, exit=True)
    try:
        s = DecomposedSimulation(load_scene("taylor_green_sph", sets), ranks=ranks, out=tmp_path / "dec",
                                 progress=False).run()
    finally:
        faulthandler.cancel_dump_traceback_later()
    assert s["splits"] >= 2 and s["migrated"] >= 1
    fa, fb = read_frame(tmp_path / "single" / "run.h5"), read_frame(tmp_path / "dec" / "run.h5")
    assert fa.step == fb.step == 60
    rel = {k: float(np.abs(fa.fields[k] - fb.fields[k]).max() / np.abs(fa.fields[k]).max()) for k in fa.fields}
    print("periodic decomposed vs single:", float(np.abs(fa.positions - fb.positions).max()), rel)
    assert np.abs(fa.positions - fb.positions).max() < 1e-14 and max(rel.values()) < 1e-12, rel


# The two-phase dam break (water 1000 : air 1, Colagrossi & Landrini 2003) at 2 x its spacing
# (40 x 30 fluid particles, 1680 with the walls), started with the divergence-free cell flow
# u = U sin(pi x/L) cos(pi y/H), v = -U (H/L) cos(pi x/L) sin(pi y/H) (U = 2 m/s, no flow through
# the walls): the air's sound speed of 14 c0 keeps the steps so short that the resting column
# moves 0.05 dx in 300 of them, the flow carries particles across the cuts within a coarse run.
TWO_PHASE_SETS = ["particles.spacing=0.005716", "time.t_end=1.0", "output.frames=2", "time.max_steps=200",
                  "output.png=false", "output.usd=false", "scene.dtype=float64",
                  "initial.u=2*sin(pi*x/0.2286)*cos(pi*y/0.17145)",
                  "initial.v=-2*0.75*cos(pi*x/0.2286)*sin(pi*y/0.17145)"]


@pytest.fixture(scope="module")
def two_phase_single(tmp_path_factory):
    out = tmp_path_factory.mktemp("two_phase") / "single"
    s = Simulation(load_scene("dam_break_two_phase", TWO_PHASE_SETS), out=out, progress=False).run()
    return out / "run.h5", s


@pytest.mark.parametrize("ranks", [1, 2, 4])
def test_wcsph_two_phase_dam_break_matches_single_domain(ranks, two_phase_single, tmp_path):
    """Multiphase WCSPH (Hu & Adams 2006 momentum, per-phase wall pressure) on 1, 2 and 4 thread
    ranks against the single-process run (the reference: only the order of the neighbour sums
    differs), 200 steps of TWO_PHASE_SETS, float64. The halo refreshes of the multiphase step:
    velocity, the phase-restricted density gradient, positions and densities, the walls' velocity
    and their pressure per phase (n_phases values a wall particle). Measured (1 / 2 / 4 ranks):
    positions 1e-16 m, velocity 7e-14 / 7e-14 / 8e-14, pressure 1e-13 / 1e-13 / 2e-13 relative
    (1 rank differs too: its lists keep the input order); particles change rank."""
    a, single = two_phase_single
    faulthandler.dump_traceback_later(120, exit=True)  # a rank thread stuck at a barrier ends the run, with stacks
    try:
        s = DecomposedSimulation(load_scene("dam_break_two_phase", TWO_PHASE_SETS), ranks=ranks,
                                 out=tmp_path / "dec", progress=False).run()
    finally:
        faulthandler.cancel_dump_traceback_later()
    if ranks > 1:
        assert s["splits"] >= 2 and s["migrated"] >= 1
    assert np.abs(read_frame(a).positions - read_frame(a, 0).positions).max() > 0.25 * 0.005716  # it moved
    fa, fb = read_frame(a), read_frame(tmp_path / "dec" / "run.h5")
    assert fa.step == fb.step == 200 and sorted(fa.fields) == sorted(fb.fields)
    assert np.array_equal(fa.fields["phase"], fb.fields["phase"])
    rel = {k: float(np.abs(fa.fields[k] - fb.fields[k]).max() / np.abs(fa.fields[k]).max()) for k in fa.fields}
    print("two-phase decomposed vs single:", float(np.abs(fa.positions - fb.positions).max()), rel)
    assert np.abs(fa.positions - fb.positions).max() < 1e-14 and max(rel.values()) < 1e-11, rel
    assert s["final"]["phase_mass"] == single["final"]["phase_mass"]


def test_wcsph_particle_shifting_matches_single_domain(tmp_path):
    """Fickian shifting (physics.shift, Skillen et al. 2013) on the coarsened dam break, 2 thread
    ranks against the single-process run, 150 steps: the shift reads the neighbours at x^n after
    the velocity's refresh, and the shifted velocity is refreshed with the drifted positions and
    densities. Measured: positions 7e-18 m, velocity 4e-15, pressure 4e-14 relative."""
    sets = [v for v in WCSPH_SETS if not v.startswith("time.max_steps")] + ["time.max_steps=150", "physics.shift=2.0"]
    Simulation(load_scene("dam_break", sets), out=tmp_path / "single", progress=False).run()
    faulthandler.dump_traceback_later(120, exit=True)
    try:
        s = DecomposedSimulation(load_scene("dam_break", sets), ranks=2, out=tmp_path / "dec", progress=False).run()
    finally:
        faulthandler.cancel_dump_traceback_later()
    assert s["splits"] >= 2
    fa, fb = read_frame(tmp_path / "single" / "run.h5"), read_frame(tmp_path / "dec" / "run.h5")
    assert fa.step == fb.step == 150
    rel = {k: float(np.abs(fa.fields[k] - fb.fields[k]).max() / np.abs(fa.fields[k]).max()) for k in fa.fields}
    print("shifting decomposed vs single:", float(np.abs(fa.positions - fb.positions).max()), rel)
    assert np.abs(fa.positions - fb.positions).max() < 1e-14 and max(rel.values()) < 1e-12, rel


@pytest.mark.parametrize("periodic", [[False, False, False], [True, False, True]])
def test_halos_from_the_cut_bands_equal_those_of_every_pair(periodic):
    """decompose() searches pairs only among the points within the radius of a cut (or of the
    seam of a periodic cut axis): the halos are those of the search over every pair of the set
    (``_pairs_within`` on all points, the reference), 3D random points, 4 ranks."""
    from types import SimpleNamespace

    from pntwrks_warp.decomposition import _pairs_within

    rng = np.random.default_rng(3)
    lo, hi = np.zeros(3), np.array([2.0, 1.0, 1.0])
    x = rng.random((3000, 3)) * hi
    domain = SimpleNamespace(lo=lo, hi=hi, periodic=periodic)
    dec = decompose(x, domain, 4, 0.12)
    pairs = _pairs_within(x, lo, hi, periodic, 0.12 * (1 + 1e-6))
    oi, oj = dec.owner[pairs[:, 0]], dec.owner[pairs[:, 1]]
    for q in range(4):
        want = np.unique(pairs[(oi != oj) & (oi == q), 1])
        assert want.size > 100 and np.array_equal(dec.halo[q], want)
    if periodic[0]:
        assert np.isin(dec.owned[3], dec.halo[0]).any()  # through the seam
