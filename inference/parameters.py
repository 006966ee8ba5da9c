"""The parameters of the identification: their units, default priors, scopes and the domain of the model.

Apart from the posterior (:mod:`topomod.inference.posterior`), so that reading a study file, which checks the names
of its ``[inference.priors]``, does not import the observation models.
"""

from __future__ import annotations

import dataclasses
import math

from topomod.model.params import KAPPA_RANGE, Modification, Relief
from topomod.model.units import MM_PER_UM, NMM_PER_KNM, NMM_PER_NM, RAD_PER_ARCMIN, RAD_PER_ARCSEC

__all__ = ["PARAMETERS", "VALID", "RELIEF_PARAMETERS", "MODIFICATION_PARAMETERS", "MODIFICATION_FIELDS"]

#: Parameters: name -> (internal units per unit of the name, default prior, scope).
PARAMETERS = {
    "rotation_rad": (1.0, {"uniform": [0.0, 1e-3]}, "global"),
    "root_clearance_mm": (1.0, {"uniform": [0.0, 0.1]}, "relief"),
    "tip_clearance_mm": (1.0, {"uniform": [0.0, 0.1]}, "relief"),
    "exponent_per_rad": (1.0, {"uniform": [1.0, 20.0]}, "relief"),
    "alignment_rad": (1.0, {"normal": [0.0, 5e-4]}, "profile"),
    "offset_x_mm": (1.0, {"normal": [0.0, 0.01]}, "profile"),
    "offset_y_mm": (1.0, {"normal": [0.0, 0.01]}, "profile"),
    "noise_um": (MM_PER_UM, {"halfnormal": 1.0}, "profile"),
    "crank_play_arcmin": (RAD_PER_ARCMIN, {"halfnormal": 0.3}, "lost-motion"),
    "other_backlash_arcmin": (RAD_PER_ARCMIN, {"halfnormal": 0.5}, "lost-motion"),
    "other_compliance_arcmin_per_kNm": (RAD_PER_ARCMIN / NMM_PER_KNM, {"halfnormal": 2.0}, "lost-motion"),
    "friction_Nm": (NMM_PER_NM, {"halfnormal": 5.0}, "lost-motion"),
    "angle_offset_arcsec": (RAD_PER_ARCSEC, {"normal": [0.0, 60.0]}, "lost-motion"),
    "angle_noise_arcsec": (RAD_PER_ARCSEC, {"halfnormal": 5.0}, "lost-motion"),
}

#: The fit parameters of the relief (scope 'relief'), in PARAMETERS order: they are fitted together or not at all.
RELIEF_PARAMETERS = tuple(name for name, (_, _, scope) in PARAMETERS.items() if scope == "relief")
#: The fit parameters of the modification itself (scopes 'global' and 'relief'), in PARAMETERS order.
MODIFICATION_PARAMETERS = tuple(name for name, (_, _, scope) in PARAMETERS.items() if scope in ("global", "relief"))


def _field(name: str) -> str:
    """The field of Modification or Relief a fit parameter stands for: the field its name starts with, before the
    unit suffix (``exponent_per_rad`` -> ``exponent``)."""
    fields = [f.name for cls in (Modification, Relief) for f in dataclasses.fields(cls)]
    return next(f for f in fields if name.startswith(f + "_"))


#: Fit parameter of the modification -> the field of Modification (the rotation) or Relief it replaces; each has
#: the scale 1 in PARAMETERS, so a posterior value is the field's value in internal units.
MODIFICATION_FIELDS = {name: _field(name) for name in MODIFICATION_PARAMETERS}

#: Where the model is defined (beyond the priors): name -> (low, high) in the units of the name.
VALID = {"rotation_rad": (0.0, 0.02), "root_clearance_mm": (0.0, math.inf), "tip_clearance_mm": (0.0, math.inf),
         "exponent_per_rad": KAPPA_RANGE, "noise_um": (1e-9, math.inf), "angle_noise_arcsec": (1e-9, math.inf)}
