"""Field-model steps recorded as graphs and replayed (``time.graph``, :class:`ModelGraph`).

A replayed graph re-runs its launches with the recorded arguments, so the checks are: the
replayed run equals the directly stepped one bit for bit (every Adams-Bashforth order, frames
that split the buffer pattern, a CPU size that the launcher would otherwise split over threads),
the blow-up watch names the same step (it counts on the device), and every host-side dependence
on t is named instead of being frozen into a graph.
"""

import numpy as np
import pytest

from pntwrks_warp.errors import InvalidInputError, InvalidSceneError, NonFiniteError
from pntwrks_warp.simulation import Simulation
from test_models_heat import DIRICHLET0, QUAD, scene


def _run(sc, out, device="cpu"):
    sim = Simulation(sc, device=device, out=out, progress=False)
    sim.run()
    return sim


def _pair(tmp_path, device, **kw):
    frames = kw.pop("frames", 1)
    runs = []
    for mode in ("off", "on"):
        sc = scene(DIRICHLET0, extra_time=f'graph = "{mode}"', **kw)
        sc.output.frames = frames
        runs.append(_run(sc, tmp_path / mode, device))
    return runs


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_replayed_steps_equal_direct_steps(tmp_path, device, order):
    direct, replayed = _pair(tmp_path, device, order=order, frames=3, t_end=0.1)
    assert replayed.graph.replays > 0 and direct.step_index == replayed.step_index
    g = replayed.graph
    assert g.replays * g.period < replayed.step_index  # the start-up and frame remainders were stepped directly
    np.testing.assert_array_equal(direct.model.output(["u"])["u"], replayed.model.output(["u"])["u"])
    dm, rm = direct.model, replayed.model
    assert (dm.t, dm.steps, dm.integrator.rhs_evaluations) == (rm.t, rm.steps, rm.integrator.rhs_evaluations)
    assert dm.diagnostics() == rm.diagnostics()  # max |du| of the last step too (the previous state is kept)


def test_replay_on_the_cpu_is_not_split_over_threads(tmp_path):
    # 4096 points: above the launcher's split size, whose pool launches a capture would not record
    direct, replayed = _pair(tmp_path, "cpu", h=1 / 64, t_end=0.005)
    assert direct.particles.n > 2048 and replayed.graph.replays > 0
    np.testing.assert_array_equal(direct.model.output(["u"])["u"], replayed.model.output(["u"])["u"])


def test_blowup_in_a_replayed_graph_names_the_same_step(tmp_path, device):
    limit = Simulation(scene(DIRICHLET0), device=device, out=tmp_path / "probe", progress=False).dt_limit
    messages = []
    for mode in ("off", "on"):
        sc = scene(DIRICHLET0, t_end=400 * limit,
                   extra_time=f'dt = {1.5 * limit!r}\nforce_dt = true\ngraph = "{mode}"')
        with pytest.raises(NonFiniteError, match=r"at step \d+") as e:
            _run(sc, tmp_path / mode, device)
        messages.append(str(e.value))
    assert messages[0] == messages[1]


@pytest.mark.parametrize("what, bcs, source", [
    ("boundary\\[0\\].value depends on t", f'\n[[boundary]]\ntags = ["boundary"]\nvalue = "{QUAD}"\n', "0.0"),
    ("physics.source depends on t", DIRICHLET0, "sin(t) * x"),
])
def test_host_values_of_t_are_named_not_frozen(tmp_path, what, bcs, source):
    on = scene(bcs, source=source, t_end=0.01, extra_time='graph = "on"')
    with pytest.raises(InvalidSceneError, match=f"time.graph = 'on': the heat model's step cannot be replayed.*{what}"):
        _run(on, tmp_path / "on")
    auto = scene(bcs, source=source, t_end=0.01)  # auto: steps directly (on the CPU it would anyway)
    sim = Simulation(auto, device="cpu", out=tmp_path / "auto", progress=False)
    graph = sim.model.capture(sim.dt, strict=False)
    graph.run(4)
    assert graph.replays == 0 and what.replace("\\", "") in graph.blocked and sim.model.steps == 4


def test_a_t_dependence_seen_only_when_the_rhs_runs_is_caught(tmp_path):
    sim = Simulation(scene(DIRICHLET0, t_end=0.01), device="cpu", out=tmp_path, progress=False)
    graph = sim.model.capture(sim.dt)
    sim.model.expression_field("1 + t", "a.term", 0.0)  # what a model's rhs evaluating an expression of t does
    with pytest.raises(InvalidInputError, match="a.term depends on t"):
        graph.run(6)
    assert graph.replays == 0
