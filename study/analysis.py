"""From a study to result records: the nominal evaluation, the curves and tables of the report.

Everything here is computation; nothing is written.  :func:`evaluate_study`
gives the nominal design at psi = 0 and :func:`summary` the JSON record of
``topomod evaluate --json`` (and ``summary.json``).  :func:`build_records`
adds the per-pin table for the three clearance models, the profile and relief
curves, the torque-angle curve, the crank-phase sweep and the comparison with
the seed paper.  Units: internal values are mm, rad, N, N*mm, MPa; the records
carry their units in their column names.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd

from model import mesh
from model.clearance import CLEARANCE_MODELS, clearance
from model.backlash import torque_angle
from model.evaluate import StageResult, evaluate_stage, flank_windup
from model.load import contact_approach, half_width
from model.params import Gear, Modification
from model.profile import curvature_radius, curve, modified_profile, standard_profile
from model.relief import fit_relief, relief_offset

__all__ = ["ARCMIN", "Records", "evaluate_study", "summary", "build_records", "SEED_PUBLISHED"]

#: arcminutes per radian.
ARCMIN = 180.0 * 60.0 / math.pi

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


def stage_kwargs(study) -> dict:
    """Keyword arguments of :func:`model.evaluate.evaluate_stage` for a study."""
    load = study.load
    return dict(disc_torque=load.disc_torque,
                band_torque=study.options.lost_motion_band * load.rated_output_torque * load.disc_share,
                crank_bearing_clearance=load.crank_bearing_clearance,
                crank_circle_radius=load.crank_circle_radius,
                clearance_model=study.options.clearance_model, hertz=study.options.hertz,
                approach=study.options.approach)


def evaluate_study(study, phase=0.0, **overrides) -> StageResult:
    """The study's design at crank phase ``phase`` [rad] (``()`` or ``(S,)``)."""
    kwargs = stage_kwargs(study) | overrides
    return evaluate_stage(study.gear, study.material, study.modification, phase=phase, **kwargs)


def _float(x):
    x = float(x)
    return None if not math.isfinite(x) else x


def summary(study, result: StageResult) -> dict:
    """The JSON record of one nominal evaluation (keys of ``topomod evaluate --json``)."""
    clr, load = result.clearance, result.load
    right = np.flatnonzero(clr.flank > 0)
    interference = bool(result.interference)
    shape = None if study.modification.relief is None else fit_relief(study.modification.relief)
    first, last = load.pin_range()
    nulls = lambda value: None if interference else value
    return {
        "study": study.name,
        "clearance_model": study.options.clearance_model,
        "hertz": study.options.hertz,
        "approach": study.options.approach,
        "k1_definition": study.gear.k1_definition,
        "K1": _float(study.gear.k1),
        "rotation_rad": _float(study.modification.rotation),
        "relief_m1_mm": None if shape is None else _float(shape.m1),
        "relief_m2_mm": None if shape is None else _float(shape.m2),
        "pins": [int(i) for i in right],
        "pin_angles_deg": [round(float(np.degrees(clr.phi[i])), 9) for i in right],
        "teeth_in_contact": nulls(int(load.teeth_in_contact)),
        "first_pin": nulls(int(first)),
        "last_pin": nulls(int(last)),
        "max_contact_force_N": nulls(_float(load.reference_force)),
        "max_pin_force_N": nulls(_float(load.max_pin_force)),
        "max_deformation_um": nulls(_float(load.max_deformation * 1e3)),
        "max_contact_stress_MPa": nulls(_float(load.max_stress)),
        "contact_forces_N": nulls([_float(load.forces[i]) for i in right]),
        "clearance_um": [_float(clr.clearance[i] * 1e3) for i in right],
        "free_angle_per_side_arcmin": _float(clr.free_angle[0] * ARCMIN),
        "free_angle_left_arcmin": _float(clr.free_angle[1] * ARCMIN),
        "dead_band_arcmin": _float(result.dead_band * ARCMIN),
        "backlash_arcmin": _float(result.backlash * ARCMIN),
        "lost_motion_arcmin": nulls(_float(result.lost_motion * ARCMIN)),
        "interference": interference,
        "converged": bool(result.converged),
    }


