"""Readers and writers of the measurement files of issue 4 (formats: ``data/README.md``, ``data/schema.md``).

Three layouts told apart by their columns (:data:`LAYOUTS`): profile trace, raw point cloud of the disc (projected
here onto the standard profile), lost-motion test.  Values are converted to mm, rad, N*mm with the signs of SPEC
section 0.  NaN policy: NaN and infinite values are refused, never dropped.  Every error is one line
``file:line: column name: what is wrong`` (lines counted from 1, metadata lines included).
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from topomod.files import write_atomic
from topomod.model.errors import ModelInputError
from topomod.model.params import Gear, choose
from topomod.model.profile import curve
from topomod.model.units import RAD_PER_ARCSEC

__all__ = ["DataError", "ProfileData", "LostMotionData", "LAYOUTS", "OPTIONAL", "KINDS", "MIN_ROWS",
           "MAX_POINT_DEVIATION", "read_data", "project_points", "write_profile_csv", "write_lost_motion_csv"]

#: Columns of each layout with their unit or values; data/schema.md describes them (a test checks it agrees).
LAYOUTS: dict[str, dict[str, str]] = {
    "trace": {"tooth": "1 ... z_c", "flank": "right or left", "phi_rad": "rad", "deviation_um": "um"},
    "points": {"x_mm": "mm", "y_mm": "mm"},
    "lost-motion": {"torque_Nm": "N*m", "angle_arcsec": "arcsec", "branch": "loading or unloading"},
}
OPTIONAL = {"branch"}  # columns that may be left out
#: The kind of data each layout gives: ``read_data(kind=...)`` confirms one of these.
KINDS = {"profile": ("trace", "points"), "lost-motion": ("lost-motion",)}
MIN_ROWS = 10  # fewest data rows of a file
#: A measured point farther than this from the standard profile is refused (wrong gear or frame) [mm].
MAX_POINT_DEVIATION = 1.0

_FLANKS = {"right": 1, "left": -1}
_BRANCHES = {"loading": 1, "unloading": -1}
_UM = 1e-3  # mm per um


class DataError(ModelInputError):
    """A measurement file is malformed; the one-line message names the file, the line and the column."""


def _fail(path, line, column, message):
    where = f"{path}:{line}:" + (f" column {column}:" if column else "")
    raise DataError(f"{where} {message}".replace("\n", " "))


@dataclass(frozen=True, kw_only=True, eq=False)
class ProfileData:
    """Measured normal deviations of the disc profile, one row per point ``(n,)``."""

    tooth: np.ndarray
    """Tooth number k = 1 ... z_c (SPEC section 0) [-], int."""
    flank: np.ndarray
    """+1 right flank, -1 left flank [-], int8."""
    phi: np.ndarray
    """Mesh angle of the nominal point in [0, pi], root to tip on both flanks (left mirrored) [rad]."""
    deviation: np.ndarray
    """Normal deviation from the standard (unmodified) profile, + = excess material [mm]."""
    metadata: dict = field(default_factory=dict)
    """``# key: value`` lines of the file (strings)."""
    path: Path | None = None
    """File the data were read from, or None."""
    source: str = "trace"
    """'trace' (deviations given) or 'points' (projected from a point cloud)."""

    def __post_init__(self):
        _arrays(self, lambda d: d.source in ("trace", "points") and np.isin(d.flank, (-1, 1)).all()
                and ((d.phi >= 0) & (d.phi <= np.pi)).all() and np.isfinite(d.deviation).all(),
                "source 'trace' or 'points', flank +1 or -1, phi in [0, pi] rad, finite deviation",
                tooth=np.int64, flank=np.int8, phi=float, deviation=float)


@dataclass(frozen=True, kw_only=True, eq=False)
class LostMotionData:
    """Torque-angle record of a lost-motion test in test order, one row per reading ``(n,)``."""

    torque: np.ndarray
    """Output torque, input locked, + clockwise seen from +z [N*mm]."""
    angle: np.ndarray
    """Output rotation, + clockwise seen from +z [rad]."""
    branch: np.ndarray
    """+1 loading, -1 unloading, 0 not given [-], int8."""
    metadata: dict = field(default_factory=dict)
    """``# key: value`` lines of the file (strings)."""
    path: Path | None = None
    """File the data were read from, or None."""

    def __post_init__(self):
        _arrays(self, lambda d: np.isfinite(d.torque).all() and np.isfinite(d.angle).all()
                and np.isin(d.branch, (-1, 0, 1)).all(), "finite torque and angle, branch +1 (loading), "
                "-1 (unloading) or 0 (not given)", torque=float, angle=float, branch=np.int8)


