"""Integrator orders on dy/dt = lambda y (reference: y = y0 exp(lambda t)): Euler 1, AB2 2,
AB3 3, AB4 4, each with its RK4 start-up; vector states; argument checks; fixed buffers."""

import numpy as np
import pytest
import warp as wp

from pntwrks_warp.errors import InvalidInputError
from pntwrks_warp.integrators import IntegratorAB
from pntwrks_warp.runtime import launch


OMEGA = wp.constant(wp.float64(2.0 * np.pi))  # a constant: literal arithmetic in a kernel folds in float32


@wp.kernel
def _spin(start: int, y: wp.array(dtype=wp.vec3d), out: wp.array(dtype=wp.vec3d)):
    i = wp.tid() + start
    out[i] = wp.vec3d(-y[i][1], y[i][0], wp.float64(0.0)) * OMEGA


@wp.kernel
def _scale(start: int, lam: wp.float64, y: wp.array(dtype=wp.float64), out: wp.array(dtype=wp.float64)):
    i = wp.tid() + start
    out[i] = lam * y[i]


def decay_error(order, steps, lam=-1.3, T=1.0, device="cpu"):
    y0 = wp.array(np.linspace(0.5, 2.0, 8), dtype=wp.float64, device=device)
    rhs = lambda t, y, out: launch(_scale, y.shape[0], [wp.float64(lam), y, out], device)  # noqa: E731
    integ = IntegratorAB(rhs, y0, order=order)
    for _ in range(steps):
        integ.step(T / steps)
    assert integ.t == pytest.approx(T)
    return np.abs(integ.y.numpy() - y0.numpy() * np.exp(lam * T)).max()


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_observed_order(order, device):
    steps = np.array([20, 40, 80])
    errs = [decay_error(order, int(n), device=device) for n in steps]
    slope = -np.polyfit(np.log(steps), np.log(errs), 1)[0]
    assert order - 0.15 < slope < order + 0.3, (errs, slope)


def test_rk4_startup_cost_and_history(device):
    y0 = wp.array(np.ones(4), dtype=wp.float64, device=device)
    calls = []

    def rhs(t, y, out):
        calls.append(t)
        launch(_scale, y.shape[0], [wp.float64(-1.0), y, out], device)

    integ = IntegratorAB(rhs, y0, order=4)
    for _ in range(10):
        integ.step(0.1)
    # 1 initial + 3 RK4 start-up steps x (3 stages + 1 new f) + 7 AB steps x 1
    assert integ.rhs_evaluations == 1 + 3 * 4 + 7 and integ.steps == 10


def test_vector_state_rotation(device):
    # dy/dt = omega e_z x y: a rigid rotation; one turn returns the vector (AB3). AB3's global
    # error is about 3/8 (omega dt)^3 omega T |y| = 1.8e-5 for |y| = 2 here.
    y0 = wp.array(np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]]), dtype=wp.vec3d, device=device)
    integ = IntegratorAB(lambda t, y, out: launch(_spin, y.shape[0], [y, out], device), y0, order=3)
    for _ in range(400):
        integ.step(1.0 / 400)
    bound = 1.5 * 3 / 8 * (2 * np.pi / 400) ** 3 * 2 * np.pi * 2.0
    np.testing.assert_allclose(integ.y.numpy(), y0.numpy(), atol=bound)


def test_bad_arguments(device):
    y0 = wp.zeros(3, dtype=wp.float64, device=device)
    with pytest.raises(InvalidInputError, match="order"):
        IntegratorAB(lambda t, y, o: None, y0, order=5)
    with pytest.raises(InvalidInputError, match="dt"):
        IntegratorAB(lambda t, y, o: None, y0).step(0.0)


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_fixed_buffers_repeat_every_lcm_2_order_steps(order, device):
    # no array is made per step once started, and the buffers a step reads and writes come back
    # every lcm(2, order) steps: what a CUDA graph of that many steps needs
    y0 = wp.array(np.linspace(0.5, 2.0, 8), dtype=wp.float64, device=device)
    rhs = lambda t, y, out: launch(_scale, y.shape[0], [wp.float64(-1.0), y, out], device)  # noqa: E731
    integ = IntegratorAB(rhs, y0, order=order)
    for _ in range(order + 1):  # past the RK4 start-up
        integ.step(0.01)
    period = int(np.lcm(2, order))
    state = lambda: (integ.y.ptr, tuple(f.ptr for f in integ._history()))  # noqa: E731
    seen = []
    for _ in range(2 * period):
        seen.append(state())
        integ.step(0.01)
    assert seen[:period] == seen[period:] and len(set(seen)) == period
    assert {p for s in seen for p in (s[0], *s[1])} <= {a.ptr for a in (*integ._ys, *integ._ring)}
    assert integ.y.ptr != seen[-1][0]  # a step writes the other array: the previous state stays readable


def test_two_recorded_ab2_steps_replay_as_ten_steps(device):
    # Warp records graphs on the CPU too (small arrays: runtime.launch does not split them)
    def run(graph):
        y0 = wp.array(np.linspace(0.5, 2.0, 8), dtype=wp.float64, device=device)
        rhs = lambda t, y, out: launch(_scale, y.shape[0], [wp.float64(-1.3), y, out], device)  # noqa: E731
        integ = IntegratorAB(rhs, y0, order=2)
        for _ in range(3):
            integ.step(0.01)
        if not graph:
            for _ in range(10):
                integ.step(0.01)
            return integ.y.numpy()
        with wp.ScopedCapture(device=device) as cap:
            integ.step(0.01)
            integ.step(0.01)
        for _ in range(5):
            wp.capture_launch(cap.graph)
        return integ.y.numpy()

    np.testing.assert_array_equal(run(True), run(False))
