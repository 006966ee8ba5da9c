"""Tolerances, correlations and requirements of a study; mapping uniform draws to errors.

Study-file tables (units in the key names, SPEC section 5 for the meanings):

``[tolerances.NAME]`` with NAME one of :data:`ERRORS`:
  ``distribution = "normal"`` with ``tolerance_<unit>`` (= +-3 sigma) or ``sigma_<unit>``,
  optional ``mean_<unit>`` (default 0); ``"uniform"`` with ``min_<unit>``, ``max_<unit>``;
  ``"truncnormal"`` with ``min_<unit>``, ``max_<unit>``, optional ``mean_<unit>`` (default
  the midpoint) and ``sigma_<unit>`` (default (max - min)/6).  ``per = "pin" | "tooth" |
  "all"``: independent per pin (or tooth), or one value common to all.  Units: lengths
  ``um``/``mm``, angles ``arcsec``/``arcmin``/``deg``/``rad``, the relief exponent
  ``per_rad``.  Values are deviations from nominal, except ``crank_bearing_clearance``,
  which adds to ``[load] crank_bearing_clearance_mm`` and must stay >= 0.
``[[correlations]]`` ``errors = [A, B]``, ``coefficient = rho``: a Gaussian copula between
  two errors with the same ``per`` (pin-wise for per-pin errors); correlated errors form one
  sensitivity group.
``[requirements]`` ``OUTPUT = { max = X }`` or ``{ min = X }`` with OUTPUT a key of
  ``topomod evaluate --json`` (:data:`REQUIREMENT_OUTPUTS`); optional ``target = p``, the
  allowed violation probability for the allocation (default ``[allocation] target``), and for an output of
  one value per torque sense (:data:`SENSED_OUTPUTS`: the loads, the torsional stiffness) ``torque_sense =
  "worse" | "clockwise" | "counterclockwise"``, the sense it reads (default the worse of the two).

Every sample draws its uniform numbers u in [0, 1)^D from a plain or scrambled-Sobol
stream; the tolerance model that turns them into model inputs (the sampling half,
:class:`~topomod.study.tolerance.errors.ToleranceModel`, with the registry of errors
:data:`ERRORS`) lives in :mod:`topomod.study.tolerance.errors`; this module builds it.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass

import numpy as np

from topomod.model.errors import ModelInputError
from topomod.model.stage import SENSE_NAMES, SENSE_SUFFIXES
from topomod.model.units import (ARCMIN_PER_RAD, ARCSEC_PER_RAD, NM_PER_ARCMIN_PER_NMM_PER_RAD, RAD_PER_ARCMIN,
                                 RAD_PER_ARCSEC, RAD_PER_DEG)
from topomod.study.tolerance.errors import ERRORS, RELIEF_ERRORS, ToleranceModel

__all__ = ["UNITS", "MAX_ERROR", "MC_OUTPUTS", "SENSED_OUTPUTS", "REQUIREMENT_OUTPUTS", "TORQUE_SENSES", "Tolerance",
           "Requirement", "parse_tolerances", "parse_requirements"]


class ToleranceError(ModelInputError):
    """A tolerance, correlation or requirement is invalid."""


#: Unit suffixes by kind of quantity, to internal units (mm, rad, 1/rad).
UNITS = {
    "length": {"um": 1e-3, "mm": 1.0},
    "angle": {"arcsec": RAD_PER_ARCSEC, "arcmin": RAD_PER_ARCMIN, "deg": RAD_PER_DEG, "rad": 1.0},
    "per_rad": {"per_rad": 1.0},
}

#: Largest magnitude of a tolerance value by kind of unit, internal units (1 mm, 1 degree, 100 per rad): a
#: mean, min or max, a ``tolerance`` (3 sigma) or 3 x ``sigma`` beyond it is refused as a unit mistake (SPEC
#: section 5's widths are a few micrometres or arcseconds; 1 mm is also the bound of a measured deviation,
#: topomod.inference.io.MAX_POINT_DEVIATION).
MAX_ERROR = {"length": 1.0, "angle": RAD_PER_DEG, "per_rad": 100.0}

#: The torque senses a requirement may read (``torque_sense``), the first the default: the worse of the two.
TORQUE_SENSES = ("worse", *SENSE_NAMES)



#: Outputs of one value per torque sense: (JSON name stem, unit suffix, reduction over crank phases, key of
#: topomod.model.evaluate.stage_outputs for the clockwise sense, factor from internal units).
_PER_SENSE = (("teeth_in_contact", "", "min", "teeth_in_contact", 1.0),
              ("max_contact_force", "_N", "max", "max_contact_force", 1.0),
              ("max_pin_force", "_N", "max", "max_pin_force", 1.0),
              ("max_contact_stress", "_MPa", "max", "max_contact_stress", 1.0),
              ("torsional_stiffness", "_Nm_per_arcmin", "min", "torsional_stiffness", NM_PER_ARCMIN_PER_NMM_PER_RAD),
              # 'ptp': the peak-to-peak over the K phases of the loaded output angle (the transmission error at T_c)
              ("transmission_error", "_arcsec", "ptp", "output_angle", ARCSEC_PER_RAD))

#: The outputs of one value per torque sense: the name of the worse of the two (the key of ``topomod evaluate
#: --json``) -> the names of its (clockwise, counterclockwise) values, stem_SENSE_unit.
SENSED_OUTPUTS = {stem + unit: tuple(f"{stem}_{name}{unit}" for name in SENSE_NAMES) for stem, unit, *_ in _PER_SENSE}

#: Outputs of every Monte Carlo sample: JSON name -> (reduction over crank phases: the worst case 'max' or 'min',
#: or 'ptp', max - min; key of topomod.model.evaluate.stage_outputs; factor from internal units); the worse of the
#: two senses of an output of :data:`SENSED_OUTPUTS` has the key None (the Monte Carlo takes it from the two senses'
#: reduced values: the smaller for 'min', else the larger).
MC_OUTPUTS = {
    "dead_band_arcmin": ("max", "dead_band", ARCMIN_PER_RAD),
    "backlash_arcmin": ("max", "backlash", ARCMIN_PER_RAD),
    "lost_motion_arcmin": ("max", "lost_motion", ARCMIN_PER_RAD),
    "free_angle_per_side_arcmin": ("max", "free_angle_right", ARCMIN_PER_RAD),
    "free_angle_left_arcmin": ("max", "free_angle_left", ARCMIN_PER_RAD),
    **{name: entry for stem, unit, worst, key, factor in _PER_SENSE
       for name, entry in zip((stem + unit, *SENSED_OUTPUTS[stem + unit]),
                              ((worst, None, factor), *((worst, key + suffix, factor) for suffix in SENSE_SUFFIXES)))},
}

#: Outputs a requirement may name (the keys of ``topomod evaluate --json`` the Monte Carlo evaluates): an output
#: of one value per torque sense by the name of the worse of the two, the sense chosen by ``torque_sense``.
REQUIREMENT_OUTPUTS = {name: v for name, v in MC_OUTPUTS.items()
                       if not any(name in pair for pair in SENSED_OUTPUTS.values())}

DISTRIBUTIONS = ("normal", "uniform", "truncnormal")
_BOUND_TEXT = {"length": "1 mm", "angle": "1 degree", "per_rad": "100 per rad"}


def _fail(message):
    raise ToleranceError(message)


def _shown(value) -> str:
    """A value for a message, one short line: a table is 'a table', anything else its repr cut to 60 characters."""
    text = "a table" if isinstance(value, dict) else repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _suggest(name, options):
    close = difflib.get_close_matches(name, list(options), n=1)
    return f"; did you mean {close[0]}?" if close else ""


@dataclass(frozen=True)
class Tolerance:
    """One error's distribution in internal units (mm, rad or 1/rad)."""

    name: str
    distribution: str
    mean: float
    sigma: float | None
    low: float | None
    high: float | None
    per: str
    unit: str
    """The unit the study file used (for reports)."""
    factor: float
    """Internal value per study-file unit."""

    def width(self) -> float:
        """The stated width in the file's unit: 3 sigma (normal) or half the range, for reports and costs."""
        if self.distribution == "normal":
            return 3.0 * self.sigma / self.factor
        return 0.5 * (self.high - self.low) / self.factor

    def ppf(self, u: np.ndarray, scale: float = 1.0) -> np.ndarray:
        """Inverse CDF at uniform draws ``u``, with the width scaled by ``scale`` about the centre."""
        from scipy import special, stats  # here, not at the top: reading a study must not cost scipy's ~1 s

        if self.distribution == "normal":
            return self.mean + scale * self.sigma * special.ndtri(u)
        if self.distribution == "uniform":
            centre, half = 0.5 * (self.low + self.high), 0.5 * (self.high - self.low)
            return centre + scale * half * (2.0 * u - 1.0)
        a, b = (self.low - self.mean) / self.sigma, (self.high - self.mean) / self.sigma
        return self.mean + scale * self.sigma * stats.truncnorm.ppf(u, a, b)


