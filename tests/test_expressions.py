"""Scene expressions: the device program (``kernels.expr``) against the host (NumPy) evaluation,
which is the reference; refusals name the problem."""

import numpy as np
import pytest
import warp as wp

from pntwrks_warp.errors import InvalidSceneError
from pntwrks_warp.expressions import DeviceExpression, Expression
from pntwrks_warp.integrators import StageTime

CASES = [
    "sin(pi*x) * exp(-t)", "tanh((0.25 - r) / (sqrt(2) * 0.01))", "(1 + x**2 + 2*y**2)*exp(-t)",
    "where(x > 0.2, 1.0, -2.0) + (y < 0) * 3 + (z >= 0.1) - (x <= y) + (x == 0.5) + (y != 0)",
    "x % 0.3 + y // 0.25 - (-x) % 0.7", "heaviside(x) + sign(y) + abs(z) + heaviside(0 * x) + sign(0 * y)",
    "arctan2(y, x) + minimum(x, y) - maximum(z, t)", "erf(x*3) + floor(y*4) + cosh(z) + sinh(x) + tan(y)",
    "1.0 if t > 0.5 else 2.0", "(0 < t < 0.5) + 2 * (not (t > 0) or t > 0.3 and t < 1)", "-x + +y", "3.5",
    "nx*2*x + ny*4*y + nz", "log(abs(x) + 1) + arctan(y) + cos(t*z) + e**x", "exp(-t)*(2*x*nx + 4*y*ny)",
    "where((abs(x - 0.5) < 0.3) & (abs(y) < 0.5), 0.5, 1.0) + ((x > 0) | (y > 0)) + ~(z > 0)",
]


@pytest.mark.parametrize("dtype", [wp.float32, wp.float64])
@pytest.mark.parametrize("t", [0.0, 0.7])
def test_device_program_matches_the_host_evaluation(device, dtype, t):
    rng = np.random.default_rng(1)
    v3 = wp.vec3d if dtype == wp.float64 else wp.vec3f
    x = wp.array(rng.uniform(-1, 1, (500, 3)), dtype=v3, device=device)
    nrm = wp.array(rng.normal(size=(500, 3)), dtype=v3, device=device)
    pts, nn = x.numpy().astype(np.float64), nrm.numpy().astype(np.float64)  # what both sides see
    center = [0.1, 0.2]
    base = wp.array([0.25], dtype=wp.float64, device=device)
    for source in CASES:
        e = Expression(source, "test", normals=True)
        ref = e(pts, t, center=center, normals=nn)
        out = DeviceExpression(e, x, nrm, center=center)(StageTime(0.25 + (t - 0.25), base, t - 0.25),
                                                          wp.empty(500, dtype=dtype, device=device))
        tol = 1e-13 if dtype == wp.float64 else 2e-6  # float64 throughout; float32 only in the stored result
        np.testing.assert_allclose(out.numpy(), ref, rtol=tol, atol=tol, err_msg=source)


def test_random_and_too_deep_expressions_have_no_program():
    assert Expression("rand() * t", "a").program() is None
    deep = "x" + " + (x" * 20 + ")" * 20  # right-nested: 21 values on the stack at once
    assert Expression(deep, "b").program() is None
    assert Expression("x" + " + x" * 40, "c").program() is not None  # left-folded sums need 2 slots
    with pytest.raises(ValueError, match="no device program"):
        DeviceExpression(Expression("randn()", "d"), wp.zeros(3, dtype=wp.vec3f, device="cpu"))


@pytest.mark.parametrize("source, message", [
    ("sin(x, y)", r"sin\(\) takes 1 argument, got 2"),
    ("where(x > 0, 1)", r"where\(\) takes 3 arguments, got 2"),
])
def test_wrong_argument_counts_are_named(source, message):
    with pytest.raises(InvalidSceneError, match=message):
        Expression(source, "physics.source").program()


@pytest.mark.parametrize("source, message", [
    ("x @ y", "MatMult is not allowed"),  # NumPy would give one number (a dot product) for every point
    ("x << 2", "LShift is not allowed"),
    ("x ^ y", "BitXor is not allowed"),
    ("x in y", "In is not allowed"),
    ("'a' + x", "'a' is not a number"),
    ("x + 1j", "1j is not a number"),
])
def test_operators_without_a_pointwise_meaning_are_refused(source, message):
    with pytest.raises(InvalidSceneError, match=message):
        Expression(source, "physics.source")


@pytest.mark.parametrize("source, message", [
    ("sin(x, y) + y", r"sin\(\) takes 1 argument, got 2"),  # NumPy would take y as `out` and overwrite it
    ("sin(x, x)", r"sin\(\) takes 1 argument, got 2"),
    ("minimum(x, y, x)", r"minimum\(\) takes 2 arguments, got 3"),
    ("arctan2(x)", r"arctan2\(\) takes 2 arguments, got 1"),
    ("where(x > 0)", r"where\(\) takes 3 arguments, got 1"),
    ("rand(x)", r"rand\(\) takes 0 arguments, got 1"),
    ("exp()", r"exp\(\) takes 1 argument, got 0"),
])
def test_arity_is_checked_when_the_expression_is_made(source, message):
    """Refused at parse time (what `pntwrks validate` runs), before anything is evaluated."""
    with pytest.raises(InvalidSceneError, match=r"initial\.u: " + message):
        Expression(source, "initial.u")


