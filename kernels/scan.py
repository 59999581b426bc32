"""Inclusive int32 scan from Warp's tile primitives, for :class:`pntwrks_warp.scan.FixedScan`.

``wp.utils.array_scan`` (CUB) allocates its temporary storage at every call, so it cannot run
inside the body of a conditional CUDA graph node; these kernels only touch buffers given to them.
"""

from typing import Any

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


# ---------------------------------------------------------------------------- reductions
# Sums and maxima over all points by tiles (FixedReduce), instead of one atomic per point into one
# address: on a GPU those serialise, and on the CPU they force a launch onto one thread. (The skin
# test folds its maximum in its own launch instead, kernels.neighbors.displacement_max: there the
# host time of three more launches cost more than the work.)


@wp.kernel
def sum_tiles(src: wp.array(dtype=Any), dst: wp.array(dtype=Any)):
    """``dst[b] = sum(src[b*TILE : (b+1)*TILE])`` (loads past the end read zero)."""
    b = wp.tid()
    wp.tile_store(dst, wp.tile_sum(wp.tile_load(src, shape=TILE, offset=b * TILE)), offset=b)


@wp.kernel
def max_tiles(src: wp.array(dtype=Any), dst: wp.array(dtype=Any)):
    """``dst[b] = max(src[b*TILE : (b+1)*TILE])`` of non-negative values (the padding reads zero)."""
    b = wp.tid()
    wp.tile_store(dst, wp.tile_max(wp.tile_load(src, shape=TILE, offset=b * TILE)), offset=b)


@wp.kernel
def fold_into(total: wp.array(dtype=Any), op: int, out: wp.array(dtype=Any), slot: int):
    """``out[slot] += total[0]`` (op 0) or ``out[slot] = max(out[slot], total[0])`` (op 1)."""
    if op == 0:
        out[slot] = out[slot] + total[0]
    else:
        out[slot] = wp.max(out[slot], total[0])


for _s in (wp.float32, wp.float64):
    wp.overload(sum_tiles, [wp.array(dtype=_s), wp.array(dtype=_s)])
    wp.overload(max_tiles, [wp.array(dtype=_s), wp.array(dtype=_s)])
    wp.overload(fold_into, [wp.array(dtype=_s), int, wp.array(dtype=_s), int])
