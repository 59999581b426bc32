"""Safe NumPy expressions of position and time for scene files (initial fields, boundary values,
sources): ``"sin(pi*x) * exp(-t)"``, ``"tanh((0.25 - r) / (sqrt(2) * 0.01))"``.

Names: ``x, y, z`` (coordinates), ``r`` (distance from ``center``, the domain centre unless
given), ``t`` (time), ``pi, e``, and in boundary values ``nx, ny, nz`` (the point's unit
outward normal, so a flux condition reads ``"nx * 2 * x + ny * 4 * y"``); functions: the NumPy ufuncs listed in :data:`FUNCTIONS` plus
``rand()`` (uniform in [0, 1)) and ``randn()`` (standard normal), one draw per point from the
scene's seeded generator. Anything else (attributes, subscripts, unknown names, keywords, a
call with the wrong number of arguments) is refused before evaluation, as is a source longer
than :data:`MAX_LENGTH` characters or nested deeper than :data:`MAX_DEPTH` (a sum of n terms
nests n deep). Evaluation cannot write into the caller's arrays: the names are read-only copies.
"""

from __future__ import annotations

import ast
import math

import numpy as np

from .errors import InvalidInputError, InvalidSceneError

__all__ = ["ARITY", "DeviceExpression", "Expression", "FUNCTIONS", "MAX_DEPTH", "MAX_LENGTH", "check_program",
           "compile_program"]

MAX_LENGTH = 10_000
"""Longest expression source, in characters."""
MAX_DEPTH = 200
"""Deepest nesting of an expression's syntax tree (Python's parser and compiler recurse; this
keeps both, and :func:`compile_program`, far from the interpreter's recursion limit)."""

FUNCTIONS = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "exp": np.exp, "log": np.log, "sqrt": np.sqrt,
    "tanh": np.tanh, "sinh": np.sinh, "cosh": np.cosh, "arctan": np.arctan, "arctan2": np.arctan2,
    "abs": np.abs, "minimum": np.minimum, "maximum": np.maximum, "where": np.where, "sign": np.sign,
    "floor": np.floor, "heaviside": lambda a: np.heaviside(a, 0.5), "erf": np.vectorize(math.erf),
}
ARITY = {**{f: 1 for f in FUNCTIONS}, "arctan2": 2, "minimum": 2, "maximum": 2, "where": 3, "rand": 0, "randn": 0}
"""Number of arguments of each function (a NumPy ufunc takes an extra one, ``out``: refused)."""
_NAMES = ("x", "y", "z", "r", "t", "pi", "e")
_NORMALS = ("nx", "ny", "nz")
_RANDOM = ("rand", "randn")
_NODES = (ast.Expression, ast.BinOp, ast.UnaryOp, ast.Compare, ast.BoolOp, ast.IfExp, ast.Call, ast.Name,
          ast.Load, ast.Constant, ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow, ast.Mod, ast.FloorDiv, ast.USub,
          ast.UAdd, ast.Not, ast.Lt, ast.LtE, ast.Gt, ast.GtE, ast.Eq, ast.NotEq, ast.boolop,
          ast.BitAnd, ast.BitOr, ast.Invert)
