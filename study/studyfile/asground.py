"""The as-ground modification from a fit's posterior: read and check a fit.json, resample its rows.

``topomod tolerance STUDY --modification-from FIT.json`` (also ``run``, or the study key ``[monte_carlo]
modification_from``) replaces the study's nominal modification in every Monte Carlo sample by a row of the
posterior samples that ``topomod fit`` wrote into FIT.json (``posterior_samples``: the fit's flat chain after
burn-in and thinning, topomod.inference.fit.POSTERIOR_SAMPLE_ROWS at most).  A row carries the rotation and,
with a relief, the root and tip clearances and the exponent of one posterior draw, so the draws keep the
posterior's correlations.  The row is chosen by one uniform number u of the sample's draws (its own column of
the tolerance layout, :data:`NAME`): row ``floor(u N)`` of the N rows.  The uniform comes from the run's own
named stream (plain or quasi Monte Carlo, the Sobol design), so no random number is drawn here, every executor
gets the same rows, and the Sobol analysis sees the four parameters as one group, :data:`GROUP`.

The file is checked when it is named, before any computing (:func:`load_as_ground`): it must be a readable JSON
record of ``topomod fit`` holding posterior samples of exactly this study's modification parameters
(:func:`modification_parameters`), a fit of the same design (the digests of the study tables [gear], [options] and
[modification] in its fingerprint, and [material] and [load] when it fitted a lost-motion test), with status
``converged``, every row inside the model's domain.  A tentative or unreliable chain is refused, not warned about: its
samples do not yet represent the posterior, and the share of the spread the report would attribute to
identification uncertainty would be that of an unfinished chain.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from topomod.files import table_digest
from topomod.inference.parameters import MODIFICATION_FIELDS, MODIFICATION_PARAMETERS, RELIEF_PARAMETERS, VALID
from topomod.model.errors import ModelInputError

__all__ = ["NAME", "GROUP", "OUTPUTS", "AsGround", "modification_parameters", "load_as_ground", "attach_as_ground",
           "with_as_ground"]

#: Name of the as-ground draw in the tolerance layout (one uniform column per sample).
NAME = "as_ground_modification"
#: Its Sobol and contribution group.
GROUP = "as-ground modification"
#: The outputs the JSON and the report give for the as-ground disc.
OUTPUTS = ("backlash_arcmin", "lost_motion_arcmin", "teeth_in_contact", "max_contact_stress_MPa")
#: The tolerances the posterior replaces: a study may not also give them.
_REPLACES = tuple(MODIFICATION_FIELDS.values())


class AsGroundError(ModelInputError):
    """A fit file that cannot serve as the as-ground modification."""


def modification_parameters(modification) -> tuple[str, ...]:
    """The fit parameters of a study's modification: the rotation, and the relief's three with a relief."""
    return tuple(n for n in MODIFICATION_PARAMETERS if modification.relief is not None or n not in RELIEF_PARAMETERS)


@dataclass(frozen=True, eq=False)
class AsGround:
    """The posterior rows of the as-ground modification and where they came from."""

    path: str
    """The fit file as named."""
    sha256: str
    """sha256 hex digest of its bytes."""
    names: tuple
    """Fit parameter names of the columns of ``rows`` (:func:`modification_parameters`)."""
    rows: np.ndarray
    """(N, len(names)) posterior samples [internal units]."""
    status: str
    fit_study: str
    """The study name the fit record gives."""

    def values(self, u: np.ndarray) -> np.ndarray:
        """Rows for uniform draws ``u`` (n,) in [0, 1): row floor(u N), ``(n, len(names))``."""
        n = self.rows.shape[0]
        index = np.minimum((np.asarray(u, float) * n).astype(np.int64), n - 1)
        return self.rows[index]

    @property
    def mean(self) -> np.ndarray:
        return self.rows.mean(axis=0)

    def record(self) -> dict:
        """JSON record: file, hash, status, rows and each parameter's posterior mean and sd."""
        sd = self.rows.std(axis=0, ddof=1) if self.rows.shape[0] > 1 else np.zeros(len(self.names))
        return {"path": self.path, "sha256": self.sha256, "fit_study": self.fit_study, "status": self.status,
                "posterior_rows": int(self.rows.shape[0]),
                "parameters": {n: {"mean": float(m), "sd": float(s)} for n, m, s in zip(self.names, self.mean, sd)}}

    def modification(self, modification, values: np.ndarray):
        """``modification`` with its rotation and relief parameters replaced by ``values`` (n, len(names))."""
        columns = dict(zip(self.names, np.asarray(values, float).T))
        changes = {"rotation": columns["rotation_rad"]}
        if modification.relief is not None:
            changes["relief"] = dataclasses.replace(modification.relief, **{
                MODIFICATION_FIELDS[n]: columns[n] for n in self.names if n != "rotation_rad"})
        return dataclasses.replace(modification, **changes)


