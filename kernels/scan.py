"""Inclusive int32 scan from Warp's tile primitives, for :class:`pntwrks_warp.scan.FixedScan`.

``wp.utils.array_scan`` (CUB) allocates its temporary storage at every call, so it cannot run
inside the body of a conditional CUDA graph node; these kernels only touch buffers given to them.
"""

import warp as wp

TILE = 1024  # elements per block; 1024^3 covers int32 indexing in three levels


@wp.kernel
def scan_tiles(src: wp.array(dtype=wp.int32), dst: wp.array(dtype=wp.int32), sums: wp.array(dtype=wp.int32)):
    """Block ``b``: inclusive scan of ``src[b*TILE : (b+1)*TILE]`` into ``dst`` (in place allowed),
    the block total into ``sums[b]``. Loads past the end read zero, stores past it are dropped."""
    b = wp.tid()
    t = wp.tile_load(src, shape=TILE, offset=b * TILE)
    wp.tile_store(dst, wp.tile_scan_inclusive(t), offset=b * TILE)
    wp.tile_store(sums, wp.tile_sum(t), offset=b)


@wp.kernel
def add_block_carry(start: int, scanned_sums: wp.array(dtype=wp.int32), dst: wp.array(dtype=wp.int32)):
    """``dst[i] +=`` the inclusive total of the blocks before ``i``'s block."""
    i = wp.tid() + start
    b = i // TILE
    if b > 0:
        dst[i] = dst[i] + scanned_sums[b - 1]
