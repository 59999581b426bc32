"""What a command-line user meets before any scene runs: ``python -m pntwrks_warp`` works like
``pntwrks``, and a machine without a GPU does not get Warp's CUDA-driver warning on every command."""

import subprocess
import sys


def test_python_dash_m_runs_the_command():
    r = subprocess.run([sys.executable, "-m", "pntwrks_warp", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.startswith("pntwrks_warp ")
    r = subprocess.run([sys.executable, "-m", "pntwrks_warp", "scenes"], capture_output=True, text=True)
    assert r.returncode == 0 and "vortex2d" in r.stdout


def test_no_cuda_driver_warning_on_start():
    code = "from pntwrks_warp.runtime import init; init(); import sys; print('other output', file=sys.stderr)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0
    assert "CUDA driver" not in r.stderr  # Warp prints it from native code where no driver is installed
    assert "other output" in r.stderr  # the rest of stderr passes through


def test_set_overrides_are_checked_like_the_file(tmp_path, capsys):
    from pntwrks_warp.cli import main
    from pntwrks_warp.scene import load_scene

    s = load_scene("heat", ["physics.diffusivity=0.2", "particles.spacing=0.05", "boundary[0].value=1",
                            "scene.name=my heat run", "output.fields=[\"u\"]"])
    assert s.physics["diffusivity"] == 0.2 and s.particles.spacing == 0.05 and s.boundary[0].value == 1.0
    assert s.scene.name == "my heat run" and s.output.fields == ["u"]
    bad = {"physics.diffusivty=0.2": "unknown key 'physics.diffusivty' (did you mean 'diffusivity'?)",
           "time.t_end=0.5s": "time.t_end: expected a number, got str '0.5s'",
           "boundary[3].value=1": "1 [[boundary]] table(s), no boundary[3]",
           "particles.spacing": "expected KEY=VALUE"}
    for item, message in bad.items():
        assert main(["validate", "heat", "--set", item]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err, err
    assert main(["validate", "heat", "--set", "particles.spacing=0.05", "--device", "cpu"]) == 0
    assert "441 particles" in capsys.readouterr().out


def test_scene_names_scenes_and_pipes(capsys):
    from pntwrks_warp.cli import main

    assert main(["run", "heta"]) == 2
    assert "did you mean 'heat'?" in capsys.readouterr().err
    assert main(["scenes"]) == 0
    lines = capsys.readouterr().out.splitlines()
    heat = next(line for line in lines if line.startswith("heat "))
    assert "eigenmode" in heat and any("[default]" in line for line in lines)
    r = subprocess.run(f"{sys.executable} -m pntwrks_warp scenes | head -n 1", shell=True, capture_output=True,
                       text=True)
    assert r.stdout.count("\n") == 1 and "Traceback" not in r.stderr  # the reader left early: no BrokenPipeError


def test_ctrl_c_ends_with_one_line_and_the_restart_command(tmp_path):
    import signal
    import time

    scene = tmp_path / "s.toml"
    scene.write_text('[scene]\nmodel = "tracers"\ndevice = "cpu"\n[particles]\nspacing = 0.01\n'
                     '[time]\nt_end = 4.0\n[output]\nframes = 400\nusd = false\n')
    out = tmp_path / "o"
    p = subprocess.Popen([sys.executable, "-m", "pntwrks_warp", "run", str(scene), "--out", str(out), "--quiet"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    from pntwrks_warp.errors import OutputError
    from pntwrks_warp.writers import list_frames

    def frames():
        try:
            return len(list_frames(out / "run.h5"))
        except OutputError:  # not there yet
            return 0

    deadline = time.time() + 240
    while time.time() < deadline and frames() < 2 and p.poll() is None:
        time.sleep(0.1)  # two frames written: the run is stepping
    assert p.poll() is None, "the run ended before it could be interrupted"
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("pntwrks: interrupted at step") and f"pntwrks run --restart {out / 'run.h5'}" in last
    assert frames() >= 2  # the frames written are kept


def test_validate_refuses_a_field_written_twice(capsys):
    from pntwrks_warp.cli import main

    assert main(["validate", "heat", "--set", 'output.fields=["u", "u"]']) == 2  # run refused it at the writer
    assert "output.fields names 'u' more than once" in capsys.readouterr().err
