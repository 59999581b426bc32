"""Incompressible Navier-Stokes on particles that move with the fluid (model ``lagrangian_ns``):
the projection of :mod:`pntwrks_warp.models.navier_stokes` in the Lagrangian frame, with GFDM
operators rebuilt where the particles are (the meshfree-Lagrangian ISPH of Cummins & Rudman 1999,
J. Comput. Phys. 152:584, and Lind et al. 2012, J. Comput. Phys. 231:1499, on GFDM stencils
rather than SPH sums).

Along a particle path ``dU/dt = -grad p + nu lap U + f`` with ``div U = 0``: the convective
term is the motion itself, so there is no advection term and no upwinding. One step of dt, in
Cummins & Rudman's order (predicted positions first):

1. the particles move to ``x* = x^n + dt U^n``; the neighbour lists are kept with the skin
   (``neighbors.skin``, rebuilt after skin/2 moves), every stencil whose point or a neighbour
   moved is rebuilt (:meth:`Operator.update`) and the pressure matrix is assembled there;
2. ``U* = U^n + dt sum_m b_m (nu lap U + f)^{n-m}`` (Adams-Bashforth on the particle values,
   material derivatives, ``time.order``), ``- dt grad p^n`` in the incremental form;
3. the pressure Poisson system on x*, solved warm-started from the last phi; ``U^{n+1} = U* -
   dt grad phi`` is divergence-free on the stencils of x*;
4. the corrector ``x^{n+1} = x* + dt/2 (U^{n+1} - U^n)`` (trapezoidal in all), plus the Fickian
   shift ``d = -A h V dt grad C`` (``physics.shift`` = A, V the velocity scale, ``grad C = sum_j
   V_j grad W_ij``; Lind et al. 2012) with the velocity and pressure carried to the shifted
   position by ``f += d . grad f`` (gradients on the stencils of ``x^n``). V, not the local
   speed as in Skillen et al. 2013's form: the particles cluster fastest at stagnation points,
   where the local speed is 0 (measured on the Taylor-Green saddles: stencils degenerate by
   t = 0.15 with the local speed); the stencils stay those of x* (O(dt^2) away) until the next
   predictor.

Projecting on the points where the velocity will be matters: projected on x^n and moved after
(the order tried first), U^{n+1} is divergence-free where the particles were, the pressure lags
the motion by a step, and the first step loses the pressure gradient altogether (measured: an
O(dt) velocity error in one step, 3.6 % at h = 1/16, and first-order convergence).

Points tagged ``interior`` move; boundary points (walls, with their ``[[boundary]]`` conditions
as in ``navier_stokes``) stay where they are. In a walled box the moving particles stop 0.5 h
from the planar walls and the shift's grad C sums the images of the moving neighbours behind
them (one layer of wall points alone leaves grad C pointing off the wall and the shift drove the
first rows onto it: Couette and Poiseuille start-ups blew up at step 16 at h = 1/30; with the
images, errors 3.8e-3 and 7.0e-4 of U to t = 0.5, as unshifted; the images count a wall point's
half cell whole). Free-surface tanks and several phases keep no images: with them the dam break
blew up at step 112 and the rising bubble at t = 0.9 (not investigated). Without shifting a Lagrangian lattice lines up
along the stagnation lines of a vortex flow and the stencils degenerate; with A = 1-10 the
points stay quasi-uniform.

Free-surface tanks (``physics.fluid_lo``/``fluid_hi``): the particles are the lattice of the
tank (the domain) inside the fluid block and the boundary points of the walled sides
(``physics.walls``), which take the velocity conditions of ``[[boundary]]``. Before each
pressure solve every point is classified (kernel ``free_surface``): the position divergence
``div r = -sum_j V_j r_ij W'(r_ij)`` (about dim inside a fluid) is summed over the moving
neighbours, the wetted wall points and the images of the moving neighbours in the planar walls
(which fill the space behind a wall as fluid would); below ``physics.surface_threshold`` (1.5
in 2D, 2.4 in 3D; Lee et al. 2008, J. Comput. Phys. 227:8417; 1.7 in the dam break scene), or where a stencil could not be
solved (a drop, a dry wall: the operator flags it instead of refusing), the point gets a
Dirichlet row p = 0. A constant body force f is carried by the pressure: the model solves for
``p - f . x`` (so a wall's Neumann row stays homogeneous and a fluid at rest is exactly
hydrostatic; measured 8e-4 of g H at h = H/10), outputs ``p``, and applies f directly to
points without a stencil. Dry wall points continue the fluid's pressure (a Shepard average),
so the stencils of the fluid beside them see no kink. A moving particle stops 0.5 h from a
planar wall, with its velocity into the wall removed, and particles closer than 0.5 h are moved
apart; the values are Taylor-corrected for the Fickian part of the shift only (that collision
correction repairs positions, it carries no field: corrected too, a colliding pair at the thin
surge front fed its own velocity gradient and blew up). The pressure rows of the moving points
take the SPH Laplacian with a free surface (``physics.pressure_laplacian``, kernel
``sph_laplacian_weights``): positive weights make them an M-matrix on the lopsided stencils near
the surface. Status: still water is verified (tests); the 2D dam break
(``benchmarks/bench_lagrangian_dam_break.py``) now reaches the far wall at a = 10 h and 20 h,
its front 0.3-0.56 a ahead of Martin & Moyce (the WCSPH model: 0.26 a), but the fluid gains
3-8 % energy on the way (the GFDM gradient and divergence are not adjoint, so the pressure does
work) and the impact at the far wall still blows up, so no dam-break scene ships yet.

Temperature and species (``physics.energy``, ``physics.species``, as in ``navier_stokes``) are
carried by the particles: their equations keep the diffusion and the sources only (``advect =
False``), the shift Taylor-corrects them like the velocity, and Boussinesq buoyancy acts as in the
Eulerian model. Measured: a species started as the Taylor-Green stream function decays exactly
as exp(-8 pi^2 D t) along the paths; error 2.5e-2 at h = 1/16 and 5.3e-3 at 1/32 to t = 1.

Several phases (``physics.densities``, one density per phase id, the particles' ``phase`` from
``[[phases]]``; issue 24). The pressure is then the pressure [Pa], the projection
variable-density, ``div(grad p / rho) = div U* / dt``, and its rows on the moving points are the
pairwise SPH form ``sum_j 2 V_j beta_ij (p_j - p_i) |W'_ij| / r_ij`` (kernels
``sph_laplacian_weights`` then ``pairwise_density_weights``; Cummins & Rudman 1999, Shao 2012)
with ``beta_ij = 2 / (rho_i + rho_j)``: the inverse of the pair's arithmetic mean density (which
is the harmonic mean of ``1/rho_i`` and ``1/rho_j``), the choice that keeps the heavy phase's
small ``1/rho`` from being swamped by the light one's across the interface, as in the
flux-continuous discretisations of ``div(grad p / rho)``. ``physics.pair_density = 'harmonic'``
(``beta_ij = (1 / rho_i + 1 / rho_j) / 2``, the body force's pair density ``2 rho_i rho_j / (rho_i
+ rho_j)``) is worse, measured at h = 1/20: case 1's max V_c, y_c(3) +35.3, +16.2 % (against
+13.6, +6.9 %); case 2's bubble rose 50 % too fast (V_c 0.354 at t = 0.57, TP2D about 0.24) and
its skirts passed 1.7 m/s by t = 0.91 (stopped). The velocity correction
(``physics.pressure_gradient``) is ``U_i -= dt sum_j a_ij beta_ij (p_j - p_i)`` with the
operator's gradient weights a_ij and the same beta_ij ('pairwise', default), or ``dt (grad
p)_i / rho_i`` ('local'). With one density both are the single-fluid correction over rho; a scene
without ``physics.densities`` takes none of this (its runs are bit-identical to before).
Viscosity: one kinematic ``nu`` for all phases (the dynamic viscosity is ``rho_k nu``), or
``physics.viscosities``, a dynamic viscosity mu_k [Pa s] per phase: the term ``(1 / rho_i) sum_j
L_ij mu_ij (U_j - U_i)`` (kernel ``viscous_pairwise``, the operator's Laplacian weights L) with the
harmonic pair mean ``mu_ij = 2 mu_i mu_j / (mu_i + mu_j)``, which is ``nu_k lap U`` inside a phase
and ``div(mu grad U) / rho`` across the interface (the transpose part of the stress is left out).
Harmonic, as the pressure's pair coefficient, because it keeps the shear stress continuous:
measured on the exact two-layer Couette profile (mu 0.02 / 0.1, h = 1/20), the interface rows'
residual is 0.107 of one row's flux with the harmonic mean and 0.74 with the arithmetic one
(``tests/test_two_phase.py``). The viscous rate of the time step takes the largest ``mu_kl /
rho_k`` over the phases present. A body force ``physics.force`` with several densities goes into
the projection like the surface tension: the model's pressure is ``p - rho_0 f . x`` (phase 0's
hydrostatic taken out, added back in the output) and each pair carries ``g_ij = (rho_ij - rho_0)
f . x_ji`` (``rho_ij = (rho_i + rho_j) / 2``, kernel ``gravity_jump``) in the right-hand side and
the correction, as ``s_ij`` (balanced); applied as an explicit force instead, its jump at the
interface entered only through div U*, whose GFDM divergence does not match the pairwise
pressure Laplacian, and the rising bubble accelerated at nearly the free buoyancy (6 m/s^2
instead of about 0.5). With several phases in a walled box the moving particles stop 0.5 h from
the walls, as in the free-surface tanks.

Interface-preserving shift (``physics.shift_interface``, where two phase ids are present): where
a particle's smoothed colour is in (0.2, 0.8) (about 1 h from the interface; ``SHIFT_BAND``) the
Fickian shift loses its component along the interface normal where that points towards the
interface ('away', default), or both ways ('tangential'); kernel ``tangential_shift``, on the
interface geometry of the surface tension (or one of its own). Measured
(``benchmarks/bench_interface_shift.py``, ``benchmarks/results/interface_shift_cpu.json``): the
width of the band where the smoothed colour is in (0.05, 0.95), over the 0.5 contour's perimeter,
and the stray particles (on the other phase's side of that contour), rising bubble near t = 3
(the last sample): h = 1/30 'away' 2.61 h and 4 strays, 'full' 2.85 h and 4, 'tangential' 3.46 h and 16 (2.57 h
and 0 at the start); h = 1/20 'away' 3.13 h and 8, 'full' 3.16 h and 12, 'tangential' 3.59 h
and 16 (2.72 h, 4 at the start). 'tangential' is worse than no restriction: without any normal
shift the normal compression at the bubble's top and rear builds up and squeezes particles
across (strays from t = 0.6 at 1/30, against t = 1.5 with 'full'); over the whole mixed band (3 h
either side) it blew up at h = 1/30 and 1/40 (rear particles 0.5 h apart). The static droplet
(R/h = 5, t = 2, V = 0.1 m/s) does not mix in any mode (no strays, width 2.58-2.59 h).

Benchmark quantities of the highest phase id (centroid, mean velocity, area, 2D circularity from
the marching-squares contour of its smoothed colour) are in the diagnostics of every frame
(:meth:`ModelLagrangianNS.phase_diagnostics`); the rising bubble of Hysing et al. 2009 case 1 is
the scene ``rising_bubble`` (``benchmarks/bench_rising_bubble.py``,
``benchmarks/results/rising_bubble_cpu.json``): relative errors of max V_c, y_c(3) and min
circularity against TP2D (1/h = 320) at h = 1/20, 1/30, 1/40, 1/60: +13.6, +6.9, -3.6 %; +5.6,
+3.5, -2.2 %; +5.0, +1.7, -3.1 %; +4.3, +0.4, -4.2 % (81 s, 73 s, 241 s, 1195 s on the 2-core CPU,
shared). The centroid converges, the rise velocity slowly; the circularity does not: the bubble
deforms more than the reference's as h falls (its contour measure alone reads 0.35 % low on a
lattice disc at support 4 h; the viscous term's missing transpose part is a suspect, not checked). The lattice disc of the start is 0.0044 off-centre (the
lattice points at r = R on one side), so the bubble drifts 0.005 in x by t = 0.3. Case 2 (density
ratio 1000, viscosity ratio 100) is the scene ``rising_bubble_case2`` (velocity scale 0.75: with 0.5
the skirts passed twice it at t = 2.28, h = 1/20), against the digitised TP2D curves (no circularity
reference; ``benchmarks/results/rising_bubble_case2_cpu.json``): first V_c maximum, second, y_c(3)
at h = 1/20 +1.7, +32.5, +6.6 %; 1/30 -1.4, +20.2, -0.6 %; 1/40 -3.1, +14.5, -2.4 % (150 s, 1080 s,
1299 s, loaded CPU). The early rise (t <= 1) is within 7 % at 1/20 and 1/30, y_c(t) within 2.4 % to
t = 3 at 1/30 and 1/40; V_c after t = 1 is noisy (+-0.02 m/s oscillations) and its second maximum
high. Its dt is the explicit viscous limit (largest mu_kl / rho_k =
0.198 m^2/s: 6.3e-3 s at 1/20, 11x case 1's; the implicit viscous step lifts it: below). The 3D counterpart of case 1 (Adelsberger et al.
2014, test case 1: a ball of R = 0.25 in a 1 x 1 x 2 box, no-slip walls) is the scene
``rising_bubble_3d``, on the same code path (the curvature, surface tension, body-force jumps and
variable-density system are dimension-general; 3D sphericity from the marching-cubes surface),
against the DROPS and NaSt3DGPF series (``benchmarks/results/rising_bubble_3d_cpu.json``): max V_c
and z_c(3) at 1/h = 8, 12, 16, 20 (R/h = 2-5) +71.1, +9.6 %; +48.4, +14.9 %; +17.1, +2.9 %; +10.4,
+2.5 % (191, 531, 511, 902 s, shared CPU); the early rise (t <= 0.3) within 6.3 % from 1/12; the coarse
bubbles stretch upward and re-accelerate after t ~ 1, as the 2D scene does at the same R/h, worse
there (benchmarks/NOTES.md).

The phases come from ``[[phases]]`` regions or ``physics.phase_expression`` (an expression of x,
y, z evaluated on every point, walls included). The single-mode Rayleigh-Taylor instability of He
et al. 1999 (At 0.5, Re 256) is the scene ``rayleigh_taylor_he1999``
(``benchmarks/bench_rayleigh_taylor.py``, ``benchmarks/results/rayleigh_taylor_cpu.json``):
bubble front and spike tip within 0.051 W of the reference to t* = 3 at 1/h = 16 and 32 (0.13 at
24); later, at 1/h = 16 and 24, the bubble stalls (a heavy finger pierces its flattened cap,
seeded by the particle disorder) and the spike runs ahead; at 1/h = 32 the largest errors to t* = 5
are 0.16 W (bubble, slow) and 0.11 W (spike, behind) (benchmarks/NOTES.md).

Surface tension (``physics.sigma``, the interface of the highest phase id against the others,
:class:`~pntwrks_warp.interface.InterfaceGeometry`: smoothed colour C, GFDM normals, curvature
kappa). ``physics.surface_force = 'balanced'`` (default) puts it in the projection as the pair
pressure difference ``s_ij = sigma kappa_ij (C_j - C_i)`` (kappa_ij the pair's mean curvature):
the rows become ``sum_j W_ij (p_j - p_i - s_ij) = div U* / dt`` and the correction subtracts
``a_ij beta_ij (p_j - p_i - s_ij)`` (kernels ``surface_pressure_source``,
``subtract_gradient_rho``), the balanced-force idea of Francois et al. 2006 (J. Comput. Phys.
213:141): where kappa is constant, ``p = sigma kappa C`` makes every pair term vanish, so a
circle's Laplace pressure is an exact rest state and only the curvature's noise drives a current.
``'csf'`` adds ``sigma kappa grad C / rho_i`` (Brackbill et al. 1992) to the momentum right-hand
side instead. Measured on the static droplet (``benchmarks/bench_static_droplet.py``,
``benchmarks/results/static_droplet_cpu.json``; R = 0.25, sigma = 1, nu = 0.01, t = 0.25, lattice):
jump error against sigma / R with balanced + pairwise at R/h = 5, 10, 20: ratio 1 +7.6, +1.5,
+0.8 %; ratio 10 +7.5, +1.6, +0.3 %; Ca = mu_0 max|U| / sigma 6e-4 to 1.3e-3 throughout, the
particles within 1.5 h of their start. Ratio 1000 runs but does not converge: +0.9, +30, -11 %,
the particles 2.6 h away at R/h = 20. At ratio 10 the 'local' correction gives +1.2 % at R/h
= 10 but moves the particles twice as far (1.0 h against 0.47 h, Ca 8.4e-4 against 6.9e-4) and
blows up at ratio 1000 by step 3; the CSF form fails at R/h = 10 already at ratio 10 (with either
correction the interface particles scatter: its force is not the projection's discrete
gradient), hence the defaults. The time step is limited
by :func:`pntwrks_warp.stability.capillary_dt` (``rho_avg`` of the two lightest phases present;
0.9 of it by default; a ``time.dt`` beyond is refused, naming it). Not done: a free surface with
several phases. The shift is proportional to the velocity scale, so it is 0 in a flow at rest
without ``physics.velocity_scale``.

Semi-implicit viscosity (``physics.viscosity = 'implicit'``, or ``'auto'``: implicit where the
explicit limit is below 1/10 of the implicit one; as ``navier_stokes``): step 2 becomes, per velocity
component, ``(I - theta dt V) U* = U^n + dt sum_m b_m f^{n-m} + (1 - theta) dt V U^n`` with the
boundary rows of the velocity (no-slip, moving-lid and free-slip walls as on fixed points), then the
projection of step 3 as before. V is the viscous operator on the stencils of x* (``nu L``, or with
``physics.viscosities`` the pairwise rows ``(1 / rho_i) sum_j L_ij mu_ij (U_j - U_i)``, kernel
``pairwise_viscosity_weights``), so its matrix is assembled every step (the pressure's is too),
float64, solved by Jacobi-BiCGSTAB warm-started from U^n to ``physics.viscous_tol`` on the true
residual (:meth:`ModelNavierStokes._viscous_solve`). The viscous rate leaves the time-step limit
(the CFL and capillary limits remain). Measured (``tests/test_lagrangian_implicit_viscosity.py``):
the Poiseuille start-up on moving particles (h = 1/30, t = 0.5) against the series 6.9e-4 at
Crank-Nicolson's own dt and 6.7e-4 at 7.5x the explicit limit, as the explicit step's 6.7e-4; temporal
slopes 2.03-2.08 (theta = 0.5) and 0.98-0.99 (theta = 1); the two-layer Couette profile (mu 0.02 /
0.1) reached with theta = 1 at 67x the viscous rate's limit as the explicit operator's steady
state. Not with a free surface (the viscous rows of lopsided and failed surface stencils are not
verified) nor decomposed (:func:`~pntwrks_warp.decomposed_lagrangian.check_lagrangian`).
On the rising bubble's case 2 at h = 1/20 (``benchmarks/NOTES.md``,
``benchmarks/results/rising_bubble_case2_implicit_cpu.json``) the step then has the CFL limit,
0.015 s (2.4x the explicit 6.3e-3): at the explicit dt the implicit run tracks the explicit one
to t = 2 (V_c within 4.4 %, y_c within 0.006 m), errors +1.9, +45.3, +9.8 % (first V_c maximum,
second, y_c(3); explicit +1.7, +32.5, +6.6 %); at dt 0.01 +6.7, +38.2, +10.3 %; from dt 0.0125 on
(theta 0.5 and 1) the speed watch stops it in the thinning skirts at t = 2.0-2.6, so there the
particle motion, not the viscous term, limits the step.

The particles are never reordered (the state and its Adams-Bashforth history are kept in the
order of the start), and their volumes stay ``h^dim`` (incompressible).

Time step: as ``navier_stokes`` (viscous rate from the Laplacian's spectral radius measured at the
start, none with the implicit viscous step; CFL from the velocity scale: here it bounds how far a
particle moves in a step, ``time.cfl`` of the spacing, which keeps the skin test and the Taylor
corrections small).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
import warp as wp

from ..config import from_dict, spec
from ..geometry import Box, generate
from ..particles import Domain, ParticleSet
from ..errors import InvalidSceneError, OutputError, StabilityError, TooFewNeighborsError
from ..kernels import navier_stokes as KN
from ..runtime import launch
from .navier_stokes import _DIRICHLET, ModelNavierStokes, NavierStokesParams

__all__ = ["LagrangianNSParams", "ModelLagrangianNS"]


SIDES = ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax")
# div r below which a point is on the free surface (Lee et al. 2008). On the 2D lattice (support
# 3.1 h) the top row has 1.23, the second 1.80, the bulk 1.99. A violent flow wants more (the dam
# break scene takes 1.7: the partly exposed points of its disordered surface, as interior rows,
# made it gain 3-8 % energy and run 0.3-0.5 a ahead), a fluid at rest less (still water blows up at
# 1.65 and 1.7: second-row points flip between the two kinds).
SURFACE_THRESHOLD = {2: 1.5, 3: 2.4}
WALL_GAP = 0.5  # closest a moving particle comes to a planar tank wall [h]
COLLISION = 0.5  # with a free surface, particles closer than this [h] are moved apart
# the interface-preserving shift acts where the smoothed colour is in (SHIFT_BAND, 1 - SHIFT_BAND),
# about 1 h either side of the interface. 'tangential' over the whole mixed band (0, 1), 3 h either
# side, blew the rising bubble up at h = 1/30 and 1/40 by t = 1: its rear's particles, not shifted
# along the normal, were squeezed to 0.5 h apart; with 0.2 and 0.35 it ran on (measured to t = 1.2)
SHIFT_BAND = 0.2


@dataclass
class LagrangianNSParams(NavierStokesParams):
    upwind: float = spec(0.0, min=0.0, max=0.0, doc="must be 0: on moving particles there is no advection term to "
                         "stabilise")
    fluid_lo: Optional[list[float]] = spec(None, length=(2, 3), doc="lower corner of the fluid block in the tank "  # noqa: UP045
                                           "(domain) [m]; with fluid_lo/fluid_hi the particles are that block and the "
                                           "tank's wall points, and the fluid has a free surface")
    fluid_hi: Optional[list[float]] = spec(None, length=(2, 3), doc="upper corner of the fluid block [m]")  # noqa: UP045
    walls: Optional[list[str]] = spec(None, doc="tank sides with wall points (xmin, xmax, ymin, ymax, zmin, zmax); "  # noqa: UP045
                                      "default every non-periodic side but the top, the one physics.force points away "
                                      "from")
    surface_threshold: Optional[float] = spec(None, gt=0.0, doc="free surface where div r = -sum_j V_j r_ij W'(r_ij) "  # noqa: UP045
                                              "(about dim inside the fluid, wall images included) is below it; default "
                                              "1.5 in 2D, 2.4 in 3D (Lee et al. 2008); violent 2D flows want 1.7 (the "
                                              "dam break scene), a fluid at rest not (its second row flips)")
    pressure_laplacian: str = spec("auto", choices=("auto", "gfdm", "sph"), doc="Laplacian of the pressure "
                                   "system on the moving points: 'gfdm' (the operator's, second order), 'sph' (the "
                                   "SPH form of Morris et al. 1997: positive weights, an M-matrix on any "
                                   "neighbourhood, first order on disordered points); 'auto': sph with a free "
                                   "surface, gfdm otherwise")
    shift: float = spec(4.0, min=0.0, max=20.0, doc="A of the Fickian particle shift d = -A h V dt grad C (Lind et "
                        "al. 2012; V the velocity scale), at most 0.2 h a step; 0: off [-]")
    shift_interface: str = spec("away", choices=("away", "tangential", "full"), doc="the shift near the "
                                "interface with several phases (physics.densities, two phase ids present), where a "
                                "particle's smoothed colour is in (0.2, 0.8) (about 1 h from it): 'away' drops the "
                                "shift's component along the interface normal where it points towards the interface "
                                "(particles slide along it or move into their own phase, never across), 'tangential' "
                                "drops the normal component both ways, 'full' shifts as one fluid (measured mixing of "
                                "the three: module docstring)")
    densities: Optional[list[float]] = spec(None, gt=0.0, doc="density rho_k [kg/m^3] of each phase k = 0, 1, ... "  # noqa: UP045
                                            "(the particles' phase ids, [[phases]]); with it the projection is "
                                            "variable-density, div(grad p / rho) = div U* / dt with the pair "
                                            "coefficient 2 / (rho_i + rho_j), and pressure is in Pa (module docstring); "
                                            "default: one fluid, kinematic pressure [m^2/s^2]")
    pressure_gradient: str = spec("pairwise", choices=("pairwise", "local"), doc="velocity correction with "
                                  "physics.densities: 'local' U -= dt (grad p)_i / rho_i (the operator's gradient), "
                                  "'pairwise' U -= dt sum_j a_ij (p_j - p_i) 2 / (rho_i + rho_j) (the pressure "
                                  "system's pair coefficient)")
    pair_density: str = spec("arithmetic", choices=("arithmetic", "harmonic"), doc="pair density rho_ij of two "
                             "particles with physics.densities, whose inverse is the pressure system's and the "
                             "correction's pair coefficient beta_ij and which weights the body force's pair jump: "
                             "'arithmetic' (rho_i + rho_j) / 2, 'harmonic' 2 rho_i rho_j / (rho_i + rho_j) "
                             "(beta_ij the mean of 1 / rho_i and 1 / rho_j; measured on the rising bubble: module "
                             "docstring)")
    viscosities: Optional[list[float]] = spec(None, min=0.0, doc="dynamic viscosity mu_k [Pa s] of each phase k = "  # noqa: UP045
                                              "0, 1, ... (needs physics.densities; replaces nu, which must then stay "
                                              "at its default): the viscous term (1 / rho_i) sum_j L_ij mu_ij (U_j - "
                                              "U_i) with the operator's Laplacian weights L_ij and the harmonic mean "
                                              "mu_ij = 2 mu_i mu_j / (mu_i + mu_j) of the pair (the flux-continuous "
                                              "choice, as the pressure's pair coefficient; inside a phase nu_k lap U); "
                                              "default: one kinematic nu for all phases")
    phase_expression: Optional[str] = spec(None, doc="the phase id of each point as an expression of x, y, z "  # noqa: UP045
                                           "(rounded to the nearest integer; needs physics.densities), e.g. "
                                           "'where(y > 2 + 0.1*cos(2*pi*x), 1, 0)' for a wavy interface; replaces "
                                           "[[phases]]. Wall points take it too (the pair densities of the wall rows)")
    sigma: float = spec(0.0, min=0.0, doc="surface tension coefficient sigma [N/m] of the interface of the highest "
                        "phase id against the others (needs physics.densities and two phases): the force of "
                        "physics.surface_force, and the capillary time-step limit sqrt(rho_avg h^3 / (2 pi sigma)) "
                        "(Brackbill et al. 1992); 0: none")
    surface_force: str = spec("balanced", choices=("balanced", "csf"), doc="discrete form of the surface tension: "
                              "'balanced' the pressure difference sigma kappa_ij (C_j - C_i) of each pair inside the "
                              "projection (the balanced-force form of Francois et al. 2006: a circle's Laplace "
                              "pressure is an exact rest state), 'csf' the force sigma kappa grad C / rho_i in the "
                              "momentum equation (module docstring)")


def _params(scene) -> LagrangianNSParams:
    return from_dict(LagrangianNSParams, scene.physics or {}, "physics")


def _walled_sides(scene, prm) -> list[str]:
    """``physics.walls``, checked, or every non-periodic side but the top (the one the force
    points away from), as the WCSPH model's tanks."""
    from .wcsph import _walled_sides as tank_sides

    d = scene.scene.dim
    return tank_sides(scene, prm, np.asarray(prm.force or [0.0] * d, dtype=np.float64))


