"""Boundary conditions on tagged boundary points: Dirichlet, Neumann, Robin (periodic axes need
none: the neighbour lists and stencils wrap).

Each condition ``a u + b du/dn = g`` is imposed on the values of its points after every step
(and every Runge-Kutta start-up stage): Dirichlet sets u = g; Neumann and Robin solve the row
for u_i with du/dn taken from the operator's gradient weights and the point's unit outward
normal. Boundary points whose stencils contain other boundary points (edges, corners) couple,
so the rows are swept ``sweeps`` times (Jacobi).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from .errors import InvalidInputError, InvalidSceneError
from .expressions import DeviceExpression, Expression
from .kernels import fields as KF
from .kernels import stencil as KS
from .runtime import launch

__all__ = ["BoundaryCondition", "BoundarySet"]

_AB = {"dirichlet": (1.0, 0.0), "neumann": (0.0, 1.0)}


@dataclass
class BoundaryCondition:
    """``a u + b du/dn = value`` on the points tagged ``tags`` (``"boundary"`` = every boundary
    tag), for state field ``field``. ``kind`` 'dirichlet' and 'neumann' fix a and b."""

    kind: str
    tags: tuple
    value: object = 0.0
    field: str | None = None
    a: float = 1.0
    b: float = 0.0

    def coefficients(self):
        return _AB.get(self.kind, (self.a, self.b))


class BoundarySet:
    """The conditions of one model, bound to its particles, operator and state fields.

    Args:
        conditions: :class:`BoundaryCondition` list.
        operator: the model's operator (its gradient weights give du/dn).
        fields: names of the state fields, in state order.
        sweeps: Jacobi sweeps per application.
    """

    def __init__(self, conditions, operator, fields, *, sweeps: int = 20, seed: int = 0, center=None):
        self.op = operator
        self.domain_center = center
        self.particles = p = operator.particles
        self.fields = tuple(fields)
        self.sweeps = int(sweeps)
        self.groups = []  # one per (field, coefficients, value)
        claimed = {}
        tags_int = p.tags.numpy()
        self.rng = rng = np.random.default_rng(seed)  # drawn from at every evaluation of rand(): restart state
        for k, bc in enumerate(conditions):
            where = f"boundary[{k}]"
            field = bc.field or self.fields[0]
            if field not in self.fields:
                raise InvalidSceneError(f"{where}.field: {field!r} is not a field of this model ({', '.join(self.fields)})")
            rows = self._rows(bc.tags, tags_int, where)
            for r in rows[np.isin(rows, claimed.get(field, []))][:1]:
                raise InvalidSceneError(f"{where}: point {p.perm[r]} already has a condition on {field!r}; "
                                        "each boundary point takes one condition per field")
            claimed[field] = np.concatenate([claimed.get(field, np.zeros(0, int)), rows])
            a, b = bc.coefficients()
            if a == 0 and b == 0:
                raise InvalidSceneError(f"{where}: a = b = 0 is no condition")
            expr = Expression(bc.value, f"{where}.value", normals=True)
            self.groups.append(self._group(field, rows, a, b, expr, where, rng))
        self._merged = [self._merge(f) for f in dict.fromkeys(g["field"] for g in self.groups)]

    def _merge(self, field) -> dict:
        """All rows of ``field``'s conditions in one set of arrays, so a sweep is one launch per
        field rather than per condition; each condition's values ``g`` become a view into it."""
        p = self.particles
        gs = [g for g in self.groups if g["field"] == field]
        cat = lambda key: np.concatenate([g[key].numpy() for g in gs])  # noqa: E731
        n = sum(g["n"] for g in gs)
        m = dict(field=field, n=n, neumann=any(g["neumann"] for g in gs),
                 rows=wp.array(cat("rows"), dtype=int, device=p.device),
                 new=wp.empty(n, dtype=p.dtype, device=p.device),
                 **{k: wp.array(cat(k), dtype=p.dtype, device=p.device) for k in ("a", "b", "g")})
        off = 0
        for g in gs:
            g["g"] = m["g"][off:off + g["n"]]
            off += g["n"]
        return m

    def _rows(self, tags, tags_int, where) -> np.ndarray:
        p = self.particles
        names = p.tag_names
        codes = set()
        for t in tags:
            if t == "boundary":
                codes |= {c for n, c in names.items() if n != "interior"}
            elif t not in names or t == "interior":
                valid = sorted(n for n in names if n != "interior")
                raise InvalidSceneError(f"{where}.tags: no boundary tag {t!r}; this particle set has "
                                        f"{', '.join(valid) or 'no boundary points'} (and 'boundary' for all)")
            else:
                codes.add(names[t])
        rows = np.flatnonzero(np.isin(tags_int, list(codes)))
        if rows.size == 0:
            raise InvalidSceneError(f"{where}.tags {list(tags)}: no points carry these tags")
        return rows

    def _group(self, field, rows, a, b, expr, where, rng) -> dict:
        p, op = self.particles, self.op
        dev, s = p.device, p.dtype
        g = dict(field=field, rows=wp.array(rows.astype(np.int32), dtype=int, device=dev), n=len(rows), expr=expr,
                 a=wp.full(len(rows), s(a), dtype=s, device=dev), b=wp.full(len(rows), s(b), dtype=s, device=dev),
                 neumann=b != 0)
        g["points"] = p.x.numpy()[rows].astype(np.float64)
        g["normals"] = p.normals.numpy()[rows].astype(np.float64) if p.normals is not None else np.zeros((len(rows), 3))
        d = self.domain_center
        g["eval"] = lambda t: expr(g["points"], t, rng=rng, normals=g["normals"], center=d)
        g["g"] = wp.array(g["eval"](0.0), dtype=s, device=dev)  # (also checks the expression)
        g["dx"] = None  # values of t evaluated on the device (no upload per stage; replayable as a graph)
        if expr.uses_time and expr.program() is not None:
            v3 = p.x.dtype
            g["dx"] = DeviceExpression(expr, wp.array(g["points"], dtype=v3, device=dev),
                                       wp.array(g["normals"], dtype=v3, device=dev), center=d)
        if b != 0:
            if p.normals is None:
                raise InvalidSceneError(f"{where}: a Neumann/Robin condition needs boundary normals "
                                        "(particles.boundary = true)")
            if KS.GRAD_X not in op.columns:
                raise InvalidInputError(f"{where}: the operator was built without 'gradient'; du/dn needs it")
            ssum = wp.empty(len(rows), dtype=s, device=dev)
            offsets, slices, _, W = op.rows()
            launch(KF.normal_weight_sums, len(rows), [g["rows"], offsets, slices, W, *self._gcols(), p.dim,
                                                      p.normals, ssum], dev)
            den = a - b * ssum.numpy().astype(np.float64)
            scale = np.abs(b * ssum.numpy()).max() + abs(a)
            bad = np.flatnonzero(np.abs(den) <= 1e-8 * scale)
            if bad.size:
                raise InvalidSceneError(f"{where}: {bad.size} points have a degenerate normal-derivative stencil "
                                        f"(a - b sum(n.grad w) = 0), e.g. point {p.perm[rows[bad[0]]]}")
        return g

    def _gcols(self):
        c = self.op.columns  # unused (0) when no condition here reads du/dn
        return c.get(KS.GRAD_X, 0), c.get(KS.GRAD_Y, 0), c.get(KS.GRAD_Z, 0)

    def apply(self, t: float, views: dict) -> None:
        """Impose every condition at time ``t`` on the state ``views`` (field name -> array)."""
        if not self.groups:
            return
        p, op = self.particles, self.op
        for g in self.groups:
            if g["dx"] is not None:
                g["dx"](t, g["g"])
            elif g["expr"].uses_time:
                g["g"].assign(g["eval"](t))
        for sweep in range(self.sweeps if any(m["neumann"] for m in self._merged) else 1):
            for m in self._merged:
                if sweep and not m["neumann"]:  # Dirichlet-only fields: the first sweep sets them
                    continue
                launch(KF.robin_values, m["n"], [m["rows"], m["a"], m["b"], m["g"], *op.rows(), *self._gcols(), p.dim,
                                                 p.normals if p.normals is not None else p.x, views[m["field"]],
                                                 m["new"]], p.device)
            for m in self._merged:
                if sweep and not m["neumann"]:
                    continue
                launch(KF.scatter_rows, m["n"], [m["rows"], m["new"], views[m["field"]]], p.device)

    def zero_rows(self, views: dict) -> None:
        """Set the boundary rows of ``views`` (time derivatives) to zero: those values are set by
        :meth:`apply`, not integrated."""
        for m in self._merged:
            launch(KF.zero_rows, m["n"], [m["rows"], views[m["field"]]], self.particles.device)

    def merged(self, field: str) -> dict | None:
        """Every condition on ``field`` in one set of device arrays: ``rows`` (internal indices),
        ``a``, ``b`` and ``g`` (the values at the time of the last :meth:`apply`), or None where
        ``field`` has none (a model assembling these rows into a matrix reads them)."""
        return next((m for m in self._merged if m["field"] == field), None)

    def rows(self, field: str) -> np.ndarray:
        """Internal indices of the points with a condition on ``field``."""
        out = [g["rows"].numpy() for g in self.groups if g["field"] == field]
        return np.concatenate(out) if out else np.zeros(0, dtype=np.int32)
