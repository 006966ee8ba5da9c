"""Errors from draws: the tolerance model of a study turns uniform draws into the model's inputs.

:class:`ToleranceModel` holds the tolerances of a study (parsed from its ``[tolerances.NAME]`` tables and
``[[correlations]]`` by :func:`topomod.study.studyfile.tolerances.parse_tolerances`) and the layout of their uniform
draws; :meth:`ToleranceModel.errors` turns draws u in [0, 1)^D of a plain or scrambled-Sobol stream into
:class:`~topomod.model.deviations.Deviations`, the as-ground :class:`~topomod.model.params.Modification` and the
crank-bearing clearance, through the Gaussian copula and the inverse CDFs, optionally with every width scaled (common
random numbers for the allocation).  :data:`ERRORS` is the registry of the errors it knows (the study file's
tolerance names).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from topomod.model.deviations import Deviations
from topomod.model.params import KAPPA_RANGE, Relief
from topomod.study.studyfile.asground import GROUP as ASGROUND_GROUP, NAME as ASGROUND_NAME

if TYPE_CHECKING:  # the parsed entries; the study file imports this module, not the other way
    from topomod.study.studyfile.tolerances import Tolerance

__all__ = ["ERRORS", "RELIEF_ERRORS", "SHARED_ERRORS", "DISCS", "ToleranceModel"]

#: Errors by name: (kind of unit, allowed `per`, default `per`, components, bounds of the nominal + value).
ERRORS = {
    "pin_radius": ("length", ("pin", "all"), "pin", 1, None),
    "pin_radial_position": ("length", ("pin", "all"), "pin", 1, None),
    "pin_angular_position": ("angle", ("pin", "all"), "pin", 1, None),
    "housing_offset": ("length", ("all",), "all", 2, None),  # x and y, independent, same distribution
    "eccentricity": ("length", ("all",), "all", 1, None),
    "crank_phase": ("length", ("all",), "all", 1, None),  # tangential shift d_t of the disc centre
    "crank_bearing_clearance": ("length", ("all",), "all", 1, (0.0, None)),
    "profile_size": ("length", ("all", "tooth"), "all", 1, None),  # per tooth: each tooth its own size
    "profile_shift": ("length", ("all",), "all", 1, None),
    "tooth_pitch": ("angle", ("tooth", "all"), "tooth", 1, None),
    "rotation": ("angle", ("all",), "all", 1, (0.0, None)),
    "root_clearance": ("length", ("all",), "all", 1, (0.0, None)),
    "tip_clearance": ("length", ("all",), "all", 1, (0.0, None)),
    "exponent": ("per_rad", ("all",), "all", 1, KAPPA_RANGE),
    "working_segment": ("angle", ("all",), "all", 2, (0.0, math.pi)),  # start and end, independent
}


#: The errors of the relief: those named as a field of topomod.model.params.Relief, in ERRORS order.
RELIEF_ERRORS = tuple(name for name in ERRORS if name in {f.name for f in dataclasses.fields(Relief)})

#: Discs per Monte Carlo sample (``[monte_carlo] discs``): 1, one disc at the fixed disc share
#: (topomod.model.evaluate.stage_outputs); 2, the two-disc unit (topomod.model.reducer.unit_outputs).
DISCS = (1, 2)

#: The errors of the unit that both discs see (two discs): one pin set and one housing, and the one crank-bearing
#: play that topomod.model.reducer takes for both discs.  Every other error is each disc's own.
SHARED_ERRORS = ("pin_radius", "pin_radial_position", "pin_angular_position", "housing_offset",
                 "crank_bearing_clearance")

#: The fields of topomod.model.deviations.Deviations that the shared errors set (disc B takes disc A's).
_SHARED_FIELDS = ("pin_radius", "pin_radial", "pin_angular", "housing_offset_x", "housing_offset_y")


@dataclass(frozen=True)
class ToleranceModel:
    """The tolerances of a study and the layout of their uniform draws."""

    tolerances: tuple
    """Tolerance entries in study order."""
    pins: int
    teeth: int
    correlations: tuple = ()
    """(name_a, name_b, rho) pairs."""
    max_scales: dict = dataclasses.field(default_factory=dict)
    """name -> largest width factor that keeps nominal + error physical (bounded errors only)."""
    as_ground: object = None
    """topomod.study.studyfile.asground.AsGround: posterior rows that replace the nominal modification in every
    sample (one uniform column, the last, picks the row), or None."""
    discs: int = 1
    """Discs per sample (:data:`DISCS`).  With 2, a sample's row of uniforms is disc A's :attr:`layout` followed by
    disc B's own errors (:attr:`layout_b`: every error but :data:`SHARED_ERRORS`, and the as-ground row)."""

    @property
    def per_tooth(self) -> bool:
        """Whether an error is drawn per tooth (tooth pitch, per-tooth profile size): which pin meets which tooth
        then matters, and the crank phases spread over an output turn (montecarlo.crank_phases)."""
        return any(t.per == "tooth" for t in self.tolerances)

    def columns(self, tol: Tolerance) -> int:
        """Number of uniform draws one sample needs for this error."""
        count = {"pin": self.pins, "tooth": self.teeth, "all": 1}[tol.per]
        return count * ERRORS[tol.name][3]

    @property
    def layout(self) -> dict:
        """name -> slice of the draw columns; the as-ground row's uniform last (asground.NAME)."""
        out, start = {}, 0
        for tol in self.tolerances:
            out[tol.name] = slice(start, start + self.columns(tol))
            start += self.columns(tol)
        if self.as_ground is not None:
            out[ASGROUND_NAME] = slice(start, start + 1)
        return out

    @property
    def value_layout(self) -> dict:
        """name -> slice of the columns of the error values (:meth:`values` side by side, in layout order): the
        as-ground row has one column per fitted parameter, every error as many as its draws."""
        out, start = {}, 0
        for name, cols in self.layout.items():
            width = len(self.as_ground.names) if name == ASGROUND_NAME else cols.stop - cols.start
            out[name] = slice(start, start + width)
            start += width
        return out

    @property
    def disc_dimension(self) -> int:
        """Uniforms of one disc (disc A): the columns of :attr:`layout`."""
        return sum(self.columns(t) for t in self.tolerances) + (self.as_ground is not None)

    @property
    def dimension(self) -> int:
        """Uniforms per sample: disc A's, and with two discs disc B's own (:attr:`layout_b`)."""
        return self.disc_dimension + sum(s.stop - s.start for s in self.layout_b.values())

    @property
    def layout_b(self) -> dict:
        """name -> slice of disc B's own draw columns, after disc A's (empty with one disc); the shared errors
        (:data:`SHARED_ERRORS`) have none: disc B sees disc A's."""
        if self.discs == 1:
            return {}
        out, start = {}, self.disc_dimension
        for name, cols in self.layout.items():
            if name not in SHARED_ERRORS:
                out[name] = slice(start, start + cols.stop - cols.start)
                start += cols.stop - cols.start
        return out

    def draw_columns(self, name: str) -> np.ndarray:
        """Every draw column of the error ``name``: disc A's and, with two discs, disc B's own (a Sobol group and
        the allocation's width cover the error of both discs)."""
        return np.concatenate([np.arange(s.start, s.stop) for s in (self.layout.get(name), self.layout_b.get(name))
                               if s is not None])

    def draws_b(self, u: np.ndarray) -> np.ndarray:
        """Disc B's row of uniforms in disc A's :attr:`layout` (its own columns; the shared ones disc A's)."""
        layout = self.layout
        out = np.array(u[:, :self.disc_dimension], float)
        for name, cols in self.layout_b.items():
            out[:, layout[name]] = u[:, cols]
        return out

    @property
    def groups(self) -> list:
        """Independent groups for sensitivity: (label, [names]); correlated errors share one."""
        parent = {t.name: t.name for t in self.tolerances}

        def root(n):
            while parent[n] != n:
                n = parent[n]
            return n
        for a, b, _ in self.correlations:
            parent[root(b)] = root(a)
        groups = {}
        for t in self.tolerances:
            groups.setdefault(root(t.name), []).append(t.name)
        out = [("+".join(names), names) for names in groups.values()]
        return out + ([(ASGROUND_GROUP, [ASGROUND_NAME])] if self.as_ground is not None else [])

    def _correlate(self, u: np.ndarray) -> np.ndarray:
        """Gaussian copula: correlate the normal scores of the paired errors, column by column."""
        if not self.correlations:
            return u
        from scipy import special  # here, as in Tolerance.ppf: reading a study must not cost scipy's ~1 s

        layout = self.layout
        z = special.ndtri(np.clip(u, 1e-16, 1 - 1e-16))
        for label, members in self.groups:
            if len(members) < 2:
                continue
            corr = np.eye(len(members))
            for a, b, rho in self.correlations:
                if a in members:
                    i, j = members.index(a), members.index(b)
                    corr[i, j] = corr[j, i] = rho
            w, v = np.linalg.eigh(corr)
            root_c = v * np.sqrt(np.clip(w, 0.0, None))
            block = np.stack([z[:, layout[m]] for m in members], axis=-1)  # (n, cols, members)
            mixed = block @ root_c.T
            for k, m in enumerate(members):
                z[:, layout[m]] = mixed[..., k]
        out = u.copy()
        for label, members in self.groups:
            if len(members) > 1:
                for m in members:
                    out[:, layout[m]] = special.ndtr(z[:, layout[m]])
        return out

    def values(self, u: np.ndarray, scales=None) -> dict:
        """Error values in internal units: name -> ``(n, columns)``; ``scales`` name -> width factor.  The as-ground
        modification (asground.NAME) is a posterior row per sample, ``(n, parameters)``; a factor 0 for it gives
        every sample the posterior mean (the centre design of the allocation)."""
        u = self._correlate(np.asarray(u, float))
        scales = scales or {}
        layout = self.layout
        out = {t.name: t.ppf(u[:, layout[t.name]], scales.get(t.name, 1.0)) for t in self.tolerances}
        if self.as_ground is not None:
            ag = self.as_ground
            out[ASGROUND_NAME] = (np.broadcast_to(ag.mean, (u.shape[0], len(ag.names))).copy()
                                  if scales.get(ASGROUND_NAME, 1.0) == 0.0
                                  else ag.values(u[:, layout[ASGROUND_NAME]][:, 0]))
        return out

    def errors(self, u: np.ndarray, study, scales=None):
        """Model inputs for draws ``u`` ``(n, D)``: (Deviations, as-ground Modification, crank-bearing clearance)."""
        v = self.values(u, scales)
        n = u.shape[0]
        def common(name):
            return v[name][:, 0] if name in v else 0.0

        def per(name):
            if name not in v:
                return 0.0
            return v[name] if v[name].shape[1] > 1 else v[name][:, 0]
        dev = Deviations(pin_radius=per("pin_radius"), pin_radial=per("pin_radial_position"),
                         pin_angular=per("pin_angular_position"),
                         housing_offset_x=v["housing_offset"][:, 0] if "housing_offset" in v else 0.0,
                         housing_offset_y=v["housing_offset"][:, 1] if "housing_offset" in v else 0.0,
                         eccentricity=common("eccentricity"), disc_shift=common("crank_phase"),
                         profile_size=per("profile_size"), profile_shift=common("profile_shift"),
                         tooth_pitch=per("tooth_pitch"))
        mod = study.modification
        if ASGROUND_NAME in v:  # the posterior row replaces the nominal rotation and relief (asground.py)
            mod = self.as_ground.modification(mod, v[ASGROUND_NAME])
        changes = {}
        if "rotation" in v:
            changes["rotation"] = mod.rotation + v["rotation"][:, 0]
        relief = mod.relief
        drawn = [name for name in RELIEF_ERRORS if name in v]
        if relief is not None and drawn:  # each drawn field: nominal + error (a pair: each component its own)
            changes["relief"] = dataclasses.replace(relief, **{
                name: (tuple(x + v[name][:, k] for k, x in enumerate(getattr(relief, name)))
                       if ERRORS[name][3] > 1 else getattr(relief, name) + v[name][:, 0]) for name in drawn})
        as_ground = dataclasses.replace(mod, **changes) if changes else mod
        clearance = study.load.crank_bearing_clearance + (v["crank_bearing_clearance"][:, 0]
                                                          if "crank_bearing_clearance" in v else np.zeros(n))
        return dev, as_ground, clearance

    def disc_errors(self, u: np.ndarray, study, scales=None):
        """Model inputs of both discs for draws ``u`` ``(n, D)`` of a two-disc model: (Deviations of disc A, its
        Modification, Deviations of disc B, its Modification, crank-bearing clearance).  Disc B's errors come from
        :meth:`draws_b` with the same widths ``scales``; its pin and housing errors are disc A's (also where a
        correlation with an error of its own would mix them)."""
        dev_a, mod_a, clearance = self.errors(u, study, scales)
        dev_b, mod_b, _ = self.errors(self.draws_b(u), study, scales)
        dev_b = dataclasses.replace(dev_b, **{name: getattr(dev_a, name) for name in _SHARED_FIELDS})
        return dev_a, mod_a, dev_b, mod_b, clearance
