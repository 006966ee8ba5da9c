"""The seed paper against this model: its published numbers, every reading of its switches (clearance model x
contact approach x Hertz constant), and its errors E1-E15 with their effect on the study's gear (SPEC sections
6 and 7).  Computation only; the report shows the tables."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd

from topomod.model.clearance import CLEARANCE_MODELS, clearance
from topomod.model.evaluate import StageResult
from topomod.model.load import APPROACHES, HERTZ_CONSTANTS, contact_approach, half_width
from topomod.model.params import Modification
from topomod.model.profile import curvature_radius
from topomod.model.relief import fit_relief, relief_offset
from topomod.model.units import ARCMIN_PER_RAD, UM_PER_MM
from topomod.study.nominal.records import evaluate_study, summary

__all__ = ["SEED_PUBLISHED", "seed_tables"]

#: Numbers printed in the seed paper (shared/seed/000_33d4746b521b8bb1.txt).
SEED_PUBLISHED = {
    "k1": 2.2 * 39 / 114.5,
    "rotation_rad": 0.005,
    "rotation_side_clearance_mm": 0.02,
    "relief_m1_mm": 9.004e-12,
    "relief_m2_mm": 0.03998,
    "teeth_in_contact": 15,
    "first_pin": 1,
    "last_pin": 16,
    "max_contact_force_N": 393.27,
    "hertz_constant": 4.99e-3,
}



def _readings(study) -> pd.DataFrame:
    """F_max and the contact set under every reading of the seed's switches (SPEC V6, E12)."""
    rows = []
    # every entry of the model's registries; the clearance models from the seed's reading ('paper') to the exact one
    for model in reversed(list(CLEARANCE_MODELS)):
        for approach in APPROACHES:
            for hertz in HERTZ_CONSTANTS:
                res = evaluate_study(study, clearance_model=model, approach=approach, hertz=hertz)
                first, last = res.load.pin_range()
                rows.append({"clearance_model": model, "approach": approach, "hertz": hertz,
                             "max_contact_force_N": float(res.load.reference_force),
                             "teeth_in_contact": int(res.load.teeth_in_contact),
                             "first_pin": int(first), "last_pin": int(last)})
    return pd.DataFrame(rows)


