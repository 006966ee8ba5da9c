"""Figures of a study report, drawn from the result records (topomod.study.nominal.records.Records).

Each ``plot_*`` function takes the records' table(s) it needs and ``ax=None``; without an Axes it
draws on a new :class:`matplotlib.figure.Figure` (no pyplot, so nothing opens a window and no
figure is left registered) and returns the Axes.  A figure of several panels (histograms, Sobol
indices) calls a one-panel function per Axes of a grid.  :func:`make_figures` renders the figures
of :func:`figures_for` (:data:`FIGURES`, plus :data:`TOLERANCE_FIGURES` when the records hold a
tolerance study) to PNG bytes with the Agg canvas.  Units are those of the record columns:
um, deg, N, N*m, arcmin; angles and torques are positive clockwise seen from +z (SPEC section 0).
"""

from __future__ import annotations

import io
import math

import numpy as np
from matplotlib import ticker
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.text import Text

from topomod.model.stage import SENSE_NAMES
from topomod.model.units import MM_PER_UM

__all__ = ["FIGURES", "TOLERANCE_FIGURES", "DPI", "magnification", "plot_profile", "plot_clearance", "plot_phase_policy",
           "plot_forces", "plot_torque_angle", "plot_phase", "plot_transmission_error", "plot_transmission_spectrum",
           "tolerance_outputs", "output_label",
           "plot_histogram", "resolved", "plot_sobol", "plot_allocation", "plot_allocation_cost", "plot_convergence", "figures_for", "make_figures", "render_figures", "plain_text"]

#: Resolution of the PNG files [dots per inch].
DPI = 110

_MODELS = (("exact", "o", "C0"), ("consistent", "s", "C1"), ("paper", "^", "C2"))


def _axes(ax, size=(7.0, 4.2)):
    if ax is not None:
        return ax
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    return fig.add_subplot()


def _top(*values) -> float:
    """Largest finite value of the arrays (0 when there is none), without NumPy's all-NaN warning."""
    flat = np.concatenate([np.ravel(np.asarray(v, dtype=float)) for v in values])
    flat = flat[np.isfinite(flat)]
    return float(flat.max()) if flat.size else 0.0


def magnification(deviation_um, height_mm: float) -> float:
    """A round factor (1, 2 or 5 x 10^k) that draws the largest deviation at about 1/4 of ``height_mm``."""
    largest = _top(np.abs(deviation_um)) * MM_PER_UM
    if largest <= 0.0:
        return 1.0
    target = 0.25 * height_mm / largest
    decade = 10.0 ** math.floor(math.log10(target))
    return max(step * decade for step in (1.0, 2.0, 5.0) if step * decade <= target)


def plot_profile(profile, ax=None):
    """Standard and modified profile of one tooth period, deviation magnified along the normal.

    ``profile``: records.profile (x/y_standard_mm, normal_x/y, deviation_um).  The magnified curve is
    standard + M*deviation*normal, which is the modified profile for M = 1.
    """
    ax = _axes(ax, (7.5, 3.6))
    xs, ys = profile.x_standard_mm.to_numpy(), profile.y_standard_mm.to_numpy()
    dev = profile.deviation_um.to_numpy()
    m = magnification(dev, float(np.ptp(ys)))
    xm = xs + m * dev * MM_PER_UM * profile.normal_x.to_numpy()
    ym = ys + m * dev * MM_PER_UM * profile.normal_y.to_numpy()
    ax.plot(xs, ys, color="k", lw=1.2, label="standard profile")
    ax.plot(xm, ym, color="C3", lw=1.2, label=f"modified, deviation magnified x{m:g}")
    ax.fill(np.concatenate([xs, xm[::-1]]), np.concatenate([ys, ym[::-1]]), color="C3", alpha=0.15, lw=0)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm] (eccentric direction +y)")
    ax.set_title(f"One tooth period (root at x = 0); largest deviation {_top(np.abs(dev)):.2f} um")
    ax.legend(loc="lower center", fontsize="small")
    ax.grid(alpha=0.3)
    return ax


def plot_clearance(relief, pins, ax=None):
    """Relief Delta-r_rp(phi) and the clearance per right-flank pin of the three clearance models.

    ``relief``: records.relief (phi_deg, relief_um); ``pins``: records.pins (clearance_um_<model>).
    """
    ax = _axes(ax)
    ends = relief.relief_um.iloc[[0, -1]].to_numpy()
    ax.plot(relief.phi_deg, relief.relief_um, color="0.4", lw=1.5,
            label=f"relief Delta-r_rp(phi) ({ends[0]:.1f} um at 0 deg, {ends[-1]:.1f} um at 180 deg)")
    for model, marker, color in _MODELS:
        ax.plot(pins.phi_deg, pins[f"clearance_um_{model}"], ls="none", marker=marker, ms=6,
                mfc="none" if model != "exact" else color, color=color, label=f"clearance per pin, {model}")
    ax.axhline(0.0, color="k", lw=0.6)
    top = _top(pins[[f"clearance_um_{m}" for m, _, _ in _MODELS]])
    if top > 0:  # the pins' detail, not the relief's peaks at root and tip
        ax.set_ylim(-0.08 * top, 1.3 * top)
    ax.set_xlim(0.0, 180.0)
    ax.set_xticks(np.arange(0.0, 181.0, 30.0))
    ax.set_xlabel("mesh angle phi [deg] (0 = root, 180 = tip)")
    ax.set_ylabel("relief, clearance [um]")
    ax.set_title("Relief and clearance after take-up, right flank")
    ax.legend(fontsize="small")
    ax.grid(alpha=0.3)
    return ax


