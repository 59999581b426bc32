"""What a scene is checked for when a Simulation is built (what `pntwrks validate` runs): tables
a model would ignore, parameters and values the field dtype cannot hold, time-step arithmetic,
memory, and support errors in the key's own unit. Each case was a traceback, a silent run or an
endless run before these checks (issue 21)."""

import math
import tomllib
from pathlib import Path

import pytest

from pntwrks_warp import simulation as SIM
from pntwrks_warp.errors import InvalidSceneError, StabilityError, TooFewNeighborsError
from pntwrks_warp.scene import builtin_scenes, load_scene, parse_scene
from pntwrks_warp.simulation import MAX_STEPS, Simulation

HEAT = """
[scene]
model = "heat"
dtype = "{dtype}"
[particles]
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
t_end = 0.01
[output]
frames = 2
usd = false
hdf5 = false
"""
TRACERS = """
[particles]
spacing = 0.05
[[phases]]
center = [0.5, 0.75]
radius = 0.15
[motion]
velocity = "single_vortex"
period = 2.0
[time]
t_end = 2.0
[output]
frames = 2
usd = false
hdf5 = false
"""


def build(text):
    return Simulation(parse_scene(text), device="cpu", progress=False)


def refused(text, error=InvalidSceneError):
    with pytest.raises(error) as e:
        build(text)
    return str(e.value)


def heat(dtype="float64", **replace):
    text = HEAT.format(dtype=dtype)
    for old, new in replace.items():
        text = text.replace(old, new)
    return text


# ---------------------------------------------------------------- tables a model would ignore
@pytest.mark.parametrize("extra, table", [
    ('[initial]\nu = "sin(x"\n', "[initial]"),  # ran before: the tracers never parse it
    ("[physics]\ndiffusivity = 1.0\n", "[physics]"),
    ('[[boundary]]\ntags = ["xmin"]\nvalue = 1.0\n', "[[boundary]]"),
    ('[operator]\nmethod = "mls"\n', "[operator]"),
])
def test_tracers_refuse_tables_they_do_not_read(extra, table):
    m = refused(TRACERS + extra)
    assert m.startswith(f"{table}: the tracers model does not read this table")


def test_field_models_refuse_motion_and_phases_they_do_not_read():
    m = refused(heat() + '[motion]\nvelocity = "uniform"\nvalue = [1.0, 0.0]\n')
    assert m.startswith("[motion]: the heat model does not read this table")
    m = refused(heat() + "[[phases]]\ncenter = [0.5, 0.5]\nradius = 0.2\n")
    assert m.startswith("[[phases]]: the heat model")
    # the level set reads [motion] unless physics.advect = false
    ls = """
[scene]
model = "level_set"
dtype = "float64"
[domain]
periodic = [true, true]
[particles]
spacing = 0.05
[neighbors]
support = 3.0
[physics]
advect = {advect}
[initial]
phi = "sqrt((x-0.5)**2 + (y-0.5)**2) - 0.2"
[motion]
velocity = "rigid_rotation"
[output]
usd = false
hdf5 = false
"""
    assert "with physics.advect = false" in refused(ls.format(advect="false"))
    build(ls.format(advect="true"))


def _coarse(path):
    """A built-in scene at about 2000 points (3000 in 3D), everything else as shipped."""
    sc = load_scene(path)
    ext = [h - l for l, h in zip(sc.domain.lo, sc.domain.hi)]
    d = sc.scene.dim
    sc.particles.spacing = max(sc.particles.spacing, min(min(ext) / 12, (math.prod(ext) / (2000 if d == 2 else 3000))
                                                         ** (1 / d)))
    sc.output.usd = sc.output.hdf5 = sc.output.png = False
    return sc


EXAMPLES = sorted(Path(__file__).resolve().parents[1].joinpath("examples").glob("*.toml"))


@pytest.mark.parametrize("path", sorted(builtin_scenes().values()) + EXAMPLES, ids=lambda p: p.stem)
def test_every_shipped_scene_builds_and_reads_every_table_it_gives(path):
    """No shipped scene has a table its model ignores, and each builds (coarsened) as run does."""
    sim = Simulation(_coarse(path), device="cpu", progress=False)
    assert sim.steps_per_frame >= 1 and sim.particles.n > 100
    data = tomllib.loads(Path(path).read_text())
    assert set(data) >= sim.scene.tables_given()  # given = what the file holds


# ---------------------------------------------------------------- values the field dtype cannot hold
def test_physics_numbers_must_fit_the_field_dtype():
    m = refused(heat("float32", **{"diffusivity = 0.1": "diffusivity = 1e300"}))
    assert "physics.diffusivity = 1e+300 is outside the range of float32" in m
    m = refused(heat("float32", **{"diffusivity = 0.1": "diffusivity = 1e-40"}))  # a subnormal: diffusion lost
    assert "physics.diffusivity" in m
    m = refused(heat("float32", **{'u = "sin(pi*x)*sin(pi*y)"': "u = 1e300"}))  # was a NaN at frame 0
    assert m.startswith("initial.u: values up to 1e+300 overflow float32")


def test_physics_expressions_are_checked_when_the_model_is_built():
    """heat's source is evaluated only by the first step: a bad one passed validate before."""
    assert "physics.source" in refused(heat(**{"diffusivity = 0.1": 'diffusivity = 0.1\nsource = "log(x - 2)"'}))
    assert "physics.source: an expression of" in refused(
        heat(**{"diffusivity = 0.1": f'diffusivity = 0.1\nsource = "{"x + " * 5000}x"'}))


PHASE = """
[scene]
model = "{model}"
[domain]
periodic = [true, true]
[particles]
spacing = 0.05
[physics]
{physics}
[output]
usd = false
hdf5 = false
"""