def _arrays(obj, ok, needs, **dtypes):
    """Make the fields of a data record 1-D arrays of one length and check ``ok(obj)``, else say what it ``needs``."""
    arrays = {name: np.asarray(getattr(obj, name)).astype(dt, casting="same_kind") for name, dt in dtypes.items()}
    for name, value in {**arrays, "metadata": dict(obj.metadata)}.items():
        object.__setattr__(obj, name, value)
    shapes = ", ".join(f"{k} {a.shape}" for k, a in arrays.items())
    if len({a.shape for a in arrays.values()}) != 1 or next(iter(arrays.values())).ndim != 1 or not ok(obj):
        raise ModelInputError(f"{type(obj).__name__} needs {needs}, fields 1-D of one length (got {shapes})")


# -- reading --------------------------------------------------------------------------------------------
def read_data(path, *, gear: Gear | None = None, kind: str | None = None):
    """Read a measurement file into :class:`ProfileData` or :class:`LostMotionData` (internal units).

    The layout follows from the header; ``kind`` ('profile' or 'lost-motion') only confirms it.  Profile files
    (traces, point clouds) need ``gear`` (one design).  Raises :class:`DataError` naming file, line and column.
    """
    path = Path(path)
    if kind is not None:
        choose(kind, KINDS, "kind")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    metadata, header_line, header, lines, rows = _split(path, text)
    layout = _layout(path, header_line, header)
    found = next(k for k, layouts in KINDS.items() if layout in layouts)
    if kind is not None and kind != found:
        _fail(path, header_line, None, f"the columns {', '.join(header)} make a {found} file ({layout} layout), "
                                       f"but kind={kind!r} was asked")
    if len(rows) < MIN_ROWS:
        _fail(path, lines[-1] if lines else header_line, None, f"{len(rows)} data rows; at least {MIN_ROWS} needed")
    cols = {name: [row[j] for row in rows] for j, name in enumerate(header)}
    lines = np.asarray(lines)
    if found == "lost-motion":
        return _lost_motion(path, cols, lines, metadata)
    if gear is None or any(np.size(getattr(gear, n)) != 1 for n in ("pin_circle_radius", "pin_radius", "eccentricity")):
        _fail(path, header_line, None, "a profile file needs gear=Gear(...) of one design (scalar parameters) "
                                       "for the tooth numbers 1 ... z_c and the projection of points")
    if layout == "points":
        return _points(path, cols, lines, metadata, gear)
    tooth = _integers(path, "tooth", cols["tooth"], lines, gear.teeth)
    flank = _choices(path, "flank", cols["flank"], lines, _FLANKS)
    phi = _numbers(path, "phi_rad", cols["phi_rad"], lines)
    _first_bad(path, "phi_rad", (phi < 0) | (phi > np.pi), lines,
               lambda j: f"{cols['phi_rad'][j]!r} is outside [0, pi] (root 0, tip pi on both flanks)")
    deviation = _numbers(path, "deviation_um", cols["deviation_um"], lines) * _UM
    return ProfileData(tooth=tooth, flank=flank, phi=phi, deviation=deviation, metadata=metadata, path=path)


def _split(path, text):
    """Metadata, header (line number, names) and data rows (line numbers, fields) of a file's text."""
    metadata, header, header_line, lines, rows = {}, None, 0, [], []
    physical = text.split("\n")
    for number, raw in enumerate(physical, start=1):
        line = raw.rstrip("\r")
        if line.strip().startswith("#"):
            key, sep, value = (part.strip() for part in line.strip()[1:].partition(":"))
            if sep and key:  # a '#' line without ':' is a comment
                if key in metadata:
                    _fail(path, number, None, f"metadata key {key!r} is given twice")
                metadata[key] = value
            continue
        if not line.strip():
            continue
        fields = [f.strip() for f in next(csv.reader([line]))]
        if header is None:
            header, header_line = fields, number
            dup = next((n for i, n in enumerate(fields) if n in fields[:i]), None)
            if dup is not None:
                _fail(path, number, dup, "the header names this column twice")
        elif len(fields) != len(header):
            short = len(fields) < len(header)
            _fail(path, number, header[len(fields)] if short else header[-1],
                  f"{'missing value' if short else 'extra field(s) after the last column'}: the row has "
                  f"{len(fields)} fields, the header (line {header_line}) {len(header)}")
        else:
            lines.append(number)
            rows.append(fields)
    if header is None:
        _fail(path, max(len(physical) - (physical[-1] == ""), 1), None, "empty file: no header line")
    return metadata, header_line, header, lines, rows


