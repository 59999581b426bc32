"""Algebraic multigrid (smoothed aggregation): strength of connection, aggregation, Jacobi sweeps.

Used by :mod:`pntwrks_warp.amg`. Matrices are compact float64 CSR (``warp.sparse`` 1x1 blocks);
the products themselves are ``warp.sparse.bsr_mv`` / :func:`kernels.sparse.csr_mv`. Every kernel
except :func:`aggregate` takes ``start`` first (rows ``start + tid``, see ``runtime.launch``).
"""

import warp as wp


@wp.kernel
def inverse_diagonal(start: int, diag: wp.array(dtype=wp.float64), dinv: wp.array(dtype=wp.float64)):
    """``dinv = 1 / diag`` (0 where the diagonal is 0: such a row is left alone by the smoother)."""
    i = wp.tid() + start
    d = diag[i]
    if d != wp.float64(0.0):
        dinv[i] = wp.float64(1.0) / d
    else:
        dinv[i] = wp.float64(0.0)


@wp.kernel
def has_off_diagonal(start: int, offsets: wp.array(dtype=int), columns: wp.array(dtype=int),
                     values: wp.array(dtype=wp.float64), flag: wp.array(dtype=int)):
    """``flag[i] = 1`` if row i has a non-zero off-diagonal entry (0: a Dirichlet-like row,
    solved exactly by the smoother, kept out of the coarse levels)."""
    i = wp.tid() + start
    f = int(0)
    for k in range(offsets[i], offsets[i + 1]):
        if columns[k] != i and values[k] != wp.float64(0.0):
            f = 1
    flag[i] = f


@wp.kernel
def strength(start: int, offsets: wp.array(dtype=int), columns: wp.array(dtype=int),
             values: wp.array(dtype=wp.float64), diag: wp.array(dtype=wp.float64), flag: wp.array(dtype=int),
             theta: wp.float64, mask: wp.array(dtype=wp.float64)):
    """Symmetric strength of connection: entry k = (i, j), j != i, is strong if
    ``|a_ij| >= theta sqrt(|a_ii a_jj|)`` and both rows couple to others (``flag``);
    ``mask[k]`` = 1 if strong else 0."""
    i = wp.tid() + start
    di = wp.abs(diag[i])
    for k in range(offsets[i], offsets[i + 1]):
        j = columns[k]
        m = wp.float64(0.0)
        if j != i and flag[i] != 0 and flag[j] != 0:
            v = wp.abs(values[k])
            if v > wp.float64(0.0) and v >= theta * wp.sqrt(di * wp.abs(diag[j])):
                m = wp.float64(1.0)
        mask[k] = m


@wp.func
def _free_neighbourhood(i: int, off: wp.array(dtype=int), col: wp.array(dtype=int), agg: wp.array(dtype=int)):
    """(has a neighbour, has an aggregated neighbour) over row i of one graph."""
    has_nbr = int(0)
    has_agg = int(0)
    for k in range(off[i], off[i + 1]):
        j = col[k]
        if j != i:
            has_nbr = 1
            if agg[j] != 0:
                has_agg = 1
    return has_nbr, has_agg


@wp.func
def _claim(i: int, off: wp.array(dtype=int), col: wp.array(dtype=int), agg: wp.array(dtype=int), a: int,
           only_free: int):
    """Put row i's neighbours into aggregate ``a`` (only the free ones if ``only_free``)."""
    for k in range(off[i], off[i + 1]):
        j = col[k]
        if only_free == 0 or agg[j] == 0:
            agg[j] = a
    return 0


@wp.func
def _pass1_neighbour(i: int, off: wp.array(dtype=int), col: wp.array(dtype=int), agg: wp.array(dtype=int)):
    """An aggregate id (> 0) of a pass-1 aggregate among row i's neighbours, or 0."""
    for k in range(off[i], off[i + 1]):
        a = agg[col[k]]
        if a > 0:
            return a
    return 0


