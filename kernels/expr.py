"""Scene expressions evaluated on the device: a postfix program run by one stack machine.

One kernel serves every expression (nothing is compiled per expression): ``ops[k]`` is an
opcode, ``consts[k]`` the number an OP_CONST pushes. Values are float64, as in the host (NumPy)
evaluation; comparisons and logic give 1.0 / 0.0. Time is ``t_base[0] + t_shift``: a device
value the integrator advances, so a recorded graph sees time move (see
``pntwrks_warp.integrators.StageTime``). The compiler is ``pntwrks_warp.expressions``.
"""

from __future__ import annotations

from typing import Any

import warp as wp

MAX_STACK = 16

# leaves
OP_CONST, OP_X, OP_Y, OP_Z, OP_R, OP_T, OP_NX, OP_NY, OP_NZ = range(9)
# binary
OP_ADD, OP_SUB, OP_MUL, OP_DIV, OP_POW, OP_MOD, OP_FLOORDIV = range(10, 17)
OP_LT, OP_LE, OP_GT, OP_GE, OP_EQ, OP_NE, OP_AND, OP_OR = range(17, 25)
OP_ATAN2, OP_MIN, OP_MAX = range(25, 28)
# unary
OP_NEG, OP_NOT, OP_SIN, OP_COS, OP_TAN, OP_EXP, OP_LOG, OP_SQRT, OP_TANH, OP_SINH, OP_COSH = range(30, 41)
OP_ATAN, OP_ABS, OP_SIGN, OP_FLOOR, OP_HEAVISIDE, OP_ERF, OP_SQUARE = range(41, 48)
# ternary
OP_WHERE = 50

wp.set_module_options({"enable_backward": False})  # evaluated, never differentiated

_stack = wp.types.vector(length=MAX_STACK, dtype=wp.float64)


@wp.func
def _unary(op: int, a: wp.float64):
    one, zero = wp.float64(1.0), wp.float64(0.0)
    r = a
    if op == OP_NEG:
        r = -a
    elif op == OP_NOT:
        r = wp.where(a == zero, one, zero)
    elif op == OP_SIN:
        r = wp.sin(a)
    elif op == OP_COS:
        r = wp.cos(a)
    elif op == OP_TAN:
        r = wp.tan(a)
    elif op == OP_EXP:
        r = wp.exp(a)
    elif op == OP_LOG:
        r = wp.log(a)
    elif op == OP_SQRT:
        r = wp.sqrt(a)
    elif op == OP_TANH:
        r = wp.tanh(a)
    elif op == OP_SINH:
        r = wp.sinh(a)
    elif op == OP_COSH:
        r = wp.cosh(a)
    elif op == OP_ATAN:
        r = wp.atan(a)
    elif op == OP_ABS:
        r = wp.abs(a)
    elif op == OP_SIGN:  # NumPy's: sign(0) = 0
        r = wp.where(a > zero, one, wp.where(a < zero, -one, a))
    elif op == OP_FLOOR:
        r = wp.floor(a)
    elif op == OP_HEAVISIDE:  # heaviside(a, 0.5)
        r = wp.where(a > zero, one, wp.where(a < zero, zero, wp.where(a == zero, wp.float64(0.5), a)))
    elif op == OP_ERF:
        r = wp.erf(a)
    elif op == OP_SQUARE:  # a**2, as NumPy computes it (and cheaper than pow)
        r = a * a
    return r


