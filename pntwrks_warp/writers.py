"""Output writers: HDF5 (+ XDMF sidecar for ParaView); USD is :mod:`pntwrks_warp.usd`.

Writers take plain NumPy arrays (call ``.numpy()`` on Warp arrays first) and write only the
fields they were asked for, so a scene that doesn't need a field doesn't pay for it on disk.

HDF5 layout (``pntwrks_format = 1``)::

    /                     attrs: pntwrks_format, dim, fields, run metadata (scene, version, ...)
    /frames/000000        attrs: index, step, time (time_units)
    /frames/000000/positions   (N, dim), attr units = "m"
    /frames/000000/<field>     (N,) or (N, k), attr units where the model states them
    /topology/polyvertex_N     0 .. N-1 (int32), once per particle count: the XDMF Polyvertex
                               connectivity (readers such as meshio need it as data)
    /restart              what an exact restart needs, outside the frames (not in the XDMF)
    /restart/static       written once: the particles at the start (original order), attrs
    /restart/slot0, slot1 the run's state at the newest two frames (attr ``frame``), each dataset
                          with a ``crc32`` attribute; overwritten in place, alternately

Every frame is flushed as soon as it is written and the XDMF sidecar is replaced atomically, so
an interrupted run keeps every finished frame and ParaView can open the series at any moment.
A frame's restart state is flushed before the frame is marked finished, into the slot that does
not hold the previous frame's, so at any moment (a kill included) the newest finished frame has
a finished restart state. The disk space a frame needs is reserved (``posix_fallocate``) before
HDF5 writes any of it: HDF5 cannot recover from a failed write (a later flush or close crashes the
process), so a full disk or a file-size limit must fail before HDF5 sees it.
Datasets are compressed with deflate (gzip level 1) and the byte-shuffle filter, the filters
every HDF5 build has (LZF, faster to write, is a plugin that ParaView's and VTK's HDF5 lack).
Files are opened without HDF5 file locking so a viewer or :func:`read_frame` can read them
while a run is still writing; :class:`OutputLock` keeps two runs out of one folder.
"""

from __future__ import annotations

import contextlib
import datetime
import errno
import fcntl
import json
import math
import operator
import os
import socket
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence
from xml.sax.saxutils import escape, quoteattr

import h5py
import numpy as np

from .errors import InvalidInputError, OutputError, PntwrksError

__all__ = ["FORMAT_VERSION", "Frame", "OutputLock", "RestartPoint", "WriterHDF5", "find_restart",
           "hdf5_failed", "list_frames", "make_folder", "read_frame"]

#: Version of the HDF5 layout, stored as the root attribute ``pntwrks_format``.
FORMAT_VERSION = 1

_FRAMES = "frames"
_TOPOLOGY = "topology"
_FRAME_ATTRS = ("index", "step", "time")  # written last: their presence marks a complete frame
_OWNED_ATTRS = ("pntwrks_format", "fields", "units")  # root attributes the writer owns (plus "dim")
_RESTART = "restart"
_STATIC = "static"
_SLOTS = ("slot0", "slot1")
_METADATA_MARGIN = 128 * 1024  # bytes reserved beyond the raw data for HDF5's headers, B-trees and heaps
_ABANDONED: list = []  # HDF5 files that failed: kept referenced so this process never frees (closes) them


def hdf5_failed() -> bool:
    """Whether an HDF5 file of this process failed to write and was left open: HDF5 may then
    crash when the process exits, so a command line ends with ``os._exit``."""
    return bool(_ABANDONED)
# h5py's own failures: OSError (I/O, unreadable objects), RuntimeError (library state), KeyError /
# ValueError / TypeError (damaged structures read back)
_H5_ERRORS = (OSError, RuntimeError, KeyError, ValueError, TypeError, AttributeError)


# ----------------------------------------------------------------------------------- validation


def _check_dim(dim) -> int:
    if isinstance(dim, bool) or dim not in (2, 3):
        raise InvalidInputError(f"dim must be 2 or 3, got {dim!r}")
    return int(dim)


def _check_names(fields, writer: str) -> tuple[str, ...]:
    if isinstance(fields, str):
        raise InvalidInputError(f"{writer}: fields must be a sequence of names, got the string {fields!r}")
    names = tuple(fields)
    for name in names:
        if not isinstance(name, str) or not name or "/" in name or name == "positions":
            raise InvalidInputError(
                f"{writer}: invalid field name {name!r} (non-empty, no '/', not 'positions')")
    if len(set(names)) != len(names):
        raise InvalidInputError(f"{writer}: duplicate field names in {list(names)}")
    return names


def _check_step_time(step, time) -> tuple[int, float]:
    try:
        step = operator.index(step)
    except TypeError:
        raise InvalidInputError(f"step must be an integer, got {step!r}") from None
    try:
        time = float(time)
    except (TypeError, ValueError):
        raise InvalidInputError(f"time must be a real number, got {time!r}") from None
    if not math.isfinite(time):
        raise InvalidInputError(f"time must be finite, got {time}")
    return step, time


def _check_positions(positions, dim: int) -> np.ndarray:
    pos = np.asarray(positions)
    if pos.ndim != 2 or pos.shape[1] != dim or pos.dtype.kind not in "biuf":
        raise InvalidInputError(
            f"positions must be a real array of shape (N, {dim}), got shape {pos.shape} dtype {pos.dtype}")
    return pos if pos.dtype.kind == "f" else pos.astype(np.float64)


