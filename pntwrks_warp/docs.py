"""Scene-key tables for docs/scenes.md, generated from the schema so they cannot drift.

``python3 -m pntwrks_warp.docs --write docs/scenes.md`` rewrites the text between
``<!-- keys:start -->`` / ``<!-- keys:end -->`` (scene sections) and ``<!-- physics:start -->`` /
``<!-- physics:end -->`` (each model's ``[physics]`` keys); a test checks the page is current.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from pathlib import Path

from . import scene as S

__all__ = ["keys_table", "physics_table", "update_page"]

SECTIONS = [("scene", S.SceneInfo), ("domain", S.DomainSpec), ("particles", S.ParticlesSpec), ("[[phases]]", S.PhaseRegion),
            ("neighbors", S.NeighborsSpec), ("motion", S.MotionSpec), ("operator", S.OperatorSpec),
            ("[[boundary]]", S.BoundarySpec), ("time", S.TimeSpec), ("output", S.OutputSpec)]


def _type(tp) -> str:
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    if typing.get_origin(tp) is typing.Union:
        return " or ".join(_type(a) for a in args)
    if typing.get_origin(tp) is list:
        return f"list of {_type(args[0])}"
    return getattr(tp, "__name__", str(tp))


def _default(f) -> str:
    if f.default is not dataclasses.MISSING:
        v = f.default
    elif f.default_factory is not dataclasses.MISSING:
        v = f.default_factory()
    else:
        return "required"
    if v is None:
        return "—"
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, str):
        return f'"{v}"'
    return str(v).replace("'", '"')


def _rows(section: str, cls) -> list[str]:
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        doc = f.metadata.get("doc", "").replace("|", "/")
        if "choices" in f.metadata:
            doc += ": " + " / ".join(map(str, f.metadata["choices"]))
        out.append(f"| {section} | `{f.name}` | {_type(hints[f.name])} | {_default(f)} | {doc} |")
    return out


def keys_table() -> str:
    rows = ["| section | key | type | default | meaning |", "|---|---|---|---|---|"]
    for section, cls in SECTIONS:
        rows += _rows(section, cls)
    rows.append("| physics | (per model) | table | — | the model's parameters: see the table below |")
    rows.append("| initial | *field* | float or str | model default | initial value of a state field: number or "
                "expression of x, y, z, r, t (rand(), randn() allowed) |")
    return "\n".join(rows)


def physics_table() -> str:
    from .models import MODELS

    rows = ["| model | state fields | key | type | default | meaning |", "|---|---|---|---|---|---|"]
    for name in MODELS:
        try:
            cls = MODELS[name]
        except ModuleNotFoundError:  # a model still being written; tests/test_models_registry.py fails on it
            continue
        params = getattr(cls, "Params", None)
        if params is None:
            continue
        fields = ", ".join(getattr(cls, "fields", ()) or ())
        for r in _rows(name, params):
            cells = r.split(" | ")
            rows.append(" | ".join([cells[0], fields or "—", *cells[1:]]))
    return "\n".join(rows)


def _replace(text: str, tag: str, body: str) -> str:
    start, end = f"<!-- {tag}:start -->", f"<!-- {tag}:end -->"
    if start not in text or end not in text:
        raise SystemExit(f"the page has no {start} ... {end} markers")
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{start}\n{body}\n{end}{tail}"


def update_page(text: str) -> str:
    return _replace(_replace(text, "keys", keys_table()), "physics", physics_table())


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", type=Path, help="page to update in place (docs/scenes.md)")
    args = ap.parse_args(argv)
    if args.write:
        args.write.write_text(update_page(args.write.read_text()))
    else:
        print(keys_table())
        print()
        print(physics_table())


if __name__ == "__main__":
    main()
