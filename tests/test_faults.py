"""Output faults end in one clean line and lose nothing that was finished.

Each case runs the command line in a subprocess (a crash there shows as a return code, not as a
dead test run): a full disk (a small tmpfs where this machine lets us mount one, else a file-size
limit, RLIMIT_FSIZE), two runs into one folder, folders that cannot be made, a damaged HDF5 file
and a SIGKILL in the middle of a run. After each, every finished frame must read back and a
``--restart`` must continue to the same frames as a run never interrupted (bit for bit).
"""

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from pntwrks_warp.errors import OutputError
from pntwrks_warp.writers import OutputLock, list_frames, read_frame

ROOT = Path(__file__).resolve().parents[1]

SCENE = """
[scene]
name = "fault vortex"
dim = 2
dtype = "float32"
[domain]
lo = [0.0, 0.0]
hi = [1.0, 1.0]
[particles]
method = "jittered"
spacing = 0.02
[[phases]]
phase = 1
shape = "ball"
center = [0.5, 0.75]
radius = 0.15
[motion]
velocity = "single_vortex"
period = 2.0
[time]
t_end = 2.0
cfl = 0.5
[output]
frames = 12
fields = ["phase", "color", "speed"]
color_by = "color"
usd = false
"""


def _env():
    env = dict(os.environ, PYTHONPATH=str(ROOT), PNTWRKS_CPU_THREADS="1")
    return env


def _cli(*args, timeout=300, preexec=None):
    return subprocess.run([sys.executable, "-m", "pntwrks_warp.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, env=_env(), preexec_fn=preexec, cwd=ROOT)


def _python(code, timeout=300):
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          timeout=timeout, env=_env(), cwd=ROOT)


def _error_line(proc) -> str:
    """The one error line of a failed command (nothing that looks like a traceback)."""
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-3000:])
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("pntwrks: error:")]
    assert len(lines) == 1, proc.stderr[-3000:]
    return lines[0]


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("scene") / "vortex.toml"
    p.write_text(SCENE)
    return p


@pytest.fixture(scope="module")
def reference(scene_file, tmp_path_factory):
    """The uninterrupted run every continuation is compared with."""
    out = tmp_path_factory.mktemp("reference")
    proc = _cli("run", scene_file, "--out", out, "--quiet", "--device", "cpu")
    assert proc.returncode == 0, proc.stderr
    return out


def _assert_same_frames(out, reference):
    assert list_frames(out / "run.h5") == list_frames(reference / "run.h5")
    for index, _, _ in list_frames(reference / "run.h5"):
        a, b = read_frame(reference / "run.h5", index), read_frame(out / "run.h5", index)
        assert np.array_equal(a.positions, b.positions), index
        for name in a.fields:
            assert np.array_equal(a.fields[name], b.fields[name]), (index, name)


def _all_frames_read(path):
    frames = list_frames(path)
    for index, _, _ in frames:
        read_frame(path, index)
    return frames


# ------------------------------------------------------------------------------------ disk full


@contextlib.contextmanager
def _small_disk(path: Path, size: str):
    """A tmpfs of ``size`` at ``path`` (yields its remount function), or None where mounting is not
    permitted (then the caller limits the file size instead)."""
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0 or not shutil.which("mount"):
        yield None
        return
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True)
    if proc.returncode != 0:
        yield None
        return
    try:
        yield lambda new: subprocess.run(["mount", "-o", f"remount,size={new}", str(path)], check=True)
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def _file_size_limit(nbytes):
    def set_limit():
        import resource

        resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, nbytes))  # Python ignores SIGXFSZ: writes get EFBIG

    return set_limit


def test_disk_full_is_one_line_keeps_frames_and_restarts(tmp_path, scene_file, reference):
    disk = tmp_path / "disk"
    with _small_disk(disk, "900k") as remount:
        out = disk / "o"
        limit = None if remount is not None else _file_size_limit(700_000)
        proc = _cli("run", scene_file, "--out", out, "--quiet", "--device", "cpu", preexec=limit)
        line = _error_line(proc)
        assert "OutputError: no space to write frame" in line and str(out / "run.h5") in line, line
        frames = _all_frames_read(out / "run.h5")  # every finished frame is whole
        assert 1 <= len(frames) < 13
        if remount is not None:
            remount("20m")
        proc = _cli("run", "--restart", out / "run.h5", "--quiet", "--device", "cpu")
        assert proc.returncode == 0, proc.stderr[-3000:]
        _assert_same_frames(out, reference)


