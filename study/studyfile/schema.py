"""Study files: read a TOML study, apply ``--set`` overrides, validate, build the model inputs.

Every quantity in a study file carries its unit in its key (``pin_radius_mm``,
``disc_torque_Nm``, ``working_segment_deg``); :func:`load_study` converts to the
internal units of the model (mm, rad, N, N*mm, MPa, SPEC preamble) and builds
:class:`~topomod.model.params.Gear`, :class:`~topomod.model.params.Material`,
:class:`~topomod.model.params.Modification` plus the study's :class:`LoadCase` and
:class:`Options`.

The schema is one declarative table, :data:`SCHEMA`: a :class:`Table` per TOML
table (dotted path) holding its :class:`Key` entries (type, default or
required, range, unit factor, registry of allowed names, model field name).
New tables are added there.  The schema checks what only the file knows (types,
units, the ranges of the study's own keys); the model constructors check the
physics (K1 < 1, undercut, overlapping pins, teeth = pins - 1, ...) and their
:class:`~topomod.model.errors.ModelInputError` is re-raised as :class:`StudyError`
with the TOML key names.  Every error is one line: file, table and key, value,
what is allowed.  NaN policy: inf and nan are refused everywhere.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Collection, Iterable, Mapping

from topomod.inference.options import InferenceOptions
from topomod.model.stage import (APPROACH_NAMES, CLEARANCE_MODEL_NAMES, HERTZ_NAMES, FIXED_SPLIT, TORQUE_SPLIT_NAMES,
                                 LoadCase, StageOptions)
from topomod.model.errors import ModelInputError
from topomod.model.params import K1_DEFINITIONS, PARTS, Gear, Material, Modification, Relief
from topomod.model.relief import RELIEF_FITS

__all__ = ["StudyError", "Range", "Key", "Table", "SCHEMA", "LoadCase", "Options", "Study",
           "load_study", "load_study_text", "parse_override", "apply_overrides", "check_value"]


class StudyError(ModelInputError):
    """A study file or override is invalid; the one-line message names file, key, value, range."""


REQUIRED = object()
"""Default of a key that must be given."""


@dataclass(frozen=True)
class Range:
    """Interval of allowed numbers; ``None`` is unbounded, ``*_open`` excludes the limit."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = True
    hi_open: bool = True

    def __contains__(self, x: float) -> bool:
        return ((self.lo is None or (x > self.lo if self.lo_open else x >= self.lo))
                and (self.hi is None or (x < self.hi if self.hi_open else x <= self.hi)))

    def text(self, name: str) -> str:
        lo = None if self.lo is None else f"{self.lo:g} {'<' if self.lo_open else '<='} "
        hi = None if self.hi is None else f" {'<' if self.hi_open else '<='} {self.hi:g}"
        if lo and hi:
            return f"{lo}{name}{hi}"
        return (hi or f" {'>' if self.lo_open else '>='} {self.lo:g}").strip()


POSITIVE, NON_NEGATIVE = Range(lo=0), Range(lo=0, lo_open=False)
_KINDS = {"float": "a number", "int": "an integer", "str": "a string", "list": "a list of numbers"}


@dataclass(frozen=True)
class Key:
    """One key of a study table; ``field`` names the model/result field its converted value goes to."""

    name: str                     # TOML key, with its unit suffix
    kind: str = "float"           # 'float' (ints accepted), 'int', 'str' or 'list' (of numbers)
    default: Any = REQUIRED       # value when absent (file units), REQUIRED, or None: optional, no value
    range: Range | None = None    # allowed numbers (each item of a list), in file units
    choices: Collection | None = None  # the allowed names: a registry dict (its keys) or a tuple of names
    scale: float = 1.0            # factor from the file unit to the internal unit
    field: str | None = None
    length: int | None = None     # number of items of a list
    increasing: bool = False      # a list must be strictly increasing
    allowed: str | None = None    # text of the allowed values when the range alone does not say it
    power_of_two: bool = False    # an int that must be a power of two (the rows of a scrambled Sobol design)

    def describe(self) -> str:
        """What is allowed, for error messages."""
        if self.allowed:
            return self.allowed
        if self.choices is not None:
            return ", ".join(_show(k) for k in self.choices)
        if self.range is not None:
            return ("a power of two " if self.power_of_two else "") + self.range.text(self.name)
        return _KINDS[self.kind]

    def admits(self, value) -> bool:
        """True when the number ``value`` (file units) is in range (and a power of two where required)."""
        if self.range is not None and value not in self.range:
            return False
        return not self.power_of_two or (int(value) == value and value >= 1 and int(value) & (int(value) - 1) == 0)


