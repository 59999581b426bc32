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
from pntwrks_warp.scene import load_scene
from pntwrks_warp.simulation import Simulation
from test_models_heat import DIRICHLET0, QUAD, _quad_bc, scene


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


def test_values_of_t_come_from_the_device_clock_in_a_replay(tmp_path, device):
    """The manufactured quadratic: Dirichlet values and a source that depend on t, evaluated on
    the device at the integrator's device time; replayed they must still follow t."""
    beta = 0.1
    runs = []
    for mode in ("off", "on"):
        sc = scene(f'\n[[boundary]]\ntags = ["boundary"]\nvalue = "{QUAD}"\n', beta=beta, u0=QUAD, t_end=0.05,
                   source=f"-{QUAD} - 6*{beta}*exp(-t)", extra_time=f'graph = "{mode}"')
        runs.append(_run(sc, tmp_path / mode, device))
    direct, replayed = runs
    assert replayed.graph.replays > 0 and replayed.model.graph_blockers() == []
    u = replayed.model.output(["u"])["u"]
    np.testing.assert_array_equal(direct.model.output(["u"])["u"], u)
    x = replayed.particles.positions()
    exact = (1 + x[:, 0] ** 2 + 2 * x[:, 1] ** 2) * np.exp(-replayed.model.t)
    assert np.abs(u - exact).max() < 1e-5  # measured 2.6e-6; frozen t (the recording's) would be off by ~dt u = 3e-2


@pytest.mark.parametrize("what, bcs, source", [
    ("boundary\\[0\\].value depends on t", '\n[[boundary]]\ntags = ["boundary"]\nvalue = "0.01 * rand() * t"\n', "0.0"),
    ("physics.source depends on t", DIRICHLET0, "sin(t) * rand()"),
])
def test_host_values_of_t_are_named_not_frozen(tmp_path, what, bcs, source):
    # random draws come from the scene's host generator, so such expressions stay on the host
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
    sim.model.expression_field("rand() + t", "a.term", 0.0)  # a model's rhs evaluating a host expression of t
    with pytest.raises(InvalidInputError, match="a.term depends on t"):
        graph.run(6)
    assert graph.replays == 0


@pytest.mark.parametrize("name, spacing", [("level_set_vortex", 1 / 32), ("advection_diffusion", 1 / 24)])
def test_scenes_with_a_velocity_and_values_of_t_replay_exactly(tmp_path, device, name, spacing):
    # single_vortex: V depends on t (device clock); advection_diffusion: t-dependent boundary values
    results = []
    for mode in ("off", "on"):
        s = load_scene(name)
        s.particles.spacing = spacing
        s.time.max_steps, s.time.graph = 30, mode
        s.output.png = s.output.usd = s.output.hdf5 = False
        sim = _run(s, tmp_path / mode, device)
        results.append((sim, sim.model.output([sim.model.fields[0]])[sim.model.fields[0]]))
    (direct, a), (replayed, b) = results
    assert replayed.graph.replays > 0 and replayed.step_index == 30
    np.testing.assert_array_equal(a, b)


def test_tracers_replay_their_advection_exactly(tmp_path, device):
    runs = []
    for mode in ("off", "on"):
        s = load_scene("vortex2d")
        s.particles.spacing, s.time.max_steps, s.time.graph = 0.02, 40, mode
        s.output.fields, s.output.usd, s.output.hdf5 = ["phase"], False, False
        runs.append(_run(s, tmp_path / mode, device))
    direct, replayed = runs
    assert replayed.graph.replays == 39 and replayed.model.advection.steps == 40  # the Euler start taken directly
    np.testing.assert_array_equal(direct.particles.positions(), replayed.particles.positions())
    assert direct.model.t == replayed.model.t


@pytest.mark.parametrize("strict", [True, False])
def test_a_step_that_cannot_be_recorded_falls_back_or_raises(tmp_path, strict):
    sim = Simulation(scene(DIRICHLET0, t_end=0.01), device="cpu", out=tmp_path, progress=False)
    ref = Simulation(scene(DIRICHLET0, t_end=0.01), device="cpu", out=tmp_path / "ref", progress=False)
    m, dev = sim.model, sim.particles.device

    def after_step():  # something a capture cannot hold
        if dev.is_capturing:
            raise RuntimeError("not recordable")

    m.after_step = after_step
    graph = m.capture(sim.dt, strict=strict)
    if strict:
        with pytest.raises(RuntimeError, match="not recordable"):
            graph.run(8)
        return
    graph.run(8)
    for _ in range(8):
        ref.model.step(ref.dt)
    assert graph.replays == 0 and "not recordable" in graph.blocked
    assert (m.steps, m.integrator.steps, m.t) == (8, 8, ref.model.t)
    np.testing.assert_array_equal(m.integrator.y.numpy(), ref.model.integrator.y.numpy())


