"""Figures of the identification section (records.fit, an :class:`topomod.inference.fit.FitOutcome`).

As in :mod:`topomod.study.report.figures`, each ``plot_*`` function draws one panel and takes ``ax=None`` (a new
:class:`matplotlib.figure.Figure`, no pyplot); a figure of several panels calls it per Axes of a grid.
:data:`INFERENCE_FIGURES` is the report's registry (chains, corner plot, prior against posterior,
predictive band, residuals), given by :func:`inference_figures` when the records hold a fit and
rendered by :func:`make_inference_figures`.  Values are in the units of the parameter names (scaled by
a stated power of ten where small); profiles in um against phi [deg], lost motion in arcmin against
the output torque [N*m], residuals in um or arcsec.  The figures only plot the records: the predictive draws, the
walkers of the trace panels, the prior draws and the noise scales are those the fit computed
(``FitOutcome.figure_draws``, :class:`topomod.inference.fit.FigureDraws`), and no figure evaluates the posterior.
"""

from __future__ import annotations

import math
import textwrap

import numpy as np
from matplotlib import ticker

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from topomod.inference.fit import PREDICTIVE_DRAWS
from topomod.study.report.figures import _axes, _grid, render_figures
from topomod.model.units import ARCMIN_PER_RAD, NMM_PER_NM, UM_PER_MM

__all__ = ["INFERENCE_FIGURES", "PREDICTIVE_DRAWS", "plot_trace", "plot_marginal", "plot_pair",
           "plot_prior_posterior", "plot_predictive", "plot_residuals", "inference_figures",
           "make_inference_figures"]

#: Posterior sd below this fraction of the prior sd: the prior panel zooms on the posterior in an inset.
ZOOM_RATIO = 0.1
_FLANKS = {1: "right flank", -1: "left flank"}
_BRANCHES = {1: ("loading", "C0"), -1: ("unloading", "C1")}


def _scale(values) -> int:
    """Power of ten that draws small values (below 0.01) with a few digits; 0 otherwise."""
    v = np.abs(np.asarray(values, float))
    v = v[np.isfinite(v) & (v > 0)]
    top = float(np.quantile(v, 0.95)) if v.size else 0.0
    return int(math.floor(math.log10(top))) if 0 < top < 1e-2 else 0


def _label(name: str, power: int) -> str:
    return name if power == 0 else f"{name} (x 1e{power})"


def _limits(values, extra=()):
    """0.5 .. 99.5 % of ``values``, padded by 8 %; ``extra`` values are included when close."""
    lo, hi = np.quantile(values, [0.005, 0.995])
    for x in extra:
        if x is not None and np.isfinite(x) and lo - (hi - lo) <= x <= hi + (hi - lo):
            lo, hi = min(lo, x), max(hi, x)
    pad = 0.08 * (hi - lo) or 0.05 * abs(hi) or 1.0
    return lo - pad, hi + pad


def _plain_ticks(axis, count=4):
    axis.set_major_locator(ticker.MaxNLocator(count))
    axis.set_major_formatter(ticker.ScalarFormatter(useOffset=False))


# -- one-panel functions ----------------------------------------------------------------------

def plot_trace(chain, name, burn, map_value=None, ax=None):
    """Chains ``(steps, walkers)`` of one parameter against the step, burn-in shaded, MAP dashed."""
    ax = _axes(ax, (5.0, 2.8))
    power = _scale(chain)
    f = 10.0 ** -power
    steps = np.arange(chain.shape[0])
    ax.plot(steps, chain * f, lw=0.6, alpha=0.7)
    ax.axvspan(0, burn, color="0.85", zorder=0, label=f"burn-in {burn} steps")
    if map_value is not None:
        ax.axhline(map_value * f, color="C3", ls="--", lw=1.0, label="MAP point (start)")
    ax.set_xlim(0, chain.shape[0] - 1)
    ax.set_title(_label(name, power), fontsize="small")
    ax.set_xlabel("step", fontsize="small")
    ax.yaxis.set_major_formatter(ticker.ScalarFormatter(useOffset=False))
    ax.tick_params(labelsize="x-small")
    ax.grid(alpha=0.3)
    return ax