def plot_forces(pins, max_contact_force_N, ax=None):
    """Contact force per right-flank pin (bars) with the reference force F_max (line).

    ``pins``: records.pins (pin, force_N, in_contact); ``max_contact_force_N``: summary F_max [N].
    """
    ax = _axes(ax)
    contact = pins.in_contact.to_numpy(bool)
    ax.bar(pins.pin[contact], pins.force_N[contact], color="C0", width=0.7, label="contact force F_i")
    if max_contact_force_N is not None:
        ax.axhline(max_contact_force_N, color="C3", ls="--", lw=1.2,
                   label=f"F_max = {max_contact_force_N:.2f} N (reference force at r'_c)")
    off = pins.pin[~contact]
    top = _top(pins.force_N, [max_contact_force_N if max_contact_force_N is not None else np.nan])
    if top > 0:
        ax.set_ylim(0.0, 1.3 * top)
    ax.plot(off, np.zeros(len(off)), ls="none", marker="x", color="0.5", label="not in contact")
    ax.set_xticks(pins.pin)
    ax.set_xlabel("pin i (right flank)")
    ax.set_ylabel("contact force [N]")
    ax.set_title("Load distribution at crank phase 0")
    ax.legend(fontsize="small", loc="upper right")
    ax.grid(alpha=0.3, axis="y")
    return ax


def plot_torque_angle(torque_angle, lost_motion, summary, ax=None):
    """Output torque against output angle, with the lost motion at +-band and the dead band marked.

    ``torque_angle``: records.torque_angle; ``lost_motion``: records.lost_motion; ``summary``:
    records.summary (free angles, dead band, backlash).  Frictionless: loading = unloading.
    """
    ax = _axes(ax)
    t, a = torque_angle.output_torque_Nm.to_numpy(), torque_angle.angle_arcmin.to_numpy()
    neg, pos = t < 0, t > 0
    ax.set_xlabel("output angle [arcmin] (clockwise +)")
    ax.set_ylabel("output torque [N*m] (clockwise +)")
    ax.set_title("Torque-angle curve, input locked, no friction (clockwise +)")
    if not np.isfinite(a).any():
        ax.text(0.5, 0.5, "no torque-angle curve:\nthe disc interferes with the pins", ha="center",
                va="center", transform=ax.transAxes)
        return ax
    backlash = summary["backlash_arcmin"]
    series = 0.5 * (backlash - summary["dead_band_arcmin"])
    plus, minus = summary["free_angle_per_side_arcmin"] + series, -(summary["free_angle_left_arcmin"] + series)
    angle = np.concatenate([a[neg], [minus, plus], a[pos]])
    torque = np.concatenate([t[neg], [0.0, 0.0], t[pos]])
    ax.plot(angle, torque, color="k", lw=1.4, marker=".", ms=4, label="torque-angle curve")
    band = lost_motion["band_output_torque_Nm"]
    ap, am = lost_motion["angle_plus_arcmin"], lost_motion["angle_minus_arcmin"]
    for level in (band, -band):
        ax.axhline(level, color="C0", ls=":", lw=1.0)
    if ap is not None and am is not None:
        ax.plot([am, ap], [-band, band], ls="none", marker="o", color="C0",
                label=f"±{100 * lost_motion['band']:g} % of rated torque = ±{band:.2f} N*m")
    top = _top(np.abs(t)) or 1.0
    ax.annotate("", xy=(plus, 0.18 * top), xytext=(minus, 0.18 * top),
                arrowprops=dict(arrowstyle="<->", color="C3"))
    ax.text(0.0, 0.2 * top, f"backlash {backlash:.4f}'\n(dead band {summary['dead_band_arcmin']:.4f}')",
            ha="center", va="bottom", color="C3", fontsize="small")
    if lost_motion["lost_motion_arcmin"] is not None:
        ax.annotate("", xy=(ap, -0.45 * top), xytext=(am, -0.45 * top),
                    arrowprops=dict(arrowstyle="<->", color="C0"))
        ax.text(0.0, -0.43 * top, f"lost motion {lost_motion['lost_motion_arcmin']:.4f}'",
                ha="center", va="bottom", color="C0", fontsize="small")
    stiffness = lost_motion.get("torsional_stiffness_per_sense_Nm_per_arcmin")
    if stiffness is not None and None not in stiffness and pos.any():
        # the secant of the clockwise branch between the two torques that define it, through the curve at the
        # rated torque: the slope is the torsional stiffness
        lo, hi = (f * t[pos].max() for f in lost_motion["stiffness_range"])
        end = a[pos][np.argmax(t[pos])]
        ax.plot([end - (hi - lo) / stiffness[0], end], [lo, hi], color="C2", lw=2.4, alpha=0.7,
                label=f"stiffness {100 * lost_motion['stiffness_range'][0]:g}-"
                      f"{100 * lost_motion['stiffness_range'][1]:g} %, clockwise: {stiffness[0]:.1f} N*m/arcmin")
    ax.axhline(0.0, color="0.5", lw=0.6)
    ax.axvline(0.0, color="0.5", lw=0.6)
    ax.legend(fontsize="small", loc="upper left")
    ax.grid(alpha=0.3)
    return ax


