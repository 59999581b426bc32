"""Multiphase particle runs as a USD animation: the phase as an int primvar coloured by a
categorical map, and the interface of one phase as an animated UsdGeom.Mesh (2D: BasisCurves;
marching cubes of the phase's colour function each frame), in the stage usdview opens.

Reference for the mesh: a ball (disc) of phase-1 particles of radius R carried by the uniform
velocity v is, at time t, the sphere (circle) |x - c - v t| = R (exact: a translation keeps every
particle's offset); the mesh vertices are compared with it, in units of the particle spacing h."""

import numpy as np
import pytest

from pntwrks_warp.errors import InvalidSceneError
from pntwrks_warp.scene import parse_scene
from pntwrks_warp.simulation import Simulation

pytestmark = pytest.mark.usd

H, R, C, V = 0.05, 0.25, np.array([0.4, 0.5, 0.5]), np.array([0.2, 0.0, 0.0])
DROPLET = f"""
[scene]
model = "tracers"
dim = 3
device = "cpu"
[particles]
spacing = {H}
[[phases]]
center = {C.tolist()}
radius = {R}
[motion]
velocity = "uniform"
value = {V.tolist()}
[time]
t_end = 0.5
[output]
frames = 2
fields = ["phase"]
color_by = "phase"
hdf5 = true
usd = true
interface_phase = 1
interface_resolution = 32
"""


def droplet(*overrides):
    return parse_scene(DROPLET, "droplet", overrides)


def open_stage(path):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    return (stage, UsdGeom.Points(stage.GetPrimAtPath("/World/particles")),
            UsdGeom.Mesh(stage.GetPrimAtPath("/World/interface")))


def radial_error(mesh, code, t):
    """max and mean of (|x - c(t)| - R) / h over the mesh's vertices at time code ``code``."""
    v = np.asarray(mesh.GetPointsAttr().Get(code), dtype=np.float64)
    e = (np.linalg.norm(v - (C + V * t), axis=1) - R) / H
    return float(np.abs(e).max()), float(e.mean())


def closed_surface(mesh, code) -> bool:
    """Every edge of the triangles is shared by exactly two of them (a watertight surface)."""
    tri = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(code)).reshape(-1, 3)
    edges = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return bool(len(tri)) and bool(np.all(counts == 2))


def test_phase_primvar_colours_and_interface_mesh_every_frame(tmp_path):
    import h5py
    from pxr import UsdGeom

    Simulation(droplet(), out=tmp_path, progress=False).run()
    stage, pts, mesh = open_stage(tmp_path / "run.usd")
    codes = pts.GetPointsAttr().GetTimeSamples()
    assert len(codes) == 3
    with h5py.File(tmp_path / "run.h5", "r") as f:
        x0 = f["frames"][sorted(f["frames"])[0]]["positions"][()]
    inside = np.linalg.norm(x0 - C, axis=1) < R  # the [[phases]] ball at t = 0
    phase = np.asarray(UsdGeom.PrimvarsAPI(pts).GetPrimvar("phase").Get(codes[-1]))
    assert phase.dtype == np.int32 and np.array_equal(phase, inside.astype(np.int32))
    colors = np.asarray(pts.GetDisplayColorPrimvar().ComputeFlattened(codes[0]))
    assert len(np.unique(colors[phase == 0], axis=0)) == 1 and len(np.unique(colors[phase == 1], axis=0)) == 1
    assert not np.array_equal(colors[phase == 0][0], colors[phase == 1][0])
    # the mesh: one sample per frame, at the particles' time codes, a closed surface on the sphere
    assert mesh.GetPointsAttr().GetTimeSamples() == codes
    assert mesh.GetFaceVertexIndicesAttr().GetTimeSamples() == codes
    assert mesh.GetSubdivisionSchemeAttr().Get() == "none"
    tcps = stage.GetTimeCodesPerSecond()
    for code in codes:
        assert closed_surface(mesh, code)
        worst, mean = radial_error(mesh, code, code / tcps)
        assert worst < 1.0, f"t = {code / tcps}: a vertex {worst:.2f} h off the sphere"
        assert abs(mean) < 0.25, f"t = {code / tcps}: mean radial offset {mean:.2f} h"
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(codes[1]))
    assert counts.size and np.all(counts == 3)


