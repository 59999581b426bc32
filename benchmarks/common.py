"""Shared helpers of the benchmark scripts: timing, machine description, JSON records."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"


def timed(fn, repeat: int = 3, warmup: int = 1, sync=None) -> dict:
    """Run ``fn`` ``warmup`` times untimed, then ``repeat`` times; median and all times [s]."""
    for _ in range(warmup):
        fn()
        if sync:
            sync()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        if sync:
            sync()
        times.append(time.perf_counter() - t0)
    return {"median_s": float(np.median(times)), "min_s": float(np.min(times)), "times_s": times}


def machine(device: str | None = None) -> dict:
    import warp as wp

    info = {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpu": _cpu_name(),
        "cpu_cores_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "warp": wp.__version__,
        "numpy": np.__version__,
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "commit": _git_commit(),
    }
    if device is not None:
        d = wp.get_device(device)
        info["device"] = str(d)
        info["device_name"] = d.name
        if d.is_cuda and d.is_mempool_supported:
            info["mempool_release_threshold"] = wp.get_mempool_release_threshold(d)
    try:
        import scipy

        info["scipy"] = scipy.__version__
    except ImportError:  # pragma: no cover
        pass
    return info


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def _git_commit() -> str:
    """HEAD, or PNTWRKS_COMMIT where set: the device machines get the working tree with a
    .git that can lag it (a visit recorded the commit before the one it ran)."""
    if os.environ.get("PNTWRKS_COMMIT"):
        return os.environ["PNTWRKS_COMMIT"]
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent).stdout.strip()
    except OSError:
        return ""


def write_json(name: str, record: dict, out_dir: Path | None = None) -> Path:
    out = Path(out_dir or RESULTS)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(record, indent=2))
    os.replace(tmp, path)
    return path


def pyplot():
    """``matplotlib.pyplot`` on the file backend, or None where matplotlib is missing."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    return plt