def plot_phase(phase_sweep, ax=None):
    """F_max (left axis) and teeth in contact (right axis) against the crank phase psi.

    ``phase_sweep``: records.phase_sweep.  Returns the left Axes; the right one is its twin.
    """
    ax = _axes(ax)
    psi = phase_sweep.psi_deg
    ax.plot(psi, phase_sweep.max_contact_force_N, color="C0", marker="o", label="F_max")
    ax.set_xlabel("crank phase psi [deg] (clockwise +)")
    ax.set_ylabel("F_max [N]", color="C0")
    ax.tick_params(axis="y", colors="C0")
    right = ax.twinx()
    right.plot(psi, phase_sweep.teeth_in_contact, ls=":", marker="s", color="C1", label="teeth in contact")
    lo, hi = int(phase_sweep.teeth_in_contact.min()), int(phase_sweep.teeth_in_contact.max())
    right.set_ylim(lo - 1.5, hi + 1.5)
    right.set_yticks(range(lo - 1, hi + 2))
    right.set_ylabel("teeth in contact [-]", color="C1")
    right.tick_params(axis="y", colors="C1")
    if len(psi) > 1:  # an even grid over one mesh period 360/z_p
        period = float(psi.iloc[1] - psi.iloc[0]) * len(psi)
        ax.set_xlim(0.0, period)
        ax.set_title(f"Over one mesh period ({period:g} deg, {len(psi)} phases)")
    else:
        ax.set_title("Crank phase sweep")
    lines = ax.get_lines()[:1] + right.get_lines()[:1]
    ax.legend(lines, [line.get_label() for line in lines], fontsize="small", loc="lower right")
    ax.grid(alpha=0.3)
    return ax


# -- transmission error (records.transmission, records.transmission_spectrum) ------------------------------------
def _designs(table):
    return list(dict.fromkeys(table.design))


def plot_transmission_error(series, meta, *, column="loaded_cw_arcsec", span=None, ax=None):
    """Transmission error [arcsec] against the output angle [deg] (crank phase / z_c) of every design in
    ``series`` (records.transmission) over ``span`` = (start, end) of output angle [deg] (None: the longest period
    in the records).  The nominal design's mesh period is repeated over the span.  Returns the Axes."""
    ax = _axes(ax)
    teeth = int(series.psi_deg.iloc[-1] / series.output_angle_deg.iloc[-1] + 0.5)
    longest = max(m["period_deg"] for m in (meta["nominal"], meta["sampled"]) if m) / teeth
    lo, hi = span if span is not None else (0.0, longest)
    for k, design in enumerate(_designs(series)):
        rows = series[series.design == design]
        x, y = rows.output_angle_deg.to_numpy(), rows[column].to_numpy()
        period = (meta["nominal"] if design == "nominal" else meta["sampled"])["period_deg"] / teeth
        repeats = np.arange(math.floor(lo / period), math.ceil(hi / period) + 1)
        xs = (x[None, :] + period * repeats[:, None]).ravel()
        ys = np.tile(y, repeats.size)
        keep = (xs >= lo) & (xs <= hi)
        style = dict(color="k", lw=1.6, zorder=3) if design == "nominal" else dict(color=f"C{k}", lw=0.7, alpha=0.9)
        ax.plot(xs[keep], ys[keep], label=design, **style)
    ax.set_xlim(lo, hi)
    ax.set_xlabel("output angle [deg] (crank phase psi / z_c, clockwise +)")
    ax.set_ylabel("transmission error [arcsec]")
    ax.grid(alpha=0.3)
    return ax


def plot_transmission_spectrum(spectrum, meta, *, column="loaded_cw_arcsec", ax=None):
    """Amplitude [arcsec] of every order per output turn of each design (records.transmission_spectrum), log axes,
    the main orders (1, z_c, z_p, z_p*z_c) marked.  Returns the Axes."""
    ax = _axes(ax)
    for k, design in enumerate(_designs(spectrum)):
        rows = spectrum[spectrum.design == design]
        amp = rows[column].to_numpy()
        shown = amp > 1e-6  # below 1e-6 arcsec: round-off of the FFT of a repeating series
        style = dict(color="k", marker="o", ms=5, zorder=3) if design == "nominal" else \
            dict(color=f"C{k}", marker=".", ms=2.5, alpha=0.8)
        ax.plot(rows.order.to_numpy()[shown], amp[shown], ls="none", label=design, **style)
    orders = (meta["sampled"] or {}).get("orders") or []
    for j, m in enumerate(orders):
        ax.axvline(m, color="0.6", ls=":", lw=0.8)
        ax.annotate(f"{m}", (m, 1.0), xycoords=("data", "axes fraction"), xytext=(-3 if j == 1 else 3, -12),
                    ha="right" if j == 1 else "left", textcoords="offset points", fontsize="small", color="0.3")
    ax.set_xscale("log")
    ax.set_yscale("log")
    plain = ticker.FuncFormatter(lambda v, _: f"{v:g}")  # plain_text draws no mathtext: 10^k as numbers
    ax.xaxis.set_major_formatter(plain)
    ax.yaxis.set_major_formatter(plain)
    ax.xaxis.set_minor_formatter(ticker.NullFormatter())
    ax.yaxis.set_minor_formatter(ticker.NullFormatter())
    ax.set_xlabel("order [cycles per output turn]")
    ax.set_ylabel("amplitude [arcsec]")
    ax.grid(alpha=0.3, which="both")
    return ax


