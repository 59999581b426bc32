"""Tests of pntwrks_warp.writers (HDF5 + XDMF, USD) and pntwrks_warp.colormaps."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from pntwrks_warp.colormaps import COLORMAPS, NAN_COLOR, colormap
from pntwrks_warp.errors import InvalidInputError, OutputError
from pntwrks_warp.usd import WriterUSD
from pntwrks_warp.writers import Frame, WriterHDF5, list_frames, read_frame

RNG = np.random.default_rng(7)


def _frame_data(n, dim):
    return (
        RNG.random((n, dim)),
        {"rho": RNG.random(n).astype(np.float32), "vel": RNG.random((n, 3)), "phase": RNG.integers(0, 3, n)},
    )


# ------------------------------------------------------------------------------------------ HDF5


@pytest.mark.parametrize("dim", [2, 3])
def test_hdf5_round_trip(tmp_path, dim):
    path = tmp_path / "run.h5"
    meta = {"scene": "dam_break", "scene_toml": "[scene]\nname = 'x'\n" * 5000, "version": "0.1.0",
            "device": "cpu", "dtype": "float32", "dim": dim, "h": 0.01, "tags": ["a", "b"]}
    written = []
    with WriterHDF5(path, dim=dim, fields=["rho", "vel", "phase"], metadata=meta) as w:
        for k in range(3):
            pos, fields = _frame_data(10 + k, dim)
            assert w.write_frame(10 * k, 0.1 * k, pos, fields) == k
            written.append((pos, fields))
    assert list_frames(path) == [(0, 0, 0.0), (1, 10, 0.1), (2, 20, 0.2)]
    for k, (pos, fields) in enumerate(written):
        fr = read_frame(path, k)
        assert isinstance(fr, Frame) and (fr.index, fr.step, fr.time) == (k, 10 * k, 0.1 * k)
        np.testing.assert_array_equal(fr.positions, pos)
        assert set(fr.fields) == {"rho", "vel", "phase"}
        for name, a in fields.items():
            np.testing.assert_array_equal(fr.fields[name], a)
            assert fr.fields[name].dtype == a.dtype
    md = read_frame(path).metadata
    assert md["pntwrks_format"] == 1 and md["dim"] == dim and md["fields"] == ["rho", "vel", "phase"]
    assert md["scene_toml"] == meta["scene_toml"] and md["h"] == 0.01 and md["tags"] == ["a", "b"]
    with h5py.File(path, "r") as f:
        g = f["frames/000001"]
        assert (g.attrs["step"], g.attrs["time"], g.attrs["index"]) == (10, 0.1, 1)
        assert g["positions"].compression == "gzip" and g["positions"].shuffle and g["positions"].chunks


def test_hdf5_varying_n_and_only_requested_fields(tmp_path):
    path = tmp_path / "run.h5"
    with WriterHDF5(path, dim=3, fields=["rho"]) as w:
        for n in (5, 0, 17):
            pos, fields = _frame_data(n, 3)
            w.write_frame(0, float(n), pos, fields)  # "vel" and "phase" are given but not requested
    assert [read_frame(path, i).positions.shape[0] for i in range(3)] == [5, 0, 17]
    with h5py.File(path, "r") as f:
        assert set(f["frames/000002"]) == {"positions", "rho"}


def test_hdf5_validation_errors(tmp_path):
    w = WriterHDF5(tmp_path / "run.h5", dim=2, fields=["rho", "vel"])
    pos, fields = _frame_data(4, 2)
    with pytest.raises(InvalidInputError, match="'vel'"):
        w.write_frame(0, 0.0, pos, {"rho": fields["rho"]})
    with pytest.raises(InvalidInputError, match="positions"):
        w.write_frame(0, 0.0, RNG.random((4, 3)), fields)
    with pytest.raises(InvalidInputError, match="'rho'"):
        w.write_frame(0, 0.0, pos, {**fields, "rho": np.ones(5)})
    w.close()
    with pytest.raises(OutputError):
        w.write_frame(0, 0.0, pos, fields)
    with pytest.raises(InvalidInputError):
        WriterHDF5(tmp_path / "b.h5", dim=4, fields=[])
    with pytest.raises(InvalidInputError):
        WriterHDF5(tmp_path / "b.h5", dim=2, fields=[], compression="zstd")
    with pytest.raises(InvalidInputError, match="dim"):
        WriterHDF5(tmp_path / "b.h5", dim=2, fields=[], metadata={"dim": 3})


@pytest.mark.parametrize("compression", ["lzf", "gzip", None])
def test_hdf5_compression(tmp_path, compression):
    path = tmp_path / "run.h5"
    pos = np.zeros((4096, 3))  # constant data: every filter shrinks it
    with WriterHDF5(path, dim=3, fields=["rho"], compression=compression) as w:
        w.write_frame(0, 0.0, pos, {"rho": np.ones(4096)})
    with h5py.File(path, "r") as f:
        d = f["frames/000000/positions"]
        assert d.compression == compression
        if compression:
            assert d.shuffle and d.id.get_storage_size() < pos.nbytes / 4
    np.testing.assert_array_equal(read_frame(path).fields["rho"], 1.0)


@pytest.mark.parametrize("dim", [2, 3])
def test_xdmf_sidecar(tmp_path, dim):
    path = tmp_path / "run.h5"
    with WriterHDF5(path, dim=dim, fields=["rho", "vel", "phase"]) as w:
        for k in range(4):
            pos, fields = _frame_data(6 + k, dim)
            fields["phase"] = fields["phase"].astype(bool)
            fields["s2"] = RNG.random((6 + k, 2))
            w.write_frame(k, 0.5 * k, pos, fields)
            # rewritten after each frame: valid XML with every frame so far
            assert len(ET.parse(tmp_path / "run.xdmf").getroot().findall("./Domain/Grid/Grid")) == k + 1
    root = ET.parse(tmp_path / "run.xdmf").getroot()
    assert root.tag == "Xdmf" and root.get("Version") == "3.0"
    series = root.find("Domain/Grid")
    assert (series.get("GridType"), series.get("CollectionType")) == ("Collection", "Temporal")
    grids = series.findall("Grid")
    assert [float(g.find("Time").get("Value")) for g in grids] == [0.0, 0.5, 1.0, 1.5]
    g = grids[3]
    top = g.find("Topology")
    assert top.get("TopologyType") == "Polyvertex" and top.get("NumberOfElements") == "9"
    geo = g.find("Geometry")
    assert geo.get("GeometryType") == ("XY" if dim == 2 else "XYZ")
    assert geo.find("DataItem").text == "run.h5:/frames/000003/positions"
    assert geo.find("DataItem").get("Dimensions") == f"9 {dim}"
    attrs = {a.get("Name"): a for a in g.findall("Attribute")}
    assert set(attrs) == {"rho", "vel", "phase"}
    kinds = {k: a.get("AttributeType") for k, a in attrs.items()}
    assert kinds == {"rho": "Scalar", "vel": "Vector", "phase": "Scalar"}
    item = attrs["rho"].find("DataItem")
    assert item.text == "run.h5:/frames/000003/rho"
    assert (item.get("NumberType"), item.get("Precision"), item.get("Dimensions")) == ("Float", "4", "9")
    assert attrs["phase"].find("DataItem").get("NumberType") == "UChar"
    with h5py.File(path, "r") as f:  # every referenced dataset exists with the stated shape
        for it in root.iter("DataItem"):
            name, ds = it.text.split(":")
            assert f[ds].shape == tuple(int(s) for s in it.get("Dimensions").split())
    assert not list(tmp_path.glob("*.tmp*"))


def test_xdmf_matrix_attribute(tmp_path):
    with WriterHDF5(tmp_path / "run.h5", dim=2, fields=["u"]) as w:
        w.write_frame(0, 0.0, np.zeros((3, 2)), {"u": np.zeros((3, 2))})
    attr = ET.parse(tmp_path / "run.xdmf").getroot().find(".//Attribute")
    assert attr.get("AttributeType") == "Matrix" and attr.find("DataItem").get("Dimensions") == "3 2"


def test_read_frame_indices_and_errors(tmp_path):
    path = tmp_path / "run.h5"
    with WriterHDF5(path, dim=2, fields=[]) as w:
        for k in range(3):
            w.write_frame(k, float(k), np.full((2, 2), k), {})
        assert read_frame(path, -1).index == 2  # readable while the writer is open
    assert read_frame(path).index == 2 and read_frame(path, -3).index == 0
    np.testing.assert_array_equal(read_frame(path, -2).positions, 1.0)
    with pytest.raises(OutputError, match=r"0\.\.2"):
        read_frame(path, 3)
    with pytest.raises(OutputError, match=r"0\.\.2"):
        read_frame(path, -4)
    with pytest.raises(OutputError, match="missing.h5"):
        read_frame(tmp_path / "missing.h5")
    with pytest.raises(OutputError):
        list_frames(tmp_path / "missing.h5")
    with h5py.File(tmp_path / "other.h5", "w"):
        pass
    with pytest.raises(OutputError, match="not a pntwrks_warp"):
        read_frame(tmp_path / "other.h5")
    empty = tmp_path / "empty.h5"
    WriterHDF5(empty, dim=3, fields=["rho"]).close()
    assert list_frames(empty) == []
    with pytest.raises(OutputError, match="no frames"):
        read_frame(empty)


def test_restart_truncates_tail(tmp_path):
    path = tmp_path / "run.h5"
    with WriterHDF5(path, dim=3, fields=["rho"], compression="gzip", metadata={"scene": "s"}) as w:
        for k in range(5):
            w.write_frame(100 * k, 0.1 * k, np.full((3, 3), k), {"rho": np.full(3, k)})
    w, start = WriterHDF5.open_for_restart(path, 2)
    with w:
        assert (start.index, start.step, start.time) == (2, 200, 0.2)
        np.testing.assert_array_equal(start.fields["rho"], 2)
        assert (w.dim, w.fields, w.compression, w.next_index) == (3, ("rho",), "gzip", 3)
        assert [f[0] for f in list_frames(path)] == [0, 1, 2]
        assert w.write_frame(250, 0.25, np.zeros((4, 3)), {"rho": np.zeros(4)}) == 3
    assert list_frames(path) == [(0, 0, 0.0), (1, 100, 0.1), (2, 200, 0.2), (3, 250, 0.25)]
    assert read_frame(path).positions.shape == (4, 3) and read_frame(path).metadata["scene"] == "s"
    assert len(ET.parse(tmp_path / "run.xdmf").getroot().findall("./Domain/Grid/Grid")) == 4
    w, start = WriterHDF5.open_for_restart(path)  # default: the last frame
    w.close()
    assert start.index == 3
    with pytest.raises(OutputError):
        WriterHDF5(path, dim=2, fields=["rho"], mode="a")  # layout differs
    with pytest.raises(OutputError):
        WriterHDF5.open_for_restart(path, 9)


def test_interrupted_run_keeps_frames(tmp_path):
    path = tmp_path / "run.h5"
    code = textwrap.dedent(f"""
        import os, signal, numpy as np
        from pntwrks_warp.writers import WriterHDF5
        w = WriterHDF5({str(path)!r}, dim=3, fields=["rho"])
        for k in range(3):
            w.write_frame(k, 0.1 * k, np.full((50, 3), k, dtype=np.float32), {{"rho": np.arange(50.0) + k}})
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=60)
    assert proc.returncode == -9, proc.stderr.decode()
    assert [f[0] for f in list_frames(path)] == [0, 1, 2]
    fr = read_frame(path, -1)
    np.testing.assert_array_equal(fr.positions, 2.0)
    np.testing.assert_array_equal(fr.fields["rho"], np.arange(50.0) + 2)
    assert len(ET.parse(tmp_path / "run.xdmf").getroot().findall("./Domain/Grid/Grid")) == 3
    w, start = WriterHDF5.open_for_restart(path)  # and the run can go on
    with w:
        assert start.index == 2 and w.write_frame(3, 0.3, np.zeros((1, 3)), {"rho": np.zeros(1)}) == 3