@wp.func
def _binary(op: int, a: wp.float64, b: wp.float64):
    one, zero = wp.float64(1.0), wp.float64(0.0)
    r = a
    if op == OP_ADD:
        r = a + b
    elif op == OP_SUB:
        r = a - b
    elif op == OP_MUL:
        r = a * b
    elif op == OP_DIV:
        r = a / b
    elif op == OP_POW:
        r = wp.pow(a, b)
    elif op == OP_MOD:  # Python's / NumPy's: the sign of the divisor
        r = a - b * wp.floor(a / b)
    elif op == OP_FLOORDIV:
        r = wp.floor(a / b)
    elif op == OP_LT:
        r = wp.where(a < b, one, zero)
    elif op == OP_LE:
        r = wp.where(a <= b, one, zero)
    elif op == OP_GT:
        r = wp.where(a > b, one, zero)
    elif op == OP_GE:
        r = wp.where(a >= b, one, zero)
    elif op == OP_EQ:
        r = wp.where(a == b, one, zero)
    elif op == OP_NE:
        r = wp.where(a != b, one, zero)
    elif op == OP_AND:
        r = wp.where(a != zero and b != zero, one, zero)
    elif op == OP_OR:
        r = wp.where(a != zero or b != zero, one, zero)
    elif op == OP_ATAN2:
        r = wp.atan2(a, b)
    elif op == OP_MIN:
        r = wp.min(a, b)
    elif op == OP_MAX:
        r = wp.max(a, b)
    return r


@wp.kernel
def evaluate(start: int, ops: wp.array(dtype=int), consts: wp.array(dtype=wp.float64), x: wp.array(dtype=Any),
             normals: wp.array(dtype=Any), center: wp.vec3d, t_base: wp.array(dtype=wp.float64), t_shift: wp.float64,
             out: wp.array(dtype=Any)):
    """out[i] = the program at point x[i] (unit normal normals[i]) and time t_base[0] + t_shift."""
    i = wp.tid() + start
    p = wp.vec3d(wp.float64(x[i][0]), wp.float64(x[i][1]), wp.float64(x[i][2]))
    n = wp.vec3d(wp.float64(normals[i][0]), wp.float64(normals[i][1]), wp.float64(normals[i][2]))
    t = t_base[0] + t_shift
    st = _stack()
    sp = int(0)
    ok = bool(True)  # a malformed program (the host checks against it) gives NaN; the stack is never indexed outside
    for k in range(ops.shape[0]):
        op = ops[k]
        if op < OP_ADD:  # push a leaf
            v = consts[k]
            if op == OP_X:
                v = p[0]
            elif op == OP_Y:
                v = p[1]
            elif op == OP_Z:
                v = p[2]
            elif op == OP_R:
                v = wp.length(p - center)
            elif op == OP_T:
                v = t
            elif op == OP_NX:
                v = n[0]
            elif op == OP_NY:
                v = n[1]
            elif op == OP_NZ:
                v = n[2]
            if sp < MAX_STACK:
                st[sp] = v
                sp += 1
            else:
                ok = False
        elif op < OP_NEG:
            if sp >= 2:
                sp -= 1
                st[sp - 1] = _binary(op, st[sp - 1], st[sp])
            else:
                ok = False
        elif op < OP_WHERE:
            if sp >= 1:
                st[sp - 1] = _unary(op, st[sp - 1])
            else:
                ok = False
        else:  # where(c, a, b)
            if sp >= 3:
                sp -= 2
                st[sp - 1] = wp.where(st[sp - 1] != wp.float64(0.0), st[sp], st[sp + 1])
            else:
                ok = False
    r = st[0]
    if not ok or sp != 1:
        r = wp.float64(wp.nan)
    out[i] = out.dtype(r)


for _s, _v in ((wp.float32, wp.vec3f), (wp.float64, wp.vec3d)):
    wp.overload(evaluate, [int, wp.array(dtype=int), wp.array(dtype=wp.float64), wp.array(dtype=_v),
                           wp.array(dtype=_v), wp.vec3d, wp.array(dtype=wp.float64), wp.float64, wp.array(dtype=_s)])


@wp.kernel
def advance_time(t: wp.array(dtype=wp.float64), dt: wp.float64, steps: wp.array(dtype=int)):
    """One thread: t[0] += dt (the same float64 sum as the host's, so both clocks agree to the
    bit) and steps[0] += 1."""
    t[0] = t[0] + dt
    steps[0] = steps[0] + 1
