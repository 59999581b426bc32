"""Every kernel module compiles for CUDA (sm_90 PTX through NVRTC), even on a machine without a
GPU, so a CUDA-only code-generation error cannot hide behind CPU-only test runs."""

import tempfile

import pytest
import warp as wp

import pntwrks_warp.kernels.advect as A
import pntwrks_warp.kernels.cells as CELLS
import pntwrks_warp.kernels.expr as EXPR
import pntwrks_warp.kernels.fields as F
import pntwrks_warp.kernels.levelset as LS
import pntwrks_warp.kernels.neighbors as N
import pntwrks_warp.kernels.phasefield as PF
import pntwrks_warp.kernels.implicit as IMP
import pntwrks_warp.kernels.integrate as INT
import pntwrks_warp.kernels.rbf as RBF
import pntwrks_warp.kernels.scan as SCAN
import pntwrks_warp.kernels.smoothing as S
import pntwrks_warp.kernels.sph as SPH
import pntwrks_warp.kernels.stencil as ST
import pntwrks_warp.kernels.transport as TR


def _compile(module):
    with tempfile.TemporaryDirectory() as d:
        return wp.compile_aot_module(module, arch=90, use_ptx=True, module_dir=d)


@pytest.mark.parametrize("module", [N, A, S, SPH, ST, RBF, IMP, INT, EXPR, SCAN, TR, LS, PF, F, CELLS], ids=lambda m: m.__name__.rsplit(".", 1)[-1])
def test_module_compiles_for_cuda(module):
    assert _compile(module)


@pytest.mark.parametrize("dtype", [wp.float32, wp.float64])
def test_velocity_kernels_compile_for_cuda(dtype):
    for field in (A.single_vortex(2.0), A.deformation_3d(2.0), A.rigid_rotation(1.0, 0.5, 0.5)):
        assert _compile(A.make_advect_by_function(field, dtype).module)
        assert _compile(A.make_velocity_eval(field, dtype).module)


@pytest.mark.parametrize("dim,order", [(2, 1), (3, 1), (2, 2), (3, 2)])
def test_gfdm_kernels_compile_for_cuda(dim, order):
    from pntwrks_warp.kernels.gfdm import make_gfdm_kernel

    assert _compile(make_gfdm_kernel(dim, order).module)


@pytest.mark.parametrize("dim,order", [(2, 0), (2, 2), (3, 1), (3, 2)])
def test_interpolation_kernels_compile_for_cuda(dim, order):
    import pntwrks_warp.kernels.interp as I

    assert _compile(I.make_interp_kernel(dim, order).module)
    assert _compile(I)


@pytest.mark.parametrize("dim,order,moving", [(d, o, m) for d in (2, 3) for o in (1, 2) for m in (False, True)])
def test_mls_kernels_compile_for_cuda(dim, order, moving):
    from pntwrks_warp.kernels.mls import make_mls_kernel

    assert _compile(make_mls_kernel(dim, order, moving).module)