@dataclass(frozen=True)
class Requirement:
    """An output limit: ``output`` (JSON key) must stay <= ``limit`` (max) or >= (min); an output of one value per
    torque sense is read in the sense ``torque_sense`` (:data:`TORQUE_SENSES`; 'worse': the worse of the two)."""

    output: str
    sense: str
    limit: float
    target: float | None
    torque_sense: str | None = None
    """For an output of :data:`SENSED_OUTPUTS` the sense it reads (:data:`TORQUE_SENSES`), else None."""

    @property
    def key(self) -> str:
        """The Monte Carlo output (:data:`MC_OUTPUTS`) the requirement reads."""
        if self.torque_sense in (None, TORQUE_SENSES[0]):
            return self.output
        return SENSED_OUTPUTS[self.output][SENSE_NAMES.index(self.torque_sense)]

    def violated(self, values: np.ndarray) -> np.ndarray:
        """Violation flags of output values; NaN (no result: interference) always violates."""
        ok = values <= self.limit if self.sense == "max" else values >= self.limit
        return ~ok


def _tolerance(name: str, raw: dict, nominal: dict, where: str) -> Tolerance:
    if name not in ERRORS:
        _fail(f"unknown error [tolerances.{name}] in {where}{_suggest(name, ERRORS)}; allowed: {', '.join(ERRORS)}")
    kind, pers, per_default, _, bounds = ERRORS[name]
    table = f"[tolerances.{name}]"
    if not isinstance(raw, dict):
        _fail(f"{table} in {where} must be a table")
    dist = raw.get("distribution", "normal")
    if dist not in DISTRIBUTIONS:
        _fail(f"{table} distribution = {dist!r} in {where} is not known; allowed: {', '.join(DISTRIBUTIONS)}"
              f"{_suggest(str(dist), DISTRIBUTIONS)}")
    per = raw.get("per", per_default)
    if per not in pers:
        _fail(f"{table} per = {per!r} in {where} is not allowed for this error; allowed: {', '.join(pers)}")
    units = UNITS[kind]
    stems = ("tolerance", "sigma", "mean", "min", "max")
    allowed = [f"{s}_{u}" for s in stems for u in units]
    values, unit = {}, None
    for key, value in raw.items():
        if key in ("distribution", "per"):
            continue
        stem, _, suffix = key.partition("_")
        if stem not in stems or suffix not in units:
            _fail(f"unknown key {table} {key} in {where}{_suggest(key, allowed)}; allowed: {', '.join(allowed)}, "
                  f"distribution, per")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            _fail(f"{table} {key} = {value!r} in {where} must be a finite number")
        if unit is not None and suffix != unit:
            _fail(f"{table} in {where} mixes units {unit} and {suffix}; use one unit per error")
        unit = suffix
        values[stem] = float(value) * units[suffix]
        bound = MAX_ERROR[kind] / units[suffix] / (3.0 if stem == "sigma" else 1.0)
        if abs(value) > bound * (1 + 1e-12):  # the unit factors round: 3600 arcsec is 1 degree
            _fail(f"{table} {key} = {value!r} in {where} is beyond the range of a manufacturing error; allowed: "
                  f"|{key}| <= {bound:g} ({'3 sigma ' if stem in ('sigma', 'tolerance') else ''}at most "
                  f"{_BOUND_TEXT[kind]}); check the unit")
    factor = units[unit] if unit else 1.0
    need = {"normal": (), "uniform": ("min", "max"), "truncnormal": ("min", "max")}[dist]
    for stem in need:
        if stem not in values:
            _fail(f"missing key {table} {stem}_<unit> in {where}; required for distribution = {dist!r}")
    extra = set(values) - ({"tolerance", "sigma", "mean"} if dist == "normal" else {"min", "max", "mean", "sigma"}
                           if dist == "truncnormal" else {"min", "max"})
    if extra:
        _fail(f"{table} in {where}: {', '.join(sorted(extra))} not used by distribution = {dist!r}")
    mean = sigma = low = high = None
    if dist == "normal":
        if ("tolerance" in values) == ("sigma" in values):
            _fail(f"{table} in {where}: give exactly one of tolerance_<unit> (= 3 sigma) or sigma_<unit>")
        sigma = values["sigma"] if "sigma" in values else values["tolerance"] / 3.0
        if sigma < 0:
            _fail(f"{table} in {where}: negative width {sigma / factor * (1 if 'sigma' in values else 3):g} "
                  f"{unit}; allowed: >= 0")
        mean = values.get("mean", 0.0)
    else:
        low, high = values["min"], values["max"]
        if not low < high:
            _fail(f"{table} in {where}: min = {low / factor:g} {unit} must be < max = {high / factor:g} {unit}")
        if dist == "truncnormal":
            mean = values.get("mean", 0.5 * (low + high))
            sigma = values.get("sigma", (high - low) / 6.0)
            if not sigma > 0 or not low <= mean <= high:
                _fail(f"{table} in {where}: truncnormal needs sigma > 0 and min <= mean <= max")
    tol = Tolerance(name, dist, mean if mean is not None else 0.0, sigma, low, high, per, unit or "", factor)
    if bounds is not None:
        _check_support(tol, nominal.get(name), bounds, where)
    return tol