def plot_marginal(samples, name, map_value=None, power=0, limits=None, ax=None):
    """1-D histogram of the posterior samples of one parameter with the MAP point (corner diagonal)."""
    ax = _axes(ax, (3.0, 2.4))
    f = 10.0 ** -power
    lo, hi = limits if limits is not None else _limits(samples * f)
    ax.hist(samples * f, bins=30, range=(lo, hi), color="C0", alpha=0.7)
    if map_value is not None and lo <= map_value * f <= hi:
        ax.axvline(map_value * f, color="C3", lw=1.2)
    elif map_value is not None:  # the MAP point off the posterior's range: say where it is
        ax.set_title(f"MAP {map_value * f:.4g}, off axis", fontsize=6, color="C3", pad=2)
    ax.set_xlim(lo, hi)
    ax.set_yticks([])
    ax.set_xlabel(_label(name, power), fontsize="x-small")
    return ax


def plot_pair(x, y, names, map_point=None, powers=(0, 0), limits=None, ax=None):
    """2-D scatter of the posterior samples of two parameters with the MAP point (corner, below)."""
    ax = _axes(ax, (3.0, 3.0))
    fx, fy = 10.0 ** -powers[0], 10.0 ** -powers[1]
    ax.scatter(x * fx, y * fy, s=1.5, alpha=0.3, color="C0", lw=0, rasterized=True)
    inside = limits is None or all(lo <= v * k <= hi for v, k, (lo, hi) in zip(map_point or (), (fx, fy), limits))
    if map_point is not None and inside:
        ax.plot(map_point[0] * fx, map_point[1] * fy, marker="+", ms=9, mew=1.5, color="C3")
    if limits is not None:
        ax.set_xlim(limits[0])
        ax.set_ylim(limits[1])
    ax.set_xlabel(_label(names[0], powers[0]), fontsize="x-small")
    ax.set_ylabel(_label(names[1], powers[1]), fontsize="x-small")
    return ax


def plot_prior_posterior(prior, posterior, name, informed=True, ratio=None, ax=None):
    """Histograms of prior draws and posterior samples of one parameter, each scaled to peak 1.

    ``posterior`` None: prior only (a parameter outside this data's model); ``ratio``: posterior sd /
    prior sd of the fit record (default: of the two samples).
    """
    ax = _axes(ax, (4.0, 3.0))
    power = _scale(np.concatenate([prior, [] if posterior is None else posterior]))
    f = 10.0 ** -power
    for values, color, alpha, label in ((prior, "0.5", 0.45, "prior draws"), (posterior, "C0", 0.75, "posterior")):
        if values is None:
            continue
        counts, edges = np.histogram(values * f, bins=40 if values is prior else 30)
        ax.stairs(counts / max(counts.max(), 1), edges, fill=True, color=color, alpha=alpha, label=label)
    title = _label(name, power)
    if posterior is None:
        title += "\nprior only (not in this data's model)"
    else:
        ratio = np.std(posterior) / np.std(prior) if ratio is None else ratio
        title += f"\n{'' if informed else 'prior only: '}sd ratio {ratio:.3g}"
        if ratio < ZOOM_RATIO:  # a spike at the prior's scale: zoom on it, on the side away from it
            lo, hi = ax.get_xlim()
            left = np.median(posterior) * f > 0.5 * (lo + hi)
            ins = ax.inset_axes([0.03 if left else 0.56, 0.4, 0.41, 0.5])
            counts, edges = np.histogram(posterior * f, bins=25)
            ins.stairs(counts / max(counts.max(), 1), edges, fill=True, color="C0", alpha=0.75)
            ins.set_yticks([])
            _plain_ticks(ins.xaxis, 3)
            ins.tick_params(labelsize=6)
            ins.set_title("posterior, zoomed", fontsize=6, pad=2)
    ax.set_title(title, fontsize="small", color="k" if informed else "C3")
    ax.set_ylim(0.0, 1.15)
    ax.set_yticks([])
    ax.xaxis.set_major_formatter(ticker.ScalarFormatter(useOffset=False))
    ax.tick_params(labelsize="x-small")
    return ax