def _check_fields(fields: Mapping[str, Any] | None, names: Sequence[str], n: int) -> dict[str, np.ndarray]:
    """Requested fields as arrays with first axis ``n``; extra entries are ignored on purpose."""
    fields = {} if fields is None else fields
    if not isinstance(fields, Mapping):
        raise InvalidInputError(f"fields must be a dict name -> array, got {type(fields).__name__}")
    missing = [name for name in names if name not in fields]
    if missing:
        raise InvalidInputError(f"missing requested field(s) {missing}; given {sorted(fields)}")
    out = {}
    for name in names:
        a = np.asarray(fields[name])
        if a.ndim not in (1, 2) or a.shape[0] != n or a.dtype.kind not in "biuf":
            raise InvalidInputError(
                f"field {name!r} must be a real array of shape ({n},) or ({n}, k), "
                f"got shape {a.shape} dtype {a.dtype}"
            )
        out[name] = a
    return out


# ------------------------------------------------------------------------------------------ HDF5


@dataclass
class Frame:
    """One frame read back from an HDF5 output file.

    Attributes:
        index: frame number in the file (0, 1, ...).
        step: solver step at which the frame was written.
        time: simulated time [s or declared dimensionless unit].
        positions: particle positions, shape (N, dim), dtype as written.
        fields: requested fields by name, shape (N,) or (N, k).
        metadata: root attributes of the file (run metadata plus ``pntwrks_format``, ``dim``,
            ``fields``).
    """

    index: int
    step: int
    time: float
    positions: np.ndarray
    fields: dict[str, np.ndarray]
    metadata: dict[str, Any]


def _attr_value(key: str, value):
    """Metadata value as something h5py stores as an attribute; strings become variable-length
    UTF-8 (stored in the global heap, so long texts such as a scene TOML fit)."""
    if isinstance(value, (str, bool, int, float, np.generic)):
        return value
    if isinstance(value, (list, tuple, np.ndarray)):
        arr = np.asarray(value)
        if arr.dtype.kind in "biuf":
            return arr
        if arr.ndim == 1 and all(isinstance(v, str) for v in arr.tolist()):
            return np.array(arr.tolist(), dtype=h5py.string_dtype())
    raise InvalidInputError(
        f"metadata[{key!r}] has unsupported type {type(value).__name__}; "
        "use str, bool, int, float or a list of them"
    )


