"""Packaging: kernels/ ships as pntwrks_warp.kernels, never as a top-level ``kernels`` module."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_is_listed_in_pyproject():
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "pntwrks_warp").rglob("__init__.py")}
    assert found | {"pntwrks_warp.kernels"} == listed


def test_kernels_subpackage_resolves_to_repo_kernels():
    import pntwrks_warp.kernels as k

    assert Path(k.__file__).resolve().parent == ROOT / "kernels"


@pytest.mark.slow
def test_regular_install_ships_kernels(tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True)
    py = venv / "bin" / "python"
    # Offline: no index, no isolated build environment (which would download setuptools and wheel);
    # the build uses the setuptools and wheel installed here (the `test` extra lists them). It
    # builds in the tree it is given: a copy, so the checkout gets no build/ or egg-info.
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, symlinks=True, ignore=shutil.ignore_patterns(
        ".git", "build", "dist", "*.egg-info", "__pycache__", ".hypothesis", ".pytest_cache", "out", "runs"))
    r = subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index", "--no-build-isolation",
                        str(src)], capture_output=True, text=True)
    assert r.returncode == 0, f"offline install failed (setuptools and wheel installed?):\n{r.stdout}{r.stderr}"
    code = ("import pntwrks_warp.kernels.neighbors as k, importlib.util as u; print(k.__file__); "
            "print(u.find_spec('kernels') is None); import pntwrks_warp.simulation, pntwrks_warp.operators, "
            "pntwrks_warp.cli; from pntwrks_warp.scene import load_scene; load_scene()")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # the installed copy, not a checkout
    out = subprocess.run([str(py), "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True,
                         env=env).stdout
    path, no_top_level = out.split()
    assert "site-packages" in path and no_top_level == "True"
