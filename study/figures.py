"""Figures of a study report, drawn from the result records (study.analysis.Records).

Each ``plot_*`` function takes the records' table(s) it needs and ``ax=None``; without an Axes it
draws on a new :class:`matplotlib.figure.Figure` (no pyplot, so nothing opens a window and no
figure is left registered) and returns the Axes.  :func:`make_figures` renders every entry of
:data:`FIGURES` to PNG bytes with the Agg canvas.  Units are those of the record columns:
um, deg, N, N*m, arcmin; angles and torques are positive clockwise seen from +z (SPEC section 0).
"""

from __future__ import annotations

import io
import math

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["FIGURES", "DPI", "magnification", "plot_profile", "plot_clearance", "plot_forces",
           "plot_torque_angle", "plot_phase", "make_figures"]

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
    largest = _top(np.abs(deviation_um)) * 1e-3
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
    xm = xs + m * dev * 1e-3 * profile.normal_x.to_numpy()
    ym = ys + m * dev * 1e-3 * profile.normal_y.to_numpy()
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


#: name -> (caption, drawing function of the records); the report lists them in this order.
FIGURES = {
    "profile.png": ("Standard and modified profile of one tooth, deviation magnified along the normal",
                    lambda r: plot_profile(r.profile)),
    "clearance.png": ("Relief Delta-r_rp(phi) and the clearance per pin of the three clearance models",
                      lambda r: plot_clearance(r.relief, r.pins)),
    "forces.png": ("Contact force per pin with the reference force F_max",
                   lambda r: plot_forces(r.pins, r.summary["max_contact_force_N"])),
    "torque_angle.png": ("Torque-angle curve with the lost motion at the band and the backlash",
                         lambda r: plot_torque_angle(r.torque_angle, r.lost_motion, r.summary)),
    "phase.png": ("F_max and teeth in contact against the crank phase over one mesh period",
                  lambda r: plot_phase(r.phase_sweep)),
}


def _png(ax) -> bytes:
    buffer = io.BytesIO()
    # no timestamp or software tag, so the bytes depend only on the drawing
    ax.figure.savefig(buffer, format="png", dpi=DPI, metadata={"Software": None})
    ax.figure.clear()
    return buffer.getvalue()


def make_figures(records) -> dict[str, bytes]:
    """Every figure of :data:`FIGURES` as PNG bytes, by file name."""
    return {name: _png(draw(records)) for name, (_, draw) in FIGURES.items()}
