"""The report of a study: Markdown and self-contained HTML text, and the report directory.

The text is a pure function of the result records (:class:`study.analysis.Records`): no date, run id
or machine path appears in it (those belong to ``manifest.json``), and every number has a fixed
format per quantity (um 3 decimals, arcmin 4, forces 2 (1 per pin), MPa 1), so the Markdown is
golden-tested.  Both renderers read one list of blocks built by :func:`_blocks`, so Markdown and
HTML show the same content; the tolerance-study sections come from :mod:`study.report_tolerance`
(only when the records hold a tolerance study), the identification section from
:mod:`study.report_inference` (only when they hold a fit).  :func:`write_report` writes
``reports/<study>/<run_id>/`` atomically.
"""

from __future__ import annotations

import base64
import contextlib
import contextvars
import html
import json
import math
import os
import shutil
import statistics
import tempfile
from pathlib import Path

import numpy as np

from study.analysis import ARCMIN, SEED_PUBLISHED
from study.figures import figures_for, make_figures
from study.figures_inference import inference_figures, make_inference_figures

__all__ = ["TABLES", "render_markdown", "render_html", "write_report"]

#: Records tables written to tables/<name>.csv.
TABLES = ("pins", "profile", "relief", "torque_angle", "phase_sweep", "seed_comparison", "errata", "readings")

#: Summary key suffix -> (unit, format); keys without a suffix are counts, names or flags.
_SUFFIXES = (("_arcmin", "arcmin", ".4f"), ("_um", "um", ".3f"), ("_MPa", "MPa", ".1f"), ("_N", "N", ".2f"),
             ("_mm", "mm", ".5g"), ("_rad", "rad", ".4e"), ("_deg", "deg", ".3f"))

_MEANING = dict(
    study="study name", clearance_model="clearance model of the results", hertz="Hertz half-width constant",
    approach="contact approach formula", k1_definition="K1 definition", K1="shortening coefficient a*z_p/r_p",
    rotation_rad="rotation modification Delta-delta", relief_m1_mm="relief coefficient m1 (tip term)",
    relief_m2_mm="relief coefficient m2 (root term)", pins="right-flank pins",
    pin_angles_deg="mesh angles of the right-flank pins", teeth_in_contact="pins in contact",
    first_pin="first pin in contact", last_pin="last pin in contact",
    max_contact_force_N="F_max, reference force at the arm r'_c", max_pin_force_N="largest pin force max F_i",
    max_deformation_um="delta_max = W_max + f_max", max_contact_stress_MPa="largest contact stress",
    contact_forces_N="contact force per pin", clearance_um="clearance per pin",
    free_angle_per_side_arcmin="free angle, right flank (+)", free_angle_left_arcmin="free angle, left flank (-)",
    dead_band_arcmin="dead band of the mesh", backlash_arcmin="backlash (mesh + series terms)",
    lost_motion_arcmin="lost motion at +-band", interference="disc interferes with the pins",
    converged="every solver converged")


def _num(x, spec: str = ".3f") -> str:
    """Fixed-format number; '-' for None/NaN; zero without a sign."""
    if x is None or not math.isfinite(x := float(x)):
        return "-"
    text = format(x, spec)
    return text[1:] if text[0] in "+-" and float(text) == 0.0 else text


#: Markers around an estimate in the marked rendering (:func:`marked_estimates`): text, value, standard error.
MARK_OPEN, MARK_SEP, MARK_CLOSE = "\u27e6", "\u00a6", "\u27e7"
_MARKING = contextvars.ContextVar("topomod_marked_estimates", default=False)


@contextlib.contextmanager
def marked_estimates():
    """Within this context :func:`_est` wraps every estimate as ``MARK_OPEN text MARK_SEP value MARK_SEP se
    MARK_CLOSE`` (value and se as ``repr`` floats), so that a golden test can compare the deterministic text
    exactly and each Monte Carlo or MCMC estimate within its standard error."""
    token = _MARKING.set(True)
    try:
        yield
    finally:
        _MARKING.reset(token)


