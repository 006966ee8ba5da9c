"""The log-posterior of the as-ground modification given profile traces and lost-motion tests.

Parameters are sampled in the units of their names (``rotation_rad``, ``noise_um``,
``friction_Nm`` ...), so that study files, priors and results read the same; the
model gets internal units.  Global parameters: the rotation Delta-delta and, when
profile traces are fitted and the design has a relief, the relief's root and tip
clearances and exponent.  Each data file brings its own nuisances (named
``NAME:FILE``): a profile file its alignment angle alpha (clockwise +), mounting
eccentricity (e_x, e_y) and noise scale; a lost-motion file the crank play, the other
stage's backlash and compliance, a friction torque, the sensor's zero offset and
its noise scale.  The log-posterior takes ``(n_walkers, n_params)`` and returns
``(n_walkers,)``; a walker outside a prior's support, or outside the model's valid
range, gets -inf without evaluating the model.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import special

from topomod.model.errors import ModelInputError

from .parameters import MODIFICATION_FIELDS, PARAMETERS, RELIEF_PARAMETERS, VALID
from .lost_motion_model import branches_from_sequence, lost_motion_angle, windup_table
from .priors import PriorSet, prior_from_spec
from .profile_model import profile_deviation_at, trace_points

__all__ = ["PARAMETERS", "Posterior", "build_posterior", "NOISE_MODELS", "OBSERVATION_MODEL_REVISION"]

#: Revision of the observation model (this module, profile_model.py, lost_motion_model.py and the forward model
#: they call): raise it with every change that moves the log posterior of a given theta on given data, so that
#: ``fit --resume`` refuses a chain sampled under the old model (the chain's fingerprint records it beside
#: topomod's version, inference/fit.py ``posterior_fingerprint``).
OBSERVATION_MODEL_REVISION = 1


def _gaussian(r, scale, dof):
    return -0.5 * np.sum(r * r, axis=-1) - r.shape[-1] * (np.log(scale) + 0.5 * math.log(2 * math.pi))


def _student(r, scale, dof):
    const = special.gammaln((dof + 1) / 2) - special.gammaln(dof / 2) - 0.5 * math.log(dof * math.pi)
    return np.sum(const - 0.5 * (dof + 1) * np.log1p(r * r / dof), axis=-1) - r.shape[-1] * np.log(scale)


#: Noise models by name: log-likelihood of standardised residuals r (W, n) with scale (W,).
NOISE_MODELS = {"gaussian": _gaussian, "student-t": _student}


@dataclass
class Posterior:
    """The log-posterior of a design's modification given data files; call it with ``(W, P)``."""

    design: object
    """topomod.inference.options.Design: the nominal design whose modification is fitted."""
    datasets: list
    """topomod.inference.io ProfileData / LostMotionData, in the order given."""
    priors: PriorSet
    noise: str
    dof: float
    tables: dict = dataclasses.field(default_factory=dict)
    """Wind-up tables of the lost-motion files."""
    points: dict = dataclasses.field(default_factory=dict)
    """The profile files' trace points, checked and with their standard points (model.trace.trace_points), by tag:
    made at the first call, as they do not depend on the parameters."""

    def __post_init__(self):
        # the model's valid ranges as (column of the full parameter vector, lo, hi), once
        self._valid = [(k, *VALID[n.split(":")[0]]) for k, n in enumerate(self.priors.names)
                       if n.split(":")[0] in VALID]

    @property
    def names(self) -> list:
        return self.priors.free_names

    def _column(self, theta_full, name):
        return theta_full[:, self.priors.names.index(name)] * PARAMETERS[name.split(":")[0]][0]

    def _value(self, full, name, default):
        return self._column(full, name) if name in self.priors.names else default

    def __call__(self, theta) -> np.ndarray:
        theta = np.atleast_2d(np.asarray(theta, float))
        out = self.priors.logpdf(theta)
        full = self.priors.full(theta)
        for k, lo, hi in self._valid:
            out = np.where((full[:, k] >= lo) & (full[:, k] < hi), out, -np.inf)
        ok = np.isfinite(out)
        if ok.any():
            out[ok] = out[ok] + self.log_likelihood(full[ok])
        return np.where(np.isfinite(out), out, -np.inf)

    def modification(self, full):
        """The as-ground modification of every row of full parameter vectors ``(W, P_all)``."""
        mod = self.design.modification
        changes = {"rotation": self._value(full, "rotation_rad", mod.rotation)}
        if mod.relief is not None and RELIEF_PARAMETERS[0] in self.priors.names:  # fitted together (build_posterior)
            changes["relief"] = dataclasses.replace(
                mod.relief, **{MODIFICATION_FIELDS[n]: self._column(full, n) for n in RELIEF_PARAMETERS})
        return dataclasses.replace(mod, **changes)

    def predict(self, full, data) -> np.ndarray:
        """Model prediction for one data set, ``(W, n)`` in internal units (mm or rad)."""
        tag = ":" + data.tag
        if data.kind == "profile":
            points = self.points.get(data.tag)
            if points is None:
                points = self.points[data.tag] = trace_points(self.design.gear, data.tooth, data.flank, data.phi)
            return profile_deviation_at(points, self.modification(full),
                                        alignment=self._value(full, "alignment_rad" + tag, 0.0),
                                        offset_x=self._value(full, "offset_x_mm" + tag, 0.0),
                                        offset_y=self._value(full, "offset_y_mm" + tag, 0.0))
        return lost_motion_angle(
            self.design, self.tables[data.tag], data.torque, data.branch_used,
            rotation=self._value(full, "rotation_rad", self.design.modification.rotation),
            crank_play=self._column(full, "crank_play_arcmin" + tag),
            other_backlash=self._column(full, "other_backlash_arcmin" + tag),
            other_compliance=self._column(full, "other_compliance_arcmin_per_kNm" + tag),
            friction=self._column(full, "friction_Nm" + tag), offset=self._column(full, "angle_offset_arcsec" + tag))

    def residuals(self, full, data):
        """Standardised residuals (observed - predicted) / noise scale of one data set ``(W, n)``, the noise
        scales ``(W,)`` and the predictions ``(W, n)``, in internal units (mm or rad)."""
        pred = self.predict(full, data)
        noise = "noise_um" if data.kind == "profile" else "angle_noise_arcsec"
        scale = self._column(full, noise + ":" + data.tag)
        observed = data.deviation if data.kind == "profile" else data.angle
        return (observed - pred) / scale[:, None], scale, pred

    def log_likelihood(self, full) -> np.ndarray:
        total = np.zeros(full.shape[0])
        for data in self.datasets:
            r, scale, pred = self.residuals(full, data)
            value = NOISE_MODELS[self.noise](r, scale, self.dof)
            total = total + np.where(np.all(np.isfinite(pred), axis=-1), value, -np.inf)
        return total


