"""The two discs of a study's reducer (issue 12 item 6): the torque split, the unit's figures and their JSON keys.

The load case's output torque is T = T_c/disc_share (``[load] disc_torque_Nm`` / ``disc_share``: the torque at
which the fixed share gives T_c; 418.18 N*m for the seed).  The study gives one design for both discs, so disc A (at
psi) and disc B (at psi + pi) differ only by their phase; :func:`split_records` also shows the split when disc B is
ground smaller by a profile-size error (+ removes material: a looser disc).  ``[load] torque_split``:

* ``fixed`` (default): every one-disc figure (load distribution at T_c, lost-motion band, stiffness, transmission
  error at disc_share) is as before; the computed split and the unit's figures are reported beside them;
* ``computed``: :func:`resolve_split`, called by ``load_study`` (topomod.study.studyfile.schema), replaces T_c and
  disc_share by disc A's computed clockwise share of T before anything is evaluated, so every one-disc figure of
  every command (evaluate, run, the Monte Carlo of tolerance and allocate, simulate and fit) uses it.

Units at the edge: arcmin, arcsec, N*m, N*m/arcmin, um.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from topomod.files import finite
from topomod.model.deviations import Deviations
from topomod.model.reducer import evaluate_reducer, unit_transmission_error
from topomod.model.stage import FIXED_SPLIT
from topomod.model.units import ARCMIN_PER_RAD, ARCSEC_PER_RAD, MM_PER_UM, NM_PER_NMM, NM_PER_ARCMIN_PER_NMM_PER_RAD

__all__ = ["SPLIT_PROFILE_SIZE_UM", "evaluate_unit", "resolve_split", "unit_summary", "split_records"]

#: Profile-size errors of disc B (+ removes material: a looser disc) of the report's split table [um].
SPLIT_PROFILE_SIZE_UM = (0.0, 0.1, 0.25, 0.5, 1.0, 2.0, 3.0)



def evaluate_unit(study, phase=0.0, deviations_b: Deviations | None = None):
    """The study's design on both discs (disc B with ``deviations_b``) at crank phase ``phase`` [rad]
    (topomod.model.reducer.evaluate_reducer with the study's load case and model variants)."""
    load, opts = study.load, study.options
    return evaluate_reducer(study.gear, study.material, study.modification, output_torque=load.output_torque,
                            rated_output_torque=load.rated_output_torque, band=opts.lost_motion_band,
                            deviations_b=deviations_b, phase=phase,
                            crank_bearing_clearance=load.crank_bearing_clearance,
                            crank_circle_radius=load.crank_circle_radius, clearance_model=opts.clearance_model,
                            hertz=opts.hertz, approach=opts.approach)


def resolve_split(study):
    """The study itself with ``torque_split = "fixed"``; with ``"computed"``, the study whose disc torque and disc
    share are disc A's computed clockwise share of the output torque T (so T stays T).  Called once, by
    ``load_study``; the study's ``document`` keeps the file's values.  Interference leaves the
    study as it is (there is no split to compute; its figures are NaN anyway)."""
    if study.load.torque_split == FIXED_SPLIT:
        return study
    unit = evaluate_unit(study)
    share = float(unit.share[0])
    if not math.isfinite(share):
        return study
    load = dataclasses.replace(study.load, disc_torque=share * study.load.output_torque, disc_share=share)
    return dataclasses.replace(study, load=load)


def _unit_te(study):
    """The unit's transmission error at the light load (kinematic_load x rated output torque) and at T."""
    opts = study.options
    torques = (opts.kinematic_load * study.load.rated_output_torque, study.load.output_torque)
    return unit_transmission_error(study.gear, study.material, study.modification, torques=torques,
                                   clearance_model=opts.clearance_model, hertz=opts.hertz, approach=opts.approach)


def unit_summary(study, unit=None, te=None) -> dict:
    """The JSON keys of the two-disc unit of the nominal design at crank phase 0: the split (share of disc A, at psi,
    per sense, at T and at the band), the discs' torques at T (clockwise), and the unit's dead band, backlash, lost
    motion, stiffness (smaller sense) and transmission error (peak-to-peak, worse sense)."""
    unit = evaluate_unit(study) if unit is None else unit
    te = _unit_te(study) if te is None else te
    bad = bool(unit.interference)
    nulls = lambda value: None if bad else value
    angle = lambda v: finite(v * ARCMIN_PER_RAD)
    ptp = te.peak_to_peak * ARCSEC_PER_RAD  # (torque, sense)
    return {
        "torque_split": study.load.torque_split,
        "two_disc_output_torque_Nm": float(study.load.output_torque * NM_PER_NMM),
        "two_disc_share": nulls([finite(v) for v in unit.share]),
        "two_disc_band_share": nulls([finite(v) for v in unit.band_share]),
        "two_disc_torques_Nm": nulls([finite(v * NM_PER_NMM) for v in unit.disc_torque[0]]),
        "unit_free_angle_arcmin": [angle(v) for v in unit.free_angle],
        "unit_dead_band_arcmin": angle(unit.dead_band),
        "unit_backlash_arcmin": angle(unit.backlash),
        "unit_lost_motion_arcmin": nulls(angle(unit.lost_motion)),
        "unit_torsional_stiffness_Nm_per_arcmin": nulls(finite(np.min(unit.stiffness) * NM_PER_ARCMIN_PER_NMM_PER_RAD)),
        "unit_band_stiffness_Nm_per_arcmin": nulls(finite(np.min(unit.band_stiffness) * NM_PER_ARCMIN_PER_NMM_PER_RAD)),
        "unit_transmission_error_arcsec": None if bool(te.interference) else finite(np.max(ptp[1])),
        "unit_kinematic_transmission_error_arcsec": None if bool(te.interference) else finite(np.max(ptp[0])),
        "two_disc_converged": bool(unit.converged) and bool(te.converged),
    }


def split_records(study) -> dict:
    """The report's records: ``two_disc_split``, the split and the unit's figures when disc B carries a profile-size
    error of :data:`SPLIT_PROFILE_SIZE_UM` (one batch), and ``two_discs``, the per-sense figures of the nominal unit."""
    import pandas as pd  # here, not at the top: `topomod evaluate` needs no table (pandas: 0.3 s of its start)
    sizes = np.asarray(SPLIT_PROFILE_SIZE_UM, float)
    batch = evaluate_unit(study, deviations_b=Deviations(profile_size=sizes * MM_PER_UM))
    heavier = np.maximum(batch.share, 1.0 - batch.share)          # (size, sense)
    heavier_band = np.maximum(batch.band_share, 1.0 - batch.band_share)
    table = pd.DataFrame({
        "disc_b_profile_size_um": sizes,
        "share_disc_a_cw": batch.share[:, 0], "share_disc_a_ccw": batch.share[:, 1],
        "heavier_share": np.max(heavier, axis=-1), "heavier_band_share": np.max(heavier_band, axis=-1),
        "unit_backlash_arcmin": batch.backlash * ARCMIN_PER_RAD,
        "unit_lost_motion_arcmin": batch.lost_motion * ARCMIN_PER_RAD,
        "unit_torsional_stiffness_Nm_per_arcmin": np.min(batch.stiffness, axis=-1) * NM_PER_ARCMIN_PER_NMM_PER_RAD,
        "unit_band_stiffness_Nm_per_arcmin": np.min(batch.band_stiffness, axis=-1) * NM_PER_ARCMIN_PER_NMM_PER_RAD,
        "converged": batch.converged})
    nominal = evaluate_unit(study)
    meta = {"output_torque_Nm": float(study.load.output_torque * NM_PER_NMM),
            "torque_split": study.load.torque_split,
            "stiffness_per_sense_Nm_per_arcmin": [finite(v * NM_PER_ARCMIN_PER_NMM_PER_RAD) for v in nominal.stiffness],
            "band_stiffness_per_sense_Nm_per_arcmin": [finite(v * NM_PER_ARCMIN_PER_NMM_PER_RAD)
                                                        for v in nominal.band_stiffness],
            "disc_torques_Nm": [[finite(v * NM_PER_NMM) for v in row] for row in nominal.disc_torque]}
    return {"two_disc_split": table, "two_discs": meta}
