"""Warp start-up, device and dtype resolution, and launches split over CPU threads.

Warp's CPU backend runs one launch on one thread, and a launch releases the GIL. Kernels that
loop over particles take ``start`` as their first argument, so :func:`launch` can run a
launch as a few contiguous ranges from a thread pool on the CPU (one launch on CUDA).
"""

from __future__ import annotations

import ast
import os
import sys
import tempfile
import textwrap
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import warp as wp

from .errors import DeviceError, InvalidInputError

__all__ = [
    "init",
    "resolve_device",
    "resolve_dtype",
    "vec3_type",
    "cpu_threads",
    "launch",
    "launch_tiled",
    "scalar",
    "check_flags",
]

_init_lock = threading.Lock()
_initialised = False


def init() -> None:
    """Initialise Warp once: no backward pass (halves compile time), quiet banner."""
    global _initialised
    with _init_lock:
        if _initialised:
            return
        wp.config.enable_backward = False
        verbose = bool(os.environ.get("PNTWRKS_VERBOSE"))
        wp.config.log_level = wp.LOG_INFO if verbose else wp.LOG_WARNING
        if verbose:
            wp.init()
        else:
            _without_driver_warning(wp.init)
        _keep_pool_memory()
        _initialised = True


def _without_driver_warning(fn) -> None:
    """Run ``fn`` with the process's stderr captured and write back all but Warp's "could not find
    or load the NVIDIA CUDA driver" line, which its native code prints on every start of a
    machine without a GPU (``pntwrks info`` says which devices there are; ``PNTWRKS_VERBOSE=1``
    keeps the line). Other output, and any exception, pass through."""
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # no real stderr (captured by a test runner)
        fn()
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), fd)
        try:
            fn()
        finally:
            os.dup2(saved, fd)
            os.close(saved)
            tmp.seek(0)
            text = tmp.read().decode(errors="replace")
            kept = [ln for ln in text.splitlines(True) if "NVIDIA CUDA driver" not in ln]
            if kept:
                sys.stderr.write("".join(kept))
                sys.stderr.flush()


def _keep_pool_memory() -> None:
    """Let CUDA's stream-ordered pool keep freed memory (up to ``PNTWRKS_MEMPOOL_RELEASE``: a
    fraction of the card's memory, or bytes; default 0.25) instead of CUDA's default 0, which
    hands every free block back to the driver at each synchronisation, so that the next neighbour
    rebuild maps its hundreds of MB of buffers again. A threshold set by the user is kept."""
    text = os.environ.get("PNTWRKS_MEMPOOL_RELEASE", "0.25")
    try:
        value = float(text)
    except ValueError:
        raise InvalidInputError(f"PNTWRKS_MEMPOOL_RELEASE must be a fraction of memory or a byte count, got {text!r}")
    for d in wp.get_cuda_devices():
        if d.is_mempool_supported and wp.get_mempool_release_threshold(d) == 0 and value > 0:
            wp.set_mempool_release_threshold(d, value)


def resolve_device(device=None) -> wp.Device:
    """Return a Warp device; ``None`` means CUDA when present, else the CPU."""
    init()
    if isinstance(device, wp.Device):
        return device
    names = [str(d) for d in wp.get_devices()]
    if device is None:
        return wp.get_device("cuda:0" if "cuda:0" in names else "cpu")
    name = str(device)
    if name == "cuda":
        name = "cuda:0"
    if name not in names:
        raise DeviceError(f"device {device!r} is not available; available devices: {', '.join(names)}")
    return wp.get_device(name)


_DTYPES = {"float32": wp.float32, "float64": wp.float64}


def resolve_dtype(dtype="float32"):
    """Map ``'float32' | 'float64'`` (or the Warp/NumPy type) to the Warp scalar type."""
    if dtype in (wp.float32, wp.float64):
        return dtype
    key = np.dtype(dtype).name if not isinstance(dtype, str) else dtype
    if key not in _DTYPES:
        raise InvalidInputError(f"dtype must be 'float32' or 'float64', got {dtype!r}")
    return _DTYPES[key]


def vec3_type(dtype):
    return wp.vec3d if resolve_dtype(dtype) == wp.float64 else wp.vec3f


def scalar(dtype, value):
    """Wrap a Python number in the Warp scalar type (an unwrapped float would bind as float32)."""
    return resolve_dtype(dtype)(value)


def cpu_threads() -> int:
    """Threads used for CPU launches: ``PNTWRKS_CPU_THREADS`` or the cores this process may use."""
    env = os.environ.get("PNTWRKS_CPU_THREADS")
    if env:
        return max(1, int(env))
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


_pool: ThreadPoolExecutor | None = None
_pool_size = 0
_loaded: set = set()
_MIN_SPLIT = 2048  # below this a launch is cheaper than a thread hand-off


def _get_pool(n: int) -> ThreadPoolExecutor:
    global _pool, _pool_size
    if _pool is None or _pool_size != n:
        _pool = ThreadPoolExecutor(max_workers=n, thread_name_prefix="pntwrks-cpu")
        _pool_size = n
    return _pool


_serial: dict = {}
_parse_lock = threading.Lock()


def _uses_atomics(kernel) -> bool:
    """True for kernels whose atomics two concurrent CPU launches could get wrong: Warp's CPU
    atomics are plain read-modify-writes (one launch runs on one thread), so launches over halves
    of the range would lose updates of a sum, a max or a min. An ``atomic_or`` of one constant
    (a flag bit, the same in every thread) is safe: a lost update writes the same bit. Read from
    the kernel's syntax tree (docstrings and comments that name atomics do not count)."""
    key = id(kernel)
    if key in _serial:
        return _serial[key]
    with _parse_lock:  # CPython 3.11's ast.parse is not thread-safe: two thread ranks parsing at once raised
        return _atomics_from_source(kernel, key)  # "SystemError: AST constructor recursion depth mismatch" (CI)