def _se_decimal(se: float) -> int:
    """Power of ten of the last digit an estimate with standard error ``se`` supports: the decade of the
    error's leading digit, one decade finer when that digit is 1..3.5 (the Particle Data Group's rule of
    one or two significant digits of the error)."""
    q = math.floor(math.log10(se))
    return q - 1 if se / 10.0 ** q < 3.55 else q


def _est(value, se, spec: str = ".4g", *, integer: bool = False) -> str:
    """A Monte Carlo or MCMC estimate printed to the digits its standard error ``se`` supports.

    The notation follows ``spec`` (for 'g': scientific below 1e-3 and from 1e6), so a column keeps one:
    fixed to the error's last digit (a whole number at least to the unit), or scientific with as many
    significant digits as the error allows; ``integer`` prints a count
    whole.  Without a finite positive ``se`` the value is printed with ``spec``; '-' for None/NaN.
    """
    if value is None or not math.isfinite(value := float(value)):
        return "-"
    finite = se is not None and math.isfinite(se := float(se)) and se > 0.0
    if integer:
        text = str(int(round(value)))
    elif not finite:
        text = _num(value, spec)
    else:
        q = _se_decimal(se)
        kind = spec[-1]
        small = value != 0.0 and (abs(value) < 1e-3 or abs(value) >= 1e6)
        if (kind == "e" or (kind == "g" and small)) and abs(value) > 10.0 ** q:
            digits = max(math.floor(math.log10(abs(value))) - q + 1, 1)
            text = _num(value, f".{digits - 1}e")
        else:
            text = _num(round(value, -q) if q > 0 else value, f".{max(-q, 0)}f")
    if not _MARKING.get() or not finite:
        return text
    return f"{MARK_OPEN}{text}{MARK_SEP}{value!r}{MARK_SEP}{se!r}{MARK_CLOSE}"


def _choice(text: str, alternatives) -> str:
    """A word or sentence decided by a Monte Carlo or MCMC estimate near a threshold: ``text``, which a rerun
    on another machine may replace by one of ``alternatives`` (marked as ``MARK_OPEN text MARK_SEP "choice:"
    base64(JSON list) MARK_CLOSE`` within :func:`marked_estimates`; base64 survives the renderers' escaping)."""
    others = sorted(set(alternatives) - {text})
    if not _MARKING.get() or not others:
        return text
    code = base64.b64encode(json.dumps([text, *others]).encode("utf-8")).decode("ascii")
    return f"{MARK_OPEN}{text}{MARK_SEP}choice:{code}{MARK_CLOSE}"


# Standard errors of the estimates the report prints (n: independent or effective samples).

def _se_mean(sd, n) -> float:
    """Of a mean: sd / sqrt(n)."""
    return float(sd) / math.sqrt(n) if n and n > 0 and sd is not None else math.nan


def _se_sd(sd, n) -> float:
    """Of a standard deviation (normal approximation): sd / sqrt(2 (n - 1))."""
    return float(sd) / math.sqrt(2.0 * (n - 1)) if n and n > 1 and sd is not None else math.nan


def _se_quantile(sd, p: float, n) -> float:
    """Of the p-quantile, by the normal approximation of the density: sd sqrt(p (1 - p) / n) / phi(z_p)."""
    if not n or n <= 0 or sd is None:
        return math.nan
    z = statistics.NormalDist().inv_cdf(p)
    return float(sd) * math.sqrt(p * (1.0 - p) / n) / statistics.NormalDist().pdf(z)


def _se_proportion(p, n) -> float:
    """Of a proportion estimated from n samples: sqrt(p (1 - p) / n), with p at least 1/n so that a count
    of zero still has an error."""
    if not n or n <= 0 or p is None or not math.isfinite(p):
        return math.nan
    p = min(max(float(p), 1.0 / n), 1.0 - 1.0 / n) if n > 1 else 0.5
    return math.sqrt(p * (1.0 - p) / n)