def test_evaluation_cannot_write_into_the_callers_arrays():
    rng = np.random.default_rng(0)
    pts, nrm = rng.uniform(-1, 1, (50, 3)), rng.normal(size=(50, 3))
    keep_p, keep_n = pts.copy(), nrm.copy()
    for source in CASES:
        Expression(source, "a", normals=True)(pts, 0.3, center=[0.1, 0.2], normals=nrm)
    np.testing.assert_array_equal(pts, keep_p)
    np.testing.assert_array_equal(nrm, keep_n)
    env = Expression._env(pts, 0.0, None, None, nrm)  # what every function of an expression receives
    for name in ("x", "y", "z", "r", "nx", "ny", "nz"):
        a = env[name]
        assert not a.flags.writeable, name
        assert not np.shares_memory(a, pts) and not np.shares_memory(a, nrm), name
        with pytest.raises(ValueError, match="read-only"):
            np.sin(a, a)  # what "sin(x, x)" did before arity was checked


HOSTILE = {
    "5001-term sum": "x + " * 5000 + "x",
    "5000 unary minus": "-" * 5000 + "x",
    "1000 nested calls": "sin(" * 1000 + "x" + ")" * 1000,
    "300 nested parentheses": "(" * 300 + "x" + ")" * 300,
    "1e6 characters": "x" + "+1" * 500_000,
    "250-term sum": "x" + " + x" * 249,  # within the length limit, beyond the depth limit
}


@pytest.mark.parametrize("name", list(HOSTILE))
def test_huge_and_deep_expressions_are_one_clean_error(name):
    with pytest.raises(InvalidSceneError, match=r"^boundary\[0\]\.value: ") as e:
        Expression(HOSTILE[name], "boundary[0].value").program()
    assert len(str(e.value)) < 400  # the source is shortened, not echoed whole


def test_reasonable_long_expressions_still_work(device):
    """A 150-term polynomial (nesting 150 deep) and a 40-deep call chain stay within the limits,
    on the host and as a device program."""
    rng = np.random.default_rng(2)
    pts = rng.uniform(-1, 1, (64, 3))
    poly = " + ".join(f"{k % 7 - 3}*x**{k % 5}*y" for k in range(150))
    ref = sum((k % 7 - 3) * pts[:, 0] ** (k % 5) * pts[:, 1] for k in range(150))
    chain = "sin(" * 40 + "x" + ")" * 40
    x = wp.array(pts, dtype=wp.vec3d, device=device)
    for source, want in ((poly, ref), (chain, None)):
        e = Expression(source, "initial.u")
        host = e(pts)
        if want is not None:
            np.testing.assert_allclose(host, want, rtol=1e-12, atol=1e-12)
        dev = DeviceExpression(e, x)(0.0, wp.empty(64, dtype=wp.float64, device=device)).numpy()
        np.testing.assert_allclose(dev, host, rtol=1e-12, atol=1e-12)


def test_integer_powers_overflow_instead_of_building_huge_integers():
    """Constants are floats: 10**10**10 is infinite at once (refused), not a 1e10-digit integer."""
    with pytest.raises(InvalidSceneError, match="10\\*\\*10\\*\\*10"):
        Expression("10**10**10 + x", "initial.u")(np.zeros((3, 3)))


def test_malformed_device_programs_are_refused_and_cannot_index_outside_the_stack(device):
    from pntwrks_warp.expressions import check_program
    from pntwrks_warp.kernels import expr as K
    from pntwrks_warp.runtime import launch

    bad = {"underflow": [K.OP_X, K.OP_ADD], "overflow": [K.OP_X] * (K.MAX_STACK + 4) + [K.OP_ADD] * (K.MAX_STACK + 3),
           "two left": [K.OP_X, K.OP_Y], "unknown opcode": [K.OP_X, 99], "empty": []}
    x = wp.array(np.ones((8, 3)), dtype=wp.vec3d, device=device)
    base = wp.zeros(1, dtype=wp.float64, device=device)
    for name, ops in bad.items():
        with pytest.raises(ValueError, match="expression program"):
            check_program(ops)
        # the kernel itself, handed such a program anyway, gives NaN and stays within its stack
        out = wp.zeros(8, dtype=wp.float64, device=device)
        launch(K.evaluate, 8, [wp.array(np.array(ops, np.int32), dtype=int, device=device),
                               wp.zeros(max(len(ops), 1), dtype=wp.float64, device=device), x, x, wp.vec3d(),
                               base, wp.float64(0.0), out], device)
        assert np.isnan(out.numpy()).all(), name
    assert check_program([K.OP_X, K.OP_Y, K.OP_ADD]) == 2
