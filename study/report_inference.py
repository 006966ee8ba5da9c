"""The identification section of the report (issue 4, item 6), as blocks for :mod:`study.report`.

:func:`inference_blocks` gives the section when ``records.fit`` (an :class:`inference.fit.FitOutcome`)
is not None, and nothing otherwise: the data files and the noise model, the sampler settings and
diagnostics with the status rule, the parameter table (prior, posterior, MAP, informed), the notes of
the fit record and the derived outputs.  The blocks are those of :func:`study.report._blocks`, so the
Markdown and the HTML show the same content; every number is read from ``records.fit`` and has a fixed
format per unit of the parameter's name (rad 4e, mm 5g, um 3f, arcmin 4f, arcsec 2f, N*m 3f, dead band
arcmin 4f, forces N 2f).  Data files are named by their file name only (no machine path).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from inference.fit import PRIOR_ONLY_RATIO
from inference.sampler import ACCEPTANCE, CONVERGED_TAUS, TAU_CHANGE, TENTATIVE_TAUS
from study.analysis import FAST_FIT_STEPS
from study.report import _num, _value

__all__ = ["inference_blocks", "param_spec", "truth_of"]

#: Parameter name suffix -> number format (the first match wins: '_per_rad' before '_rad').
_SPECS = (("_per_kNm", ".4f"), ("_per_rad", ".4f"), ("_arcmin", ".4f"), ("_arcsec", ".2f"), ("_rad", ".4e"),
          ("_mm", ".5g"), ("_um", ".3f"), ("_Nm", ".3f"))
#: Metadata key of the simulated value of a parameter when it is not 'truth_<name>' (topomod simulate).
_TRUTH_KEYS = {"noise_um": "noise_um", "angle_noise_arcsec": "noise_arcsec"}
#: Derived outputs: key -> (words, unit, format).
_DERIVED = (("dead_band_arcmin", "dead band of the mesh", "arcmin", ".4f"),
            ("teeth_in_contact", "teeth in contact", "-", ".2f"),
            ("max_contact_force_N", "F_max, reference force at the arm r'_c", "N", ".2f"))
#: Gap [log posterior] above which the best chain sample shows that the MAP search missed the mode.
MAP_GAP = 1.0


def param_spec(name: str) -> str:
    """Number format of a parameter from the unit in its name (without the ':FILE' suffix)."""
    base = name.split(":")[0]
    return next((spec for suffix, spec in _SPECS if base.endswith(suffix)), ".4g")


def truth_of(fit, name: str):
    """The value the data were simulated with (the files' metadata), or None."""
    base, _, tag = name.partition(":")
    key = _TRUTH_KEYS.get(base, "truth_" + base)
    for d in fit.posterior.datasets:
        if (not tag or d.tag == tag) and key in (d.metadata or {}):
            try:
                return float(d.metadata[key])
            except ValueError:
                return None
    return None


def _names(items) -> str:
    return ", ".join(items)


def _describe_data(d) -> str:
    if d.kind == "profile":
        teeth = sorted({int(t) for t in np.asarray(d.tooth).tolist()})
        flanks = [w for s, w in ((1, "right"), (-1, "left")) if s in set(np.asarray(d.flank).tolist())]
        phi = np.degrees(np.asarray(d.phi, float))
        return (f"teeth {', '.join(map(str, teeth))}; {' and '.join(flanks)} flank{'s' * (len(flanks) > 1)}; phi "
                f"{_num(phi.min(), '.1f')} .. {_num(phi.max(), '.1f')} deg")
    torque = np.asarray(d.torque, float) / 1e3
    return f"output torque {_num(torque.min(), '.2f')} .. {_num(torque.max(), '.2f')} N*m, input locked"


def _data_blocks(rec) -> list:
    fit, r = rec.fit, rec.fit.record
    noise = r["noise_model"] + (f" (nu = {_value(r['student_dof'])})" if r.get("student_dof") else "")
    rows = [[Path(d["path"]).name, d["kind"], str(d["points"]), d["tag"], _describe_data(ds)]
            for d, ds in zip(r["data"], fit.posterior.datasets)]
    return [
        ("h", 2, "Identification of the as-ground modification"),
        ("p", f"The modification as ground, identified from measured data (issue 4): the posterior of its "
              f"parameters given the data files below, with a {noise} noise model, by a multi-start MAP search "
              f"(nlopt, {r.get('map_starts') or '-'} starts) and emcee's ensemble sampler started in a small "
              f"ball around the MAP point. Each file brings its own nuisances, named NAME:FILE. Figures "
              f"fit_traces.png (chains), fit_corner.png (pairs of parameters), fit_priors.png (prior against "
              f"posterior), fit_predictive.png (posterior predictive band over the data) and fit_residuals.png "
              f"(data minus the posterior median prediction)."),
        ("table", ["file", "kind", "points", "tag", "holds"], rows),
    ]


def _status_text(rec, d, ratio: float) -> str:
    steps, status = rec.study.inference.steps, d["status"]
    if status == "converged":
        return (f"The chain is converged: {_num(ratio, '.1f')} tau_max long, tau stable and acceptance "
                f"{_num(d['acceptance'], '.3f')}.")
    if d["n_steps"] < steps:
        cap = (f"The run stopped at its step cap of {d['n_steps']} steps, below the study's [inference] steps = "
               f"{steps}" + (f" (--fast runs stop at {FAST_FIT_STEPS} steps)" if d["n_steps"] == FAST_FIT_STEPS
                             else "") + "; run without --fast, or topomod fit with more --steps, to converge.")
    else:
        cap = f"The run reached the study's step cap, [inference] steps = {steps}; raise it to converge."
    meaning = ("means and quantiles are usable, their sds and the tails are uncertain" if status == "tentative"
               else "they may still hold the start of the chain and can be far from the posterior")
    return (f"This chain is NOT converged (status '{status}'): it is {_num(ratio, '.1f')} tau_max long. {cap} "
            f"Read the posterior numbers below as indicative only: {meaning}.")


def _sampler_blocks(rec) -> list:
    fit, r = rec.fit, rec.fit.record
    d, names = r["diagnostics"], list(fit.posterior.names)
    tau, ess = np.asarray(d["tau"], float), np.asarray(d["ess"], float)
    k = int(np.nanargmax(tau)) if np.isfinite(tau).any() else 0
    ratio = d["n_steps"] / tau[k] if np.isfinite(tau[k]) and tau[k] > 0 else float("nan")
    best = float(np.max(fit.result.log_prob))
    rows = [["walkers", str(d["n_walkers"])],
            ["steps run", f"{d['n_steps']} (study's cap {rec.study.inference.steps}, checks every "
                          f"{rec.study.inference.check_every} steps)"],
            ["seed", str(r["seed"])],
            ["burn-in", f"{d['burn']} steps (2 tau_max, at most half the chain)"],
            ["thinning", f"every {d['thin']} steps (tau_min / 2)"],
            ["posterior samples", f"{fit.result.samples.shape[0]} (after burn-in and thinning)"],
            ["mean acceptance", _num(d["acceptance"], ".3f")],
            ["tau_max", f"{_num(tau[k], '.1f')} steps ({names[k] if names else '-'})"],
            ["chain length / tau_max", _num(ratio, ".1f")],
            ["status", d["status"]],
            ["log posterior at the MAP point", _num(r["map_log_posterior"], ".2f")],
            ["best log posterior in the chain", _num(best, ".2f")]]
    blocks = [
        ("h", 3, "Sampler and diagnostics"),
        ("table", ["item", "value"], rows),
        ("p", f"Status rule: converged when the chain is at least {CONVERGED_TAUS:g} tau_max long, every "
              f"integrated autocorrelation time tau changed by less than {100 * TAU_CHANGE:g} % since the previous "
              f"check and the mean acceptance is in [{ACCEPTANCE[0]:g}, {ACCEPTANCE[1]:g}]; tentative when it is "
              f"at least {TENTATIVE_TAUS:g} tau_max long; unreliable otherwise."),
        ("p", _status_text(rec, d, ratio)),
    ]
    if best > r["map_log_posterior"] + MAP_GAP:
        blocks.append(("p", f"The best log posterior in the chain, {_num(best, '.2f')}, is "
                            f"{_num(best - r['map_log_posterior'], '.2f')} above the MAP point's: the MAP search "
                            f"did not find the mode. The MAP column below is not the posterior mode, and the walkers "
                            f"started away from it (the log-posterior panel of fit_traces.png)."))
    blocks.append(("table", ["parameter", "tau [steps]", "chain / tau", "effective samples"],
                   [[n, _num(t, ".1f"), _num(d["n_steps"] / t if t > 0 else None, ".1f"), _num(e, ".0f")]
                    for n, t, e in zip(names, tau, ess)]))
    return blocks


def _informed(p) -> str:
    if p.get("fixed"):
        return "fixed"
    if p.get("from"):
        return "no (prior)"
    return "yes" if p.get("informed") else "no"


def _parameter_blocks(rec) -> list:
    fit, r = rec.fit, rec.fit.record
    params, map_ = r["parameters"], r["map"]
    truths = {n: truth_of(fit, n) for n in params}
    shown = any(v is not None for v in truths.values())
    rows = []
    for name, p in params.items():
        spec, prior = param_spec(name), p["prior"]
        ratio = None if p.get("fixed") or not prior["sd"] else p.get("sd", 0.0) / prior["sd"]
        row = [name, prior["describe"], *(_num(p.get(k), spec) for k in ("mean", "sd", "q05", "q50", "q95")),
               _num(map_.get(name), spec), _num(ratio, ".3f"), _informed(p)]
        rows.append(row + ([_num(truths[name], spec)] if shown else []))
    head = ["parameter", "prior", "mean", "sd", "5 %", "50 %", "95 %", "MAP", "sd / prior sd", "informed"]
    blocks = [
        ("h", 3, "Parameters"),
        ("p", f"Prior and posterior of every parameter, in the units of its name; posterior mean, sd and 5/50/95 % "
              f"quantiles of the samples after burn-in and thinning; MAP: the start point of the walkers. "
              f"Informed: posterior sd < {PRIOR_ONLY_RATIO:g} prior sd."),
        ("table", head + (["truth (simulated)"] if shown else []), rows),
    ]
    free = [n for n, p in params.items() if not p.get("fixed") and not p.get("from")]
    blind = [n for n in free if not params[n].get("informed")]
    blocks.append(("p", f"The data taught (almost) nothing about {_names(blind)} (posterior sd >= "
                        f"{PRIOR_ONLY_RATIO:g} prior sd): read their rows as the prior." if blind else
                        f"The data inform every sampled parameter (posterior sd < {PRIOR_ONLY_RATIO:g} prior sd)."))
    prior_only = [n for n, p in params.items() if p.get("from")]
    if prior_only:
        why = sorted({params[n]["from"] for n in prior_only})
        blocks.append(("p", f"Marked 'from: {'; '.join(why)}' in the fit record, so reported at their prior: "
                            f"{_names(prior_only)}. The derived outputs below keep the study's values of them, not "
                            f"draws from these priors."))
    fixed = [n for n, p in params.items() if p.get("fixed")]
    if fixed:
        blocks.append(("p", f"Fixed, not sampled: {_names(fixed)}."))
    if shown:
        checked = [n for n in free if truths[n] is not None]
        inside = [n for n in checked if params[n]["q05"] <= truths[n] <= params[n]["q95"]]
        outside = [n for n in checked if n not in inside]
        blocks.append(("p", f"The data files were simulated (topomod simulate); 'truth' is the value in their "
                            f"metadata. {len(inside)} of {len(checked)} sampled parameters have their truth inside "
                            f"the 5 .. 95 % interval" + (f"; outside: {_names(outside)}." if outside else ".")))
    return blocks


def _derived_blocks(rec) -> list:
    r, st = rec.fit.record, rec.study
    der = r["derived"]
    rows = [[key, words, unit, _num(rec.summary.get(key), spec),
             *(_num(der[key].get(q), spec) for q in ("mean", "sd", "q05", "q50", "q95")), str(der[key]["draws"])]
            for key, words, unit, spec in _DERIVED if key in der]
    draws = max((der[key]["draws"] for key, *_ in _DERIVED if key in der), default=0)
    p = der.get("interference_probability")
    notes = list(r.get("notes") or [])
    return [
        ("h", 3, "Notes of the fit"),
        ("list", notes) if notes else ("p", "The fit record has no notes."),
        ("h", 3, "Derived outputs"),
        ("p", f"The stage model over {draws} posterior draws (without interference) at the study's disc torque "
              f"T_c = {_num(st.load.disc_torque / 1e3, '.2f')} N*m, crank phase 0, the "
              f"'{st.options.clearance_model}' clearance model; 'nominal' is the study's design (Key results)."),
        ("table", ["output", "meaning", "unit", "nominal", "mean", "sd", "5 %", "50 %", "95 %", "draws"], rows),
        ("p", f"Probability that the disc interferes with the pins over the posterior draws: "
              f"{'-' if p is None else _num(100.0 * p, '.3f') + ' %'}."),
    ]


def inference_blocks(rec) -> list:
    """The identification section (blocks of :func:`study.report._blocks`); [] without a fit."""
    if getattr(rec, "fit", None) is None:
        return []
    return _data_blocks(rec) + _sampler_blocks(rec) + _parameter_blocks(rec) + _derived_blocks(rec)
