"""Scenes: TOML files validated into dataclasses.

A scene file has one table per section below; every key is optional except where marked, and
an unknown key, a wrong type or an out-of-range value raises :class:`InvalidSceneError` naming
the key (``particles.spacing``) and, for a misspelt key, the nearest valid one. Lengths are in
metres, times in seconds; ``support`` and ``skin`` are multiples of the particle spacing. An
empty file is a valid scene (every key at its default). Each model reads some of the optional
tables (``[motion]``, ``[operator]``, ``[physics]``, ``[initial]``, ``[[boundary]]``,
``[[phases]]``, ``[neighbors]``) and refuses the others when given (:meth:`Scene.check_tables`),
so that nothing in a scene is silently ignored.

Example (the built-in default, ``pntwrks_warp/scenes/vortex2d.toml``)::

    [scene]
    name = "two-phase single vortex"
    model = "tracers"
    dim = 2
    [domain]
    lo = [0.0, 0.0]
    hi = [1.0, 1.0]
    [particles]
    method = "jittered"
    spacing = 0.0025
    ...
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Optional, Union

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

import numpy as np

from .config import from_dict, spec
from .errors import InvalidSceneError
from .models.registry import MODEL_NAMES

__all__ = [
    "Scene",
    "SceneInfo",
    "DomainSpec",
    "ParticlesSpec",
    "PhaseRegion",
    "NeighborsSpec",
    "MotionSpec",
    "TimeSpec",
    "OutputSpec",
    "load_scene",
    "apply_overrides",
    "parse_scene",
    "builtin_scenes",
    "DEFAULT_SCENE",
]

DEFAULT_SCENE = "vortex2d"
MAX_PARTICLES = 50_000_000
"""Most particles a scene may ask for (the point generator's own limit, and the periodic
lattice's): a guard against a spacing typo filling all memory."""
MAX_COORDINATE = 1e30
"""Largest |coordinate| of the domain's corners [m]."""
MAX_SCENE_BYTES = 16 * 2**20
"""Largest scene file read."""
OPTIONAL_TABLES = ("motion", "operator", "physics", "initial", "boundary", "phases", "neighbors")
"""Tables a model may or may not read (the others are read by every model)."""
_TABLE_NAMES = {"boundary": "[[boundary]]", "phases": "[[phases]]"}
_INT32_MAX = 2**31 - 1
MODELS = MODEL_NAMES
VELOCITY_FIELDS = ("single_vortex", "deformation_3d", "rigid_rotation", "uniform")
OPERATOR_METHODS = ("gfdm", "mls", "wls", "ls", "rbf", "sph")
MOVING_MODELS = ("tracers", "wcsph", "lagrangian_ns")  # models whose neighbour lists keep a skin


@dataclass
class SceneInfo:
    name: str = spec("unnamed", doc="human-readable name, stored in the outputs")
    description: str = spec("", doc="one line on what the scene shows (pntwrks scenes lists it)")
    model: str = spec("tracers", choices=MODELS, doc="the model (PDE) the scene runs")
    dim: int = spec(2, choices=(2, 3), doc="spatial dimension")
    dtype: str = spec("float32", choices=("float32", "float64"), doc="precision of positions and fields")
    device: str = spec("auto", doc="'auto' (CUDA when present), 'cpu' or 'cuda:N'")
    seed: int = spec(0, min=0, doc="seed of every random draw (jitter, scattered points)")


@dataclass
class DomainSpec:
    lo: Optional[list[float]] = spec(None, length=(2, 3), doc="lower corner [m]; default 0 on every axis")
    hi: Optional[list[float]] = spec(None, length=(2, 3), doc="upper corner [m]; default 1 on every axis")
    periodic: Optional[list[bool]] = spec(None, length=(2, 3), doc="per axis: wraps around")


@dataclass
class ParticlesSpec:
    shape: str = spec("box", choices=("box", "ball"), doc="filled region: the domain box or a ball")
    center: Optional[list[float]] = spec(None, length=(2, 3), doc="ball centre [m]")
    radius: Optional[float] = spec(None, gt=0.0, doc="ball radius [m]")
    method: str = spec("jittered", choices=("lattice", "jittered", "scattered"), doc="point generator")
    spacing: float = spec(0.01, gt=0.0, doc="mean particle spacing h [m]")
    jitter: float = spec(0.25, min=0.0, max=0.5, doc="jitter amplitude, in units of h")
    boundary: bool = spec(False, doc="add boundary points with outward normals")
    density: float = spec(1.0, gt=0.0, doc="mass density [kg/m^dim]: mass = density * volume")


@dataclass
class PhaseRegion:
    phase: int = spec(1, min=0, max=_INT32_MAX, doc="phase id given to particles inside the region (int32)")
    shape: str = spec("ball", choices=("ball", "box"), doc="region shape")
    center: Optional[list[float]] = spec(None, length=(2, 3), doc="ball centre [m]")
    radius: Optional[float] = spec(None, gt=0.0, doc="ball radius [m]")
    lo: Optional[list[float]] = spec(None, length=(2, 3), doc="box lower corner [m]")
    hi: Optional[list[float]] = spec(None, length=(2, 3), doc="box upper corner [m]")

    def validate(self, where):
        need = ("center", "radius") if self.shape == "ball" else ("lo", "hi")
        for k in need:
            if getattr(self, k) is None:
                raise InvalidSceneError(f"{where}: a {self.shape} region needs '{k}'")


@dataclass
class NeighborsSpec:
    support: Optional[float] = spec(None, gt=0.0, doc="support radius, in units of the spacing h; default 2.0 for "
                                    "tracers and on a domain periodic on every axis, 2.6 for wcsph (h = 1.3 dx), else 3.5 "
                                    "(a point in a corner of a box sees a quarter of its disc: order-2 operators need "
                                    "about 3.3 there)")
    skin: float = spec(0.5, min=0.0, doc="Verlet skin, in units of h: lists rebuilt after skin/2 moves")
    reorder: bool = spec(True, doc="sort particles by grid cell at each rebuild")
    min_neighbors: int = spec(0, min=0, doc="error if a particle has fewer neighbours")
    grid: str = spec("auto", choices=("auto", "hash", "cells"),
                     doc="grid of the list builds: wp.HashGrid, the cell list, or auto (the cell list)")
    cell_split: int = spec(2, choices=(1, 2, 3, 4), doc="cell list only: cells per list radius (support + skin) along each axis")


@dataclass
class MotionSpec:
    velocity: Optional[str] = spec(None, choices=VELOCITY_FIELDS,
                                   doc="built-in velocity field; default single_vortex in 2D, deformation_3d in 3D")
    period: float = spec(8.0, gt=0.0, doc="reversal period T of the vortex/deformation fields [s]")
    omega: float = spec(1.0, doc="angular velocity of rigid_rotation [rad/s]")
    center: Optional[list[float]] = spec(None, length=(2, 3), doc="rotation centre of rigid_rotation [m]")
    value: Optional[list[float]] = spec(None, length=(2, 3), doc="velocity of the uniform field [m/s]")
    scheme: str = spec("ab2", choices=("euler", "ab2"), doc="time integrator of the positions")


@dataclass
class TimeSpec:
    t_end: float = spec(1.0, gt=0.0, doc="end time [s]")
    dt: Optional[float] = spec(None, gt=0.0, doc="time step [s]; default from the CFL number")
    cfl: float = spec(0.25, gt=0.0, max=1.0, doc="CFL number: dt <= cfl * h / max|v| (wcsph: the acoustic one, "
                      "dt <= cfl * h / (c0 + max|v|))")
    max_steps: Optional[int] = spec(None, min=1, doc="stop after this many steps (smoke tests)")
    order: int = spec(2, choices=(1, 2, 3, 4), doc="field models: Adams-Bashforth order (1 = forward Euler)")
    safety: float = spec(0.9, gt=0.0, max=1.0, doc="field models and wcsph: dt = safety x the stability limit")
    force_dt: bool = spec(False, doc="accept a time.dt beyond the stability limit (the blow-up watch stays on)")
    blowup: float = spec(1e3, gt=1.0, doc="stop when |field| exceeds this x max(1, initial max |field|)")
    graph: str = spec("auto", choices=("auto", "on", "off"),
                      doc="field models and tracers: replay recorded steps as graphs (field models: one launch per "
                          "lcm(2, order) steps, no host work); 'auto': on CUDA where no step does host work, "
                          "'on': also on the CPU, and an error naming what prevents it")


@dataclass
class OperatorSpec:
    method: str = spec("gfdm", choices=OPERATOR_METHODS, doc="meshfree operator of the field models")
    order: int = spec(2, choices=(1, 2), doc="polynomial order of gfdm / mls / wls / ls")
    weight: Optional[str] = spec(None, doc="weight (gfdm: quartic, mls_gaussian; mls: mls_gaussian, ...; sph: "
                                 "wendland, cubic, gaussian); default per method")
    rbf: str = spec("phs3", doc="rbf kind: phs3, phs5, tps4, gaussian, mq, imq")
    epsilon: float = spec(1.0, gt=0.0, doc="rbf shape parameter")
    degree: int = spec(2, choices=(0, 1, 2), doc="rbf polynomial degree")
    layout: str = spec("auto", choices=("auto", "csr", "sell"),
                       doc="where the weights are kept and read from: 'sell' = a SELL-32 copy (coalesced loads on "
                           "GPUs; padding makes it 1.1-1.2x CSR), 'csr' = the lists' rows; 'auto': sell on CUDA, csr "
                           "on the CPU and for models that assemble a matrix (poisson)")


@dataclass
class BoundarySpec:
    tags: list[str] = spec(factory=lambda: ["boundary"], doc="boundary tags (xmin, xmax, ..., or 'boundary' = all)")
    type: str = spec("dirichlet", choices=("dirichlet", "neumann", "robin"), doc="a u + b du/dn = value")
    value: Union[float, str] = spec(0.0, doc="number or expression of x, y, z, r, t")
    field: Optional[str] = spec(None, doc="state field the condition applies to (default the model's first)")
    a: float = spec(1.0, doc="robin: coefficient of u")
    b: float = spec(0.0, doc="robin: coefficient of du/dn (outward normal)")


@dataclass
class OutputSpec:
    dir: str = spec("out", doc="output folder (the CLI's --out overrides it)")
    hdf5: bool = spec(True, doc="write run.h5 (+ run.xdmf for ParaView)")
    usd: bool = spec(True, doc="write run.usd (UsdGeom.Points, time-sampled)")
    frames: int = spec(50, min=1, doc="frames written after the initial one, evenly spaced in time")
    fields: Optional[list[str]] = spec(None, doc="per-particle fields to write; default the model's state fields "
                                       "(tracers: phase)")
    color_by: Optional[str] = spec(None, doc="field coloured into USD displayColor (and the PNG snapshots); "
                                   "'phase' colours each phase id with its own colour")
    colormap: Optional[str] = spec(None, choices=("viridis", "coolwarm", "gray", "tab10"),
                                   doc="colormap of color_by (default tab10 for color_by = 'phase', else viridis; "
                                   "tab10 is categorical: integer label k gets its colour k mod 10)")
    interface_phase: Optional[int] = spec(
        None, min=0, max=_INT32_MAX, doc="USD: also write the interface of this phase, each frame, as the animated "
        "UsdGeom.Mesh /World/interface (2D: UsdGeom.BasisCurves, closed polylines), by marching cubes of the "
        "phase's colour function at 0.5; "
        "needs 'phase' in fields and particles of at least two phases; nothing with usd = false")
    interface_resolution: int = spec(64, min=4, max=1024, doc="interface_phase: grid nodes of the marching cubes "
                                     "along the longest side of the phase's bounding box")
    width: Optional[float] = spec(None, gt=0.0, doc="USD point width [m]; default the spacing")
    png: bool = spec(False, doc="also write png/frame_XXXX.png of color_by (2D, or the mid z plane in 3D)")
    png_pixels: int = spec(512, min=16, max=8192, doc="PNG pixels along the longer side")
    png_range: Optional[list[float]] = spec(None, length=2, doc="fixed colour range [vmin, vmax] of every frame; default the first frame's")
    restart_data: bool = spec(True, doc="also store in run.h5 (outside the frames: /restart) the state an exact "
                              "restart from the newest frames needs")
    usd_save_every: int = spec(
        1, min=1, doc="rewrite the small USD root layer every this many frames (each frame's values go to "
        "their own clip file at once; the root names the frames that play)")


@dataclass
class Scene:
    """A whole scene; sections as in the module docstring. ``source`` is the TOML text."""

    scene: SceneInfo = spec(factory=SceneInfo)
    domain: DomainSpec = spec(factory=DomainSpec)
    particles: ParticlesSpec = spec(factory=ParticlesSpec)
    phases: list[PhaseRegion] = spec(factory=list)
    neighbors: NeighborsSpec = spec(factory=NeighborsSpec)
    motion: MotionSpec = spec(factory=MotionSpec)
    operator: OperatorSpec = spec(factory=OperatorSpec)
    physics: Any = spec(None, doc="the model's parameters (a table; keys per model)")
    initial: Any = spec(None, doc="initial value per state field: number or expression")
    boundary: list[BoundarySpec] = spec(factory=list)
    time: TimeSpec = spec(factory=TimeSpec)
    output: OutputSpec = spec(factory=OutputSpec)
    source: str = dataclasses.field(default="", init=False, repr=False, metadata={"doc": "scene text"})

    given: Optional[frozenset] = dataclasses.field(default=None, init=False, repr=False, compare=False,
                                                   metadata={"doc": "top-level tables of the source"})

    def validate(self, where=""):
        d = self.scene.dim
        dom = self.domain
        if dom.lo is None:
            dom.lo = [0.0] * d
        if dom.hi is None:
            dom.hi = [1.0] * d
        checks = [("domain.lo", dom.lo), ("domain.hi", dom.hi), ("domain.periodic", dom.periodic),
                  ("particles.center", self.particles.center), ("motion.center", self.motion.center),
                  ("motion.value", self.motion.value)]
        for k, r in enumerate(self.phases):
            checks += [(f"phases[{k}].center", r.center), (f"phases[{k}].lo", r.lo), (f"phases[{k}].hi", r.hi)]
        for key, v in checks:
            if v is not None and len(v) != d:
                raise InvalidSceneError(f"{key}: expected {d} entries for a {d}D scene, got {len(v)}")
        if dom.periodic is None:
            dom.periodic = [False] * d
        for a, (l, h) in enumerate(zip(dom.lo, dom.hi)):
            if not h > l:
                raise InvalidSceneError(f"domain.hi[{a}] = {h} must be greater than domain.lo[{a}] = {l}")
            if max(abs(l), abs(h)) > MAX_COORDINATE:
                raise InvalidSceneError(f"domain: corner coordinates up to {max(abs(l), abs(h)):g} m on axis {a}, beyond "
                                        f"the limit {MAX_COORDINATE:g} m (lengths to the power dim must stay finite)")
        p = self.particles
        if p.shape == "ball" and (p.center is None or p.radius is None):
            raise InvalidSceneError("particles: shape = 'ball' needs 'center' and 'radius'")
        ext = min(h - l for l, h in zip(dom.lo, dom.hi))
        if p.spacing > ext / 2:
            raise InvalidSceneError(f"particles.spacing = {p.spacing} is larger than half the domain's smallest side {ext}")
        n_est = self.estimated_particles()
        if n_est > MAX_PARTICLES:
            raise InvalidSceneError(f"particles.spacing = {p.spacing} would make about {n_est:.3g} particles (limit "
                                    f"{MAX_PARTICLES:.0e})")
        nb = self.neighbors
        moving = self.scene.model in MOVING_MODELS
        if nb.support is None:
            nb.support = 2.6 if self.scene.model == "wcsph" else \
                2.0 if self.scene.model == "tracers" or all(dom.periodic) else 3.5
        expected = self.expected_neighbors(nb.support)
        if expected < 1.0:
            least = ((2.0 / _unit_ball(d)) ** (1.0 / d))
            raise InvalidSceneError(f"neighbors.support = {nb.support:g} (in units of h) gives about "
                                    f"{max(expected, 0.0):.2g} neighbours per particle, fewer than one: use "
                                    f"neighbors.support >= {least:.3g}")
        radius = nb.support + (nb.skin if moving else 0.0)  # field models keep no skin
        diagonal = math.hypot(*(h - l for l, h in zip(dom.lo, dom.hi)))
        if radius * p.spacing > diagonal:
            raise InvalidSceneError(
                f"neighbors.support = {nb.support:g}" + (f" + skin {nb.skin:g}" if radius != nb.support else "")
                + f" (in units of h) is {radius * p.spacing:.3g} m, beyond the domain's diagonal {diagonal:.3g} m: "
                "every particle would be every other's neighbour")
        per = min(self.expected_neighbors(radius) + 1.0, n_est)  # a row holds at most every particle
        if n_est * per > _INT32_MAX:
            raise InvalidSceneError(
                f"neighbors.support = {nb.support:g}" + (f" + skin {nb.skin:g}" if radius != nb.support else "")
                + f" (in units of h) gives about {per:.3g} neighbours for each of about {n_est:.3g} particles, "
                f"{n_est * per:.3g} pairs: more than the neighbour lists' int32 limit {_INT32_MAX}")
        if self.motion.velocity is None:  # only models that move things read it
            self.motion.velocity = "single_vortex" if d == 2 else "deformation_3d"
        if self.motion.velocity == "deformation_3d" and d != 3:
            raise InvalidSceneError("motion.velocity = 'deformation_3d' needs scene.dim = 3")
        if self.motion.velocity == "single_vortex" and d != 2:
            raise InvalidSceneError("motion.velocity = 'single_vortex' needs scene.dim = 2 (use 'deformation_3d' in 3D)")
        for key in ("physics", "initial"):
            if getattr(self, key) is not None and not isinstance(getattr(self, key), dict):
                raise InvalidSceneError(f"{key}: expected a table")
        if self.motion.velocity == "uniform" and self.motion.value is None:
            raise InvalidSceneError("motion.velocity = 'uniform' needs motion.value")
        if self.scene.device != "auto" and not (self.scene.device == "cpu" or self.scene.device.startswith("cuda")):
            raise InvalidSceneError(f"scene.device: {self.scene.device!r} is not 'auto', 'cpu' or 'cuda:N'")
        if self.output.png and self.output.color_by is None:
            raise InvalidSceneError("output.png = true needs output.color_by (the field the snapshots show)")
        twice = sorted({f for f in self.output.fields or () if list(self.output.fields).count(f) > 1})
        if twice:
            raise InvalidSceneError(f"output.fields names {', '.join(map(repr, twice))} more than once")
        if self.output.fields is None and self.scene.model == "tracers":  # field models: their state, once made
            self.output.fields = ["phase"]
        o = self.output
        if o.colormap is None:
            o.colormap = "tab10" if o.color_by == "phase" else "viridis"
        if o.interface_phase is not None:  # like every USD option, it does nothing when usd = false
            if o.usd and o.fields is not None and "phase" not in o.fields:
                raise InvalidSceneError(f"output.interface_phase needs 'phase' in output.fields (the phase ids the "
                                        f"mesh is built from, and rebuilt from on restart), got {o.fields}")
        if self.output.color_by is not None and self.output.fields is not None and \
                self.output.color_by not in self.output.fields:
            raise InvalidSceneError(
                f"output.color_by = {self.output.color_by!r} must be one of output.fields {self.output.fields}"
            )

    def estimated_particles(self) -> float:
        """Particles the scene's generator makes, from above: the lattice nodes of the domain box
        (periodic: the cell-centred lattice), of the ball's bounding box for a ball, as
        :func:`pntwrks_warp.geometry.generate` counts them before it generates."""
        p, dom = self.particles, self.domain
        # floats throughout: a hostile spacing gives inf here, never an OverflowError
        ext = [h - l for l, h in zip(dom.lo, dom.hi)] if p.shape == "box" or any(dom.periodic) else \
            [2.0 * p.radius] * len(dom.lo)
        cells = [max(1.0, float(np.rint(e / p.spacing))) for e in ext]
        with np.errstate(over="ignore"):
            return float(np.prod(cells if any(dom.periodic) else [c + 1.0 for c in cells]))

    def expected_neighbors(self, support: float) -> float:
        """Neighbours (not counting itself) of an interior particle within ``support`` h on
        points of mean spacing h: the unit ball's measure times support^dim, less one."""
        d = self.scene.dim
        with np.errstate(over="ignore"):
            return _unit_ball(d) * float(np.float64(support) ** d) - 1.0

    def tables_given(self) -> set:
        """The optional tables (:data:`OPTIONAL_TABLES`) the scene gives: those of its source
        when it was parsed, else (a scene built in Python) those that differ from their defaults."""
        if self.given is not None:
            return set(self.given) & set(OPTIONAL_TABLES)
        out = {k for k in ("physics", "initial", "boundary", "phases") if getattr(self, k)}
        if self.operator != OperatorSpec():
            out.add("operator")
        m, default = self.motion, MotionSpec()
        if any(getattr(m, f.name) != getattr(default, f.name) for f in dataclasses.fields(m) if f.name != "velocity"):
            out.add("motion")
        if m.velocity not in (None, "single_vortex" if self.scene.dim == 2 else "deformation_3d"):
            out.add("motion")
        nb = dataclasses.replace(self.neighbors, support=None)
        if nb != NeighborsSpec():
            out.add("neighbors")
        return out

    def check_tables(self, reads, model: str, why: Optional[dict] = None) -> None:
        """Raise :class:`InvalidSceneError` naming the first optional table the scene gives that
        ``model`` does not read (``reads``: the tables it does; ``why``: per table, what decided it)."""
        given = self.tables_given()
        for table in OPTIONAL_TABLES:
            if table in given and table not in reads:
                name = _TABLE_NAMES.get(table, f"[{table}]")
                uses = ", ".join(_TABLE_NAMES.get(t, f"[{t}]") for t in OPTIONAL_TABLES if t in reads) or "none"
                raise InvalidSceneError(f"{name}: the {model} model does not read this table{(why or {}).get(table, '')} "
                                        f"and would ignore it; remove it (optional tables it reads: {uses})")


def _unit_ball(d: int) -> float:
    """Measure of the unit ball in ``d`` dimensions (pi in 2D, 4 pi / 3 in 3D)."""
    return math.pi ** (d / 2) / math.gamma(d / 2 + 1)


def _override_value(text: str):
    """A ``--set`` value read as TOML (``400``, ``1e-3``, ``true``, ``[0.0, 1.0]``, ``"text"``), and
    as a plain string where it is not TOML (``--set scene.name=my run``)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except (tomllib.TOMLDecodeError, ValueError, RecursionError):
        return text


def apply_overrides(data: dict, overrides) -> dict:
    """Set ``KEY=VALUE`` items (``physics.Re=400``, ``particles.spacing=0.01``,
    ``boundary[0].value=1``) in parsed scene ``data``; the result is validated like a file."""
    for item in overrides:
        key, sep, text = str(item).partition("=")
        parts = key.strip().split(".")
        if not sep or not all(parts):
            raise InvalidSceneError(f"--set {item!r}: expected KEY=VALUE, e.g. physics.Re=400 or particles.spacing=0.01")
        node = data
        for k, part in enumerate(parts):
            name, _, index = part.partition("[")
            where = ".".join(parts[:k + 1])
            last = k == len(parts) - 1
            if index:  # an array of tables: boundary[0], phases[1]
                if not index.endswith("]") or not index[:-1].isdigit():
                    raise InvalidSceneError(f"--set {item!r}: {part!r} is not NAME[INDEX]")
                items = node.get(name)
                i = int(index[:-1])
                if not isinstance(items, list) or not i < len(items) or not isinstance(items[i], dict):
                    have = len(items) if isinstance(items, list) else 0
                    raise InvalidSceneError(f"--set {item!r}: the scene has {have} [[{name}]] table(s), no {where}")
                if last:
                    raise InvalidSceneError(f"--set {item!r}: {where} is a table; set one of its keys")
                node = items[i]
                continue
            if last:
                node[name] = _override_value(text.strip())
            else:
                node = node.setdefault(name, {})
                if not isinstance(node, dict):
                    raise InvalidSceneError(f"--set {item!r}: {where} is a value, not a table")
    return data


def parse_scene(text: str, name: str = "<scene>", overrides=()) -> Scene:
    """Parse and validate TOML text, with ``--set`` style ``overrides`` (:func:`apply_overrides`)
    applied before validation (``source`` keeps the text as given)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InvalidSceneError(f"{name}: not valid TOML: {e}") from None
    except RecursionError:  # arrays or inline tables nested thousands deep
        raise InvalidSceneError(f"{name}: not valid TOML: nested too deeply") from None
    except ValueError as e:  # an integer beyond Python's digit limit
        raise InvalidSceneError(f"{name}: not valid TOML: {e}") from None
    data = apply_overrides(data, overrides)
    scene = from_dict(Scene, data)
    scene.source = text
    scene.given = frozenset(data)
    return scene


def builtin_scenes() -> dict[str, Path]:
    """Scenes shipped with the package, by name."""
    root = resources.files("pntwrks_warp.scenes")
    return {Path(p.name).stem: Path(str(p)) for p in root.iterdir() if p.name.endswith(".toml")}


def load_scene(path_or_name: str | Path | None = None, overrides=()) -> Scene:
    """Load a scene file, or a built-in scene by name (default: :data:`DEFAULT_SCENE`), with
    ``overrides`` (``["physics.Re=400"]``, :func:`apply_overrides`)."""
    key = DEFAULT_SCENE if path_or_name is None else str(path_or_name)
    path = Path(key)
    if not path.is_file():  # a folder of that name (e.g. an output dir) must not hide a built-in
        builtins = builtin_scenes()
        if key in builtins:
            path = builtins[key]
        elif path.is_dir():
            raise InvalidSceneError(f"scene {key!r} is a directory, not a scene file")
        else:
            near = difflib.get_close_matches(key, list(builtins), n=1, cutoff=0.6)
            hint = f" (did you mean {near[0]!r}?)" if near else f" (built-ins: {', '.join(sorted(builtins))})"
            raise InvalidSceneError(f"scene {key!r} is neither a file nor a built-in scene{hint}")
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_SCENE_BYTES + 1)
    except OSError as e:
        raise InvalidSceneError(f"{path}: cannot read the scene file: {e.strerror or e}") from None
    if len(data) > MAX_SCENE_BYTES:
        raise InvalidSceneError(f"{path}: larger than {MAX_SCENE_BYTES // 2**20} MiB; not a scene file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise InvalidSceneError(f"{path}: not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start}): a scene "
                                "file is TOML, which is UTF-8") from None
    return parse_scene(text, str(path), overrides)