def _fail(where: str, message: str):
    raise AsGroundError(f"{where}: {message}")


#: Why a study table must be the fit's: what the posterior's values depend on.
_WHY = {"gear": "gear", "options": "model options (the K1 definition, the clearance model)",
        "modification": "relief formula, working segment and shifts (the posterior replaces the rotation and the "
                        "relief's clearances and exponent, not their shape)",
        "material": "elastic constants (a lost-motion test's wind-up)", "load": "load case (a lost-motion test)"}


def _same_tables(kinds) -> tuple[str, ...]:
    """The study tables a fit of data of these kinds depends on: the design always, the material and the load case
    when a lost-motion test was fitted."""
    return ("gear", "options", "modification") + (("material", "load") if "lost-motion" in kinds else ())


def _digest(study_document: dict, table: str) -> str | None:
    """The fingerprint value of a study table, as ``topomod fit`` records it (None: the study has no such table)."""
    value = study_document.get(table)
    return None if value is None else table_digest(value)


def load_as_ground(path, *, modification, study_document: dict, where: str) -> AsGround:
    """Read and check the fit file ``path`` for a study with this ``modification`` (see the module docstring).

    ``where`` names the source in messages (``--modification-from PATH`` or the study key).  Raises
    :class:`AsGroundError` (one line) for a missing, unreadable or malformed file, one that is not a fit record, a
    fit of other parameters or another gear, or a status other than converged.
    """
    path = Path(path)
    hint = "the fit.json that `topomod fit` writes is needed"
    if not path.exists():
        _fail(where, f"{path} is not there; {hint}")
    if path.is_dir():
        _fail(where, f"{path} is a folder; {hint}")
    try:
        data = path.read_bytes()
    except OSError as exc:
        _fail(where, f"{path} cannot be read ({exc.strerror or exc})")
    try:
        record = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        _fail(where, f"{path} is not a JSON file ({type(exc).__name__}: {str(exc).splitlines()[0]}); {hint}")
    kind = ("parameters", "diagnostics", "fingerprint")
    if not isinstance(record, dict) or any(k not in record for k in kind):
        _fail(where, f"{path} is not a fit record of `topomod fit` (it lacks {', '.join(kind)}); {hint}")
    samples = record.get("posterior_samples")
    if samples is None:
        _fail(where, f"{path} holds no posterior samples (a fit record written before topomod stored them); run "
                     f"`topomod fit` again (with --resume on its folder, a converged chain is not extended)")
    names = samples.get("names") if isinstance(samples, dict) else None
    rows = samples.get("rows") if isinstance(samples, dict) else None
    if not (isinstance(names, list) and all(isinstance(n, str) for n in names) and len(set(names)) == len(names)
            and isinstance(rows, list) and rows):
        _fail(where, f"{path}: posterior_samples must hold names = [...] and a non-empty list of rows")
    numeric = all(isinstance(row, list) and len(row) == len(names)
                  and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in row)
                  for row in rows)  # numbers, not strings or booleans that numpy would also turn into floats
    table = np.array(rows, dtype=float) if numeric else None
    if table is None or table.ndim != 2 or table.shape[1] != len(names) or not np.all(np.isfinite(table)):
        _fail(where, f"{path}: posterior_samples rows must be a table of finite numbers with {len(names)} columns "
                     f"(one per name)")
    needed = modification_parameters(modification)
    fitted = tuple(n for n in names if n in MODIFICATION_FIELDS)
    if set(fitted) != set(needed):
        missing = [n for n in needed if n not in fitted]
        extra = [n for n in fitted if n not in needed]
        why = (f"it has no posterior samples of {', '.join(missing)}" if missing else
               f"it fits {', '.join(extra)}, which this study's modification does not have")
        _fail(where, f"{path} is not a fit of this study's design: {why}; this study's modification needs "
                     f"{', '.join(needed)}")
    fp = record["fingerprint"] if isinstance(record["fingerprint"], dict) else {}
    kinds = {d.get("kind") for d in record.get("data", []) if isinstance(d, dict)}
    for name in _same_tables(kinds):
        held, now = fp.get(f"study table [{name}]"), _digest(study_document, name)
        if held != now:
            _fail(where, f"{path} is a fit of another design: its [{name}] table ({str(held)[:19]}..) differs from "
                         f"this study's ({str(now)[:19]}..); the posterior's values mean something only under the "
                         f"fit's {_WHY[name]}")
    diagnostics = record["diagnostics"] if isinstance(record["diagnostics"], dict) else {}
    status = diagnostics.get("status")
    if status != "converged":
        _fail(where, f"{path} holds a chain with status {status!r}, not 'converged': its samples do not yet "
                     f"represent the posterior; continue it with `topomod fit --resume --steps N` and use the new "
                     f"fit.json")
    picked = table[:, [names.index(n) for n in needed]]
    for j, n in enumerate(needed):  # the fit's own domain of the model (inference.parameters.VALID) ...
        low, high = VALID[n]
        bad = (picked[:, j] < low) | (picked[:, j] > high)
        if bad.any():
            _fail(where, f"{path}: posterior sample of {n} = {float(picked[bad, j][0]):.6g} is outside the model's range "
                         f"[{low:g}, {high:g}]")
    result = AsGround(path=str(path), sha256=hashlib.sha256(data).hexdigest(), names=needed, rows=picked,
                      status=status, fit_study=str(record.get("study")))
    try:  # ... and the modification's own checks, on every row
        result.modification(modification, picked)
    except ModelInputError as exc:
        _fail(where, f"{path}: a posterior sample is not a valid modification of this study: {exc}")
    return result


