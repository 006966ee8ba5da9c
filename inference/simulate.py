"""Simulated measurements from the forward model, with documented noise and nuisances.

Both take the design as model objects (a :class:`topomod.inference.options.Design`) and the name the
metadata records (a study's name).  Profile traces (:func:`simulate_profile`): the exact deviation of the design's
modification (the same routine as the likelihood, :func:`topomod.inference.profile_model.profile_deviation`,
which is :func:`topomod.model.trace.normal_deviation`: the closed profile, exact from root to tip;
the ``model`` metadata line names it and the package version) on both flanks of a few teeth, the disc turned by an alignment angle and moved by a
mounting eccentricity on the machine, plus Gaussian noise (default 0.5 um) and a
small fraction of outliers.  Lost motion (:func:`simulate_lost_motion`): one
hysteresis loop 0 -> +T -> -T -> 0 of the rated output torque with the observation
model of :mod:`topomod.inference.lost_motion_model` (other-stage compliance and backlash,
crank play, Coulomb friction, zero offset) plus Gaussian noise.  Every value used
goes into the file's metadata (``truth_*``, ``noise_*``), so a data set documents
its own truth.
"""

from __future__ import annotations

import math

import numpy as np

from .io import LostMotionData, ProfileData
from .lost_motion_model import lost_motion_angle, windup_table
from .parameters import MODIFICATION_FIELDS, RELIEF_PARAMETERS
from .profile_model import profile_deviation
from topomod import __version__
from topomod.model.units import MM_PER_UM, NMM_PER_NM, RAD_PER_ARCMIN, RAD_PER_ARCSEC

#: Which observation model makes the profile traces (a metadata line of every simulated trace).
PROFILE_MODEL = "topomod.model.trace.normal_deviation (exact, root to tip)"

__all__ = ["PROFILE_MODEL", "PROFILE_DEFAULTS", "LOST_MOTION_DEFAULTS", "simulate_profile", "simulate_lost_motion"]

#: Defaults of the profile simulation (units in the names).
PROFILE_DEFAULTS = dict(teeth=(1, 14, 27), points_per_flank=41, phi_min_deg=4.0, phi_max_deg=176.0,
                        noise_um=0.5, alignment_arcsec=15.0, offset_x_um=3.0, offset_y_um=-2.0,
                        outlier_fraction=0.0, outlier_um=5.0)

#: Defaults of the lost-motion simulation (units in the names).
LOST_MOTION_DEFAULTS = dict(points=161, noise_arcsec=1.0, crank_play_arcmin=0.15, other_backlash_arcmin=0.25,
                            other_compliance_arcmin_per_kNm=1.5, friction_Nm=3.0, angle_offset_arcsec=12.0)


def _truth(design):
    mod = design.modification
    truth = {"truth_rotation_rad": float(mod.rotation)}
    if mod.relief is not None:
        truth |= {f"truth_{name}": float(getattr(mod.relief, MODIFICATION_FIELDS[name])) for name in RELIEF_PARAMETERS}
        truth |= {"truth_working_segment_deg": [round(math.degrees(float(p)), 9) for p in mod.relief.working_segment],
                  "truth_fit": mod.relief.fit}
    return truth


def simulate_profile(design, *, seed: int, name: str, **options):
    """Profile traces of ``design``: (ProfileData, metadata); ``name`` the metadata's study; options override
    PROFILE_DEFAULTS."""
    o = PROFILE_DEFAULTS | options
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    teeth = np.asarray(o["teeth"], int)
    phi_one = np.radians(np.linspace(o["phi_min_deg"], o["phi_max_deg"], int(o["points_per_flank"])))
    tooth = np.repeat(teeth, 2 * phi_one.size)
    flank = np.tile(np.repeat(np.array([1, -1], np.int8), phi_one.size), teeth.size)
    phi = np.tile(phi_one, 2 * teeth.size)
    alignment = o["alignment_arcsec"] * RAD_PER_ARCSEC
    clean = profile_deviation(design.gear, design.modification, tooth, flank, phi, alignment=alignment,
                              offset_x=o["offset_x_um"] * MM_PER_UM, offset_y=o["offset_y_um"] * MM_PER_UM)
    noise = rng.normal(0.0, o["noise_um"] * MM_PER_UM, phi.size)
    outliers = rng.random(phi.size) < o["outlier_fraction"]
    noise = noise + outliers * rng.choice([-1.0, 1.0], phi.size) * o["outlier_um"] * MM_PER_UM
    data = ProfileData(tooth=tooth, flank=flank, phi=phi, deviation=clean + noise)
    meta = {"kind": "profile", "simulated_by": "topomod simulate", "model": f"{PROFILE_MODEL}, topomod {__version__}",
            "seed": seed, "study": name, **_truth(design), "truth_alignment_rad": alignment,
            "truth_offset_x_mm": o["offset_x_um"] * MM_PER_UM, "truth_offset_y_mm": o["offset_y_um"] * MM_PER_UM,
            "noise_um": o["noise_um"],
            "outlier_fraction": o["outlier_fraction"], "outlier_um": o["outlier_um"],
            "outliers_drawn": int(outliers.sum()), "teeth": teeth.tolist(), "units": "deviation_um: um, phi_rad: rad",
            "sign": "ISO: + = excess material over the standard profile"}
    return data, meta


def simulate_lost_motion(design, *, seed: int, name: str, **options):
    """A hysteresis loop of the stage of ``design``: (LostMotionData, metadata); ``name`` the metadata's study;
    options override LOST_MOTION_DEFAULTS."""
    o = LOST_MOTION_DEFAULTS | options
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    n = int(o["points"])
    top = design.load.rated_output_torque
    quarter = max(n // 4, 2)
    up = np.linspace(0.0, top, quarter, endpoint=False)
    down = np.linspace(top, -top, 2 * quarter, endpoint=False)
    back = np.linspace(-top, 0.0, n - 3 * quarter)
    torque = np.concatenate([up, down, back])
    branch = np.concatenate([np.ones(up.size), -np.ones(down.size), np.ones(back.size)]).astype(np.int8)
    table = windup_table(design, top * design.load.disc_share * 1.5)
    clean = lost_motion_angle(design, table, torque, branch, rotation=design.modification.rotation,
                              crank_play=o["crank_play_arcmin"] * RAD_PER_ARCMIN,
                              other_backlash=o["other_backlash_arcmin"] * RAD_PER_ARCMIN,
                              other_compliance=o["other_compliance_arcmin_per_kNm"] * RAD_PER_ARCMIN / 1e6,
                              friction=o["friction_Nm"] * NMM_PER_NM, offset=o["angle_offset_arcsec"] * RAD_PER_ARCSEC)
    angle = clean + rng.normal(0.0, o["noise_arcsec"] * RAD_PER_ARCSEC, torque.size)
    data = LostMotionData(torque=torque, angle=angle, branch=branch)
    meta = {"kind": "lost-motion", "simulated_by": "topomod simulate", "seed": seed, "study": name,
            **_truth(design), "truth_crank_play_arcmin": o["crank_play_arcmin"],
            "truth_other_backlash_arcmin": o["other_backlash_arcmin"],
            "truth_other_compliance_arcmin_per_kNm": o["other_compliance_arcmin_per_kNm"],
            "truth_friction_Nm": o["friction_Nm"], "truth_angle_offset_arcsec": o["angle_offset_arcsec"],
            "noise_arcsec": o["noise_arcsec"], "units": "torque_Nm: N*m output, angle_arcsec: output rotation",
            "sign": "clockwise + seen from +z, input locked"}
    return data, meta