def _transmission_panels(records):
    series, meta = records.transmission, records.transmission_meta
    fig = Figure(figsize=(7.6, 6.4), layout="constrained")
    FigureCanvasAgg(fig)
    top, bottom = fig.subplots(2, 1)
    plot_transmission_error(series, meta, ax=top)
    teeth = records.study.gear.teeth
    plot_transmission_error(series, meta, span=(0.0, 360.0 / teeth), ax=bottom)
    for design in _designs(series)[:2]:  # the kinematic series of the nominal design and the first sample, dashed
        rows = series[series.design == design]
        keep = rows.output_angle_deg <= 360.0 / teeth
        bottom.plot(rows.output_angle_deg[keep], rows.kinematic_cw_arcsec[keep], ls="--", lw=0.9,
                    color="k" if design == "nominal" else "C1", label=f"{design}, kinematic")
    top.set_title(f"Loaded (T_c = {meta['loaded_disc_torque_Nm']:g} N*m on one disc), clockwise, "
                  + ("over one output turn" if meta["sampled"] and meta["sampled"]["period"] == "output turn"
                     else "over the longest period"))
    bottom.set_title(f"First crank turn; dashed: kinematic ({meta['kinematic_disc_torque_Nm']:.3g} N*m)")
    bottom.set_xlabel("output angle [deg] over the first crank turn (crank phase 0 .. 360 deg)")
    bottom.legend(fontsize="small", ncols=3, loc="lower right")
    return top


def _transmission_spectrum(records):
    ax = plot_transmission_spectrum(records.transmission_spectrum, records.transmission_meta)
    ax.legend(fontsize="small", loc="lower left")
    ax.set_title("Loaded transmission error (clockwise): amplitude per order")
    return ax


# -- the tolerance study (records.tolerance, records.tolerance_qmc) -----------------------------

#: Outputs shown with or without a requirement (histograms; Sobol and contributions without requirements).
ALWAYS_SHOWN = ("dead_band_arcmin", "teeth_in_contact", "max_contact_force_N")

#: Short names of the Monte Carlo outputs (JSON keys of ``topomod evaluate --json``).
_LABELS = {"dead_band_arcmin": "dead band", "backlash_arcmin": "backlash", "lost_motion_arcmin": "lost motion",
           "free_angle_per_side_arcmin": "free angle, right flank", "free_angle_left_arcmin": "free angle, left flank",
           "teeth_in_contact": "teeth in contact", "max_contact_force_N": "F_max (reference force at r'_c)",
           "max_pin_force_N": "largest pin force max F_i", "max_contact_stress_MPa": "max contact stress",
           "torsional_stiffness_Nm_per_arcmin": "torsional stiffness (50-100 % rated)",
           "transmission_error_arcsec": "transmission error at T_c (peak-to-peak over the K phases)"}
_UNITS = (("_Nm_per_arcmin", "N*m/arcmin"), ("_arcmin", "arcmin"), ("_arcsec", "arcsec"), ("_MPa", "MPa"),
          ("_um", "um"), ("_N", "N"))

#: Width-index axis of the Sobol panels; estimates outside are drawn as arrows at its edge.
SOBOL_RANGE = (-0.25, 1.25)


def output_label(name: str) -> tuple[str, str]:
    """(words, unit) of a Monte Carlo output name, e.g. ('backlash', 'arcmin'); unit '-' when unitless.  The value
    of one torque sense (``max_contact_force_clockwise_N``) is named after its output with the sense appended."""
    unit = next((u for suffix, u in _UNITS if name.endswith(suffix)), "-")
    sense = next((s for s in SENSE_NAMES if f"_{s}" in name), None)
    base = name if sense is None else name.replace(f"_{sense}", "", 1)
    words = _LABELS.get(base, base.replace("_", " "))
    return (words if sense is None else f"{words}, {sense}"), unit


def tolerance_outputs(records, *, required_only: bool = False) -> tuple[str, ...]:
    """Outputs of the tolerance study to show, in the study's output order.

    The outputs with a requirement and :data:`ALWAYS_SHOWN`; with ``required_only`` the outputs
    with a requirement only, or :data:`ALWAYS_SHOWN` when the study has none.
    """
    names = list(records.tolerance.summary["outputs"])
    required = {r.key for r in records.study.requirements}
    shown = required if required_only and required else required | set(ALWAYS_SHOWN)
    return tuple(n for n in names if n in shown)


def _integer_valued(counts, edges) -> bool:
    """True when every occupied bin (narrower than 1/2) holds an integer: an integer output."""
    lo, hi = edges[:-1][counts > 0], edges[1:][counts > 0]
    return bool(lo.size) and float(np.max(hi - lo)) < 0.5 and bool(np.all(np.floor(hi) >= lo))


