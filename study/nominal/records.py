"""From a study to result records: the nominal evaluation, the curves and tables of the report.

Everything here is computation; nothing is written.  :func:`evaluate_study`
gives the nominal design at a crank phase psi (default 0) and :func:`summary` the JSON record of
``topomod evaluate --json`` (and ``summary.json``).  :func:`build_records`
adds the per-pin table for the three clearance models, the profile and relief
curves, the torque-angle curve, the crank-phase sweep and the comparison with
the seed paper.  Units: internal values are mm, rad, N, N*mm, MPa; the records
carry their units in their column names.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pandas is imported where a table is built: `topomod evaluate` needs no table (0.3 s)
    import pandas as pd

from topomod.files import finite
from topomod.model import mesh
from topomod.model.clearance import CLEARANCE_MODELS, clearance
from topomod.model.backlash import torque_angle
from topomod.model.evaluate import STIFFNESS_RANGE, StageResult, evaluate_stage, flank_windup, torsional_stiffness
from topomod.model.profile import curve, standard_profile
from topomod.model.relief import fit_relief, relief_offset
from topomod.model.stage import stage_arguments
from topomod.model.trace import normal_deviation
from topomod.model.units import ARCMIN_PER_RAD, NM_PER_ARCMIN_PER_NMM_PER_RAD, NMM_PER_NM, UM_PER_MM
from topomod.study.nominal.reducer import unit_summary
from topomod.study.nominal.transmission import transmission_summary

__all__ = ["evaluate_study", "summary", "nominal_tables", "stiffness"]


def evaluate_study(study, phase=0.0, **overrides) -> StageResult:
    """The study's design at crank phase ``phase`` [rad] (``()`` or ``(S,)``)."""
    kwargs = stage_arguments(study.load, study.options) | overrides
    return evaluate_stage(study.gear, study.material, study.modification, phase=phase, **kwargs)


def stiffness(study, result: StageResult) -> dict:
    """Output-side torsional stiffness (50-100 % of the rated output torque) and band stiffness (zero to the
    lost-motion band beyond the free angle) of the design, per sense (clockwise, counterclockwise) and the
    smaller of the two [N*m/arcmin] (topomod.model.evaluate.torsional_stiffness)."""
    rated, band = torsional_stiffness(study.gear, study.material, result.clearance,
                                      rated_output_torque=study.load.rated_output_torque,
                                      disc_share=study.load.disc_share, band=study.options.lost_motion_band,
                                      hertz=study.options.hertz, approach=study.options.approach)
    record = {}
    for name, value in (("torsional_stiffness", rated), ("band_stiffness", band)):
        per_sense = [finite(v * NM_PER_ARCMIN_PER_NMM_PER_RAD) for v in np.asarray(value).reshape(2)]
        record[f"{name}_Nm_per_arcmin"] = None if None in per_sense else min(per_sense)
        record[f"{name}_per_sense_Nm_per_arcmin"] = per_sense
    return record