def _support(tol: Tolerance, scale: float):
    """Range of the error at ``scale`` x the stated width (8 sigma for a normal)."""
    if tol.distribution == "normal":
        return tol.mean - 8 * tol.sigma * scale, tol.mean + 8 * tol.sigma * scale
    centre = 0.5 * (tol.low + tol.high)
    return centre + scale * (tol.low - centre), centre + scale * (tol.high - centre)


def _max_scale(tol: Tolerance, nominal, bounds) -> float:
    """The largest width factor whose error range keeps nominal + error inside ``bounds`` (inf if unbounded)."""
    if nominal is None or bounds is None:
        return math.inf
    lo_b, hi_b = bounds
    best = math.inf
    for nom in np.atleast_1d(nominal):
        lo1, hi1 = _support(tol, 1.0)
        centre = tol.mean if tol.distribution == "normal" else 0.5 * (tol.low + tol.high)
        if lo_b is not None and lo1 < centre:
            best = min(best, (nom + centre - lo_b) / (centre - lo1) if nom + centre > lo_b else 0.0)
        if hi_b is not None and hi1 > centre:
            best = min(best, (hi_b - nom - centre) / (hi1 - centre) if nom + centre < hi_b else 0.0)
    return best


def _check_support(tol: Tolerance, nominal, bounds, where):
    """Refuse a distribution whose range (8 sigma for a normal) leaves the physical range of nominal + error."""
    if _max_scale(tol, nominal, bounds) < 1.0:
        lo, hi = _support(tol, 1.0)
        _fail(f"[tolerances.{tol.name}] in {where}: nominal {np.atleast_1d(nominal).tolist()} plus the error "
              f"range [{lo:g}, {hi:g}] (internal units; 8 sigma for a normal) leaves the allowed range "
              f"[{bounds[0]}, {bounds[1]}]; use uniform or truncnormal bounds inside it")


