"""Probe: "Warp error: unknown stream" in a capture on the main thread after thread ranks ran on
the same GPU (benchmarks/check_decomposed_device.py, H200, 2026-12-21: taylor_green failed after
cavity_ac's 2-rank run). Each case runs in a fresh process; prints what failed. Records nothing.

    PYTHONPATH=$PWD python3 benchmarks/probe_streams.py
"""

import subprocess
import sys

MINIMAL = r'''
import warp as wp
from concurrent.futures import ThreadPoolExecutor
wp.init()
d = "cuda:0"
a = wp.zeros(100, device=d)
def cap(tag):
    try:
        with wp.ScopedCapture(device=d) as c:
            a.fill_(1.0)
        wp.capture_launch(c.graph); wp.synchronize_device(d); print(tag, "capture ok")
    except Exception as e:
        print(tag, "capture FAILED:", e)
cap("main before threads")
pool = ThreadPoolExecutor(2)
pool.submit(lambda: (wp.zeros(10, device=d).fill_(2.0), wp.synchronize_device(d))).result()
cap("main after a thread launched")
pool.submit(cap, "in a thread").result()
cap("main after a thread captured")
def both(tag):
    import threading
    b = threading.Barrier(2)
    def f(i):
        b.wait(); cap(f"{tag} thread {i}")
    list(pool.map(f, range(2)))
both("two threads at once")
cap("main after two threads captured at once")
'''

CASES = [
    ("minimal Warp", [sys.executable, "-c", MINIMAL]),
    ("taylor_green alone", ["benchmarks/check_decomposed_device.py", "--scenes", "taylor_green", "--ranks", "2"]),
    ("heat then taylor_green", ["benchmarks/check_decomposed_device.py", "--scenes", "heat", "taylor_green",
                                "--ranks", "2"]),
    ("heat then taylor_green, graph off", ["benchmarks/check_decomposed_device.py", "--scenes", "heat",
                                           "taylor_green", "--ranks", "2", "--graph", "off"]),
    ("cavity_ac then taylor_green, graph off", ["benchmarks/check_decomposed_device.py", "--scenes", "cavity_ac",
                                                "taylor_green", "--ranks", "2", "--graph", "off"]),
]

for name, cmd in CASES:
    if cmd[0].endswith(".py"):
        cmd = [sys.executable] + cmd
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    lines = [ln[:300] for ln in (r.stdout + r.stderr).splitlines()
             if "capture" in ln or "error" in ln.lower() or "scene" in ln]
    print(f"== {name} (rc {r.returncode})")
    print("\n".join(lines[-12:]), flush=True)