# ------------------------------------------------------------------------------------------- USD


@pytest.mark.usd
def test_usd_points_time_samples(tmp_path):
    from pxr import Usd, UsdGeom

    path = tmp_path / "run.usd"
    frames = []
    with WriterUSD(path, dim=3, fields=["rho", "vel", "phase", "s2"], color_by="rho", width=0.05,
                   time_codes_per_second=100.0, metadata={"scene": "s"}) as w:
        for k in range(3):
            pos, fields = _frame_data(8 + k, 3)
            fields["s2"] = RNG.random((8 + k, 2))
            w.write_frame(k, 0.01 * (k + 1), pos, fields, widths=None if k else np.full(8, 0.2))
            frames.append((pos, fields))
    stage = Usd.Stage.Open(str(path))
    assert stage.GetTimeCodesPerSecond() == 100.0 and stage.GetFramesPerSecond() == 100.0
    assert stage.GetStartTimeCode() == pytest.approx(1.0) and stage.GetEndTimeCode() == pytest.approx(3.0)
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetDefaultPrim().GetPath() == "/World"
    assert stage.GetRootLayer().customLayerData["scene"] == "s"
    prim = stage.GetPrimAtPath("/World/particles")
    assert prim.IsA(UsdGeom.Points)
    pts = UsdGeom.Points(prim)
    assert pts.GetPointsAttr().GetNumTimeSamples() == 3
    codes = pts.GetPointsAttr().GetTimeSamples()
    assert codes == pytest.approx([1.0, 2.0, 3.0])
    pos, fields = frames[1]
    np.testing.assert_allclose(np.asarray(pts.GetPointsAttr().Get(codes[1])), pos, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(pts.GetWidthsAttr().Get(codes[0])), 0.2)
    np.testing.assert_allclose(np.asarray(pts.GetWidthsAttr().Get(codes[1])), 0.05)
    pv = UsdGeom.PrimvarsAPI(prim)
    names = {p.GetPrimvarName() for p in pv.GetAuthoredPrimvars()}
    assert names == {"rho", "vel", "phase", "s2", "displayColor"}
    types = {n: str(pv.GetPrimvar(n).GetTypeName()) for n in ("rho", "vel", "phase", "s2")}
    assert types == {"rho": "float[]", "vel": "float3[]", "phase": "int[]", "s2": "float[]"}
    assert pv.GetPrimvar("s2").GetElementSize() == 2
    assert pv.GetPrimvar("rho").GetInterpolation() == UsdGeom.Tokens.vertex
    np.testing.assert_allclose(np.asarray(pv.GetPrimvar("rho").Get(codes[1])), fields["rho"], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(pv.GetPrimvar("vel").Get(codes[1])), fields["vel"], rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(pv.GetPrimvar("phase").Get(codes[1])), fields["phase"])
    np.testing.assert_allclose(np.asarray(pv.GetPrimvar("s2").Get(codes[1])), fields["s2"].ravel(), rtol=1e-6)
    assert pv.GetPrimvar("rho").GetAttr().GetNumTimeSamples() == 3
    color = np.asarray(pts.GetDisplayColorPrimvar().ComputeFlattened(codes[1]))  # an indexed primvar
    assert color.shape == (9, 3) and np.all((color >= 0) & (color <= 1))
    rho0 = frames[0][1]["rho"]  # colour range fixed by the first frame, quantised to a 256-colour palette
    lo, hi = rho0.min(), rho0.max()
    level = lo + np.clip(np.rint((fields["rho"] - lo) / (hi - lo) * 255), 0, 255) / 255 * (hi - lo)
    np.testing.assert_allclose(color, colormap("viridis", level, lo, hi), atol=1e-6)
    assert prim.GetAttribute("pntwrks:step").Get(codes[2]) == 2


