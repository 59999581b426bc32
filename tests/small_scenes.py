"""Small scenes that tests run in seconds on the CPU, as TOML text, and :func:`scene` to parse one
with ``--set``-style overrides (``scene(HEAT, "output.usd=true")``)."""

from pntwrks_warp.scene import parse_scene

# the heat eigenmode u = exp(-2 pi^2 D t) sin(pi x) sin(pi y), cold walls, on scattered points
HEAT = """
[scene]
model = "heat"
dim = 2
dtype = "float64"
device = "cpu"
[domain]
lo = [0.0, 0.0]
hi = [1.0, 1.0]
[particles]
method = "scattered"
spacing = 0.05
boundary = true
[neighbors]
support = 3.1
[physics]
diffusivity = 0.1
[initial]
u = "sin(pi*x)*sin(pi*y)"
[[boundary]]
tags = ["boundary"]
value = 0.0
[time]
t_end = 0.1
[output]
frames = 4
fields = ["u"]
usd = false
"""

# a disc of phase-1 tracers in Rider & Kothe's single vortex (period 2 s)
TRACERS = """
[scene]
model = "tracers"
dim = 2
device = "cpu"
[domain]
lo = [0.0, 0.0]
hi = [1.0, 1.0]
[particles]
spacing = 0.05
[[phases]]
center = [0.5, 0.75]
radius = 0.15
[motion]
period = 2.0
[time]
t_end = 0.2
[output]
frames = 3
fields = ["phase"]
usd = false
"""


def scene(text: str, *overrides: str):
    return parse_scene(text, "<test scene>", overrides)