def parse_requirements(raw, where: str, default_target=None) -> tuple[Requirement, ...]:
    """The ``[requirements]`` table."""
    out = []
    if raw is not None and not isinstance(raw, dict):
        _fail(f"[requirements] in {where} must be a table of OUTPUT = {{ max = X }} or {{ min = X }}, got "
              f"{_shown(raw)}")
    for name, spec in (raw or {}).items():
        if name not in REQUIREMENT_OUTPUTS:
            _fail(f"unknown requirement [requirements] {name} in {where}: the model cannot evaluate it"
                  f"{_suggest(name, REQUIREMENT_OUTPUTS)}; allowed: {', '.join(REQUIREMENT_OUTPUTS)}")
        if (not isinstance(spec, dict) or len(set(spec) & {"max", "min"}) != 1
                or set(spec) - {"max", "min", "target", "torque_sense"}):
            _fail(f"[requirements] {name} = {_shown(spec)} in {where}: allowed: {{ max = X }} or {{ min = X }}, "
                  f"optional target = probability and torque_sense = {' | '.join(map(repr, TORQUE_SENSES))}")
        sense = "max" if "max" in spec else "min"
        limit, target = spec[sense], spec.get("target", default_target)
        if isinstance(limit, bool) or not isinstance(limit, (int, float)) or not math.isfinite(limit):
            _fail(f"[requirements] {name} {sense} = {limit!r} in {where} must be a finite number")
        if target is not None and not (isinstance(target, (int, float)) and 0 < target < 1):
            _fail(f"[requirements] {name} target = {target!r} in {where}; allowed: 0 < target < 1")
        torque = spec.get("torque_sense", TORQUE_SENSES[0] if name in SENSED_OUTPUTS else None)
        if "torque_sense" in spec and name not in SENSED_OUTPUTS:
            _fail(f"[requirements] {name} torque_sense = {torque!r} in {where}: {name} has one value for both senses "
                  f"of torque; torque_sense is allowed for {', '.join(SENSED_OUTPUTS)}")
        if name in SENSED_OUTPUTS and torque not in TORQUE_SENSES:
            _fail(f"[requirements] {name} torque_sense = {_shown(torque)} in {where} is not known; allowed: "
                  f"{', '.join(TORQUE_SENSES)}{_suggest(str(torque), TORQUE_SENSES)}")
        out.append(Requirement(name, sense, float(limit), None if target is None else float(target), torque))
    return tuple(out)


