"""Bits of the device flags word (one ``int32``) that kernels set with ``wp.atomic_or``.

The host reads the word at sync points and raises the matching exception
(:func:`pntwrks_warp.runtime.check_flags`).
"""

import warp as wp

FLAG_NEIGHBOR_OVERFLOW = wp.constant(1)  # a row had more neighbours than its buffer holds
FLAG_NONFINITE = wp.constant(2)  # a NaN or infinity was produced or read
FLAG_TOO_FEW_NEIGHBORS = wp.constant(4)  # a stencil had fewer neighbours than required
FLAG_SINGULAR = wp.constant(8)  # a small dense system was singular or badly conditioned