def plot_histogram(name, histogram, stats, requirement=None, probability=None, nominal=None, ax=None):
    """Histogram of one Monte Carlo output with its requirement limit and the nominal value.

    ``histogram``: (counts, edges) of records.tolerance.histograms; ``stats``: its entry of
    summary['outputs'] (n, mean, sd); ``requirement``: topomod.study.studyfile.tolerances.Requirement or None;
    ``probability``: P(violation) of the requirement [-]; ``nominal``: the nominal value or None.
    An integer output (teeth in contact) is drawn as one bar per value.
    """
    ax = _axes(ax, (4.0, 3.0))
    words, unit = output_label(name)
    counts, edges = (np.asarray(a) for a in histogram)
    integer = _integer_valued(counts, edges)
    if integer:
        values = np.rint(0.5 * (edges[:-1] + edges[1:]))[counts > 0]
        ints, inverse = np.unique(values, return_inverse=True)
        ax.bar(ints, np.bincount(inverse, weights=counts[counts > 0]), width=0.8, color="C0", alpha=0.7,
               label="Monte Carlo sample")
        ax.set_xticks(np.arange(ints.min() - 1, max(ints.max(), nominal or 0) + 2, 1 if np.ptp(ints) < 12 else 2))
    else:
        ax.stairs(counts, edges, fill=True, color="C0", alpha=0.6, label="Monte Carlo sample")
    if requirement is not None:
        sign = "<=" if requirement.sense == "max" else ">="
        text = "" if probability is None else f", P(violation) = {100 * probability:.2f} %"
        # an integer output violates between the bars: 'min = 5' at 4 or fewer
        at = requirement.limit + (0.0 if not integer else -0.5 if requirement.sense == "min" else 0.5)
        ax.axvline(at, color="C3", ls="--", lw=1.4, label=f"requirement {sign} {requirement.limit:g}{text}")
    if nominal is not None and math.isfinite(nominal):
        ax.axvline(nominal, color="0.3", ls=":", lw=1.2, label=f"nominal design, psi = 0: {nominal:.4g}")
    top = _top(counts)
    ax.set_ylim(0.0, 1.7 * top if top > 0 else 1.0)  # room for the legend
    ax.set_title(words, fontsize="medium")
    ax.set_xlabel(f"{words} [{unit}], worst over the phases" if unit != "-" else f"{words}, worst over the phases",
                  fontsize="small")
    ax.set_ylabel("samples")
    spec = {"arcmin": ".3f", "um": ".3f", "N": ".1f", "MPa": ".1f"}.get(unit, ".2f")
    ax.legend(fontsize="x-small", loc="upper left", title_fontsize="x-small",
              title=f"n = {stats['n']}, mean {stats['mean']:{spec}}, sd {stats['sd']:{spec}}")
    ax.grid(alpha=0.3)
    return ax


def resolved(low, high) -> np.ndarray:
    """True where an index's interval lies above 0 (low > 0): the estimate is told apart from noise.  A Sobol index
    is a share of the variance, >= 0: an interval wholly below 0 is the estimator's error (the pick-freeze first
    order is not bounded below at a few hundred rows), not a resolved negative index, so it is not drawn."""
    low, high = np.asarray(low, float), np.asarray(high, float)
    return low > 0.0


def plot_sobol(sobol, output, ax=None):
    """Total-order Sobol indices of one output with their bootstrap intervals, one row per tolerance group;
    the first-order index only where it is resolved (its interval lies above 0, :func:`resolved`).

    ``sobol``: records.tolerance.sobol (output, group, first_/total_order with _low/_high).  Total order: a bar
    with its interval as an error bar; a resolved first order: a dark diamond with its interval, below it.
    The axis is :data:`SOBOL_RANGE`; an estimate outside it is drawn as an arrow at the edge.
    """
    ax = _axes(ax, (5.0, 3.6))
    rows = sobol[sobol.output == output].reset_index(drop=True)
    y = np.arange(len(rows))[::-1]
    lo, hi = SOBOL_RANGE
    total = rows.total_order.to_numpy(float)
    t_lo, t_hi = rows.total_low.to_numpy(float), rows.total_high.to_numpy(float)
    ax.barh(y, np.clip(total, lo, hi), height=0.6, color="C0", alpha=0.55, label="total order")
    ax.hlines(y, np.clip(t_lo, lo, hi), np.clip(t_hi, lo, hi), color="C0", lw=2.0,
              label="total order, 95 % bootstrap interval")
    first = rows.first_order.to_numpy(float)
    f_lo, f_hi = rows.first_low.to_numpy(float), rows.first_high.to_numpy(float)
    shown = resolved(f_lo, f_hi)
    if shown.any():
        yf = y[shown] - 0.22
        ax.hlines(yf, np.clip(f_lo[shown], lo, hi), np.clip(f_hi[shown], lo, hi), color="C1", lw=1.4)
        ax.plot(np.clip(first[shown], lo, hi), yf, ls="none", marker="D", ms=5, color="C1",
                label="first order (only where its interval lies above 0)")
    for est, dy, mask in ((total, 0.0, np.ones(len(rows), bool)), (first, -0.22, shown)):
        for side, marker in ((mask & (est < lo), "<"), (mask & (est > hi), ">")):
            if side.any():
                ax.plot(np.where(est[side] < lo, lo, hi), y[side] + dy, ls="none", marker=marker, ms=7,
                        color="k", clip_on=False, zorder=5)
    ax.set_yticks(y, rows.group)
    ax.set_xlim(lo, hi)
    ax.axvline(0.0, color="0.3", lw=0.8)
    ax.axvline(1.0, color="0.3", lw=0.8, ls=":")
    words, unit = output_label(output)
    hidden = int((~shown).sum())
    ax.set_title(f"{words} ({output})" + (f"\n{hidden} of {len(rows)} first-order indices not resolved"
                                          if hidden else ""), fontsize="medium")
    ax.set_xlabel("Sobol index [-] (share of the output variance)", fontsize="small")
    ax.grid(alpha=0.3, axis="x")
    return ax