def attach_as_ground(tolerances, as_ground: AsGround, *, pins: int, teeth: int, where: str, discs: int = 1):
    """The tolerance model ``tolerances`` (None: a study without [tolerances]) that also draws ``as_ground``.

    A study that gives tolerances of the rotation, the clearances or the exponent is refused: the posterior
    already holds the uncertainty of the as-ground values, and a tolerance about the nominal ones would count it
    twice (a working_segment tolerance stays: the fit does not identify the segment)."""
    from topomod.study.tolerance.errors import ToleranceModel

    if tolerances is None:
        return ToleranceModel((), pins, teeth, as_ground=as_ground, discs=discs)
    both = [t.name for t in tolerances.tolerances if t.name in _REPLACES]
    if both:
        _fail(where, f"the study also has [tolerances.{both[0]}]; the fit's posterior replaces the as-ground "
                     f"{', '.join(both)}: remove {'that table' if len(both) == 1 else 'those tables'}")
    return dataclasses.replace(tolerances, as_ground=as_ground)



def with_as_ground(study, path, *, where: str):
    """``study`` whose tolerance model draws the as-ground modification from the fit file ``path`` (in place of
    any that the study key named)."""
    as_ground = load_as_ground(path, modification=study.modification, study_document=study.document, where=where)
    return dataclasses.replace(study, tolerances=attach_as_ground(study.tolerances, as_ground, pins=study.gear.pins,
                                                                  teeth=study.gear.teeth, where=where,
                                                                  discs=study.monte_carlo.discs))
