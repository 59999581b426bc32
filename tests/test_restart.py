"""A restarted run is the uninterrupted run, bit for bit.

Each case runs a small scene twice: once straight through, once stopped at a middle frame (by
``time.max_steps``) and continued with :meth:`Simulation.restart`. Every frame after the restart,
every ``diagnostics.jsonl`` line and the summary must be identical (``np.array_equal``, no
tolerance): the restart state holds the integrator history, the host and device clocks, dt, the
boundary conditions' random generator, the particle order and the neighbour lists' build state.
"""

import json

import numpy as np
import pytest

from pntwrks_warp.scene import load_scene, parse_scene
from pntwrks_warp.simulation import Simulation
from pntwrks_warp.writers import list_frames, read_frame

VORTEX = """
[scene]
name = "small vortex"
dim = 2
dtype = "float32"
[domain]
lo = [0.0, 0.0]
hi = [1.0, 1.0]
[particles]
method = "jittered"
spacing = 0.025
[[phases]]
phase = 1
shape = "ball"
center = [0.5, 0.75]
radius = 0.15
[neighbors]
support = 2.0
skin = 1.0
[motion]
velocity = "single_vortex"
period = 2.0
[time]
t_end = 2.0
cfl = 0.5
graph = "GRAPH"
[output]
frames = 6
fields = ["phase", "color", "speed", "displacement"]
color_by = "color"
usd = false
"""


def _vortex(graph="auto"):
    return parse_scene(VORTEX.replace("GRAPH", graph))


def _heat_ab3():
    # AB3 (two stored right-hand sides), a time-dependent Dirichlet value that draws random numbers
    # at every evaluation (the generator's state is restart state), float32
    s = load_scene("heat")
    s.particles.spacing = 0.05
    s.scene.dtype = "float32"
    s.time.order = 3
    s.time.t_end = 0.05
    s.output.frames = 5
    s.output.png = False
    s.output.usd = False
    s.boundary[0].value = "0.01 * rand() * (1 + t)"
    return s


def _dendrite():
    # two coupled fields, AB2, periodic, float32 (the 5.3e-4 drift)
    s = load_scene("dendrite")
    s.particles.spacing = 0.15
    s.time.t_end = 0.02
    s.output.frames = 4
    s.output.png = False
    s.output.usd = False
    return s


def _levelset():
    # conservative level set with its mass fix and a reinitialisation every 5 steps (a counter the
    # restart keeps; a frame interval of 6 steps puts reinitialisations on both sides of the cut)
    s = load_scene("level_set_conservative")
    s.particles.spacing = 1 / 32
    s.time.t_end = 0.2
    s.output.frames = 4
    s.output.png = False
    s.output.usd = False
    return s


def _interrupted_and_restarted(make, tmp_path, device, stop_frame):
    full, part = tmp_path / "full", tmp_path / "part"
    whole = Simulation(make(), device=device, out=full, progress=False).run()
    scene = make()
    sim = Simulation(scene, device=device, out=part, progress=False)
    scene.time.max_steps = stop_frame * sim.steps_per_frame
    cut = sim.run()
    assert cut["truncated"] and len(list_frames(part / "run.h5")) == stop_frame + 1
    resumed = Simulation.restart(part / "run.h5", device=device, progress=False)
    assert resumed.notes == [] and resumed.step_index == stop_frame * sim.steps_per_frame
    again = resumed.resume()
    return full, part, whole, again


def _assert_identical_runs(full, part, whole, again):
    fa, fb = list_frames(full / "run.h5"), list_frames(part / "run.h5")
    assert fa == fb
    for index, _, _ in fa:
        a, b = read_frame(full / "run.h5", index), read_frame(part / "run.h5", index)
        assert np.array_equal(a.positions, b.positions), f"positions differ at frame {index}"
        assert a.fields.keys() == b.fields.keys()
        for name in a.fields:
            assert a.fields[name].dtype == b.fields[name].dtype
            assert np.array_equal(a.fields[name], b.fields[name]), f"{name!r} differs at frame {index}"
    if (full / "diagnostics.jsonl").exists():
        assert (full / "diagnostics.jsonl").read_text() == (part / "diagnostics.jsonl").read_text()
    for summary in (whole, again):  # measured times, not results
        summary.pop("wall_seconds")
        summary.get("solve", {}).pop("time_s", None)
    assert again == whole
    assert json.loads((part / "summary.json").read_text())["truncated"] is False


@pytest.mark.parametrize("graph", ["auto", "on"])
def test_tracers_restart_is_bit_exact(tmp_path, device, graph):
    runs = _interrupted_and_restarted(lambda: _vortex(graph), tmp_path, device, stop_frame=3)
    _assert_identical_runs(*runs)


def _dendrite_graph():
    s = _dendrite()
    s.time.graph = "on"  # the steps recorded and replayed (ModelGraph; CPU graphs too)
    return s


def _poisson():
    # a steady model: solved at the first step, kept after (the solve's record is restart state)
    s = load_scene("poisson")
    s.particles.spacing = 0.05
    s.output.frames = 4
    s.output.png = False
    s.output.usd = False
    return s