# &, | and ~ as the logical operations they are on NumPy's boolean arrays ("(x > 0) & (y < 1)");
# no shifts, xor, matrix or membership operators: on arrays they mean something else or nothing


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
        if len(source) > MAX_LENGTH:
            raise InvalidSceneError(f"{where}: an expression of {len(source)} characters; the limit is {MAX_LENGTH}")
        try:
            tree = ast.parse(source, mode="eval")
        except SyntaxError as e:
            raise InvalidSceneError(f"{where}: {_short(source)} is not a valid expression: {e.msg}") from None
        except (RecursionError, MemoryError):  # the parser's own limits, met before MAX_DEPTH could be checked
            raise InvalidSceneError(f"{where}: {_short(source)} is nested too deeply to parse (limit: depth "
                                    f"{MAX_DEPTH}; a sum of n terms nests n deep)") from None
        except ValueError as e:  # an integer literal beyond Python's digit limit, a NUL byte
            raise InvalidSceneError(f"{where}: {_short(source)} is not a valid expression: {e}") from None
        depth = _depth(tree)
        if depth > MAX_DEPTH:
            raise InvalidSceneError(f"{where}: {_short(source)} nests {depth} deep; the limit is {MAX_DEPTH} (a sum "
                                    "of n terms nests n deep)")
        names = set()
        for node in ast.walk(tree):
            if not isinstance(node, _NODES):
                raise InvalidSceneError(f"{where}: {type(node).__name__} is not allowed in {_short(source)}")
            if isinstance(node, ast.Call):
                if not isinstance(node.func, ast.Name) or node.func.id not in ARITY or node.keywords:
                    raise InvalidSceneError(f"{where}: only calls of {', '.join(ARITY)} are allowed "
                                            f"in {_short(source)}")
                want = ARITY[node.func.id]
                if len(node.args) != want:
                    raise InvalidSceneError(f"{where}: {node.func.id}() takes {want} argument{'s' * (want != 1)}, "
                                            f"got {len(node.args)} in {_short(source)}")
            elif isinstance(node, ast.Name) and node.id not in ARITY:
                if node.id not in names_ok:
                    raise InvalidSceneError(f"{where}: unknown name {node.id!r} in {_short(source)}; names: "
                                            f"{', '.join(names_ok)}")
                names.add(node.id)
            elif isinstance(node, ast.Constant):
                if not isinstance(node.value, (int, float)):  # str, None, 1j ...
                    raise InvalidSceneError(f"{where}: {node.value!r} is not a number in {_short(source)}")
                # floats, so that 10**10**10 overflows at once instead of building a huge integer
                node.value = float(node.value)
        self.uses_time = "t" in names
        self.uses_random = any(isinstance(n, ast.Name) and n.id in _RANDOM for n in ast.walk(tree))
        self._code = compile(tree, where, "eval")
        self._tree = tree

    def program(self):
        """The postfix program of :mod:`kernels.expr` (``ops``, ``consts``: NumPy arrays) that
        evaluates this expression on the device, or None where it cannot (random draws: the host
        generator's sequence is the reference; nesting deeper than its stack). Compiled once."""
        if "_program" not in self.__dict__:
            if self._code is None:
                self._program = compile_program(ast.Constant(float(self.source)), self.where)
            else:
                self._program = None if self.uses_random else compile_program(self._tree.body, self.where)
        return self._program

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
        env = self._env(points, t, center, rng, normals)
        try:
            with np.errstate(all="ignore"):
                v = eval(self._code, {"__builtins__": {}}, env)  # noqa: S307 - AST checked above
        except Exception as e:  # a wrong argument count, shapes that do not broadcast ...
            raise InvalidSceneError(f"{self.where}: evaluating {_short(self.source)} failed: {e}") from None
        v = np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)).copy()
        if not np.all(np.isfinite(v)):
            bad = int((~np.isfinite(v)).sum())
            raise InvalidSceneError(f"{self.where}: {_short(self.source)} is NaN or infinite at {bad} of {n} points")
        return v

    @staticmethod
    def _env(points, t, center, rng, normals) -> dict:
        """The names an expression sees: read-only float64 copies (never views of the caller's
        arrays), so no function can write into them."""
        pts = np.array(points, dtype=np.float64)  # a copy
        n = len(pts)
        c = np.zeros(3) if center is None else np.pad(np.asarray(center, float), (0, 3 - len(center)))
        r = np.linalg.norm(pts - c, axis=1)
        nrm = None if normals is None else np.array(normals, dtype=np.float64)
        for a in (pts, r, nrm):  # before the views are taken: views of a read-only array are read-only
            if a is not None:
                a.flags.writeable = False
        rng = rng if rng is not None else np.random.default_rng(0)
        env = {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2], "r": r,
               "t": float(t), "pi": math.pi, "e": math.e, **FUNCTIONS,
               "rand": lambda: rng.random(n), "randn": lambda: rng.standard_normal(n)}
        if nrm is not None:
            env.update(nx=nrm[:, 0], ny=nrm[:, 1], nz=nrm[:, 2])
        return env


def _short(source, n: int = 80) -> str:
    """``repr`` of an expression source, cut to about ``n`` characters for error messages."""
    text = repr(source)
    return text if len(text) <= n else f"{text[: n - 20]}...{text[-12:]} ({len(source)} characters)"


