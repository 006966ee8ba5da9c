"""The report's sections on the nominal design: study and inputs, key results, the rotation's conversion,
clearance per pin, load distribution, backlash and lost motion, the crank-phase sweep and the seed paper
against this model (blocks of :func:`topomod.study.report.render.blocks`)."""

from __future__ import annotations

import math

import numpy as np

from topomod.model.units import ARCMIN_PER_RAD, NM_PER_NMM, UM_PER_MM
from topomod.model.stage import FIXED_SPLIT
from topomod.study.nominal.seed_paper import SEED_PUBLISHED
from topomod.study.report.numbers import num, toml_value

__all__ = ["nominal_blocks", "input_blocks"]

_SUFFIXES = (("_Nm_per_arcmin", "N*m/arcmin", ".1f"), ("_arcmin", "arcmin", ".4f"), ("_arcsec", "arcsec", ".4f"),
             ("_Nm", "N*m", ".3f"), ("_um", "um", ".3f"), ("_MPa", "MPa", ".1f"), ("_N", "N", ".2f"),
             ("_mm", "mm", ".5g"), ("_rad", "rad", ".4e"), ("_deg", "deg", ".3f"))

_MEANING = dict(
    study="study name", clearance_model="clearance model of the results", hertz="Hertz half-width constant",
    approach="contact approach formula", k1_definition="K1 definition", K1="shortening coefficient a*z_p/r_p",
    phase_deg="crank phase psi of the evaluation",
    rotation_rad="rotation modification Delta-delta", relief_m1_mm="relief coefficient m1 (tip term)",
    relief_m2_mm="relief coefficient m2 (root term)", pins="right-flank pins",
    pin_angles_deg="mesh angles of the right-flank pins", teeth_in_contact="pins in contact",
    first_pin="first pin in contact", last_pin="last pin in contact",
    max_contact_force_N="F_max, reference force at the arm r'_c", max_pin_force_N="largest pin force max F_i",
    max_deformation_um="delta_max = W_max + f_max", max_contact_stress_MPa="largest contact stress",
    contact_forces_N="contact force per pin", clearance_um="clearance per pin",
    free_angle_per_side_arcmin="free angle, right flank (+)", free_angle_left_arcmin="free angle, left flank (-)",
    dead_band_arcmin="dead band of the mesh", backlash_arcmin="backlash (mesh + series terms)",
    lost_motion_arcmin="lost motion at +-band",
    torsional_stiffness_Nm_per_arcmin="torsional stiffness of the mesh contact only, 50-100 % of rated torque, "
                                      "output side (smaller sense)",
    band_stiffness_Nm_per_arcmin="stiffness of the mesh contact only within the lost-motion band, output side "
                                 "(smaller sense)",
    transmission_error_arcsec="transmission error at T_c, peak-to-peak over the mesh period (worse sense)",
    kinematic_transmission_error_arcsec="transmission error at the light load, peak-to-peak (worse sense)",
    transmission_error_orders="orders per output turn of the amplitudes: 1, z_c, z_p, z_p*z_c",
    transmission_error_order_amplitudes_arcsec="their amplitudes at T_c (clockwise, counterclockwise)",
    transmission_error_period_deg="crank-phase period sampled for the transmission error",
    transmission_error_phases="crank phases sampled over that period",
    kinematic_disc_torque_Nm="disc torque of the kinematic transmission error",
    torque_split="[load] torque_split: where the one-disc figures' disc torque and share come from",
    two_disc_output_torque_Nm="output torque of the load case, T_c/disc_share, split between the two discs",
    two_disc_share="share of disc A (psi) at that torque (clockwise, counterclockwise)",
    two_disc_band_share="share of disc A at the lost-motion band (clockwise, counterclockwise)",
    two_disc_torques_Nm="torque of disc A and disc B at that torque, clockwise",
    unit_free_angle_arcmin="free angle of the two-disc unit, first disc to close (clockwise, counterclockwise)",
    unit_dead_band_arcmin="dead band of the two-disc unit",
    unit_backlash_arcmin="backlash of the two-disc unit (dead band + series terms)",
    unit_lost_motion_arcmin="lost motion of the two-disc unit at +-band of the rated output torque",
    unit_torsional_stiffness_Nm_per_arcmin="torsional stiffness of the two-disc unit, 50-100 % of rated torque "
                                           "(smaller sense)",
    unit_band_stiffness_Nm_per_arcmin="stiffness of the two-disc unit within the lost-motion band (smaller sense)",
    unit_transmission_error_arcsec="transmission error of the two-disc unit at the load case's output torque, "
                                   "peak-to-peak (worse sense)",
    unit_kinematic_transmission_error_arcsec="transmission error of the two-disc unit at the light load, "
                                             "peak-to-peak (worse sense)",
    two_disc_converged="every split and clearance solve of the two-disc unit converged",
    interference="disc interferes with the pins",
    converged="every solver converged")