def test_restart_skips_an_unfinished_frame(tmp_path, scene_file, reference):
    # a frame cut off mid-write (a kill, a crash): its group and a dataset exist, its attributes not
    import h5py

    out = tmp_path / "o"
    assert _cli("run", scene_file, "--out", out, "--quiet", "--device", "cpu", "--max-steps", 51).returncode == 0  # 3 frames of 17 steps
    n = len(list_frames(out / "run.h5"))
    with h5py.File(out / "run.h5", "r+") as f:
        g = f["frames"].create_group(f"{n:06d}")
        g.create_dataset("positions", data=np.zeros((3, 2)))
    assert [k for k, _, _ in list_frames(out / "run.h5")] == list(range(n))
    proc = _cli("run", "--restart", out / "run.h5", "--quiet", "--device", "cpu")
    assert proc.returncode == 0, proc.stderr[-3000:]
    _assert_same_frames(out, reference)


# ------------------------------------------------------------------------------------- SIGKILL

KILLED = """
import os, signal, sys
from pntwrks_warp import writers
from pntwrks_warp.cli import main

where, at = sys.argv[1], int(sys.argv[2])
write_frame, write_slot, crc = writers.WriterHDF5.write_frame, writers.WriterHDF5._write_slot, writers._crc
armed = []

def frame(self, *a, **k):
    if self.next_index == at:
        armed.append(0)
    index = write_frame(self, *a, **k)
    if where == "after_frame" and index == at:
        os.kill(os.getpid(), signal.SIGKILL)
    return index

def checksum(a):  # called after each dataset is written: 4 of the frame's, then the restart state's
    if where == "mid_slot" and armed:
        armed.append(0)
        if len(armed) == 7:  # the restart slot half overwritten
            os.kill(os.getpid(), signal.SIGKILL)
    return crc(a)

def slot(self, index, *a, **k):
    write_slot(self, index, *a, **k)
    if where == "mid_frame" and index == at:  # the frame's data and restart state are on disk, not its attributes
        os.kill(os.getpid(), signal.SIGKILL)

writers.WriterHDF5.write_frame, writers.WriterHDF5._write_slot, writers._crc = frame, slot, checksum
sys.exit(main(["run", sys.argv[3], "--out", sys.argv[4], "--quiet", "--device", "cpu"]))
"""


@pytest.mark.parametrize("where", ["after_frame", "mid_frame", "mid_slot"])
def test_sigkill_keeps_frames_and_restart_continues_exactly(tmp_path, scene_file, reference, where):
    out = tmp_path / "o"
    proc = subprocess.run([sys.executable, "-c", KILLED, where, "5", scene_file, out], capture_output=True,
                          text=True, timeout=300, env=_env(), cwd=ROOT)
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-3000:]
    frames = _all_frames_read(out / "run.h5")
    assert [k for k, _, _ in frames] == list(range(6 if where == "after_frame" else 5))
    proc = _cli("run", "--restart", out / "run.h5", "--quiet", "--device", "cpu")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "took over the lock" in proc.stderr  # the killed run could not remove its lock
    _assert_same_frames(out, reference)


# ------------------------------------------------------------------------------------- locking