def summary(study, result: StageResult, phase_deg: float = 0.0) -> dict:
    """The JSON record of one nominal evaluation (keys of ``topomod evaluate --json``) at crank phase
    ``phase_deg`` [deg] (the phase ``result`` was evaluated at, recorded as given)."""
    clr, load = result.clearance, result.load
    right = np.flatnonzero(clr.flank > 0)
    interference = bool(result.interference)
    shape = None if study.modification.relief is None else fit_relief(study.modification.relief)
    first, last = load.pin_range()
    nulls = lambda value: None if interference else value
    stiff = stiffness(study, result)
    return {
        "study": study.name,
        "clearance_model": study.options.clearance_model,
        "hertz": study.options.hertz,
        "approach": study.options.approach,
        "k1_definition": study.gear.k1_definition,
        "K1": finite(study.gear.k1),
        "phase_deg": float(phase_deg),
        "rotation_rad": finite(study.modification.rotation),
        "relief_m1_mm": None if shape is None else finite(shape.m1),
        "relief_m2_mm": None if shape is None else finite(shape.m2),
        "pins": [int(i) for i in right],
        "pin_angles_deg": [round(float(np.degrees(clr.phi[i])) % 360.0, 9) for i in right],
        "teeth_in_contact": nulls(int(load.teeth_in_contact)),
        "first_pin": nulls(int(first)),
        "last_pin": nulls(int(last)),
        "max_contact_force_N": nulls(finite(load.reference_force)),
        "max_pin_force_N": nulls(finite(load.max_pin_force)),
        "max_deformation_um": nulls(finite(load.max_deformation * UM_PER_MM)),
        "max_contact_stress_MPa": nulls(finite(load.max_stress)),
        "contact_forces_N": nulls([finite(load.forces[i]) for i in right]),
        "clearance_um": [finite(clr.clearance[i] * UM_PER_MM) for i in right],
        "free_angle_per_side_arcmin": finite(clr.free_angle[0] * ARCMIN_PER_RAD),
        "free_angle_left_arcmin": finite(clr.free_angle[1] * ARCMIN_PER_RAD),
        "dead_band_arcmin": finite(result.dead_band * ARCMIN_PER_RAD),
        "backlash_arcmin": finite(result.backlash * ARCMIN_PER_RAD),
        "lost_motion_arcmin": nulls(finite(result.lost_motion * ARCMIN_PER_RAD)),
        "torsional_stiffness_Nm_per_arcmin": nulls(stiff["torsional_stiffness_Nm_per_arcmin"]),
        "band_stiffness_Nm_per_arcmin": nulls(stiff["band_stiffness_Nm_per_arcmin"]),
        # over the mesh period, whatever phase_deg says (topomod.study.nominal.transmission)
        **transmission_summary(study),
        # the two discs of the unit at psi = 0 and pi (topomod.study.nominal.reducer)
        **unit_summary(study),
        "interference": interference,
        "converged": bool(result.converged),
    }


def _pin_table(study, result: StageResult) -> pd.DataFrame:
    import pandas as pd
    gear, mod = study.gear, study.modification
    clr = result.clearance
    right = np.flatnonzero(clr.flank > 0)
    shape = None if mod.relief is None else fit_relief(mod.relief)
    table = {
        "pin": right,
        "phi_deg": np.degrees(clr.phi[right]),
        "arm_mm": clr.arm[right],
        "relief_um": relief_offset(np.mod(clr.phi[right], 2 * np.pi), shape) * UM_PER_MM if shape else 0.0 * right,
    }
    for name in CLEARANCE_MODELS:
        other = clr if name == clr.model else clearance(gear, mod, 0.0, model=name)
        table[f"gap_um_{name}"] = other.gap[right] * UM_PER_MM
        table[f"clearance_um_{name}"] = other.clearance[right] * UM_PER_MM
    table["closing_angle_arcmin"] = clr.closing_angle[right] * ARCMIN_PER_RAD
    table["force_N"] = result.load.forces[right]
    table["stress_MPa"] = result.load.stress[right]
    table["in_contact"] = result.load.contact[right]
    return pd.DataFrame(table)


def _profile_table(study, points: int) -> pd.DataFrame:
    import pandas as pd
    gear, mod = study.gear, study.modification
    t = np.linspace(-np.pi, np.pi, points)
    xs, ys = standard_profile(gear, t)
    _, _, dx, dy = curve(t, radius=gear.pin_circle_radius, eccentricity=gear.eccentricity, k1=gear.k1,
                         ratio=gear.ratio, offset=gear.pin_radius, derivatives=1)
    # outward normal of the standard profile: t runs clockwise about O_c, so the tangent turned
    # clockwise by 90 degrees points out of the disc
    nx, ny = dy, -dx
    norm = np.hypot(nx, ny)
    # the deviation a profile trace measures (one definition, topomod.model.trace): along the standard normal to
    # the closed modified profile; t in [-pi, 0) is the left flank of tooth z_c (phi = -t), [0, pi] the right
    # flank of tooth 1
    left = t < 0
    deviation = normal_deviation(gear, mod, np.where(left, gear.teeth, 1), np.where(left, -1, 1), np.abs(t))
    xm, ym = xs + deviation * nx / norm, ys + deviation * ny / norm  # the modified surface on that normal
    return pd.DataFrame({"t_rad": t, "phi_deg": np.degrees(np.mod(t, 2 * np.pi)), "x_standard_mm": xs,
                         "y_standard_mm": ys, "x_modified_mm": xm, "y_modified_mm": ym,
                         "normal_x": nx / norm, "normal_y": ny / norm, "deviation_um": deviation * UM_PER_MM})


