"""A run's USD output as usdview / Omniverse / Blender read it (through pxr): an animated
UsdGeom.Points whose every frame plays the values the HDF5 frames hold, metres and seconds
declared, what never changes stored once, and frames written without rewriting earlier ones."""

import h5py
import numpy as np
import pytest

from pntwrks_warp.simulation import Simulation
from small_scenes import HEAT as HEAT_TEXT
from small_scenes import TRACERS as TRACERS_TEXT
from small_scenes import scene

pytestmark = pytest.mark.usd

TRACERS = scene(TRACERS_TEXT, "time.t_end=0.4", "output.frames=4", 'output.fields=["phase", "speed"]',
                'output.color_by="speed"', "output.usd=true")
HEAT = (HEAT_TEXT, "particles.method=\"jittered\"", "output.frames=3", 'output.color_by="u"', "output.usd=true")


def open_points(path):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    return stage, UsdGeom.Points(stage.GetPrimAtPath("/World/particles"))


def h5_frames(path):
    with h5py.File(path, "r") as f:
        return [(float(g.attrs["time"]), {k: g[k][()] for k in g}) for g in (f["frames"][k] for k in sorted(f["frames"]))]


def test_every_frame_plays_the_hdf5_values(tmp_path):
    from pxr import UsdGeom

    Simulation(TRACERS, out=tmp_path, progress=False).run()
    stage, pts = open_points(tmp_path / "run.usd")
    frames = h5_frames(tmp_path / "run.h5")
    tcps = stage.GetTimeCodesPerSecond()
    assert tcps == pytest.approx(1 / 0.1)  # one time code per frame interval (t_end / frames)
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0 and UsdGeom.GetStageUpAxis(stage) == "Z"
    codes = pts.GetPointsAttr().GetTimeSamples()
    assert codes == pytest.approx([t * tcps for t, _ in frames])
    assert stage.GetStartTimeCode() == codes[0] and stage.GetEndTimeCode() == codes[-1]
    pv = UsdGeom.PrimvarsAPI(pts)
    for code, (t, data) in zip(codes, frames):
        p = np.asarray(pts.GetPointsAttr().Get(code))
        np.testing.assert_array_equal(p[:, :2], data["positions"].astype(np.float32))
        np.testing.assert_array_equal(np.asarray(pv.GetPrimvar("speed").Get(code)), data["speed"].astype(np.float32))
    # stored once: widths and the phase the particles carry, as plain values, not time samples
    assert pts.GetWidthsAttr().GetNumTimeSamples() == 0 and pv.GetPrimvar("phase").GetAttr().GetNumTimeSamples() == 0
    np.testing.assert_array_equal(np.asarray(pv.GetPrimvar("phase").Get(codes[-1])), frames[-1][1]["phase"])
    np.testing.assert_allclose(np.asarray(pts.GetWidthsAttr().Get(codes[2])), 0.05)
    colors = [np.asarray(pts.GetDisplayColorPrimvar().ComputeFlattened(c)) for c in codes]
    assert colors[0].shape == (frames[0][1]["positions"].shape[0], 3)
    assert not np.array_equal(colors[0], colors[-1])  # colours follow the speed


def test_fixed_points_are_stored_once_and_frames_never_rewritten(tmp_path):
    sim = Simulation(scene(*HEAT), out=tmp_path, progress=False)
    sim.run()
    stage, pts = open_points(tmp_path / "run.usd")
    assert pts.GetPointsAttr().GetNumTimeSamples() == 0  # fixed points: one value
    assert len(pts.GetDisplayColorPrimvar().GetIndicesAttr().GetTimeSamples()) == 4  # colours per frame
    clips = sorted((tmp_path / "run_frames").glob("frame_*.usdc"))
    assert len(clips) == 4
    sizes = [c.stat().st_size for c in clips]
    assert max(sizes) < 1.5 * min(sizes)  # each clip holds one frame, not the run so far


def test_a_frame_is_written_once(tmp_path):
    from pntwrks_warp.usd import WriterUSD

    rng = np.random.default_rng(1)
    w = WriterUSD(tmp_path / "run.usd", dim=3, fields=["a"])
    w.write_frame(0, 0.0, rng.random((100, 3)), {"a": rng.random(100)})
    clip = tmp_path / "run_frames" / "frame_000000.usdc"
    before = (clip.stat().st_ino, clip.stat().st_mtime_ns, clip.read_bytes())
    for k in range(1, 5):
        w.write_frame(k, float(k), rng.random((100, 3)), {"a": rng.random(100)})
    w.close()
    assert (clip.stat().st_ino, clip.stat().st_mtime_ns, clip.read_bytes()) == before


def test_static_attribute_that_changes_is_an_error(tmp_path):
    from pntwrks_warp.errors import InvalidInputError
    from pntwrks_warp.usd import WriterUSD

    w = WriterUSD(tmp_path / "run.usd", dim=2, fields=["phase"], static=("phase",))
    w.write_frame(0, 0.0, np.zeros((3, 2)), {"phase": np.array([0, 1, 1])})
    with pytest.raises(InvalidInputError, match="phase was declared static"):
        w.write_frame(1, 1.0, np.zeros((3, 2)), {"phase": np.array([0, 1, 0])})
    w.close()


def test_usd_without_usd_core_is_one_clean_error(tmp_path):
    import subprocess
    import sys

    code = ("import sys; sys.modules['pxr'] = None\n"  # as on a machine without usd-core
            "from pntwrks_warp.cli import main\n"
            f"sys.exit(main(['run', 'heat', '--max-steps', '1', '--out', {str(tmp_path)!r}, '--quiet', '--device', 'cpu']))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "pntwrks: error: OutputError: USD output needs usd-core" in r.stderr
