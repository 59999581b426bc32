"""Kernels of the total-Lagrangian SPH solid (:mod:`pntwrks_warp.models.solid`).

Everything is written in the reference configuration: X_i the reference positions, V_i the
reference volumes, the neighbour lists and the kernel gradients grad W_ij = W'(|X_ij|) X_ij / |X_ij|
(X_ij = X_i - X_j) taken there once and never again. With x_i the current positions:

  correction   L_i = (sum_j V_j grad W_ij (x) (X_j - X_i))^-1           (Bonet & Lok 1999)
  def. grad.   F_i = sum_j V_j (x_j - x_i) (x) L_i grad W_ij              (exact for affine x = F X)
  force        f_i = sum_j V_i V_j (P_i L_i grad W_ij + P_j L_j grad W_ij)   (= -dE/dx_i of
               E = sum_i V_i Psi(F_i): the discrete strain energy's exact gradient, since
               L_j grad W_ji = -L_j grad W_ij)
  materials    St Venant-Kirchhoff  Psi = lambda/2 (tr E)^2 + mu E:E,  E = (F^T F - I)/2,
                                    P = F (lambda tr E I + 2 mu E)
               neo-Hookean (compressible, Bonet & Wood 2008 eq. 6.27)
                                    Psi = mu/2 (tr C - 3) - mu ln J + lambda/2 (ln J)^2,
                                    P = mu (F - F^-T) + lambda ln J F^-T
  hourglass    f_i^HG = alpha_HG E_Y sum_j V_i V_j W_ij / |X_ij|^2 (eps_ij . x^_ij) x^_ij,
               eps_ij = (F_i + F_j)/2 X_ij - x_ij, x^_ij = x_ij / |x_ij|: a central pair force
               against the part of a pair's separation the (mean) deformation gradient does not
               predict (Ganzenmueller 2015, CMAME 286:87, eq. 18-20), the zero-energy modes of
               F_i that a particle-scale zigzag excites
  viscosity    f_i^AV = -sum_j m_i m_j Pi_ij W'(|X_ij|) x^_ij, Pi_ij = -alpha c h mu_ij / rho0,
               mu_ij = min(v_ij . x_ij, 0) / (|x_ij|^2 + 0.01 h^2)  (Monaghan 1992, beta = 0;
               optional, central and dissipative)

In 2D (plane strain) the 3x3 matrices carry F_33 = 1 and L_33 = 1, so the same code runs.
Kick-drift-kick (velocity Verlet) with an optional mass-proportional damping zeta applied
exactly over each half kick (v <- e^(-zeta dt/2) v + dt/2 a): symplectic at zeta = 0.
Clamped particles (``tags == clamp``) are placed at X + u_c and given the velocity v_c.

Every kernel takes ``start`` first (see :func:`pntwrks_warp.runtime.launch`).
"""

import functools
import types

import warp as wp

from .common import VEC3
from .flags import FLAG_SINGULAR
from .wcsph import KERNEL_DR, KERNEL_W

WATCH_NONFINITE, WATCH_INVERTED = 0, 1
MATERIALS = {"svk": 0, "neo_hookean": 1}


