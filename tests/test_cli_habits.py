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