def _groups(data, flank=None):
    """(mask sorted by x, x, label, colour) per tooth of one flank, or per branch of a lost-motion test."""
    if data.kind == "profile":
        x, out = np.degrees(np.asarray(data.phi, float)), []
        for i, tooth in enumerate(sorted(set(np.asarray(data.tooth).tolist()))):
            idx = np.flatnonzero((np.asarray(data.tooth) == tooth) & (np.asarray(data.flank) == flank))
            out.append((idx[np.argsort(x[idx], kind="stable")], x, f"tooth {tooth}", f"C{i}"))
        return out
    x = np.asarray(data.torque, float) / NMM_PER_NM
    return [(idx[np.argsort(x[idx], kind="stable")], x, words, color) for b, (words, color) in _BRANCHES.items()
            if (idx := np.flatnonzero(np.asarray(data.branch_used) == b)).size]


def _observed(data):
    return data.deviation * UM_PER_MM if data.kind == "profile" else data.angle * ARCMIN_PER_RAD


def _frame(ax, data, flank, what, ylabel):
    where = f"{data.tag}, {_FLANKS[flank]}" if data.kind == "profile" else f"{data.tag}, lost-motion test"
    ax.set_title(f"{what}: {where}", fontsize="small")
    ax.set_xlabel("mesh angle phi [deg] (0 = root, 180 = tip)" if data.kind == "profile"
                  else "output torque [N*m] (clockwise +)", fontsize="small")
    ax.set_ylabel(ylabel, fontsize="small")
    ax.grid(alpha=0.3)


def plot_predictive(data, pred, flank=1, ax=None):
    """5 .. 95 % band and median of ``pred`` (predictions ``(draws, n)`` in um or arcmin, the fit's
    ``figure_draws.predictive``) over the data of one flank (or test)."""
    ax = _axes(ax)
    obs = _observed(data)
    q05, q50, q95 = np.quantile(pred, [0.05, 0.5, 0.95], axis=0)
    for idx, x, label, color in _groups(data, flank):
        ax.fill_between(x[idx], q05[idx], q95[idx], color=color, alpha=0.3, lw=0)
        ax.plot(x[idx], q50[idx], color=color, lw=1.0)
        ax.plot(x[idx], obs[idx], ls="none", marker=".", ms=3.5, color=color, label=f"{label}: data, median, 5-95 %")
    _frame(ax, data, flank, "Posterior predictive", "deviation [um] (+ = excess material)" if data.kind == "profile"
           else "output angle [arcmin] (clockwise +)")
    ax.legend(fontsize="x-small")
    return ax


def plot_residuals(data, pred, flank=1, noise=None, ax=None):
    """Data minus the median of ``pred`` (um or arcsec), with +-2 ``noise`` (median noise scale) lines."""
    ax = _axes(ax)
    factor = 1.0 if data.kind == "profile" else 60.0  # arcmin -> arcsec
    res = (_observed(data) - np.median(pred, axis=0)) * factor
    used = []
    for idx, x, label, color in _groups(data, flank):
        ax.plot(x[idx], res[idx], ls="none", marker=".", ms=4, color=color, label=label)
        used.extend(idx)
    unit = "um" if data.kind == "profile" else "arcsec"
    if noise is not None:
        for s in (2 * noise, -2 * noise):
            ax.axhline(s, color="0.4", ls="--", lw=0.9, label=None if s < 0 else
                       f"+-2 noise scales (posterior median {noise:.3g} {unit})")
    ax.axhline(0.0, color="k", lw=0.6)
    rms = float(np.sqrt(np.mean(res[used] ** 2))) if used else float("nan")
    _frame(ax, data, flank, f"Residuals (rms {rms:.3g} {unit})", f"data - median prediction [{unit}]")
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi + 0.35 * (hi - lo))  # room for the legend above the points
    ax.legend(fontsize="x-small", loc="upper center", ncols=2)
    return ax


# -- figures of the records -------------------------------------------------------------------