@dataclass(frozen=True)
class Table:
    """One TOML table: its keys and the rules that tie keys together.

    ``optional``: an absent table means 'none' (None) instead of 'all defaults'.  ``one_of``: groups
    of keys of which exactly one must be given (an override setting one drops the others).
    ``required_if_nonzero``: (key, condition) pairs, key required when the condition key is non-zero.
    """

    keys: tuple[Key, ...]
    optional: bool = False
    one_of: tuple[tuple[str, ...], ...] = ()
    required_if_nonzero: tuple[tuple[str, str], ...] = ()

    def key(self, name: str) -> Key | None:
        return next((k for k in self.keys if k.name == name), None)


def _first(registry: Collection) -> str:
    return next(iter(registry))


#: The whole study-file schema, by dotted table path (SPEC sections 0-4).
SCHEMA: dict[str, Table] = {
    "study": Table((Key("title", "str", None), Key("description", "str", ""))),
    "gear": Table((
        Key("pins", "int", field="pins"),
        Key("teeth", "int", field="teeth"),
        Key("pin_circle_radius_mm", range=POSITIVE, field="pin_circle_radius"),
        Key("pin_radius_mm", range=POSITIVE, field="pin_radius"),
        Key("eccentricity_mm", range=POSITIVE, field="eccentricity"),
        Key("face_width_mm", range=POSITIVE, field="face_width"),
    )),
    # one material for pins and disc, or each part its own (pin_*, disc_* take precedence): _material_fields
    "material": Table((
        Key("youngs_modulus_MPa", default=None, range=POSITIVE, field="youngs_modulus"),
        Key("poisson_ratio", default=None, field="poisson_ratio"),
        Key("pin_youngs_modulus_MPa", default=None, range=POSITIVE, field="pin_youngs_modulus"),
        Key("pin_poisson_ratio", default=None, field="pin_poisson_ratio"),
        Key("disc_youngs_modulus_MPa", default=None, range=POSITIVE, field="disc_youngs_modulus"),
        Key("disc_poisson_ratio", default=None, field="disc_poisson_ratio"),
    )),
    "modification": Table((
        Key("rotation_rad", default=None, range=NON_NEGATIVE, field="rotation"),
        Key("rotation_side_clearance_mm", default=None, range=NON_NEGATIVE, field="rotation"),
        Key("equidistant_mm", default=0.0, field="equidistant"),
        Key("shift_mm", default=0.0, field="shift"),
    ), one_of=(("rotation_rad", "rotation_side_clearance_mm"),)),
    "modification.relief": Table((
        Key("working_segment_deg", "list", [30.0, 135.0], Range(0, 180), scale=math.pi / 180,
            field="working_segment", length=2, increasing=True,
            allowed="two angles [start, end] with 0 < start < end < 180"),
        Key("root_clearance_mm", range=NON_NEGATIVE, field="root_clearance"),
        Key("tip_clearance_mm", range=NON_NEGATIVE, field="tip_clearance"),
        Key("exponent_per_rad", range=POSITIVE, field="exponent"),
        Key("fit", "str", _first(RELIEF_FITS), choices=RELIEF_FITS, field="fit"),
    ), optional=True),
    "load": Table((
        Key("disc_torque_Nm", range=POSITIVE, scale=1e3, field="disc_torque"),
        Key("rated_output_torque_Nm", range=POSITIVE, scale=1e3, field="rated_output_torque"),
        Key("disc_share", default=0.55, range=Range(0, 1, hi_open=False), field="disc_share"),
        Key("crank_bearing_clearance_mm", default=0.0, range=NON_NEGATIVE, field="crank_bearing_clearance"),
        Key("crank_circle_radius_mm", default=None, range=POSITIVE, field="crank_circle_radius"),
        # the two discs' split of the output torque (issue 12 item 6; topomod.study.nominal.reducer)
        Key("torque_split", "str", _first(TORQUE_SPLIT_NAMES), choices=TORQUE_SPLIT_NAMES, field="torque_split"),
    ), required_if_nonzero=(("crank_circle_radius_mm", "crank_bearing_clearance_mm"),)),
    "options": Table((
        Key("clearance_model", "str", _first(CLEARANCE_MODEL_NAMES), choices=CLEARANCE_MODEL_NAMES,
            field="clearance_model"),
        Key("hertz", "str", _first(HERTZ_NAMES), choices=HERTZ_NAMES, field="hertz"),
        Key("approach", "str", _first(APPROACH_NAMES), choices=APPROACH_NAMES, field="approach"),
        Key("k1", "str", "a*zp/rp", choices=K1_DEFINITIONS, field="k1"),
        Key("lost_motion_band", default=0.03, range=Range(0, 1), field="lost_motion_band"),
        # the light load of the kinematic transmission error, a fraction of the rated output torque (issue 12)
        Key("kinematic_load", default=0.01, range=Range(0, 1, hi_open=False), field="kinematic_load"),
    )),
    "monte_carlo": Table((
        Key("samples", "int", 10000, Range(1, None, lo_open=False), field="samples"),
        Key("phases", "int", 8, Range(1, 1024, lo_open=False, hi_open=False), field="phases"),
        Key("method", "str", "mc", choices={"mc": None, "qmc": None}, field="method"),
        # the rows of a scrambled Sobol design: a power of two keeps its balance (scipy warns otherwise)
        Key("sobol_samples", "int", 512, Range(16, None, lo_open=False), field="sobol_samples", power_of_two=True),
        Key("stop_halfwidth", default=None, range=Range(0, 0.5), field="stop_halfwidth"),
        Key("seed", "int", 0, Range(0, None, lo_open=False), field="seed"),
        # the Monte Carlo's clearance model: the exact path (errors as geometry), or the first-order closed forms
        Key("clearance_model", "str", "exact", choices={"exact": None, "consistent": None},
            field="clearance_model"),
        # discs per sample (topomod.study.tolerance.errors.DISCS): one at the disc share, or the two-disc unit
        Key("discs", "int", 1, Range(1, 2, lo_open=False, hi_open=False), field="discs"),
        # the as-ground modification from a fit's posterior (study/studyfile/asground.py), relative to the study
        Key("modification_from", "str", None, field="modification_from",
            allowed="the path of a fit.json of `topomod fit`, relative to the study file"),
    )),
    "allocation": Table((
        Key("target", default=0.01, range=Range(0, 1), field="target"),
        Key("lower", default=0.25, range=Range(0, 1, hi_open=False), field="lower"),
        Key("upper", default=4.0, range=Range(1, None, lo_open=False), field="upper"),
        Key("cost_exponent", default=1.0, range=POSITIVE, field="cost_exponent"),
        Key("samples", "int", 2048, Range(64, None, lo_open=False), field="samples"),
        Key("phases", "int", None, Range(1, 1024, lo_open=False, hi_open=False), field="phases"),
        Key("verify_factor", default=4.0, range=Range(4, None, lo_open=False), field="verify_factor"),
        Key("smoothing", default=0.005, range=Range(0, 1), field="smoothing"),
    )),
}

