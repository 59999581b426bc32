"""The HDF5 output as ParaView and other readers open it: VTK's XDMF reader (what ParaView's
"XDMF Reader" is built on) and meshio's XDMF time-series reader read every frame of a run, with
the values h5py reads; datasets use the deflate filter every HDF5 build has (LZF, the former
default, is a plugin VTK lacks: its reader failed with "required filter 'lzf' is not registered");
units are attributes; restart state stays out of the frames and the sidecar."""

import json

import h5py
import meshio
import numpy as np
import pytest
import vtk
from vtk.util.numpy_support import vtk_to_numpy

from pntwrks_warp.simulation import Simulation
from small_scenes import HEAT as HEAT_TEXT
from small_scenes import TRACERS as TRACERS_TEXT
from small_scenes import scene

HEAT = (HEAT_TEXT, "output.fields=[\"u\", \"tags\"]")
TRACERS = (TRACERS_TEXT, "output.fields=[\"phase\", \"velocity\", \"displacement\"]")


def run(text_and_overrides, out):
    Simulation(scene(*text_and_overrides), out=out, progress=False).run()
    return out / "run.h5", out / "run.xdmf"


def vtk_frames(xdmf):
    r = vtk.vtkXdmfReader()
    r.SetFileName(str(xdmf))
    r.UpdateInformation()
    times = r.GetOutputInformation(0).Get(vtk.vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    for t in times:
        r.UpdateTimeStep(t)
        grid = r.GetOutputDataObject(0)
        pd = grid.GetPointData()
        arrays = {pd.GetArrayName(k): vtk_to_numpy(pd.GetArray(k)).copy() for k in range(pd.GetNumberOfArrays())}
        yield t, vtk_to_numpy(grid.GetPoints().GetData()).copy(), grid.GetNumberOfCells(), arrays


def h5_frames(h5):
    with h5py.File(h5, "r") as f:
        for k in sorted(f["frames"]):
            g = f["frames"][k]
            yield g.attrs["time"], {name: g[name][()] for name in g}


@pytest.mark.parametrize("scene", [HEAT, TRACERS], ids=["heat", "tracers"])
def test_vtk_xdmf_reader_reads_every_frame(scene, tmp_path):
    h5, xdmf = run(scene, tmp_path)
    ours = list(h5_frames(h5))
    theirs = list(vtk_frames(xdmf))
    assert len(theirs) == len(ours) >= 4
    for (t, data), (tv, points, cells, arrays) in zip(ours, theirs):
        assert tv == pytest.approx(t, rel=0, abs=1e-12)
        n, dim = data["positions"].shape
        assert cells == n  # one vertex cell per particle: ParaView draws them
        np.testing.assert_array_equal(points[:, :dim], data["positions"])
        assert set(arrays) == set(data) - {"positions"}  # the user's fields, no restart state
        for name, a in arrays.items():
            np.testing.assert_array_equal(a.reshape(data[name].shape), data[name])


def test_meshio_time_series_reader(tmp_path):
    h5, xdmf = run(HEAT, tmp_path)
    ours = list(h5_frames(h5))
    with meshio.xdmf.TimeSeriesReader(str(xdmf)) as r:
        points, cells = r.read_points_cells()
        assert cells[0].type == "vertex" and len(cells[0].data) == len(points)
        assert r.num_steps == len(ours)
        for k, (t, data) in enumerate(ours):
            tm, point_data, _ = r.read_data(k)
            assert tm == pytest.approx(t)
            np.testing.assert_array_equal(point_data["u"], data["u"])


def test_filters_units_and_no_restart_state_in_frames(tmp_path):
    h5, xdmf = run(TRACERS, tmp_path)
    with h5py.File(h5, "r") as f:
        units = json.loads(f.attrs["units"])
        assert units == {"positions": "m", "phase": "1", "velocity": "m/s", "displacement": "m"}
        for k in f["frames"]:
            g = f["frames"][k]
            assert g.attrs["time_units"] == "s"
            assert set(g) == {"positions", "phase", "velocity", "displacement"}
            for name, ds in g.items():
                assert ds.compression == "gzip" and ds.shuffle
                assert ds.attrs["units"] == units[name]
    assert "restart" not in xdmf.read_text() and "_x0" not in xdmf.read_text()


def test_the_default_scene_opens_in_vtk(tmp_path):
    """The built-in default scene, shrunk (coarser points, a shorter run), through VTK's reader."""
    from pntwrks_warp.scene import load_scene

    sc = load_scene(None, ["particles.spacing=0.02", "time.t_end=0.5", "output.frames=2", "output.usd=false",
                           "scene.device=\"cpu\""])
    Simulation(sc, out=tmp_path, progress=False).run()
    ours = list(h5_frames(tmp_path / "run.h5"))
    theirs = list(vtk_frames(tmp_path / "run.xdmf"))
    assert len(theirs) == len(ours) == 3
    _, data = ours[-1]
    _, points, cells, arrays = theirs[-1]
    assert cells == data["positions"].shape[0] and set(arrays) == set(sc.output.fields)
    np.testing.assert_array_equal(points[:, :2], data["positions"])
    np.testing.assert_array_equal(arrays["color"], data["color"])