@pytest.mark.parametrize("bc", ["dirichlet", "neumann"])
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_the_sell_layout_steps_and_replays_like_csr(tmp_path, device, bc, dtype):
    """operator.layout: the SELL-32 copy gives the CSR result bit for bit, stepped and replayed
    (Neumann rows: the boundary sweeps walk the copy too, the only one kept)."""
    runs = []
    bcs = DIRICHLET0 if bc == "dirichlet" else _quad_bc("neumann")
    for layout, mode in (("csr", "off"), ("sell", "off"), ("sell", "on")):
        sc = scene(bcs, extra_time=f'graph = "{mode}"', t_end=0.05, dtype=dtype)
        sc.operator.layout = layout
        sim = _run(sc, tmp_path / f"{layout}_{mode}", device)
        op = sim.model.op
        assert op.uses_sell() == (layout == "sell")
        assert (op._W is None) == (layout == "sell")  # one copy of the weights, in the layout read
        runs.append(sim.model.output(["u"])["u"])
    np.testing.assert_array_equal(runs[0], runs[1])
    np.testing.assert_array_equal(runs[0], runs[2])


def test_sell_columns_are_remade_when_the_weights_are(tmp_path):
    """A rebuild of the weights remakes the SELL copies already in use, outside any capture, so
    a graph recorded afterwards reads them (and not the CSR fallback)."""
    sc = scene(DIRICHLET0, t_end=0.01)
    sc.operator.layout = "sell"
    sim = Simulation(sc, device="cpu", out=tmp_path, progress=False)
    op = sim.model.op
    sim.model.laplacian_radius()
    made = op._sell_w
    assert made is not None and made.shape[1] == len(op.components)  # every column, made once for every apply
    op.build()
    assert op._sell_w is not None and op._sell_w is not made


# Every fused model kernel (kernels/transport.py, levelset.py, phasefield.py) reads its
# neighbours through Operator.rows(): the SELL-32 copy on CUDA, the CSR lists on the CPU.
FUSED = [
    ("advection_diffusion", 1 / 24, {"form": "conservative"}),  # with streamline (Hessian columns), div V
    ("fisher_kpp", None, {}),  # its own spacing: the strip is 0.1 wide
    ("gray_scott", 1 / 24, {}),
    ("burgers", 1 / 24, {}),
    ("level_set_rotation", 1 / 32, {"reinit_every": 3, "reinit_iterations": 2}),  # standard + reinit_rate
    ("level_set_ginzburg_landau", 1 / 32, {}),
    ("level_set_conservative", 1 / 32, {"reinit_every": 3, "reinit_iterations": 2}),  # compression_rate
    ("spinodal", 1 / 24, {"mobility_form": "degenerate", "divergence": "flux"}),  # divergence
    ("dendrite", 1 / 20, {"form": "split"}),  # dendrite_split_divergence
    ("dendrite", 1 / 20, {"form": "flux"}),
]


@pytest.mark.parametrize("name, spacing, physics", FUSED, ids=[f"{n}-{'-'.join(map(str, p.values()))}"
                                                                 for n, _, p in FUSED])
def test_fused_model_kernels_read_sell_like_csr(tmp_path, device, name, spacing, physics):
    """operator.layout "sell" against "csr": the fused kernels walk the SELL-32 copy (strided
    entries of interleaved rows) and give the CSR run's fields bit for bit."""
    runs = []
    for layout in ("csr", "sell"):
        s = load_scene(name)
        s.particles.spacing = spacing or s.particles.spacing
        s.time.max_steps = 6
        s.output.png = s.output.usd = s.output.hdf5 = False
        for k, v in physics.items():
            s.physics[k] = v
        s.operator.layout = layout
        sim = _run(s, tmp_path / layout, device)
        op = sim.model.op
        assert (op._sell_w is not None) == (layout == "sell")
        rows = op.rows()
        assert (rows[1].shape[0] > 0) == (layout == "sell") and (rows[2] is op.neighbors.indices) == (layout == "csr")
        runs.append(sim.model.output(sim.model.fields))
    assert sim.step_index == 6
    for f in runs[0]:
        assert np.isfinite(runs[0][f]).all()
        np.testing.assert_array_equal(runs[0][f], runs[1][f], err_msg=f)