def _value(value) -> str:
    """A study-file value as TOML writes it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    return str(value)


def _flatten(document: dict, prefix: str = ""):
    for key, value in document.items():
        if isinstance(value, dict):
            yield from _flatten(value, f"{prefix}{key}.")
        else:
            yield prefix + key, _value(value)


def _summary_row(key: str, value) -> list[str]:
    unit, spec = next(((u, s) for suffix, u, s in _SUFFIXES if key.endswith(suffix)), ("-", ".6f"))
    if isinstance(value, list):
        text = ", ".join(map(str, value)) if key == "pins" else f"{len(value)} values, see Clearance per pin"
    elif isinstance(value, float) or (isinstance(value, int) and unit != "-" and not isinstance(value, bool)):
        text = _num(value, spec)  # K1 and any other unitless float with 6 decimals
    else:
        text = "-" if value is None else _value(value)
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
    return f"{_num(series.min(), spec)} .. {_num(series.max(), spec)}"


# -- content --------------------------------------------------------------------------------

def _study_blocks(rec) -> list:
    """Title, study, inputs and the key results (every summary key)."""
    st, opts = rec.study, rec.study.options
    description, source = st.document.get("study", {}).get("description", ""), getattr(st.path, "name", "(text)")
    inputs = [[k, v] for k, v in _flatten({k: v for k, v in st.document.items() if k != "study"})]
    return [
        ("h", 1, st.title),
        ("p", f"Topomod report of the study '{st.name}'."),
        ("h", 2, "Study"),
        ("table", ["item", "value"], [
            ["name", st.name], ["title", st.title], ["description", description or "-"], ["study file", source],
            ["sha256 of the study file", st.source_sha256],
            ["overrides (--set)", "; ".join(st.overrides) if st.overrides else "none"],
            ["rotation given as", f"{st.rotation_key} = {_value(st.rotation_value)}"],
            ["option clearance_model", opts.clearance_model], ["option hertz", opts.hertz],
            ["option approach", opts.approach], ["option k1", opts.k1],
            ["option lost_motion_band", f"{_value(opts.lost_motion_band)} "
                                        f"(+-{100 * opts.lost_motion_band:g} % of the rated output torque)"]]),
        ("p", "Inputs as read from the study file, after the overrides, in the file's units:"),
        ("table", ["key", "value"], inputs),
        ("h", 2, "Key results"),
        ("p", f"Nominal design at crank phase psi = 0. The results use the '{opts.clearance_model}' clearance "
              f"model, the '{opts.hertz}' Hertz constant, the '{opts.approach}' contact approach and "
              f"K1 = {opts.k1}. Every key of summary.json:"),
        ("table", ["key", "value", "unit", "meaning"], [_summary_row(k, v) for k, v in rec.summary.items()]),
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
              f"clearance) and a free angle of {seed_rad * ARCMIN:.2f}' per side (SPEC E6, section 4). "
              f"The intended {side:g} mm needs Delta-delta = {side:g}/{rc:.2f} = {side / rc:.4e} rad "
              f"= {side / rc * ARCMIN:.4f}'."),
    ]
    rad = s["rotation_rad"] if s["rotation_rad"] is not None else math.nan
    if st.rotation_key == "rotation_side_clearance_mm":
        text = (f"This study therefore gives the side clearance, rotation_side_clearance_mm = "
                f"{_value(st.rotation_value)} mm; the model uses rotation_rad = {_num(rad, '.4e')} rad "
                f"= {_num(rad * ARCMIN, '.4f')}'.")
    else:
        text = (f"This study gives rotation_rad = {_value(st.rotation_value)} rad directly: a normal gap of up "
                f"to {_num(rad * rc, '.4f')} mm and {_num(rad * ARCMIN, '.4f')}' per side.")
    blocks.append(("p", text + f" Free angle per side: {_num(s['free_angle_per_side_arcmin'], '.4f')}'."))
    row = rec.seed_comparison[rec.seed_comparison.SPEC.str.contains("E6")]
    if len(row):
        blocks.append(_frame(row))
    return blocks


def _pin_blocks(rec) -> list:
    p, model = rec.pins, rec.study.options.clearance_model
    rows = [[str(int(r.pin)), _num(r.phi_deg, ".3f"), _num(r.relief_um, ".3f"),
             _num(r.clearance_um_exact, ".3f"), _num(r.clearance_um_consistent, ".3f"),
             _num(r.clearance_um_paper, ".3f"), _num(r.force_N, ".1f"), _num(r.stress_MPa, ".1f"),
             "yes" if r.in_contact else "no"] for r in p.itertuples()]
    return [
        ("h", 2, "Clearance per pin"),
        ("p", f"Right-flank pins at crank phase 0. Clearance: the normal gap left when the disc has turned "
              f"through the free angle (the smallest closing angle); the gaps before take-up are in "
              f"tables/pins.csv. Models: exact (point-to-curve), consistent (closed forms), paper (the seed's "
              f"factor, SPEC E8). Force and stress use the '{model}' model."),
        ("table", ["pin", "phi [deg]", "relief [um]", "exact [um]", "consistent [um]", "paper [um]",
                   "force [N]", "stress [MPa]", "contact"], rows),
    ]


def _q(x, spec: str, unit: str, where: str = "-") -> str:
    """A quantity with its unit, '(pin k)' when ``where`` names one; '-' when there is no value."""
    text = _num(x, spec)
    return "-" if text == "-" else f"{text} {unit}" + ("" if where == "-" else f" (pin {where})")


def _load_blocks(rec) -> list:
    s, st, p = rec.summary, rec.study, rec.pins
    rc, zp, tc = float(st.gear.pitch_radius), int(st.gear.pins), st.load.disc_torque
    moments = p.force_N.to_numpy(float) * p.arm_mm.to_numpy(float)
    balance = float(np.nansum(moments)) / 1e3 if np.isfinite(moments).any() else None
    count = s["teeth_in_contact"]
    contact = "-" if count is None else f"{count} (pins {_pins(count, s['first_pin'], s['last_pin'])})"
    return [
        ("h", 2, "Load distribution"),
        ("table", ["quantity", "value"], [
            ["disc torque T_c", _q(tc / 1e3, ".2f", "N*m")],
            [f"F_max, reference force at the arm r'_c = {rc:.2f} mm", _q(s["max_contact_force_N"], ".2f", "N")],
            ["largest pin force max F_i", _q(s["max_pin_force_N"], ".2f", "N", _pin_of(p, "force_N"))],
            ["teeth in contact", contact],
            ["max deformation delta_max", _q(s["max_deformation_um"], ".3f", "um")],
            ["max contact stress", _q(s["max_contact_stress_MPa"], ".1f", "MPa", _pin_of(p, "stress_MPa"))],
            ["torque balance sum F_i*l_i", _q(balance, ".2f", "N*m")],
            ["unmodified profile, 4*T_c/(z_p*r'_c) (SPEC V1)", _q(4 * tc / (zp * rc), ".2f", "N")]]),
    ]


def _backlash_blocks(rec) -> list:
    s, lm, load = rec.summary, rec.lost_motion, rec.study.load
    series = None if s["backlash_arcmin"] is None else s["backlash_arcmin"] - s["dead_band_arcmin"]
    band = f"+-{100 * lm['band']:g} %"
    return [
        ("h", 2, "Backlash and lost motion"),
        ("p", "Output angles, positive clockwise seen from +z; input locked, no friction. Lost motion "
              "LM = theta(+B) - theta(-B) with B the disc torque at the band (SPEC section 4)."),
        ("table", ["quantity", "value"], [
            ["free angle, right flank (+)", _q(s["free_angle_per_side_arcmin"], ".4f", "arcmin")],
            ["free angle, left flank (-)", _q(s["free_angle_left_arcmin"], ".4f", "arcmin")],
            ["dead band of the mesh", _q(s["dead_band_arcmin"], ".4f", "arcmin")],
            [f"series terms (crank bearings, u = {_num(load.crank_bearing_clearance * 1e3, '.3f')} um)",
             _q(series, ".4f", "arcmin")],
            ["backlash", _q(s["backlash_arcmin"], ".4f", "arcmin")],
            [f"band {band} of the rated output torque {_num(load.rated_output_torque / 1e3, '.2f')} N*m",
             f"+-{_num(lm['band_output_torque_Nm'], '.3f')} N*m output, "
             f"+-{_num(lm['band_disc_torque_Nm'], '.3f')} N*m on one disc"],
            ["angle at +band", _q(lm["angle_plus_arcmin"], "+.4f", "arcmin")],
            ["angle at -band", _q(lm["angle_minus_arcmin"], "+.4f", "arcmin")],
            [f"lost motion at {band}", _q(lm["lost_motion_arcmin"], ".4f", "arcmin")]]),
    ]


def _phase_blocks(rec) -> list:
    ph = rec.phase_sweep
    rows = [[_num(r.psi_deg, ".3f"), _num(r.max_contact_force_N, ".2f"), _num(r.max_pin_force_N, ".2f"),
             str(int(r.teeth_in_contact)), _pins(r.teeth_in_contact, r.first_pin, r.last_pin),
             _num(r.dead_band_arcmin, ".4f"),
             _num(r.max_contact_stress_MPa, ".1f"), "yes" if r.converged else "no"] for r in ph.itertuples()]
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
    ]


def _seed_blocks(rec) -> list:
    r, o = rec.readings, rec.study.options
    ok = r[r.hertz == "corrected"].max_contact_force_N
    seed_f = SEED_PUBLISHED["max_contact_force_N"]
    rows = [[x.clearance_model, x.approach, x.hertz, _num(x.max_contact_force_N, ".2f"), str(int(x.teeth_in_contact)),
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


def _blocks(rec) -> list:
    from study.report_inference import inference_blocks  # these import this module's number formats
    from study.report_tolerance import tolerance_blocks

    notes = list(rec.notes) or ["None: the nominal design does not interfere and every solver converged."]
    figures = [(name, caption) for name, (caption, _) in (figures_for(rec) | inference_figures(rec)).items()]
    return (_study_blocks(rec) + _rotation_blocks(rec) + _pin_blocks(rec)
            + _load_blocks(rec) + _backlash_blocks(rec) + _phase_blocks(rec) + _seed_blocks(rec)
            + tolerance_blocks(rec) + inference_blocks(rec)
            + [("h", 2, "Notes"), ("list", notes), ("h", 2, "Figures"), ("figures", figures),
               ("p", "Run details (date, versions, git commit, command) are in manifest.json; tables/*.csv "
                     "hold the full-precision records.")])


# -- renderers ------------------------------------------------------------------------------

def _md(text) -> str:
    """Markdown-safe text: no emphasis from '*', no raw HTML from '<', no table break from '|'."""
    text = str(text).replace("\\", "\\\\").replace("\n", " ")
    return text.replace("*", "\\*").replace("<", "\\<").replace("|", "\\|")


def render_markdown(records) -> str:
    """The report as Markdown, a pure function of the records."""
    out = []
    for kind, *args in _blocks(records):
        if kind == "h":
            out.append("#" * args[0] + " " + _md(args[1]))
        elif kind in ("p", "list"):
            out.append(_md(args[0]) if kind == "p" else "\n".join(f"- {_md(item)}" for item in args[0]))
        elif kind == "table":
            lines = ["| " + " | ".join(_md(h) for h in args[0]) + " |", "|" + "---|" * len(args[0])]
            out.append("\n".join(lines + ["| " + " | ".join(_md(c) for c in row) + " |" for row in args[1]]))
        elif kind == "figures":
            out.append("\n".join(f"- Figure {i}: [{_md(caption)}](figures/{name})"
                                 for i, (name, caption) in enumerate(args[0], 1)))
    return "\n\n".join(out) + "\n"


_CSS = ("body{font-family:sans-serif;max-width:70em;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;font-size:0.9em}th,td{border:1px solid #bbb;padding:0.2em 0.5em;"
        "text-align:left;vertical-align:top}th{background:#eee}img{max-width:100%}figcaption{color:#444}")


def render_html(records, figures: dict[str, bytes]) -> str:
    """The report as one self-contained HTML page; PNGs embedded as data: URIs, all text escaped."""
    esc = html.escape
    body = []
    for kind, *args in _blocks(records):
        if kind == "h":
            body.append(f"<h{args[0]}>{esc(args[1])}</h{args[0]}>")
        elif kind in ("p", "list"):
            body.append(f"<p>{esc(args[0])}</p>" if kind == "p" else
                        "<ul>" + "".join(f"<li>{esc(item)}</li>" for item in args[0]) + "</ul>")
        elif kind == "table":
            head = "".join(f"<th>{esc(str(h))}</th>" for h in args[0])
            rows = "".join("<tr>" + "".join(f"<td>{esc(str(c))}</td>" for c in row) + "</tr>" for row in args[1])
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        elif kind == "figures":
            for i, (name, caption) in enumerate(args[0], 1):
                label = esc(f"Figure {i}: {caption} (figures/{name})")
                if name in figures:
                    data = base64.b64encode(figures[name]).decode("ascii")
                    body.append(f'<figure><img src="data:image/png;base64,{data}" alt="{esc(caption)}">'
                                f"<figcaption>{label}</figcaption></figure>")
                else:
                    body.append(f"<p>{label}: not rendered</p>")
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{esc('Topomod report: ' + records.study.title)}</title>\n<style>{_CSS}</style>\n</head>\n"
            "<body>\n" + "\n".join(body) + "\n</body>\n</html>\n")


# -- the report directory -------------------------------------------------------------------

def _plain(value):
    """JSON-ready copy: NumPy scalars to Python, NaN/inf to None."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _refuse_nonempty(out_dir: Path) -> None:
    if out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise FileExistsError(f"report directory {out_dir} exists and is not empty; choose a new run id")


