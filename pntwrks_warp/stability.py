"""Stable explicit time steps: the diffusion-number and CFL limits, with a safety factor, and a
check that refuses a user's dt beyond them (with the numbers) unless explicitly overridden.

    diffusion number   dt * sum(beta) / h^2 <= D_max   (D_max = 1/2 for forward Euler)
    CFL                dt * V_max / h        <= C_max
    capillary          dt <= sqrt(rho_avg h^3 / (2 pi sigma))   (Brackbill, Kothe & Zemach 1992)

The diffusion-number limit is scheme dependent: the stability interval of Adams-Bashforth on the
negative real axis shrinks with its order (Euler 2, AB2 1, AB3 6/11, AB4 3/10), so
:func:`diffusion_number_limit` scales Euler's 1/2 by that interval.
"""

from __future__ import annotations

import math
import numbers

from .errors import InvalidInputError, StabilityError

__all__ = ["REAL_AXIS_INTERVAL", "diffusion_number_limit", "stable_dt", "capillary_dt", "check_dt"]

# |lambda dt| limit on the negative real axis (Hairer & Wanner, Solving ODEs II, V.1)
REAL_AXIS_INTERVAL = {1: 2.0, 2: 1.0, 3: 6.0 / 11.0, 4: 3.0 / 10.0}


def diffusion_number_limit(order: int = 1) -> float:
    """Largest dt * beta / h^2 for an Adams-Bashforth scheme of ``order`` (1/2 for Euler)."""
    if order not in REAL_AXIS_INTERVAL:
        raise InvalidInputError(f"order must be 1, 2, 3 or 4, got {order!r}")
    return 0.5 * REAL_AXIS_INTERVAL[order] / REAL_AXIS_INTERVAL[1]


def stable_dt(*, spacing: float, diffusivities=(), velocity: float = 0.0, order: int = 1,
              cfl: float = 1.0, safety: float = 0.9) -> float:
    """Largest stable dt [s] for spacing h [m], diffusivities beta [m^2/s] and speed V [m/s]."""
    if not (math.isfinite(spacing) and spacing > 0):
        raise InvalidInputError(f"spacing must be > 0, got {spacing!r}")
    if not 0 < safety <= 1:
        raise InvalidInputError(f"safety must be in (0, 1], got {safety!r}")
    beta = float(sum(diffusivities))
    if beta < 0 or velocity < 0:
        raise InvalidInputError("diffusivities and velocity must be >= 0")
    dt = math.inf
    if beta > 0:
        dt = min(dt, diffusion_number_limit(order) * spacing**2 / beta)
    if velocity > 0:
        dt = min(dt, cfl * spacing / velocity)
    return safety * dt


def capillary_dt(*, spacing: float, sigma: float, densities, safety: float = 1.0) -> float:
    """Capillary time-step limit [s] of explicit surface tension (Brackbill, Kothe & Zemach 1992,
    J. Comput. Phys. 100:335): ``dt <= sqrt(rho_avg h^3 / (2 pi sigma))``, so that a step
    resolves the fastest capillary wave the spacing carries; times ``safety``. A model refuses a
    larger dt with :func:`check_dt`.

    Args:
        spacing: particle spacing h [m].
        sigma: surface tension coefficient [N/m], >= 0 (0: no limit, ``inf``).
        densities: the phases' densities [kg/m^3] (a number, or one per phase);
            ``rho_avg = (rho_1 + rho_2) / 2`` of the two lightest (the pair with the smallest limit).
    """
    def real(v):
        return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)

    if not (real(spacing) and spacing > 0):
        raise InvalidInputError(f"spacing must be a finite number > 0 [m], got {spacing!r}")
    if not (real(sigma) and sigma >= 0):
        raise InvalidInputError(f"sigma (surface tension) must be a finite number >= 0 [N/m], got {sigma!r}")
    if not (real(safety) and 0 < safety <= 1):
        raise InvalidInputError(f"safety must be in (0, 1], got {safety!r}")
    rho = [densities] if real(densities) else list(densities) if isinstance(densities, (list, tuple)) else None
    if not rho or not all(real(r) and r > 0 for r in rho):
        raise InvalidInputError(f"densities must be finite numbers > 0 [kg/m^3] (one, or one per phase), "
                                f"got {densities!r}")
    rho = sorted(float(r) for r in rho)
    if sigma == 0:
        return math.inf
    rho_avg = 0.5 * (rho[0] + rho[1]) if len(rho) > 1 else rho[0]
    return safety * math.sqrt(rho_avg * spacing**3 / (2.0 * math.pi * sigma))


def check_dt(dt: float, limit: float, *, what: str, force: bool = False) -> float:
    """Return ``dt`` if it is within ``limit``; otherwise raise :class:`StabilityError` naming both
    (unless ``force``: the caller then takes responsibility and the run's NaN checks stand)."""
    if not (math.isfinite(dt) and dt > 0):
        raise InvalidInputError(f"dt must be a finite number > 0, got {dt!r}")
    if dt > limit * (1 + 1e-12) and not force:
        raise StabilityError(f"dt = {dt:.6g} s exceeds the stability limit {limit:.6g} s ({what}); "
                             f"use dt <= {limit:.6g} or override explicitly")
    return dt