@dataclass(frozen=True)
class Records:
    """Everything a report shows, as plain tables; a report is a pure function of this."""

    study: object
    """The study (study.schema.Study)."""
    summary: dict
    """The JSON record of the nominal design (summary.json)."""
    pins: pd.DataFrame
    """Right-flank pins: angle, arm, relief, gap and clearance of the three models, force, stress."""
    profile: pd.DataFrame
    """One tooth, standard and modified profile and the normal deviation."""
    relief: pd.DataFrame
    """Relief Delta-r_rp(phi) on the right flank."""
    torque_angle: pd.DataFrame
    """Output torque against output angle, input locked, no friction."""
    phase_sweep: pd.DataFrame
    """F_max, teeth in contact, dead band against crank phase over one mesh period."""
    seed_comparison: pd.DataFrame
    """Every published number of the seed beside this model's."""
    errata: pd.DataFrame
    """The seed's errors (SPEC section 7) and their effect on this gear."""
    readings: pd.DataFrame
    """F_max and contact set under every reading of the seed's switches (SPEC V6, E12)."""
    lost_motion: dict
    """Band torque and lost motion marks for the torque-angle figure."""
    notes: list = field(default_factory=list)
    """Flags worth a sentence in the report (interference, non-convergence)."""
    tolerance: object = None
    """study.propagation.ToleranceResult of the plain Monte Carlo run, None without [tolerances]."""
    tolerance_qmc: object = None
    """The same study with scrambled Sobol points (estimate against sample count), no Sobol indices."""
    allocation: object = None
    """study.allocation.AllocationResult, None without [requirements]."""
    fit: object = None
    """inference.fit.FitOutcome of the study's [inference.data] files, None without data."""


def _pin_table(study, result: StageResult) -> pd.DataFrame:
    gear, mod = study.gear, study.modification
    clr = result.clearance
    right = np.flatnonzero(clr.flank > 0)
    shape = None if mod.relief is None else fit_relief(mod.relief)
    table = {
        "pin": right,
        "phi_deg": np.degrees(clr.phi[right]),
        "arm_mm": clr.arm[right],
        "relief_um": relief_offset(np.mod(clr.phi[right], 2 * np.pi), shape) * 1e3 if shape else 0.0 * right,
    }
    for name in CLEARANCE_MODELS:
        other = clr if name == clr.model else clearance(gear, mod, 0.0, model=name)
        table[f"gap_um_{name}"] = other.gap[right] * 1e3
        table[f"clearance_um_{name}"] = other.clearance[right] * 1e3
    table["closing_angle_arcmin"] = clr.closing_angle[right] * ARCMIN
    table["force_N"] = result.load.forces[right]
    table["stress_MPa"] = result.load.stress[right]
    table["in_contact"] = result.load.contact[right]
    return pd.DataFrame(table)


def _profile_table(study, points: int) -> pd.DataFrame:
    gear, mod = study.gear, study.modification
    t = np.linspace(-np.pi, np.pi, points)
    xs, ys = standard_profile(gear, t)
    xm, ym = modified_profile(gear, mod, t)
    _, _, dx, dy = curve(t, radius=gear.pin_circle_radius, eccentricity=gear.eccentricity, k1=gear.k1,
                         ratio=gear.ratio, offset=gear.pin_radius, derivatives=1)
    # outward normal of the standard profile: t runs clockwise about O_c, so the tangent turned
    # clockwise by 90 degrees points out of the disc
    nx, ny = dy, -dx
    norm = np.hypot(nx, ny)
    deviation = ((xm - xs) * nx + (ym - ys) * ny) / norm  # + = excess material (ISO sign)
    return pd.DataFrame({"t_rad": t, "phi_deg": np.degrees(np.mod(t, 2 * np.pi)), "x_standard_mm": xs,
                         "y_standard_mm": ys, "x_modified_mm": xm, "y_modified_mm": ym,
                         "normal_x": nx / norm, "normal_y": ny / norm, "deviation_um": deviation * 1e3})


def _relief_table(study, points: int) -> pd.DataFrame:
    phi = np.linspace(0.0, np.pi, points)
    mod = study.modification
    shape = None if mod.relief is None else fit_relief(mod.relief)
    return pd.DataFrame({"phi_deg": np.degrees(phi), "relief_um": relief_offset(phi, shape) * 1e3})


def _torque_angle(study, result: StageResult, points: int) -> tuple[pd.DataFrame, dict]:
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
    table = pd.DataFrame({"output_torque_Nm": frac * load.rated_output_torque / 1e3,
                          "disc_torque_Nm": np.sign(frac) * disc / 1e3, "angle_arcmin": angle * ARCMIN})
    band = opts.lost_motion_band * load.rated_output_torque
    marks = {"band": opts.lost_motion_band, "band_output_torque_Nm": band / 1e3,
             "band_disc_torque_Nm": band * load.disc_share / 1e3,
             "angle_plus_arcmin": _float((clr.free_angle[0] + result.windup_band[0] + result.play) * ARCMIN),
             "angle_minus_arcmin": _float(-(clr.free_angle[1] + result.windup_band[1] + result.play) * ARCMIN),
             "lost_motion_arcmin": _float(result.lost_motion * ARCMIN),
             "backlash_arcmin": _float(result.backlash * ARCMIN)}
    return table, marks


