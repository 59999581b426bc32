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
