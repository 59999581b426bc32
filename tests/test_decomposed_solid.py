"""The total-Lagrangian SPH solid decomposed over ranks (pntwrks_warp.decomposed_solid): thread
ranks and ``mpiexec -n 2`` equal the single-process run to round-off on the built-in solid scenes
(coarse), the written points are the deformed ones, the energies are the single process's, a
dropped halo refresh breaks the agreement, and restarts cross between one process and any rank
count.

Reference: the single-process Simulation itself (the split changes only the order in which the
neighbour sums run). How large round-off gets here, measured with the single process alone: its
initial velocity scaled by (1 + 1e-15) changes the plate after 200 steps by 1.1e-13 (displacement),
2.9e-12 (velocity), 5.6e-11 (stress) relative, and the 3D column after 100 steps by 6.6e-15,
1.7e-13, 4.8e-13: the stress is a difference of nearly equal positions (F - I ~ 1e-3), so it
carries the most. The bounds below are a few times the measured decomposed differences."""

import importlib.util
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from pntwrks_warp import decomposed_solid as DS
from pntwrks_warp.decomposition import DecomposedSimulation
from pntwrks_warp.errors import InvalidSceneError, OutputError, TooFewNeighborsError
from pntwrks_warp.scene import load_scene
from pntwrks_warp.simulation import Simulation
from pntwrks_warp.writers import list_frames, read_frame

NAMES = ["displacement", "velocity", "stress", "von_mises", "J"]
# the plate jittered off its lattice (the neighbour order then differs at the cuts) with artificial
# viscosity (the halo velocities are read too); 1050 particles
PLATE = ["physics.perturb=0.2", "physics.viscosity=0.5"]
COLUMN = ["particles.spacing=0.25"]  # 4 x 4 x 25 = 400 particles


def _scene(name, sets, steps, hdf5=True):
    sc = load_scene(name, list(sets))
    sc.output.usd = sc.output.png = False
    sc.output.hdf5 = hdf5
    sc.scene.dtype, sc.time.max_steps, sc.output.frames = "float64", steps, 1
    return sc


def _rel(a, b):
    return {k: float(np.abs(a[k] - b[k]).max() / np.abs(a[k]).max()) for k in a}


@pytest.fixture(scope="module")
def plate_single(tmp_path_factory):
    out = tmp_path_factory.mktemp("plate") / "single"
    sim = Simulation(_scene("oscillating_plate", PLATE, 200), out=out, progress=False)
    init = sim.model.output(NAMES)
    summary = sim.run()
    return sim, init, sim.model.output(NAMES), summary, out / "run.h5"


@pytest.mark.parametrize("ranks, bound", [(2, {"displacement": 5e-13, "velocity": 1e-11, "stress": 2e-10,
                                                "von_mises": 2e-10, "J": 1e-13}),
                                          (3, {"displacement": 5e-13, "velocity": 1e-11, "stress": 2e-10,
                                               "von_mises": 2e-10, "J": 1e-13})])
