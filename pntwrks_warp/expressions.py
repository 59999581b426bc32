"""Safe NumPy expressions of position and time for scene files (initial fields, boundary values,
sources): ``"sin(pi*x) * exp(-t)"``, ``"tanh((0.25 - r) / (sqrt(2) * 0.01))"``.

Names: ``x, y, z`` (coordinates), ``r`` (distance from ``center``, the domain centre unless
given), ``t`` (time), ``pi, e``, and in boundary values ``nx, ny, nz`` (the point's unit
outward normal, so a flux condition reads ``"nx * 2 * x + ny * 4 * y"``); functions: the NumPy ufuncs listed in :data:`FUNCTIONS` plus
``rand()`` (uniform in [0, 1)) and ``randn()`` (standard normal), one draw per point from the
scene's seeded generator. Anything else (attributes, subscripts, unknown names, keywords other
than in :data:`FUNCTIONS`' calls) is refused before evaluation.
"""

from __future__ import annotations

import ast
import math

import numpy as np

from .errors import InvalidSceneError

__all__ = ["Expression", "FUNCTIONS"]

FUNCTIONS = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "exp": np.exp, "log": np.log, "sqrt": np.sqrt,
    "tanh": np.tanh, "sinh": np.sinh, "cosh": np.cosh, "arctan": np.arctan, "arctan2": np.arctan2,
    "abs": np.abs, "minimum": np.minimum, "maximum": np.maximum, "where": np.where, "sign": np.sign,
    "floor": np.floor, "heaviside": lambda a: np.heaviside(a, 0.5), "erf": np.vectorize(math.erf),
}
_NAMES = ("x", "y", "z", "r", "t", "pi", "e")
_NORMALS = ("nx", "ny", "nz")
_RANDOM = ("rand", "randn")
_NODES = (ast.Expression, ast.BinOp, ast.UnaryOp, ast.Compare, ast.BoolOp, ast.IfExp, ast.Call, ast.Name,
          ast.Load, ast.Constant, ast.operator, ast.unaryop, ast.cmpop, ast.boolop)


class Expression:
    """A number or an expression string, checked at construction, evaluated on points.

    Args:
        source: a number or an expression string.
        where: the scene key, named in errors.
    """

    def __init__(self, source, where: str = "expression", *, normals: bool = False):
        self.where = where
        names_ok = _NAMES + (_NORMALS if normals else ())
        self.source = source
        if isinstance(source, bool) or not isinstance(source, (int, float, str)):
            raise InvalidSceneError(f"{where}: expected a number or an expression string, got {source!r}")
        if not isinstance(source, str):
            self._code = None
            self.uses_time = self.uses_random = False
            return
        try:
            tree = ast.parse(source, mode="eval")
        except SyntaxError as e:
            raise InvalidSceneError(f"{where}: {source!r} is not a valid expression: {e.msg}") from None
        names = set()
        for node in ast.walk(tree):
            if not isinstance(node, _NODES):
                raise InvalidSceneError(f"{where}: {type(node).__name__} is not allowed in {source!r}")
            if isinstance(node, ast.Call):
                if not isinstance(node.func, ast.Name) or node.func.id not in (*FUNCTIONS, *_RANDOM) or node.keywords:
                    raise InvalidSceneError(f"{where}: only calls of {', '.join((*FUNCTIONS, *_RANDOM))} are allowed "
                                            f"in {source!r}")
            elif isinstance(node, ast.Name) and node.id not in (*FUNCTIONS, *_RANDOM):
                if node.id not in names_ok:
                    raise InvalidSceneError(f"{where}: unknown name {node.id!r} in {source!r}; names: {', '.join(names_ok)}")
                names.add(node.id)
        self.uses_time = "t" in names
        self.uses_random = any(isinstance(n, ast.Name) and n.id in _RANDOM for n in ast.walk(tree))
        self._code = compile(tree, where, "eval")

    @property
    def constant(self) -> bool:
        """True when the value depends on neither position, time nor random draws."""
        return self._code is None

    def __call__(self, points: np.ndarray, t: float = 0.0, *, center=None, rng=None, normals=None) -> np.ndarray:
        """Values at ``points`` ``(N, 3)`` (z = 0 in 2D) at time ``t``, float64 ``(N,)``
        (``normals`` ``(N, 3)`` for the names nx, ny, nz)."""
        n = len(points)
        if self._code is None:
            return np.full(n, float(self.source))
        pts = np.asarray(points, dtype=np.float64)
        c = np.zeros(3) if center is None else np.pad(np.asarray(center, float), (0, 3 - len(center)))
        rng = rng if rng is not None else np.random.default_rng(0)
        env = {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2], "r": np.linalg.norm(pts - c, axis=1),
               "t": float(t), "pi": math.pi, "e": math.e, **FUNCTIONS,
               "rand": lambda: rng.random(n), "randn": lambda: rng.standard_normal(n)}
        if normals is not None:
            nrm = np.asarray(normals, dtype=np.float64)
            env.update(nx=nrm[:, 0], ny=nrm[:, 1], nz=nrm[:, 2])
        try:
            with np.errstate(all="ignore"):
                v = eval(self._code, {"__builtins__": {}}, env)  # noqa: S307 - AST checked above
        except Exception as e:  # a wrong argument count, shapes that do not broadcast ...
            raise InvalidSceneError(f"{self.where}: evaluating {self.source!r} failed: {e}") from None
        v = np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)).copy()
        if not np.all(np.isfinite(v)):
            bad = int((~np.isfinite(v)).sum())
            raise InvalidSceneError(f"{self.where}: {self.source!r} is NaN or infinite at {bad} of {n} points")
        return v
