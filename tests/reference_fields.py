"""Reference fields shared by the operator tests."""

import numpy as np


def quadratic(x, dim):
    """u = 1 + x - 2y + 3x^2 + xy - y^2/2 (+ z - z^2 + 2yz) and its derivatives."""
    X, Y, Z = x[:, 0], x[:, 1], x[:, 2]
    u = 1 + X - 2 * Y + 3 * X**2 + X * Y - 0.5 * Y**2
    grad = np.stack([1 + 6 * X + Y, -2 + X - Y, np.zeros_like(X)], 1)
    hess = {"xx": 6.0, "yy": -1.0, "xy": 1.0}
    if dim == 3:
        u = u + Z - Z**2 + 2 * Y * Z
        grad[:, 1] += 2 * Z
        grad[:, 2] = 1 - 2 * Z + 2 * Y
        hess.update(zz=-2.0, xz=0.0, yz=2.0)
    return u, grad, hess