SCHEMA["inference"] = Table((
    Key("walkers", "int", 32, Range(4, None, lo_open=False), field="walkers"),
    # >= 1, as --steps: a short chain is legitimate (a smoke test; the status then says "unreliable")
    Key("steps", "int", 6000, Range(1, None, lo_open=False), field="steps"),
    Key("seed", "int", 0, Range(0, None, lo_open=False), field="seed"),
    Key("noise", "str", "gaussian", choices={"gaussian": None, "student-t": None}, field="noise"),
    Key("student_dof", default=4.0, range=Range(1, None, lo_open=False), field="student_dof"),
    Key("map_starts", "int", 8, Range(1, None, lo_open=False), field="map_starts"),
    Key("check_every", "int", 100, Range(10, None, lo_open=False), field="check_every"),
))

#: Tables parsed by their own modules (their keys are names of errors, outputs and parameters).
EXTENSION_TABLES = ("tolerances", "correlations", "requirements", "allocation.cost", "inference.priors",
                    "inference.data")


@dataclass(frozen=True, kw_only=True)
class Options(StageOptions):
    """The model variants and the lost-motion band of topomod.model.stage.StageOptions, and the K1 reading."""

    k1: str
    """Name in topomod.model.params.K1_DEFINITIONS [-]."""
    kinematic_load: float = 0.01
    """Light load of the kinematic transmission error, a fraction of the rated output torque [-]."""