@functools.cache
def make_solid_kernels(dim: int, dtype, kernel: str = "wendland_c2"):
    """The solid's kernels for one (dim, dtype, smoothing kernel): ``correction``, ``deformation``,
    ``forces``, ``kick_drift``, ``kick_watch``, and the funcs ``stress`` and ``energy``."""
    if dim not in (2, 3) or dtype not in VEC3 or kernel not in KERNEL_DR:
        raise ValueError(f"unsupported solid configuration {(dim, dtype, kernel)}")
    s = dtype
    vec = VEC3[dtype]
    mat = wp.types.matrix(shape=(3, 3), dtype=dtype)
    dwdr = KERNEL_DR[kernel]
    wfun = KERNEL_W[kernel]
    module = f"pntwrks_solid_{dim}d_{dtype.__name__}_{kernel}"

    @wp.func
    def eye():
        return mat(s(1.0), s(0.0), s(0.0), s(0.0), s(1.0), s(0.0), s(0.0), s(0.0), s(1.0))

    @wp.func
    def grad_w(X_ij: vec, r: s, support: s):
        return X_ij * (dwdr(r, support, dim) / r)

    @wp.func
    def stress(F: mat, lam: s, mu: s, material: int):
        """First Piola-Kirchhoff stress P(F) [Pa]."""
        if material == 0:
            E = s(0.5) * (wp.transpose(F) * F - eye())
            S = (lam * wp.trace(E)) * eye() + (s(2.0) * mu) * E
            return F * S
        J = wp.determinant(F)
        Fit = wp.transpose(wp.inverse(F))
        return mu * (F - Fit) + (lam * wp.log(J)) * Fit

    @wp.func
    def energy(F: mat, lam: s, mu: s, material: int):
        """Strain energy density Psi(F) [J/m^3]."""
        if material == 0:
            E = s(0.5) * (wp.transpose(F) * F - eye())
            tr = wp.trace(E)
            return s(0.5) * lam * tr * tr + mu * wp.ddot(E, E)
        lj = wp.log(wp.determinant(F))
        return s(0.5) * mu * (wp.ddot(F, F) - s(3.0)) - mu * lj + s(0.5) * lam * lj * lj

    @wp.kernel(module=module)
    def correction(start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int),
                   X: wp.array(dtype=vec), vol: wp.array(dtype=s), support: s, corrected: int,
                   L: wp.array(dtype=mat), flags: wp.array(dtype=int)):
        """L_i (identity with ``corrected == 0``: the plain SPH gradient); a singular matrix (too
        few or collinear neighbours) sets FLAG_SINGULAR and keeps the identity."""
        i = wp.tid() + start
        xi = X[i]
        A = mat()
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            X_ij = xi - X[j]
            r = wp.length(X_ij)
            if r < support and r > s(0.0):
                A += vol[j] * wp.outer(grad_w(X_ij, r, support), -X_ij)
        if wp.static(dim == 2):
            A[2, 2] = s(1.0)
        out = eye()
        if corrected != 0:
            scale = A[0, 0] * A[1, 1] * A[2, 2]
            det = wp.determinant(A)
            if wp.abs(det) > s(1e-6) * wp.abs(scale) and scale != s(0.0):
                out = wp.inverse(A)
            else:
                wp.atomic_or(flags, 0, FLAG_SINGULAR)
        L[i] = out

    @wp.kernel(module=module)
    def deformation(start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int),
                    X: wp.array(dtype=vec), x: wp.array(dtype=vec), vol: wp.array(dtype=s), L: wp.array(dtype=mat),
                    support: s, lam: s, mu: s, material: int, F_out: wp.array(dtype=mat),
                    P_out: wp.array(dtype=mat), psi: wp.array(dtype=s), J_out: wp.array(dtype=s)):
        """F_i, P_i = P(F_i), Psi(F_i) and J_i = det F_i at the current positions (an inverted
        particle, J <= 0, keeps P = 0: the watch stops the run)."""
        i = wp.tid() + start
        xi = x[i]
        Xi = X[i]
        Li = L[i]
        F = mat()
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            X_ij = Xi - X[j]
            r = wp.length(X_ij)
            if r < support and r > s(0.0):
                F += vol[j] * wp.outer(x[j] - xi, Li * grad_w(X_ij, r, support))
        if wp.static(dim == 2):
            F[2, 2] = s(1.0)
        J = wp.determinant(F)
        P = mat()
        e = s(0.0)
        if J > s(0.0) or material == 0:
            P = stress(F, lam, mu, material)
            e = energy(F, lam, mu, material)
        F_out[i] = F
        P_out[i] = P
        psi[i] = e
        J_out[i] = J

    @wp.kernel(module=module)
    def forces(start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int), X: wp.array(dtype=vec),
               x: wp.array(dtype=vec), v: wp.array(dtype=vec), vol: wp.array(dtype=s), mass: wp.array(dtype=s),
               L: wp.array(dtype=mat), F: wp.array(dtype=mat), P: wp.array(dtype=mat), tags: wp.array(dtype=int),
               clamp: int, support: s, hg: s, visc: s, eps_h2: s, rho0: s, gravity: vec, load: s,
               f_ext: wp.array(dtype=vec), accel: wp.array(dtype=vec), e_hg: wp.array(dtype=s)):
        """dv_i/dt = (f_i + f_i^HG + f_i^AV + load f_ext_i) / m_i + g (0 on clamped particles);
        ``hg`` = alpha_HG E_Y, ``visc`` = alpha c h. ``e_hg``: the particle's half of its pairs'
        penalty energy 1/4 sum_j alpha_HG E_Y V_i V_j W_ij / |X_ij|^2 (eps_ij . x^_ij)^2 [J] (the
        potential of f^HG where F is held fixed: the energy the penalty stores)."""
        i = wp.tid() + start
        ehg = s(0.0)
        if tags[i] == clamp:
            accel[i] = vec()
            e_hg[i] = ehg
            return
        Xi = X[i]
        xi = x[i]
        vi = v[i]
        PLi = P[i] * L[i]
        Fi = F[i]
        Vi = vol[i]
        f = vec()
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            X_ij = Xi - X[j]
            R = wp.length(X_ij)
            if R < support and R > s(0.0):
                g = grad_w(X_ij, R, support)
                Vj = vol[j]
                f += (Vi * Vj) * ((PLi + P[j] * L[j]) * g)
                x_ij = xi - x[j]
                r2 = wp.dot(x_ij, x_ij)
                if r2 > s(0.0):
                    r = wp.sqrt(r2)
                    n = x_ij / r
                    if hg > s(0.0):
                        eps = s(0.5) * ((Fi + F[j]) * X_ij) - x_ij
                        en = wp.dot(eps, n)
                        kij = hg * Vi * Vj * wfun(R, support, dim) / (R * R)
                        f += (kij * en) * n
                        ehg += s(0.25) * kij * en * en
                    if visc > s(0.0):
                        vx = wp.dot(vi - v[j], x_ij)
                        if vx < s(0.0):
                            pi_ij = -visc * vx / ((r2 + eps_h2) * rho0)
                            f -= (mass[i] * mass[j] * pi_ij * dwdr(R, support, dim)) * n
        accel[i] = (f + load * f_ext[i]) / mass[i] + gravity
        e_hg[i] = ehg

    @wp.kernel(module=module)
    def kick_drift(start: int, tags: wp.array(dtype=int), clamp: int, X: wp.array(dtype=vec), x: wp.array(dtype=vec),
                   v: wp.array(dtype=vec), accel: wp.array(dtype=vec), half_dt: s, decay: s, dt: s, u_c: vec,
                   v_c: vec):
        """Free particles: v <- decay v + dt/2 a, then x <- x + dt v (decay = exp(-zeta dt/2));
        clamped ones: x = X + u_c, v = v_c."""
        i = wp.tid() + start
        if tags[i] == clamp:
            x[i] = X[i] + u_c
            v[i] = v_c
        else:
            vi = decay * v[i] + half_dt * accel[i]
            v[i] = vi
            x[i] = x[i] + dt * vi

    @wp.kernel(module=module)
    def kick_watch(start: int, tags: wp.array(dtype=int), clamp: int, v: wp.array(dtype=vec),
                   accel: wp.array(dtype=vec), half_dt: s, decay: s, J: wp.array(dtype=s),
                   clock: wp.array(dtype=int), first: wp.array(dtype=int)):
        """The closing half kick of the free particles, and the watch: the first step (clock[0] + 1,
        the steps done before this one kept on the device) at which a velocity or J became
        NaN/infinite (first[0]) or a particle was inverted, J <= 0 (first[1])."""
        i = wp.tid() + start
        step = clock[0] + 1
        vi = v[i]
        if tags[i] != clamp:
            vi = decay * vi + half_dt * accel[i]
            v[i] = vi
        Ji = J[i]
        if not (wp.isfinite(vi) and wp.isfinite(Ji)):
            wp.atomic_min(first, WATCH_NONFINITE, step)
        elif Ji <= s(0.0):
            wp.atomic_min(first, WATCH_INVERTED, step)

    return types.SimpleNamespace(correction=correction, deformation=deformation, forces=forces,
                                 kick_drift=kick_drift, kick_watch=kick_watch, stress=stress, energy=energy, mat=mat,
                                 vec=vec)