def _layout(path, line, header):
    """The layout whose columns the header uses most; unknown or missing columns are errors."""
    names = set(header)
    layout = max(LAYOUTS, key=lambda k: len(names & set(LAYOUTS[k])))
    columns = LAYOUTS[layout]
    if not names & set(columns):
        _fail(path, line, header[0], "no known column in the header; allowed layouts: "
              + "; ".join(f"{name}: {', '.join(cols)}" for name, cols in LAYOUTS.items()))
    unknown = [n for n in header if n not in columns]
    if unknown:
        _fail(path, line, unknown[0], f"unknown in a {layout} file; allowed columns: {', '.join(columns)}")
    required = [n for n in columns if n not in OPTIONAL]
    missing = [n for n in required if n not in names]
    if missing:
        _fail(path, line, missing[0], f"missing from the header of a {layout} file; required: {', '.join(required)}")
    return layout


def _numbers(path, column, values, lines):
    """Finite floats of a column; the first bad value is reported with its line."""
    try:
        arr = np.array(values, dtype=float)
    except ValueError:
        for v, ln in zip(values, lines):
            try:
                float(v)
            except ValueError:
                _fail(path, ln, column, f"{v!r} is not a number")
    _first_bad(path, column, ~np.isfinite(arr), lines, lambda j: f"{values[j]!r} is not finite "
               "(NaN policy: NaN and infinite values are refused, never dropped)")
    return arr


def _first_bad(path, column, bad, lines, message):
    """Fail at the first row where ``bad`` is true; ``message(j)`` says what is wrong with row j."""
    if np.any(bad):
        j = int(np.argmax(bad))
        _fail(path, lines[j], column, message(j))


def _integers(path, column, values, lines, top):
    """Integers 1 ... ``top`` of a column (tooth numbers)."""
    ok = [bool(re.fullmatch(r"[+-]?[0-9]+", v)) and 1 <= int(v) <= top for v in values]
    _first_bad(path, column, np.logical_not(ok), lines,
               lambda j: f"{values[j]!r} is not a tooth number; allowed: integers 1 ... z_c = {top}")
    return np.array([int(v) for v in values], np.int64)


def _choices(path, column, values, lines, allowed):
    codes = [allowed.get(v.lower(), 0) for v in values]
    _first_bad(path, column, np.equal(codes, 0), lines,
               lambda j: f"{values[j]!r} is not known; allowed: {', '.join(map(repr, allowed))}")
    return np.array(codes, np.int8)


def _lost_motion(path, cols, lines, metadata):
    torque = _numbers(path, "torque_Nm", cols["torque_Nm"], lines) * 1e3
    angle = _numbers(path, "angle_arcsec", cols["angle_arcsec"], lines) * RAD_PER_ARCSEC
    for sign, name in ((1, "positive"), (-1, "negative")):
        if not np.any(sign * torque > 0):
            _fail(path, lines[-1], "torque_Nm", f"no {name} torque; a lost-motion test needs both signs")
    branch = (_choices(path, "branch", cols["branch"], lines, _BRANCHES) if "branch" in cols
              else np.zeros(torque.size, np.int8))
    return LostMotionData(torque=torque, angle=angle, branch=branch, metadata=metadata, path=path)


def _points(path, cols, lines, metadata, gear):
    x, y = (_numbers(path, name, cols[name], lines) for name in ("x_mm", "y_mm"))
    tooth, flank, phi, deviation, converged = project_points(gear, x, y)
    far = ~converged | (np.abs(deviation) > MAX_POINT_DEVIATION)
    _first_bad(path, "x_mm, y_mm", far, lines, lambda j: f"point ({cols['x_mm'][j]}, {cols['y_mm'][j]}) "
               + (f"is {abs(deviation[j]):.4g} mm from the standard profile (limit {MAX_POINT_DEVIATION} mm)"
                  if converged[j] else "does not project onto the standard profile")
               + "; check the gear and the frame (SPEC section 0: disc centre at the origin, eccentric direction +y)")
    return ProfileData(tooth=tooth, flank=flank, phi=phi, deviation=deviation, metadata=metadata, path=path,
                       source="points")