def plot_convergence(history, history_qmc=None, ax=None):
    """P(any violation) [%] and its interval against the sample count, plain and quasi Monte Carlo.

    ``history`` / ``history_qmc``: records.tolerance.history / records.tolerance_qmc.history
    (samples, p, low, high after each chunk).  Log x axis; the two methods' markers are dodged
    by +-3 % in x so that intervals at the same sample count stay apart.
    """
    ax = _axes(ax)
    runs = [("plain Monte Carlo", history, "C0", "o", 0.97), ("quasi Monte Carlo (scrambled Sobol)", history_qmc,
                                                              "C1", "s", 1.03)]
    counts = []
    for label, h, color, marker, dodge in runs:
        if h is None or not len(h):
            continue
        n, p = h.samples.to_numpy(float), 100 * h.p.to_numpy(float)
        low, high = 100 * h.low.to_numpy(float), 100 * h.high.to_numpy(float)
        counts.extend(n)
        if len(n) > 1:
            ax.fill_between(n, low, high, color=color, alpha=0.15, lw=0)
        ax.errorbar(n * dodge, p, yerr=[np.maximum(p - low, 0), np.maximum(high - p, 0)], color=color,
                    marker=marker, capsize=4, lw=1.2, label=f"{label}, last {p[-1]:.2f} % "
                                                                 f"[{low[-1]:.2f}, {high[-1]:.2f}] at {n[-1]:g}")
    ax.set_xscale("log", base=2)
    if counts:
        ax.set_xlim(min(counts) / 2, max(counts) * 2)
    ax.xaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    ax.set_xlabel("samples (log scale; markers dodged +-3 %)")
    ax.set_ylabel("P(any violation) [%]")
    ax.set_title("Estimate of P(any violation) with its 95 % interval after each chunk")
    ax.legend(fontsize="small", loc="upper center", bbox_to_anchor=(0.5, -0.16), ncols=1)
    ax.grid(alpha=0.3, which="both")
    return ax


def plot_phase_policy(table, study_phases: int, ax=None):
    """Violation probabilities [%] against the number of crank phases K, with their 95 % intervals (normal
    approximation, one sample set at every K), and the study's K marked.

    ``table``: records.phase_policy (topomod.study.tolerance.phases.phase_policy: phases, quantity, kind,
    estimate, se).  Log-2 x axis.
    """
    ax = _axes(ax)
    probabilities = table[table.kind == "probability"]
    for i, (name, rows) in enumerate(probabilities.groupby("quantity", sort=False)):
        k, p, se = (rows[c].to_numpy(float) for c in ("phases", "estimate", "se"))
        ax.errorbar(k * (1 + 0.02 * (i - 2)), 100 * p, yerr=196 * se, marker="o", capsize=3, lw=1.2,
                    label=f"{name}: {100 * p[-1]:.2f} % at K = {k[-1]:g}")
    ax.axvline(study_phases, color="0.4", ls="--", lw=1, label=f"the study's K = {study_phases}")
    ax.set_xscale("log", base=2)
    ax.xaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    ax.set_xlabel("crank phases K per sample (log scale; markers dodged)")
    ax.set_ylabel("violation probability [%]")
    ax.set_title(f"Worst case over K crank phases ({int(probabilities.samples.max())} samples at every K)")
    ax.legend(fontsize="small", loc="upper center", bbox_to_anchor=(0.5, -0.16), ncols=1)
    ax.grid(alpha=0.3, which="both")
    return ax


