"""``pntwrks plot OUT``: a run's ``diagnostics.jsonl`` and ``summary.json`` as PNG figures.

``OUT/plots/diagnostics.png`` draws every diagnostic over simulated time, one panel per kind:
the conserved sums (``mass_*``), the field ranges (``min_*`` / ``max_*``), the energy, the largest
change of the last step (``max_change_*``, log scale) and the time step. ``OUT/plots/summary.png``
lists the summary's scalar entries. matplotlib is an optional extra (``pip install
"pntwrks_warp[plot]"``); nothing else in the library imports it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from .errors import InvalidInputError, OutputError

__all__ = ["plot_run", "read_diagnostics", "panel_series"]

_PANELS = (  # (title, key prefixes, log scale)
    ("conserved sums (sum V u)", ("mass_",), False),
    ("field range", ("min_", "max_"), False),
    ("energy", ("energy",), False),
    ("largest change in a step", ("max_change_",), True),
    ("time step [s]", ("dt",), True),
)


def read_diagnostics(path) -> list[dict]:
    """The records of a ``diagnostics.jsonl`` file (one JSON object per frame). A last line
    left unfinished by an interrupted run is skipped; any other bad line is an error."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise OutputError(f"cannot read {path}: {e}") from None
    rows = []
    for k, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            if k == len(lines) - 1:
                break  # the frame being written when the run stopped
            raise OutputError(f"{path}:{k + 1}: not a JSON record") from None
        if not isinstance(row, dict):
            raise OutputError(f"{path}:{k + 1}: not a JSON object")
        rows.append(row)
    return rows


def panel_series(keys) -> list[tuple[str, list[str], bool]]:
    """``(title, keys, log scale)`` of each panel that has data: a key goes to the panel of its
    longest matching prefix (``max_change_u`` is a change, not a maximum)."""
    claimed, found = set(), {}
    for title, prefixes, log in sorted(_PANELS, key=lambda p: -max(map(len, p[1]))):
        series = [k for k in keys if k not in claimed and any(k == p or k.startswith(p) for p in prefixes)]
        claimed.update(series)
        if series:
            found[title] = (title, series, log)
    return [found[title] for title, _, _ in _PANELS if title in found]


def _number(v):
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else math.nan


def plot_run(out_dir) -> list[Path]:
    """Write ``plots/diagnostics.png`` (and ``plots/summary.png`` where ``summary.json`` is
    there) for the run in ``out_dir``; returns the files written."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise InvalidInputError('pntwrks plot needs matplotlib: pip install "pntwrks_warp[plot]"') from None
    out_dir = Path(out_dir)
    diag = out_dir / "diagnostics.jsonl"
    if not diag.is_file():
        raise OutputError(f"{out_dir} holds no diagnostics.jsonl (is it a pntwrks run's output folder?)")
    rows = read_diagnostics(diag)
    if not rows:
        raise OutputError(f"{diag} holds no records yet")
    keys = sorted({k for r in rows for k in r})
    t = [_number(r.get("t")) for r in rows]
    panels = panel_series(keys)
    plots = out_dir / "plots"
    plots.mkdir(exist_ok=True)
    written = []
    fig, axes = plt.subplots(len(panels), 1, figsize=(7, 2.2 * len(panels)), sharex=True, squeeze=False)
    for ax, (title, series, log) in zip(axes[:, 0], panels):
        for k in series:
            y = [_number(r.get(k)) for r in rows]
            if log:
                y = [v if v > 0 else math.nan for v in y]  # dt of frame 0 and zero changes have no log
            ax.plot(t, y, marker=".", label=k)
        if log and any(_number(r.get(k)) > 0 for k in series for r in rows):
            ax.set_yscale("log")
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=7, loc="best")
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    written.append(_save(fig, plots / "diagnostics.png"))
    plt.close(fig)
    summary = out_dir / "summary.json"
    if summary.is_file():
        try:
            data = json.loads(summary.read_text())
        except (OSError, ValueError) as e:
            raise OutputError(f"cannot read {summary}: {e}") from None
        flat = [(k, v) for k, v in _flatten(data) if not isinstance(v, (list, dict))]
        fig = plt.figure(figsize=(8, 0.22 * (len(flat) + 1) + 0.2))
        ax = fig.add_axes((0.01, 0.01, 0.98, 0.98))
        ax.axis("off")
        table = ax.table(cellText=[[k, _fmt(v)] for k, v in flat], colLabels=[summary.name, "value"],
                         cellLoc="left", colWidths=[0.4, 0.6], bbox=(0, 0, 1, 1))
        table.auto_set_font_size(False)
        table.set_fontsize(8)
        written.append(_save(fig, plots / "summary.png"))
        plt.close(fig)
    return written


def _flatten(d, prefix=""):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _flatten(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    text = str(v)
    return text if len(text) <= 70 else text[:67] + "..."


def _save(fig, path: Path) -> Path:
    tmp = path.with_name(path.stem + ".tmp.png")  # an interrupted write leaves no half picture
    fig.savefig(tmp, dpi=110)
    tmp.replace(path)
    return path