def _depth(tree) -> int:
    """Deepest nesting of ``tree`` (iterative: the tree may be deeper than Python's recursion limit)."""
    deepest, stack = 0, [(tree, 1)]
    while stack:
        node, d = stack.pop()
        deepest = max(deepest, d)
        stack.extend((c, d + 1) for c in ast.iter_child_nodes(node)
                     if not isinstance(c, (ast.expr_context, ast.operator, ast.unaryop, ast.cmpop, ast.boolop)))
    return deepest


def _ops():
    from .kernels import expr as K  # noqa: PLC0415 - Warp code, imported on first use

    return K


def check_program(ops) -> int:
    """Stack slots the postfix program ``ops`` needs; raises :class:`InvalidInputError` unless
    every opcode is known, none pops more values than the stack holds, it needs at most
    ``kernels.expr.MAX_STACK`` slots and it leaves exactly one value (what the device stack
    machine relies on: it never indexes its stack outside these bounds)."""
    K = _ops()
    depth = deepest = 0
    for k, op in enumerate(np.asarray(ops).tolist()):
        if K.OP_CONST <= op <= K.OP_NZ:
            pops = 0
        elif K.OP_ADD <= op <= K.OP_MAX:
            pops = 2
        elif K.OP_NEG <= op <= K.OP_SQUARE:
            pops = 1
        elif op == K.OP_WHERE:
            pops = 3
        else:
            raise InvalidInputError(f"expression program: unknown opcode {op} at {k}")
        if depth < pops:
            raise InvalidInputError(f"expression program: opcode {op} at {k} pops {pops} values from a stack of {depth}")
        depth += 1 - pops
        deepest = max(deepest, depth)
        if deepest > K.MAX_STACK:
            raise InvalidInputError(f"expression program: needs more than {K.MAX_STACK} stack slots")
    if depth != 1:
        raise InvalidInputError(f"expression program: leaves {depth} values on the stack, not 1")
    return deepest


def compile_program(node, where: str = "expression"):
    """Postfix program (``ops`` int32, ``consts`` float64) of an expression AST checked by
    :class:`Expression` (its node types, arity and depth), or None when it needs more than
    ``kernels.expr.MAX_STACK`` stack slots."""
    try:
        return _compile_program(node, where)
    except RecursionError:  # a tree :class:`Expression` would have refused (deeper than MAX_DEPTH)
        raise InvalidSceneError(f"{where}: nested too deeply for a device program (limit: depth {MAX_DEPTH})") from None