@pytest.mark.usd
def test_usd_2d_padding_and_fields_only_requested(tmp_path):
    from pxr import Usd, UsdGeom

    path = tmp_path / "run.usdc"
    pos = RNG.random((5, 2))
    with WriterUSD(path, dim=2, fields=["rho"], color_by="phase", prim_path="/particles") as w:
        w.write_frame(0, 0.0, pos, {"rho": np.ones(5), "phase": np.arange(5), "vel": np.ones((5, 3))})
    stage = Usd.Stage.Open(str(path))
    pts = UsdGeom.Points(stage.GetPrimAtPath("/particles"))
    p = np.asarray(pts.GetPointsAttr().Get(0.0))
    np.testing.assert_allclose(p[:, :2], pos, rtol=1e-6)
    np.testing.assert_array_equal(p[:, 2], 0.0)
    names = {q.GetPrimvarName() for q in UsdGeom.PrimvarsAPI(pts).GetAuthoredPrimvars()}
    assert names == {"rho", "displayColor"}  # "phase" only colours, "vel" was not requested
    assert np.asarray(pts.GetDisplayColorPrimvar().ComputeFlattened(0.0)).shape == (5, 3)


@pytest.mark.usd
def test_usd_errors_and_saves(tmp_path):
    from pxr import Usd

    path = tmp_path / "run.usd"
    with pytest.raises(InvalidInputError, match="viridis"):
        WriterUSD(path, dim=3, fields=[], colormap="jet")
    with pytest.raises(InvalidInputError):
        WriterUSD(tmp_path / "run.abc", dim=3, fields=[])
    with pytest.raises(InvalidInputError):
        WriterUSD(path, dim=3, fields=["bad name"])
    w = WriterUSD(path, dim=3, fields=["rho"], color_by="temperature", save_every=2)
    pos = np.zeros((3, 3))
    with pytest.raises(InvalidInputError, match="temperature"):
        w.write_frame(0, 0.0, pos, {"rho": np.ones(3)})
    with pytest.raises(InvalidInputError, match="'rho'"):
        w.write_frame(0, 0.0, pos, {"temperature": np.ones(3)})
    w.write_frame(0, 0.0, pos, {"rho": np.ones(3), "temperature": np.ones(3)})
    with pytest.raises(InvalidInputError, match="increase"):
        w.write_frame(1, 0.0, pos, {"rho": np.ones(3), "temperature": np.ones(3)})
    with pytest.raises(InvalidInputError, match="widths"):
        w.write_frame(1, 1.0, pos, {"rho": np.ones(3), "temperature": np.ones(3)}, widths=np.ones(2))
    w.write_frame(1, 1.0, pos, {"rho": np.ones(3), "temperature": np.ones(3)})  # 2nd frame: root saved
    w.write_frame(2, 2.0, pos, {"rho": np.ones(3), "temperature": np.ones(3)})  # its clip only, so far
    assert _disk_samples(path) == 2
    w.close()
    assert _disk_samples(path) == 3
    # a second writer on the same path replaces the run, even with the stage open in this process
    stage = Usd.Stage.Open(str(path))
    with WriterUSD(path, dim=3, fields=[]) as w2:
        w2.write_frame(0, 0.0, pos)
    del stage
    assert _disk_samples(path) == 1
    assert sorted(p.name for p in (tmp_path / "run_frames").iterdir()) == ["frame_000000.usdc", "manifest.usda"]