def _relief_table(study, points: int) -> pd.DataFrame:
    import pandas as pd
    phi = np.linspace(0.0, np.pi, points)
    mod = study.modification
    shape = None if mod.relief is None else fit_relief(mod.relief)
    return pd.DataFrame({"phi_deg": np.degrees(phi), "relief_um": relief_offset(phi, shape) * UM_PER_MM})


def _torque_angle(study, result: StageResult, points: int) -> tuple[pd.DataFrame, dict]:
    import pandas as pd
    gear, material, load, opts = study.gear, study.material, study.load, study.options
    rated_disc = load.rated_output_torque * load.disc_share
    frac = np.linspace(-1.0, 1.0, points)
    frac = frac[frac != 0]
    disc = np.abs(frac) * rated_disc
    clr = result.clearance
    angle = np.full(frac.shape, np.nan)
    if not bool(result.interference):
        pos, neg = (flank_windup(gear, material, clr, disc, s, hertz=opts.hertz, approach=opts.approach)
                    for s in (1, -1))
        angle = torque_angle(frac, clr.free_angle, pos, neg, float(result.play))
    table = pd.DataFrame({"output_torque_Nm": frac * load.rated_output_torque / NMM_PER_NM,
                          "disc_torque_Nm": np.sign(frac) * disc / NMM_PER_NM, "angle_arcmin": angle * ARCMIN_PER_RAD})
    band = opts.lost_motion_band * load.rated_output_torque
    marks = {"band": opts.lost_motion_band, "band_output_torque_Nm": band / NMM_PER_NM,
             "band_disc_torque_Nm": load.band_disc_torque(opts.lost_motion_band) / NMM_PER_NM,
             "angle_plus_arcmin": finite((clr.free_angle[0] + result.windup_band[0] + result.play) * ARCMIN_PER_RAD),
             "angle_minus_arcmin": finite(-(clr.free_angle[1] + result.windup_band[1] + result.play) * ARCMIN_PER_RAD),
             "lost_motion_arcmin": finite(result.lost_motion * ARCMIN_PER_RAD),
             "backlash_arcmin": finite(result.backlash * ARCMIN_PER_RAD),
             "stiffness_range": STIFFNESS_RANGE} | stiffness(study, result)
    return table, marks


def _phase_sweep(study, points: int) -> pd.DataFrame:
    import pandas as pd
    psi = mesh.phase_grid(study.gear.pins, points)
    res = evaluate_study(study, phase=psi)
    first, last = res.load.pin_range()
    return pd.DataFrame({"psi_deg": np.degrees(psi), "max_contact_force_N": res.load.reference_force,
                         "max_pin_force_N": res.load.max_pin_force, "teeth_in_contact": res.load.teeth_in_contact,
                         "first_pin": first, "last_pin": last, "dead_band_arcmin": res.dead_band * ARCMIN_PER_RAD,
                         "max_contact_stress_MPa": res.load.max_stress, "converged": res.converged})


def nominal_tables(study, result: StageResult, *, fast: bool) -> dict:
    """The tables of one design: pins, profile, relief, torque_angle (with the band marks as lost_motion) and
    phase_sweep; ``fast`` draws coarser curves and 8 instead of 32 crank phases."""
    torque_angle, marks = _torque_angle(study, result, 21 if fast else 81)
    return dict(pins=_pin_table(study, result), profile=_profile_table(study, 721 if fast else 2881),
                relief=_relief_table(study, 181 if fast else 721), torque_angle=torque_angle, lost_motion=marks,
                phase_sweep=_phase_sweep(study, 8 if fast else 32))
