"""The README stays true: its scene table names every scene key, and CI runs its test command."""

import dataclasses
from pathlib import Path

from pntwrks_warp import docs as D

ROOT = Path(__file__).resolve().parents[1]


def test_every_scene_key_documented():
    text = (ROOT / "README.md").read_text()
    for _, cls in D.SECTIONS:
        for f in dataclasses.fields(cls):
            if f.init:
                assert f"`{f.name}`" in text, f"README does not document {cls.__name__}.{f.name}"


def test_readme_key_tables_are_current():
    text = (ROOT / "README.md").read_text()
    assert D.update_readme(text) == text, "run: python3 -m pntwrks_warp.docs --write README.md"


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
