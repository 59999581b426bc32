"""Global solves of decomposed runs (pntwrks_warp.distributed: BiCGSTAB and GMRES over the ranks'
rows, dot products by a global reduction): the implicit viscous (Helmholtz) solves and the
transported scalars of navier_stokes, GMRES chosen as the solver, poisson's GMRES, and the
static elasticity solve, each on 2 (and 3) thread ranks against the single process.

Reference: the single-domain run itself. The two runs solve the same systems but stop at different
iterates within the solver tolerance, so they agree to that tolerance, not to round-off: each test
measures the difference at one tolerance and checks that it falls when the tolerance is tightened
(a difference of discretisation size would not)."""

import sys
from pathlib import Path

import numpy as np
import pytest

from pntwrks_warp.decomposition import DecomposedSimulation
from pntwrks_warp.simulation import Simulation

sys.path.insert(0, str(Path(__file__).parent))
from test_decomposition import _coarse  # noqa: E402


def _compare(name, steps, phys, ranks, tmp_path, fields=None):
    """Built-in scene ``name`` coarsened, ``steps`` steps of the same dt (half the one-process
    limit) on one process and on ``ranks`` thread ranks: ``(max difference per field relative to
    max |field|, the one-process model, the decomposed model)``."""
    ref = Simulation(_coarse(name, steps, phys), progress=False, out=tmp_path / "limit")
    dt = 0.5 * ref.dt
    ref = Simulation(_coarse(name, steps, phys, dt=dt), progress=False, out=tmp_path / "single")
    fields = fields or list(ref.model.fields)
    init = ref.model.output(fields)
    ref.run()
    sim = DecomposedSimulation(_coarse(name, steps, phys, dt=dt), ranks=ranks, out=tmp_path / f"dec{ranks}",
                               progress=False)
    sim.run()
    assert sim.dt == ref.dt and sim.step_index == ref.step_index == steps
    a, b = ref.model.output(fields), sim.model.output(fields)
    assert max(np.abs(a[f] - init[f]).max() for f in fields) > 1e-2  # the run changed the state
    err = {f: float(np.abs(a[f] - b[f]).max() / max(np.abs(a[f]).max(), 1e-300)) for f in fields}
    return err, ref.model, sim.model


@pytest.mark.parametrize("ranks", [2, 3])
def test_implicit_viscosity_poiseuille_matches_single_domain(ranks, tmp_path):
    """The built-in low-Re Poiseuille start-up (periodic channel, Crank-Nicolson viscosity: one
    Helmholtz solve per component and step, distributed BiCGSTAB + Jacobi; the flow is parallel,
    so the pressure solve is skipped on both), 10 steps, against the single process. Measured u:
    4.1e-11 relative at physics.viscous_tol = 1e-10 (2 ranks); it falls with the tolerance."""
    coarse, ref, dec = _compare("poiseuille_stokes", 10, {}, ranks, tmp_path, ["u"])
    fine, _, _ = _compare("poiseuille_stokes", 10, {"viscous_tol": 1e-13}, ranks, tmp_path / "fine", ["u"])
    print(f"poiseuille_stokes, {ranks} ranks vs one process: viscous_tol 1e-10 {coarse}, 1e-13 {fine}; viscous "
          f"iterations {ref.viscous_iterations} (one process), {dec.ranks[0].model.viscous_iterations} (ranks)")
    assert coarse["u"] < 2e-10, coarse
    assert fine["u"] < 0.1 * coarse["u"], (coarse, fine)
    assert all(r.model.implicit and r.model.viscous_solves == ref.viscous_solves for r in dec.ranks)


def test_implicit_viscosity_cavity_matches_single_domain(tmp_path):
    """The lid-driven cavity with physics.viscosity = 'implicit' (Helmholtz solves with the lid's
    Dirichlet rows, then the bordered pressure system: BiCGSTAB breaks down, GMRES on both) on 2
    thread ranks, 10 steps. Measured at tol 1e-8 / viscous_tol 1e-10: u, v, pressure 2.6e-7 /
    9.1e-7 / 1.6e-6 relative (the pressure tolerance's share, as explicit: test_decomposition);
    at tol 1e-11 / viscous_tol 1e-13: 1.9e-10 / 3.3e-10 / 1.6e-9."""
    err, ref, dec = _compare("cavity", 10, {"viscosity": "implicit"}, 2, tmp_path)
    fine, _, _ = _compare("cavity", 10, {"viscosity": "implicit", "tol": 1e-11, "viscous_tol": 1e-13}, 2,
                          tmp_path / "fine")
    print(f"cavity implicit, 2 ranks vs one process: {err}; tight {fine}")
    assert max(err.values()) < 1e-5, err
    assert max(fine.values()) < 1e-2 * max(err.values()), (err, fine)
    assert dec.ranks[0].model.viscous_solves == ref.viscous_solves == 20