#: Summary lists shown in a section of their own rather than in the key table.
_SECTION_LISTS = dict(pin_angles_deg="Clearance per pin", contact_forces_N="Clearance per pin",
                      clearance_um="Clearance per pin",
                      transmission_error_order_amplitudes_arcsec="Transmission error",
                      two_disc_share="Two discs, one reducer", two_disc_band_share="Two discs, one reducer",
                      two_disc_torques_Nm="Two discs, one reducer", unit_free_angle_arcmin="Two discs, one reducer")


def _flatten(document: dict, prefix: str = ""):
    for key, value in document.items():
        if isinstance(value, dict):
            yield from _flatten(value, f"{prefix}{key}.")
        else:
            yield prefix + key, toml_value(value)


def _summary_row(key: str, value) -> list[str]:
    unit, spec = next(((u, s) for suffix, u, s in _SUFFIXES if key.endswith(suffix)), ("-", ".6f"))
    if isinstance(value, list) and key in _SECTION_LISTS:
        text = f"{len(value)} values, see {_SECTION_LISTS[key]}"
    elif isinstance(value, list):
        text = ", ".join(map(str, value))
    elif isinstance(value, float) or (isinstance(value, int) and unit != "-" and not isinstance(value, bool)):
        text = num(value, spec)  # K1 and any other unitless float with 6 decimals
    else:
        text = "-" if value is None else toml_value(value)
    return [key, text, unit, _MEANING.get(key, "")]


def _pin_of(pins, column: str) -> str:
    values = pins[column].to_numpy(float)
    if not np.isfinite(values).any() or np.nanmax(values) <= 0:
        return "-"
    return str(int(pins.pin.iloc[int(np.nanargmax(values))]))


def _pins(count, first, last) -> str:
    """'first..last', or 'none' when no pin is in contact (count 0, first = last = -1)."""
    if count is None or not math.isfinite(count) or int(count) <= 0:
        return "none"
    return f"{int(first)}..{int(last)}"


def _frame(table) -> tuple:
    """A table block of a DataFrame of preformatted text (seed_comparison, errata)."""
    return ("table", list(table.columns), table.astype(str).to_numpy().tolist())


def _range(series, spec: str) -> str:
    return f"{num(series.min(), spec)} .. {num(series.max(), spec)}"


# -- content --------------------------------------------------------------------------------

def _study_blocks(rec) -> list:
    """Title, study, inputs and the key results (every summary key)."""
    st, opts = rec.study, rec.study.options
    description, source = st.document.get("study", {}).get("description", ""), getattr(st.path, "name", "(text)")
    return [
        ("h", 2, "Study"),
        ("table", ["item", "value"], [
            ["name", st.name], ["title", st.title], ["description", description or "-"], ["study file", source],
            ["sha256 of the study file", st.source_sha256],
            ["overrides (--set)", "; ".join(st.overrides) if st.overrides else "none"],
            ["rotation given as", f"{st.rotation_key} = {toml_value(st.rotation_value)}"],
            ["option clearance_model", opts.clearance_model], ["option hertz", opts.hertz],
            ["option approach", opts.approach], ["option k1", opts.k1],
            ["option lost_motion_band", f"{toml_value(opts.lost_motion_band)} "
                                        f"(+-{100 * opts.lost_motion_band:g} % of the rated output torque)"]]),
        ("p", "Every input as read from the study file, after the overrides, is in the appendix."),
        ("h", 2, "Key results"),
        ("p", f"Nominal design at crank phase psi = 0. The results use the '{opts.clearance_model}' clearance "
              f"model, the '{opts.hertz}' Hertz constant, the '{opts.approach}' contact approach and "
              f"K1 = {opts.k1}. Every key of summary.json:"),
        ("table", ["key", "value", "unit", "meaning"], [_summary_row(k, v) for k, v in rec.summary.items()]),
        ("figure", "profile.png"),
    ]