def _from_attr(value):
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.ndarray) and value.dtype.kind in "OSU":
        return [v.decode() if isinstance(v, bytes) else str(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _open_read(path) -> tuple[Path, h5py.File]:
    path = Path(path)
    if not path.is_file():
        raise OutputError(f"no such output file: {path}")
    try:
        f = h5py.File(path, "r", locking=False)
        version = f.attrs.get("pntwrks_format")
    except _H5_ERRORS as e:
        raise OutputError(f"cannot read {path} as HDF5 (damaged or not HDF5): {e}") from None
    if version != FORMAT_VERSION:
        f.close()
        raise OutputError(
            f"{path} is not a pntwrks_warp HDF5 file (pntwrks_format={version!r}, expected {FORMAT_VERSION})")
    return path, f


def _complete_frames(f: h5py.File, damaged: dict | None = None) -> list[int]:
    """Sorted indices of frames whose attributes were written, i.e. that were finished. A group
    without them (an interrupted write) is unfinished; one that cannot be read is damaged (its
    index and the reason go into ``damaged``, if given)."""
    frames = f.get(_FRAMES)
    if frames is None:
        return []
    out = []
    for name in list(frames):
        try:
            g = frames.get(name)
            if not isinstance(g, h5py.Group):  # h5py gives None for a link to an unreadable object
                raise OutputError("its group is not a readable HDF5 group")
            if name.isdigit() and all(a in g.attrs for a in _FRAME_ATTRS):
                out.append(int(name))
        except (OutputError, *_H5_ERRORS) as e:
            if damaged is not None and name.isdigit():
                damaged[int(name)] = f"frame {int(name)} cannot be read: {e}"
    return sorted(out)


def _resolve_frame(path: Path, indices: list[int], frame) -> int:
    try:
        frame = operator.index(frame)
    except TypeError:
        raise InvalidInputError(f"frame must be an integer, got {frame!r}") from None
    if not indices:
        raise OutputError(f"{path} holds no frames")
    if frame < 0 and -frame <= len(indices):
        return indices[frame]
    if frame >= 0 and frame in indices:
        return frame
    n = len(indices)
    raise OutputError(
        f"frame {frame} not in {path}: available frames {indices[0]}..{indices[-1]} (or -{n}..-1)")


def list_frames(path) -> list[tuple[int, int, float]]:
    """List the finished frames of an HDF5 output file.

    Args:
        path: file written by :class:`WriterHDF5`.

    Returns:
        ``(index, step, time)`` for every frame, in index order.

    Raises:
        OutputError: the file is missing, damaged or is not a pntwrks_warp HDF5 file.
    """
    path, f = _open_read(path)
    with f:
        out = []
        try:
            for i in _complete_frames(f):
                a = f[_FRAMES][f"{i:06d}"].attrs
                out.append((int(a["index"]), int(a["step"]), float(a["time"])))
        except _H5_ERRORS as e:
            raise OutputError(f"cannot list the frames of {path} (damaged?): {e}") from None
        return out


def _read_frame_group(path: Path, f: h5py.File, index: int) -> Frame:
    g = f[_FRAMES][f"{index:06d}"]
    metadata = {k: _from_attr(v) for k, v in f.attrs.items()}
    names = metadata.get("fields", [])
    lost = [name for name in ["positions", *names] if name not in g]
    if lost:
        raise OutputError(f"frame {index} of {path} lacks dataset(s) {lost}")
    data = {}
    for name in ["positions", *names]:
        a = g[name][()]
        crc = g[name].attrs.get("crc32")  # files written before checksums have none
        if crc is not None and int(crc) != _crc(a):
            raise OutputError(f"frame {index} of {path}: {name} fails its checksum (the file is damaged)")
        data[name] = a
    return Frame(
        index=index,
        step=int(g.attrs["step"]),
        time=float(g.attrs["time"]),
        positions=data.pop("positions"),
        fields=data,
        metadata=metadata,
    )


def read_frame(path, frame: int = -1) -> Frame:
    """Read one frame of an HDF5 output file.

    Args:
        path: file written by :class:`WriterHDF5`.
        frame: frame index; negative values count from the end (``-1`` is the last frame).

    Returns:
        The :class:`Frame`, with the fields listed in the file's ``fields`` attribute.

    Raises:
        OutputError: missing or damaged file, missing frame (the message gives the available
            range), or a frame lacking a listed field.
        InvalidInputError: ``frame`` is not an integer.
    """
    path, f = _open_read(path)
    with f:
        index = _resolve_frame(path, _complete_frames(f), frame)
        try:
            return _read_frame_group(path, f, index)
        except _H5_ERRORS as e:
            raise OutputError(f"frame {index} of {path} cannot be read (damaged?): {e}") from None


# ------------------------------------------------------------------------------------ restart data


def _json(attrs) -> str:
    """Restart scalars as JSON (read back only by this module: infinities are kept as such)."""
    def plain(v):
        if isinstance(v, np.generic):
            return v.item()
        if isinstance(v, np.ndarray):
            return v.tolist()
        raise InvalidInputError(f"restart attribute of type {type(v).__name__} cannot be stored")

    return json.dumps(dict(attrs), default=plain)


def _crc(a: np.ndarray) -> int:
    return zlib.crc32(np.ascontiguousarray(a).reshape(-1).view(np.uint8))


def _read_checked(g: h5py.Group, what: str) -> dict[str, np.ndarray]:
    """Every dataset of ``g``, each checked against its ``crc32`` attribute."""
    out = {}
    for name in g:
        a = g[name][()]
        if "crc32" not in g[name].attrs or int(g[name].attrs["crc32"]) != _crc(a):
            raise OutputError(f"{what}/{name} fails its checksum")
        out[name] = a
    return out


@dataclass
class RestartState:
    """The state a run stored for an exact restart at one frame (see the module docstring).

    Attributes:
        frame, step, time: the frame it belongs to.
        arrays: name -> array (the model's and the run's state, internal order).
        attrs: the state's scalars (decoded JSON).
    """

    frame: int
    step: int
    time: float
    arrays: dict[str, np.ndarray]
    attrs: dict[str, Any]


@dataclass
class RestartPoint:
    """What :func:`find_restart` found: the frame to continue from, its restart state (None
    where the file keeps none for that frame: the continuation is then not bit-exact), the
    particles at the start (``static``: arrays and attrs, or None), notes for the user, and
    whether the file must be rebuilt from its intact frames (``salvage``)."""

    frame: Frame
    state: RestartState | None
    static: tuple[dict[str, np.ndarray], dict[str, Any]] | None
    notes: list[str] = field(default_factory=list)
    salvage: bool = False  # damage the continuation must not write into: a new file is made
    damaged: list[int] = field(default_factory=list)  # damaged frames (indices)


def _slot_frames(f: h5py.File) -> dict[str, int]:
    """Slot name -> the frame whose state it holds (-1: being written or invalidated)."""
    root = f.get(_RESTART)
    out = {}
    for name in _SLOTS:
        g = root.get(name) if root is not None else None
        out[name] = int(g.attrs.get("frame", -1)) if g is not None else -1
    return out


def _read_slot(f: h5py.File, name: str) -> RestartState:
    g = f[_RESTART][name]
    return RestartState(frame=int(g.attrs["frame"]), step=int(g.attrs["step"]), time=float(g.attrs["time"]),
                        arrays=_read_checked(g, f"/{_RESTART}/{name}"), attrs=json.loads(_from_attr(g.attrs["state"])))


def _read_static(f: h5py.File):
    g = f.get(_RESTART + "/" + _STATIC) if _RESTART in f else None
    if g is None or not g.attrs.get("complete", False):
        return None
    return _read_checked(g, f"/{_RESTART}/{_STATIC}"), json.loads(_from_attr(g.attrs["state"]))


def _try(fn, *args):
    """``(value, None)``, or ``(None, why)`` where reading failed."""
    try:
        return fn(*args), None
    except (OutputError, *_H5_ERRORS) as e:
        return None, str(e) if isinstance(e, OutputError) else f"{type(e).__name__}: {e}"


def find_restart(path, frame: int = -1) -> RestartPoint:
    """Find where a run stored in ``path`` can continue from, checking what it reads.

    Every finished frame is read back (checksums where stored), and so is the restart state.
    ``frame`` (default the newest finished one) is continued from with its restart state if the
    file keeps one for it (the newest two frames have one), else from the frame's fields (not
    bit-exact; said in ``notes``). Damaged frames before it are named in ``notes`` (the
    continuation does not read them); with damaged frames after it, ``salvage`` is set: the
    restart then writes a new file from the intact frames (see :meth:`WriterHDF5.open_for_restart`).

    Raises:
        OutputError: the file is missing, not a pntwrks file, holds no frames, or is damaged
            where the default restart needs it (the newest frame, its restart state, or frames
            after the one asked for by default); the message names the newest frame that reads
            back intact, with ``--frame`` / ``frame=``, and whether restarting from it is exact.
        InvalidInputError: ``frame`` is not an integer.
    """
    path, f = _open_read(path)
    with f:
        damaged = {}
        complete, why = _try(_complete_frames, f, damaged)
        if why is not None:
            raise OutputError(f"{path} is damaged: its list of frames cannot be read ({why}); no frame can be "
                              "recovered from it")
        frames = {}
        for i in complete:
            fr, why = _try(_read_frame_group, path, f, i)
            if why is None:
                frames[i] = fr
            else:
                damaged[i] = why
        slots, why = _try(_slot_frames, f)
        states, bad_state = {}, []
        for name, k in (slots or {}).items():
            if k >= 0:
                st, why = _try(_read_slot, f, name)
                if why is None:
                    states[st.frame] = st
                else:
                    bad_state.append(f"the restart state of frame {k}: {why}")
        static, why = _try(_read_static, f)
        if why is not None:
            bad_state.append(f"the particles at the start (/restart/static): {why}")
        intact = sorted(frames)
        newest = max([*complete, *damaged], default=None)
        if newest is None:
            raise OutputError(f"{path} holds no frames")
        default = frame == -1
        index = _resolve_frame(path, sorted({*complete, *damaged}) if default else sorted({*intact, *damaged}), frame)
        problems = []
        if index in damaged:
            problems.append(damaged[index])
        if default:  # the default continuation must not lose anything silently
            problems += [damaged[k] for k in sorted(damaged) if k > index]
            problems += [b for b in bad_state if f"frame {index}:" in b or "static" in b]
        if problems:
            usable = [k for k in intact if k < index or (k == index and index not in damaged)]
            if usable:
                k = usable[-1]
                exact = k in states and static is not None
                hint = (f"; frame {k} reads back intact: continue from it with --frame {k} (Simulation.restart(path, "
                        f"frame={k})), " + ("exact" if exact else "not bit-exact (no intact restart state for it)")
                        + ("" if static is not None else "; without the particles' start positions a run of moving "
                           "particles cannot continue")
                        + (f"; frames after {k} are dropped" if k < newest else "")
                        + "; the damaged file is kept beside the new one")
            else:
                hint = "; no frame reads back intact"
            raise OutputError(f"{path} is damaged: {'; '.join(problems)}{hint}")
        notes = []
        older = [k for k in sorted(damaged) if k < index]
        if older:
            notes.append(f"frames {older} of {path} are damaged ({damaged[older[0]]}): the continuation does not "
                         "depend on them; they are left out of the rebuilt USD")
        state = states.get(index)
        if state is None:
            notes.append(f"{path} keeps no intact restart state for frame {index} (only the newest frames have one, "
                         "with output.restart_data): the run continues from the frame's fields, not bit-exact")
        if static is None and bad_state:
            notes.append("; ".join(bad_state))
        return RestartPoint(frames[index], state, static, notes, salvage=any(k > index for k in damaged) or
                            bool(bad_state), damaged=sorted(damaged))


def _xdmf_item(h5name: str, dataset: str, shape: tuple[int, ...], dtype: np.dtype) -> str:
    kind, size = dtype.kind, dtype.itemsize
    number = {"f": "Float", "i": "Int", "u": "UInt"}[kind]
    if size == 1:
        number = "Char" if kind == "i" else "UChar"  # XDMF spells 8-bit integers this way
    dims = " ".join(str(s) for s in shape)
    return (
        f'<DataItem Dimensions="{dims}" NumberType="{number}" Precision="{size}" Format="HDF">'
        f"{escape(h5name)}:{escape(dataset)}</DataItem>"
    )


def _xdmf_grid(h5name: str, index: int, time: float, datasets: Mapping[str, Any], dim: int) -> str:
    """XML of one frame; cached per frame so rewriting the sidecar is a string join."""
    group = f"/{_FRAMES}/{index:06d}"
    pos = datasets["positions"]
    n = pos.shape[0]
    conn = _xdmf_item(h5name, f"/{_TOPOLOGY}/polyvertex_{n}", (n, 1), np.dtype(np.int32))
    lines = [
        f'      <Grid Name="frame_{index:06d}" GridType="Uniform">',
        f'        <Time Value="{time!r}"/>',
        f'        <Topology TopologyType="Polyvertex" NumberOfElements="{n}" NodesPerElement="1">',
        f"          {conn}",
        "        </Topology>",
        f'        <Geometry GeometryType="{"XY" if dim == 2 else "XYZ"}">',
        f"          {_xdmf_item(h5name, group + '/positions', pos.shape, pos.dtype)}",
        "        </Geometry>",
    ]
    for name, a in datasets.items():
        if name == "positions":
            continue
        kind = "Scalar" if len(a.shape) == 1 else "Vector" if a.shape[1] == 3 else "Matrix"
        lines += [
            f'        <Attribute Name={quoteattr(name)} AttributeType="{kind}" Center="Node">',
            f"          {_xdmf_item(h5name, group + '/' + name, a.shape, a.dtype)}",
            "        </Attribute>",
        ]
    lines.append("      </Grid>")
    return "\n".join(lines) + "\n"


class WriterHDF5:
    """Write a run as one HDF5 file, one group per frame, plus an XDMF sidecar for ParaView.

    Args:
        path: output file (``.h5``); parent directories are created. The sidecar is
            ``path.with_suffix(".xdmf")`` and refers to the HDF5 file by name, so keep them together.
        dim: spatial dimension, 2 or 3; positions are (N, dim).
        fields: names of the fields to write; only these are written.
        metadata: run metadata stored as root attributes (str, bool, int, float or lists of them),
            e.g. scene name, scene TOML text, version, device, dtype.
        compression: ``"gzip"`` (deflate level 1, default: every HDF5 reader has it), ``None``,
            or ``"lzf"`` (a little faster to write, but a plugin: ParaView and VTK cannot read it);
            compressed datasets are chunked with the byte-shuffle filter.
        units: field name -> unit string, stored as each dataset's ``units`` attribute
            (positions are always ``"m"``, frame times ``"s"``).
        mode: ``"w"`` truncate, ``"x"`` fail if the file exists, ``"a"`` continue an existing file
            with the same ``dim`` and ``fields`` (created if missing).

    Raises:
        InvalidInputError: bad ``dim``, field names, metadata, compression or mode.
        OutputError: the file cannot be created or opened, or (mode ``"a"``) has another layout.

    Example:
        >>> import numpy as np, tempfile, os
        >>> path = os.path.join(tempfile.mkdtemp(), "run.h5")
        >>> with WriterHDF5(path, dim=2, fields=["rho"]) as w:
        ...     w.write_frame(0, 0.0, np.zeros((4, 2)), {"rho": np.ones(4)})
        0
        >>> read_frame(path).fields["rho"].tolist()
        [1.0, 1.0, 1.0, 1.0]
    """

    def __init__(self, path, *, dim: int, fields: Sequence[str], metadata: Mapping[str, Any] | None = None,
                 compression: str | None = "gzip", mode: str = "w", units: Mapping[str, str] | None = None):
        self.path = Path(path)
        self.xdmf_path = self.path.with_suffix(".xdmf")
        self.dim = _check_dim(dim)
        self.fields = _check_names(fields, "WriterHDF5")
        if compression not in ("lzf", "gzip", None):
            raise InvalidInputError(f"compression must be 'lzf', 'gzip' or None, got {compression!r}")
        if mode not in ("w", "x", "a"):
            raise InvalidInputError(f"mode must be 'w', 'x' or 'a', got {mode!r}")
        self.compression = compression
        self.units = {"positions": "m", **{k: str(v) for k, v in (units or {}).items() if k in self.fields}}
        attrs = self._metadata_attrs(metadata or {})
        self._grids: list[str] = []
        self._next_index = 0
        append = mode == "a" and self.path.exists()
        self._file = None
        self._fd = None  # a descriptor of our own for the space reservation (see _reserve)
        self._broken = None  # why HDF5 failed (it cannot be used again in this process)
        need = _METADATA_MARGIN + sum(len(str(v)) for v in attrs.values())
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise OutputError(f"cannot create the folder of {self.path}: {e}") from None
        if not append:  # before HDF5 makes the file: its superblock is written whatever happens next
            self._check_free(need, "the file's metadata")
        try:
            # No file locking: a viewer or read_frame may open the file while the run writes.
            h5mode = "r+" if append else ("w" if mode == "a" else mode)
            self._file = h5py.File(self.path, h5mode, locking=False)
        except (OSError, RuntimeError) as e:
            raise OutputError(f"cannot open {self.path} for writing (mode {mode!r}): {e}") from None
        if append:
            self._check_layout()
            if units is None and "units" in self._file.attrs:  # a continued run keeps the file's units
                self.units = json.loads(_from_attr(self._file.attrs["units"]))
        try:
            self._reserve(need, "the file's metadata")
        except OutputError:
            self.close()
            raise
        with self._guard("the file's metadata"):
            if not append:
                self._file.attrs["pntwrks_format"] = FORMAT_VERSION
                self._file.attrs["dim"] = self.dim
                self._file.attrs["fields"] = np.array(self.fields, dtype=h5py.string_dtype())
                self._file.attrs["units"] = json.dumps(self.units)
                self._file.create_group(_FRAMES)
            for key, value in attrs.items():
                self._file.attrs[key] = value
            self._load_grids()
            self._file.flush()
        self._release()
        self._write_xdmf()

    # ------------------------------------------------------------------ failure handling
    @contextlib.contextmanager
    def _guard(self, what: str):
        """h5py's exceptions while writing ``what`` as :class:`OutputError`; after one, the
        writer refuses further work (HDF5's state is not to be trusted again)."""
        if self._file is None:
            raise OutputError(f"WriterHDF5 for {self.path} is closed")
        if self._broken is not None:
            raise OutputError(f"{self.path}: nothing more is written after the earlier failure ({self._broken})")
        try:
            yield
        except PntwrksError:
            raise
        except _H5_ERRORS as e:
            self._broken = f"writing {what} failed: {e}"
            raise OutputError(f"cannot write {what} to {self.path}: {e}") from None

    @property
    def broken(self) -> str | None:
        """Why writing failed (HDF5 is then left alone: see the module docstring), or None."""
        return self._broken

    def _reserve(self, nbytes: int, what: str) -> None:
        """Allocate ``nbytes`` past the end of the file before HDF5 writes ``what`` there, so a
        full disk or a file-size limit (RLIMIT_FSIZE) fails here, cleanly, and not inside HDF5.
        :meth:`_release` gives back what HDF5 did not use."""
        nbytes = int(nbytes)
        size = None
        try:
            if self._fd is None:
                self._fd = os.open(self.path, os.O_RDWR)
            size = os.fstat(self._fd).st_size
            os.posix_fallocate(self._fd, size, nbytes)
        except (OSError, AttributeError) as e:  # AttributeError: no posix_fallocate (macOS)
            if size is not None:
                with contextlib.suppress(OSError):
                    os.ftruncate(self._fd, size)  # a failed allocation may leave part of it
            code = getattr(e, "errno", None)
            if code in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT):
                raise OutputError(
                    f"no space to write {what} to {self.path}: it needs up to {nbytes / 2**20:.3g} MiB "
                    f"({os.strerror(code)}); every finished frame is kept") from None
            if code not in (None, errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS):
                raise OutputError(f"cannot reserve space for {what} in {self.path}: {e}") from None
            self._check_free(nbytes, what)  # no allocation on this file system: the free space at least

    def _check_free(self, nbytes: int, what: str) -> None:
        """The free space and the file-size limit, where nothing can be allocated ahead."""
        free = math.inf
        with contextlib.suppress(OSError):
            st = os.statvfs(self.path.parent)
            free = st.f_bavail * st.f_frsize
        with contextlib.suppress(ImportError, OSError, ValueError):
            import resource

            limit = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
            if limit != resource.RLIM_INFINITY:
                size = self.path.stat().st_size if self.path.exists() else 0
                free = min(free, limit - size)
        if free < nbytes:
            raise OutputError(f"no space to write {what} to {self.path}: it needs up to {nbytes / 2**20:.3g} MiB, "
                              f"{max(free, 0) / 2**20:.3g} MiB are free; every finished frame is kept")

    def _release(self) -> None:
        """Cut the file back to what HDF5 uses (after a flush): the unused part of the reservation."""
        if self._fd is None or self._broken is not None:
            return
        with contextlib.suppress(OSError, RuntimeError):
            used = self._file.id.get_filesize()  # HDF5's end of file: never below what it wrote
            if os.fstat(self._fd).st_size > used:
                os.ftruncate(self._fd, used)

    def _metadata_attrs(self, metadata: Mapping[str, Any]) -> dict[str, Any]:
        out = {}
        for key, value in metadata.items():
            if not isinstance(key, str) or not key:
                raise InvalidInputError(f"metadata keys must be non-empty strings, got {key!r}")
            if key in _OWNED_ATTRS:
                raise InvalidInputError(f"metadata key {key!r} is reserved by the writer")
            if key == "dim":
                if value != self.dim:
                    raise InvalidInputError(f"metadata['dim'] = {value!r} disagrees with dim = {self.dim}")
                continue
            out[key] = _attr_value(key, value)
        return out

    def _check_layout(self) -> None:
        a = self._file.attrs
        found = (a.get("pntwrks_format"), _from_attr(a.get("dim")), _from_attr(a.get("fields", np.array([]))))
        expected = (FORMAT_VERSION, self.dim, list(self.fields))
        if (found[0], found[1], list(found[2])) != expected or _FRAMES not in self._file:
            self._file.close()
            raise OutputError(
                f"cannot append to {self.path}: it has pntwrks_format={found[0]!r}, dim={found[1]!r}, "
                f"fields={found[2]!r}; the writer has format {FORMAT_VERSION}, dim={self.dim}, "
                f"fields={list(self.fields)}"
            )

    def _load_grids(self) -> None:
        frames = self._file[_FRAMES]
        indices = _complete_frames(self._file)
        self._grids = []
        for i in indices:
            g = frames[f"{i:06d}"]
            datasets = {"positions": g["positions"], **{name: g[name] for name in self.fields}}
            self._grids.append(_xdmf_grid(self.path.name, i, float(g.attrs["time"]), datasets, self.dim))
        self._next_index = indices[-1] + 1 if indices else 0

    def _truncate_after(self, index: int) -> None:
        """Delete frames after ``index`` and unfinished ones, so a restart overwrites the tail, and
        drop the restart state of frames after ``index`` (the slots are reused).

        HDF5 does not shrink the file; the freed space is reused by later frames only in part.
        """
        self._reserve(_METADATA_MARGIN, "the truncation of later frames")
        with self._guard(f"the truncation after frame {index}"):
            frames = self._file[_FRAMES]
            complete = set(_complete_frames(self._file))
            root = self._file.get(_RESTART)
            for name, k in _slot_frames(self._file).items():
                if k > index:
                    root[name].attrs["frame"] = -1
            for name in list(frames):
                if not name.isdigit() or int(name) > index or int(name) not in complete:
                    del frames[name]
            self._load_grids()
            self._file.flush()
        self._release()
        self._write_xdmf()

    @classmethod
    def open_for_restart(cls, path, frame: int = -1, salvage: bool = False) -> tuple[WriterHDF5, Frame]:
        """Reopen a run's file to continue it from one of its frames.

        Frames after the chosen one are deleted, so the restarted run overwrites the tail; the
        writer's next frame index follows the chosen frame. ``dim``, ``fields`` and the
        compression are taken from the file.

        Args:
            path: file written by :class:`WriterHDF5`.
            frame: frame to restart from; negative values count from the end.
            salvage: the file is damaged (:func:`find_restart` says so): it is renamed
                ``<name>.damaged`` (``.damaged.1``, ... if taken) and a new file is written with its
                intact frames up to ``frame`` (indices kept), its restart data where intact.

        Returns:
            ``(writer, frame)``: an open writer and the :class:`Frame` to restart from.

        Raises:
            OutputError: missing or damaged file, missing frame.
        """
        if salvage:
            return cls._salvage(Path(path), frame)
        start = read_frame(path, frame)
        _, f = _open_read(path)
        with f:
            try:
                compression = f[_FRAMES][f"{start.index:06d}"]["positions"].compression
            except _H5_ERRORS as e:
                raise OutputError(f"frame {start.index} of {path} cannot be read (damaged?): {e}") from None
        writer = cls(path, dim=start.metadata["dim"], fields=start.metadata.get("fields", []),
                     compression=compression, mode="a")
        try:
            writer._truncate_after(start.index)
        except BaseException:
            writer.close()
            raise
        return writer, start

    @classmethod
    def _salvage(cls, path: Path, frame: int) -> tuple[WriterHDF5, Frame]:
        point = find_restart(path, frame)  # raises if the frame itself is damaged
        start = point.frame
        old = path.with_name(path.name + ".damaged")
        k = 0
        while old.exists():
            k += 1
            old = path.with_name(f"{path.name}.damaged.{k}")
        try:
            os.replace(path, old)
        except OSError as e:
            raise OutputError(f"cannot set the damaged {path} aside as {old}: {e}") from None
        md = {k: v for k, v in start.metadata.items() if k not in (*_OWNED_ATTRS, "dim")}
        _, f = _open_read(old)
        with f:
            compression = f[_FRAMES][f"{start.index:06d}"]["positions"].compression
            units = json.loads(_from_attr(f.attrs["units"])) if "units" in f.attrs else None
            writer = cls(path, dim=start.metadata["dim"], fields=start.metadata.get("fields", []),
                         metadata=md, compression=compression, mode="x", units=units)
            try:
                if point.static is not None:
                    writer.write_static(*point.static)
                for i in _complete_frames(f):
                    if i > start.index or i in point.damaged:
                        continue
                    fr = _read_frame_group(old, f, i)
                    writer._next_index = i
                    st = point.state if i == start.index else None
                    writer.write_frame(fr.step, fr.time, fr.positions, fr.fields,
                                       restart=None if st is None else (st.arrays, st.attrs))
            except BaseException:
                writer.close()
                raise
        return writer, start

    @property
    def next_index(self) -> int:
        """Index the next written frame will get."""
        return self._next_index

    @property
    def closed(self) -> bool:
        return self._file is None

    def write_static(self, arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any]) -> None:
        """Store restart data that never changes during the run (``/restart/static``), once: e.g.
        the particles at the start. Each array gets a ``crc32`` attribute; ``attrs`` are stored as
        JSON. Call it before the first frame that has restart state."""
        arrays = {k: np.ascontiguousarray(v) for k, v in arrays.items()}
        text = _json(attrs)
        self._reserve(_METADATA_MARGIN + sum(a.nbytes for a in arrays.values()) + len(text), "the restart data")
        with self._guard("the restart data"):
            root = self._file.require_group(_RESTART)
            if _STATIC in root:
                del root[_STATIC]
            g = root.create_group(_STATIC)
            for key, a in arrays.items():
                g.create_dataset(key, data=a).attrs["crc32"] = _crc(a)
            g.attrs["state"] = text
            g.attrs["complete"] = True  # last: its presence means the group is whole
            self._file.flush()
        self._release()

    def _write_slot(self, index: int, step: int, time: float, arrays: dict, text: str) -> None:
        """Write the restart state of frame ``index`` into the slot not holding the newest state:
        invalidated first (flushed), overwritten in place where shapes agree, validated last."""
        root = self._file.require_group(_RESTART)
        slots = _slot_frames(self._file)
        name = min(_SLOTS, key=lambda k: slots[k])
        g = root.require_group(name)
        g.attrs["frame"] = -1
        self._file.flush()
        for key in list(g):
            if key not in arrays:
                del g[key]
        for key, a in arrays.items():
            if key in g and g[key].shape == a.shape and g[key].dtype == a.dtype:
                g[key][...] = a
            else:
                if key in g:
                    del g[key]
                g.create_dataset(key, data=a)  # contiguous, no filter: rewritten in place next time
            g[key].attrs["crc32"] = _crc(a)
        g.attrs["state"] = text
        g.attrs["step"] = step
        g.attrs["time"] = time
        g.attrs["frame"] = index
        self._file.flush()

    def write_frame(self, step: int, time: float, positions, fields: Mapping[str, Any] | None = None,
                    restart: tuple[Mapping[str, np.ndarray], Mapping[str, Any]] | None = None) -> int:
        """Write one frame and flush it to disk.

        Args:
            step: solver step number.
            time: simulated time.
            positions: array of shape (N, dim); N may change between frames.
            fields: dict name -> array of shape (N,) or (N, k); every requested field must be
                present, other entries are ignored.
            restart: ``(arrays, attrs)``: the state an exact restart from this frame needs
                (stored outside the frame, see the module docstring; attrs as JSON), or None.

        Returns:
            The index of the frame written.

        Raises:
            InvalidInputError: wrong shapes or a requested field missing (named in the message).
            OutputError: the writer is closed, or the disk is full (nothing of this frame is then
                written; the earlier frames are kept), or writing failed.
        """
        if self._file is None:
            raise OutputError(f"WriterHDF5 for {self.path} is closed")
        step, time = _check_step_time(step, time)
        pos = _check_positions(positions, self.dim)
        data = {"positions": pos, **_check_fields(fields, self.fields, pos.shape[0])}
        for key, a in data.items():
            # XDMF has no bool or half type: store them as uint8 / float32.
            if a.dtype.kind == "b" or a.dtype == np.float16:
                data[key] = a.astype(np.uint8 if a.dtype.kind == "b" else np.float32)
        state = text = None
        if restart is not None:
            state = {k: np.ascontiguousarray(v) for k, v in restart[0].items()}
            text = _json(restart[1])
        index = self._next_index
        nbytes = sum(a.nbytes for a in data.values()) * 1.1 + _METADATA_MARGIN
        if state is not None:
            nbytes += sum(a.nbytes for a in state.values()) + len(text)
        self._reserve(nbytes, f"frame {index}")
        with self._guard(f"frame {index}"):
            frames = self._file[_FRAMES]
            name = f"{index:06d}"
            if name in frames:  # an unfinished frame left by an interrupted run
                del frames[name]
            g = frames.create_group(name)
            filters = {}
            if self.compression is not None:
                filters = {"chunks": True, "compression": self.compression, "shuffle": True}
                if self.compression == "gzip":
                    filters["compression_opts"] = 1  # 10 % larger than level 4, a fifth faster
            n = pos.shape[0]
            topo = self._file.require_group(_TOPOLOGY)
            if f"polyvertex_{n}" not in topo:
                topo.create_dataset(f"polyvertex_{n}", data=np.arange(n, dtype=np.int32).reshape(n, 1), **filters)
            for key, a in data.items():
                ds = g.create_dataset(key, data=a, **filters)
                ds.attrs["crc32"] = _crc(a)  # read_frame checks it
                if key in self.units:
                    ds.attrs["units"] = self.units[key]
            if state is not None:  # flushed before the frame counts as finished
                self._write_slot(index, step, time, state, text)
            # Attributes last: read_frame and list_frames take their presence to mean "frame finished".
            g.attrs["time_units"] = "s"
            g.attrs["step"] = step
            g.attrs["time"] = time
            g.attrs["index"] = index
            self._file.flush()
            grid = _xdmf_grid(self.path.name, index, time, {k: g[k] for k in data}, self.dim)
        self._release()
        self._grids.append(grid)
        self._next_index = index + 1
        self._write_xdmf()
        return index

    def _write_xdmf(self) -> None:
        text = (
            '<?xml version="1.0" ?>\n<Xdmf Version="3.0">\n  <Domain>\n'
            '    <Grid Name="particles" GridType="Collection" CollectionType="Temporal">\n'
            + "".join(self._grids)
            + "    </Grid>\n  </Domain>\n</Xdmf>\n"
        )
        # Temp file then rename: a reader never sees a half-written sidecar.
        tmp = self.xdmf_path.with_name(f"{self.xdmf_path.name}.tmp{os.getpid()}")
        try:
            tmp.write_text(text, encoding="utf-8")
            os.replace(tmp, self.xdmf_path)
        except OSError as e:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise OutputError(f"cannot write XDMF sidecar {self.xdmf_path}: {e}") from None

    def close(self) -> None:
        """Flush and close the file (idempotent). After a failed write the HDF5 file is left
        open (closing it could crash the process); the frames finished before stay readable."""
        f, self._file = self._file, None
        try:
            if f is not None and self._broken is None:
                self._file = f  # for _reserve / _release
                with contextlib.suppress(OutputError):  # everything was flushed: closing writes little
                    self._reserve(_METADATA_MARGIN, "closing")
                try:
                    f.flush()
                    self._release()
                    f.close()
                except _H5_ERRORS as e:
                    self._broken = f"closing failed: {e}"
                    raise OutputError(f"cannot close {self.path}: {e}") from None
            if f is not None and self._broken is not None:
                _ABANDONED.append(f)
        finally:
            self._file = None
            if self._fd is not None:
                with contextlib.suppress(OSError):
                    os.close(self._fd)
                self._fd = None

    def __enter__(self) -> WriterHDF5:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ----------------------------------------------------------------------------------------- locking