@dataclass(frozen=True, kw_only=True)
class Study:
    """A validated study: the model inputs in internal units plus where they came from."""

    name: str                    # file stem, or the name given to load_study_text
    path: Path | None            # None for text
    source_sha256: str           # sha256 hex of the file bytes as read (before overrides)
    document: dict = field(repr=False)  # the TOML document after the overrides, plain data
    overrides: tuple[str, ...]   # the --set texts, in order
    title: str                   # [study] title, or the name
    gear: Gear
    material: Material
    modification: Modification
    load: LoadCase
    options: Options
    rotation_key: str            # 'rotation_rad' or 'rotation_side_clearance_mm', as given
    rotation_value: float        # its value as given, in its unit [rad or mm]
    monte_carlo: "MonteCarloOptions" = None      # [monte_carlo]
    allocation: "AllocationOptions" = None       # [allocation] with [allocation.cost]
    inference: InferenceOptions = None           # [inference] with [inference.priors] and [inference.data]
    tolerances: object = None    # topomod.study.tolerance.errors.ToleranceModel, None without [tolerances]
    requirements: tuple = ()     # topomod.study.studyfile.tolerances.Requirement entries


@dataclass(frozen=True, kw_only=True)
class MonteCarloOptions:
    """[monte_carlo]: sample counts, crank phases per sample, plain or quasi Monte Carlo."""

    samples: int
    phases: int
    method: str
    sobol_samples: int
    stop_halfwidth: float | None
    seed: int
    clearance_model: str
    discs: int = 1
    """1: one disc at [load] disc_share (stage_outputs); 2: the two-disc unit (model/reducer.py unit_outputs)."""
    modification_from: str | None = None
    """The fit file of the as-ground modification as the study names it (resolved: Study.tolerances.as_ground)."""


@dataclass(frozen=True, kw_only=True)
class AllocationOptions:
    """[allocation]: target probability, width bounds (x stated), cost model, sample sizes."""

    target: float
    lower: float
    upper: float
    cost_exponent: float
    samples: int
    phases: int | None           # None: the [monte_carlo] phases
    verify_factor: float
    smoothing: float
    cost: dict = field(default_factory=dict)


# -- messages ---------------------------------------------------------------------------------

