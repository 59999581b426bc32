"""pntwrks_warp: strong-form meshfree PDE solvers on points and particles, as NVIDIA Warp kernels."""

__version__ = "0.1.0"