def _tagged(data, index):
    """Give every data set a kind, a unique tag (file stem) and, for lost motion, the branches used."""
    stem = Path(str(getattr(data, "path", None) or f"data{index}")).stem
    kind = "lost-motion" if hasattr(data, "torque") else "profile"
    extra = {"kind": kind, "tag": stem}
    if kind == "lost-motion":
        branch = np.asarray(data.branch)
        extra["branch_used"] = np.where(branch != 0, branch, branches_from_sequence(data.torque))
    return _Tagged(data, extra)


class _Tagged:
    """A data set with the extra attributes the posterior needs (the data itself is frozen)."""

    def __init__(self, data, extra):
        self._data, self.__dict__["_extra"] = data, extra

    def __getattr__(self, name):
        if name.startswith("__") or "_extra" not in self.__dict__:  # pickling looks up dunders first
            raise AttributeError(name)
        extra = self.__dict__["_extra"]
        return extra[name] if name in extra else getattr(self.__dict__["_data"], name)


def build_posterior(design, datasets, *, priors: dict | None = None, noise: str = "gaussian",
                    dof: float = 4.0) -> Posterior:
    """The posterior of the modification of ``design`` (a :class:`topomod.inference.options.Design`) given
    ``datasets`` (topomod.inference.io records).

    ``priors`` maps parameter names (without the file suffix) to study-file prior specs and
    overrides the defaults of :data:`PARAMETERS`.  The alignment angle of a profile file is
    free only when the file has both flanks: with one flank alpha and Delta-delta enter as
    (alpha - Delta-delta) |l| and cannot be told apart; a prior that frees it for such a file
    is refused.
    """
    if noise not in NOISE_MODELS:
        raise ModelInputError(f"noise = {noise!r} is not known; allowed: {', '.join(NOISE_MODELS)}")
    priors = dict(priors or {})
    unknown = set(priors) - set(PARAMETERS)
    if unknown:
        raise ModelInputError(f"[inference.priors] {sorted(unknown)[0]} is not a parameter; allowed: "
                              f"{', '.join(PARAMETERS)}")
    tagged = [_tagged(d, i) for i, d in enumerate(datasets)]
    tags = [d.tag for d in tagged]
    if len(set(tags)) != len(tags):
        raise ModelInputError(f"data files must have different names, got {tags}")
    kinds = {d.kind for d in tagged}
    spec = lambda name: priors.get(name, PARAMETERS[name][1])
    chosen = {"rotation_rad": prior_from_spec("rotation_rad", spec("rotation_rad"))}
    if "profile" in kinds and design.modification.relief is not None:
        for name in RELIEF_PARAMETERS:
            chosen[name] = prior_from_spec(name, spec(name))
    tables = {}
    for d in tagged:
        scope = d.kind
        for name, (_, _, where) in PARAMETERS.items():
            if where != scope:
                continue
            prior = prior_from_spec(name, spec(name))
            if name == "alignment_rad" and len(set(np.asarray(d.flank).tolist())) < 2:
                if not prior.fixed:
                    raise ModelInputError(
                        f"{d.path}: only one flank is measured, so the alignment angle alpha cannot be told apart "
                        f"from the rotation Delta-delta (both enter as (alpha - Delta-delta)*l); measure both flanks "
                        f"or fix it: [inference.priors] alignment_rad = {{ fixed = 0.0 }}")
            chosen[f"{name}:{d.tag}"] = prior
        if d.kind == "lost-motion":
            top = float(np.max(np.abs(d.torque))) * design.load.disc_share * 1.5
            tables[d.tag] = windup_table(design, top)
    return Posterior(design=design, datasets=tagged, priors=PriorSet(chosen), noise=noise, dof=float(dof),
                     tables=tables)