def plot_allocation(allocation, lower=None, upper=None, ax=None):
    """Stated and allocated width of every tolerance, as factors of the stated width, with both widths in their
    unit written beside the bars.

    ``allocation``: the allocation record (``AllocationResult.to_dict()``: tolerances with name, unit, stated,
    scale, allocated); ``lower``, ``upper``: the bounds of the factor s_k (dotted lines), or None.
    """
    ax = _axes(ax, (6.5, 3.8))
    rows = allocation["tolerances"]
    y = np.arange(len(rows))[::-1]
    scale = np.array([t["scale"] for t in rows], float)
    ax.barh(y + 0.18, np.ones(len(rows)), height=0.34, color="0.7", label="stated width (factor 1)")
    ax.barh(y - 0.18, scale, height=0.34, color="C2", label="allocated width (factor s_k)")
    top = max(_top(scale), 1.0, upper or 0.0)
    for yi, t, k in zip(y, rows, scale):
        ax.text(max(k, 1.0) + 0.02 * top, yi, f"{t['stated']:.3g} -> {t['allocated']:.3g} {t['unit']}",
                va="center", fontsize="x-small")
    for bound, words in ((lower, "lower"), (upper, "upper")):
        if bound is not None:
            ax.axvline(bound, color="0.4", ls=":", lw=1.0)
    ax.set_yticks(y, [t["name"] for t in rows])
    ax.set_xlim(0.0, 1.45 * top)  # room for the widths written beside the bars
    ax.set_xlabel("width / stated width [-]" + ("" if lower is None or upper is None else
                                                 f" (bounds {lower:g} .. {upper:g} dotted)"), fontsize="small")
    ax.set_title("Tolerance widths, stated and allocated", fontsize="medium")
    ax.legend(fontsize="x-small", loc="lower right")
    ax.grid(alpha=0.3, axis="x")
    return ax


def plot_allocation_cost(allocation, ax=None):
    """Cost sum c_k / s_k^p at the stated and at the allocated widths (bars, values written on them)."""
    ax = _axes(ax, (3.0, 3.8))
    values = [allocation["cost_before"], allocation["cost_after"]]
    bars = ax.bar([0, 1], values, color=["0.7", "C2"], width=0.6)
    for bar, v in zip(bars, values):
        ax.text(bar.get_x() + bar.get_width() / 2, v, f"{v:.3f}", ha="center", va="bottom", fontsize="small")
    ax.set_xticks([0, 1], ["stated", "allocated"])
    ax.set_ylim(0.0, 1.25 * (_top(values) or 1.0))
    ax.set_ylabel("cost sum c_k / s_k^p [-]")
    change = (values[1] / values[0] - 1.0) * 100 if values[0] else float("nan")
    ax.set_title(f"Cost ({change:+.1f} %)", fontsize="medium")
    ax.grid(alpha=0.3, axis="y")
    return ax


def _grid(count: int, cols: int, size=(4.0, 3.0), **kwargs):
    """A new Figure with ``count`` panels on ``cols`` columns; the unused ones are removed."""
    rows = max(1, math.ceil(count / cols))
    cols = min(cols, max(count, 1))
    fig = Figure(figsize=(size[0] * cols, size[1] * rows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False, **kwargs)).ravel()
    for ax in axes[count:]:
        ax.remove()
    return fig, list(axes[:count])


def _tolerance_histograms(records):
    tol, reqs = records.tolerance, {r.key: r for r in records.study.requirements}
    outputs = tolerance_outputs(records)
    fig, axes = _grid(len(outputs), 3)
    for name, ax in zip(outputs, axes):
        prob = tol.summary["requirements"][reqs[name].output]["p"] if name in reqs else None
        plot_histogram(name, tol.histograms[name], tol.summary["outputs"][name], reqs.get(name), prob,
                       records.summary.get(name), ax=ax)
    fig.suptitle(f"Monte Carlo outputs, {tol.summary['samples']} samples, worst case over "
                 f"{tol.summary['phases']} crank phases (interfering samples left out)")
    return axes[0]


def _sobol_panels(records):
    outputs = tolerance_outputs(records, required_only=True)
    fig, axes = _grid(len(outputs), 2, (5.2, 3.4), sharey=True)
    for name, ax in zip(outputs, axes):
        plot_sobol(records.tolerance.sobol, name, ax=ax)
    handles = {h.get_label(): h for ax in axes for h in ax.get_legend_handles_labels()[0]}
    fig.legend(list(handles.values()), list(handles), loc="outside lower center", ncols=3, fontsize="small")
    lo, hi = SOBOL_RANGE
    fig.suptitle(f"Total-order Sobol indices, {records.tolerance.summary['sobol_samples']} rows of the pick-freeze "
                 f"design (axis {lo:g} .. {hi:g}; arrows: estimates beyond it)")
    return axes[0]


def _allocation_panels(records):
    a, opts = records.allocation.to_dict(), records.study.allocation
    fig = Figure(figsize=(9.5, 0.5 * len(a["tolerances"]) + 2.6), layout="constrained")
    FigureCanvasAgg(fig)
    left, right = fig.subplots(1, 2, width_ratios=(3, 1))
    plot_allocation(a, opts.lower, opts.upper, ax=left)
    plot_allocation_cost(a, ax=right)
    verdict = ("feasible" if a["feasible"] else "infeasible") + ", verification " + (
        "passed" if a["passed"] else "FAILED")
    fig.suptitle(f"Tolerance allocation ({verdict}; binding requirement: {a['binding'] or '-'})")
    return left


