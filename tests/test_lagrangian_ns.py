"""Incompressible Navier-Stokes on particles that move with the fluid (pntwrks_warp.models.lagrangian_ns):
particle paths against the exact streamlines, the Taylor-Green decay on moving particles and its
convergence in h, Poiseuille start-up against the series solution with fixed walls, a bit-exact
restart, bad input."""

import math

import numpy as np
import pytest

from pntwrks_warp.errors import InvalidSceneError
from pntwrks_warp.scene import load_scene
from pntwrks_warp.simulation import Simulation

NU = 0.01


def _sim(h, t_end, frames, shift=None, name="taylor_green_lagrangian", **physics):
    sc = load_scene(name)
    if name != "taylor_green_lagrangian":
        sc.scene.model = "lagrangian_ns"
    sc.particles.spacing = h
    sc.time.t_end, sc.output.frames = t_end, frames
    sc.output.usd = sc.output.hdf5 = sc.output.png = False
    if shift is not None:
        physics["shift"] = shift
    sc.physics.update(physics)
    return Simulation(sc, device="cpu", progress=False)


def _frames(sim):
    m = sim.model
    for _ in range(sim.scene.output.frames):
        for _ in range(sim.steps_per_frame):
            m.step(sim.dt)
        m.check()
        yield m.diagnostics()


def _psi(x):
    return np.sin(2 * np.pi * x[:, 0]) * np.sin(2 * np.pi * x[:, 1]) / (2 * np.pi)


def test_particles_follow_the_streamlines():
    """The Taylor-Green velocity keeps its shape while it decays, so every particle path lies on
    a streamline: the stream function psi = sin(2 pi x) sin(2 pi y) / (2 pi) (max 0.16) is
    constant along it (exact, Taylor & Green 1937). No shifting, t = 0.1 (a particle moves up to
    0.093): measured max |psi(x(t)) - psi(x(0))| 2.5e-4 at h = 1/16 and 4.0e-5 at h = 1/32 (slope
    2.6), and the particles did move and wrap. (Unshifted, the lattice compresses into lines at
    the saddles and the run is stopped, with the cause named, by t ~ 0.16 at h = 1/32.)"""
    errs = []
    for n in (16, 32):
        sim = _sim(1 / n, 0.1, 1, shift=0.0)
        x0 = sim.model.particles.positions().copy()
        list(_frames(sim))
        x = sim.model.particles.positions()
        moved = x - x0
        assert np.abs(moved - np.round(moved)).max() > 0.08
        assert np.all((x >= 0) & (x < 1))
        errs.append(np.abs(_psi(x) - _psi(x0)).max())
    assert errs[0] < 5e-4 and errs[1] < 1e-4
    assert math.log2(errs[0] / errs[1]) > 1.8


def _taylor_green_error(n):
    sim = _sim(1 / n, 2.0, 10)
    d0 = sim.model.diagnostics()
    err = 0.0
    for d in _frames(sim):
        decay = math.exp(-8 * math.pi**2 * NU * sim.model.t)
        err = max(err, abs(d["max_speed"] / d0["max_speed"] / decay - 1))
    return err, d, sim.model


def test_taylor_green_on_moving_particles_converges():
    """Taylor-Green Re 100 to t = 2 on moving, shifted particles (taylor_green_lagrangian, A =
    physics.shift default): the largest error of the max-|U| decay against exp(-8 pi^2 nu t)
    over 10 frames, measured 3.2e-2 at h = 1/20 and 1.7e-2 at h = 1/40 (slope 0.9: the particles
    are no lattice after t ~ 0.3, and the GFDM Laplacian of irregular points is first order);
    the particles move (neighbour lists rebuilt), the velocity stays divergence-free."""
    e1, _, _ = _taylor_green_error(20)
    e2, d, m = _taylor_green_error(40)
    assert e1 < 5e-2 and e2 < 2.5e-2
    assert math.log2(e1 / e2) > 0.6
    assert d["divergence_relative"] < 1e-2
    assert m.neighbors.n_builds > 50 and m.summary()["stencils_rebuilt"] > 100 * m.n


def test_poiseuille_start_up_on_moving_particles():
    """Poiseuille start-up (the ``poiseuille`` scene run by ``lagrangian_ns``: fixed no-slip wall
    points at y = 0 and 1, the fluid particles moving along x through the periodic box) against
    the series solution (tests/test_navier_stokes.py) every 0.1 s to t = 1: measured largest
    error 9.1e-4 at h = 1/30 (the Eulerian model to t = 2: 1.9e-3 at h = 1/20, 5.2e-4 at 1/40);
    the flow stays parallel (|v| 1e-7: the moving rows' stencils are no longer mirror images
    about each fixed wall point) and the particles stay on their rows."""
    from test_navier_stokes import _channel_exact

    sim = _sim(1 / 30, 1.0, 10, name="poiseuille", shift=0.0)
    m, err = sim.model, 0.0
    y0 = m.particles.positions()[:, 1].copy()
    for _ in _frames(sim):
        x, vel = m.particles.positions(), m.output(["velocity"])["velocity"]
        err = max(err, np.abs(vel[:, 0] - _channel_exact("poiseuille", x[:, 1], m.t, 0.1, 0.8)).max())
        assert np.abs(vel[:, 1]).max() < 1e-5
    assert np.abs(m.particles.positions()[:, 1] - y0).max() < 1e-6
    assert err < 1.5e-3
    assert m.neighbors.n_builds > 10


def test_restart_is_bit_exact(tmp_path):
    """A moving-particle run cut at frame 2 and restarted from its file ends bit for bit as the
    uninterrupted run (positions, lists as saved, stencils and matrix rebuilt on them)."""
    from test_restart import _assert_identical_runs, _interrupted_and_restarted

    def make():
        s = load_scene("taylor_green_lagrangian")
        s.particles.spacing = 1 / 16
        s.time.t_end, s.output.frames = 0.3, 4
        s.output.png = s.output.usd = False
        return s

    full, part, whole, again = _interrupted_and_restarted(make, tmp_path, "cpu", stop_frame=2)
    for s in (whole, again):
        s["pressure_solve"].pop("seconds")
    _assert_identical_runs(full, part, whole, again)


def test_bad_input_is_refused():
    with pytest.raises(InvalidSceneError, match="physics.upwind"):
        _sim(1 / 16, 0.1, 1, upwind=0.25)
    with pytest.raises(InvalidSceneError, match="physics.shift"):
        _sim(1 / 16, 0.1, 1, shift=-1.0)