@pytest.mark.parametrize("model, physics, key", [
    ("allen_cahn", "epsilon = 1e308", "physics.epsilon"),  # was OverflowError in epsilon**2
    ("allen_cahn", "epsilon = 5e-324", "physics.epsilon"),  # was ZeroDivisionError
    ("cahn_hilliard", "epsilon = 1e308", "physics.epsilon"),
    ("cahn_hilliard", "mobility = 1e308", "physics.mobility"),
    ("dendrite", "tau = 5e-324", "physics.tau"),  # was a NaN after one step
    ("dendrite", "gamma = 1e308", "physics.gamma"),
])
def test_phase_field_parameters_that_overflow_are_refused(model, physics, key):
    assert key in refused(PHASE.format(model=model, physics=physics))


def test_derived_coefficients_are_checked_in_float64_too():
    # 1e200 fits float64, its square does not: 1 / eps^2 = 0 would drop the double-well term
    m = refused(PHASE.format(model="allen_cahn", physics="epsilon = 1e200").replace("[scene]", '[scene]\ndtype = "float64"'))
    assert "1 / physics.epsilon^2" in m


# ---------------------------------------------------------------- time-step arithmetic
@pytest.mark.parametrize("change, error, words", [
    ({"t_end = 0.01": "t_end = 5e-324"}, InvalidSceneError, "time.t_end = 4.94066e-324 s"),  # ZeroDivisionError
    ({"t_end = 0.01": "t_end = 0.01\ndt = 5e-324"}, InvalidSceneError, "(time.dt) is inf steps"),  # OverflowError
    ({"t_end = 0.01": "t_end = 0.01\ndt = 1e-12"}, InvalidSceneError, "1e+10 steps, more than the limit 1e+09"),
    ({"t_end = 0.01": "t_end = 1e300"}, StabilityError, "x the stability limit"),  # ran endlessly
    ({"diffusivity = 0.1": "diffusivity = 1e308"}, StabilityError, "|lambda|max = inf"),  # ZeroDivisionError
])
def test_time_step_arithmetic_is_refused_with_the_numbers(change, error, words):
    assert words in refused(heat(**change), error)


@pytest.mark.parametrize("motion, words", [
    ('velocity = "uniform"\nvalue = [1e300, 0.0]', "max|v| = inf"),  # float32 velocity: ZeroDivisionError
    ('velocity = "rigid_rotation"\nomega = 1e308', "max|v| = inf"),
    ('velocity = "single_vortex"\nperiod = 5e-324', "the stability limit is nan s"),  # ValueError in ceil
])
def test_velocities_that_overflow_are_refused(motion, words):
    text = TRACERS.replace('velocity = "single_vortex"\nperiod = 2.0', motion)
    assert words in refused(text, StabilityError)


def test_the_step_count_limit_is_the_planned_run():
    sim = build(heat(**{"t_end = 0.01": "t_end = 0.01\ndt = 1e-11"}))  # 1e9 steps: at the limit
    assert sim.steps_per_frame * 2 == MAX_STEPS


# ---------------------------------------------------------------- memory and sizes
def test_a_periodic_lattice_beyond_memory_is_refused_before_anything_is_allocated(monkeypatch):
    """4.9e7 points, under the count limit: the run ran out of memory making the lattice."""
    monkeypatch.setattr(SIM, "_available_memory", lambda device: 2 * 2**30)
    text = PHASE.format(model="allen_cahn", physics="epsilon = 0.01").replace("spacing = 0.05", f"spacing = {1 / 7000!r}")
    m = refused(text)
    assert "about 4.9e+07 particles" in m and "GiB, more than the 2 GiB available on cpu" in m


def test_the_memory_estimate_admits_the_shipped_scenes_on_a_small_machine(monkeypatch):
    monkeypatch.setattr(SIM, "_available_memory", lambda device: 4 * 2**30)
    for path in sorted(builtin_scenes().values()) + EXAMPLES:
        SIM._check_memory(load_scene(path), "cpu")  # full size: the largest has 2.5e5 points


def test_positions_the_dtype_cannot_resolve_are_refused():
    far = '[domain]\nlo = [1e6, 0.0]\nhi = [1000001.0, 1.0]\n'  # float32 rounds x near 1e6 to 0.0625 m
    text = TRACERS.replace("[particles]", far + "[particles]").replace("spacing = 0.05", "spacing = 0.01")
    text = text.replace("center = [0.5, 0.75]", "center = [1000000.5, 0.75]")
    assert "float32 positions resolve" in refused(text)
    build('[scene]\ndtype = "float64"\n' + text)


def test_too_few_neighbours_is_stated_in_units_of_h_like_the_key():
    m = refused(heat(**{"support = 3.1": "support = 1.5"}), TooFewNeighborsError)
    assert "neighbors.support >= " in m and "(now 1.5; in units of the spacing h = 0.05 m)" in m
    assert "support radius of at least" not in m  # the metres of the operator layer
    m = refused(heat(**{"support = 3.1": "support = 1.5\nmin_neighbors = 12"}), TooFewNeighborsError)
    assert "within neighbors.support = 1.5 h" in m


# ---------------------------------------------------------------- defaults that work
@pytest.mark.usd  # the default outputs include USD
def test_a_field_model_with_every_other_key_at_its_default_runs(tmp_path):
    """model = heat and nothing else: default domain of dim 2, support 3.5 h for GFDM in the box
    corners, output.fields the model's state."""
    sim = Simulation(parse_scene('[scene]\nmodel = "heat"\n[time]\nmax_steps = 2\n'), device="cpu",
                     out=tmp_path, progress=False)
    assert sim.scene.output.fields == ["u"] and sim.scene.neighbors.support == 3.5
    assert sim.run()["steps"] == 2
