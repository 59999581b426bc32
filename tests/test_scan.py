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