def make_particles(scene, device, dtype) -> ParticleSet:
    """With ``physics.fluid_lo``/``fluid_hi``: the lattice of the tank (the domain, spacing h)
    inside the fluid block (tag ``interior``) and the boundary points of the walled sides (tags
    ``xmin`` ... with outward normals); otherwise the scene's ``[particles]``."""
    from ..simulation import scene_particles

    prm = _params(scene)
    if prm.fluid_lo is None and prm.fluid_hi is None:
        p = scene_particles(scene, device, dtype)
        if prm.phase_expression is not None:
            _expression_phases(scene, prm, p)
        return p
    d, h, dom = scene.scene.dim, scene.particles.spacing, scene.domain
    if any(dom.periodic or []):
        raise InvalidSceneError("physics.fluid_lo/fluid_hi: a tank with a fluid block needs a domain without periodic axes")
    lo = np.asarray(prm.fluid_lo if prm.fluid_lo is not None else dom.lo, dtype=np.float64)
    hi = np.asarray(prm.fluid_hi if prm.fluid_hi is not None else dom.hi, dtype=np.float64)
    for key, v in (("fluid_lo", lo), ("fluid_hi", hi)):
        if v.size != d:
            raise InvalidSceneError(f"physics.{key}: expected {d} entries for a {d}D scene, got {v.size}")
    if np.any(hi <= lo) or np.any(lo < np.asarray(dom.lo) - 1e-9 * h) or np.any(hi > np.asarray(dom.hi) + 1e-9 * h):
        raise InvalidSceneError(f"physics.fluid_lo/fluid_hi: the block [{lo.tolist()}, {hi.tolist()}] must be non-empty "
                                f"and inside the domain [{list(dom.lo)}, {list(dom.hi)}]")
    cloud = generate(Box(dom.lo, dom.hi), h, method="lattice", boundary=True, seed=scene.scene.seed)
    x, tags, names = cloud.points, cloud.tags, cloud.tag_names
    inner = tags == names["interior"]
    tol = 1e-9 * h
    fluid = inner & np.all((x >= lo - tol) & (x <= hi + tol), axis=1)
    walled = [names[s] for s in _walled_sides(scene, prm)]
    keep = fluid | np.isin(tags, walled)
    if not fluid.any():
        raise InvalidSceneError(f"physics.fluid_lo/fluid_hi: the block holds no lattice point at particles.spacing = {h:g}")
    return ParticleSet.from_numpy(x[keep], normals=cloud.normals[keep], tags=tags[keep], tag_names=names,
                                  volume=h**d, density=scene.particles.density, spacing=h, domain=Domain(tuple(dom.lo), tuple(dom.hi),
                                  tuple(dom.periodic or [False] * d)), device=device, dtype=dtype)


