"""``pntwrks plot OUT``: diagnostics.jsonl and summary.json drawn as PNGs (matplotlib)."""

import json

import pytest

from pntwrks_warp.cli import main
from pntwrks_warp.errors import OutputError
from pntwrks_warp.plot import panel_series, plot_run, read_diagnostics


def write_run(out, last_line='{"t": 0.3, "st'):
    out.mkdir()
    rows = [{"t": 0.1 * k, "step": 10 * k, "dt": None if k == 0 else 0.01, "mass_u": 1.0 - 0.1 * k,
             "min_u": 0.0, "max_u": 1.0 / (1 + k), "max_change_u": 0.0 if k == 0 else 0.1 / k} for k in range(3)]
    (out / "diagnostics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows) + last_line)
    (out / "summary.json").write_text(json.dumps({"scene": "s", "steps": 20, "final": {"max_u": 0.33}}))
    return rows


def test_plot_writes_pngs_of_the_diagnostics_and_the_summary(tmp_path, capsys):
    rows = write_run(tmp_path / "o")
    assert read_diagnostics(tmp_path / "o" / "diagnostics.jsonl") == rows  # the unfinished last line is left out
    files = plot_run(tmp_path / "o")
    assert [f.name for f in files] == ["diagnostics.png", "summary.png"]
    for f in files:
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 5000
    assert main(["plot", str(tmp_path / "o")]) == 0
    assert "diagnostics.png" in capsys.readouterr().out


def test_each_diagnostic_lands_in_one_panel():
    panels = panel_series(["dt", "energy", "mass_u", "max_change_u", "max_u", "min_u", "step", "t"])
    assert [(t, k) for t, k, _ in panels] == [
        ("conserved sums (sum V u)", ["mass_u"]), ("field range", ["max_u", "min_u"]), ("energy", ["energy"]),
        ("largest change in a step", ["max_change_u"]), ("time step [s]", ["dt"])]


def test_bad_folders_and_records_are_named(tmp_path, capsys):
    with pytest.raises(OutputError, match="no diagnostics.jsonl"):
        plot_run(tmp_path)
    write_run(tmp_path / "o", last_line="")
    p = tmp_path / "o" / "diagnostics.jsonl"
    p.write_text("garbage\n" + p.read_text())
    with pytest.raises(OutputError, match=r"diagnostics.jsonl:1: not a JSON record"):
        plot_run(tmp_path / "o")
    assert main(["plot", str(tmp_path / "missing")]) == 2
    assert capsys.readouterr().err.startswith("pntwrks: error: OutputError:")
