"""Readers and writers of the measurement files of issue 4 (formats: ``data/README.md``, ``data/schema.md``).

Three layouts told apart by their columns (:data:`LAYOUTS`): profile trace, raw point cloud of the disc (projected
here onto the standard profile), lost-motion test.  Values are converted to mm, rad, N*mm with the signs of SPEC
section 0.  NaN policy: NaN and infinite values are refused, never dropped.  Every error is one line
``file:line: column name: what is wrong`` (lines counted from 1, metadata lines included).  The reader streams
(one line at a time, rows converted in chunks of :data:`CHUNK_ROWS`): its memory is the arrays it keeps, within
the limits :data:`MAX_FILE_BYTES`, :data:`MAX_ROWS`, :data:`MAX_LINE_BYTES`, :data:`MAX_METADATA`; values beyond
the physical bounds :data:`MAX_POINT_DEVIATION`, :data:`MAX_LOST_MOTION_ANGLE` and a point measured twice are
refused too (data/README.md).
"""

from __future__ import annotations

import codecs
import csv
import hashlib
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from topomod.files import write_atomic
from topomod.model.errors import ModelInputError
from topomod.model.params import Gear, choose
from topomod.model.profile import curve
from topomod.model.units import MM_PER_UM, NMM_PER_NM, RAD_PER_ARCSEC

__all__ = ["DataError", "ProfileData", "LostMotionData", "LAYOUTS", "OPTIONAL", "KINDS", "MIN_ROWS", "MAX_ROWS",
           "MAX_FILE_BYTES", "MAX_LINE_BYTES", "MAX_METADATA", "CHUNK_ROWS", "MAX_POINT_DEVIATION",
           "MAX_LOST_MOTION_ANGLE", "read_data", "project_points", "write_profile_csv", "write_lost_motion_csv"]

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
#: Most data rows of a file: a million (a trace of 39 teeth x 2 flanks x 12 800 points; the arrays kept take 33 MB
#: for a trace, and the fit evaluates every walker on every point); more are refused at the first row too many.
MAX_ROWS = 1_000_000
#: Largest file [bytes], 200 MB (a million trace rows take ~37 MB): a larger one is refused before it is read.
MAX_FILE_BYTES = 200_000_000
#: Longest line [bytes], so that one line cannot fill the memory (a file with no line break).
MAX_LINE_BYTES = 65_536
#: Most ``# key: value`` metadata lines of a file.
MAX_METADATA = 1000
#: Rows read before they are converted: the text of at most this many rows is held at a time.
CHUNK_ROWS = 8192
#: A measured point farther than this from the standard profile is physically impossible (wrong gear, frame or
#: unit) and refused: a trace's |deviation_um| above 1000 um, a point cloud's point farther than 1 mm [mm].
MAX_POINT_DEVIATION = 1.0
#: Largest |angle_arcsec| of a lost-motion reading: 1 degree (lost motion and wind-up of a reducer at its rated
#: torque are a few arcmin) [arcsec].
MAX_LOST_MOTION_ANGLE = 3600.0