def _traces(records):
    fit = records.fit
    res, names, chosen = fit.result, fit.names, fit.record["map"]
    walkers = fit.figure_draws.walkers
    fig, axes = _grid(len(names) + 1, 3, (4.2, 2.5))
    for k, (name, ax) in enumerate(zip(names, axes)):
        plot_trace(res.chain[:, walkers, k], name, res.burn, chosen.get(name), ax=ax)
    lp = axes[-1]
    plot_trace(res.log_prob[:, walkers], "log posterior", res.burn, fit.record["map_log_posterior"], ax=lp)
    lp.set_ylim(*_limits(res.log_prob[res.burn // 2:].ravel(), [fit.record["map_log_posterior"]]))
    axes[0].legend(fontsize="x-small", loc="best")
    fig.suptitle(f"Chains of {len(walkers)} of {res.n_walkers} walkers, {res.n_steps} steps, status "
                 f"'{res.status}' (burn-in shaded, MAP dashed)")
    return axes[0]


#: Probability mass inside the 1- and 2-sigma contours of a 2-D normal: 1 - exp(-k^2 / 2).
SIGMA_LEVELS = (1.0 - math.exp(-0.5), 1.0 - math.exp(-2.0))


def _corner(records):
    """Corner plot (the ``corner`` package) of the sampled parameters: 1- and 2-sigma contours over the points,
    the prior's density on the diagonal (grey), the MAP point (red) and, for simulated data, the truth (green)."""
    import corner

    from topomod.study.report.inference import truth_of

    fit = records.fit
    s, names, chosen = fit.result.samples, fit.names, fit.record["map"]
    p, bases = len(names), [n.split(":")[0] for n in names]
    labels = bases if len(set(bases)) == p else names  # the file suffix only where a name needs it
    powers = [_scale(s[:, k]) for k in range(p)]
    f = np.array([10.0 ** -w for w in powers])
    lims = [_limits(s[:, k] * f[k]) for k in range(p)]
    truths = [None if (t := truth_of(fit, n)) is None else t * f[k] for k, n in enumerate(names)]
    fig = Figure(figsize=(1.45 * p + 1.0, 1.45 * p + 1.0))
    FigureCanvasAgg(fig)
    fig.subplots(p, p)
    bins = 30
    corner.corner(s * f, bins=bins, range=lims, fig=fig, labels=[_label(l, w) for l, w in zip(labels, powers)],
                  levels=SIGMA_LEVELS, plot_density=False, plot_datapoints=True, fill_contours=False,
                  smooth=1.0, max_n_ticks=3, truths=truths if any(t is not None for t in truths) else None,
                  truth_color="C2", color="C0", label_kwargs={"fontsize": 8},
                  data_kwargs={"alpha": 0.15, "ms": 1.2}, hist_kwargs={"color": "C0", "lw": 1.0})
    axes = np.asarray(fig.axes).reshape(p, p)
    for k in range(p):
        ax = axes[k, k]
        lo, hi = lims[k]
        draws = fit.prior_draws[:, k] * f[k]
        inside = draws[(draws >= lo) & (draws <= hi)]
        if inside.size:  # the prior's density on the posterior's bins: counts as if the samples followed it
            counts, edges = np.histogram(inside, bins=bins, range=(lo, hi))
            ax.stairs(counts * len(s) / len(draws), edges, color="0.35", lw=1.2, ls="--")
        m = chosen.get(names[k])
        if m is not None and lo <= m * f[k] <= hi:
            ax.axvline(m * f[k], color="C3", lw=1.0)
        for j in range(k):
            mx, my = chosen.get(names[j]), chosen.get(names[k])
            if mx is not None and my is not None:
                axes[k, j].plot(mx * f[j], my * f[k], marker="+", ms=8, mew=1.4, color="C3")
    for ax in fig.axes:
        ax.tick_params(labelsize=6.5)
    keys = [Line2D([], [], color="C0", lw=1.2, label="1- and 2-sigma contours (39 %, 86 % of the samples)"),
            Line2D([], [], color="0.35", lw=1.2, ls="--", label="prior density (on the diagonal)"),
            Line2D([], [], color="C3", marker="+", ms=8, mew=1.4, label="MAP point (start of the walkers)")]
    if any(t is not None for t in truths):
        keys.append(Line2D([], [], color="C2", marker="s", ms=5, label="truth of the simulated data"))
    fig.legend(handles=keys, loc="upper right", bbox_to_anchor=(0.97, 0.88), fontsize="medium", frameon=False)
    fig.subplots_adjust(left=0.9 / fig.get_figwidth() + 0.03, bottom=0.9 / fig.get_figheight() + 0.03,
                        right=0.98, top=1.0 - 0.6 / fig.get_figheight(), wspace=0.08, hspace=0.08)
    fig.suptitle(f"Posterior of the {p} sampled parameters, {len(s)} samples after burn-in and thinning",
                 fontsize="large")
    return fig.axes[0]


def _prior_panels(records):
    fit, params = records.fit, records.fit.record["parameters"]
    names = [n for n, p in params.items() if not p.get("fixed")]
    free = list(fit.names)
    fig, axes = _grid(len(names), 4, (3.6, 2.7))
    for name, ax in zip(names, axes):
        if name in free:
            k, p = free.index(name), params[name]
            plot_prior_posterior(fit.prior_draws[:, k], fit.result.samples[:, k], name, bool(p.get("informed")),
                                 p["sd"] / p["prior"]["sd"] if p["prior"]["sd"] else None, ax=ax)
        else:  # reported at its prior: the fit's draws of it
            plot_prior_posterior(fit.figure_draws.prior_only[name], None, name, False, ax=ax)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncols=2, fontsize="small")
    fig.suptitle("Prior draws against posterior samples (each histogram scaled to peak 1; red title: "
                 "the data taught (almost) nothing)")
    return axes[0]


def _panels(records):
    """(data, flank) of every panel: both flanks of a profile file, one panel per lost-motion file."""
    out = []
    for d in records.fit.datasets:
        flanks = [f for f in _FLANKS if f in set(np.asarray(d.flank).tolist())] if d.kind == "profile" else [1]
        out.extend((d, f) for f in flanks)
    return out


def _data_figure(records, residuals: bool):
    """The predictive band (or the residuals) of every flank of every data file."""
    panels, draws = _panels(records), records.fit.figure_draws
    fig, axes = _grid(len(panels), 2, (6.0, 3.8))
    for (d, flank), ax in zip(panels, axes):
        pred = draws.predictive[d.tag]
        if residuals:
            plot_residuals(d, pred, flank, draws.noise[d.tag], ax=ax)
        else:
            plot_predictive(d, pred, flank, ax=ax)
    title = (f"Data minus the posterior median prediction ({PREDICTIVE_DRAWS} draws)" if residuals else
             f"Posterior predictive 5 .. 95 % band and median over {PREDICTIVE_DRAWS} posterior draws, with the data")
    fig.suptitle(textwrap.fill(title, 64 * min(len(panels), 2)))
    return axes[0]


#: name -> (caption, drawing function of the records): the figures of a fit, after the others.
INFERENCE_FIGURES = {
    "fit_traces.png": ("Chains of every sampled parameter and the log posterior against the step, burn-in shaded: "
                       "after the burn-in the walkers should mix around a steady level, without a trend",
                       _traces),
    "fit_corner.png": ("Corner plot of the posterior samples with 1- and 2-sigma contours, the prior density "
                       "(dashed grey), the MAP point (red) and, for simulated data, the truth (green): tilted "
                       "contours are correlated parameters, a diagonal close to the prior means the data taught "
                       "little", _corner),
    "fit_priors.png": ("Prior draws against posterior samples of every parameter: a posterior much narrower than its "
                       "prior is identified by the data; a red title marks one that is not", _prior_panels),
    "fit_predictive.png": ("Posterior predictive 5-95 % band and median over the data: the points should lie in the "
                           "band", lambda r: _data_figure(r, False)),
    "fit_residuals.png": ("Data minus the posterior median prediction with +-2 noise scales: residuals without a "
                          "trend, mostly inside the dashed lines, mean the model fits",
                          lambda r: _data_figure(r, True)),
}


def inference_figures(records) -> dict:
    """name -> (caption, draw) of the fit's figures; {} when the records hold no fit."""
    return INFERENCE_FIGURES if getattr(records, "fit", None) is not None else {}


def make_inference_figures(records, on_figure=None) -> dict[str, bytes]:
    """Every figure of :func:`inference_figures` as PNG bytes, by file name; ``on_figure()`` after each."""
    return render_figures(inference_figures(records), records, on_figure)