def input_blocks(rec) -> list:
    """The appendix: every input of the study file after the overrides, in the file's units."""
    st = rec.study
    inputs = [[k, v] for k, v in _flatten({k: v for k, v in st.document.items() if k != "study"})]
    return [
        ("h", 2, "Appendix: inputs"),
        ("p", "Inputs as read from the study file, after the overrides, in the file's units:"),
        ("table", ["key", "value"], inputs),
    ]


def _rotation_blocks(rec) -> list:
    st, s, rc = rec.study, rec.summary, float(rec.study.gear.pitch_radius)
    seed_rad, side = SEED_PUBLISHED["rotation_rad"], SEED_PUBLISHED["rotation_side_clearance_mm"]
    blocks = [
        ("h", 2, "Why the rotation is given as 0.02 mm, not 0.005 rad"),
        ("p", f"The seed sets the rotation modification Delta-delta = {seed_rad:g} rad and says it gives a side "
              f"clearance of about {side:g} mm. A rotation Delta-delta opens the normal gap of a pin by "
              f"l*Delta-delta, at most Delta-delta*r'_c at the arm r'_c = a*z_c = {rc:.2f} mm: {seed_rad:g} rad "
              f"gives a normal gap of {seed_rad * rc:.3f} mm ({seed_rad * rc / side:.1f} times the intended "
              f"clearance) and a free angle of {seed_rad * ARCMIN_PER_RAD:.2f}' per side (SPEC E6, section 4). "
              f"The intended {side:g} mm needs Delta-delta = {side:g}/{rc:.2f} = {side / rc:.4e} rad "
              f"= {side / rc * ARCMIN_PER_RAD:.4f}'."),
    ]
    rad = s["rotation_rad"] if s["rotation_rad"] is not None else math.nan
    if st.rotation_key == "rotation_side_clearance_mm":
        text = (f"This study therefore gives the side clearance, rotation_side_clearance_mm = "
                f"{toml_value(st.rotation_value)} mm; the model uses rotation_rad = {num(rad, '.4e')} rad "
                f"= {num(rad * ARCMIN_PER_RAD, '.4f')}'.")
    else:
        text = (f"This study gives rotation_rad = {toml_value(st.rotation_value)} rad directly: a normal gap of up "
                f"to {num(rad * rc, '.4f')} mm and {num(rad * ARCMIN_PER_RAD, '.4f')}' per side.")
    blocks.append(("p", text + f" Free angle per side: {num(s['free_angle_per_side_arcmin'], '.4f')}'."))
    row = rec.seed_comparison[rec.seed_comparison.SPEC.str.contains("E6")]
    if len(row):
        blocks.append(_frame(row))
    return blocks


def _pin_blocks(rec) -> list:
    p, model = rec.pins, rec.study.options.clearance_model
    rows = [[str(int(r.pin)), num(r.phi_deg, ".3f"), num(r.relief_um, ".3f"),
             num(r.clearance_um_exact, ".3f"), num(r.clearance_um_consistent, ".3f"),
             num(r.clearance_um_paper, ".3f"), num(r.force_N, ".1f"), num(r.stress_MPa, ".1f"),
             "yes" if r.in_contact else "no"] for r in p.itertuples()]
    return [
        ("h", 2, "Clearance per pin"),
        ("p", f"Right-flank pins at crank phase 0. Clearance: the normal gap left when the disc has turned "
              f"through the free angle (the smallest closing angle); the gaps before take-up are in "
              f"tables/pins.csv. Models: exact (point-to-curve), consistent (closed forms), paper (the seed's "
              f"factor, SPEC E8). Force and stress use the '{model}' model."),
        ("table", ["pin", "phi [deg]", "relief [um]", "exact [um]", "consistent [um]", "paper [um]",
                   "force [N]", "stress [MPa]", "contact"], rows),
        ("figure", "clearance.png"),
    ]


def _q(x, spec: str, unit: str, where: str = "-") -> str:
    """A quantity with its unit, '(pin k)' when ``where`` names one; '-' when there is no value."""
    text = num(x, spec)
    return "-" if text == "-" else f"{text} {unit}" + ("" if where == "-" else f" (pin {where})")


