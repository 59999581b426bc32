"""The ``pntwrks`` command line: run, validate, scenes, info, and errors as messages."""

import json
import subprocess
import sys

import pytest

from pntwrks_warp.cli import main

SCENE = """
[scene]
dim = 2
[domain]
lo = [0.0, 0.0]
hi = [1.0, 1.0]
[particles]
spacing = 0.05
[motion]
period = 1.0
[time]
t_end = 1.0
[output]
frames = 2
"""


@pytest.mark.usd
def test_run_writes_outputs(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text(SCENE)
    assert main(["run", str(f), "--out", str(tmp_path / "o"), "--device", "cpu", "--dtype", "float64",
                 "--max-steps", "4", "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["steps"] == 4 and summary["dtype"] == "float64"
    assert (tmp_path / "o" / "run.h5").exists() and (tmp_path / "o" / "run.usd").exists()


def test_restart_from_cli(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text(SCENE + "usd = false\n")  # HDF5 only: the restart is the subject
    out = tmp_path / "o"
    main(["run", str(f), "--out", str(out), "--max-steps", "3", "--quiet"])
    capsys.readouterr()
    assert main(["run", "--restart", str(out / "run.h5"), "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert abs(summary["t"] - 1.0) < 1e-9 and summary["steps"] > 3


def test_bad_scene_is_a_message_not_a_traceback(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text(SCENE.replace("spacing", "spaceing"))
    assert main(["validate", str(f)]) == 2
    err = capsys.readouterr().err
    assert "InvalidSceneError" in err and "particles.spaceing" in err and "did you mean 'spacing'" in err
    assert main(["run", str(f), "--device", "cuda:7"]) == 2


def test_info_and_scenes(capsys):
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert "warp 1.19" in out and "device cpu" in out
    assert main(["scenes"]) == 0
    assert "[default]" in next(line for line in capsys.readouterr().out.splitlines() if line.startswith("vortex2d "))


def test_console_script_entry_point():
    r = subprocess.run([sys.executable, "-m", "pntwrks_warp.cli", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and "pntwrks_warp" in r.stdout


def _one_line_error(capsys, argv):
    code = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    err = [e for e in err if "CUDA driver" not in e]  # Warp's native banner on machines without CUDA
    assert code == 2 and len(err) == 1 and err[0].startswith("pntwrks: error: "), (code, err)
    return err[0]


def test_max_steps_must_be_at_least_one(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text(SCENE)
    for bad in ("0", "-1", "two"):
        line = _one_line_error(capsys, ["run", str(f), "--out", str(tmp_path / "o"), "--max-steps", bad])
        assert "--max-steps" in line
    assert not (tmp_path / "o").exists()


def test_max_steps_applies_to_the_continued_run(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text(SCENE + "usd = false\n")  # HDF5 only: the restart is the subject
    out = tmp_path / "o"
    assert main(["run", str(f), "--out", str(out), "--max-steps", "3", "--quiet", "--device", "cpu"]) == 0
    capsys.readouterr()
    # counted from the run's start, as time.max_steps: 5 steps in all, not the whole remaining run
    assert main(["run", "--restart", str(out / "run.h5"), "--max-steps", "5", "--quiet", "--device", "cpu"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["steps"] == 5 and summary["t"] < 1.0 and summary["truncated"]


HEAT = """
[scene]
model = "heat"
dtype = "float64"
[particles]
spacing = 0.05
boundary = true
[neighbors]
support = 3.1
[physics]
diffusivity = 0.1
[initial]
u = "sin(pi*x)*sin(pi*y)"
[[boundary]]
tags = ["boundary"]
value = 0.0
[time]
t_end = 0.01
[output]
frames = 2
usd = false
"""

BAD = {  # what run rejected and validate passed before; each a mutation of HEAT
    "misspelt physics key": ("diffusivity = 0.1", "difusivity = 0.1", "unknown key 'physics.difusivity'"),
    "physics wrong type": ("diffusivity = 0.1", 'diffusivity = "fast"', "physics.diffusivity: expected a number"),
    "unknown boundary tag": ('tags = ["boundary"]', 'tags = ["top"]', "no boundary tag 'top'"),
    "unknown output field": ("frames = 2", 'frames = 2\nfields = ["velocity"]', "no field 'velocity'"),
    "initial of no field": ('u = "sin(pi*x)*sin(pi*y)"', "w = 1.0", "initial.w"),
    "float32 overflow": ('dtype = "float64"\n', 'dtype = "float32"\n', None),
    "a table heat ignores": ("[time]", '[motion]\nvelocity = "uniform"\nvalue = [1.0, 0.0]\n[time]', "[motion]: the heat"),
    "too few neighbours": ("support = 3.1", "support = 1.5", "neighbors.support >= "),
    "source NaN": ("diffusivity = 0.1", 'diffusivity = 0.1\nsource = "log(x - 2)"', "physics.source"),
    "dt too small": ("t_end = 0.01", "t_end = 0.01\ndt = 1e-15", "more than the limit 1e+09"),
    "graph on a steady model": ('model = "heat"', 'model = "poisson"', None),
}


def test_validate_refuses_what_run_refuses(tmp_path, capsys):
    """validate builds what run builds: the same one-line error, and validate writes nothing."""
    for name, (old, new, words) in BAD.items():
        text = HEAT.replace(old, new)
        if name == "graph on a steady model":
            text = text.replace("t_end = 0.01", 't_end = 0.01\ngraph = "on"').replace("diffusivity", "source")
            words = "time.graph = 'on'"
        if name == "float32 overflow":
            text = text.replace('u = "sin(pi*x)*sin(pi*y)"', "u = 1e300")
            words = "initial.u: values up to 1e+300 overflow float32"
        f = tmp_path / "bad.toml"
        f.write_text(text)
        out = tmp_path / "v"
        via_validate = _one_line_error(capsys, ["validate", str(f), "--device", "cpu"])
        assert not out.exists()
        via_run = _one_line_error(capsys, ["run", str(f), "--out", str(out), "--device", "cpu", "--quiet",
                                           "--max-steps", "2"])
        assert via_validate == via_run and words in via_run, (name, via_validate, via_run)
    f.write_text(HEAT)
    assert main(["validate", str(f), "--device", "cpu"]) == 0
    assert "valid (heat, 2D, float64" in capsys.readouterr().out


def test_every_error_path_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    import pntwrks_warp.scene as S

    (tmp_path / "latin1.toml").write_bytes(b'[scene]\nname = "caf\xe9"\n')
    (tmp_path / "folder").mkdir()
    (tmp_path / "huge.toml").write_text(f'[initial]\nu = "{"x + " * 5000}x"\n')
    for argv in (["validate", str(tmp_path / "latin1.toml")], ["run", str(tmp_path / "folder")],
                 ["validate", str(tmp_path / "missing.toml")], ["run", str(tmp_path / "huge.toml")],
                 ["run", "--restart", str(tmp_path / "missing.h5")], ["validate"], ["frobnicate"]):
        _one_line_error(capsys, argv)

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    (tmp_path / "locked.toml").write_text("")
    monkeypatch.setattr(S, "open", refuse, raising=False)
    assert "Permission denied" in _one_line_error(capsys, ["run", str(tmp_path / "locked.toml")])


@pytest.mark.usd  # the default outputs include USD
def test_an_empty_scene_file_runs_a_couple_of_steps(tmp_path, capsys):
    f = tmp_path / "empty.toml"
    f.write_text("")
    assert main(["validate", str(f), "--device", "cpu"]) == 0
    capsys.readouterr()
    assert main(["run", str(f), "--out", str(tmp_path / "o"), "--device", "cpu", "--max-steps", "2", "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["steps"] == 2 and summary["dim"] == 2
