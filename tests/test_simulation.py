"""Scenes end to end: example scenes run a few steps and write readable outputs; a restarted run
continues exactly; a time step beyond the CFL limit is refused with the numbers."""

from pathlib import Path

import numpy as np
import pytest

from pntwrks_warp.errors import InvalidSceneError, StabilityError
from pntwrks_warp.scene import load_scene, parse_scene
from pntwrks_warp.simulation import Simulation
from pntwrks_warp.writers import list_frames, read_frame

EXAMPLES = sorted(Path(__file__).resolve().parents[1].joinpath("examples").glob("*.toml"))

SMALL = """
[scene]
name = "small vortex"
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
t_end = 2.0
cfl = 0.5
[output]
frames = 8
fields = ["phase", "color", "displacement"]
color_by = "color"
usd = false
"""


@pytest.mark.parametrize("scene", ["vortex2d", *EXAMPLES], ids=lambda s: Path(str(s)).stem)
def test_example_scenes_run_a_few_steps(scene, tmp_path, device):
    s = load_scene(scene)
    s.particles.spacing = max(s.particles.spacing, 0.05 if s.scene.dim == 3 else 0.02)
    s.time.max_steps = 3
    s.output.usd = False  # HDF5 is read back below; USD has test_example_scene_writes_usd
    sim = Simulation(s, device=device, out=tmp_path, progress=False)
    summary = sim.run()
    assert summary["steps"] == 3 and summary["frames_written"] == 2
    frames = list_frames(tmp_path / "run.h5")
    assert [f[1] for f in frames] == [0, 3]
    last = read_frame(tmp_path / "run.h5")
    assert set(s.output.fields) <= set(last.fields)
    assert last.positions.shape == (sim.particles.n, s.scene.dim)
    assert (tmp_path / "run.xdmf").exists() and (tmp_path / "summary.json").exists()


@pytest.mark.usd
def test_example_scene_writes_usd(tmp_path, device):
    s = load_scene("vortex2d")
    s.particles.spacing = max(s.particles.spacing, 0.02)
    s.time.max_steps = 3
    Simulation(s, device=device, out=tmp_path, progress=False).run()
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(tmp_path / "run.usd"))
    pts = UsdGeom.Points(stage.GetPrimAtPath("/World/particles"))
    assert len(pts.GetPointsAttr().GetTimeSamples()) == 2


def test_recorded_tracer_steps_follow_the_frames_reorders(tmp_path, device):
    """The colour written at each frame rebuilds the tracers' list on the host, which reorders
    the set into new arrays; a recorded step must be recorded again there (a record of the old
    arrays moved the H100's vortex tracers 0.23 m off their exact paths). Reference: the direct
    launches (time.graph = 'off'), equal bit for bit; on the CPU the replay is those launches, so
    there the test checks that every reorder is followed by a new recording."""
    runs = {}
    for mode in ("off", "on"):
        scene = parse_scene(SMALL)
        scene.time.graph = mode
        sim = Simulation(scene, device=device, out=tmp_path / mode, progress=False)
        sim.run()
        runs[mode] = sim
    assert np.array_equal(runs["on"].particles.positions(), runs["off"].particles.positions())
    step = runs["on"].graph.graph
    reorders = runs["on"].particles.n_reorders
    assert reorders > 2 and step.records >= reorders - 1, (step.records, reorders)


def test_vortex_returns_particles_home(tmp_path, device):
    # Reference: Rider & Kothe's field is time-reversed, so x(T) = x(0) exactly.
    sim = Simulation(parse_scene(SMALL), device=device, out=tmp_path, progress=False)
    s = sim.run()
    assert s["t"] == pytest.approx(2.0)
    assert s["return_error_max"] < 0.05 * sim.particles.spacing, s
    mid = read_frame(tmp_path / "run.h5", 4)  # t = T/2: the disc is stretched far from home
    assert mid.fields["displacement"].max() > 5 * sim.particles.spacing
    # the colour field is a Shepard average of the phase: in [0, 1], 1 deep inside the disc
    c = read_frame(tmp_path / "run.h5", 0).fields["color"]
    x = read_frame(tmp_path / "run.h5", 0).positions
    assert c.min() >= -1e-12 and c.max() <= 1 + 1e-12
    deep = np.linalg.norm(x - [0.5, 0.75], axis=1) < 0.1
    assert np.allclose(c[deep], 1.0)


