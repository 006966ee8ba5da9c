"""The identification section of the report (issue 4, item 6), as blocks for :mod:`topomod.study.report.render`.

:func:`inference_blocks` gives the section when ``records.fit`` (an :class:`topomod.inference.fit.FitOutcome`)
is not None, and nothing otherwise: the data files and the noise model, the sampler settings and
diagnostics with the status rule, the parameter table (prior, posterior, MAP, informed), the notes of
the fit record and the derived outputs.  The blocks are those of :func:`topomod.study.report.render._blocks`, so the
Markdown and the HTML show the same content; every number is read from ``records.fit`` and has a fixed
format per unit of the parameter's name (rad 4e, mm 5g, um 3f, arcmin 4f, arcsec 2f, N*m 3f, dead band
arcmin 4f, forces N 2f).  Data files are named by their file name only (no machine path).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from topomod.inference.fit import DERIVED_DRAWS, PRIOR_ONLY_RATIO, PRIOR_SUMMARY_DRAWS, SUSPECT_RESIDUAL
from topomod.inference.identifiability import COMBINATION_RATIO, statement
from topomod.inference.sampler import ACCEPTANCE, CONVERGED_TAUS, TAU_CHANGE, TENTATIVE_TAUS
from topomod.model.units import NMM_PER_NM
from topomod.study.run import FAST_FIT_STEPS
from topomod.study.report.numbers import choice, estimate, set_choice, num, se_mean, se_proportion, se_quantile, se_sd, toml_value

__all__ = ["inference_blocks", "chain_statuses", "param_spec", "truth_of"]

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
#: Standard error taken for the best log posterior of a chain: posterior draws lie about chi^2_d / 2 below the
#: mode, and the best of a few thousand effective draws comes within a few tenths of it, varying by about this.
BEST_LOG_POSTERIOR_SE = 0.5
#: The MAP point is where a local optimiser stopped, and its last digits follow the floating-point path: the
#: compiled and the numpy observation model, agreeing to 1e-14 mm, gave MAP points up to 0.005 posterior sd
#: apart (and log posteriors 1e-5 apart).  It is printed, and compared by the golden test, as an estimate with
#: this error: a fraction of each parameter's posterior sd, and an absolute error of its log posterior.
MAP_SE_SD, MAP_LOG_POSTERIOR_SE = 0.01, 0.01
#: Estimates this many standard errors from a threshold may fall on its other side in a rerun (the alternatives
#: of a word decided by an estimate, :func:`topomod.study.report.render._choice`).
BORDERLINE_SE = 5.0


def param_spec(name: str) -> str:
    """Number format of a parameter from the unit in its name (without the ':FILE' suffix)."""
    base = name.split(":")[0]
    return next((spec for suffix, spec in _SPECS if base.endswith(suffix)), ".4g")


def truth_of(fit, name: str):
    """The value the data were simulated with (the files' metadata), or None."""
    base, _, tag = name.partition(":")
    key = _TRUTH_KEYS.get(base, "truth_" + base)
    for d in fit.datasets:
        if (not tag or d.tag == tag) and key in (d.metadata or {}):
            try:
                return float(d.metadata[key])
            except ValueError:
                return None
    return None


def _names(items) -> str:
    return ", ".join(items)


def _se_tau(tau, n_steps: int, walkers: int) -> float:
    """Of an integrated autocorrelation time estimated with a window of 5 tau on a chain of n_steps steps,
    averaged over the walkers (Sokal 1997): tau sqrt(2 (2 x 5 tau + 1) / (n_steps walkers))."""
    tau = float(tau)
    if not math.isfinite(tau) or tau <= 0:
        return math.nan
    return tau * math.sqrt(2.0 * (10.0 * tau + 1.0) / (n_steps * walkers))


def _describe_data(d) -> str:
    if d.kind == "profile":
        teeth = sorted({int(t) for t in np.asarray(d.tooth).tolist()})
        flanks = [w for s, w in ((1, "right"), (-1, "left")) if s in set(np.asarray(d.flank).tolist())]
        phi = np.degrees(np.asarray(d.phi, float))
        return (f"teeth {', '.join(map(str, teeth))}; {' and '.join(flanks)} flank{'s' * (len(flanks) > 1)}; phi "
                f"{num(phi.min(), '.1f')} .. {num(phi.max(), '.1f')} deg")
    torque = np.asarray(d.torque, float) / NMM_PER_NM
    return f"output torque {num(torque.min(), '.2f')} .. {num(torque.max(), '.2f')} N*m, input locked"


def _data_blocks(rec) -> list:
    fit, r = rec.fit, rec.fit.record
    noise = r["noise_model"] + (f" (nu = {toml_value(r['student_dof'])})" if r.get("student_dof") else "")
    rows = [[Path(d["path"]).name, d["kind"], str(d["points"]), d["tag"], _describe_data(ds)]
            for d, ds in zip(r["data"], fit.datasets)]
    return [
        ("h", 2, "Identification of the as-ground modification"),
        ("p", f"The modification as ground, identified from measured data (issue 4): the posterior of its "
              f"parameters given the data files below, with a {noise} noise model, by a multi-start MAP search "
              f"(nlopt, {r.get('map_starts') or '-'} starts) and emcee's ensemble sampler started in a small "
              f"ball around the MAP point. Each file brings its own nuisances, named NAME:FILE. The chains are "
              f"drawn under Sampler and diagnostics, the pairs of parameters and the priors against the posteriors "
              f"under Parameters, the posterior predictive band and the residuals under Fit to the data."),
        ("table", ["file", "kind", "points", "tag", "holds"], rows),
    ]


def _length_in_tau(d) -> tuple[float, float]:
    """(chain length / tau_max, its standard error) of the fit record's diagnostics ``d``."""
    tau = np.asarray(d["tau"], float)
    if not np.isfinite(tau).any():
        return math.nan, math.nan
    top = float(np.nanmax(tau))
    if top <= 0:
        return math.nan, math.nan
    ratio = d["n_steps"] / top
    return ratio, ratio * _se_tau(top, d["n_steps"], d["n_walkers"]) / top


def chain_statuses(rec) -> tuple[str, set[str]]:
    """The fit's status (converged, tentative, unreliable) and every status a rerun may reach (the alternatives
    of :func:`choice`, for the report's verdict line)."""
    d = rec.fit.record["diagnostics"]
    return d["status"], _statuses(d["status"], *_length_in_tau(d))


def _statuses(status: str, ratio: float, ratio_se: float) -> set[str]:
    """The statuses a rerun may reach: the chain length in tau_max units within BORDERLINE_SE errors of a
    threshold of the status rule may fall on its other side."""
    options = {status}
    if not math.isfinite(ratio_se):
        return options
    low, high = ratio - BORDERLINE_SE * ratio_se, ratio + BORDERLINE_SE * ratio_se
    if status != "converged" and low < TENTATIVE_TAUS <= high:
        options |= {"unreliable", "tentative"}
    if low < CONVERGED_TAUS <= high:
        options |= {"tentative", "converged"}
    return options


_MEANINGS = {"tentative": "means and quantiles are usable, their sds and the tails are uncertain",
             "unreliable": "they may still hold the start of the chain and can be far from the posterior"}


def _status_text(rec, d, ratio: str, statuses: set[str]) -> str:
    steps, status = rec.study.inference.steps, d["status"]
    if status == "converged":
        return (f"The chain is converged: {ratio} tau_max long, tau stable and acceptance "
                f"{num(d['acceptance'], '.3f')}.")
    if d["n_steps"] < steps:
        cap = (f"The run stopped at its step cap of {d['n_steps']} steps, below the study's [inference] steps = "
               f"{steps}" + (f" (--fast runs stop at {FAST_FIT_STEPS} steps)" if d["n_steps"] == FAST_FIT_STEPS
                             else "") + "; run without --fast, or topomod fit with more --steps, to converge.")
    else:
        cap = f"The run reached the study's step cap, [inference] steps = {steps}; raise it to converge."
    others = statuses - {"converged"}
    word = choice(status, others)
    meaning = choice(_MEANINGS[status], {_MEANINGS[o] for o in others})
    return (f"This chain is NOT converged (status '{word}'): it is {ratio} tau_max long. {cap} "
            f"Read the posterior numbers below as indicative only: {meaning}.")


def _sampler_blocks(rec) -> list:
    fit, r = rec.fit, rec.fit.record
    d, names = r["diagnostics"], list(fit.names)
    n, walkers = d["n_steps"], d["n_walkers"]
    tau, ess = np.asarray(d["tau"], float), np.asarray(d["ess"], float)
    tau_se = np.array([_se_tau(t, n, walkers) for t in tau])
    k = int(np.nanargmax(tau)) if np.isfinite(tau).any() else 0
    j = int(np.nanargmin(tau)) if np.isfinite(tau).any() else 0
    ratio, ratio_se = _length_in_tau(d)
    best = float(np.max(fit.result.log_prob))
    # burn = int(2 tau_max) (at most n/2), thin = int(tau_min / 2), samples = walkers (n - burn) / thin
    burn_se = 0.0 if d["burn"] >= n // 2 else 2.0 * tau_se[k]
    thin_se = 0.5 * tau_se[j]
    count = fit.result.samples.shape[0]
    count_se = math.hypot(walkers * burn_se / d["thin"], count * thin_se / d["thin"])
    acceptance_se = math.sqrt(d["acceptance"] * (1.0 - d["acceptance"]) * max(tau[k], 1.0) / (n * walkers)) \
        if np.isfinite(tau[k]) else None
    near_max = [names[i] for i in range(len(names)) if tau[i] + BORDERLINE_SE * tau_se[i] >= tau[k]] if names else []
    text_ratio = estimate(ratio, ratio_se, ".1f")
    statuses = _statuses(d["status"], ratio, ratio_se)
    rows = [["walkers", str(walkers)],
            ["steps run", f"{n} (study's cap {rec.study.inference.steps}, checks every "
                          f"{rec.study.inference.check_every} steps)"],
            ["seed", str(r["seed"])],
            ["burn-in", f"{estimate(d['burn'], burn_se, integer=True)} steps (2 tau_max, at most half the chain)"],
            ["thinning", f"every {estimate(d['thin'], thin_se, integer=True)} steps (tau_min / 2)"],
            ["posterior samples", f"{estimate(count, count_se, integer=True)} (after burn-in and thinning)"],
            ["mean acceptance", estimate(d["acceptance"], acceptance_se, ".3f")],
            ["tau_max", f"{estimate(tau[k], tau_se[k], '.1f')} steps "
                        f"({choice(names[k], near_max) if names else '-'})"],
            ["chain length / tau_max", text_ratio],
            ["status", choice(d["status"], statuses)],
            ["log posterior at the MAP point", estimate(r["map_log_posterior"], MAP_LOG_POSTERIOR_SE, ".2f")],
            ["best log posterior in the chain", estimate(best, BEST_LOG_POSTERIOR_SE, ".2f")]]
    blocks = [
        ("h", 3, "Sampler and diagnostics"),
        ("table", ["item", "value"], rows),
        ("p", f"Status rule: converged when the chain is at least {CONVERGED_TAUS:g} tau_max long, every "
              f"integrated autocorrelation time tau changed by less than {100 * TAU_CHANGE:g} % since the previous "
              f"check and the mean acceptance is in [{ACCEPTANCE[0]:g}, {ACCEPTANCE[1]:g}]; tentative when it is "
              f"at least {TENTATIVE_TAUS:g} tau_max long; unreliable otherwise."),
        ("p", _status_text(rec, d, text_ratio, statuses)),
    ]
    if best > r["map_log_posterior"] + MAP_GAP:
        blocks.append(("p", f"The best log posterior in the chain, {estimate(best, BEST_LOG_POSTERIOR_SE, '.2f')}, is "
                            f"{estimate(best - r['map_log_posterior'], BEST_LOG_POSTERIOR_SE, '.2f')} above the MAP "
                            f"point's: the MAP search did not find the mode. The MAP column below is not the "
                            f"posterior mode, and the walkers started away from it (the log-posterior panel of "
                            f"the chains' figure)."))
    blocks.append(("table", ["parameter", "tau [steps]", "chain / tau", "effective samples"],
                   [[name, estimate(t, se, ".1f"), estimate(n / t if t > 0 else None, n * se / t ** 2 if t > 0 else None,
                                                    ".1f"), estimate(e, e * se / t if t > 0 else None, ".0f")]
                    for name, t, se, e in zip(names, tau, tau_se, ess)]))
    return blocks + [("figure", "fit_traces.png")]


def _informed(p) -> str:
    if p.get("fixed"):
        return "fixed"
    if p.get("from"):
        return "no (prior)"
    return "yes" if p.get("informed") else "no"


def _parameter_errors(rec) -> dict[str, tuple[int, float]]:
    """Per parameter name: the effective sample count behind its summary and the sd of that summary's draws
    (sampled: the chain's ESS; prior-only: the prior summary's independent draws; fixed: none)."""
    fit, r = rec.fit, rec.fit.record
    ess = dict(zip(fit.names, r["diagnostics"]["ess"]))
    out = {}
    for name, p in r["parameters"].items():
        if p.get("fixed"):
            continue
        if name in ess and math.isfinite(ess[name]):
            out[name] = (float(ess[name]), p.get("sd"))
        elif p.get("from"):
            out[name] = (float(PRIOR_SUMMARY_DRAWS), p["prior"]["sd"])
    return out


def _parameter_blocks(rec) -> list:
    fit, r = rec.fit, rec.fit.record
    params, map_ = r["parameters"], r["map"]
    truths = {n: truth_of(fit, n) for n in params}
    shown = any(v is not None for v in truths.values())
    errors = _parameter_errors(rec)
    rows, ratio_se, quantile_se = [], {}, {}
    for name, p in params.items():
        spec, prior = param_spec(name), p["prior"]
        n_eff, sd = errors.get(name, (None, None))
        ratio = None if p.get("fixed") or not prior["sd"] else p.get("sd", 0.0) / prior["sd"]
        ratio_se[name] = None if ratio is None or n_eff is None else ratio / math.sqrt(2.0 * n_eff)
        quantile_se[name] = {k: se_quantile(sd, q, n_eff) for k, q in (("q05", 0.05), ("q50", 0.5), ("q95", 0.95))}
        row = [name, prior["describe"], estimate(p.get("mean"), se_mean(sd, n_eff), spec),
               estimate(p.get("sd"), se_sd(sd, n_eff), spec), *(estimate(p.get(k), quantile_se[name][k], spec)
                                                              for k in ("q05", "q50", "q95")),
               estimate(map_.get(name), MAP_SE_SD * p["sd"] if p.get("sd") else None, spec),
               estimate(ratio, ratio_se[name], ".3f"), _informed_cell(p, ratio, ratio_se[name])]
        rows.append(row + ([num(truths[name], spec)] if shown else []))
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
    near = [n for n in free if _near_threshold(params[n]["sd"] / params[n]["prior"]["sd"]
                                               if params[n]["prior"]["sd"] else None, ratio_se[n], PRIOR_ONLY_RATIO)]

    def taught(names):
        return (f"The data taught (almost) nothing about {_names(names)} (posterior sd >= {PRIOR_ONLY_RATIO:g} "
                f"prior sd): read their rows as the prior." if names else
                f"The data inform every sampled parameter (posterior sd < {PRIOR_ONLY_RATIO:g} prior sd).")

    blocks.append(("p", set_choice(taught, blind, near, free)))
    blocks += _combination_blocks(r)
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
        edge = [n for n in checked
                if any(_near_threshold(params[n][k], quantile_se[n][k], truths[n]) for k in ("q05", "q95"))]

        def covered(names):
            outside = [n for n in checked if n not in names]
            return (f"The data files were simulated (topomod simulate); 'truth' is the value in their metadata. "
                    f"{len(names)} of {len(checked)} sampled parameters have their truth inside the 5 .. 95 % "
                    f"interval" + (f"; outside: {_names(outside)}." if outside else "."))

        blocks.append(("p", set_choice(covered, inside, edge, checked)))
    return blocks + [("figure", "fit_corner.png"), ("figure", "fit_priors.png")]


def _combination_blocks(r) -> list:
    """The combinations the data fix while their split is left to the priors (fit record 'combinations'); none:
    nothing is said (every direction the data fix is then a parameter the table above shows as informed)."""
    found = r.get("combinations") or []
    if not found:
        return []
    return [("p", f"Only a combination is identified (docs/inference.md section 9): the posterior sd of each "
                  f"combination below is under {COMBINATION_RATIO:g} x its prior sd (from {PRIOR_SUMMARY_DRAWS} "
                  f"prior draws), the split between its parts is not; the combinations are the principal "
                  f"directions of the posterior covariance in prior-standardised units, weights in the units of "
                  f"the names, mean +- sd:"),
            ("list", [statement(c, lambda v, se: estimate(v, se, ".4g")) for c in found])]


def _near_threshold(value, se, threshold) -> bool:
    """An estimate within BORDERLINE_SE standard errors of ``threshold``: a rerun may put it on either side."""
    return (value is not None and se is not None and math.isfinite(se)
            and abs(float(value) - threshold) <= BORDERLINE_SE * se)


def _informed_cell(p, ratio, se) -> str:
    word = _informed(p)
    if word in ("yes", "no") and _near_threshold(ratio, se, PRIOR_ONLY_RATIO):
        return choice(word, {"yes", "no"})
    return word


def _derived_blocks(rec) -> list:
    r, st = rec.fit.record, rec.study
    der = r["derived"]
    ess = [e for e in r["diagnostics"]["ess"] if math.isfinite(e)]

    def cells(key, spec):
        d = der[key]
        n_eff = min([d["draws"], *ess]) if d["draws"] else None
        return [estimate(d.get("mean"), se_mean(d.get("sd"), n_eff), spec), estimate(d.get("sd"), se_sd(d.get("sd"), n_eff), spec),
                *(estimate(d.get(k), se_quantile(d.get("sd"), q, n_eff), spec)
                  for k, q in (("q05", 0.05), ("q50", 0.5), ("q95", 0.95))), _draws(d["draws"])]

    rows = [[key, words, unit, num(rec.summary.get(key), spec), *cells(key, spec)]
            for key, words, unit, spec in _DERIVED if key in der]
    draws = max((der[key]["draws"] for key, *_ in _DERIVED if key in der), default=0)
    p = der.get("interference_probability")
    notes = list(r.get("notes") or [])
    return [
        ("h", 3, "Notes of the fit"),
        ("list", notes) if notes else ("p", "The fit record has no notes."),
        ("h", 3, "Derived outputs"),
        ("p", f"The stage model over {_draws(draws)} posterior draws (without interference) at the study's disc "
              f"torque T_c = {num(st.load.disc_torque / NMM_PER_NM, '.2f')} N*m, crank phase 0, the "
              f"'{st.options.clearance_model}' clearance model; 'nominal' is the study's design (Key results)."),
        ("table", ["output", "meaning", "unit", "nominal", "mean", "sd", "5 %", "50 %", "95 %", "draws"], rows),
        ("p", f"Probability that the disc interferes with the pins over the posterior draws: "
              f"{'-' if p is None else estimate(100.0 * p, 100.0 * se_proportion(p, DERIVED_DRAWS), '.3f') + ' %'}."),
    ]


def _draws(k: int) -> str:
    """The posterior draws without interference, of DERIVED_DRAWS: a count with its binomial error."""
    return estimate(k, DERIVED_DRAWS * se_proportion(1.0 - k / DERIVED_DRAWS, DERIVED_DRAWS), integer=True)


def inference_blocks(rec) -> list:
    """The identification section (blocks of :func:`topomod.study.report.render._blocks`); [] without a fit."""
    if getattr(rec, "fit", None) is None:
        return []
    return (_data_blocks(rec) + _sampler_blocks(rec) + _parameter_blocks(rec) + _fit_to_data_blocks(rec)
            + _derived_blocks(rec))


def _fit_to_data_blocks(rec) -> list:
    blocks = [
        ("h", 3, "Fit to the data"),
        ("p", "The posterior predictive band over every data file and flank, and the data minus the posterior "
              "median prediction: a model that fits leaves residuals without a trend in phi (or torque), mostly "
              "within the +-2 noise-scale lines."),
        ("figure", "fit_predictive.png"),
        ("figure", "fit_residuals.png"),
    ]
    suspects = rec.fit.record.get("suspects") or []
    if suspects:  # listed only when there are any: the shipped seed set has none
        blocks += [
            ("p", f"Suspect points: {len(suspects)} data point(s) more than {SUSPECT_RESIDUAL:g} robust noise scales "
                  f"(1.4826 x the median absolute deviation of the file's residuals) from the posterior median "
                  f"prediction. Check them on the machine; the {rec.fit.record['noise_model']} noise model "
                  + ("inflates its noise scale to absorb them." if rec.fit.record["noise_model"] == "gaussian"
                     else "down-weights them.")),
            ("table", ["file", "row", "point", "residual", "standardised"],
             [[s["data"], str(s["row"]),
               (f"tooth {s['tooth']}, {s['flank']}, phi {s['phi_deg']:.2f} deg" if "tooth" in s
                else f"torque {s['torque_Nm']:.4g} N*m"),
               (f"{s['residual_um']:.2f} um" if "residual_um" in s else f"{s['residual_arcsec']:.2f} arcsec"),
               f"{s['standardised']:.1f}"] for s in suspects]),
        ]
    return blocks