#: name -> (caption, drawing function of the records); the report lists them in this order.
FIGURES = {
    "profile.png": ("Standard and modified profile of one tooth period, the deviation magnified along the normal: "
                    "the shaded band is the material the modification removes (relief towards root and tip, "
                    "the rotation on the working segment)",
                    lambda r: plot_profile(r.profile)),
    "clearance.png": ("Relief Delta-r_rp(phi) and the clearance per pin after take-up, three clearance models: the pins "
                      "at or near zero clearance are the ones that take the load (the contact deformation closes "
                      "small gaps); where the models' markers part, the choice of model matters",
                      lambda r: plot_clearance(r.relief, r.pins)),
    "forces.png": ("Contact force per pin at crank phase 0 with the reference force F_max: read how many pins share "
                   "the load and which pin carries the most",
                   lambda r: plot_forces(r.pins, r.summary["max_contact_force_N"])),
    "torque_angle.png": ("Torque-angle curve, input locked: the flat step at zero torque is the backlash, the "
                         "angle between the two band points is the lost motion, the slope the torsional "
                         "stiffness",
                         lambda r: plot_torque_angle(r.torque_angle, r.lost_motion, r.summary)),
    "phase.png": ("F_max and teeth in contact against the crank phase over one mesh period: the ripple of F_max and "
                  "the phases with the fewest teeth in contact are the worst mesh positions",
                  lambda r: plot_phase(r.phase_sweep)),
    "transmission_error.png": ("Transmission error (output angle minus its mean over the period, input turning, "
                               "quasi-static) of the nominal design and of designs with sampled errors: the "
                               "peak-to-peak is the catalogue figure; the slow swell is the pins' once-per-crank-turn "
                               "pattern, the fine ripple the mesh",
                               _transmission_panels),
    "transmission_spectrum.png": ("Amplitudes of the transmission error per order per output turn: z_c is once per "
                                  "crank turn (pin errors), z_p once per turn of the eccentric relative to the disc "
                                  "(tooth errors), 1 their combination, z_p*z_c the mesh",
                                  _transmission_spectrum),
}


def plain_text(fig) -> None:
    """Every text of ``fig`` drawn as typed, never as mathtext: labels are data (file names such as
    ``prof_$\\foo$.csv`` name data sets, parameters and panels), so a '$' is a dollar sign, not markup.  Tick
    labels are made at drawing time and keep matplotlib's own formatting."""
    for text in fig.findobj(Text):
        text.set_parse_math(False)
        text.set_usetex(False)


def _png(ax) -> bytes:
    plain_text(ax.figure)
    buffer = io.BytesIO()
    # no timestamp or software tag, so the bytes depend only on the drawing
    ax.figure.savefig(buffer, format="png", dpi=DPI, metadata={"Software": None})
    ax.figure.clear()
    return buffer.getvalue()


#: The figures of a tolerance study (records.tolerance not None), after :data:`FIGURES`.
TOLERANCE_FIGURES = {
    "tolerance_histograms.png": ("Monte Carlo distribution of the outputs (worst case over the crank phases) with "
                                 "their requirement limits: the mass beyond a red dashed limit is the violation "
                                 "probability; the dotted line is the nominal design",
                                 _tolerance_histograms),
    "sobol.png": ("Total-order Sobol indices of the requirement outputs with their 95 % bootstrap intervals, the "
                  "first order only where its interval lies above 0: a long bar marks a tolerance that drives the "
                  "output (tighten it first), one whose interval reaches 0 may be widened",
                  _sobol_panels),
    "allocation.png": ("The allocation: each tolerance's width before (stated) and after (allocated) as a factor "
                       "of the stated width, and the cost. A factor above 1 widens (cheapens) a tolerance, below 1 "
                       "tightens it; the tightened ones are where the requirements bind",
                       _allocation_panels),
    "convergence.png": ("P(any violation) and its 95 % interval against the sample count, plain and quasi Monte "
                        "Carlo: the estimate has settled when the intervals narrow around a steady value",
                        lambda r: plot_convergence(r.tolerance.history, getattr(r.tolerance_qmc, "history", None))),
    "phase_policy.png": ("Violation probabilities against the number K of crank phases per sample, one set of samples "
                         "at every K: the worst case over more phases finds rarer mesh positions, so each estimate "
                         "grows with K; where a curve still climbs at the study's K, the study's probability is low "
                         "by the rise that remains",
                         lambda r: plot_phase_policy(r.phase_policy, r.study.monte_carlo.phases)),
}


def figures_for(records) -> dict:
    """name -> (caption, draw) of the records' figures: :data:`FIGURES`, then the tolerance study's."""
    extra = TOLERANCE_FIGURES if records.tolerance is not None else {}
    if records.tolerance is not None and records.tolerance.sobol is None:
        extra = {k: v for k, v in extra.items() if k != "sobol.png"}
    if getattr(records, "allocation", None) is None:
        extra = {k: v for k, v in extra.items() if k != "allocation.png"}
    if getattr(records, "phase_policy", None) is None:
        extra = {k: v for k, v in extra.items() if k != "phase_policy.png"}
    return FIGURES | extra


def render_figures(registry: dict, records, on_figure=None) -> dict[str, bytes]:
    """Every figure of a registry (name -> (caption, draw)) as PNG bytes, by file name; ``on_figure()`` after each
    (progress)."""
    out = {}
    for name, (_, draw) in registry.items():
        out[name] = _png(draw(records))
        if on_figure is not None:
            on_figure()
    return out


def make_figures(records, on_figure=None) -> dict[str, bytes]:
    """Every figure of :func:`figures_for` as PNG bytes, by file name; ``on_figure()`` after each (progress)."""
    return render_figures(figures_for(records), records, on_figure)