def _disk_samples(path) -> int:
    """Frames of ``points`` the root layer on disk plays (a fresh stage: not one held in memory)."""
    from pxr import Sdf, Usd, UsdGeom

    layer = Sdf.Layer.FindOrOpen(str(path))
    layer.Reload()
    stage = Usd.Stage.Open(layer)
    return len(UsdGeom.Points(stage.GetPrimAtPath("/World/particles")).GetPointsAttr().GetTimeSamples())


# ------------------------------------------------------------------------------------- colormaps


def test_colormap_endpoints_nan_constant():
    v = colormap("viridis", np.array([0.0, 1.0, np.nan, np.inf]))
    assert v.dtype == np.float32 and v.shape == (4, 3)
    np.testing.assert_allclose(v[0], [0.267004, 0.004874, 0.329415], atol=1e-6)
    np.testing.assert_allclose(v[1], [0.993248, 0.906157, 0.143936], atol=1e-6)
    np.testing.assert_allclose(v[2], NAN_COLOR)
    np.testing.assert_allclose(v[3], v[1])
    np.testing.assert_allclose(colormap("gray", [2.0, 2.0, 2.0]), 0.0)  # constant -> low colour
    np.testing.assert_allclose(colormap("gray", [0.0, 5.0, 10.0], vmin=0, vmax=5)[:, 0], [0.0, 1.0, 1.0])
    c = colormap("coolwarm", [-1.0, 0.0, 1.0])
    assert c[0, 2] > c[0, 0] and c[2, 0] > c[2, 2]  # blue to red
    np.testing.assert_allclose(c[1], c[1, 0])  # grey in the middle
    for name in COLORMAPS:
        assert colormap(name, np.linspace(0, 1, 7)).shape == (7, 3)
    assert colormap("viridis", []).shape == (0, 3)