def _phase_sweep(study, points: int) -> pd.DataFrame:
    psi = mesh.phase_grid(study.gear.pins, points)
    res = evaluate_study(study, phase=psi)
    first, last = res.load.pin_range()
    return pd.DataFrame({"psi_deg": np.degrees(psi), "max_contact_force_N": res.load.reference_force,
                         "max_pin_force_N": res.load.max_pin_force, "teeth_in_contact": res.load.teeth_in_contact,
                         "first_pin": first, "last_pin": last, "dead_band_arcmin": res.dead_band * ARCMIN,
                         "max_contact_stress_MPa": res.load.max_stress, "converged": res.converged})


def _readings(study) -> pd.DataFrame:
    """F_max and the contact set under every reading of the seed's switches (SPEC V6, E12)."""
    rows = []
    for model in ("paper", "consistent", "exact"):
        for approach in ("puttock-thwaite", "johnson"):
            for hertz in ("corrected", "seed"):
                res = evaluate_study(study, clearance_model=model, approach=approach, hertz=hertz)
                first, last = res.load.pin_range()
                rows.append({"clearance_model": model, "approach": approach, "hertz": hertz,
                             "max_contact_force_N": float(res.load.reference_force),
                             "teeth_in_contact": int(res.load.teeth_in_contact),
                             "first_pin": int(first), "last_pin": int(last)})
    return pd.DataFrame(rows)