def seed_tables(study, result: StageResult) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    gear, material = study.gear, study.material
    rc = float(gear.pitch_radius)
    readings = _readings(study)
    pick = lambda model, approach="puttock-thwaite", hertz="corrected": readings[
        (readings.clearance_model == model) & (readings.approach == approach) & (readings.hertz == hertz)].iloc[0]
    # E1: envelope of the standard profile with the seed's K1 (pins where they are)
    seed_gear = replace(gear, k1_definition="a*zc/rp")
    seed_envelope = clearance(seed_gear, Modification(), 0.0, model="exact")
    envelope_um = float(np.nanmin(seed_envelope.gap)) * UM_PER_MM
    ours_envelope_um = float(np.nanmax(np.abs(clearance(gear, Modification(), 0.0, model="exact").gap))) * UM_PER_MM
    shape = None if study.modification.relief is None else fit_relief(study.modification.relief)
    # E9 / V7: Hertz at the seed's force
    f_seed, rho0 = SEED_PUBLISHED["max_contact_force_N"], float(curvature_radius(gear, gear.phi0))
    r_star = 1.0 / (1.0 / float(gear.pin_radius) - 1.0 / rho0)
    c_ok = float(half_width(f_seed, gear.face_width, material, r_star, "corrected"))
    c_seed = float(half_width(f_seed, gear.face_width, material, r_star, "seed"))
    w_ok = float(contact_approach(f_seed, gear.face_width, material, gear.pin_radius, rho0))
    w_seed = float(contact_approach(f_seed, gear.face_width, material, gear.pin_radius, rho0, hertz="seed"))
    clr = result.clearance
    right = clr.flank > 0
    summed = float(np.nansum(np.where(right, clr.closing_angle, np.nan))) * ARCMIN_PER_RAD
    rot_seed = SEED_PUBLISHED["rotation_rad"]
    paper_r, cons_r, exact_r = pick("paper"), pick("consistent"), pick("exact")
    s = summary(study, result)
    fmt_set = lambda r: f"{r.teeth_in_contact} pins ({r.first_pin}..{r.last_pin})"
    comparison = pd.DataFrame([
        ("K1", f"{SEED_PUBLISHED['k1']:.6f} (a*zc/rp)", f"{float(gear.k1):.6f} (a*zp/rp)", "E1"),
        ("Envelope of the standard profile on the pins [um]", f"{envelope_um:+.2f} with the seed's K1",
         "< 1e-6" if ours_envelope_um < 1e-6 else f"{ours_envelope_um:.2e}", "E1, V2"),
        ("Rotation for 0.02 mm side clearance [rad]", f"{rot_seed} (\"about 0.02 mm\")",
         f"{0.02 / rc:.4e} (0.005 rad gives {rot_seed * rc:.3f} mm, {rot_seed * ARCMIN_PER_RAD:.2f}')", "E6"),
        ("Relief m1 [mm]", f"{SEED_PUBLISHED['relief_m1_mm']:.4g}",
         "-" if shape is None or not shape.single_form else f"{float(shape.m1):.5g}", "V8"),
        ("Relief m2 [mm]", f"{SEED_PUBLISHED['relief_m2_mm']:.5g}",
         "-" if shape is None or not shape.single_form else f"{float(shape.m2):.5g}", "V8"),
        ("Teeth in contact", "15, pins 1..16", f"paper {fmt_set(paper_r)}; consistent {fmt_set(cons_r)}; "
         f"exact {fmt_set(exact_r)}", "E11, V6"),
        ("F_max [N]", "393.27", f"paper {paper_r.max_contact_force_N:.1f}; consistent "
         f"{cons_r.max_contact_force_N:.1f}; exact {exact_r.max_contact_force_N:.1f}", "E12, V6"),
        ("F_max over every reading of the switches [N]", "393.27",
         f"{readings.max_contact_force_N[readings.hertz == 'corrected'].min():.1f} .. "
         f"{readings.max_contact_force_N[readings.hertz == 'corrected'].max():.1f} (corrected Hertz); "
         f"{readings.max_contact_force_N.min():.1f} .. {readings.max_contact_force_N.max():.1f} (all)", "E12"),
        ("Contact half width at 393.27 N [um]", f"{c_seed * UM_PER_MM:.2f} (constant 4.99e-3)",
         f"{c_ok * UM_PER_MM:.2f}", "E9, V7"),
        ("Contact approach W at 393.27 N [um]", f"{w_seed * UM_PER_MM:.3f}", f"{w_ok * UM_PER_MM:.3f}", "E9, V7"),
        ("Curvature radius in W [mm]", "at the inflection point (infinite)", f"rho(phi0) = {rho0:.2f}", "E10"),
        ("Backlash (one disc, one side) [arcmin]", "sum of the meshing pairs",
         f"min over pins = {s['free_angle_per_side_arcmin']:.4f} (the sum would give {summed:.1f})", "E13"),
    ], columns=["quantity", "seed", "this model", "SPEC"])
    step1 = step2 = float("nan")
    if shape is not None:
        p1, p2 = float(shape.phi1), float(shape.phi2)
        step1 = float(relief_offset(np.array(p1 - 1e-9), shape)) * UM_PER_MM
        step2 = float(relief_offset(np.array(p2 + 1e-9), shape)) * UM_PER_MM
    pin2 = np.flatnonzero(clr.flank > 0)[1]
    paper_c = clearance(gear, study.modification, 0.0, model="paper").clearance[pin2] * UM_PER_MM
    cons_c = clearance(gear, study.modification, 0.0, model="consistent").clearance[pin2] * UM_PER_MM
    seed_hertz = pick(study.options.clearance_model, hertz="seed")
    errata = pd.DataFrame([
        ("E1", "K1 = a*zc/rp", "K1 = a*zp/rp", f"the seed's profile cuts {-envelope_um:.2f} um into the pins"),
        ("E2", "garbled position vector", "one mesh angle phi", "none (notation)"),
        ("E3", "a and A", "one eccentricity a", "none (notation)"),
        ("E4", "i_H called the transmission ratio", "relative ratio z_p/z_c", f"i_H = {gear.ratio:.6f}"),
        ("E5", "one rotation on the whole profile", "rotation per flank",
         f"one rotation would only turn the disc rigidly (theta+ = +dd, theta- = -dd, dead band 0); "
         f"per flank it gives {s['dead_band_arcmin']:.4f}' of dead band here"
         if s["dead_band_arcmin"] is not None else "per-flank rotation"),
        ("E6", "0.005 rad gives about 0.02 mm", "0.005 rad gives dd*r'_c",
         f"{rot_seed * rc:.3f} mm and {rot_seed * ARCMIN_PER_RAD:.2f}' per side; 0.02 mm needs {0.02 / rc:.4e} rad"),
        ("E7", "three-term relief zero at the limits", "two terms, steps at the limits",
         f"step {step1:.3f} um at phi1 and {step2:.3f} um at phi2"),
        ("E8", "clearance factor (1 - sin/sqrt S)", "belongs to uniform equidistant modification",
         f"pin {pin2}: paper {paper_c:.3f} um, consistent {cons_c:.3f} um; F_max "
         f"{paper_r.max_contact_force_N:.1f} vs {cons_r.max_contact_force_N:.1f} N"),
        ("E9", "Hertz constant 4.99e-3", "sqrt(2/pi) = 0.798 (c = sqrt(4/pi ...))",
         f"c {c_seed * UM_PER_MM:.2f} um instead of {c_ok * UM_PER_MM:.2f} um, "
         f"W {100 * (w_seed / w_ok - 1):.0f} % larger; "
         f"F_max {seed_hertz.max_contact_force_N:.1f} N, {fmt_set(seed_hertz)} with the seed's constant"),
        ("E10", "rho at the inflection point", "rho(phi0)", f"rho(phi0) = {rho0:.2f} mm (inflection: infinite)"),
        ("E11", "15 teeth, 1..16", "1..16 counts 16", "16 pins, not 15"),
        ("E12", "F_max = 393.27 N", "not reproducible",
         f"every reading gives {readings.max_contact_force_N.min():.1f}..{readings.max_contact_force_N.max():.1f} N"),
        ("E13", "backlash as a sum", "a minimum over pins", f"{s['free_angle_per_side_arcmin']:.4f}' per side"),
        ("E14", "delta_i = l_i beta", "needs l_max = r'_c", f"r'_c = a*z_c = {rc:.2f} mm"),
        ("E15", "a for the relief exponent", "kappa", "none (notation)"),
    ], columns=["code", "seed says", "correction", "effect on this gear"])
    return comparison, errata, readings
