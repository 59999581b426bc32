"""Small colour maps for particle output (USD ``displayColor``, quick plots).

Each map is a short table of control points sampled from the published map and interpolated
linearly in RGB; with nine points the result stays within a few 1/255 steps of the full
256-entry tables, which is plenty for colouring particles and keeps matplotlib out of the
dependencies.

References:
    viridis: S. van der Walt and N. Smith, matplotlib ``_cm_listed.py`` (2015).
    coolwarm: K. Moreland, "Diverging Color Maps for Scientific Visualization", ISVC 2009.
    tab10: the Tableau 10 palette (M. Stone, Tableau Software, 2016) as matplotlib's ``tab10``;
        a categorical map for integer labels such as the phase id: label k gets entry k mod 10.
"""

from __future__ import annotations

import numpy as np

from .errors import InvalidInputError

__all__ = ["CATEGORICAL", "COLORMAPS", "NAN_COLOR", "colormap"]

# Control points at t = 0, 1/8, ..., 1 (matplotlib viridis entries 0, 32, ..., 224, 255).
_VIRIDIS = (
    (0.267004, 0.004874, 0.329415),
    (0.282623, 0.140926, 0.457517),
    (0.229739, 0.322361, 0.545706),
    (0.172719, 0.448791, 0.557885),
    (0.127568, 0.566949, 0.550556),
    (0.157851, 0.683765, 0.501686),
    (0.369214, 0.788888, 0.382914),
    (0.678489, 0.863742, 0.189503),
    (0.993248, 0.906157, 0.143936),
)

# Moreland's 33-entry table (0-255 integers), every fourth entry: t = 0, 1/8, ..., 1.
_COOLWARM = tuple(
    (r / 255.0, g / 255.0, b / 255.0)
    for r, g, b in (
        (59, 76, 192),
        (98, 130, 234),
        (141, 176, 254),
        (184, 208, 249),
        (221, 221, 221),
        (245, 196, 173),
        (244, 154, 123),
        (222, 96, 77),
        (180, 4, 38),
    )
)

_GRAY = ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))

# matplotlib tab10 (0-255): blue, orange, green, red, purple, brown, pink, grey, olive, cyan.
_TAB10 = tuple(
    (r / 255.0, g / 255.0, b / 255.0)
    for r, g, b in (
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (127, 127, 127),
        (188, 189, 34),
        (23, 190, 207),
    )
)

_TABLES = {"viridis": _VIRIDIS, "coolwarm": _COOLWARM, "gray": _GRAY, "tab10": _TAB10}

#: Names accepted by :func:`colormap`.
COLORMAPS = tuple(_TABLES)

#: Categorical maps: a value is a label (rounded to the nearest integer), not a position in a range.
CATEGORICAL = ("tab10",)


def categorical_table(name: str) -> np.ndarray:
    """The colours of categorical map ``name``, float32 (K, 3); label k gets row k mod K."""
    return np.asarray(_TABLES[name], dtype=np.float32)

#: Colour given to NaN values (mid grey, outside every map's hue path except "gray").
NAN_COLOR = (0.5, 0.5, 0.5)


def colormap(name: str, values, vmin: float | None = None, vmax: float | None = None) -> np.ndarray:
    """Map scalar values to RGB colours.

    Values are normalised as :math:`t = (v - v_{min}) / (v_{max} - v_{min})`, clipped to
    :math:`[0, 1]` and looked up by linear interpolation between the map's control points.

    Args:
        name: one of :data:`COLORMAPS`.
        values: array-like of shape (N,), any real dtype.
        vmin: value mapped to the low end; default the smallest finite value.
        vmax: value mapped to the high end; default the largest finite value.

    Returns:
        float32 array of shape (N, 3), RGB in [0, 1]. NaN maps to :data:`NAN_COLOR`; a constant
        field (``vmin == vmax``) maps to the low colour; +/-inf clip to the ends. A categorical
        map (:data:`CATEGORICAL`) ignores the range: value v gets entry ``rint(v) mod K`` of its K
        colours (negative labels wrap too), NaN and +/-inf get :data:`NAN_COLOR`.

    Raises:
        InvalidInputError: unknown name, values not 1-D and real, or ``vmin > vmax``.

    Example:
        >>> colormap("gray", [0.0, 0.5, 1.0])[:, 0].tolist()
        [0.0, 0.5, 1.0]
        >>> c = colormap("tab10", [0, 1, 10])  # labels 0 and 10 share a colour, 1 has its own
        >>> bool((c[0] == c[2]).all()), bool((c[0] == c[1]).all())
        (True, False)
    """
    table = _TABLES.get(name)
    if table is None:
        raise InvalidInputError(f"unknown colormap {name!r}; valid names: {', '.join(COLORMAPS)}")
    v = np.asarray(values)
    if v.ndim != 1 or v.dtype.kind not in "biuf":
        raise InvalidInputError(f"colormap values must be a real 1-D array, got shape {v.shape} dtype {v.dtype}")
    v = v.astype(np.float64)
    finite = np.isfinite(v)
    if name in CATEGORICAL:
        stops = categorical_table(name)
        rgb = np.tile(np.asarray(NAN_COLOR, dtype=np.float32), (len(v), 1))
        rgb[finite] = stops[np.mod(np.rint(v[finite]), len(stops)).astype(np.int64)]
        return rgb
    lo = float(v[finite].min()) if finite.any() else 0.0
    hi = float(v[finite].max()) if finite.any() else 0.0
    # A single given bound still yields vmin <= vmax (the data may lie entirely beyond it).
    vmin = float(vmin) if vmin is not None else (lo if vmax is None else min(lo, float(vmax)))
    vmax = float(vmax) if vmax is not None else max(hi, vmin)
    if not (np.isfinite(vmin) and np.isfinite(vmax)) or vmin > vmax:
        raise InvalidInputError(f"colormap range must be finite with vmin <= vmax, got ({vmin}, {vmax})")

    span = vmax - vmin
    with np.errstate(invalid="ignore"):
        t = np.clip((v - vmin) / span, 0.0, 1.0) if span > 0 else np.zeros_like(v)
    stops = np.asarray(table, dtype=np.float64)
    x = np.linspace(0.0, 1.0, len(stops))
    nan = np.isnan(v)
    t[nan] = 0.0  # interp would propagate NaN; the colour is overwritten below
    rgb = np.stack([np.interp(t, x, stops[:, c]) for c in range(3)], axis=1)
    rgb[nan] = NAN_COLOR
    return rgb.astype(np.float32)