def _atomics_from_source(kernel, key) -> bool:
    if key not in _serial:
        source = getattr(getattr(kernel, "adj", None), "source", None)
        try:
            tree = ast.parse(textwrap.dedent(source)) if source is not None else None
        except SyntaxError:
            tree = None
        if tree is None:
            _serial[key] = True
        else:
            refs = [n for n in ast.walk(tree) if isinstance(n, ast.Attribute) and n.attr.startswith("atomic_")]
            calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and n.func in refs]
            bits = {ast.dump(c.args[-1]) for c in calls if c.func.attr == "atomic_or" and c.args}
            _serial[key] = bool(refs) and (any(c.func.attr != "atomic_or" for c in calls) or len(bits) > 1
                                           or len(calls) < len(refs))
    return _serial[key]


_overloads: dict = {}


def _concrete(kernel, args: list):
    """The overload of a generic kernel for ``args``, cached by their types: ``wp.launch`` of a
    generic kernel infers the argument types again at every launch (~0.1 ms of Python, a third of
    a small model's step)."""
    if not kernel.is_generic:
        return kernel
    key = (id(kernel), *((type(a), a.dtype, a.ndim) if wp.types.is_array(a) else type(a) for a in args))
    ovl = _overloads.get(key)
    if ovl is None:
        with _parse_lock:  # an overload parses the kernel's source again (ast.parse: see _uses_atomics)
            ovl = _overloads.get(key)
            if ovl is None:
                ovl = _overloads[key] = wp.overload(kernel, kernel.infer_argument_types(args))
    return ovl


def launch(kernel, n: int, inputs: list, device, threads: int | None = None, base: int = 0) -> None:
    """Launch ``kernel(start, *inputs)`` over items ``base .. base + n - 1``.

    On the CPU the range is cut into one contiguous chunk per thread, launched concurrently;
    on CUDA it is one launch (and can be captured in a graph). Kernels must write disjoint
    items per ``i``; kernels using atomics run as one CPU launch (see :func:`_uses_atomics`), and
    so does every launch while a CPU graph is being recorded (a capture records only the calling
    thread's launches: the pool's would run at once instead of being recorded).
    """
    device = resolve_device(device)
    if n <= 0:
        return
    args = [base, *inputs]
    kernel = _concrete(kernel, args)
    nthreads = 1  # CUDA, small ranges and captures: one launch, no thread count needed
    if device.is_cpu and n >= _MIN_SPLIT and not device.is_capturing:
        nthreads = cpu_threads() if threads is None else threads
        if nthreads > 1 and _uses_atomics(kernel):
            nthreads = 1
    if nthreads == 1:
        wp.launch(kernel, dim=n, inputs=args, device=device)
        return
    key = (id(kernel), str(device))
    if key not in _loaded:
        # Compile/load on this thread first: concurrent first launches would race on the module.
        # block_dim=1 is what a CPU launch without one resolves to; the module default (256, for
        # CUDA) would compile a variant no CPU launch uses (the whole module once more).
        kernel.module.load(device, 1)
        _loaded.add(key)
    bounds = np.linspace(0, n, nthreads + 1).astype(np.int64)
    pool = _get_pool(nthreads)
    futures = [
        pool.submit(wp.launch, kernel, dim=int(b - a), inputs=[base + int(a), *inputs], device=device)
        for a, b in zip(bounds[:-1], bounds[1:])
        if b > a
    ]
    for f in futures:
        f.result()


_cpu_tile_lock = threading.Lock()


def launch_tiled(kernel, blocks: int, inputs: list, device, block_dim: int = 256) -> None:
    """``wp.launch_tiled`` over ``blocks`` blocks; on the CPU one tile launch at a time per process.

    Warp's CPU tile kernels keep the pointer to their shared-memory arena in a static of the
    compiled module (``warp/native/tile.h``: "Ideally this would be thread_local, but LLVM's JIT
    doesn't support TLS yet"), so two Python threads in tile kernels of one module overwrite each
    other's arena: the suite segfaulted in the skin test's tile maximum with four thread ranks
    stepping at once. CUDA launches are not serialised."""
    device = resolve_device(device)
    if device.is_cpu:
        with _cpu_tile_lock:
            wp.launch_tiled(kernel, dim=[blocks], inputs=inputs, block_dim=block_dim, device=device)
    else:
        wp.launch_tiled(kernel, dim=[blocks], inputs=inputs, block_dim=block_dim, device=device)


def check_flags(flags: wp.array, context: str) -> None:
    """Read the device flags word (one host sync) and raise the error its first bit names.

    Args:
        flags: ``wp.array(int32, 1)`` set by kernels with ``atomic_or``.
        context: what was running, for the message (e.g. "advection step 120, t = 0.3 s").
    """
    from .errors import NeighborOverflowError, NonFiniteError, TooFewNeighborsError
    from .kernels import flags as F

    word = int(flags.numpy()[0])
    if word == 0:
        return
    if word & F.FLAG_NONFINITE:
        raise NonFiniteError(f"NaN or infinity produced during {context} (likely cause: a time step beyond the "
                             "stability limit, or a NaN in an input field)")
    if word & F.FLAG_NEIGHBOR_OVERFLOW:
        raise NeighborOverflowError(f"a neighbour buffer overflowed during {context}")
    if word & F.FLAG_TOO_FEW_NEIGHBORS:
        raise TooFewNeighborsError(f"a stencil had too few neighbours during {context}")
    raise RuntimeError(f"device flags {word:#x} set during {context}")
