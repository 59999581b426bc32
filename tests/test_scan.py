"""FixedScan (tile scan with fixed buffers, for conditional graph bodies) against NumPy's cumsum,
across one, two and three block levels, in place and into a view."""

import numpy as np
import pytest
import warp as wp

from pntwrks_warp.kernels.scan import TILE
from pntwrks_warp.scan import FixedScan


@pytest.mark.parametrize("n", [1, 7, TILE, TILE + 1, 5 * TILE - 3, TILE * TILE + 3])
def test_matches_cumsum(n, device):
    a = np.random.default_rng(n).integers(0, 60, n).astype(np.int32)
    src = wp.array(a, device=device)
    offsets = wp.full(n + 1, -1, dtype=wp.int32, device=device)
    offsets[0:1].zero_()
    scan = FixedScan(n, device)
    scan(src, offsets[1:])
    np.testing.assert_array_equal(offsets.numpy(), np.concatenate([[0], np.cumsum(a)]))
    scan(src, src)  # in place
    np.testing.assert_array_equal(src.numpy(), np.cumsum(a))


def test_wrong_length_is_refused(device):
    with pytest.raises(ValueError, match="FixedScan of 8 values"):
        FixedScan(8, device)(wp.zeros(9, dtype=wp.int32, device=device), wp.zeros(8, dtype=wp.int32, device=device))


@pytest.mark.parametrize("n", [1, 7, TILE, TILE + 1, 5 * TILE - 3, TILE * TILE + 3])
@pytest.mark.parametrize("dtype", [wp.float32, wp.float64])
def test_fixed_reduce_matches_numpy(n, dtype, device):
    from pntwrks_warp.scan import FixedReduce

    a = np.random.default_rng(n).random(n).astype(wp.dtype_to_numpy(dtype))
    a[n // 2] = 3.0  # the maximum, in the middle of a block
    src = wp.array(a, dtype=dtype, device=device)
    out = wp.array([0.5, 2.0, 7.0], dtype=dtype, device=device)
    FixedReduce(n, dtype, "sum", device)(src, out, 0)
    red = FixedReduce(n, dtype, "max", device)
    red(src, out, 1)  # 3 > 2: replaced
    red(src, out, 2)  # 7 stays
    got = out.numpy()
    rtol = 1e-5 if dtype == wp.float32 else 1e-12
    np.testing.assert_allclose(got[0], 0.5 + a.astype(np.float64).sum(), rtol=rtol)
    assert got[1] == 3.0 and got[2] == 7.0


def test_fixed_reduce_refuses_a_wrong_input(device):
    from pntwrks_warp.scan import FixedReduce

    with pytest.raises(ValueError, match="op must be"):
        FixedReduce(4, wp.float32, "min", device)
    with pytest.raises(ValueError, match="FixedReduce of 8 float32"):
        FixedReduce(8, wp.float32, "sum", device)(wp.zeros(8, dtype=wp.float64, device=device),
                                                 wp.zeros(1, dtype=wp.float32, device=device))