def parse_tolerances(raw_tolerances, raw_correlations, study_parts: dict, where: str) -> ToleranceModel | None:
    """The ``[tolerances.*]`` tables and ``[[correlations]]``; None when the study has no tolerances."""
    if raw_correlations is not None and (not isinstance(raw_correlations, list)
                                         or not all(isinstance(item, dict) for item in raw_correlations)):
        _fail(f"[[correlations]] in {where} must be an array of tables, each errors = [A, B] and coefficient = rho, "
              f"got correlations = {_shown(raw_correlations)}")
    if raw_tolerances is not None and not isinstance(raw_tolerances, dict):
        _fail(f"[tolerances] in {where} must hold tables [tolerances.NAME], got tolerances = {_shown(raw_tolerances)}")
    if not raw_tolerances:
        if raw_correlations:
            _fail(f"[[correlations]] in {where} without [tolerances]")
        return None
    gear, mod, load = study_parts["gear"], study_parts["modification"], study_parts["load"]
    relief = mod.relief
    nominal = {"rotation": float(mod.rotation), "crank_bearing_clearance": load.crank_bearing_clearance}
    if relief is not None:  # a float, or a list of floats for a pair (the working segment)
        nominal |= {name: np.asarray(getattr(relief, name), float).tolist() for name in RELIEF_ERRORS}
    for name in RELIEF_ERRORS:
        if name in raw_tolerances and relief is None:
            _fail(f"[tolerances.{name}] in {where} needs a [modification.relief] table")
    if "crank_bearing_clearance" in raw_tolerances and load.crank_circle_radius is None:
        _fail(f"[tolerances.crank_bearing_clearance] in {where} needs [load] crank_circle_radius_mm")
    tols = tuple(_tolerance(name, raw, nominal, where) for name, raw in raw_tolerances.items())
    names = {t.name: t for t in tols}
    pairs = []
    for k, item in enumerate(raw_correlations or []):
        errs, rho = item.get("errors"), item.get("coefficient")
        if set(item) - {"errors", "coefficient"}:
            _fail(f"[[correlations]] entry {k + 1} in {where}: unknown key {sorted(set(item) - {'errors', 'coefficient'})[0]}"
                  f"; allowed: errors, coefficient")
        if (not isinstance(errs, list) or len(errs) != 2 or not all(isinstance(e, str) for e in errs)
                or errs[0] == errs[1] or any(e not in names for e in errs)):
            _fail(f"[[correlations]] entry {k + 1} in {where}: errors = {errs!r} must name two different "
                  f"errors of [tolerances]")
        if isinstance(rho, bool) or not isinstance(rho, (int, float)) or not -1 <= rho <= 1:
            _fail(f"[[correlations]] entry {k + 1} in {where}: coefficient = {rho!r}; allowed: -1 <= rho <= 1")
        a, b = (names[e] for e in errs)
        if a.per != b.per or ERRORS[a.name][3] != ERRORS[b.name][3]:
            _fail(f"[[correlations]] {errs} in {where}: both errors need the same per (got {a.per}, {b.per})")
        pairs.append((a.name, b.name, float(rho)))
    limits = {t.name: _max_scale(t, nominal.get(t.name), ERRORS[t.name][4]) for t in tols}
    model = ToleranceModel(tols, gear.pins, gear.teeth, tuple(pairs),
                           {k: v for k, v in limits.items() if math.isfinite(v)},
                           discs=study_parts["monte_carlo"].discs)
    for label, members in model.groups:
        if len(members) > 1:
            corr = np.eye(len(members))
            for a, b, rho in pairs:
                if a in members:
                    i, j = members.index(a), members.index(b)
                    corr[i, j] = corr[j, i] = rho
            if np.linalg.eigvalsh(corr).min() < -1e-12:
                _fail(f"[[correlations]] among {', '.join(members)} in {where}: the correlation matrix is not "
                      f"positive semi-definite (smallest eigenvalue {np.linalg.eigvalsh(corr).min():.3g})")
    return model