def _compile_program(node, where):
    K = _ops()
    leaves = {"x": K.OP_X, "y": K.OP_Y, "z": K.OP_Z, "r": K.OP_R, "t": K.OP_T, "nx": K.OP_NX, "ny": K.OP_NY,
              "nz": K.OP_NZ}
    binary = {ast.Add: K.OP_ADD, ast.Sub: K.OP_SUB, ast.Mult: K.OP_MUL, ast.Div: K.OP_DIV, ast.Pow: K.OP_POW,
              ast.Mod: K.OP_MOD, ast.FloorDiv: K.OP_FLOORDIV, ast.BitAnd: K.OP_AND, ast.BitOr: K.OP_OR}
    compare = {ast.Lt: K.OP_LT, ast.LtE: K.OP_LE, ast.Gt: K.OP_GT, ast.GtE: K.OP_GE, ast.Eq: K.OP_EQ,
               ast.NotEq: K.OP_NE}
    calls = {"sin": (K.OP_SIN, 1), "cos": (K.OP_COS, 1), "tan": (K.OP_TAN, 1), "exp": (K.OP_EXP, 1),
             "log": (K.OP_LOG, 1), "sqrt": (K.OP_SQRT, 1), "tanh": (K.OP_TANH, 1), "sinh": (K.OP_SINH, 1),
             "cosh": (K.OP_COSH, 1), "arctan": (K.OP_ATAN, 1), "abs": (K.OP_ABS, 1), "sign": (K.OP_SIGN, 1),
             "floor": (K.OP_FLOOR, 1), "heaviside": (K.OP_HEAVISIDE, 1), "erf": (K.OP_ERF, 1),
             "arctan2": (K.OP_ATAN2, 2), "minimum": (K.OP_MIN, 2), "maximum": (K.OP_MAX, 2), "where": (K.OP_WHERE, 3)}
    ops, consts = [], []
    depth = [0, 0]  # current, deepest

    def emit(op, value=0.0, pops=0):
        ops.append(op)
        consts.append(value)
        depth[0] += 1 - pops
        depth[1] = max(depth[1], depth[0])

    def fold(op, args):  # a op b op c ... left to right
        walk(args[0])
        for a in args[1:]:
            walk(a)
            emit(op, pops=2)

    def walk(n):
        if isinstance(n, ast.Constant):
            emit(K.OP_CONST, float(n.value))
        elif isinstance(n, ast.Name):
            if n.id in ("pi", "e"):
                emit(K.OP_CONST, math.pi if n.id == "pi" else math.e)
            else:
                emit(leaves[n.id])
        elif isinstance(n, ast.BinOp):
            if isinstance(n.op, ast.Pow) and isinstance(n.right, ast.Constant) and n.right.value == 2:
                walk(n.left)
                emit(K.OP_SQUARE, pops=1)
                return
            walk(n.left)
            walk(n.right)
            emit(binary[type(n.op)], pops=2)
        elif isinstance(n, ast.UnaryOp):
            walk(n.operand)
            if isinstance(n.op, ast.USub):
                emit(K.OP_NEG, pops=1)
            elif isinstance(n.op, (ast.Not, ast.Invert)):
                emit(K.OP_NOT, pops=1)
        elif isinstance(n, ast.Compare):  # a < b <= c: (a < b) and (b <= c)
            left = n.left
            for k, (op, right) in enumerate(zip(n.ops, n.comparators)):
                walk(left)
                walk(right)
                emit(compare[type(op)], pops=2)
                if k:
                    emit(K.OP_AND, pops=2)
                left = right
        elif isinstance(n, ast.BoolOp):
            fold(K.OP_AND if isinstance(n.op, ast.And) else K.OP_OR, n.values)
        elif isinstance(n, ast.IfExp):
            walk(n.test)
            walk(n.body)
            walk(n.orelse)
            emit(K.OP_WHERE, pops=3)
        elif isinstance(n, ast.Call):
            op, nargs = calls[n.func.id]
            if len(n.args) != nargs:
                raise InvalidSceneError(f"{where}: {n.func.id}() takes {nargs} argument{'s' * (nargs > 1)}, "
                                        f"got {len(n.args)}")
            for a in n.args:
                walk(a)
            emit(op, pops=nargs)

    walk(node)
    if depth[1] > K.MAX_STACK:
        return None
    return np.array(ops, dtype=np.int32), np.array(consts, dtype=np.float64)


class DeviceExpression:
    """An :class:`Expression` evaluated on the device at the points ``x`` (``wp.array`` of vec3,
    with ``normals`` for nx, ny, nz) by :mod:`kernels.expr`: no host work and no upload per call,
    and a time taken from the integrator's device clock (a ``StageTime``) stays right in a
    replayed graph. Raises ValueError when the expression has no device program
    (:meth:`Expression.program`)."""

    def __init__(self, expr: Expression, x, normals=None, center=None):
        import warp as wp  # noqa: PLC0415 - keeps this module free of Warp for the scene schema

        prog = expr.program()
        if prog is None:
            raise ValueError(f"{expr.where}: no device program (random draws or nesting deeper than the stack)")
        check_program(prog[0])
        dev = x.device
        self.expr, self.x, self.normals = expr, x, normals if normals is not None else x
        self.ops = wp.array(prog[0], dtype=int, device=dev)
        self.consts = wp.array(prog[1], dtype=wp.float64, device=dev)
        c = [0.0, 0.0, 0.0] if center is None else [*map(float, center), 0.0, 0.0][:3]
        self.center = wp.vec3d(*c)

    def __call__(self, t, out):
        """Write the values at time ``t`` into ``out`` (one value per point); returns ``out``."""
        from .integrators import time_args  # noqa: PLC0415
        from .runtime import launch  # noqa: PLC0415

        base, shift = time_args(t, self.x.device)
        launch(_ops().evaluate, self.x.shape[0], [self.ops, self.consts, self.x, self.normals, self.center, base, shift,
                                                  out], self.x.device)
        return out
