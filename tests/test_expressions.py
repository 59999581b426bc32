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