def _show(value) -> str:
    """A value as TOML would write it (for messages)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else {math.inf: "inf", -math.inf: "-inf"}.get(value, repr(value))
    if isinstance(value, list):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    if isinstance(value, dict):
        return "a table"
    return str(value)


def _fail(message: str):
    raise StudyError(message.replace("\r", " ").replace("\n", " "))


def _suggest(name: str, candidates: Iterable[str], fmt=str) -> str:
    candidates = list(candidates)
    close = difflib.get_close_matches(name, candidates, n=1)
    if close:
        return f"; did you mean {fmt(close[0])}?"
    return "; allowed: " + ", ".join(fmt(c) for c in candidates)


def _children(path: str) -> list[str]:
    """Names of the schema tables directly under ``path`` ('' for the top level)."""
    depth = 0 if not path else path.count(".") + 1
    return [t.split(".")[depth] for t in SCHEMA
            if t.count(".") == depth and (not path or t.startswith(path + "."))]


# -- validation -------------------------------------------------------------------------------

def _convert(key: Key, value, where: str, fname: str):
    """Type-check, range-check and convert one value; returns it in internal units."""
    bad = f"[{where}] {key.name} = {_show(value)} in {fname}"
    wanted = _KINDS[key.kind] + (f", {key.describe()}" if key.range or key.choices or key.allowed else "")
    items = value if key.kind == "list" else [value]
    if key.kind == "list" and (not isinstance(value, list) or len(value) != key.length):
        _fail(f"{bad} has the wrong type; allowed: {key.describe()}")
    if key.kind in ("float", "list"):
        for v in items:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                _fail(f"{bad} has the wrong type ({type(v).__name__}); allowed: {wanted}")
            if not math.isfinite(v):
                _fail(f"{bad} is not finite; allowed: {key.describe()}")
        items = [float(v) for v in items]
    elif isinstance(value, bool) or not isinstance(value, {"int": int, "str": str}[key.kind]):
        _fail(f"{bad} has the wrong type ({type(value).__name__}); allowed: {wanted}")
    if key.choices is not None and value not in key.choices:
        close = difflib.get_close_matches(value, list(key.choices), n=1)
        hint = f"; did you mean {_show(close[0])}?" if close else ""
        _fail(f"{bad} is not known; allowed: {key.describe()}{hint}")
    if key.range is not None and not all(v in key.range for v in items):
        _fail(f"{bad} is out of range; allowed: {key.describe()}")
    if not all(key.admits(v) for v in items):
        _fail(f"{bad} is not a power of two; allowed: {key.describe()}")
    if key.increasing and any(b <= a for a, b in zip(items, items[1:])):
        _fail(f"{bad} is not increasing; allowed: {key.describe()}")
    if key.kind == "list":
        return tuple(v * key.scale for v in items)
    return items[0] * key.scale if key.kind == "float" else value


def _table_node(document: dict, path: str, fname: str) -> dict | None:
    """The sub-dict of ``document`` at a dotted table path, None when absent."""
    node = document
    for depth, part in enumerate(path.split(".")):
        if part not in node:
            return None
        node = node[part]
        if not isinstance(node, dict):
            where = ".".join(path.split(".")[:depth + 1])
            _fail(f"[{where}] in {fname} must be a table, got {_show(node)}")
    return node


def _validate(document: dict, fname: str) -> dict[str, dict | None]:
    """Check the document against SCHEMA; returns {table: {key: internal value}} (None: table absent)."""
    tops = _children("") + [t for t in EXTENSION_TABLES if "." not in t]
    for name in document:
        if name not in tops:
            _fail(f"unknown table [{name}] in {fname}{_suggest(name, tops, lambda t: f'[{t}]')}")
    values: dict[str, dict | None] = {}
    for path, table in SCHEMA.items():  # parents come before their children
        raw = _table_node(document, path, fname)
        if raw is None and table.optional:
            values[path] = None
        else:
            values[path] = _validate_table(path, table, raw or {}, fname)
    return values


def _validate_table(path: str, table: Table, raw: dict, fname: str) -> dict:
    names = [k.name for k in table.keys]
    for name, value in raw.items():
        if table.key(name) is None and name not in _children(path) and f"{path}.{name}" not in EXTENSION_TABLES:
            kind = "table" if isinstance(value, dict) else "key"
            shown = f"[{path}.{name}]" if kind == "table" else f"[{path}] {name}"
            _fail(f"unknown {kind} {shown} in {fname}{_suggest(name, names + _children(path))}")
    out = {}
    for key in table.keys:
        if key.name in raw:
            out[key.name] = _convert(key, raw[key.name], path, fname)
        elif key.default is REQUIRED:
            _fail(f"missing key [{path}] {key.name} in {fname}; required: {key.describe()}")
        else:
            out[key.name] = None if key.default is None else _convert(key, key.default, path, fname)
    for group in table.one_of:
        given = [k for k in group if k in raw]
        if len(given) != 1:
            problem = ("both given (" + ", ".join(f"{k} = {_show(raw[k])}" for k in given) + ")"
                       if given else "missing")
            _fail(f"[{path}] {' or '.join(group)} in {fname}: {problem}; allowed: exactly one of them")
    for key, condition in table.required_if_nonzero:
        if out[key] is None and out[condition]:
            _fail(f"missing key [{path}] {key} in {fname}; required when {condition} = "
                  f"{_show(raw[condition])} is not 0; allowed: {table.key(key).describe()}")
    return out


def check_value(what: str, path: str, name: str, value):
    """``value`` if the key ``[path] name`` of :data:`SCHEMA` admits it, else a StudyError naming ``what`` (e.g. a
    command-line option), the value and the key's range: one source for a size given in a file or on the line."""
    key = SCHEMA[path].key(name)
    if not key.admits(value):
        _fail(f"{what} {_show(value)} is out of range; allowed: {key.describe()}")
    return value


# -- building the model inputs ----------------------------------------------------------------

def _fields(values: dict, path: str) -> dict:
    """{model field: internal value} of one validated table, absent optional keys left out."""
    return {k.field: values[path][k.name] for k in SCHEMA[path].keys
            if k.field and values[path][k.name] is not None}