@pytest.mark.parametrize("make", [_heat_ab3, _dendrite, _dendrite_graph, _levelset, _poisson],
                         ids=["heat_ab3_rand_bc", "dendrite", "dendrite_graph", "levelset", "poisson"])
def test_field_model_restart_is_bit_exact(tmp_path, device, make):
    runs = _interrupted_and_restarted(make, tmp_path, device, stop_frame=2)
    _assert_identical_runs(*runs)


def test_restart_state_is_kept_once_outside_the_frames(tmp_path):
    import h5py

    Simulation(_vortex(), device="cpu", out=tmp_path, progress=False).run()
    with h5py.File(tmp_path / "run.h5", "r") as f:
        for name, g in f["frames"].items():  # frames hold positions and the requested fields only
            assert set(g) == {"positions", "phase", "color", "speed", "displacement"}, name
        assert set(f["restart"]) == {"static", "slot0", "slot1"}
        slots = sorted(int(f["restart"][k].attrs["frame"]) for k in ("slot0", "slot1"))
        assert slots == [5, 6]  # the newest two frames
        assert "_x0" not in f["restart/slot0"] and "x" in f["restart/static"]
    assert "_x0" not in (tmp_path / "run.xdmf").read_text()
    assert "velocity_prev" not in (tmp_path / "run.xdmf").read_text()


def test_restart_from_an_older_frame_is_said_to_be_inexact(tmp_path):
    Simulation(_vortex(), device="cpu", out=tmp_path, progress=False).run()
    sim = Simulation.restart(tmp_path / "run.h5", frame=2, device="cpu", progress=False)
    assert len(sim.notes) == 1 and "not bit-exact" in sim.notes[0]
    s = sim.resume()
    assert s["steps"] == sim.steps_per_frame * 6 and not s["truncated"]
    assert [f[0] for f in list_frames(tmp_path / "run.h5")] == list(range(7))


def test_restart_max_steps(tmp_path):
    scene = _vortex()
    sim = Simulation(scene, device="cpu", out=tmp_path, progress=False)
    spf = sim.steps_per_frame
    scene.time.max_steps = spf
    sim.run()
    r = Simulation.restart(tmp_path / "run.h5", device="cpu", progress=False, max_steps=3 * spf)
    s = r.resume()
    assert s["steps"] == 3 * spf and s["truncated"] and "return_error_max" in s["not_final"]
    with pytest.raises(ValueError, match="beyond the step"):
        Simulation.restart(tmp_path / "run.h5", device="cpu", progress=False, max_steps=2 * spf)


def test_restart_of_a_file_of_the_first_layout(tmp_path):
    # files written before /restart existed kept _x0 and _velocity_prev in every frame (and in the
    # file's field list); they continue (not bit-exact) and the frames they add keep that layout
    import h5py

    scene = _vortex()
    sim = Simulation(scene, device="cpu", out=tmp_path, progress=False)
    scene.time.max_steps = 2 * sim.steps_per_frame
    sim.run()
    x0, v_prev = sim.particles.get("_x0")[:, :2], sim.particles.get("_velocity_prev")  # (at the last frame)
    with h5py.File(tmp_path / "run.h5", "r+") as f:
        del f["restart"]
        f.attrs["fields"] = np.array([*f.attrs["fields"], "_velocity_prev", "_x0"], dtype=h5py.string_dtype())
        for g in f["frames"].values():
            g["_x0"] = np.pad(x0, ((0, 0), (0, 1))).astype(np.float32)
            g["_velocity_prev"] = v_prev
    r = Simulation.restart(tmp_path / "run.h5", device="cpu", progress=False)
    assert any("not bit-exact" in n for n in r.notes)
    s = r.resume()
    assert not s["truncated"] and s["return_error_max_over_spacing"] < 0.05
    last = read_frame(tmp_path / "run.h5")
    assert {"_x0", "_velocity_prev"} <= set(last.fields) and last.index == 6


def test_restart_of_a_run_on_the_callers_own_points(tmp_path):
    # points the scene cannot regenerate: the restart rebuilds them from /restart/static
    from pntwrks_warp.particles import Domain, ParticleSet
    from pntwrks_warp.simulation import build_particles

    def own():
        s = _dendrite()
        base = build_particles(s, "cpu", s.scene.dtype)
        x = np.mod(base.positions() + 0.37 * s.particles.spacing, 6.0)  # shifted off the scene's lattice
        p = ParticleSet.from_numpy(x, spacing=base.spacing, domain=Domain((0.0, 0.0), (6.0, 6.0), (True, True)),
                                   device="cpu", dtype=s.scene.dtype)
        return s, p

    full, part = tmp_path / "full", tmp_path / "part"
    s, p = own()
    whole = Simulation(s, device="cpu", out=full, progress=False, particles=p).run()
    s, p = own()
    sim = Simulation(s, device="cpu", out=part, progress=False, particles=p)
    s.time.max_steps = 2 * sim.steps_per_frame
    sim.run()
    again = Simulation.restart(part / "run.h5", device="cpu", progress=False).resume()
    _assert_identical_runs(full, part, whole, again)