def test_plate_matches_single_process(ranks, bound, plate_single, tmp_path):
    """The oscillating plate (2D, svk, clamped, perturbed lattice, viscosity), 200 steps on 2 and 3
    thread ranks against one process. Measured (relative to the largest value): 2 ranks
    displacement 8.3e-14, velocity 2.4e-12, stress 2.9e-11, von Mises 2.6e-11, J 1.5e-14; 3 ranks 0
    (their neighbour sums happen to run in the single process's order). The energies, the maxima
    and min J of the summary and the deformed points written are the single process's."""
    ref, init, a, s_ref, h5 = plate_single
    sim = DecomposedSimulation(_scene("oscillating_plate", PLATE, 200), ranks=ranks, out=tmp_path, progress=False)
    s = sim.run()
    assert sim.dt == ref.dt and sim.step_index == ref.step_index == 200
    b = sim.model.output(NAMES)
    assert np.abs(a["displacement"]).max() > 1e-4  # it moved: 1.0e-3 m (spacing 2e-3)
    assert np.abs(a["velocity"] - init["velocity"]).max() > 1e-3 * np.abs(a["velocity"]).max()
    err = _rel(a, b)
    print(f"plate on {ranks} ranks vs one process: {err}")
    assert all(err[k] < bound[k] for k in NAMES), err
    assert s["owned"] == [1050 // ranks] * ranks and s["particles"] == 1050
    assert s["clamped_particles"] == s_ref["clamped_particles"] == 50
    for k in ("energy", "kinetic_energy", "strain_energy", "hourglass_energy", "max_displacement", "max_von_mises",
              "min_J"):
        assert s["final"][k] == pytest.approx(s_ref["final"][k], rel=1e-11), k
        assert s["initial"][k] == pytest.approx(s_ref["initial"][k], rel=1e-14), k
    fa, fb = read_frame(h5), read_frame(tmp_path / "run.h5")
    assert sorted(fa.fields) == sorted(fb.fields) and fa.step == fb.step == 200
    assert np.abs(fb.positions - read_frame(tmp_path / "run.h5", 0).positions).max() > 1e-4  # deformed points
    assert np.abs(fa.positions - fb.positions).max() < 1e-15  # m (measured 8e-17)
    for k in fa.fields:
        assert np.abs(fa.fields[k] - fb.fields[k]).max() <= 2e-10 * np.abs(fa.fields[k]).max(), k


LOADED = ["physics.traction=[0.0,-2000.0]", "physics.traction_side=xmax", "physics.ramp=0.0005",
          "physics.damping=50.0", "physics.gravity=[0.0,-9.81]", "physics.clamp_displacement=[0.0,0.0001]",
          "physics.material=neo_hookean", "physics.perturb=0.1"]


def test_loaded_plate_matches_single_process(tmp_path):
    """The per-particle terms: a dead load on the free end (held by the last rank alone) and a
    clamp displacement, both ramped over 0.5 ms, gravity, damping, neo-Hookean; 150 steps on 2
    thread ranks against one process. Measured: displacement 1.3e-13, velocity 2.7e-12, stress
    9.7e-12, von Mises 3.5e-12, J 2.0e-14 relative; the total energy (with the load potential)
    6.6e-14, the strain energy 2.0e-12."""
    ref = Simulation(_scene("oscillating_plate", LOADED, 150, hdf5=False), out=tmp_path / "a", progress=False)
    s_ref = ref.run()
    sim = DecomposedSimulation(_scene("oscillating_plate", LOADED, 150, hdf5=False), ranks=2, out=tmp_path / "b",
                               progress=False)
    s = sim.run()
    a, b = ref.model.output(NAMES), sim.model.output(NAMES)
    assert s_ref["final"]["potential_energy"] != 0.0 and np.abs(a["displacement"]).max() > 1e-5
    err = _rel(a, b)
    print(f"loaded plate on 2 ranks vs one process: {err}")
    bound = {"displacement": 5e-13, "velocity": 1e-11, "stress": 5e-11, "von_mises": 2e-11, "J": 1e-13}
    assert all(err[k] < bound[k] for k in NAMES), err
    for k in ("energy", "kinetic_energy", "strain_energy", "potential_energy", "hourglass_energy"):
        assert s["final"][k] == pytest.approx(s_ref["final"][k], rel=1e-11), k


@pytest.mark.parametrize("ranks", [2, 3])
def test_column_3d_matches_single_process(ranks, tmp_path):
    """The twisting column (3D, neo-Hookean, large rotations) at 4 x 4 x 25 particles, 100 steps on
    2 and 3 thread ranks (cut along z) against one process. Measured (2 / 3 ranks): displacement
    5.3e-15 / 5.3e-15, velocity 1.6e-13 / 1.4e-13, stress 2.5e-13 / 1.8e-13, von Mises 7.0e-14 /
    8.0e-14, J 9.2e-15 / 7.7e-15 relative."""
    ref = Simulation(_scene("twisting_column", COLUMN, 100, hdf5=False), out=tmp_path / "a", progress=False)
    init = ref.model.output(NAMES)
    ref.run()
    sim = DecomposedSimulation(_scene("twisting_column", COLUMN, 100, hdf5=False), ranks=ranks, out=tmp_path / "b",
                               progress=False)
    s = sim.run()
    assert s["cut_axis"] == "z"
    a, b = ref.model.output(NAMES), sim.model.output(NAMES)
    assert np.abs(a["displacement"] - init["displacement"]).max() > 0.05  # m: it twisted (spacing 0.25)
    err = _rel(a, b)
    print(f"column on {ranks} ranks vs one process: {err}")
    bound = {"displacement": 5e-14, "velocity": 1e-12, "stress": 2e-12, "von_mises": 1e-12, "J": 1e-13}
    assert all(err[k] < bound[k] for k in NAMES), err
    assert s["final"]["energy"] == pytest.approx(ref.model.diagnostics()["energy"], rel=1e-12)


@pytest.mark.parametrize("drop", ["every refresh", "the velocity refresh"])
def test_a_dropped_halo_refresh_breaks_the_agreement(drop, plate_single, monkeypatch):
    """The check above can fail: without the halo refresh after the drift the plate on 2 ranks is
    off by 33 % (displacement); refreshing the positions but not the velocities (which the
    artificial viscosity reads at the neighbours) by 0.2 % (measured)."""
    _, _, a, _, _ = plate_single
    full = DS.DecomposedSolid._exchange
    keep = (lambda names: ()) if drop == "every refresh" else (lambda names: [n for n in names if n == "x"])
    monkeypatch.setattr(DS.DecomposedSolid, "_exchange", lambda self, q, names: full(self, q, keep(names)))
    sim = DecomposedSimulation(_scene("oscillating_plate", PLATE, 200, hdf5=False), ranks=2, progress=False)
    sim.run()
    err = _rel(a, sim.model.output(NAMES))
    assert err["displacement"] > 1e-4, err


def _restart_scene(steps):
    sc = load_scene("oscillating_plate", ["physics.perturb=0.2"])
    sc.output.usd = sc.output.png = False
    dt = 9e-6
    sc.scene.dtype, sc.time.dt, sc.output.frames, sc.time.t_end, sc.time.max_steps = "float64", dt, 4, 40 * dt, steps
    return sc


def test_restarts_cross_between_one_process_and_rank_counts(tmp_path):
    """Frames every 10 steps: a 2-rank run stopped at step 20 continues from frame 1 (step 10) on
    3 ranks and on one process, and a one-process run on 2 ranks, each to step 30, against the
    uninterrupted one-process run (the restart state in the one-process layout: velocities,
    accelerations, the watch and the clock). Measured: displacement 1.7e-14 / 1.7e-14 / 1.1e-14,
    velocity 1.0e-13 / 1.0e-13 / 3.1e-14, stress 1.6e-12 / 1.6e-12 / 4.4e-12 relative."""
    Simulation(_restart_scene(30), out=tmp_path / "u", progress=False).run()
    DecomposedSimulation(_restart_scene(20), ranks=2, out=tmp_path / "a", progress=False).run()
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    Simulation(_restart_scene(20), out=tmp_path / "c", progress=False).run()
    Simulation.restart(tmp_path / "a" / "run.h5", frame=1, progress=False, max_steps=30).resume()
    sim = DecomposedSimulation.restart(tmp_path / "b" / "run.h5", frame=1, ranks=3, progress=False, max_steps=30)
    assert any("restart state of frame 1" in n for n in sim.notes)
    sim.resume()
    DecomposedSimulation.restart(tmp_path / "c" / "run.h5", frame=1, ranks=2, progress=False, max_steps=30).resume()
    fu = read_frame(tmp_path / "u" / "run.h5")
    assert np.abs(fu.fields["velocity"] - read_frame(tmp_path / "u" / "run.h5", 1).fields["velocity"]).max() > 1e-3
    for k in "abc":
        h5 = tmp_path / k / "run.h5"
        f = read_frame(h5)
        assert f.step == 30 and len(list_frames(h5)) == 4
        err = _rel(fu.fields, f.fields)
        print(k, err)
        assert np.abs(f.positions - fu.positions).max() < 1e-15
        assert err["displacement"] < 1e-13 and err["velocity"] < 1e-12 and err["stress"] < 2e-11, (k, err)


def test_frames_without_restart_state_and_graph_replay_are_refused(tmp_path):
    """As on one process, the solid continues only from frames that keep the restart state; the
    CUDA-graph replay is one-process only (time.graph = 'on' is refused before anything runs); too
    few neighbours of owned particles are refused as on one process, naming the rank."""
    sc = _restart_scene(10)
    sc.output.restart_data = False
    DecomposedSimulation(sc, ranks=2, out=tmp_path, progress=False).run()
    with pytest.raises(OutputError, match="solid model restarts only from frames that keep the restart state"):
        DecomposedSimulation.restart(tmp_path / "run.h5", frame=1, ranks=2, progress=False)
    sc = _restart_scene(10)
    sc.time.graph = "on"
    with pytest.raises(InvalidSceneError, match="SolidGraph"):
        DecomposedSimulation(sc, ranks=2, out=tmp_path / "g", progress=False)
    sc = _restart_scene(10)  # the owned rows are checked (the outer halo rows' lists are truncated)
    sc.neighbors.min_neighbors = 25
    with pytest.raises(TooFewNeighborsError, match="rank 0 of 2: 525 particles have fewer than"):
        DecomposedSimulation(sc, ranks=2, out=tmp_path / "n", progress=False)


sys.path.insert(0, str(Path(__file__).parent))
from test_mpi import _compare, _mpiexec, _single_and_two_processes  # noqa: E402


@pytest.mark.skipif(importlib.util.find_spec("mpi4py") is None or _mpiexec() is None,
                    reason="mpi4py or mpiexec is not installed (pip install -e '.[test]' brings both)")
def test_plate_on_two_mpi_processes_matches_single_process(tmp_path):
    """``mpiexec -n 2 pntwrks run oscillating_plate`` (the perturbed plate, 200 steps, frames at
    steps 0, 111, 200) against one process: measured at the last frame displacement 1.1e-13,
    velocity 1.8e-12, stress 2.8e-11 relative, positions 1.1e-16 m."""
    sets = [*PLATE, "scene.dtype=float64", "time.t_end=0.002", "time.max_steps=200", "output.frames=2",
            "output.usd=false", "output.png=false"]
    a, b, out = _single_and_two_processes("oscillating_plate", sets, tmp_path)
    assert '"transport": "mpi"' in out
    assert np.abs(read_frame(a).fields["displacement"]).max() > 1e-4
    print("mpi:", _compare(a, b, 1e-11, fields=["displacement", "velocity"]))  # every frame
    fa, fb = read_frame(a), read_frame(b)  # the stress of frame 0 (x = X) is round-off itself: the last frame
    err = _rel(fa.fields, fb.fields)
    print("mpi, last frame:", err)
    assert err["stress"] < 2e-10 and err["von_mises"] < 2e-10, err