@pytest.mark.parametrize("graph", ["auto", "on"])
def test_restart_continues_exactly(tmp_path, device, graph):
    small = SMALL.replace("cfl = 0.5", f"cfl = 0.5\ngraph = {graph!r}")
    full = tmp_path / "full"
    Simulation(parse_scene(small), device=device, out=full, progress=False).run()
    # an "interrupted" run: stop after 3 frames, then restart from its file
    part = tmp_path / "part"
    scene = parse_scene(small)
    sim = Simulation(scene, device=device, out=part, progress=False)
    scene.time.max_steps = 3 * sim.steps_per_frame
    sim.run()
    assert len(list_frames(part / "run.h5")) == 4
    resumed = Simulation.restart(part / "run.h5", device=device, progress=False)
    resumed.resume()
    a, b = read_frame(full / "run.h5"), read_frame(part / "run.h5")
    assert a.step == b.step and a.time == pytest.approx(b.time)
    np.testing.assert_allclose(b.positions, a.positions, rtol=0, atol=1e-13)
    assert [f[1] for f in list_frames(part / "run.h5")] == [f[1] for f in list_frames(full / "run.h5")]


@pytest.mark.usd
def test_restart_rebuilds_usd(tmp_path, device):
    # the restarted run's USD holds all 9 frames: 4 rebuilt from the HDF5 file, 5 written after
    part = tmp_path / "part"
    scene = parse_scene(SMALL.replace("usd = false", "usd = true"))
    sim = Simulation(scene, device=device, out=part, progress=False)
    scene.time.max_steps = 3 * sim.steps_per_frame
    sim.run()
    Simulation.restart(part / "run.h5", device=device, progress=False).resume()
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(part / "run.usd"))
    assert len(UsdGeom.Points(stage.GetPrimAtPath("/World/particles")).GetPointsAttr().GetTimeSamples()) == 9


def test_dt_beyond_cfl_is_refused(tmp_path):
    scene = parse_scene(SMALL)
    scene.time.dt = 1.0
    with pytest.raises(StabilityError, match=r"exceeds the stability limit 0.0125\d* s \(CFL: max\|v\|"):
        Simulation(scene, device="cpu", out=tmp_path, progress=False)


def test_given_dt_within_limit_divides_frames(tmp_path):
    scene = parse_scene(SMALL)
    scene.time.dt = 0.01
    sim = Simulation(scene, device="cpu", out=tmp_path, progress=False)
    assert sim.steps_per_frame == 25 and sim.dt == pytest.approx(0.01)


PERIODIC = """
[scene]
dim = 2
[domain]
lo = [0.0, 0.0]
hi = [1.0, 0.5]
periodic = [true, true]
[particles]
method = "lattice"
spacing = 0.05
[motion]
velocity = "rigid_rotation"
omega = 0.0
[output]
frames = 1
fields = ["phase", "color"]
"""


def test_periodic_box_is_filled_without_seam_gap(tmp_path):
    # Every particle of a lattice in a fully periodic box sees the same neighbourhood.
    sim = Simulation(parse_scene(PERIODIC), device="cpu", out=tmp_path, progress=False)
    counts = sim.model.neighbors.counts.numpy()
    assert sim.particles.n == 20 * 10 and counts.min() == counts.max() > 0
    with pytest.raises(InvalidSceneError, match="periodic domain"):
        Simulation(parse_scene(PERIODIC.replace('"lattice"', '"scattered"')), device="cpu", out=tmp_path)