def _expression_phases(scene, prm, p: ParticleSet) -> None:
    """Phase ids of every point (walls too) from ``physics.phase_expression``, checked against
    ``physics.densities`` and ``[[phases]]``."""
    from ..expressions import Expression

    where = "physics.phase_expression"
    if prm.densities is None:
        raise InvalidSceneError(f"{where} needs physics.densities (one density per phase id)")
    if scene.phases:
        raise InvalidSceneError(f"{where} and [[phases]] both give the phases: give one of them")
    if prm.fluid_lo is not None or prm.fluid_hi is not None:
        raise InvalidSceneError(f"{where}: several phases with a free surface (physics.fluid_lo/fluid_hi) are not "
                                "supported")
    x = p.x.numpy().astype(np.float64)  # internal order, as p.phase
    pts = np.zeros((len(x), 3))
    pts[:, : p.dim] = x[:, : p.dim]
    center = [0.5 * (a + b) for a, b in zip(scene.domain.lo, scene.domain.hi)]
    val = Expression(prm.phase_expression, where)(pts, 0.0, center=center, rng=np.random.default_rng(scene.scene.seed))
    ids = np.rint(np.broadcast_to(np.asarray(val, dtype=np.float64), (len(x),)))
    if ids.size and (not np.all(np.isfinite(ids)) or ids.min() < 0 or ids.max() >= len(prm.densities)):
        raise InvalidSceneError(f"{where} gives phase ids {ids.min():g}..{ids.max():g}; physics.densities has "
                                f"{len(prm.densities)} (ids 0..{len(prm.densities) - 1})")
    p.phase.assign(ids.astype(np.int32))