def _load_blocks(rec) -> list:
    s, st, p = rec.summary, rec.study, rec.pins
    rc, zp, tc = float(st.gear.pitch_radius), int(st.gear.pins), st.load.disc_torque
    moments = p.force_N.to_numpy(float) * p.arm_mm.to_numpy(float)
    balance = float(np.nansum(moments)) * NM_PER_NMM if np.isfinite(moments).any() else None
    count = s["teeth_in_contact"]
    contact = "-" if count is None else f"{count} (pins {_pins(count, s['first_pin'], s['last_pin'])})"
    return [
        ("h", 2, "Load distribution"),
        ("table", ["quantity", "value"], [
            ["disc torque T_c", _q(tc * NM_PER_NMM, ".2f", "N*m")],
            [f"F_max, reference force at the arm r'_c = {rc:.2f} mm", _q(s["max_contact_force_N"], ".2f", "N")],
            ["largest pin force max F_i", _q(s["max_pin_force_N"], ".2f", "N", _pin_of(p, "force_N"))],
            ["teeth in contact", contact],
            ["max deformation delta_max", _q(s["max_deformation_um"], ".3f", "um")],
            ["max contact stress", _q(s["max_contact_stress_MPa"], ".1f", "MPa", _pin_of(p, "stress_MPa"))],
            ["torque balance sum F_i*l_i", _q(balance, ".2f", "N*m")],
            ["unmodified profile, 4*T_c/(z_p*r'_c) (SPEC V1)", _q(4 * tc / (zp * rc), ".2f", "N")]]),
        ("figure", "forces.png"),
    ]


def _backlash_blocks(rec) -> list:
    s, lm, load = rec.summary, rec.lost_motion, rec.study.load
    series = None if s["backlash_arcmin"] is None else s["backlash_arcmin"] - s["dead_band_arcmin"]
    band = f"+-{100 * lm['band']:g} %"
    low, high = (100 * f for f in lm["stiffness_range"])
    return [
        ("h", 2, "Backlash and lost motion"),
        ("p", "Output angles, positive clockwise seen from +z; input locked, no friction. Lost motion "
              "LM = theta(+B) - theta(-B) with B the disc torque at the band (SPEC section 4)."),
        ("table", ["quantity", "value"], [
            ["free angle, right flank (+)", _q(s["free_angle_per_side_arcmin"], ".4f", "arcmin")],
            ["free angle, left flank (-)", _q(s["free_angle_left_arcmin"], ".4f", "arcmin")],
            ["dead band of the mesh", _q(s["dead_band_arcmin"], ".4f", "arcmin")],
            [f"series terms (crank bearings, u = {num(load.crank_bearing_clearance * UM_PER_MM, '.3f')} um)",
             _q(series, ".4f", "arcmin")],
            ["backlash", _q(s["backlash_arcmin"], ".4f", "arcmin")],
            [f"band {band} of the rated output torque {num(load.rated_output_torque * NM_PER_NMM, '.2f')} N*m",
             f"+-{num(lm['band_output_torque_Nm'], '.3f')} N*m output, "
             f"+-{num(lm['band_disc_torque_Nm'], '.3f')} N*m on one disc"],
            ["angle at +band", _q(lm["angle_plus_arcmin"], "+.4f", "arcmin")],
            ["angle at -band", _q(lm["angle_minus_arcmin"], "+.4f", "arcmin")],
            [f"lost motion at {band}", _q(lm["lost_motion_arcmin"], ".4f", "arcmin")],
            [f"torsional stiffness, {low:g}-{high:g} % of the rated output torque (clockwise, counterclockwise)",
             _senses(lm["torsional_stiffness_per_sense_Nm_per_arcmin"])],
            [f"stiffness within the lost-motion band, 0 to {band} (clockwise, counterclockwise)",
             _senses(lm["band_stiffness_per_sense_Nm_per_arcmin"])]]),
        ("p", "Stiffness: the secant slope of output torque against output angle on one branch, so the free angle "
              "and the series play drop out; the disc's wind-up is read at its share of the output torque "
              f"(disc_share {num(load.disc_share, '.3g')}). The torsional stiffness is the Nabtesco catalogue's "
              "torsional rigidity b/a. Mesh contact only (rigid disc and carrier, no pin bending, no bearings, no "
              "first stage), so far stiffer than a whole unit; with the strength share above rather than the equal "
              "split of two discs in parallel (0.5, which makes the seed's figure 7 % stiffer), the value is on the "
              "safe side for the mesh."),
        ("figure", "torque_angle.png"),
    ]