def _construct(cls, kwargs: dict, path: str, fname: str, rename: Mapping[str, str] | None = None, note=""):
    """``cls(**kwargs)``; a ModelInputError is re-raised as StudyError with the TOML key names."""
    names = {k.field: k.name for k in SCHEMA[path].keys if k.field} | dict(rename or {})
    try:
        return cls(**kwargs)
    except ModelInputError as exc:
        pattern = r"(?<![\w.])(" + "|".join(map(re.escape, sorted(names, key=len, reverse=True))) + r")(?!\w)"
        text = re.sub(pattern, lambda m: names[m.group(1)], str(exc))
        _fail(f"[{path}] in {fname}: {text}{note}")


def _material_fields(values: dict, fname: str) -> dict:
    """The [material] fields; a part constant that neither its own key nor the common key gives is a missing key,
    and a common key that both parts override (so it has no effect) is refused."""
    given = values["material"]
    for common in ("youngs_modulus_MPa", "poisson_ratio"):
        if given[common] is not None and all(given[f"{part}_{common}"] is not None for part in PARTS):
            _fail(f"[material] {common} = {_show(given[common])} in {fname} is used by neither part: "
                  f"{' and '.join(f'{part}_{common}' for part in PARTS)} are both given; allowed: {common} "
                  f"(pins and disc) or both part keys, not all three")
        if given[common] is None:
            parts = [f"{part}_{common}" for part in PARTS]
            absent = [k for k in parts if given[k] is None]
            if absent:
                _fail(f"missing key [material] {common} in {fname}; required: {SCHEMA['material'].key(common).describe()} "
                      f"(pins and disc), or {' and '.join(parts)} (each part its own)")
    return _fields(values, "material")


def _build(values: dict, fname: str) -> dict:
    options = Options(**_fields(values, "options"))
    gear = _construct(Gear, _fields(values, "gear") | {"k1_definition": options.k1}, "gear", fname)
    material = _construct(Material, _material_fields(values, fname), "material", fname)
    relief = None
    if values["modification.relief"] is not None:
        relief = _construct(Relief, _fields(values, "modification.relief"), "modification.relief", fname)
    mod = values["modification"]
    rotation_key = "rotation_rad" if mod["rotation_rad"] is not None else "rotation_side_clearance_mm"
    kwargs, note = _fields(values, "modification") | {"relief": relief}, ""
    if rotation_key == "rotation_side_clearance_mm":  # Delta-delta = side clearance / r'_c (SPEC section 4)
        kwargs["rotation"] = mod[rotation_key] / float(gear.pitch_radius)
        note = (f" (rotation = rotation_side_clearance_mm / r'_c"
                f" = {mod[rotation_key]:g} mm / {float(gear.pitch_radius):g} mm)")
    modification = _construct(Modification, kwargs, "modification", fname,
                              {"rotation": "rotation" if note else "rotation_rad"}, note)
    load = LoadCase(**{"crank_circle_radius": None} | _fields(values, "load"))
    parts = dict(gear=gear, material=material, modification=modification, load=load, options=options,
                 rotation_key=rotation_key, rotation_value=mod[rotation_key],
                 monte_carlo=MonteCarloOptions(**_fields(values, "monte_carlo") | {"stop_halfwidth": values[
                     "monte_carlo"]["stop_halfwidth"]}))
    return parts


