"""Poisson and Laplace problems on points: lap u - shift u = f with Dirichlet / Neumann / Robin
rows, solved once (a steady model: the first step solves, later steps keep the answer).

The operator's float64 Laplacian weights and the boundary rows are assembled into a
``warp.sparse`` matrix (:func:`pntwrks_warp.linear.assemble`) and solved with a
``warp.optim.linear`` Krylov method (BiCGSTAB + Jacobi by default: meshfree Laplacians are not
symmetric) with the true residual checked, or with the seed's explicit pseudo-time relaxation
(``solver = "relaxation"``) for comparison. A problem with no Dirichlet or Robin row (pure
Neumann) determines u only up to a constant and is refused.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass
from typing import Optional, Union

import numpy as np

from .. import linear
from ..config import spec
from ..errors import InvalidSceneError
from ..expressions import Expression
from .field import FieldModel

__all__ = ["ModelPoisson"]


@dataclass
class PoissonParams:
    source: Union[float, str] = spec(0.0, doc="f of lap u - shift u = f: number or expression (0: Laplace)")
    shift: float = spec(0.0, min=0.0, doc="c >= 0 of the Helmholtz-type term - c u")
    solver: str = spec("bicgstab", choices=("bicgstab", "gmres", "cg", "cr", "relaxation"), doc="linear solver")
    preconditioner: str = spec("diag", choices=("diag", "amg", "none"),
                               doc="Krylov preconditioner: Jacobi, smoothed-aggregation multigrid (far fewer "
                                   "iterations from ~1e5 points up, set-up time extra) or none")
    tol: float = spec(1e-10, gt=0.0, doc="relative tolerance on the true residual ||b - Au|| / ||b||")
    maxiter: Optional[int] = spec(None, min=1, doc="iteration limit (default: the system size; relaxation 200000)")
    exact: Optional[str] = spec(None, doc="exact solution (expression), if known: the summary reports the error")


class _SolveProgress:
    """Progress of a long solve on stderr: a line after ``FIRST`` seconds, then every ``EVERY``
    seconds (iteration and relative residual), so a slow solve shows that it moves."""

    FIRST, EVERY = 5.0, 10.0

    def __init__(self, method: str, n: int, stream=None):
        self.method, self.n = method, n
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()
        self.next = self.FIRST

    def __call__(self, iteration: int, residual: float) -> None:
        elapsed = time.perf_counter() - self.t0
        if elapsed >= self.next:
            self.next = elapsed + self.EVERY
            self.stream.write(f"poisson: {self.method} on {self.n} unknowns: iteration {iteration}, relative residual "
                              f"{residual:.3e}, {elapsed:.0f} s\n")
            self.stream.flush()


class ModelPoisson(FieldModel):
    """``lap u - shift u = f`` on the points, boundary rows from ``[[boundary]]``."""

    name = "poisson"
    fields = ("u",)
    needs = ("laplacian",)
    Params = PoissonParams
    derived = ("error",)
    assembles = True
    #: refuse a system without a Dirichlet/Robin row; a decomposed rank's slab may hold none, so
    #: the decomposition checks it over all ranks instead
    check_fixed = True

    def check_params(self):
        if self.params.exact is not None:
            Expression(self.params.exact, "physics.exact")

    def __init__(self, scene, particles):
        super().__init__(scene, particles)
        if self.check_fixed and not self.fixed():
            raise InvalidSceneError("poisson: no Dirichlet or Robin condition (a != 0) and shift = 0: u is fixed only "
                                    "up to a constant; add a Dirichlet condition on some boundary points")
        self._check_boundary_covered()
        self.info = None

    def fixed(self) -> bool:
        """Whether u is fixed, not only up to a constant: some Dirichlet/Robin row, or shift != 0."""
        return any(g["a"].numpy().any() for g in self.bcs.groups) or self.params.shift != 0

    def _check_boundary_covered(self):
        """Refuse boundary points (any tag but interior) without a [[boundary]] condition: their
        rows would be the PDE on a one-sided stencil, which leaves the problem without a boundary
        condition there (a 3D scene whose z faces had none made BiCGSTAB stall at a relative
        residual of 0.3 and run past 600 s at 64k points)."""
        p = self.particles
        tags = p.tags.numpy()
        free = tags != p.tag_names.get("interior", 0)
        free[self.bcs.rows("u")] = False
        if free.any():
            names = {v: k for k, v in p.tag_names.items()}
            left = ", ".join(f"{names.get(int(t), t)} ({int((tags[free] == t).sum())})" for t in np.unique(tags[free]))
            raise InvalidSceneError(f"poisson: {int(free.sum())} boundary points have no [[boundary]] condition (tags "
                                    f"and counts: {left}): a steady problem needs one on every boundary point; add "
                                    "them to a [[boundary]] table (e.g. type = 'neumann', value = 0 for a symmetry "
                                    "face)")

    def graph_blockers(self):
        return ["a steady solve (one linear solve on the host side, not time steps)"]

    def rhs(self, t, u, du):  # steady: nothing is integrated
        du["u"].zero_()

    def rates(self):
        return {}

    def _system(self):
        rows = [g["rows"].numpy() for g in self.bcs.groups]
        bc_rows = np.concatenate(rows) if rows else np.zeros(0, np.int32)
        cat = (lambda key: np.concatenate([g[key].numpy().astype(np.float64) for g in self.bcs.groups])
               if rows else np.zeros(0))
        f = self.expression_field(self.params.source, "physics.source")
        b = linear.rhs(f, bc_rows, cat("g"), device=self.particles.device)
        kw = dict(bc_rows=bc_rows, bc_a=cat("a"), bc_b=cat("b"), laplacian=1.0, diagonal=-self.params.shift)
        return kw, b

    def solve(self):
        """Assemble and solve; returns the :class:`~pntwrks_warp.linear.SolveInfo`."""
        kw, b = self._system()
        p = self.params
        x0 = self.state["u"].numpy().astype(np.float64)
        if p.solver == "relaxation":
            x, info = linear.relax(self.op, b, x0, maxiter=p.maxiter or 200_000, tol=p.tol, **kw)
        else:
            A = linear.assemble(self.op, **kw)
            pre = None if p.preconditioner == "none" else p.preconditioner
            x, info = linear.solve(A, b, x0, method=p.solver, preconditioner=pre, tol=p.tol, maxiter=p.maxiter,
                                   progress=_SolveProgress(p.solver, self.n))
        self.state["u"].assign(x.numpy().astype(np.float64))
        self.info = info
        return info

    def step(self, dt):
        if self.info is None:
            self.solve()
        self.integrator.t += dt
        self.steps += 1
        self.dt_used = dt

    def restart_state(self):
        arrays, attrs = super().restart_state()
        attrs["solve_info"] = None if self.info is None else dataclasses.asdict(self.info)
        return arrays, attrs

    def load_restart(self, arrays, attrs):
        super().load_restart(arrays, attrs)
        info = attrs.get("solve_info")
        self.info = None if info is None else linear.SolveInfo(**info)  # solved: not solved again

    def derived_field(self, name):
        if self.params.exact is None:
            return np.zeros(self.n)
        x = self.particles.x.numpy().astype(np.float64)
        exact = Expression(self.params.exact, "physics.exact")(x, self.t)
        return self.state["u"].numpy().astype(np.float64) - exact

    def summary(self):
        out = super().summary()
        if self.info is not None:
            i = self.info
            out["solve"] = {"method": i.method, "iterations": i.iterations, "residual": i.residual,
                            "time_s": i.time_s}
        if self.params.exact is not None:
            e = self.derived_field("error")
            out["error_max"] = float(np.abs(e).max())
            out["error_rms"] = float(np.sqrt(np.mean(e * e)))
        return out