def write_report(records, out_dir: Path, manifest: dict) -> Path:
    """Write the report directory ``out_dir`` atomically and return it.

    Everything is rendered in memory, written to a hidden temporary directory beside ``out_dir``
    and renamed to ``out_dir``; on any failure the temporary directory is removed and nothing is
    left.  Raises FileExistsError when ``out_dir`` exists and is not empty.
    """
    from study.report_tolerance import tolerance_json, tolerance_tables

    out_dir = Path(out_dir)
    _refuse_nonempty(out_dir)
    figures = make_figures(records) | make_inference_figures(records)
    dump = lambda obj, **kw: (json.dumps(_plain(obj), indent=2, allow_nan=False, **kw) + "\n").encode("utf-8")
    files = {"report.md": render_markdown(records).encode("utf-8"),
             "index.html": render_html(records, figures).encode("utf-8"),
             "summary.json": dump(records.summary, sort_keys=True), "manifest.json": dump(manifest, default=str)}
    files |= {f"figures/{name}": data for name, data in figures.items()}
    tables = {name: getattr(records, name) for name in TABLES} | tolerance_tables(records)
    files |= {f"tables/{name}.csv": table.to_csv(index=False, lineterminator="\n").encode("utf-8")
              for name, table in tables.items()}
    if (tolerance := tolerance_json(records)) is not None:
        files["tolerance.json"] = dump(tolerance)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".tmp", dir=out_dir.parent))
    try:
        tmp.chmod(0o755)  # mkdtemp makes it private; a report directory is ordinary output
        for rel, data in files.items():
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            (tmp / rel).write_bytes(data)
        _refuse_nonempty(out_dir)
        os.replace(tmp, out_dir)  # atomic on one filesystem; replaces an empty directory on POSIX
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir
