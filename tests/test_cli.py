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
    assert "vortex2d (default)" in capsys.readouterr().out


def test_console_script_entry_point():
    r = subprocess.run([sys.executable, "-m", "pntwrks_warp.cli", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and "pntwrks_warp" in r.stdout