def test_colormap_viridis_luminance_monotone():
    rgb = colormap("viridis", np.linspace(0.0, 1.0, 257)).astype(np.float64)
    linear = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)  # sRGB decode
    luminance = linear @ np.array([0.2126, 0.7152, 0.0722])
    assert np.all(np.diff(luminance) > 0)


def test_colormap_errors():
    with pytest.raises(InvalidInputError, match="viridis, coolwarm, gray"):
        colormap("jet", [0.0])
    with pytest.raises(InvalidInputError):
        colormap("gray", np.zeros((2, 2)))
    with pytest.raises(InvalidInputError):
        colormap("gray", [0.0, 1.0], vmin=2.0, vmax=1.0)


@pytest.mark.usd
def test_usd_save_on_a_full_disk_keeps_the_last_saved_file(tmp_path):
    # a file-size limit (RLIMIT_FSIZE) stands in for a full disk; Sdf's own Save of a crate file
    # left a truncated, unreadable file there
    path = tmp_path / "run.usd"
    code = textwrap.dedent(f"""
        import numpy as np, resource
        from pntwrks_warp.errors import OutputError
        from pntwrks_warp.usd import WriterUSD
        w = WriterUSD({str(path)!r}, dim=3, fields=["a"], save_every=1)
        rng = np.random.default_rng(0)
        try:
            for k in range(40):
                if k == 3:  # each frame's clip is ~0.3 MB: from now on none fits
                    resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))
                w.write_frame(k, 0.1 * (k + 1), rng.random((20000, 3)), {{"a": rng.random(20000)}})
        except OutputError as e:
            print("saved", k, "|", e)
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "saved" in proc.stdout, proc.stderr[-2000:]
    k = int(proc.stdout.split()[1])
    assert k == 3
    assert "\n" not in proc.stdout.strip() and "the frames saved before are kept" in proc.stdout
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    assert len(UsdGeom.Points(stage.GetPrimAtPath("/World/particles")).GetPointsAttr().GetTimeSamples()) == k
    np.testing.assert_array_equal(  # and the last one plays its values
        np.asarray(UsdGeom.Points(stage.GetPrimAtPath("/World/particles")).GetPointsAttr().Get(0.1 * k)).shape,
        (20000, 3))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.usd", "run_frames"]  # no temporary file left
    frames = sorted(p.name for p in (tmp_path / "run_frames").iterdir())
    assert frames == [f"frame_{i:06d}.usdc" for i in range(len(frames) - 1)] + ["manifest.usda"]