def _build_extensions(document: dict, values: dict, parts: dict, fname: str, base: Path | None = None) -> dict:
    """Tolerances, correlations, requirements and allocation costs (topomod.study.studyfile.tolerances)."""
    from topomod.study.studyfile.tolerances import parse_requirements, parse_tolerances
    from topomod.study.tolerance.errors import ERRORS

    alloc = values["allocation"]
    tolerances = parse_tolerances(document.get("tolerances"), document.get("correlations"), parts, fname)
    cost = document.get("allocation", {}).get("cost", {})
    if not isinstance(cost, dict):
        _fail(f"[allocation.cost] in {fname} must be a table of error = weight")
    for name, weight in cost.items():
        if tolerances is None or name not in {t.name for t in tolerances.tolerances}:
            known = [] if tolerances is None else [t.name for t in tolerances.tolerances]
            _fail(f"[allocation.cost] {name} in {fname} is not an error of [tolerances]"
                  f"{_suggest(name, known or ERRORS)}")
        if isinstance(weight, bool) or not isinstance(weight, (int, float)) or not weight > 0 \
                or not math.isfinite(weight):
            _fail(f"[allocation.cost] {name} = {_show(weight)} in {fname}; allowed: a finite weight > 0")
    allocation = AllocationOptions(**{k.field: alloc[k.name] for k in SCHEMA["allocation"].keys},
                                   cost={k: float(v) for k, v in cost.items()})
    requirements = parse_requirements(document.get("requirements"), fname, allocation.target)
    given = values["monte_carlo"]["modification_from"]
    if given is not None:  # checked now, before any computing (the --modification-from option replaces it)
        from topomod.study.studyfile.asground import attach_as_ground, load_as_ground

        where = f"[monte_carlo] modification_from = {_show(given)} in {fname}"
        path = base / given if base is not None and not Path(given).is_absolute() else Path(given)
        as_ground = load_as_ground(path, modification=parts["modification"], study_document=document, where=where)
        tolerances = attach_as_ground(tolerances, as_ground, pins=parts["gear"].pins, teeth=parts["gear"].teeth,
                                      where=where, discs=parts["monte_carlo"].discs)
    return dict(tolerances=tolerances, requirements=requirements, allocation=allocation,
                inference=_inference(document, values, fname, base))


def _inference(document: dict, values: dict, fname: str, base: Path | None) -> InferenceOptions:
    """[inference] settings, its priors (checked now) and its data files."""
    from topomod.inference.parameters import PARAMETERS
    from topomod.inference.priors import prior_from_spec

    raw = document.get("inference", {})
    priors = raw.get("priors", {})
    if not isinstance(priors, dict):
        _fail(f"[inference.priors] in {fname} must be a table of parameter = {{ kind = args }}")
    for name, spec in priors.items():
        if name not in PARAMETERS:
            _fail(f"unknown parameter [inference.priors] {name} in {fname}{_suggest(name, PARAMETERS)}; "
                  f"allowed: {', '.join(PARAMETERS)}")
        try:
            prior_from_spec(name, spec)
        except ModelInputError as exc:
            _fail(f"[inference.priors] in {fname}: {exc}")
    files = raw.get("data", {}).get("files", []) if isinstance(raw.get("data", {}), dict) else None
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files) or \
            set(raw.get("data", {})) - {"files"}:
        _fail(f"[inference.data] in {fname}: allowed: files = [\"path.csv\", ...] (paths relative to the study)")
    data = tuple(str((base / f) if base is not None and not Path(f).is_absolute() else Path(f)) for f in files)
    for name, path in zip(files, data):  # refused now, not after the nominal records and the tolerance study
        if not Path(path).is_file():
            _fail(f"[inference.data] in {fname}: files entry {name!r} is not a readable file ({path}); paths are "
                  f"relative to the study file")
    return InferenceOptions(**{k.field: values["inference"][k.name] for k in SCHEMA["inference"].keys},
                            priors=dict(priors), data=data)


# -- overrides --------------------------------------------------------------------------------

def _paths() -> dict[str, tuple[str, ...]]:
    """Every settable dotted path of the schema."""
    return {f"{t}.{k.name}": (*t.split("."), k.name) for t, table in SCHEMA.items() for k in table.keys}


def _finite(value) -> bool:
    if isinstance(value, list):
        return all(_finite(v) for v in value)
    return not isinstance(value, float) or math.isfinite(value)


def parse_override(text: str) -> tuple[tuple[str, ...], Any]:
    """Parse ``section.key=value`` into (path tuple, value).

    The value is read as the TOML value of ``v = VALUE``; a bare word that is not valid TOML
    (``paper``, ``a*zc/rp``) is taken as a string.  inf and nan are refused; the path must be
    a key of :data:`SCHEMA`.
    """
    if not isinstance(text, str) or "=" not in text:
        _fail(f"override {text!r} must read section.key=value, e.g. options.clearance_model=paper")
    dotted, raw = (part.strip() for part in text.split("=", 1))
    if dotted == "correlations" or dotted.startswith("correlations."):
        _fail(f"override {text!r}: [[correlations]] is an array of tables, which --set cannot reach; edit the "
              f"study file")
    paths = _paths()
    # [[correlations]] is an array of tables: no key of it can be named by a dotted path
    free = [t for t in EXTENSION_TABLES if dotted.startswith(t + ".") and t != "correlations"]
    if free:  # keys of the extension tables are checked when the tables are parsed
        paths[dotted] = tuple(dotted.split("."))
    if dotted not in paths:
        _fail(f"unknown override path {dotted} in {text!r}{_suggest(dotted, paths)}")
    if not raw:
        _fail(f"override {text!r} has no value after '='")
    try:
        parsed = tomllib.loads(f"v = {raw}")
        value = parsed["v"] if set(parsed) == {"v"} else raw
    except tomllib.TOMLDecodeError:
        value = raw
    if not _finite(value):
        table, key = dotted.rsplit(".", 1)
        known = SCHEMA.get(table) and SCHEMA[table].key(key)
        _fail(f"override [{table}] {key} = {raw} in {text!r} is not finite; "
              f"allowed: {known.describe() + ', ' if known else ''}finite")
    return paths[dotted], value


