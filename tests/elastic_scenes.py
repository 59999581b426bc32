"""Scenes of the elasticity tests and benchmark: the Gray, Monaghan & Swift (2001) oscillating
plate and the Kirsch plate with a hole, as TOML text with their analytic references."""

import math

from pntwrks_warp.scene import parse_scene

# Gray, Monaghan & Swift 2001 (Comput. Methods Appl. Mech. Eng. 190:6641), section 5.1: a plate
# L = 0.2 m, H = 0.02 m, E = 2 MPa, nu = 0.3975, rho = 1000 kg/m^3, clamped at x = 0, set moving
# with the first bending mode's shape (kL = 1.875104) as velocity.
L, H, E, NU, RHO = 0.2, 0.02, 2.0e6, 0.3975, 1000.0
KL = 1.875104


def mode_shape() -> tuple[str, float]:
    """The clamped-free beam's first mode f(x) (an expression) and f(L)."""
    k = KL / L
    c, ch, s, sh = math.cos(KL), math.cosh(KL), math.sin(KL), math.sinh(KL)
    f = f"(({c + ch!r})*(cosh({k!r}*x)-cos({k!r}*x)) + ({s - sh!r})*(sinh({k!r}*x)-sin({k!r}*x)))"
    return f, (c + ch) * (ch - c) + (s - sh) * (sh - s)


def plate_period(plane: str = "strain") -> float:
    """Thin-plate (Euler-Bernoulli) period T = 2 pi / omega, omega^2 = E' H^2 k^4 / (12 rho),
    k = 1.875104 / L, E' = E / (1 - nu^2) in plane strain (a plate), E in plane stress (a beam)."""
    e = E / (1 - NU**2) if plane == "strain" else E
    return 2 * math.pi / math.sqrt(e * H**2 * (KL / L) ** 4 / (12 * RHO))


def plate_scene(cells: int, periods: float = 1.0, v0: float = 0.05, plane: str = "strain", extra: str = "",
                time: str = "", dtype: str = "float64"):
    """The clamped plate with ``cells`` lattice cells across H, run ``periods`` thin-plate periods;
    tip velocity amplitude ``v0`` [m/s] (tip deflection about v0 / omega = 2 mm at 0.05)."""
    f, fl = mode_shape()
    src = f"""
[scene]
model = "elasticity"
dim = 2
dtype = "{dtype}"
device = "cpu"
[domain]
lo = [0.0, {-H / 2}]
hi = [{L}, {H / 2}]
[particles]
method = "lattice"
spacing = {H / cells!r}
boundary = true
[physics]
E = {E}
nu = {NU}
rho = {RHO}
plane = "{plane}"
{extra}
[initial]
vy = "{v0}*{f}/{fl!r}"
[[boundary]]
tags = ["xmin"]
field = "ux"
[[boundary]]
tags = ["xmin"]
field = "uy"
[time]
t_end = {periods * plate_period(plane)!r}
{time}
[output]
frames = 1
hdf5 = false
usd = false
"""
    return parse_scene(src)


# Kirsch (1898): an infinite plate under uniaxial tension S along x with a traction-free hole of
# radius a; here the quarter plate [0, W]^2 (symmetry on x = 0 and y = 0) with the exact Kirsch
# traction on x = W and y = W, so the analytic field is the exact solution of the discrete problem's
# continuum; max sigma_xx = 3 S at (0, a).
S, A = 1.0e3, 1.0


def kirsch_stress(x, y):
    """(sigma_xx, sigma_yy, sigma_xy) [Pa] of Kirsch's solution (NumPy arrays or expressions)."""
    import numpy as np

    r, th = np.hypot(x, y), np.arctan2(y, x)
    q = A / r
    c2, c4, s2, s4 = np.cos(2 * th), np.cos(4 * th), np.sin(2 * th), np.sin(4 * th)
    return (S * (1 - q**2 * (1.5 * c2 + c4) + 1.5 * q**4 * c4), S * (-q**2 * (0.5 * c2 - c4) - 1.5 * q**4 * c4),
            S * (-q**2 * (0.5 * s2 + s4) + 1.5 * q**4 * s4))


def _kirsch_expr():
    q = f"({A!r}/sqrt(x*x+y*y))"
    c2, c4, s2, s4 = ("cos(2*arctan2(y,x))", "cos(4*arctan2(y,x))", "sin(2*arctan2(y,x))", "sin(4*arctan2(y,x))")
    sxx = f"{S!r}*(1 - {q}**2*(1.5*{c2} + {c4}) + 1.5*{q}**4*{c4})"
    syy = f"{S!r}*(-{q}**2*(0.5*{c2} - {c4}) - 1.5*{q}**4*{c4})"
    sxy = f"{S!r}*(-{q}**2*(0.5*{s2} + {s4}) + 1.5*{q}**4*{s4})"
    return sxx, syy, sxy


def kirsch_toml(per_radius: int, width: float = 4.0, preconditioner: str = "amg", method: str = "lattice") -> str:
    sxx, syy, sxy = _kirsch_expr()
    return f"""
[scene]
name = "Kirsch plate with a hole"
description = "static elasticity: a quarter plate with a circular hole under tension, exact Kirsch traction outside (SCF 3)"
model = "elasticity"
dim = 2
dtype = "float64"
[domain]
lo = [0.0, 0.0]
hi = [{width * A!r}, {width * A!r}]
[particles]
method = "{method}"
spacing = {A / per_radius!r}
boundary = true
[physics]
E = 1.0e5
nu = 0.3
solver = "static"
preconditioner = "{preconditioner}"
hole_radius = {A!r}
hole_center = [0.0, 0.0]
[[boundary]]
tags = ["xmin"]
field = "ux"
[[boundary]]
tags = ["xmin"]
field = "uy"
type = "neumann"
[[boundary]]
tags = ["ymin"]
field = "uy"
[[boundary]]
tags = ["ymin"]
field = "ux"
type = "neumann"
[[boundary]]
tags = ["xmax", "ymax"]
field = "ux"
type = "neumann"
value = "({sxx})*nx + ({sxy})*ny"
[[boundary]]
tags = ["xmax", "ymax"]
field = "uy"
type = "neumann"
value = "({sxy})*nx + ({syy})*ny"
[time]
t_end = 1.0
[output]
dir = "out/plate_hole"
frames = 1
fields = ["displacement", "stress", "von_mises"]
color_by = "von_mises"
"""


def kirsch_scene(per_radius: int, **kw):
    sc = parse_scene(kirsch_toml(per_radius, **kw))
    sc.scene.device, sc.output.hdf5, sc.output.usd = "cpu", False, False
    return sc