class OutputLock:
    """Exclusive use of an output folder by one run: ``DIR/pntwrks.lock`` holds the owner's pid,
    host and start time, and an ``flock`` on it lasts as long as the owner's process (the kernel
    drops it when the process dies, however it dies).

    A second run refuses the folder, naming the first. A lock file whose ``flock`` is free was
    left by a run that did not end cleanly (killed): it is taken over, and ``stale`` tells whose
    it was.

    Args:
        folder: the output folder (created if missing).

    Raises:
        OutputError: the folder cannot be created or written, or another live run holds it.
    """

    NAME = "pntwrks.lock"

    def __init__(self, folder):
        self.folder = Path(folder)
        self.path = self.folder / self.NAME
        self.stale: dict | None = None
        self._fd = None
        make_folder(self.folder)
        for _ in range(10):  # retried if the file was replaced while we waited for it
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as e:
                raise OutputError(f"cannot write to the output folder {self.folder}: {e.strerror} "
                                  f"(creating {self.path})") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as e:
                owner = self._read(fd)
                os.close(fd)
                if e.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise OutputError(f"cannot lock the output folder {self.folder}: {e.strerror}") from None
                who = (f"pid {owner.get('pid', '?')} on host {owner.get('host', '?')}, started "
                       f"{owner.get('started', '?')}") if owner else "a process that has not written its name yet"
                raise OutputError(
                    f"the output folder {self.folder} is in use by another run ({who}; lock {self.path}): "
                    "wait for it to end or choose another --out") from None
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if not same:  # the previous owner removed the file between our open and flock
                os.close(fd)
                continue
            self._fd = fd
            break
        else:  # pragma: no cover - a folder whose lock file is replaced ten times over
            raise OutputError(f"cannot lock the output folder {self.folder}: its lock file keeps changing")
        self.stale = self._read(fd) or None
        me = {"pid": os.getpid(), "host": socket.gethostname(),
              "started": datetime.datetime.now().astimezone().isoformat(timespec="seconds")}
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(me) + "\n").encode(), 0)
        except OSError as e:
            self.release()
            raise OutputError(f"cannot write to the output folder {self.folder}: {e.strerror}") from None

    @staticmethod
    def _read(fd) -> dict:
        try:
            text = os.pread(fd, 4096, 0).decode("utf-8", "replace").strip()
            return json.loads(text) if text else {}
        except (OSError, ValueError):
            return {"pid": "?", "host": "?", "started": "?"}

    def release(self) -> None:
        """Remove the lock file and drop the lock (idempotent)."""
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(self.path)  # while still holding it: a waiting run then makes a new file
            with contextlib.suppress(OSError):
                os.close(self._fd)
            self._fd = None

    def __enter__(self) -> OutputLock:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def make_folder(folder) -> Path:
    """Create an output folder (and its parents), or raise :class:`OutputError` saying why not."""
    folder = Path(folder)
    if os.path.isdir(folder):  # (mkdir would ask the parent's permission first; isdir never raises)
        return folder
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputError(f"cannot create the output folder {folder}: a file of that name (or of a parent) "
                          "is in the way") from None
    except NotADirectoryError:
        raise OutputError(f"cannot create the output folder {folder}: a parent is a file, not a folder") from None
    except OSError as e:
        raise OutputError(f"cannot create the output folder {folder}: {e.strerror}") from None
    if not os.path.isdir(folder):
        raise OutputError(f"cannot create the output folder {folder}: a file of that name is in the way")
    return folder