# -- projection onto the standard profile ---------------------------------------------------------------
def project_points(gear: Gear, x, y, *, iterations: int = 50):
    """Nearest points of the standard profile to the points ``(x, y)`` ``(n,)`` of the disc frame [mm].

    Start from the polar angle of each point (coarse table of the profile's polar angle against t over one
    tooth; the profile is star-shaped about O_c), then a vectorised Newton on t minimising the squared distance,
    stopping per point after a step below 1e-10 rad.  Returns ``(tooth, flank, phi, deviation, converged)``:
    tooth 1 ... z_c, flank +1 right / -1 left, mesh angle in [0, pi] mirrored on the left flank [rad], distance
    along the outward normal (+ = outside the disc, excess material) [mm], per-point convergence flag.
    """
    x, y = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
    par = dict(radius=gear.pin_circle_radius, eccentricity=gear.eccentricity, k1=gear.k1, ratio=gear.ratio,
               offset=gear.pin_radius)
    period = 2.0 * np.pi / gear.teeth  # tooth k + 1 is tooth k turned counterclockwise by this
    table_t = np.linspace(0.0, 2.0 * np.pi, 257)
    # polar angle clockwise from +y falls from 0 to -period over one tooth (t runs counterclockwise)
    table_angle = -np.unwrap(np.arctan2(*curve(table_t, **par)))
    ccw = np.mod(-np.arctan2(x, y), 2.0 * np.pi)
    turn = np.floor(ccw / period)
    t = 2.0 * np.pi * turn + np.interp(ccw - turn * period, table_angle, table_t)
    converged, active = np.zeros(t.size, bool), np.arange(t.size)
    for _ in range(iterations):
        px, py, dx, dy, ddx, ddy = curve(t[active], derivatives=2, **par)
        ex, ey = px - x[active], py - y[active]
        speed2 = dx * dx + dy * dy
        hess = speed2 + np.maximum(ex * ddx + ey * ddy, -0.9 * speed2)  # curvature term clamped: hess > 0
        step = np.clip(-(ex * dx + ey * dy) / hess, -0.25, 0.25)
        t[active] += step
        done = np.abs(step) < 1e-10
        converged[active[done]] = True
        active = active[~done]
        if active.size == 0:
            break
    px, py, dx, dy = curve(t, derivatives=1, **par)
    deviation = ((x - px) * dy - (y - py) * dx) / np.hypot(dx, dy)  # outward normal (y', -x')/|P'|, t runs ccw
    t = np.mod(t, 2.0 * np.pi * gear.teeth)
    k = np.minimum(np.floor(t / (2.0 * np.pi)), gear.teeth - 1)
    phi = np.clip(t - 2.0 * np.pi * k, 0.0, 2.0 * np.pi)
    left = phi >= np.pi  # the tip itself (phi = pi) is put on the left flank, the root on the right
    return (k.astype(np.int64) + 1, np.where(left, -1, 1).astype(np.int8), np.where(left, 2.0 * np.pi - phi, phi),
            deviation, converged)


# -- writing --------------------------------------------------------------------------------------------
def write_profile_csv(path, data: ProfileData, metadata: dict | None = None) -> Path:
    """Write ``data`` as a profile trace (deviation in um, 6 decimals), atomically; ``metadata`` defaults to
    ``data.metadata``.  Returns the path."""
    names = {1: "right", -1: "left"}
    rows = [f"{k},{names[int(f)]},{float(p)!r},{d / _UM:.6f}"
            for k, f, p, d in zip(data.tooth, data.flank, data.phi, data.deviation)]
    return _write(path, data.metadata if metadata is None else metadata, LAYOUTS["trace"], rows)


def write_lost_motion_csv(path, data: LostMotionData, metadata: dict | None = None) -> Path:
    """Write ``data`` as a lost-motion test (torque 6 significant digits in N*m, angle 4 decimals in arcsec),
    atomically; the branch column only when every row has one.  Returns the path."""
    given = data.branch != 0
    if given.any() and not given.all():
        raise ModelInputError("branch must be given on every row or on none to be written")
    names = {1: "loading", -1: "unloading"}
    rows = [f"{t / 1e3:.6g},{a / RAD_PER_ARCSEC:.4f}" + (f",{names[int(b)]}" if given.all() else "")
            for t, a, b in zip(data.torque, data.angle, data.branch)]
    columns = LAYOUTS["lost-motion"] if given.all() else ["torque_Nm", "angle_arcsec"]
    return _write(path, data.metadata if metadata is None else metadata, columns, rows)


def _write(path, metadata, columns, rows) -> Path:
    path = Path(path)
    head = []
    for key, value in metadata.items():
        key, value = str(key), str(value).strip()
        if not key or key != key.strip() or ":" in key or any(c in key + value for c in "\r\n"):
            raise ModelInputError(f"metadata key {key!r} must be non-empty, stripped, without ':' or line "
                                  f"breaks, and its value without line breaks")
        head.append(f"# {key}: {value}")
    text = "\n".join([*head, ",".join(columns), *rows]) + "\n"
    return write_atomic(path, text)
