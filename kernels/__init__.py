"""Device code of pntwrks_warp: ``@wp.func`` and ``@wp.kernel`` only (no allocation, no launches).

Installed as ``pntwrks_warp.kernels``. Kernels are generic over the scalar type (float32 or
float64); the overloads are declared explicitly with :func:`overload_float` so each module
compiles once per process for both precisions. Positions are always ``vec3`` (2D points carry
z = 0) so one code path serves 2D and 3D, as ``wp.HashGrid`` is three-dimensional.
"""