_FLANKS = {"right": 1, "left": -1}
_BRANCHES = {"loading": 1, "unloading": -1}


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
    sha256: str | None = None
    """sha256 (hex) of the bytes of the file read, None when not read from a file."""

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
    sha256: str | None = None
    """sha256 (hex) of the bytes of the file read, None when not read from a file."""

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
class _Bad(Exception):
    """A field that cannot be read: the message says why (the reader adds file, line and column)."""


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise _Bad(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise _Bad(f"{text!r} is not finite (NaN policy: NaN and infinite values are refused, never dropped)")
    return value


def _phi(text: str) -> float:
    value = _number(text)
    if not 0.0 <= value <= math.pi:
        raise _Bad(f"{text!r} is outside [0, pi] (root 0, tip pi on both flanks)")
    return value


def _deviation_um(text: str) -> float:
    value = _number(text)
    if abs(value) > MAX_POINT_DEVIATION / MM_PER_UM:
        raise _Bad(f"{text!r} is beyond the physical bound |deviation| <= {MAX_POINT_DEVIATION / MM_PER_UM:g} um "
                   f"(MAX_POINT_DEVIATION = {MAX_POINT_DEVIATION:g} mm from the standard profile); check the unit "
                   f"(um), the gear and the reference")
    return value


def _angle_arcsec(text: str) -> float:
    value = _number(text)
    if abs(value) > MAX_LOST_MOTION_ANGLE:
        raise _Bad(f"{text!r} is beyond the physical bound |angle| <= {MAX_LOST_MOTION_ANGLE:g} arcsec (1 degree, "
                   f"MAX_LOST_MOTION_ANGLE) of a lost-motion reading; check the unit (arcsec) and the zero")
    return value


def _tooth(top: int):
    def parse(text: str) -> int:
        # at most 20 characters: int() of a longer digit string is slow, and refused beyond 4300 digits
        if len(text) <= 20 and re.fullmatch(r"[+-]?[0-9]+", text) and 1 <= int(text) <= top:
            return int(text)
        raise _Bad(f"{text!r} is not a tooth number; allowed: integers 1 ... z_c = {top}")
    return parse


def _choice(allowed: dict):
    def parse(text: str) -> int:
        code = allowed.get(text.lower())
        if code is None:
            raise _Bad(f"{text!r} is not known; allowed: {', '.join(map(repr, allowed))}")
        return code
    return parse


def _floats(check=None):
    """Vectorised reader of a number column: ``texts -> (values, bad)``; ``check(values)`` is the range."""
    def convert(texts):
        try:
            values = np.array(texts, dtype=float)  # float() of each text, in C
        except ValueError:
            values = np.array([_float_or_nan(t) for t in texts], dtype=float)
        bad = ~np.isfinite(values)
        if check is not None:
            bad |= ~check(values)
        return values, bad
    return convert


def _float_or_nan(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return math.nan


def _codes(parse, dtype):
    """Vectorised reader of a column of few distinct values (tooth numbers, flank and branch names): ``parse`` of
    each distinct text, remembered (at most 4096 of them); 0 marks a bad value."""
    memo = {}

    def code(text):
        try:
            value = parse(text.strip())
        except _Bad:
            value = 0
        if len(memo) < 4096:
            memo[text] = value
        return value

    def convert(texts):
        values = np.array([memo[t] if t in memo else code(t) for t in texts], dtype=dtype)
        return values, values == 0
    return convert


def _columns(layout: str, gear) -> dict:
    """Column name -> (vectorised reader ``texts -> (values, bad)``, scalar reader raising :class:`_Bad` with
    the message) of a layout, in the order a row's fields are checked."""
    if layout == "trace":
        tooth = _tooth(gear.teeth)
        return {"tooth": (_codes(tooth, np.int64), tooth), "flank": (_codes(_choice(_FLANKS), np.int8),
                                                                     _choice(_FLANKS)),
                "phi_rad": (_floats(lambda v: (v >= 0.0) & (v <= math.pi)), _phi),
                "deviation_um": (_floats(lambda v: np.abs(v) <= MAX_POINT_DEVIATION / MM_PER_UM), _deviation_um)}
    if layout == "points":
        return {"x_mm": (_floats(), _number), "y_mm": (_floats(), _number)}
    return {"torque_Nm": (_floats(), _number),
            "angle_arcsec": (_floats(lambda v: np.abs(v) <= MAX_LOST_MOTION_ANGLE), _angle_arcsec),
            "branch": (_codes(_choice(_BRANCHES), np.int8), _choice(_BRANCHES))}


class _Lines:
    """The lines of a measurement file, read one at a time (at most :data:`MAX_LINE_BYTES` each, the whole at
    most :data:`MAX_FILE_BYTES`): iterating gives ``(line number, fields)`` of the header and the data rows;
    ``# key: value`` lines go to :attr:`metadata`; comments and blank lines are skipped; :attr:`digest` is the
    sha256 of every byte read and :attr:`number` the last line number."""

    def __init__(self, path: Path, fh):
        self.path, self.fh, self.metadata, self.number, self.offset = path, fh, {}, 0, 0
        self.digest = hashlib.sha256()

    def __iter__(self):
        path = self.path
        while raw := self.fh.readline(MAX_LINE_BYTES + 1):
            self.number += 1
            start, self.offset = self.offset, self.offset + len(raw)
            self.digest.update(raw)
            if self.offset > MAX_FILE_BYTES:  # the file grew after its size was checked, or is not a plain file
                _too_large(path, f"more than {MAX_FILE_BYTES} bytes")
            if len(raw) > MAX_LINE_BYTES:
                _fail(path, self.number, None, f"the line is longer than {MAX_LINE_BYTES} bytes (MAX_LINE_BYTES); "
                                               f"a measurement file has one row per line")
            if self.number == 1 and raw.startswith(codecs.BOM_UTF8):
                raw, start = raw[len(codecs.BOM_UTF8):], start + len(codecs.BOM_UTF8)
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError as exc:
                raise DataError(f"{path}: not UTF-8 text ({exc.reason} at byte {start + exc.start}, "
                                f"line {self.number})") from None
            line = (text[:-1] if text.endswith("\n") else text).rstrip("\r")
            stripped = line.strip()
            if stripped.startswith("#"):
                key, sep, value = (part.strip() for part in stripped[1:].partition(":"))
                if sep and key:  # a '#' line without ':' is a comment
                    if key in self.metadata:
                        _fail(path, self.number, None, f"metadata key {key!r} is given twice")
                    if len(self.metadata) >= MAX_METADATA:
                        _fail(path, self.number, None, f"more than {MAX_METADATA} metadata lines (MAX_METADATA)")
                    self.metadata[key] = value
                continue
            if not stripped:
                continue
            if '"' in line or "\r" in line:
                try:
                    fields = next(csv.reader([line]))
                except csv.Error as exc:
                    _fail(path, self.number, None, f"not a CSV row ({exc})")
            else:  # no quotes: the csv module's split, faster
                fields = line.split(",")
            yield self.number, fields  # spaces around a field are stripped where it is read


def _too_large(path, what):
    raise DataError(f"{path}: {what}; a measurement file may hold at most {MAX_FILE_BYTES} bytes (MAX_FILE_BYTES, "
                    f"{MAX_FILE_BYTES / 1e6:g} MB) and {MAX_ROWS} data rows (MAX_ROWS): split it or thin it")


def read_data(path, *, gear: Gear | None = None, kind: str | None = None):
    """Read a measurement file into :class:`ProfileData` or :class:`LostMotionData` (internal units).

    The layout follows from the header; ``kind`` ('profile' or 'lost-motion') only confirms it.  Profile files
    (traces, point clouds) need ``gear`` (one design).  Rows are read one at a time into typed arrays: memory
    grows with the rows kept (33 bytes a trace row), not with the file's text; a file over
    :data:`MAX_FILE_BYTES` or :data:`MAX_ROWS` is refused.  Raises :class:`DataError` naming file, line and
    column.
    """
    path = Path(path)
    if kind is not None:
        choose(kind, KINDS, "kind")
    if (size := path.stat().st_size) > MAX_FILE_BYTES:
        _too_large(path, f"{size} bytes")
    with open(path, "rb") as fh:
        lines = _Lines(path, fh)
        rows = iter(lines)
        header_line, header = next(rows, (None, None))
        if header is None:
            _fail(path, max(lines.number, 1), None, "empty file: no header line")
        header = [name.strip() for name in header]
        dup = next((n for i, n in enumerate(header) if n in header[:i]), None)
        if dup is not None:
            _fail(path, header_line, dup, "the header names this column twice")
        layout = _layout(path, header_line, header)
        found = next(k for k, layouts in KINDS.items() if layout in layouts)
        if kind is not None and kind != found:
            _fail(path, header_line, None, f"the columns {', '.join(header)} make a {found} file ({layout} "
                                           f"layout), but kind={kind!r} was asked")
        if found == "profile" and (gear is None or any(np.size(getattr(gear, n)) != 1 for n in
                                                       ("pin_circle_radius", "pin_radius", "eccentricity"))):
            _fail(path, header_line, None, "a profile file needs gear=Gear(...) of one design (scalar parameters) "
                                           "for the tooth numbers 1 ... z_c and the projection of points")
        columns = {name: spec for name, spec in _columns(layout, gear).items() if name in header}
        cols, numbers = _read_rows(path, rows, header, header_line, columns)
        metadata, digest = lines.metadata, lines.digest.hexdigest()
    n = len(numbers)
    if n < MIN_ROWS:
        _fail(path, numbers[-1] if n else header_line, None, f"{n} data rows; at least {MIN_ROWS} needed")
    common = dict(metadata=metadata, path=path, sha256=digest)
    if found == "lost-motion":
        return _lost_motion(path, cols, numbers, common)
    if layout == "points":
        return _points(path, cols, numbers, common, gear)
    _unique(path, numbers, (cols["tooth"], cols["flank"], cols["phi_rad"]),
            lambda j: f"tooth {cols['tooth'][j]}, flank {'right' if cols['flank'][j] > 0 else 'left'}, "
                      f"phi_rad {float(cols['phi_rad'][j])!r}")
    return ProfileData(tooth=cols["tooth"], flank=cols["flank"], phi=cols["phi_rad"],
                       deviation=cols["deviation_um"] * MM_PER_UM, **common)


def _read_rows(path, rows, header, header_line, columns):
    """The data rows into one array per column and their line numbers.  The text of at most
    :data:`CHUNK_ROWS` rows is held at a time: each chunk is converted and checked column by column (vectorised),
    and the first bad field in file order (row, then the order of ``columns``) is reported, as a ragged row is
    (after the rows before it)."""
    where = [header.index(name) for name in columns]
    kept = {name: [] for name in columns}
    lines, pending, numbers, count, width = [], [], [], 0, len(header)

    def flush():
        texts = list(zip(*pending))
        first = None
        for name, j in zip(columns, where):
            values, bad = columns[name][0](texts[j])
            kept[name].append(values)
            if bad.any() and (first is None or int(np.argmax(bad)) < first[0]):
                first = (int(np.argmax(bad)), name, texts[j][int(np.argmax(bad))])
        if first is not None:
            row, name, text = first
            try:
                columns[name][1](text.strip())
            except _Bad as exc:
                _fail(path, numbers[row], name, str(exc))
            raise AssertionError(f"{name} {text!r}: the vectorised and the scalar check disagree")  # pragma: no cover
        lines.append(np.array(numbers, dtype=np.int64))
        pending.clear()
        numbers.clear()

    for number, fields in rows:
        if len(fields) != width or count >= MAX_ROWS:
            if pending:
                flush()  # a bad value on an earlier row comes first
            if count >= MAX_ROWS:
                _fail(path, number, None, f"more than {MAX_ROWS} data rows; a measurement file may hold at most "
                                          f"{MAX_ROWS} (MAX_ROWS): split it or thin it")
            short = len(fields) < width
            _fail(path, number, header[len(fields)] if short else header[-1],
                  f"{'missing value' if short else 'extra field(s) after the last column'}: the row has "
                  f"{len(fields)} fields, the header (line {header_line}) {width}")
        pending.append(fields)
        numbers.append(number)
        count += 1
        if len(pending) == CHUNK_ROWS:
            flush()
    if pending:
        flush()
    cols = {name: np.concatenate(parts) if parts else np.empty(0) for name, parts in kept.items()}
    return cols, np.concatenate(lines) if lines else np.empty(0, np.int64)


def _unique(path, numbers, keys, describe):
    """Fail at the first row (in file order) that repeats an earlier row's ``keys`` (arrays ``(n,)``);
    ``describe(j)`` names row j's key."""
    order = np.lexsort(keys[::-1])  # stable: within equal keys, file order
    same = np.ones(order.size - 1, bool)
    for key in keys:
        k = key[order]
        same &= k[1:] == k[:-1]
    if not same.any():
        return
    first = np.maximum.accumulate(np.where(np.r_[False, same], 0, np.arange(order.size)))  # group start
    repeats = np.flatnonzero(np.r_[False, same])
    p = repeats[np.argmin(order[repeats])]
    j, i = order[p], order[first[p]]
    _fail(path, numbers[j], None, f"duplicate of line {numbers[i]}: {describe(j)} is given twice")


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


def _first_bad(path, column, bad, lines, message):
    """Fail at the first row where ``bad`` is true; ``message(j)`` says what is wrong with row j."""
    if np.any(bad):
        j = int(np.argmax(bad))
        _fail(path, lines[j], column, message(j))


def _lost_motion(path, cols, lines, common):
    torque = cols["torque_Nm"] * NMM_PER_NM
    angle = cols["angle_arcsec"] * RAD_PER_ARCSEC
    for sign, name in ((1, "positive"), (-1, "negative")):
        if not np.any(sign * torque > 0):
            _fail(path, lines[-1], "torque_Nm", f"no {name} torque; a lost-motion test needs both signs")
    branch = cols["branch"] if "branch" in cols else np.zeros(torque.size, np.int8)
    return LostMotionData(torque=torque, angle=angle, branch=branch, **common)


def _points(path, cols, lines, common, gear):
    x, y = cols["x_mm"], cols["y_mm"]
    _unique(path, lines, (x, y), lambda j: f"point ({float(x[j])!r}, {float(y[j])!r})")
    tooth, flank, phi, deviation, converged = project_points(gear, x, y)
    far = ~converged | (np.abs(deviation) > MAX_POINT_DEVIATION)
    _first_bad(path, "x_mm, y_mm", far, lines, lambda j: f"point ({float(x[j])!r}, {float(y[j])!r}) "
               + (f"is {abs(deviation[j]):.4g} mm from the standard profile (limit {MAX_POINT_DEVIATION} mm)"
                  if converged[j] else "does not project onto the standard profile")
               + "; check the gear and the frame (SPEC section 0: disc centre at the origin, eccentric direction +y)")
    return ProfileData(tooth=tooth, flank=flank, phi=phi, deviation=deviation, source="points", **common)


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
    rows = [f"{k},{names[int(f)]},{float(p)!r},{d / MM_PER_UM:.6f}"
            for k, f, p, d in zip(data.tooth, data.flank, data.phi, data.deviation)]
    return _write(path, data.metadata if metadata is None else metadata, LAYOUTS["trace"], rows)


def write_lost_motion_csv(path, data: LostMotionData, metadata: dict | None = None) -> Path:
    """Write ``data`` as a lost-motion test (torque 6 significant digits in N*m, angle 4 decimals in arcsec),
    atomically; the branch column only when every row has one.  Returns the path."""
    given = data.branch != 0
    if given.any() and not given.all():
        raise ModelInputError("branch must be given on every row or on none to be written")
    names = {1: "loading", -1: "unloading"}
    rows = [f"{t / NMM_PER_NM:.6g},{a / RAD_PER_ARCSEC:.4f}" + (f",{names[int(b)]}" if given.all() else "")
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