def test_an_interrupted_run_keeps_its_frames_readable(tmp_path):
    """A run killed while writing its third frame (os._exit: nothing is closed or flushed after)
    leaves a stage whose first two frames play, interface mesh included."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[1])
    code = ("import os\n"
            "from pntwrks_warp.scene import parse_scene\n"
            "from pntwrks_warp.simulation import Simulation\n"
            "write = Simulation._write_frame\n"
            "def killed(self):\n"
            "    if self.frame_index == 2:\n"
            "        os._exit(3)\n"
            "    write(self)\n"
            "Simulation._write_frame = killed\n"
            f"Simulation(parse_scene({DROPLET!r}, 'droplet'), out={str(tmp_path)!r}, progress=False).run()\n")
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-c", code], cwd=root, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 3, r.stderr[-2000:]
    stage, pts, mesh = open_stage(tmp_path / "run.usd")
    codes = pts.GetPointsAttr().GetTimeSamples()
    assert len(codes) == 2 and mesh.GetPointsAttr().GetTimeSamples() == codes
    for code in codes:
        assert closed_surface(mesh, code)
        assert radial_error(mesh, code, code / stage.GetTimeCodesPerSecond())[0] < 1.0


def test_categorical_colours_are_one_per_label(tmp_path):
    from pxr import Usd, UsdGeom

    from pntwrks_warp.colormaps import colormap
    from pntwrks_warp.usd import WriterUSD

    labels = np.array([0, 1, 2, 12, 1, 0])
    with WriterUSD(tmp_path / "run.usd", dim=2, fields=["phase"], color_by="phase", colormap="tab10") as w:
        w.write_frame(0, 0.0, np.zeros((6, 2)), {"phase": labels})
    stage = Usd.Stage.Open(str(tmp_path / "run.usd"))
    pts = UsdGeom.Points(stage.GetPrimAtPath("/World/particles"))
    got = np.asarray(pts.GetDisplayColorPrimvar().ComputeFlattened(0.0))
    np.testing.assert_allclose(got, colormap("tab10", labels), atol=1e-7)
    assert len(np.unique(got[:3], axis=0)) == 3 and np.array_equal(got[2], got[3])  # 12 wraps onto 2


@pytest.mark.parametrize("overrides, key", [
    (("output.interface_phase=5",), "output.interface_phase = 5: no particle has that phase"),
    (("output.interface_resolution=3",), "output.interface_resolution"),
    (("phases=[]",), "output.interface_phase = 1: every particle has phase 0, so there is no interface"),
    (('output.fields=["speed"]', "output.color_by=\"speed\""), "output.interface_phase needs 'phase'"),
])
def test_bad_interface_input_names_the_key(tmp_path, overrides, key):
    with pytest.raises(InvalidSceneError, match=key):
        Simulation(droplet(*overrides), out=tmp_path, progress=False)


def test_interface_in_2d_is_closed_curves_on_the_circle(tmp_path):
    """2D: the interface is a UsdGeom.BasisCurves of closed polylines, on the translated circle."""
    from pxr import UsdGeom

    text = DROPLET.replace("dim = 3", "dim = 2").replace(str(C.tolist()), str(C[:2].tolist()))
    text = text.replace(str(V.tolist()), str(V[:2].tolist()))
    Simulation(parse_scene(text, "droplet2d"), out=tmp_path, progress=False).run()
    stage, pts, _ = open_stage(tmp_path / "run.usd")
    curves = UsdGeom.BasisCurves(stage.GetPrimAtPath("/World/interface"))
    codes = pts.GetPointsAttr().GetTimeSamples()
    assert curves and curves.GetTypeAttr().Get() == "linear"
    assert curves.GetPointsAttr().GetTimeSamples() == codes and len(codes) == 3
    for code in codes:
        p = np.asarray(curves.GetPointsAttr().Get(code), dtype=np.float64)
        counts = list(curves.GetCurveVertexCountsAttr().Get(code))
        assert len(counts) == 1 and counts[0] == len(p) and np.array_equal(p[0], p[-1])  # one closed loop
        assert np.all(p[:, 2] == 0)
        e = (np.linalg.norm(p[:, :2] - (C[:2] + V[:2] * code / stage.GetTimeCodesPerSecond()), axis=1) - R) / H
        assert np.abs(e).max() < 1.0 and abs(e.mean()) < 0.25, (np.abs(e).max(), e.mean())


def test_a_restarted_run_rebuilds_the_same_interface_mesh(tmp_path):
    """``pntwrks run --restart`` rebuilds run.usd from the HDF5 frames: the mesh of every frame
    is the uninterrupted run's, point for point."""
    full, part = tmp_path / "full", tmp_path / "part"
    Simulation(droplet(), out=full, progress=False).run()
    scene = droplet()
    sim = Simulation(scene, out=part, progress=False)
    scene.time.max_steps = sim.steps_per_frame  # stop after frame 1
    assert sim.run()["truncated"]
    Simulation.restart(part / "run.h5", progress=False).resume()
    (sa, _, ma), (sb, _, mb) = open_stage(full / "run.usd"), open_stage(part / "run.usd")  # keep the stages
    codes = ma.GetPointsAttr().GetTimeSamples()
    assert len(codes) == 3 and mb.GetPointsAttr().GetTimeSamples() == codes
    for c in codes:
        np.testing.assert_array_equal(np.asarray(ma.GetPointsAttr().Get(c)), np.asarray(mb.GetPointsAttr().Get(c)))
        assert list(ma.GetFaceVertexIndicesAttr().Get(c)) == list(mb.GetFaceVertexIndicesAttr().Get(c))


def test_any_model_writes_the_particles_phase(tmp_path):
    """A model that keeps no phase of its own (heat) still writes the phase its particles carry."""
    from pxr import UsdGeom

    from small_scenes import HEAT, scene

    Simulation(scene(HEAT, 'output.fields=["u", "phase"]', 'output.color_by="phase"', "output.usd=true"),
               out=tmp_path, progress=False).run()
    stage, pts, _ = open_stage(tmp_path / "run.usd")
    phase = UsdGeom.PrimvarsAPI(pts).GetPrimvar("phase")
    assert phase.GetTypeName() == "int[]" and phase.GetAttr().GetNumTimeSamples() == 0  # stored once
    assert not np.asarray(phase.Get(0.0)).any()
    assert len(np.unique(np.asarray(pts.GetDisplayColorPrimvar().ComputeFlattened(0.0)), axis=0)) == 1