def _seed_tables(study, result: StageResult) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    gear, material = study.gear, study.material
    rc = float(gear.pitch_radius)
    readings = _readings(study)
    pick = lambda model, approach="puttock-thwaite", hertz="corrected": readings[
        (readings.clearance_model == model) & (readings.approach == approach) & (readings.hertz == hertz)].iloc[0]
    # E1: envelope of the standard profile with the seed's K1 (pins where they are)
    seed_gear = replace(gear, k1_definition="a*zc/rp")
    seed_envelope = clearance(seed_gear, Modification(), 0.0, model="exact")
    envelope_um = float(np.nanmin(seed_envelope.gap)) * 1e3
    ours_envelope_um = float(np.nanmax(np.abs(clearance(gear, Modification(), 0.0, model="exact").gap))) * 1e3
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
    summed = float(np.nansum(np.where(right, clr.closing_angle, np.nan))) * ARCMIN
    rot_seed = SEED_PUBLISHED["rotation_rad"]
    paper_r, cons_r, exact_r = pick("paper"), pick("consistent"), pick("exact")
    s = summary(study, result)
    fmt_set = lambda r: f"{r.teeth_in_contact} pins ({r.first_pin}..{r.last_pin})"
    comparison = pd.DataFrame([
        ("K1", f"{SEED_PUBLISHED['k1']:.6f} (a*zc/rp)", f"{float(gear.k1):.6f} (a*zp/rp)", "E1"),
        ("Envelope of the standard profile on the pins [um]", f"{envelope_um:+.2f} with the seed's K1",
         "< 1e-6" if ours_envelope_um < 1e-6 else f"{ours_envelope_um:.2e}", "E1, V2"),
        ("Rotation for 0.02 mm side clearance [rad]", f"{rot_seed} (\"about 0.02 mm\")",
         f"{0.02 / rc:.4e} (0.005 rad gives {rot_seed * rc:.3f} mm, {rot_seed * ARCMIN:.2f}')", "E6"),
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
        ("Contact half width at 393.27 N [um]", f"{c_seed * 1e3:.2f} (constant 4.99e-3)", f"{c_ok * 1e3:.2f}",
         "E9, V7"),
        ("Contact approach W at 393.27 N [um]", f"{w_seed * 1e3:.3f}", f"{w_ok * 1e3:.3f}", "E9, V7"),
        ("Curvature radius in W [mm]", "at the inflection point (infinite)", f"rho(phi0) = {rho0:.2f}", "E10"),
        ("Backlash (one disc, one side) [arcmin]", "sum of the meshing pairs",
         f"min over pins = {s['free_angle_per_side_arcmin']:.4f} (the sum would give {summed:.1f})", "E13"),
    ], columns=["quantity", "seed", "this model", "SPEC"])
    step1 = step2 = float("nan")
    if shape is not None:
        p1, p2 = float(shape.phi1), float(shape.phi2)
        step1 = float(relief_offset(np.array(p1 - 1e-9), shape)) * 1e3
        step2 = float(relief_offset(np.array(p2 + 1e-9), shape)) * 1e3
    pin2 = np.flatnonzero(clr.flank > 0)[1]
    paper_c = clearance(gear, study.modification, 0.0, model="paper").clearance[pin2] * 1e3
    cons_c = clearance(gear, study.modification, 0.0, model="consistent").clearance[pin2] * 1e3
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
         f"{rot_seed * rc:.3f} mm and {rot_seed * ARCMIN:.2f}' per side; 0.02 mm needs {0.02 / rc:.4e} rad"),
        ("E7", "three-term relief zero at the limits", "two terms, steps at the limits",
         f"step {step1:.3f} um at phi1 and {step2:.3f} um at phi2"),
        ("E8", "clearance factor (1 - sin/sqrt S)", "belongs to uniform equidistant modification",
         f"pin {pin2}: paper {paper_c:.3f} um, consistent {cons_c:.3f} um; F_max "
         f"{paper_r.max_contact_force_N:.1f} vs {cons_r.max_contact_force_N:.1f} N"),
        ("E9", "Hertz constant 4.99e-3", "sqrt(2/pi) = 0.798 (c = sqrt(4/pi ...))",
         f"c {c_seed * 1e3:.2f} um instead of {c_ok * 1e3:.2f} um, W {100 * (w_seed / w_ok - 1):.0f} % larger; "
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


#: Tolerance-study sizes of ``--fast`` runs (the golden report uses them).
FAST_TOLERANCE = dict(samples=4096, sobol_samples=64, allocation_samples=512)
#: emcee step cap of ``--fast`` runs (the status then says how far the chain got).
FAST_FIT_STEPS = 600


def tolerance_records(study, *, fast: bool, seed: int | None = None, executor=None):
    """(plain MC result, QMC result, allocation) of a study with tolerances; sizes from [monte_carlo]."""
    from study.allocation import allocate
    from study.propagation import run_tolerance

    mc = study.monte_carlo
    seed = mc.seed if seed is None else seed
    samples = FAST_TOLERANCE["samples"] if fast else mc.samples
    common = dict(samples=samples, phases=mc.phases, seed=seed, executor=executor,
                  stop_halfwidth=mc.stop_halfwidth)
    plain = run_tolerance(study, method="mc", sobol_samples=FAST_TOLERANCE["sobol_samples"] if fast
                          else mc.sobol_samples, **common)
    # the QMC comparison run: the largest power of two not above the MC sample count
    quasi = run_tolerance(study, method="qmc", sobol=False, **(common | {"samples": 1 << int(math.log2(samples))}))
    allocation = None
    if study.requirements:
        if fast:
            study = replace(study, allocation=replace(study.allocation, samples=FAST_TOLERANCE["allocation_samples"]))
        allocation = allocate(study, seed=seed, executor=executor)
    return plain, quasi, allocation


def build_records(study, *, fast: bool = False, seed: int | None = None, executor=None) -> Records:
    """All result records of a study.  ``fast`` uses coarser curves, fewer phases and samples (CI)."""
    result = evaluate_study(study)
    s = summary(study, result)
    pins = _pin_table(study, result)
    profile = _profile_table(study, 721 if fast else 2881)
    relief = _relief_table(study, 181 if fast else 721)
    torque_angle, marks = _torque_angle(study, result, 21 if fast else 81)
    sweep = _phase_sweep(study, 8 if fast else 32)
    comparison, errata, readings = _seed_tables(study, result)
    notes = []
    if s["interference"]:
        notes.append("The disc interferes with the pins (negative dead band): no load results.")
    if not s["converged"] or not bool(sweep.converged.all()):
        notes.append("An iterative solver did not converge for some evaluations; their values are flagged.")
    tolerance = tolerance_qmc = allocation = fit = None
    if study.tolerances is not None:
        tolerance, tolerance_qmc, allocation = tolerance_records(study, fast=fast, seed=seed, executor=executor)
    if study.inference is not None and study.inference.data:
        from inference.fit import fit_study

        fit = fit_study(study, study.inference.data, steps=FAST_FIT_STEPS if fast else None,
                        map_starts=1 if fast else None)
    return Records(study=study, summary=s, pins=pins, profile=profile, relief=relief, torque_angle=torque_angle,
                   phase_sweep=sweep, seed_comparison=comparison, errata=errata, readings=readings,
                   lost_motion=marks, notes=notes, tolerance=tolerance, tolerance_qmc=tolerance_qmc,
                   allocation=allocation, fit=fit)
