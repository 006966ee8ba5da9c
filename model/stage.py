"""The load case and the model variants of a stage evaluation, and the one place that turns them into the keyword
arguments of :func:`topomod.model.evaluate.evaluate_stage` and :func:`topomod.model.evaluate.stage_outputs`.

The nominal records, the Monte Carlo and the identification all evaluate the stage through
:func:`stage_arguments`, so the lost-motion band torque B = band x rated output torque x disc share (SPEC
section 4) and the model switches have one definition.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["CLEARANCE_MODEL_NAMES", "EXACT", "CONSISTENT", "PAPER", "HERTZ_NAMES", "APPROACH_NAMES", "SENSES",
           "SENSE_NAMES", "SENSE_SUFFIXES", "TORQUE_SPLIT_NAMES", "FIXED_SPLIT", "COMPUTED_SPLIT", "LoadCase",
           "StageOptions", "stage_arguments"]

#: Names of the clearance models, the first the default (SPEC section 2).  The functions are
#: ``topomod.model.clearance.CLEARANCE_MODELS``, one per name in this order; the names live here, apart from them,
#: so that reading a study file does not import the exact geometry and its scipy.optimize (about 0.5 s of every
#: refused command).
CLEARANCE_MODEL_NAMES = ("exact", "consistent", "paper")
#: The three names, for code that treats one model apart (the exact path's options, the errors each one takes).
EXACT, CONSISTENT, PAPER = CLEARANCE_MODEL_NAMES

#: Names of the Hertz constants and of the approach forms of the load distribution, the first the default (SPEC
#: section 3); the registries are ``topomod.model.load.HERTZ_CONSTANTS`` and ``APPROACHES``, one entry per name in
#: this order.  Here for the same reason: topomod.model.load imports its numba kernel (and numba, scipy).
HERTZ_NAMES = ("corrected", "seed")
APPROACH_NAMES = ("puttock-thwaite", "johnson")

#: The two senses of torque (SPEC section 0): +1 clockwise, closing the right flank; -1 counterclockwise, the left
#: flank.  Their names, and the suffix of each sense's per-sample outputs of ``topomod.model.evaluate.stage_outputs``
#: (the clockwise sense unsuffixed, as ``StageResult.load`` and ``topomod evaluate --json``).
SENSES = (1, -1)
SENSE_NAMES = ("clockwise", "counterclockwise")
SENSE_SUFFIXES = ("", "_" + SENSE_NAMES[1])

#: How the output torque splits between the two discs of the unit, the first the default (issue 12 item 6):
#: ``fixed``, one disc carries ``disc_share`` of it (the seed's strength convention); ``computed``, the split that
#: topomod.model.reducer solves for the two discs on one rigid output.  Here so that reading a study file does not
#: import the model.
TORQUE_SPLIT_NAMES = ("fixed", "computed")
FIXED_SPLIT, COMPUTED_SPLIT = TORQUE_SPLIT_NAMES


@dataclass(frozen=True, kw_only=True)
class LoadCase:
    """Loads of a stage (SPEC sections 3-4)."""

    disc_torque: float
    """Torque T_c on one disc for the load distribution [N*mm]."""
    rated_output_torque: float
    """Rated output torque T of the reducer, base of the lost-motion band [N*mm]."""
    disc_share: float
    """Share of the output torque carried by one disc, T_c = share*T [-]."""
    crank_circle_radius: float | None
    """Crank-circle radius R_k, None when there is no crank-bearing clearance [mm]."""
    crank_bearing_clearance: float
    """Crank-bearing radial clearance u [mm]."""
    torque_split: str = TORQUE_SPLIT_NAMES[0]
    """One of :data:`TORQUE_SPLIT_NAMES`: where ``disc_torque`` and ``disc_share`` come from [-]."""

    @property
    def output_torque(self) -> float:
        """Output torque of the load case, T = T_c/share: the torque at which the share gives T_c [N*mm]."""
        return self.disc_torque / self.disc_share

    def band_disc_torque(self, band: float) -> float:
        """Disc torque B at the lost-motion band: band x rated output torque x disc share [N*mm]."""
        return band * self.rated_output_torque * self.disc_share


@dataclass(frozen=True, kw_only=True)
class StageOptions:
    """Model variants chosen by name (the registries of topomod.model) and the lost-motion band."""

    clearance_model: str
    """One of :data:`CLEARANCE_MODEL_NAMES` [-]."""
    hertz: str
    """Name in topomod.model.load.HERTZ_CONSTANTS [-]."""
    approach: str
    """Name in topomod.model.load.APPROACHES [-]."""
    lost_motion_band: float
    """Lost-motion band as a fraction of the rated output torque [-]."""


def stage_arguments(load: LoadCase, options: StageOptions, **overrides) -> dict:
    """Keyword arguments of ``evaluate_stage`` / ``stage_outputs`` for a load case and its model variants;
    ``overrides`` replace any of them (e.g. a per-sample crank-bearing clearance, another clearance model)."""
    arguments = dict(disc_torque=load.disc_torque, band_torque=load.band_disc_torque(options.lost_motion_band),
                     crank_bearing_clearance=load.crank_bearing_clearance,
                     crank_circle_radius=load.crank_circle_radius, clearance_model=options.clearance_model,
                     hertz=options.hertz, approach=options.approach)
    unknown = set(overrides) - set(arguments)
    if unknown:
        raise TypeError(f"stage_arguments: unknown overrides {sorted(unknown)}")
    return arguments | overrides