def _pair(values, spec: str, unit: str = "") -> str:
    """'a, b unit', '-' when there is no value."""
    if values is None or None in values:
        return "-"
    return ", ".join(num(v, spec) for v in values) + (f" {unit}" if unit else "")


def _two_disc_blocks(rec) -> list:
    s, meta, table, load = rec.summary, rec.two_discs, rec.two_disc_split, rec.study.load
    if meta is None:
        return []
    share = load.disc_share
    fixed = load.torque_split == FIXED_SPLIT
    one = f"one disc at share {num(share, '.4f')}"
    rows = [
        ["free angle (clockwise, counterclockwise)", _pair([s["free_angle_per_side_arcmin"],
                                                            s["free_angle_left_arcmin"]], ".4f", "arcmin"),
         _pair(s["unit_free_angle_arcmin"], ".4f", "arcmin")],
        ["dead band", _q(s["dead_band_arcmin"], ".4f", "arcmin"), _q(s["unit_dead_band_arcmin"], ".4f", "arcmin")],
        ["backlash", _q(s["backlash_arcmin"], ".4f", "arcmin"), _q(s["unit_backlash_arcmin"], ".4f", "arcmin")],
        ["lost motion", _q(s["lost_motion_arcmin"], ".4f", "arcmin"),
         _q(s["unit_lost_motion_arcmin"], ".4f", "arcmin")],
        ["torsional stiffness (clockwise, counterclockwise)",
         _senses(rec.lost_motion["torsional_stiffness_per_sense_Nm_per_arcmin"]),
         _senses(meta["stiffness_per_sense_Nm_per_arcmin"])],
        ["stiffness within the lost-motion band (clockwise, counterclockwise)",
         _senses(rec.lost_motion["band_stiffness_per_sense_Nm_per_arcmin"]),
         _senses(meta["band_stiffness_per_sense_Nm_per_arcmin"])],
        ["transmission error, loaded, peak-to-peak", _q(s["transmission_error_arcsec"], ".4f", "arcsec"),
         _q(s["unit_transmission_error_arcsec"], ".4f", "arcsec")],
        ["transmission error, kinematic, peak-to-peak", _q(s["kinematic_transmission_error_arcsec"], ".4f", "arcsec"),
         _q(s["unit_kinematic_transmission_error_arcsec"], ".4f", "arcsec")],
        [f"torque of disc A, disc B at T = {num(meta['output_torque_Nm'], '.2f')} N*m (clockwise)",
         f"{num(load.disc_torque * NM_PER_NMM, '.2f')} N*m each", _pair(s["two_disc_torques_Nm"], ".2f", "N*m")],
        ["share of disc A at T (clockwise, counterclockwise)", num(share, ".4f"), _pair(s["two_disc_share"], ".4f")],
        ["share of disc A at the band (clockwise, counterclockwise)", num(share, ".4f"),
         _pair(s["two_disc_band_share"], ".4f")]]
    split_rows = [[num(r.disc_b_profile_size_um, ".2f"), num(r.share_disc_a_cw, ".4f"), num(r.heavier_share, ".4f"),
                   num(r.heavier_band_share, ".4f"), num(r.unit_lost_motion_arcmin, ".4f"),
                   num(r.unit_torsional_stiffness_Nm_per_arcmin, ".1f"),
                   num(r.unit_band_stiffness_Nm_per_arcmin, ".1f"), "yes" if r.converged else "no"]
                  for r in table.itertuples()]
    option = ("The one-disc figures of the sections above use the fixed share ([load] torque_split = \"fixed\"): "
              f"the disc carries T_c = {num(load.disc_torque * NM_PER_NMM, '.2f')} N*m and its share "
              f"{num(share, '.4f')} of the output torque sets the band, the stiffness and the transmission error."
              if fixed else
              "The one-disc figures of the sections above use the computed split ([load] torque_split = "
              f"\"computed\"): disc A's clockwise share {num(share, '.4f')} of T, i.e. "
              f"{num(load.disc_torque * NM_PER_NMM, '.2f')} N*m on the disc.")
    return [
        ("h", 2, "Two discs, one reducer"),
        ("p", "The stage has two discs on the same pins and crankshafts, disc A at crank phase psi and disc B at "
              "psi + pi. With a rigid output both turn through one angle, so the output torque splits between them "
              "by their take-up and stiffness: at each output torque and sense the common angle at which "
              "theta_A + beta_el,A(T_A) = theta_B + beta_el,B(T_B) with T_A + T_B = T, a disc carrying nothing "
              "below its free angle (docs/model.md section 13). The unit's free angle is that of the first disc "
              "to close; its lost motion, stiffness and transmission error are those of the common angle at the "
              "whole output torque (the band and the stiffness range of the rated output torque, the light load, "
              f"and T = T_c/disc_share = {num(meta['output_torque_Nm'], '.2f')} N*m for the split and the loaded "
              "transmission error). " + option),
        ("table", ["quantity", one, "two-disc unit (computed split)"], rows),
        ("p", "The study gives one design for both discs, so they differ only by their phase (for an even z_p the "
              "same mesh: split 0.5). How far a difference between the discs moves the split: disc B ground "
              "smaller by a profile-size error (+ removes material: a looser disc), nominal otherwise, at crank "
              "phase 0; the heavier share is the larger of the two discs' shares over both senses."),
        ("table", ["disc B profile size [um]", "share of disc A at T (cw)", "heavier share at T",
                   "heavier share at the band", "unit lost motion [arcmin]", "unit stiffness [N*m/arcmin]",
                   "unit band stiffness [N*m/arcmin]", "converged"], split_rows),
        ("p", "Neglected: the compliance of the carrier, the crankshafts and their bearings (which would share the "
              "torque more evenly), pin bending, friction; both discs have the same crank-bearing play. The "
              "fixed share is a strength allowance for this unevenness; the table shows how little difference "
              "between the discs the mesh alone needs to put most of the torque on one disc."),
    ]


