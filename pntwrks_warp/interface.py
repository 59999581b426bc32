"""Interface geometry and surface tension of particles carrying a ``phase``: colour function,
normals, curvature, continuum surface force (formulas in :mod:`pntwrks_warp.kernels.interface`).

For phase k (any number of phases: the interface of phase k against all the others):

- colour ``C_i = 1`` in phase k, else 0, optionally Shepard-smoothed ``smooth`` times
  (``C~_i = sum_j V_j W_ij C_j / sum_j V_j W_ij``, :class:`OperatorSPH` value weights);
- its gradient from the given operator's gradient weights (GFDM, or the renormalised SPH
  gradient of Bonet & Lok 1999: both exact for linear fields), or Adami et al. 2010's pair sum
  (``method="adami"``);
- normals ``n = grad C / |grad C|`` where ``|grad C| h > threshold`` (h the particle spacing),
  pointing into phase k; elsewhere ``n = 0``, "not valid";
- the interface band: the particles where the colour takes another value within the support
  (for the sharp colour: both phase k and another phase there; each smoothing pass widens it by
  one support, so that it holds every particle where grad C can be non-zero);
- curvature ``kappa = -div n`` on band particles with a valid normal (0 elsewhere), the divergence
  summed over the neighbours with a valid normal only (Morris 2000, Int. J. Numer. Meth. Fluids
  33:333) and renormalised for that truncated support: with the operator's weights by the
  first-order correction ``grad n = B^-1 G`` (``B = sum_j w_ij (x) x_ji`` over those neighbours:
  exact for linear n), with ``method="adami"`` by Adami, Hu & Adams 2010's reproducing divergence.
  Positive for a convex blob of phase k: 1/R for a circle, 2/R for a sphere;
- CSF ``F = sigma kappa grad C`` [N/m^3] (Brackbill, Kothe & Zemach 1992, J. Comput. Phys.
  100:335); across the interface it integrates to the Laplace jump ``p_k - p_other = sigma kappa``.

Measured (``benchmarks/bench_interface.py``, circle and sphere of R from the particles' phases,
``benchmarks/results/interface_cpu.json``): at a fixed support/h the local curvature error does
NOT converge -- it grows about linearly with R/h (2D, support 4 h, one smoothing pass: band RMS
0.32, 0.45, 0.89, 1.5 at R/h = 8, 16, 32, 64), with GFDM and SPH gradients alike: the phases
locate the interface to O(h) only, the normals then carry a few degrees of noise at every
resolution, and kappa is their derivative. The divergence itself is first order (exact normals:
slope 1.05). What the CSF integrates converges: the |grad C|-weighted band mean of kappa is
within 0.5 % of the exact value from R/h = 16, and the Laplace jump within 1 % from R/h = 16 in
2D and 3D (the Adami form keeps a +4 % bias in 2D, +2.6 % in 3D). ``smooth_curvature`` (4 passes)
divides the local error by 2.4-4.8 (band RMS 0.17 at R/h = 16 in 2D, 0.04 in 3D).
``method="adami"`` needs ordered particles: its colour gradient is a sum, not a difference, so on
jittered points ``sum_j V_j grad W_ij != 0`` gives a spurious gradient inside each phase (valid
"normals" at 93 % of the particles deep inside at R/h = 32) and its curvature is wrong by far.

Public methods take and return NumPy in the caller's order (the order contract of
:mod:`pntwrks_warp.particles`); models call :meth:`InterfaceGeometry._compute` /
:meth:`InterfaceGeometry._csf` on the internal-order buffers without a host sync, and
:meth:`InterfaceGeometry.check` at their sync points. The capillary time-step limit is
:func:`pntwrks_warp.stability.capillary_dt`.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .errors import InvalidInputError, TooFewNeighborsError
from .kernels import interface as KI
from .kernels import stencil as KS
from .neighbors import NeighborList
from .operators.base import Operator
from .operators.gfdm import OperatorGFDM
from .operators.sph import SPH_KERNELS, OperatorSPH
from .runtime import launch, scalar

__all__ = ["InterfaceGeometry", "METHODS", "phase_contour_2d"]

METHODS = ("operator", "adami")


class InterfaceGeometry:
    """Colour, normals, band, curvature and CSF of phase ``phase`` on a particle set.

    Args:
        neighbors: the :class:`NeighborList`; its radius is the support of every sum.
        operator: an :class:`Operator` on ``neighbors`` built with ``"gradient"`` (method
            ``"operator"``); default a first-order (linear basis) :class:`OperatorGFDM` gradient.
        phase: the phase id k whose colour is used; default the largest id present. The set must
            carry at least two phases.
        method: ``"operator"`` or ``"adami"`` (see the module docstring).
        smooth: how many times to Shepard-smooth the colour before its gradient (0: the sharp
            colour; True counts as 1). Default 1 (measured on the circle at support 3 h, R/h = 10:
            band RMS curvature error 0.67 against 1.03 with the sharp colour).
        smooth_curvature: passes of the ``W_ij |grad C_j|``-weighted average of the curvature over
            the particles that have one (0: none).
        threshold: normals are valid where ``|grad C| h > threshold`` [-] (h: the set's spacing;
            0.01 is the value of PySPH's ``AdamiColorGradient``, after Morris 2000's reliable-normal
            test).
        kernel: SPH kernel of the smoothing and of ``"adami"``: ``"wendland"``, ``"cubic"``, ``"gaussian"``.
        density: ``"adami"`` only: ``{phase id: rho}`` [kg/m^3] for the density-weighted pair colour
            ``Ct_ij``; default equal densities (``Ct_ij = (C_i + C_j) / 2``).
        present: the phase ids of the whole set (a decomposed rank's part may carry one of them);
            default those the particles carry.

    ``halo`` (attribute, default None): ``halo(arrays)`` refreshes the halo rows of ``arrays`` from
    their owners (a decomposed rank's model sets it); :meth:`_compute` calls it after each
    neighbour pass whose result a later pass reads at the neighbours (each smoothing of the
    colour, its gradient, the curvature), so every owned row sees the single-domain values.

    Buffers (internal order, after :meth:`_compute`): ``c`` (colour, smoothed if asked),
    ``grad`` (``vec3``, [1/m]), ``n`` (``vec3``), ``valid``, ``band`` (int32 0/1), ``kappa`` [1/m],
    ``status`` (1 where the curvature could not be solved), ``flags``.
    """

    def __init__(self, neighbors: NeighborList, operator: Operator | None = None, *, phase: int | None = None,
                 method: str = "operator", smooth: int = 1, threshold: float = 0.01, kernel: str = "wendland",
                 density: dict | None = None, smooth_curvature: int = 0, present=None):
        if not isinstance(neighbors, NeighborList):
            raise InvalidInputError(f"neighbors must be a NeighborList, got {type(neighbors).__name__}")
        if method not in METHODS:
            raise InvalidInputError(f"interface method must be one of {', '.join(METHODS)}, got {method!r}")
        if kernel not in SPH_KERNELS:
            raise InvalidInputError(f"interface kernel must be one of {', '.join(SPH_KERNELS)}, got {kernel!r}")
        if isinstance(threshold, bool) or not isinstance(threshold, (int, float, np.integer, np.floating)) \
                or not 0 < threshold < 1:
            raise InvalidInputError(f"interface threshold (|grad C| h) must be a number in (0, 1), got {threshold!r}")
        self.neighbors, self.particles = neighbors, neighbors.particles
        p = self.particles
        if isinstance(smooth, (bool, np.bool_)):
            smooth = int(smooth)
        if not isinstance(smooth, (int, np.integer)) or not 0 <= smooth <= 8:
            raise InvalidInputError(f"interface smooth (Shepard passes) must be an integer 0-8, got {smooth!r}")
        if isinstance(smooth_curvature, bool) or not isinstance(smooth_curvature, (int, np.integer)) \
                or not 0 <= smooth_curvature <= 8:
            raise InvalidInputError(f"interface smooth_curvature (passes) must be an integer 0-8, got {smooth_curvature!r}")
        self.smooth_curvature = int(smooth_curvature)
        self.dim, self.method, self.smooth, self.threshold = p.dim, method, int(smooth), float(threshold)
        self.kernel = kernel
        present = np.unique(p.phase.numpy() if present is None else np.asarray(present, dtype=np.int64))
        if present.size < 2:
            raise InvalidInputError(f"phase: the particles carry one phase ({present.tolist()}); an interface needs "
                                    "at least two phases")
        self.phase = int(present[-1]) if phase is None else phase
        if isinstance(self.phase, bool) or not isinstance(self.phase, (int, np.integer)) or self.phase not in present:
            raise InvalidInputError(f"phase = {phase!r} is not among the particles' phases {present.tolist()}")
        self.phase = int(self.phase)
        if method == "operator":
            if operator is None:
                # linear basis: a quadratic fit of the colour's step overshoots at the band's edge
                # (measured: reversed normals there at a support of 4 h)
                operator = OperatorGFDM(neighbors, ("gradient",), order=1)
            if not isinstance(operator, Operator) or operator.neighbors is not neighbors:
                raise InvalidInputError("operator must be an Operator built on the same NeighborList")
            operator._col(KS.GRAD_X, "gradient")  # raises if it was built without gradients
        self.operator = operator
        self._smoother = OperatorSPH(neighbors, ("value",), kernel=kernel) if self.smooth else None
        self._rho, self._rho_order = None, None
        if density is not None:
            if method != "adami":
                raise InvalidInputError("density is used by method='adami' only")
            if not isinstance(density, dict) or any(k not in density for k in present.tolist()):
                raise InvalidInputError(f"density must map every phase id {present.tolist()} to a density, got {density!r}")
            for k, v in density.items():
                if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                    raise InvalidInputError(f"density[{k}] must be a finite number > 0, got {v!r}")
            self._density = {int(k): float(v) for k, v in density.items()}
        else:
            self._density = None
        dev, s, v3 = p.device, p.dtype, p.x.dtype
        n = p.n
        self.c = wp.zeros(n, dtype=s, device=dev)
        self._c_raw = wp.zeros(n, dtype=s, device=dev)
        self.grad = wp.zeros(n, dtype=v3, device=dev)
        self.n = wp.zeros(n, dtype=v3, device=dev)
        self.valid = wp.zeros(n, dtype=wp.int32, device=dev)
        self.band = wp.zeros(n, dtype=wp.int32, device=dev)
        self.kappa = wp.zeros(n, dtype=s, device=dev)
        self._kappa_tmp = wp.zeros(n, dtype=s, device=dev) if self.smooth_curvature else None
        self.status = wp.zeros(n, dtype=wp.int32, device=dev)
        self.flags = wp.zeros(1, dtype=wp.int32, device=dev)
        self.force = None
        self.halo = None

    # ------------------------------------------------------------------ internal order (models)
    def _period(self):
        return wp.types.vector(3, self.particles.dtype)(*self.particles.domain.period3())

    def _densities(self) -> wp.array:
        p = self.particles
        if self._rho is None or self._rho.shape[0] != p.n or self._rho_order != p.order:
            ph = p.phase.numpy()
            rho = np.ones(p.n) if self._density is None else np.vectorize(self._density.get)(ph).astype(np.float64)
            self._rho, self._rho_order = wp.array(rho, dtype=p.dtype, device=p.device), p.order
        return self._rho

    def _compute(self) -> None:
        """Colour, gradient, normals, band and curvature into the buffers (internal order, no host
        sync; the operators must be up to date: a moving model calls their ``update()`` first)."""
        p, nl = self.particles, self.neighbors
        dev, s = p.device, p.dtype
        period, support = self._period(), scalar(s, nl.radius)
        launch(KI.colour_of_phase, p.n, [p.phase, self.phase, self._c_raw], dev)
        src, dst = self._c_raw, self.c  # ping-pong: the last pass writes self.c
        if self.smooth % 2 == 0:
            src, dst = self.c, self._c_raw
            wp.copy(self.c, self._c_raw)
        halo = self.halo or (lambda arrays: None)
        for _ in range(self.smooth):
            self._smoother._apply(src, KS.VALUE, dst)
            halo([dst])
            src, dst = dst, src
        c = self.c
        kid = SPH_KERNELS[self.kernel]
        if self.method == "operator":
            self.operator._gradient(c, self.grad)
        else:
            launch(KI.colour_gradient_adami, p.n, [nl.offsets, nl.indices, p.x, period, support, kid, self.dim, c,
                                                   p.volume, self._densities(), self.grad], dev)
        halo([self.grad])  # (the normals are pointwise: right on the halo once grad is)
        launch(KI.normals_from_gradient, p.n, [self.grad, scalar(s, self.threshold / p.spacing), self.n, self.valid],
               dev)
        launch(KI.interface_band, p.n, [nl.offsets, nl.indices, p.x, period, support, c, self.band], dev)
        self._curvature()

    def _curvature(self) -> None:
        """``kappa = -div n`` on the band from the normals in ``n`` / ``valid`` (internal order)."""
        p, nl = self.particles, self.neighbors
        dev, period, support = p.device, self._period(), scalar(p.dtype, nl.radius)
        if self.method == "operator":
            op = self.operator
            offsets, slice_ptr, indices, W = op.rows()
            launch(KI.curvature_operator, p.n, [offsets, slice_ptr, indices, W, op._col(KS.GRAD_X, "gradient"),
                                                self.dim, p.x, period, self.n, self.valid, self.band, self.kappa,
                                                self.status, self.flags], dev)
        else:
            launch(KI.curvature_adami, p.n, [nl.offsets, nl.indices, p.x, period, support, SPH_KERNELS[self.kernel],
                                             self.dim, p.volume,
                                             self.n, self.valid, self.band, self.kappa, self.status, self.flags], dev)
        if self.halo is not None:
            if self.smooth_curvature:  # (its pass reads the neighbours' band, not refreshed)
                raise InvalidInputError("interface smooth_curvature with a halo (a decomposed set) is not supported")
            self.halo([self.kappa])
        for _ in range(self.smooth_curvature):
            launch(KI.smooth_curvature, p.n, [nl.offsets, nl.indices, p.x, period, support, SPH_KERNELS[self.kernel],
                                              self.dim, self.grad, self.valid, self.band, self.kappa, self._kappa_tmp],
                   dev)
            wp.copy(self.kappa, self._kappa_tmp)

    def _csf(self, sigma: float, out: wp.array | None = None) -> wp.array:
        """CSF ``sigma kappa grad C`` [N/m^3] from the last :meth:`_compute` (``vec3``, internal order)."""
        p = self.particles
        sigma = _sigma(sigma)
        if out is None:
            if self.force is None or self.force.shape[0] != p.n:
                self.force = wp.zeros(p.n, dtype=p.x.dtype, device=p.device)
            out = self.force
        launch(KI.csf_force, p.n, [scalar(p.dtype, sigma), self.kappa, self.grad, out], p.device)
        return out

    def check(self) -> None:
        """Read the flags (one host sync): :class:`TooFewNeighborsError` naming the band particles
        whose curvature could not be solved (fewer than ``dim`` neighbours with a valid normal, or
        all of them on one line/plane)."""
        if not int(self.flags.numpy()[0]):
            return
        p = self.particles
        bad = np.flatnonzero(self.status.numpy())
        orig = np.sort(p.perm[bad])
        raise TooFewNeighborsError(
            f"interface curvature of {bad.size} band particles cannot be solved: too few neighbours with a valid "
            f"normal (|grad C| h > {self.threshold:g}) within the support radius {self.neighbors.radius:.6g}, or all "
            f"on one line/plane; original indices: {', '.join(map(str, orig[:20]))}{' ...' if bad.size > 20 else ''}; "
            "use a larger support radius or a smaller threshold",
            particles=orig, required=self.dim)

    # ------------------------------------------------------------------ public (caller's order)
    def _refresh(self) -> None:
        for op in (self.operator, self._smoother):
            if op is not None:
                op.update()
        self.flags.zero_()
        self._compute()
        self.check()

    def compute(self, sigma: float | None = None) -> dict:
        """Every interface quantity as NumPy in the caller's order: ``colour`` (N,), ``gradient``
        (N, dim) [1/m], ``normals`` (N, dim), ``valid`` and ``band`` (N,) bool, ``curvature`` (N,)
        [1/m], and with ``sigma`` [N/m] the CSF ``force`` (N, dim) [N/m^3]."""
        if sigma is not None:
            sigma = _sigma(sigma)
        self._refresh()
        p = self.particles
        out = {"colour": p.to_user(self.c, True), "gradient": p.to_user(self.grad, True),
               "normals": p.to_user(self.n, True), "valid": p.to_user(self.valid, True).astype(bool),
               "band": p.to_user(self.band, True).astype(bool), "curvature": p.to_user(self.kappa, True)}
        if sigma is not None:
            out["force"] = p.to_user(self._csf(sigma), True)
        return out

    def curvature(self) -> np.ndarray:
        """Curvature ``-div n`` [1/m], (N,) NumPy in the caller's order (0 off the band)."""
        self._refresh()
        return self.particles.to_user(self.kappa, True)

    def normals(self) -> np.ndarray:
        """Unit normals into phase k, (N, dim) NumPy in the caller's order (0 where not valid)."""
        self._refresh()
        return self.particles.to_user(self.n, True)

    def csf(self, sigma: float) -> np.ndarray:
        """CSF force per unit volume ``sigma kappa grad C`` [N/m^3], (N, dim) NumPy, caller's order."""
        sigma = _sigma(sigma)
        self._refresh()
        return self.particles.to_user(self._csf(sigma), True)


def _sigma(sigma) -> float:
    if isinstance(sigma, bool) or not isinstance(sigma, (int, float, np.floating, np.integer)) \
            or not np.isfinite(sigma) or sigma < 0:
        raise InvalidInputError(f"sigma (surface tension coefficient) must be a finite number >= 0 [N/m], got {sigma!r}")
    return float(sigma)



def phase_contour_2d(x: np.ndarray, inside: np.ndarray, lo, hi, spacing: float, radius: float,
                     level: float = 0.5) -> tuple[float, float]:
    """Perimeter [m] and enclosed area [m^2] of a 2D phase's interface: the ``level`` contour of
    its colour (``inside``, (N,) 0/1) Shepard-smoothed onto a grid of ``spacing`` over
    ``[lo, hi]`` (Wendland C2 of ``radius``), traced by marching squares (segments between the
    linear crossings of the cell edges; the area from the inside polygon of each cell). NumPy on
    the host: a diagnostic, once per frame. Circularity is ``2 sqrt(pi A) / P``: the smoothing
    moves the contour by O(radius^2 / R), but the area and perimeter move together, so a circle
    stays at 1 to O(h^2) (a lattice disc of R = 10 h: 1.000 to 3 decimals)."""
    x = np.asarray(x, dtype=np.float64)[:, :2]
    c = np.asarray(inside, dtype=np.float64)
    lo, hi = np.asarray(lo, dtype=np.float64)[:2], np.asarray(hi, dtype=np.float64)[:2]
    n = np.maximum(np.ceil((hi - lo) / spacing).astype(int), 1) + 1
    g = (x - lo) / spacing
    base = np.floor(g).astype(int)
    r = int(np.ceil(radius / spacing))
    num, den = np.zeros(n), np.zeros(n)
    for a in range(-r, r + 2):
        for b in range(-r, r + 2):
            i, j = base[:, 0] + a, base[:, 1] + b
            ok = (i >= 0) & (i < n[0]) & (j >= 0) & (j < n[1])
            q = np.hypot(g[:, 0] - i, g[:, 1] - j) * spacing / radius
            w = np.where(ok & (q < 1), (1 - q) ** 4 * (1 + 4 * q), 0.0)
            np.add.at(num, (i[ok], j[ok]), (w * c)[ok])
            np.add.at(den, (i[ok], j[ok]), w[ok])
    f = np.where(den > 0, num / np.maximum(den, 1e-300), 0.0) - level
    # cell corners in counter-clockwise order: (0,0), (1,0), (1,1), (0,1)
    corners = [f[:-1, :-1], f[1:, :-1], f[1:, 1:], f[:-1, 1:]]
    offs = [(0, 0), (1, 0), (1, 1), (0, 1)]
    ii, jj = np.meshgrid(np.arange(n[0] - 1), np.arange(n[1] - 1), indexing="ij")
    verts, mask, cross = [], [], []
    for k in range(4):
        fa, fb = corners[k], corners[(k + 1) % 4]
        pa = np.stack([ii + offs[k][0], jj + offs[k][1]], -1).astype(np.float64)
        pb = np.stack([ii + offs[(k + 1) % 4][0], jj + offs[(k + 1) % 4][1]], -1).astype(np.float64)
        verts.append(pa)
        mask.append(fa > 0)
        t = np.clip(np.where(fa != fb, fa / np.where(fa != fb, fa - fb, 1.0), 0.5), 0.0, 1.0)
        pc = pa + t[..., None] * (pb - pa)
        xc = (fa > 0) != (fb > 0)
        verts.append(pc)
        mask.append(xc)
        cross.append((xc, pc))
    # perimeter: pair the edge crossings of each cell (4 crossings, a saddle: by the centre value)
    nx = sum(m.astype(int) for m, _ in cross)
    length = np.zeros(ii.shape)
    two = nx == 2
    pts = np.zeros(ii.shape + (2, 2))
    cnt = np.zeros(ii.shape, dtype=int)
    for m, pc in cross:
        sel = two & m
        for s in (0, 1):
            put = sel & (cnt == s)
            pts[put, s] = pc[put]
        cnt += sel.astype(int)
    length[two] = np.linalg.norm(pts[two, 0] - pts[two, 1], axis=-1)
    four = nx == 4
    if four.any():
        centre = sum(corners) / 4
        p = [pc[four] for _, pc in cross]
        join01 = (centre[four] > 0) == (corners[0][four] > 0)  # centre like corner 0: cut corners 1 and 3
        la = np.linalg.norm(p[0] - p[1], axis=-1) + np.linalg.norm(p[2] - p[3], axis=-1)
        lb = np.linalg.norm(p[3] - p[0], axis=-1) + np.linalg.norm(p[1] - p[2], axis=-1)
        length[four] = np.where(join01, la, lb)
    # area: the inside polygon of each cell (inside corners and crossings, in order; shoelace with
    # the left-out vertices filled by the last kept one, which adds no area)
    V = np.stack(verts, axis=-2)  # (cells..., 8, 2)
    M = np.stack(mask, axis=-1)
    last = V[..., 0, :].copy()
    for k in list(range(8)) * 2:  # two sweeps: the first fills from the last kept vertex cyclically
        keep = M[..., k]
        last = np.where(keep[..., None], V[..., k, :], last)
        V[..., k, :] = np.where(keep[..., None], V[..., k, :], last)
    xs, ys = V[..., 0], V[..., 1]
    area = 0.5 * (xs * np.roll(ys, -1, axis=-1) - np.roll(xs, -1, axis=-1) * ys).sum(axis=-1)
    area = np.where(M.any(axis=-1), area, 0.0)
    return float(length.sum() * spacing), float(area.sum() * spacing**2)