def _format_override(item) -> str:
    if isinstance(item, str):
        return item
    path, value = item
    return ".".join(path) + "=" + _show(value)


def apply_overrides(document: dict, overrides: Iterable) -> dict:
    """A new document with the overrides (texts or parsed (path, value) pairs) applied in order.

    Missing tables on the path are created; setting one key of a ``one_of`` group (the two
    rotation keys) drops the others.  ``document`` itself is not changed.
    """
    doc = copy.deepcopy(document)
    for item in overrides:
        path, value = parse_override(item) if isinstance(item, str) else item
        node = doc
        for depth, part in enumerate(path[:-1]):
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                _fail(f"override {_format_override(item)}: [{'.'.join(path[:depth + 1])}] is not a table")
        node[path[-1]] = value
        table = SCHEMA.get(".".join(path[:-1]))
        for other in (k for group in (table.one_of if table else ()) if path[-1] in group for k in group):
            if other != path[-1]:
                node.pop(other, None)
    return doc


# -- loading ----------------------------------------------------------------------------------

def _check_name(name: str, fname: str) -> None:
    """The study's name becomes a folder, reports/<name>/: refuse one with a path meaning ('', '.', '..', a hidden
    name, a separator or a control character)."""
    if not name or name.startswith(".") or any(c in name for c in "/\\") or not name.isprintable():
        _fail(f"study name {name!r} (from {fname}) cannot name the folder reports/<study>/: rename the file so that "
              f"its name does not start with '.' and has no '/', '\\' or control characters")


def _load(data: bytes, name: str, path: Path | None, fname: str, overrides: Iterable,
          base: Path | None = None) -> Study:
    _check_name(name, fname)
    overrides = tuple(_format_override(o) for o in ([overrides] if isinstance(overrides, str) else overrides))
    try:
        document = tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        _fail(f"{fname} is not UTF-8 text: {exc}")
    except tomllib.TOMLDecodeError as exc:
        _fail(f"TOML syntax error in {fname}: {exc}")
    document = apply_overrides(document, overrides)
    where = f"{fname} (with --set {' '.join(overrides)})" if overrides else fname
    values = _validate(document, where)
    parts = _build(values, where)
    try:
        parts |= _build_extensions(document, values, parts, where, path.parent if path is not None else base)
    except ModelInputError as exc:
        if isinstance(exc, StudyError):
            raise
        _fail(str(exc))
    study = Study(name=name, path=path, source_sha256=hashlib.sha256(data).hexdigest(), document=document,
                  overrides=overrides, title=values["study"]["title"] or name, **parts)
    if study.load.torque_split != FIXED_SPLIT:  # the model only then: a refusal above imports none of it
        from topomod.study.nominal.reducer import resolve_split

        study = resolve_split(study)
    return study


def load_study(path, overrides: Iterable[str] = ()) -> Study:
    """Read, override, validate and convert a study file (see the module docstring)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        _fail(f"cannot read study file {path}: {exc.strerror or exc}")
    return _load(data, path.stem, path, path.name, overrides)


def load_study_text(text: str, name: str = "study", overrides: Iterable[str] = (), base=None) -> Study:
    """:func:`load_study` of TOML text (hash of its UTF-8 bytes, path None); relative data paths are resolved
    against the folder ``base`` (default: the working directory)."""
    return _load(text.encode("utf-8"), name, None, f"<{name}>", overrides, None if base is None else Path(base))