@wp.kernel
def aggregate(n: int, s_off: wp.array(dtype=int), s_col: wp.array(dtype=int), t_off: wp.array(dtype=int),
              t_col: wp.array(dtype=int), agg: wp.array(dtype=int), count: wp.array(dtype=int)):
    """Greedy standard aggregation, one thread (``dim = 1``; run on the CPU device: it is
    sequential by nature), as pyamg's ``standard_aggregation`` (Vanek, Mandel & Brezina 1996), on
    the undirected strength graph S + S^T given as the rows of S (``s_*``) and of S^T (``t_*``):

    1. a node whose strong neighbours are all free starts an aggregate with them;
    2. a free node joins an aggregate of a neighbour made in pass 1;
    3. what is left forms aggregates with its free neighbours.

    Nodes without strong neighbours get ``agg = -1`` (no coarse unknown). ``count[0]`` = number
    of aggregates; ``agg`` holds 0 .. count - 1. ``agg`` must come in filled with 0.
    """
    nxt = int(1)
    # pass 1 (agg > 0: aggregate id + 1; agg = -n - 1: isolated)
    for i in range(n):
        if agg[i] != 0:
            continue
        n1, a1 = _free_neighbourhood(i, s_off, s_col, agg)
        n2, a2 = _free_neighbourhood(i, t_off, t_col, agg)
        if n1 + n2 == 0:
            agg[i] = -n - 1
        elif a1 + a2 == 0:
            agg[i] = nxt
            _claim(i, s_off, s_col, agg, nxt, 0)
            _claim(i, t_off, t_col, agg, nxt, 0)
            nxt += 1
    # pass 2: join a neighbouring pass-1 aggregate (marked negative so chains do not form)
    for i in range(n):
        if agg[i] == 0:
            a = _pass1_neighbour(i, s_off, s_col, agg)
            if a == 0:
                a = _pass1_neighbour(i, t_off, t_col, agg)
            if a > 0:
                agg[i] = -a
    nxt -= 1
    # pass 3: finalise ids (0-based); leftover free nodes aggregate with their free neighbours
    for i in range(n):
        a = agg[i]
        if a != 0:
            if a > 0:
                agg[i] = a - 1
            elif a == -n - 1:
                agg[i] = -1
            else:
                agg[i] = -a - 1
            continue
        agg[i] = nxt
        _claim(i, s_off, s_col, agg, nxt, 1)
        _claim(i, t_off, t_col, agg, nxt, 1)
        nxt += 1
    count[0] = nxt


@wp.kernel
def jacobi_start(start: int, dinv: wp.array(dtype=wp.float64), omega: wp.float64, b: wp.array(dtype=wp.float64),
                 x: wp.array(dtype=wp.float64)):
    """First damped-Jacobi sweep from x = 0: ``x = omega D^-1 b``."""
    i = wp.tid() + start
    x[i] = omega * dinv[i] * b[i]


@wp.kernel
def jacobi_correct(start: int, dinv: wp.array(dtype=wp.float64), omega: wp.float64, r: wp.array(dtype=wp.float64),
                   x: wp.array(dtype=wp.float64)):
    """Damped-Jacobi update from the residual ``r = b - A x``: ``x += omega D^-1 r``."""
    i = wp.tid() + start
    x[i] = x[i] + omega * dinv[i] * r[i]


@wp.kernel
def axpby(start: int, alpha: wp.float64, x: wp.array(dtype=wp.float64), beta: wp.float64,
          y: wp.array(dtype=wp.float64), z: wp.array(dtype=wp.float64)):
    """``z = alpha x + beta y`` (``y`` may be ``z``; ``y`` is not read when ``beta = 0``)."""
    i = wp.tid() + start
    v = alpha * x[i]
    if beta != wp.float64(0.0):
        v += beta * y[i]
    z[i] = v


@wp.kernel
def scale_rows(start: int, offsets: wp.array(dtype=int), c: wp.float64, s: wp.array(dtype=wp.float64),
               values: wp.array(dtype=wp.float64)):
    """``values`` of row i times ``c s[i]`` (a CSR matrix scaled from the left by c diag(s))."""
    i = wp.tid() + start
    f = c * s[i]
    for k in range(offsets[i], offsets[i + 1]):
        values[k] = values[k] * f