# ------------------------------------------------------------------ forced time steps that blow up


def _burgers_forced(dt, steps, tmp_path):
    s = load_scene("burgers_inviscid")
    s.output.usd = s.output.png = False
    s.time.dt, s.time.force_dt = dt, True
    s.time.t_end, s.output.frames = steps * dt, steps
    return Simulation(s, device="cpu", out=tmp_path, progress=False)


@pytest.mark.parametrize("dt", [0.06, 0.1])
def test_forced_burgers_beyond_its_limit_is_stopped(tmp_path, dt):
    # the case: inviscid Burgers at h = 1/64 with dt ~25x its CFL limit went u 1 -> 571 in
    # 4 steps and exited 0. Burgers' maximum principle keeps max |U| at its initial 1 (plus the
    # Gibbs overshoot of a shock): far above it the answer is wrong, and the run must say so
    sim = _burgers_forced(dt, 4, tmp_path)
    assert sim.dt > 10 * sim.dt_limit
    with pytest.raises(StabilityError, match=r"is \d+(\.\d+)?x the stability limit .*time.force_dt = true.*"
                                             r"(maximum principle|reversed direction and grew)"):
        sim.run()
    assert not (tmp_path / "summary.json").exists()


def _heat(spacing=0.05, order=2):
    s = load_scene("heat")
    s.particles.spacing = spacing
    s.time.order = order
    s.output.usd = s.output.png = False
    return s


def test_forced_heat_beyond_its_limit_stops_on_the_growth_signature(tmp_path):
    # heat has no maximum-principle check here: what stops it is the measured signature of the
    # real-axis instability (kernels.watch): at 1.5x the AB2 limit the fastest modes have G < -1,
    # the step-to-step change flips sign and grows. It is stopped while |u| is still far below the
    # blow-up limit (1e3 x the initial max)
    s = _heat()
    limit = Simulation(s, device="cpu", out=tmp_path, progress=False).dt_limit
    s.time.dt, s.time.force_dt = 1.5 * limit, True
    s.time.t_end, s.output.frames = 400 * s.time.dt, 40
    sim = Simulation(s, device="cpu", out=tmp_path, progress=False)
    with pytest.raises(StabilityError, match="reversed direction and grew at every step") as e:
        sim.run()
    assert float(str(e.value).split("max |u| = ")[1].split()[0]) < 100
    assert sim.step_index < 400


@pytest.mark.parametrize("make", [lambda: _heat(order=3), lambda: load_scene("dendrite")], ids=["heat_ab3", "dendrite"])
def test_growth_watch_stays_quiet_on_stable_runs(tmp_path, make):
    # the same watch switched on at the scene's own (stable) dt must never fire
    s = make()
    if s.scene.model == "dendrite":
        s.particles.spacing, s.time.t_end, s.output.frames = 0.15, 0.02, 4
    s.output.usd = s.output.png = False
    sim = Simulation(s, device="cpu", out=tmp_path, progress=False)
    sim.model.set_step(sim.dt, 0.5 * sim.dt, "pretend limit")  # dt "beyond" the limit: the watch runs
    assert sim.model._growth is not None
    sim.run()
    assert int(sim.model._growth["first"].numpy()[0]) == 2**31 - 1


def test_forced_vortex_far_beyond_cfl_is_stopped(tmp_path):
    # the case: tracers at many times the CFL limit end with position errors of metres
    scene = parse_scene(SMALL)
    limit = Simulation(scene, device="cpu", out=tmp_path, progress=False).dt_limit
    scene.time.dt, scene.time.force_dt = 155 * limit, True
    sim = Simulation(scene, device="cpu", out=tmp_path, progress=False)
    assert sim.dt > 10 * sim.dt_limit  # (capped at one frame interval)
    with pytest.raises(StabilityError, match=r"paths are wrong; likely cause: dt = .* is \d+(\.\d+)?x the CFL limit"):
        sim.run()