def test_second_run_into_a_folder_in_use_is_refused(tmp_path, scene_file):
    out = tmp_path / "o"
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import sys, time
        from pntwrks_warp.writers import OutputLock
        lock = OutputLock({str(out)!r})
        print("locked", flush=True)
        time.sleep(120)
    """)], stdout=subprocess.PIPE, text=True, env=_env(), cwd=ROOT)
    try:
        assert holder.stdout.readline().strip() == "locked"
        proc = _cli("run", scene_file, "--out", out, "--quiet", "--device", "cpu")
        line = _error_line(proc)
        assert f"pid {holder.pid}" in line and "in use by another run" in line and "started" in line, line
        assert not (out / "run.h5").exists()  # refused before touching anything
        with pytest.raises(OutputError, match=f"pid {holder.pid} on host"):
            OutputLock(out)
    finally:
        holder.kill()
        holder.wait()
    # the holder died without cleaning up: its lock is stale and is taken over, with a note
    with OutputLock(out) as lock:
        assert lock.stale["pid"] == holder.pid
    assert not (out / OutputLock.NAME).exists()


# ------------------------------------------------------------------------------- output folders


def test_output_folder_that_cannot_be_made(tmp_path, scene_file):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    line = _error_line(_cli("run", scene_file, "--out", blocker / "sub", "--quiet", "--device", "cpu"))
    assert "cannot create the output folder" in line and "a parent is a file" in line, line
    line = _error_line(_cli("run", scene_file, "--out", blocker, "--quiet", "--device", "cpu"))
    assert "cannot create the output folder" in line, line


def test_read_only_output_folder(tmp_path, scene_file):
    ro = tmp_path / "ro"
    ro.mkdir()
    mounted = False
    if os.geteuid() == 0:  # root ignores permission bits: a read-only mount instead
        mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(ro)],
                                 capture_output=True).returncode == 0
        if not mounted:
            pytest.skip("running as root and no read-only mount permitted")
    else:
        ro.chmod(0o555)
    try:
        for out in (ro, ro / "sub"):
            line = _error_line(_cli("run", scene_file, "--out", out, "--quiet", "--device", "cpu"))
            assert str(ro) in line and ("Read-only file system" in line or "Permission denied" in line), line
    finally:
        if mounted:
            subprocess.run(["umount", "-l", str(ro)], capture_output=True)
        else:
            ro.chmod(0o755)


def test_output_folder_without_permission(tmp_path, scene_file):
    import tempfile

    base = Path(tempfile.mkdtemp())  # (pytest's own folders are closed to other users)
    base.chmod(0o755)
    locked = base / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        if os.geteuid() != 0:
            line = _error_line(_cli("run", scene_file, "--out", locked / "o", "--quiet", "--device", "cpu"))
        else:
            # root passes permission bits, and an unprivileged user cannot reach this Python: drop
            # to one after the imports, then make the folder and the lock as the run does
            proc = _python(f"""
                import os, sys
                from pntwrks_warp.errors import OutputError
                from pntwrks_warp.writers import OutputLock, make_folder
                os.setgid(65534)
                os.setuid(65534)
                for what in (lambda: make_folder({str(locked / "o")!r}), lambda: OutputLock({str(locked)!r})):
                    try:
                        what()
                    except OutputError as e:
                        print(f"pntwrks: error: OutputError: {{e}}", file=sys.stderr)
                sys.exit(2)
            """)
            assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
            lines = proc.stderr.strip().splitlines()
            assert len(lines) == 2, proc.stderr
            line = lines[0]
            assert "cannot write to the output folder" in lines[1] and "Permission denied" in lines[1], lines
        assert "cannot create the output folder" in line and "Permission denied" in line, line
    finally:
        locked.chmod(0o755)
        shutil.rmtree(base)


# ------------------------------------------------------------------------------------ damaged files


def _damage(path: Path, kind: str) -> None:
    size = path.stat().st_size
    with open(path, "r+b") as f:
        if kind == "tail_zeroed":  # the last 1 %: the newest frame
            f.seek(int(0.99 * size))
            f.write(b"\0" * (size - int(0.99 * size)))
        else:  # 64 bytes inverted in the middle of the file
            f.seek(size // 2)
            b = f.read(64)
            f.seek(size // 2)
            f.write(bytes(x ^ 0xFF for x in b))


@pytest.mark.parametrize("kind", ["tail_zeroed", "middle_flipped"])
def test_damaged_file_on_restart(tmp_path, scene_file, reference, kind):
    out = tmp_path / "o"
    shutil.copytree(reference, out)
    _damage(out / "run.h5", kind)
    proc = _cli("run", "--restart", out / "run.h5", "--quiet", "--device", "cpu")
    if kind == "middle_flipped" and proc.returncode == 0:
        # the bytes hit an older frame: the continuation does not need it, and says it is lost
        assert "are damaged" in proc.stderr and "pntwrks: note:" in proc.stderr, proc.stderr[-3000:]
        return
    line = _error_line(proc)
    assert f"{out / 'run.h5'} is damaged" in line, line
    frame = int(line.split("continue from it with --frame ")[1].split()[0])
    assert "exact" in line
    # the frame it names is usable: the continuation writes a new file from the intact frames
    # and arrives at the uninterrupted run's frames
    proc = _cli("run", "--restart", out / "run.h5", "--frame", frame, "--quiet", "--device", "cpu")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (out / "run.h5.damaged").exists() or "frames after" not in line
    _assert_same_frames(out, reference)


def test_restart_of_garbage_is_one_line(tmp_path):
    bad = tmp_path / "run.h5"
    bad.write_bytes(os.urandom(4096))
    line = _error_line(_cli("run", "--restart", bad, "--quiet"))
    assert f"cannot read {bad} as HDF5" in line, line