def _senses(values) -> str:
    """'a, b N*m/arcmin' for the two senses, '-' where the disc interferes."""
    if values is None or None in values:
        return "-"
    return ", ".join(num(v, ".1f") for v in values) + " N*m/arcmin"


def _phase_blocks(rec) -> list:
    ph = rec.phase_sweep
    rows = [[num(r.psi_deg, ".3f"), num(r.max_contact_force_N, ".2f"), num(r.max_pin_force_N, ".2f"),
             str(int(r.teeth_in_contact)), _pins(r.teeth_in_contact, r.first_pin, r.last_pin),
             num(r.dead_band_arcmin, ".4f"),
             num(r.max_contact_stress_MPa, ".1f"), "yes" if r.converged else "no"] for r in ph.itertuples()]
    period = 360.0 / int(rec.study.gear.pins)
    return [
        ("h", 2, "Crank phase sweep"),
        ("p", f"Over one mesh period (360/z_p = {period:g} deg, {len(ph)} phases): F_max "
              f"{_range(ph.max_contact_force_N, '.2f')} N, largest pin force {_range(ph.max_pin_force_N, '.2f')} N, "
              f"teeth in contact {int(ph.teeth_in_contact.min())} .. {int(ph.teeth_in_contact.max())}, max contact "
              f"stress {_range(ph.max_contact_stress_MPa, '.1f')} MPa, dead band "
              f"{_range(ph.dead_band_arcmin, '.4f')} arcmin; "
              f"{'every phase converged' if bool(ph.converged.all()) else 'NOT every phase converged'}."),
        ("table", ["psi [deg]", "F_max [N]", "max F_i [N]", "teeth", "pins", "dead band [arcmin]",
                   "max stress [MPa]", "converged"], rows),
        ("figure", "phase.png"),
    ]