def test_vortex_a_little_beyond_cfl_still_runs(tmp_path):
    # 2x the CFL limit is still resolved (return error well below a spacing): not stopped
    scene = parse_scene(SMALL)
    limit = Simulation(scene, device="cpu", out=tmp_path, progress=False).dt_limit
    scene.time.dt, scene.time.force_dt = 2 * limit, True
    s = Simulation(scene, device="cpu", out=tmp_path, progress=False).run()
    assert s["return_error_max_over_spacing"] < 0.5


def test_nan_in_the_last_frame_is_an_error_not_a_summary(tmp_path):
    from pntwrks_warp.errors import NonFiniteError

    s = _heat()
    limit = Simulation(s, device="cpu", out=tmp_path, progress=False).dt_limit
    s.scene.dtype = "float32"
    s.time.dt, s.time.force_dt = 1e6 * limit, True
    s.time.t_end, s.output.frames = 8 * s.time.dt, 1  # one frame: the last one is the first check
    sim = Simulation(s, device="cpu", out=tmp_path, progress=False)
    with pytest.raises((NonFiniteError, StabilityError)):
        sim.run()
    assert not np.all(np.isfinite(sim.model.integrator.y.numpy()))
    assert not (tmp_path / "summary.json").exists()


# ------------------------------------------------------------------------------------- summary.json


def _strict_json(path):
    import json

    def refuse(name):
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(path.read_text(), parse_constant=refuse)


def test_summary_is_strict_json_with_non_finite_entries_flagged(tmp_path):
    # no motion: the CFL limit is infinite; written as null and named, not as Infinity
    scene = parse_scene(SMALL.replace('velocity = "single_vortex"', 'velocity = "uniform"\nvalue = [0.0, 0.0]'))
    scene.output.fields = ["phase"]
    scene.output.color_by = None
    s = Simulation(scene, device="cpu", out=tmp_path, progress=False).run()
    d = _strict_json(tmp_path / "summary.json")
    assert d["dt_limit"] is None and "dt_limit" in d["non_finite"] and s == d


def test_truncated_run_says_so(tmp_path):
    scene = parse_scene(SMALL)
    scene.time.max_steps = 5
    Simulation(scene, device="cpu", out=tmp_path, progress=False).run()
    d = _strict_json(tmp_path / "summary.json")
    assert d["truncated"] is True and d["status"] == "truncated" and d["steps"] == 5 < d["steps_full_run"]
    assert {"return_error_max", "return_error_rms"} <= set(d["not_final"]) and d["t"] < d["t_end"]
    full = Simulation(parse_scene(SMALL), device="cpu", out=tmp_path / "full", progress=False).run()
    assert full["truncated"] is False and "not_final" not in full and full["status"] == "complete"


def test_nan_result_is_an_error_not_a_summary(tmp_path, monkeypatch):
    # a NaN among the results (here injected into the model's summary) must fail the run: exit 2
    # on the command line, no summary.json (infinite limits are written as null and flagged)
    sim = Simulation(parse_scene(SMALL), device="cpu", out=tmp_path, progress=False)
    summary = sim.model.summary
    monkeypatch.setattr(sim.model, "summary", lambda: {**summary(), "return_error_max": float("nan")})
    from pntwrks_warp.errors import NonFiniteError

    with pytest.raises(NonFiniteError, match="return_error_max"):
        sim.run()
    assert not (tmp_path / "summary.json").exists()


def test_growth_watch_kernels_compile_for_cuda():
    # as tests/test_cuda_codegen.py does for the other kernel modules: sm_90 PTX through NVRTC
    import tempfile

    import warp as wp

    import pntwrks_warp.kernels.watch as W

    with tempfile.TemporaryDirectory() as d:
        assert wp.compile_aot_module(W, arch=90, use_ptx=True, module_dir=d)