class ModelLagrangianNS(ModelNavierStokes):
    """Pressure-correction Navier-Stokes on moving particles (module docstring). State and
    outputs as :class:`ModelNavierStokes`; the positions change every step."""

    name = "lagrangian_ns"
    Params = LagrangianNSParams
    static_outputs = ("tags", "phase")
    derived = (*ModelNavierStokes.derived, "phase")
    units = {**ModelNavierStokes.units, "phase": "1"}
    moves_points = True
    restart_attrs = (*ModelNavierStokes.restart_attrs, "rebuilds", "stencils_rebuilt")

    make_particles = staticmethod(make_particles)
    _mu = _buoy = _shift_ifc = None  # per-phase viscosities (physics.viscosities), balanced body force, shift's interface
    advect = False  # the scalars move with the particles: no transport term

    def __init__(self, scene, particles):
        self.rebuilds = self.stencils_rebuilt = 0
        prm = _params(scene)
        self.free_surface = prm.fluid_lo is not None or prm.fluid_hi is not None
        self.isolated_points = self.free_surface
        self.surface_points = 0
        super().__init__(scene, particles)
        p = self.particles
        v3 = p.x.dtype
        if self.free_surface:  # the body force goes into the pressure (module docstring)
            self._force = v3()
            pr = self.views(self.integrator.y)["pressure"]
            pr.assign(pr.numpy() - self._potential())
            self._classify(self.integrator.y)
            self.integrator.reset_history()
        self._buoy = None
        if self._rho is not None and any(self.params.force or []):  # phase 0's hydrostatic in the pressure
            self._rho_ref = float(self.params.densities[int(self._phases_present().min())])
            self._buoy = True  # the body force goes into the projection as pair jumps (gravity_jump)
            self._force = v3()
        self._gp = wp.zeros(self.n, dtype=v3, device=p.device)
        self._shift = wp.zeros(self.n, dtype=v3, device=p.device)
        self._shift_fick = wp.zeros(self.n, dtype=v3, device=p.device)
        self._zero_g = wp.zeros(self.n, dtype=v3, device=p.device)
        self._lo = v3(*p.domain.lo3())
        self._period = v3(*p.domain.period3())

    def tables_read(self) -> set:
        """``[[phases]]`` with ``physics.densities`` (the phases it gives densities to)."""
        out = super().tables_read()
        if self.params.densities is not None:
            out.add("phases")
        return out

    def check_params(self):
        super().check_params()
        prm = self.params
        if prm.densities is None:
            for key, default in (("sigma", 0.0), ("pressure_gradient", "pairwise"), ("surface_force", "balanced"),
                                 ("viscosities", None), ("pair_density", "arithmetic"), ("phase_expression", None)):
                if getattr(prm, key) != default:
                    raise InvalidSceneError(f"physics.{key} needs physics.densities (one density per phase)")
        else:
            ph = self.particles.phase.numpy()
            top = int(ph.max()) if ph.size else 0
            if len(prm.densities) <= top:
                raise InvalidSceneError(f"physics.densities: {len(prm.densities)} values, but the particles carry phase "
                                        f"ids up to {top} (one density per phase id 0..{top})")
            if prm.viscosities is not None:
                if len(prm.viscosities) <= top:
                    raise InvalidSceneError(f"physics.viscosities: {len(prm.viscosities)} values, but the particles "
                                            f"carry phase ids up to {top} (one viscosity per phase id 0..{top})")
                if prm.nu != LagrangianNSParams().nu:
                    raise InvalidSceneError("physics.nu with physics.viscosities: the per-phase dynamic viscosities "
                                            "replace the kinematic nu; leave nu out")
            if self.free_surface:
                raise InvalidSceneError("physics.densities: several phases with a free surface (physics.fluid_lo/"
                                        "fluid_hi) are not supported; fill the box with the phases instead")
            if prm.pressure_laplacian == "gfdm":
                raise InvalidSceneError("physics.pressure_laplacian = 'gfdm' with physics.densities: the "
                                        "variable-density system uses the pairwise SPH form ('sph' or 'auto')")
            if (prm.sigma > 0 or any(prm.force or [])) and prm.projection not in ("auto", "standard"):
                raise InvalidSceneError(f"physics.projection = {prm.projection!r} with physics.sigma or, with "
                                        "physics.densities, physics.force: their pair jumps take the standard "
                                        "projection ('auto' or 'standard')")
            if prm.sigma > 0 and self._phases_present().size < 2:
                raise InvalidSceneError("physics.sigma: the particles carry one phase; surface tension needs two "
                                        "(give [[phases]] regions)")
        if self.params.viscosity != "explicit" and self.free_surface:  # (lopsided and failed stencils: not verified)
            raise InvalidSceneError(f"physics.viscosity = {self.params.viscosity!r} with a free surface (physics.fluid_lo/"
                                    "fluid_hi): lagrangian_ns's free-surface tanks treat the viscosity explicitly only")

    def _check_boundaries(self):
        """The base checks, the moving points (tag ``interior``) and, with a free surface, the
        first classification of the pressure rows."""
        p = self.particles
        moving = p.tags.numpy() == p.tag_names.get("interior", 0)
        self._moving = wp.array(moving.astype(np.int32), dtype=wp.int32, device=p.device)
        super()._check_boundaries()
        self._setup_phases()
        v3 = p.x.dtype
        self._walls = (v3(), v3(), v3(), v3())  # no planar walls
        self._images = 1  # wall images per neighbour in the shift's grad C (kernel shift_displacement)
        if not self.free_surface:
            # a walled box: the moving particles stop 0.5 h from the planar walls as in a tank, and
            # the shift's grad C counts the images of the fluid behind them (without, grad C sees no
            # fluid behind the one layer of wall points: the shift pushed a corner particle through
            # the corner of the rising bubble's column by t = 0.22, and blew a Couette start-up up at
            # step 16 and let a Poiseuille one's error grow from 9e-4 to 1.5e-2 at h = 1/30)
            d, per = p.dim, p.domain.periodic
            sides = [SIDES[2 * a + e] for a in range(d) for e in (0, 1) if not per[a] and SIDES[2 * a + e] in p.tag_names
                     and np.any(p.tags.numpy() == p.tag_names[SIDES[2 * a + e]])]
            if sides:
                self._walls = self._planar_walls(sides, p.domain.hi)
            # one fluid only: with several phases the rising bubble (h = 1/20) blew up at t = 0.9 from a
            # velocity spike on a free-slip wall point (not investigated); its measured runs are without
            if sides and self._rho is None:
                self._images = 3 ** d
        f = list(self.params.force or [0.0] * p.dim)
        self._gforce = v3(*(f + [0.0] * (3 - p.dim))) if self.free_surface else v3()
        if self.free_surface:
            if np.any(self._kind_np == _DIRICHLET):
                raise InvalidSceneError("lagrangian_ns: a free-surface tank (physics.fluid_lo/fluid_hi) takes no pressure "
                                        "boundary condition (p = 0 on the free surface)")
            prm, sc = self.params, self.scene
            # (no images in a tank's grad C: with them the dam break, a = 10 h, blew up at step 112)
            self._walls = self._planar_walls(_walled_sides(sc, prm), sc.domain.hi)
            self._threshold = prm.surface_threshold or SURFACE_THRESHOLD[p.dim]
            self._div_r = wp.zeros(self.n, dtype=p.dtype, device=p.device)
            self._kind_prev = wp.empty_like(self._kind)
            for _ in range(2):  # the second pass counts only the walls the first found wetted
                self._classify(self.integrator.y)

    def _setup_phases(self) -> None:
        """With ``physics.densities``: rho per particle (from its phase) and, with ``physics.sigma``,
        the interface geometry of the highest phase id (:class:`~pntwrks_warp.interface.InterfaceGeometry`,
        its default linear GFDM gradient and one Shepard pass of the colour)."""
        p, prm = self.particles, self.params
        self._rho = self._iface = self._mu = self._shift_ifc = None
        self._jump_now = (0.0, 0)
        if prm.densities is None:
            return
        rho = np.asarray(prm.densities, dtype=np.float64)[p.phase.numpy()]
        self._rho = wp.array(rho, dtype=p.dtype, device=p.device)
        if prm.viscosities is not None:
            mu = np.asarray(prm.viscosities, dtype=np.float64)[p.phase.numpy()]
            self._mu = wp.array(mu, dtype=p.dtype, device=p.device)
        self.units = {**self.units, "pressure": "Pa"}
        if prm.sigma > 0:
            self._iface = self._interface_geometry()
        if prm.shift_interface != "full" and prm.shift > 0 and self._phases_present().size > 1:
            self._shift_ifc = self._iface if self._iface is not None else self._interface_geometry()
            self._own = wp.array((p.phase.numpy() == self._shift_ifc.phase).astype(np.float64), dtype=p.dtype,
                                 device=p.device)  # 1 in the colour's phase

    def _phases_present(self) -> np.ndarray:
        """The phase ids the particles carry (sorted; a decomposed rank's model: those of the whole set)."""
        return np.unique(self.particles.phase.numpy())

    def _interface_geometry(self):
        """The interface geometry of the highest phase id (its default linear GFDM gradient, one
        Shepard pass of the colour)."""
        from ..interface import InterfaceGeometry

        return InterfaceGeometry(self.neighbors)

    def _momentum_nu(self) -> float:
        """0 with ``physics.viscosities`` (their pairwise term is added in :meth:`rhs`)."""
        return 0.0 if self._mu is not None else super()._momentum_nu()

    def _viscous_rate_nu(self):
        """With ``physics.viscosities``: the largest ``mu_kl / rho_k`` over the phases k, l
        present (the pair coefficient of the viscous term; up to 2 nu_k across an interface)."""
        if getattr(self, "_mu", None) is None:
            return super()._viscous_rate_nu()
        prm = self.params
        present = self._phases_present()
        mu, rho = np.asarray(prm.viscosities, dtype=np.float64), np.asarray(prm.densities, dtype=np.float64)
        best = 0.0
        for k in present:
            for m in present:
                s = mu[k] + mu[m]
                best = max(best, (2 * mu[k] * mu[m] / s if s > 0 else 0.0) / rho[k])
        return best, f"viscosities {list(prm.viscosities)} Pa s (largest mu_kl / rho_k = {best:g} m^2/s)"

    def _viscous_weights(self):
        """With ``physics.viscosities``: the float64 Laplacian weights times ``mu_ij / rho_i``
        (kernel ``pairwise_viscosity_weights``), the matrix of ``viscous_pairwise``."""
        if self._mu is None:
            return super()._viscous_weights()
        from ..kernels.stencil import LAPLACIAN

        p, nl = self.particles, self.neighbors
        W, Ws = self.op.weights64()
        if getattr(self, "_Wv", None) is None or self._Wv.shape != W.shape:
            self._Wv, self._Wsv = wp.empty_like(W), wp.empty_like(Ws)
        wp.copy(self._Wv, W)
        wp.copy(self._Wsv, Ws)
        launch(KN.pairwise_viscosity_weights, self.n, [nl.offsets, nl.indices, self._mu, self._rho,
                                                       self.op.columns[LAPLACIAN], self._Wv, self._Wsv], p.device)
        return (self._Wv, self._Wsv), 1.0

    def _viscous_explicit(self, y0, comp, out) -> float:
        """With ``physics.viscosities``: ``out`` = component ``comp`` of ``viscous_pairwise`` on
        ``y0`` (all components at the first, kept for the others), factor 1."""
        if self._mu is None:
            return super()._viscous_explicit(y0, comp, out)
        from ..kernels.stencil import LAPLACIAN

        p, op = self.particles, self.op
        if comp == self.vel[0]:
            if getattr(self, "_visc_vu", None) is None:
                self._visc_vu = [wp.zeros(self.n, dtype=p.dtype, device=p.device) for _ in range(3)]
            for a in self._visc_vu:
                a.zero_()
            launch(KN.viscous_pairwise, self.n, [*op.rows(), op.columns[LAPLACIAN], p.dim, self._mu, self._rho,
                                                 *self._components(self.views(y0)), *self._visc_vu], p.device)
        wp.copy(out, self._visc_vu[self.vel.index(comp)])
        return 1.0

    def _subtract_pressure_gradient(self, head, phi, dt, U) -> None:
        """``U -= dt grad phi / rho`` with several densities (``physics.pressure_gradient``), less
        the pair jumps the pressure source put in (surface tension, body force), once."""
        if self._rho is None:
            return super()._subtract_pressure_gradient(head, phi, dt, U)
        p = self.particles
        pair = int(self.params.pressure_gradient == "pairwise") * (2 if self.params.pair_density == "harmonic" else 1)
        ifc, (sigma, gravity) = self._iface, self._jump_now
        self._jump_now = (0.0, 0)  # once: the correction by phi of this projection
        c, kappa, valid = (ifc.c, ifc.kappa, ifc.valid) if ifc is not None else (self._rho, self._rho, self._moving)
        launch(KN.subtract_gradient_rho, self.n, [*head, phi, self._scalar(dt), self._rho, pair, c, kappa, valid,
                                                  self._scalar(sigma), gravity, *self._gravity_args(), *U], p.device)

    def _gravity_args(self) -> list:
        """x, period, rho_ref and f of the body force's pair jump (``gravity_jump``)."""
        p = self.particles
        f = list(self.params.force or [0.0] * p.dim)
        return [p.x, p.x.dtype(*p.domain.period3()), self._scalar(getattr(self, "_rho_ref", 0.0)), p.x.dtype(*(f + [0.0] * (3 - p.dim)))]

    def _interface(self, ifc=None) -> None:
        """The interface geometry (default the surface tension's) on the current positions; its
        stencils failing (the interface particles scattered) is a :class:`StabilityError` with the
        step and the speed."""
        try:
            (ifc or self._iface)._refresh()
        except TooFewNeighborsError as e:
            raise StabilityError(f"lagrangian_ns: at step {self.steps + 1} (t = {self.t:.6g} s, max |U| = "
                                 f"{float(self.speed().max()):.4g} m/s) the interface geometry failed ({e}): the "
                                 "interface particles scattered; lower time.dt, or use physics.surface_force = "
                                 "'balanced' with physics.pressure_gradient = 'pairwise'") from None

    def _pressure_source(self, initial: bool) -> None:
        """The balanced surface tension (``physics.surface_force``) and, with several densities,
        the balanced body force: ``sum_j W_ij (s_ij + g_ij)`` into the pressure system's
        right-hand side (the correction that follows subtracts the same jumps; module docstring)."""
        self._jump_now = (0.0, 0)
        if initial:
            return
        sigma = self.params.sigma if self._iface is not None and self.params.surface_force == "balanced" else 0.0
        gravity = int(self._buoy is not None) * (2 if self.params.pair_density == "harmonic" else 1)  # 2: its mean
        if sigma == 0 and not gravity:
            return
        from ..kernels.stencil import LAPLACIAN

        p, nl = self.particles, self.neighbors
        if sigma > 0:
            self._interface()
        ifc = self._iface
        c, kappa, valid = (ifc.c, ifc.kappa, ifc.valid) if ifc is not None else (self._rho, self._rho, self._moving)
        launch(KN.surface_pressure_source, self.n, [nl.offsets, nl.indices, self._moving, self._kind,
                                                    self.op.columns[LAPLACIAN], self._Wp, c, kappa, valid,
                                                    self._scalar(sigma), gravity, p.x, p.x.dtype(*p.domain.period3()), self._rho,
                                                    *self._gravity_args()[2:], self._b], p.device)
        self._jump_now = (sigma, gravity)

    def dt_limit(self):
        """The base limits and, with ``physics.sigma``, the capillary one
        (:func:`pntwrks_warp.stability.capillary_dt`, without safety factor: the run takes 0.9 of it)."""
        best, what = super().dt_limit()
        if getattr(self, "_iface", None) is not None:
            from ..stability import capillary_dt

            prm = self.params
            present = self._phases_present()
            rho = [prm.densities[k] for k in present]
            cap = capillary_dt(spacing=self.h, sigma=prm.sigma, densities=rho)
            if cap < best:
                best, what = cap, (f"capillary: sqrt(rho_avg h^3 / (2 pi sigma)), sigma = {prm.sigma:g} N/m, densities "
                                   f"{rho}, spacing h = {self.h:.4g} m (Brackbill et al. 1992)")
        return best, what

    def _unforced(self) -> bool:
        return self._iface is None and super()._unforced()

    def _poisson_weights(self):
        """With ``physics.pressure_laplacian = 'sph'`` the operator's float64 weights with the
        Laplacian column of the moving points replaced by the SPH form (kernel
        ``sph_laplacian_weights``); else None."""
        mode = self.params.pressure_laplacian
        if self._rho is None and (mode == "gfdm" or (mode == "auto" and not self.free_surface)):
            return None
        from ..kernels.stencil import LAPLACIAN

        p, nl = self.particles, self.neighbors
        W, Ws = self.op.weights64()
        if getattr(self, "_Wp", None) is None or self._Wp.shape != W.shape:
            self._Wp, self._Wsp = wp.empty_like(W), wp.empty_like(Ws)
        wp.copy(self._Wp, W)
        wp.copy(self._Wsp, Ws)
        launch(KN.sph_laplacian_weights, self.n, [nl.offsets, nl.indices, p.x, p.x.dtype(*p.domain.period3()),
                                                  p.volume, self._moving,
                                                  p.dim, self._scalar(nl.radius), self.op.columns[LAPLACIAN],
                                                  self._Wp, self._Wsp], p.device)
        if self._rho is not None:
            launch(KN.pairwise_density_weights, self.n, [nl.offsets, nl.indices, self._moving, self._rho,
                                                         self.op.columns[LAPLACIAN],
                                                         int(self.params.pair_density == "harmonic"), self._Wp,
                                                         self._Wsp], p.device)
        return self._Wp, self._Wsp

    def _auto_projection(self) -> str:
        """Standard everywhere: on the irregular points a Lagrangian flow makes, the increment
        form's pressure drifts (measured on Taylor-Green, h = 1/40, t = 2: max-|U| decay error
        1.7 % with shift A = 4 but 5.9 % with A = 2 and a blow-up with A = 6, against 2.3 % and
        2.4 % with the standard form; the Eulerian model's jittered Taylor-Green shows the same
        growth at small dt)."""
        return "standard"

    def _within_limit_cause(self) -> str:
        """No advection term here: the particles' stencils are the suspect."""
        return ("dt is within the stability limit: the moving particles' stencils degenerated (clustering, or a thin "
                "free-surface layer); raise physics.shift or neighbors.support")

    def _classify(self, y) -> None:
        """Pressure rows for the current positions: Dirichlet p = 0 on the free surface and on
        points whose stencil failed, Neumann on the other wall points (kernel ``free_surface``)."""
        p, nl = self.particles, self.neighbors
        pr = self.views(y)["pressure"]
        wp.copy(self._kind_prev, self._kind)
        launch(KN.free_surface, self.n, [nl.offsets, nl.indices, p.x, p.x.dtype(*p.domain.period3()), p.volume,
                                         self._moving, self.op.status, p.dim, self._scalar(nl.radius), *self._walls,
                                         self._scalar(self._threshold), self._gforce, self._kind_prev, self._kind, pr,
                                         self._div_r],
               p.device)
        launch(KN.dry_wall_pressure, self.n, [nl.offsets, nl.indices, p.x, p.x.dtype(*p.domain.period3()),
                                              self._moving, self._kind, p.dim, self._scalar(nl.radius), pr], p.device)
        self._kind_np = self._kind.numpy().copy()
        self.surface_points = int((self._kind_np == _DIRICHLET).sum())

    def _transport_gradients(self, u) -> list:
        """Zeros: with them (and no upwinding) the momentum kernel's advection and upwind terms
        vanish, leaving the viscous term and the force; the scalars skip theirs (``advect``)."""
        return [self._zero_g] * 3

    def rhs(self, t, u, du):
        """``nu lap U + f`` and the scalars' diffusion and sources (the Eulerian terms without
        transport), and the body force on points without a stencil."""
        super().rhs(t, u, du)
        if self._mu is not None and not self.implicit:
            from ..kernels.stencil import LAPLACIAN

            p, op = self.particles, self.op
            launch(KN.viscous_pairwise, self.n, [*op.rows(), op.columns[LAPLACIAN], p.dim, self._mu, self._rho,
                                                 *self._components(u), *self._components(du)], p.device)
        if self._iface is not None and self.params.surface_force == "csf":  # force per unit volume, over rho_i
            p = self.particles
            self._interface()
            launch(KN.add_force_over_rho, self.n, [self._moving, p.dim, self._iface._csf(self.params.sigma), self._rho,
                                                   *self._components(du)], p.device)
        if self.free_surface:
            p = self.particles
            launch(KN.free_fall, self.n, [self._moving, self.op.status, p.dim, self._gforce, *self._components(du)],
                   p.device)

    def _planar_walls(self, sides, hi) -> tuple:
        """``(lo, hi, walled_lo, walled_hi)`` of the planar walls on ``sides`` (the kernels' wall masks)."""
        p = self.particles
        d, v3 = p.dim, p.x.dtype
        mask = [[1.0 if SIDES[2 * a + e] in sides else 0.0 for a in range(d)] + [0.0] * (3 - d) for e in (0, 1)]
        return v3(*p.domain.lo3()), v3(*(list(hi) + [0.0] * (3 - d))), v3(*mask[0]), v3(*mask[1])

    def _move(self, c0: float, c1: float, y, shift: bool) -> None:
        """``x += c0 U^n + c1 U(y)`` on the moving points, with the shift and its Taylor
        corrections of ``y``'s velocity and pressure when ``shift``."""
        p, prm, n, dev = self.particles, self.params, self.n, self.particles.device
        views = self.views(y)
        U, U0 = self._components(views), self._components(self.views(self._y_prev))
        grads, gp = [self._zero_g] * 3, self._zero_g
        if shift:
            for c, g in zip(self.vel, self._g):
                self.gradient(views[c], g)
            self.gradient(views["pressure"], self._gp)
            grads, gp = self._gradients(), self._gp
            nl = self.neighbors
            launch(KN.shift_displacement, n, [nl.offsets, nl.indices, p.x, self._period, p.volume, self._moving,
                                              self._kind, p.dim, self._scalar(nl.radius),
                                              self._scalar(prm.shift * self.h * self._vscale * self._dt_shift),
                                              self._scalar(COLLISION * self.h if self.free_surface else 0.0),
                                              self._scalar(0.2 * self.h), *self._walls, self._images, self._shift,
                                              self._shift_fick],
                   dev)
            ifc = self._shift_ifc
            if ifc is not None:  # interface-preserving: no normal shift (towards the interface) in its band
                if ifc is not self._iface or prm.surface_force != "balanced":  # (balanced: computed on x* this step)
                    self._interface(ifc)
                launch(KN.tangential_shift, n, [self._moving, ifc.c, self._own, ifc.n, ifc.valid,
                                                self._scalar(SHIFT_BAND), int(prm.shift_interface == "away"),
                                                self._shift, self._shift_fick], dev)
        else:
            self._shift.zero_()
            self._shift_fick.zero_()
        scalar_grads = []
        if shift and self.scalars:  # the scalars' gradients where the points are, before they move
            if getattr(self, "_scalar_g", None) is None:
                self._scalar_g = {c: wp.empty(n, dtype=p.x.dtype, device=dev) for c in self.scalars}
            for c in self.scalars:
                self.gradient(views[c], self._scalar_g[c])
                scalar_grads.append((views[c], self._scalar_g[c]))
        launch(KN.lagrangian_move, n, [self._moving, p.dim, p.x, self._lo, self._period, self._scalar(c0),
                                       self._scalar(c1), *U0, *U, views["pressure"], *grads, gp, self._shift, self._shift_fick,
                                       *self._walls, self._scalar(WALL_GAP * self.h)], dev)
        for f, g in scalar_grads:
            launch(KN.taylor_correct, n, [self._moving, self._shift_fick, g, f], dev)

    def _before_step(self, dt: float) -> None:
        """The predictor ``x* = x^n + dt U^n``, and lists, stencils and matrix there."""
        self._dt_shift = dt
        self._move(dt, 0.0, self._y_prev, False)
        self._moved()

    def _after_projection(self, dt: float, y) -> None:
        """The corrector ``x^{n+1} = x* + dt/2 (U^{n+1} - U^n)`` and the shift (the stencils stay
        those of x*: the next predictor moves the points again)."""
        self._move(-0.5 * dt, 0.5 * dt, y, self.params.shift > 0 or self.free_surface)

    def _moved(self) -> None:
        """Lists, stencils and the pressure matrix for the current positions."""
        self.rebuilds += int(self.neighbors.update())
        try:
            self.op.update()
        except TooFewNeighborsError as e:
            s = float(self.speed().max())
            why = (f"the velocity blew up (max |U| = {s:.4g} m/s, velocity scale {self._vscale:.4g})"
                   if not s <= 2 * self._vscale else "the particles clustered")
            lim = self._step_limit
            hint = (f"likely cause: {self._unstable_cause()}" if lim is not None and lim[0] > lim[1] * (1 + 1e-9)
                    else f"raise physics.shift (now {self.params.shift:g}) or neighbors.support, or lower time.dt")
            raise StabilityError(f"lagrangian_ns: at step {self.steps + 1} (t = {self.t:.6g} s) {why}: the stencils of "
                                 f"{len(e.particles)} moving particles degenerated ({e}); {hint}") from None
        self.stencils_rebuilt += self.op.rows_rebuilt
        self._visc_A = {}  # the implicit viscous matrices follow the stencils: assembled again this step
        if self.free_surface:
            self._classify(self._y_prev)
        self._assemble_pressure()

    def _potential(self) -> np.ndarray:
        """``f . x`` at the points (internal order): the model's pressure plus it (times rho_ref
        with several densities) is the pressure."""
        p = self.particles
        x = p.x.numpy().astype(np.float64)
        if self.free_surface:
            f = np.array([self._gforce[a] for a in range(3)], dtype=np.float64)
        else:
            f = np.zeros(3)
            f[: p.dim] = self.params.force or [0.0] * p.dim
        return x @ f

    # ------------------------------------------------------------------ outputs
    def output(self, names) -> dict:
        out = super().output(names)
        if (self.free_surface or self._buoy is not None) and "pressure" in out:
            p = self.particles
            rho = self._rho_ref if self._buoy is not None else 1.0
            out["pressure"] = out["pressure"] + p.to_original(rho * self._potential()).astype(out["pressure"].dtype)
        return out

    def derived_field(self, name):
        if name == "phase":  # the particles' phase ids (never change)
            return self.particles.phase
        return super().derived_field(name)

    def diagnostics(self):
        self._midlines = None  # the midline interpolators of the Nusselt diagnostics follow the points
        d = super().diagnostics()
        if hasattr(self, "_moving"):
            d["neighbor_builds"] = self.neighbors.n_builds
        if getattr(self, "_rho", None) is not None and hasattr(self, "_frame"):
            d.update(self.phase_diagnostics())
        return d

    def phase_diagnostics(self) -> dict:
        """The benchmark quantities of the highest phase id k (the bubble of Hysing et al. 2009):
        ``phase_centroid`` [m] and ``phase_velocity`` [m/s] (volume-weighted means over its
        particles: y_c and V_c are their last entries), ``phase_lo``/``phase_hi`` [m] (the box of
        its particles), ``phase_area`` [m^dim] (its particles' volumes) and, in 2D, ``perimeter``
        [m], ``contour_area`` A [m^2] and ``circularity`` ``2 sqrt(pi A) / P`` of the 0.5 contour
        of its colour Shepard-smoothed over 4 h onto a grid of spacing h
        (:func:`~pntwrks_warp.interface.phase_contour_2d`; A the contour's own area); in 3D
        ``surface_area`` S [m^2], ``contour_volume`` V [m^3] and ``sphericity`` ``pi^(1/3) (6
        V)^(2/3) / S`` (the area of the volume-equivalent sphere over S; Adelsberger et al. 2014) of the
        closed marching-cubes surface of its colour (:func:`~pntwrks_warp.implicit.phase_surface`,
        support 2.6 h, 64 grid nodes across; measured on the lattice ball of ``rising_bubble_3d``
        at rest, R/h = 2, 3, 4: 0.999, 0.987, 0.997, so good to about 1 %; V 39, 17, 10 % below
        the particles' volume: a level of the colour, not a volume-preserving surface). With one
        phase id present: empty."""
        p = self.particles
        ph = p.phase.numpy()
        top = int(ph.max())
        if top == int(ph.min()):
            return {}
        sel = ph == top
        vol = p.volume.numpy().astype(np.float64)[sel]
        x = p.x.numpy().astype(np.float64)[sel, : p.dim]
        u = self._velocity().astype(np.float64)[sel]
        out = {"interface_phase": top, "phase_area": float(vol.sum()),
               "phase_centroid": (vol @ x / vol.sum()).tolist(), "phase_velocity": (vol @ u / vol.sum()).tolist(),
               "phase_lo": x.min(axis=0).tolist(), "phase_hi": x.max(axis=0).tolist()}
        if p.dim == 2:
            from ..interface import phase_contour_2d

            dom = p.domain
            per, area = phase_contour_2d(p.x.numpy(), sel, dom.lo, dom.hi, self.h, 4.0 * self.h)
            out["perimeter"], out["contour_area"] = per, float(area)
            out["circularity"] = 2.0 * float(np.sqrt(np.pi * area)) / per if per > 0 else 0.0
        else:  # the closed marching-cubes surface of the phase's colour (its 0.5 level)
            from ..implicit import phase_surface

            v, t = phase_surface(p.x.numpy(), ph, top, spacing=self.h, resolution=64, device=p.device)
            a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
            area = 0.5 * float(np.linalg.norm(np.cross(b - a, c - a), axis=1).sum())
            vol = float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum()) / 6.0  # outward-wound: the enclosed volume
            out["surface_area"], out["contour_volume"] = area, vol
            out["sphericity"] = float(np.pi ** (1 / 3) * (6 * max(vol, 0.0)) ** (2 / 3)) / area if area > 0 else 0.0
        return out

    def summary(self):
        out = super().summary()
        out["neighbor_builds"] = self.neighbors.n_builds
        out["stencils_rebuilt"] = self.stencils_rebuilt
        return out

    # ------------------------------------------------------------------ restart
    def restart_state(self):
        arrays, attrs = super().restart_state()
        arrays.update({"x": self.particles.x.numpy().copy(), **self.neighbors.restart_rows()})
        attrs["neighbor_builds"] = self.neighbors.n_builds
        return arrays, attrs

    def load_restart(self, arrays, attrs):
        """The saved positions and lists (rows as saved: float sums in another order would differ
        in the last bits), the stencils and matrix rebuilt on them, then the state."""
        p = self.particles
        if "x" not in arrays:
            raise OutputError("the restart state lacks the particle positions of a lagrangian_ns run")
        self.neighbors.restore_rows(arrays, attrs["neighbor_builds"])
        p.x.assign(arrays["x"])
        self.op.build()
        self._visc_A = {}
        if self.free_surface:
            self._classify(self.integrator.y)
        self._assemble_pressure()
        super().load_restart(arrays, attrs)

    def load_state(self, fields, t, dt, steps):
        raise OutputError("the lagrangian_ns model restarts only from frames that keep the restart state (the newest "
                          "frames of a run with output.restart_data = true)")