def _transmission_blocks(rec) -> list:
    meta, s, gear = rec.transmission_meta, rec.summary, rec.study.gear
    nom, smp = meta["nominal"], meta["sampled"]
    orders = [1, gear.teeth, gear.pins, gear.pins * gear.teeth]
    arcsec = lambda v, spec=".2f": num(v, spec)
    rows = []
    amps = s["transmission_error_order_amplitudes_arcsec"]
    rows.append(["nominal", f"{nom['period']} ({num(nom['period_deg'], 'g')} deg)", str(nom["phases"]),
                 arcsec(s["transmission_error_arcsec"], ".4f"), arcsec(s["kinematic_transmission_error_arcsec"], ".4f")]
                + ["-" if amps is None else arcsec(a[0], ".4f") for a in amps])
    if smp:
        for j in range(smp["count"]):
            rows.append([f"sample {j + 1}", f"{smp['period']} ({num(smp['period_deg'], 'g')} deg)", str(smp["phases"]),
                         arcsec(max(smp["loaded_arcsec"][j])), arcsec(max(smp["kinematic_arcsec"][j]))]
                        + [arcsec(a, ".3f") for a in smp["order_amplitudes_arcsec"][j]])
    sampled = ("" if not smp else
               f" The {smp['count']} sampled designs draw every error of [tolerances] (stream transmission_designs of "
               f"the run's seed); their errors need one {smp['period']}, sampled at {smp['per_mesh']} phases per mesh "
               f"period ({smp['phases']} phases), with the '{smp['clearance_model']}' clearance model. The crank-"
               f"bearing clearance is a constant series term and drops out with the mean.")
    return [
        ("h", 2, "Transmission error"),
        ("p", "Output angle with the input turning quasi-statically, minus its mean over the period: at each crank "
              "phase the free angle of the loaded flank (the take-up, with the errors) plus the elastic wind-up of "
              "that flank at the torque (docs/model.md section 12). Loaded at T_c = "
              f"{num(meta['loaded_disc_torque_Nm'], 'g')} N*m on one disc, kinematic at the light load "
              f"{num(meta['kinematic_disc_torque_Nm'], '.3g')} N*m ({num(100 * rec.study.options.kinematic_load, 'g')} % "
              "of the rated output torque on one disc). Peak-to-peak: the worse of the two senses; orders per output "
              f"turn (one output turn = z_c = {gear.teeth} crank turns), amplitudes of the loaded clockwise series."
              + sampled),
        ("table", ["design", "period", "phases", "loaded p-p [arcsec]", "kinematic p-p [arcsec]"]
         + [f"order {m} [arcsec]" for m in orders], rows),
        ("p", "The nominal design has no take-up variation (its free angle is the rotation at every phase, to "
              "1e-12 rad); what is left is the ripple of the wind-up over the mesh period as pins enter and leave "
              "contact, at the mesh order z_p*z_c and its harmonics. An order that is not a multiple of the "
              "period's fundamental is exactly 0 (the series repeats with the period)."),
        ("figure", "transmission_error.png"),
        ("figure", "transmission_spectrum.png"),
    ]


def _seed_blocks(rec) -> list:
    r, o = rec.readings, rec.study.options
    ok = r[r.hertz == "corrected"].max_contact_force_N
    seed_f = SEED_PUBLISHED["max_contact_force_N"]
    rows = [[x.clearance_model, x.approach, x.hertz, num(x.max_contact_force_N, ".2f"), str(int(x.teeth_in_contact)),
             _pins(x.teeth_in_contact, x.first_pin, x.last_pin),
             "yes" if (x.clearance_model, x.approach, x.hertz) == (o.clearance_model, o.approach, o.hertz) else ""]
            for x in r.itertuples()]
    return [
        ("h", 2, "Seed paper vs this model"),
        ("p", f"The seed's F_max = {seed_f:.2f} N does not follow from its inputs: every reading of the seed's "
              f"switches (clearance model x contact approach x Hertz constant, last table) gives "
              f"{_range(r.max_contact_force_N, '.1f')} N, {_range(ok, '.1f')} N with the corrected Hertz "
              f"constant. The model is not tuned to {seed_f:.2f} N; the discrepancy is documented here "
              f"(SPEC E12, V6)."),
        ("p", "Every published number of the seed beside this model's:"),
        _frame(rec.seed_comparison),
        ("p", "The seed's errors (SPEC section 7) and their effect on this gear:"),
        _frame(rec.errata),
        ("p", "F_max and the contact set under every reading of the seed's switches (this study's K1, psi = 0):"),
        ("table", ["clearance model", "approach", "hertz", "F_max [N]", "teeth", "pins", "this study"], rows),
    ]




def nominal_blocks(rec) -> list:
    """The sections on the nominal design, in report order."""
    return (_study_blocks(rec) + _rotation_blocks(rec) + _pin_blocks(rec) + _load_blocks(rec)
            + _backlash_blocks(rec) + _two_disc_blocks(rec) + _phase_blocks(rec) + _transmission_blocks(rec)
            + _seed_blocks(rec))
