"""The README and docs stay true: docs/scenes.md names every scene key in tables generated from the
schema, the README's Python example runs, its headline figures come from the results files, and CI
runs its test command."""

import dataclasses
from pathlib import Path

from pntwrks_warp import docs as D

ROOT = Path(__file__).resolve().parents[1]


def test_every_scene_key_documented():
    text = (ROOT / "docs" / "scenes.md").read_text()
    for _, cls in D.SECTIONS:
        for f in dataclasses.fields(cls):
            if f.init:
                assert f"`{f.name}`" in text, f"README does not document {cls.__name__}.{f.name}"


def test_scene_key_tables_are_current():
    text = (ROOT / "docs" / "scenes.md").read_text()
    assert D.update_page(text) == text, "run: python3 -m pntwrks_warp.docs --write docs/scenes.md"


def test_ci_runs_the_readme_test_command():
    cmd = 'python3 -m pip install -q -e ".[test]" && python3 -m pytest -q'
    assert cmd in (ROOT / "README.md").read_text()
    assert cmd in (ROOT / ".ci" / "run").read_text()


def test_readme_python_example_runs():
    text = (ROOT / "README.md").read_text()
    block = text.split("## Using it from Python", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    namespace = {}
    exec(compile(block, "README.md", "exec"), namespace)
    assert namespace["offsets"][-1] == namespace["indices"].size > 0
    assert abs(namespace["lap"] - 2.0).max() < 1e-2  # the Laplacian of x^2, float32


def test_headline_figures_come_from_the_results_files():
    import importlib.util

    spec = importlib.util.spec_from_file_location("summarize", ROOT / "benchmarks" / "summarize.py")
    summarize = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(summarize)
    text = (ROOT / "README.md").read_text()
    block = text.split(summarize.HEAD_START, 1)[1].split(summarize.HEAD_END, 1)[0].strip()
    assert block == summarize.headline().strip(), "run: python3 benchmarks/summarize.py --write"
    page = (ROOT / "docs" / "benchmarks.md").read_text()
    tables = page.split(summarize.START, 1)[1].split(summarize.END, 1)[0].strip()
    assert tables == summarize.render().strip(), "run: python3 benchmarks/summarize.py --write"


def test_readme_links_resolve():
    import re

    text = (ROOT / "README.md").read_text()
    for target in re.findall(r"\]\(((?:docs|benchmarks)/[^)#]+)", text):
        assert (ROOT / target).exists(), target
