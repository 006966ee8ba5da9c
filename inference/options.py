"""What an identification is given: the design it fits (model objects), its own settings, and where they came from.

The inference package works on these, not on a study: :class:`Design` holds the model's ``Gear``, ``Material`` and
nominal ``Modification``, the ``LoadCase`` and the model variants (``StageOptions``); :class:`InferenceOptions` the
sampler settings, noise model, priors and data files; :class:`FitSource` the name and the table digests that the
fit record and the checkpoint's fingerprint carry (``topomod.inference.fit.posterior_fingerprint``).  A study
file is turned into them once, at the study's edge (:mod:`topomod.study.identification`).

No heavy imports here: reading a study file builds an :class:`InferenceOptions` before any model is imported.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["Design", "InferenceOptions", "FitSource"]


@dataclass(frozen=True, kw_only=True)
class Design:
    """The nominal design an identification fits, as model objects (SPEC sections 0-4)."""

    gear: object
    """topomod.model.params.Gear."""
    material: object
    """topomod.model.params.Material (the wind-up of a lost-motion test, the derived outputs)."""
    modification: object
    """topomod.model.params.Modification: the nominal modification; the fit replaces its rotation and, from
    profile traces, its relief's clearances and exponent."""
    load: object
    """topomod.model.stage.LoadCase (the disc share of a lost-motion test, the derived outputs' torques)."""
    stage: object
    """topomod.model.stage.StageOptions: clearance model, Hertz constant, approach, lost-motion band."""


@dataclass(frozen=True, kw_only=True)
class InferenceOptions:
    """Sampler settings, noise model, priors and data files of an identification ([inference] of a study)."""

    walkers: int
    """emcee walkers [-]."""
    steps: int
    """Step cap of the chain [-]."""
    seed: int
    """Seed of the fit's random streams (topomod.streams) [-]."""
    noise: str
    """Noise model, a name of topomod.inference.posterior.NOISE_MODELS [-]."""
    student_dof: float
    """Degrees of freedom of the student-t noise model [-]."""
    map_starts: int
    """Starts of the multi-start MAP search [-]."""
    check_every: int
    """Steps between convergence checks [-]."""
    priors: dict = field(default_factory=dict)
    """Parameter name (without ':FILE') -> prior spec, overriding topomod.inference.parameters.PARAMETERS."""
    data: tuple = ()
    """Data files named by the study ([inference.data] files = [...]), resolved against its folder."""


@dataclass(frozen=True, kw_only=True)
class FitSource:
    """Where the design and the settings of a fit came from, as the fit record and its fingerprint give it."""

    name: str
    """Name of the study (the record's ``study``)."""
    tables: dict = field(default_factory=dict)
    """Table name -> digest ('sha256 ...') of every input table the posterior depends on, in order; the
    fingerprint holds each as ``study table [NAME]``, and ``--modification-from`` compares them."""
