"""The tolerance-study sections of the report (issue 3), as blocks for :mod:`topomod.study.report.render`.

:func:`tolerance_blocks` gives the sections when ``records.tolerance`` is not None (and nothing
otherwise): settings and tolerances, output distributions, violation probabilities (plain and
quasi Monte Carlo), Sobol indices, the regression contribution table, the allocation and the
estimate against the sample count.  The blocks are those of :func:`topomod.study.report.render._blocks`, so the
Markdown and the HTML show the same content; numbers have a fixed format per quantity (arcmin 4
decimals, um 3, N 2, MPa 1, probabilities in % with 3, indices and shares 3).  Every number is
read from the records; the only fixed text about the study is :data:`WIDTH_SOURCES`.
:func:`tolerance_tables` gives the same records as full-precision tables (tables/*.csv).
"""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from topomod.study.report.figures import output_label, tolerance_outputs
from topomod.study.studyfile.tolerances import SENSED_OUTPUTS, TORQUE_SENSES
from topomod.study.tolerance.allocation import PATH_RTOL as ALLOCATION_PATH_RTOL
from topomod.study.report.numbers import choice, estimate, num, se_mean, se_proportion, se_quantile, se_sd, toml_value

__all__ = ["WIDTH_SOURCES", "tolerance_blocks", "tolerance_tables", "tolerance_json"]

#: Where the widths of a study come from, by study name, when no override changes a tolerance
#: (the study file's comments are not in the records).
WIDTH_SOURCES = {"seed": "SPEC section 5 typical column"}

_METHODS = {"mc": "plain Monte Carlo (one seeded stream per chunk)",
            "qmc": "quasi Monte Carlo (one scrambled Sobol sequence)"}
_PER = {"pin": "each pin its own", "tooth": "each tooth its own", "all": "one value for the stage"}
_SPECS = {"arcmin": ".4f", "arcsec": ".2f", "um": ".3f", "N": ".2f", "MPa": ".1f", "N*m/arcmin": ".1f", "-": ".2f"}


def _spec(output: str) -> str:
    return _SPECS.get(output_label(output)[1], ".3f")


def _pct(p, se=None) -> str:
    """A probability in %; an estimate with its standard error ``se`` (a fraction) when given."""
    text = estimate(None if p is None else 100.0 * p, None if se is None else 100.0 * se, ".3f")
    return "-" if text == "-" else f"{text} %"


def _interval(pair, se=None) -> str:
    """An interval of a probability in %, each bound an estimate with the standard error ``se``."""
    if pair is None:
        return "-"
    low, high = (estimate(100.0 * x, None if se is None else 100.0 * se, ".3f") for x in pair)
    return f"{low} .. {high} %"


def _count(k, n) -> str:
    """A count of k of n Monte Carlo samples, as an estimate with its binomial standard error."""
    return estimate(k, n * se_proportion(k / n, n) if n else None, integer=True)


def _proportion(record) -> tuple:
    """Count, p and interval cells of a violation record {violations, samples, p, interval}."""
    n = record["samples"]
    se = se_proportion(record["p"], n)
    return (f"{_count(record['violations'], n)} / {n}", _pct(record["p"], se), _interval(record["interval"], se))


def _limit(req) -> str:
    """The limit of a requirement, with the torque sense it reads for an output of one value per sense."""
    sense = "" if req.output not in SENSED_OUTPUTS else \
        f" ({'worse of both senses' if req.torque_sense == TORQUE_SENSES[0] else req.torque_sense})"
    return f"{'<=' if req.sense == 'max' else '>='} {req.limit:g}{sense}"


def _sources(st) -> str:
    changed = any(o.split("=", 1)[0].strip().startswith("tolerances.") for o in st.overrides)
    source = None if changed else WIDTH_SOURCES.get(st.name)
    return source or "the study file's [tolerances] tables" + (" and the overrides" if changed else "")


def _drawn(t) -> str:
    f = t.factor
    if t.distribution == "normal":
        return f"mean {num(t.mean / f, '.3f')}, sigma {num(t.sigma / f, '.4f')} (width = 3 sigma)"
    if t.distribution == "uniform":
        return f"{num(t.low / f, '.3f')} .. {num(t.high / f, '.3f')} (width = half the range)"
    return (f"mean {num(t.mean / f, '.3f')}, sigma {num(t.sigma / f, '.4f')}, truncated to "
            f"{num(t.low / f, '.3f')} .. {num(t.high / f, '.3f')}")


def _index_cells(value, low, high) -> tuple[str, str]:
    """A Sobol index and its bootstrap interval; the standard error of both from the interval's width
    (a 95 % percentile interval spans about 2 x 1.96 standard errors)."""
    se = (float(high) - float(low)) / (2.0 * 1.96) if low is not None and high is not None else None
    return estimate(value, se, ".3f"), f"{estimate(low, se, '.3f')} .. {estimate(high, se, '.3f')}"


def _noisy(k: int) -> str:
    """A count of noisy estimates (wide intervals, indices outside [0, 1]): itself an estimate, with the
    Poisson error sqrt(k)."""
    return estimate(k, math.sqrt(max(k, 1)), integer=True)


def _se_share(share, n) -> float:
    """Of a share of explained variance, as of a squared correlation r^2 (delta method): 2 r (1 - r^2) / sqrt(n),
    with r^2 at least 1/n so that a share of zero still has an error."""
    if not n or share is None or not math.isfinite(share):
        return math.nan
    r2 = min(max(float(share), 1.0 / n), 1.0)
    return 2.0 * math.sqrt(r2) * max(1.0 - r2, 1.0 / n) / math.sqrt(n)


# -- sections -------------------------------------------------------------------------------

def _settings_blocks(rec) -> list:
    st, s = rec.study, rec.tolerance.summary
    q = None if rec.tolerance_qmc is None else rec.tolerance_qmc.summary
    gear = st.gear
    periods = int(gear.pins) * (int(gear.teeth) if s["phase_span"] == "output turn" else 1)
    span = periods * 360.0 / int(gear.pins)
    stop = ("none" if s.get("stop_halfwidth") is None else
            f"stop when P(any violation) is known to +-{_pct(s['stop_halfwidth'])}; "
            + ("stopped early" if s["stopped_early"] else "not reached"))
    model = s["clearance_model"]
    nominal = st.options.clearance_model
    rows = [
        ["samples", f"{s['samples']} (requested {s['samples_requested']})"],
        ["method", _METHODS.get(s["method"], s["method"])],
        ["crank phases K per sample", f"{s['phases']} over one {s['phase_span']} ({span:g} deg = {periods} mesh "
                                      f"periods 360/z_p): psi_k = (2 pi/z_p)(floor(k N/K) + (k + 1/2)/K), "
                                      f"N = {periods}"],
        ["phases psi_k [deg]", ", ".join(num(p, ".4f") for p in s["phases_deg"])],
        ["clearance model", model + ("" if model == nominal else
                                     f" ([monte_carlo] clearance_model; the nominal results use '{nominal}')")],
        ["interval of a probability", s["interval"]],
        ["seed", str(s["seed"])],
        ["chunk size", f"{s['chunk']} samples"],
        ["executor", s["executor"]],
        ["stopping rule", stop]]
    if s.get("discs", 1) == 2:  # the one-disc row is left out: the seed study's report stays as it was
        rows.append(["discs per sample", "two discs ([monte_carlo] discs = 2): disc A at psi_k and disc B at "
                                         "psi_k + pi on the shared pins, each with its own profile, pitch and "
                                         "modification errors; the output torque split between them as computed "
                                         "(model/reducer.py)"])
    if "sobol_samples" in s:
        groups = len(st.tolerances.groups)
        rows.append(["Sobol design", f"{s['sobol_samples']} rows of a scrambled Sobol pick-freeze design, "
                                     f"(2 + {groups}) x {s['sobol_samples']} = {(2 + groups) * s['sobol_samples']} "
                                     f"samples at the K phases"])
    if q is not None:
        rows.append(["quasi Monte Carlo run", f"{q['samples']} samples (requested {q['samples_requested']}), "
                                              f"{_METHODS.get(q['method'], q['method'])}, seed {q['seed']}, "
                                              f"K = {q['phases']}"])
    tols = [[t.name, t.distribution, _PER.get(t.per, t.per), num(t.width(), ".3f"), t.unit, _drawn(t)]
            for t in st.tolerances.tolerances]
    if (a := s.get("as_ground")) is not None:
        tols.append([a["group"], "posterior rows", "one row for the stage", "-", "-",
                     f"one of the {a['posterior_rows']} rows of the fit's posterior (see As-ground disc)"])
    joint = [label for label, members in st.tolerances.groups if len(members) > 1]
    return [
        ("h", 2, "Tolerance study"),
        ("p", f"Manufacturing and assembly errors propagated by Monte Carlo (issue 3). Widths: {_sources(st)}; "
              f"a normal width is 3 sigma, a uniform one half the range, in the file's unit."),
        ("table", ["item", "value"], rows),
        ("table", ["error", "distribution", "per", "width", "unit", "drawn as"], tols),
        ("p", "Correlated errors share a group in the Sobol and contribution tables: " + ", ".join(joint) + "."
              if joint else "The errors are independent: one group each in the Sobol and contribution tables."),
        ("p", f"Each sample draws every error once and is evaluated at the K = {s['phases']} crank phases above; "
              f"it keeps its worst case over them (the largest value of every output, the smallest number of teeth "
              f"in contact). A sample in which the disc interferes with the pins at any phase has no load results: "
              f"interference counts as a violation of every requirement and the sample is excluded from the output "
              f"statistics."),
    ]


def _as_ground_blocks(rec) -> list:
    """The as-ground disc (issue 9 item 5): which fit, its posterior, the predicted outputs and the share of their
    spread due to identification uncertainty; [] without an as-ground modification."""
    s = rec.tolerance.summary
    a = s.get("as_ground")
    if a is None:
        return []
    params = [[name, num(p["mean"], ".5g"), num(p["sd"], ".3g")] for name, p in a["parameters"].items()]
    share = a["identification_share"] or {}
    rows = []
    for name, o in a["predicted"].items():
        spec, n = _spec(name), o["n"]
        binned = 0.0 if o["exact_percentiles"] else o["resolution"]
        g = share.get(name)
        total, interval = _index_cells(g["total_order"], g["total_low"], g["total_high"]) if g else ("-", "-")
        rows.append([name, output_label(name)[1], estimate(o["mean"], se_mean(o["sd"], n), spec),
                     estimate(o["sd"], se_sd(o["sd"], n), spec),
                     *(estimate(o[k], se_quantile(o["sd"], q, n) + binned, spec) for k, q in (("p05", 0.05),
                                                                                             ("p95", 0.95))),
                     total, interval])
    others = len(rec.study.tolerances.tolerances)
    return [
        ("h", 3, "As-ground disc"),
        ("p", f"The nominal modification is replaced in every sample by one row of the posterior samples of the fit "
              f"file {Path(a['path']).name} (sha256 {a['sha256']}; study '{a['fit_study']}', status {a['status']}, "
              f"{a['posterior_rows']} rows), chosen by the sample's own uniform draw, so the rotation, the clearances "
              f"and the exponent come jointly from one posterior draw and keep its correlations"
              + (f"; the {others} tolerances above are drawn with it" if others else "; no other tolerance") + ". "
              "Posterior of the as-ground modification (mean and sd of the rows, in the units of the names):"),
        ("table", ["parameter", "posterior mean", "posterior sd"], params),
        ("p", "Predicted outputs of the as-ground disc with the study's other tolerances (worst case over the K "
              "phases; the statistics of the output distributions below) and the share of their spread due to identification uncertainty: the Sobol "
              f"total-order index of the group '{a['group']}' with its bootstrap interval"
              + ("." if share else " (not computed: no Sobol indices in this run).")),
        ("table", ["output", "unit", "mean", "sd", "p05", "p95", "identification share (total order)",
                   "interval"], rows),
    ]


def _distribution_blocks(rec) -> list:
    s, reqs = rec.tolerance.summary, {r.key: r for r in rec.study.requirements}
    out = s["outputs"]
    rows = []
    for name, o in out.items():
        spec, unit, n = _spec(name), output_label(name)[1], o["n"]
        how = "exact" if o["exact_percentiles"] else f"histogram, +-{num(o['resolution'], '.3g')} {unit}"
        binned = 0.0 if o["exact_percentiles"] else o["resolution"]
        quantiles = [estimate(o[k], se_quantile(o["sd"], q, n) + binned, spec)
                     for k, q in (("p01", 0.01), ("p50", 0.5), ("p99", 0.99))]
        rows.append([name, unit, _limit(reqs[name]) if name in reqs else "-", num(rec.summary.get(name), spec),
                     estimate(o["mean"], se_mean(o["sd"], n), spec), estimate(o["sd"], se_sd(o["sd"], n), spec),
                     *quantiles, _count(n, s["samples"]), how])
    total = s["samples"]
    interfering = [_count(k, total) for k in sorted({o["n_nan"] for o in out.values()})]
    n_ok = [_count(k, total) for k in sorted({o["n"] for o in out.values()})]
    return [
        ("h", 3, "Output distributions"),
        ("p", f"Worst case over the K phases of each of the {s['samples']} samples; n counts the samples without "
              f"interference ({', '.join(map(str, n_ok))}; {', '.join(map(str, interfering))} interfering samples "
              f"left out). Percentiles 'exact' are numpy's linear interpolation of every value; 'histogram' ones "
              f"come from the streaming histogram, within the stated bin width. 'nominal' is the design without "
              f"errors at psi = 0 with the '{rec.study.options.clearance_model}' clearance model (Key results), "
              f"not a worst case over phases. The loads and the torsional stiffness are solved for both senses of "
              f"torque: '_clockwise' (+T_c, right flank) and '_counterclockwise' (-T_c, left flank) each over the "
              f"phases, the unsuffixed output the worse of the two (a requirement reads it unless it names a sense). "
              + (f"transmission_error_arcsec is the peak-to-peak over the K = {s['phases']} phases of the loaded "
                 f"output angle at T_c (not the kinematic one): {s['phases']} phases over one {s['phase_span']} "
                 f"sample the period the errors need only coarsely, so it is a lower bound of the peak-to-peak over "
                 f"the whole period (the Transmission error section samples it densely for a few designs; 0 at "
                 f"K = 1), and its 'nominal' value is the dense one over a mesh period. "
                 if "transmission_error_arcsec" in out else "")
              + "The figure below shows the distributions with the requirement limits."),
        ("table", ["output", "unit", "requirement", "nominal", "mean", "sd", "p01", "p50", "p99", "n",
                   "percentiles"], rows),
        ("figure", "tolerance_histograms.png"),
    ]


def _violation_blocks(rec) -> list:
    s = rec.tolerance.summary
    q = None if rec.tolerance_qmc is None else rec.tolerance_qmc.summary
    reqs = {r.output: r for r in rec.study.requirements}

    def cells(record):
        return ["-", "-", "-"] if record is None else list(_proportion(record))

    events = [(name, _limit(req), lambda summ, n=name: summ["requirements"].get(n)) for name, req in reqs.items()]
    events += [("interference", "-", lambda summ: summ["interference"]),
               ("any (at least one requirement, interference included)", "-", lambda summ: summ["any_violation"])]
    rows = [[event, limit, *cells(pick(s)), *(cells(pick(q)) if q is not None else [])]
            for event, limit, pick in events]
    head = ["event", "limit", "MC violations", "MC p", "MC interval"]
    if q is not None:
        head += ["QMC violations", "QMC p", "QMC interval"]
    return [
        ("h", 3, "Violation probabilities"),
        ("p", f"P(violation) of every requirement, of interference and of at least one requirement, with the "
              f"{s['interval']} interval: the plain Monte Carlo run (MC)"
              + (" beside the same study on scrambled Sobol points (QMC; its interval treats the points as "
                 "independent)" if q is not None else "") + ". An interfering sample violates every requirement."),
        ("table", head, rows),
    ]


def _sobol_blocks(rec) -> list:
    tol = rec.tolerance
    if tol.sobol is None:
        return []
    outputs = tolerance_outputs(rec, required_only=True)
    table = tol.sobol[tol.sobol.output.isin(outputs)]
    rows = [[r.output, r.group, *_index_cells(r.first_order, r.first_low, r.first_high),
             *_index_cells(r.total_order, r.total_low, r.total_high), _count(r.n_used, tol.summary["sobol_samples"])]
            for r in table.itertuples()]
    first = table[["first_order", "first_low", "first_high"]].astype(float)
    wide = int(((first.first_high - first.first_low) > 1.0).sum())
    outside = int(((first.first_order < 0.0) | (first.first_order > 1.0)).sum())
    blocks = [
        ("h", 3, "Sobol indices"),
        ("p", f"First-order (Saltelli 2010) and total-order (Jansen 1999) indices of each tolerance group by "
              f"pick-freeze on {tol.summary['sobol_samples']} rows (samples with interference dropped: n used), "
              f"with percentile-bootstrap intervals, for "
              + ("the outputs with a requirement" if rec.study.requirements else "the main outputs")
              + "; every output is in tables/sobol.csv. The figure below draws the total order with its interval, and the "
              "first order only where its interval lies above 0."),
        ("table", ["output", "tolerance", "first order", "first-order interval", "total order",
                   "total-order interval", "n used"], rows),
    ]
    if wide or outside:
        blocks.append(("p", f"With {tol.summary['sobol_samples']} rows the first-order indices are not resolved: "
                            f"{_noisy(wide)} of {len(table)} first-order intervals are wider than 1 and {_noisy(outside)} estimates "
                            f"fall outside [0, 1]. Read the total-order indices, or raise sobol_samples."))
    return blocks + [("figure", "sobol.png")]


def _contribution_blocks(rec) -> list:
    c = rec.tolerance.contributions
    if c is None or not len(c):
        return []
    outputs = [n for n in tolerance_outputs(rec) if n in set(c.output)]
    groups = list(dict.fromkeys(c.group))
    share = c.pivot(index="group", columns="output", values="share")
    first = c.groupby("output", sort=False).first()
    used = {n: int(first.loc[n, "samples"]) for n in outputs}
    rows = [[g, *(estimate(share.loc[g, n], _se_share(share.loc[g, n], used[n]), ".3f") for n in outputs)]
            for g in groups]
    rows.append(["R^2 of the regression",
                 *(estimate(first.loc[n, "r2"], _se_share(first.loc[n, "r2"], used[n]), ".3f") for n in outputs)])
    rows.append(["samples", *(_count(used[n], rec.tolerance.summary["samples"]) for n in outputs)])
    # pins whose clearance after take-up is below 1 nm: tied (the seed: the working segment)
    tied = [int(p) for p, x in zip(rec.summary["pins"], rec.summary["clearance_um"]) if x is not None and abs(x) < 1e-3]
    where = (f" (as in this design: pins {tied[0]}..{tied[-1]}, {len(tied)} working pins, at zero clearance after "
             f"take-up)" if len(tied) > 1 else "")
    blocks = [
        ("h", 3, "Contribution table"),
        ("p", f"A linearisation at the nominal point is not defined where working pins tie{where}: the worst case "
              f"over pins has no derivative there. The shares therefore come from a linear regression of each "
              f"output on the error values of the Monte Carlo sample (samples without interference): the share of "
              f"the output's variance each group explains, and R^2 of the whole regression. A low R^2 means the "
              f"output is far from linear in the errors; a share near zero does not exclude a non-linear "
              f"influence (compare the Sobol total order). Every output is in tables/contributions.csv."),
        ("table", ["tolerance", *outputs], rows),
    ]
    sobol = rec.tolerance.sobol
    if sobol is not None:
        both = c.merge(sobol, on=["output", "group"])
        both = both[both.output.isin(outputs)]
        if len(both):
            gap = both.iloc[int((both.total_order - both.share).to_numpy(float).argmax())]
            total, interval = _index_cells(gap.total_order, gap.total_low, gap.total_high)
            blocks.append(("p", f"Largest gap between the two: {gap.group} on {gap.output}, regression share "
                                f"{estimate(gap.share, _se_share(gap.share, used[gap.output]), '.3f')}, Sobol total "
                                f"order {total} ({interval})."))
    return blocks


def _allocation_blocks(rec) -> list:
    a = rec.allocation
    if a is None:
        why = ("No [requirements] in the study: no allocation." if not rec.study.requirements else
               "No tolerance widths to allocate (the as-ground modification alone has none): no allocation.")
        return [("h", 3, "Tolerance allocation"), ("p", why)]
    d, opts, st = a.to_dict(), rec.study.allocation, rec.study
    reqs = {r.output: r for r in st.requirements}
    # The optimum is known to how far the optimiser's path moves with the last bits of the model (PATH_RTOL); the
    # probabilities to their binomial error; which requirement binds can change with that path.
    opt = lambda x, spec: estimate(x, ALLOCATION_PATH_RTOL * abs(x), spec)
    binding = choice(d["binding"], [r.output for r in st.requirements]) if d["binding"] else "-"
    rows = [[t["name"], t["unit"], num(t["stated"], ".3f"), num(opts.cost.get(t["name"], 1.0), ".3g"),
             opt(t["scale"], ".3f"), opt(t["allocated"], ".3f")] for t in d["tolerances"]]
    checks = [[r["output"], _limit(reqs[r["output"]]) if r["output"] in reqs else "-", _pct(r["target"]),
               _pct(r["smoothed_upper95"], se_proportion(r["smoothed_upper95"], d["samples"])),
               _pct(r["verified"], se := se_proportion(r["verified"], d["verify_samples"])),
               _pct(r["verified_upper95"], se), "yes" if r["verified"] <= r["target"] else "no"]
              for r in d["requirements"]]
    stage = d["evaluations"] * d["samples"] * d["phases"]
    reason = d.get("binding_reason") or "the largest constraint value"
    if d["feasible"]:
        verdict = f"The optimiser met every constraint (feasible); binding requirement: {binding} ({reason}). "
    else:
        verdict = (f"The optimiser did not meet every constraint (infeasible); binding requirement: "
                   f"{binding} ({reason}; the widths above are the least infeasible "
                   f"point found, not an allocation that meets the targets). ")
    above = [r["output"] for r in d["requirements"] if r["verified"] > r["target"]]
    verdict += ("Verification passed: every fresh estimate meets its target." if d["passed"] else
                f"Verification FAILED: fresh estimates above their target: {', '.join(above) or '-'}.")
    return [
        ("h", 3, "Tolerance allocation"),
        ("p", f"The cheapest widths whose violation probabilities meet their targets ({d['optimiser']}). Each "
              f"width is its stated width times a factor s_k in [{toml_value(opts.lower)}, {toml_value(opts.upper)}] (for a "
              f"bounded error at most up to its physical range); cost sum c_k / s_k^p with p = "
              f"{toml_value(opts.cost_exponent)}. Constraint: the one-sided 95 % Wilson upper bound of each smoothed "
              f"violation probability (logistic of width {toml_value(opts.smoothing)} x |limit|) at most its target, on "
              f"{d['samples']} fixed samples (scrambled Sobol, common random numbers) at K = {d['phases']} crank "
              f"phases: {d['evaluations']} evaluations of the constraints, {d['evaluations']} x {d['samples']} x "
              f"{d['phases']} = {stage} stage evaluations. The optimum is verified by a fresh plain Monte Carlo run "
              f"of {d['verify_samples']} samples at K = {d['verify_phases']} phases (the study's) with the plain "
              f"indicator. Each output is the worst case over the K phases, so it grows with K: more phases find "
              f"rarer mesh positions."),
        ("table", ["error", "unit", "stated width", "cost weight c_k", "factor s_k", "allocated width"], rows),
        ("p", f"Cost {num(d['cost_before'], '.4f')} at the stated widths, {opt(d['cost_after'], '.4f')} allocated."),
        ("table", ["requirement", "limit", "target", "smoothed 95 % bound at the optimum", "fresh estimate",
                   "fresh 95 % upper bound", "fresh meets target"], checks),
        ("p", verdict),
        ("figure", "allocation.png"),
    ]


def _convergence_blocks(rec) -> list:
    runs = [("MC", rec.tolerance.history), ("QMC", getattr(rec.tolerance_qmc, "history", None))]
    rows = [[label, str(int(r.chunk)), str(int(r.samples)), _count(r.violations, r.samples),
             _pct(r.p, se := se_proportion(r.p, r.samples)), _interval((r.low, r.high), se)]
            for label, h in runs if h is not None for r in h.itertuples()]
    blocks = [
        ("h", 3, "Estimate against sample count"),
        ("p", f"P(any violation) and its {rec.tolerance.summary['interval']} interval after each chunk of "
              f"{rec.tolerance.summary['chunk']} samples, plain and quasi Monte Carlo (the figure below, "
              f"log sample axis)."),
        ("table", ["run", "chunk", "samples", "violations", "p", "interval"], rows),
        ("figure", "convergence.png"),
    ]
    if all(h is None or len(h) <= 1 for _, h in runs):
        blocks.append(("p", f"Each run is one chunk, so each curve is one point; a run of "
                            f"{rec.study.monte_carlo.samples} samples (the study's [monte_carlo] samples, without "
                            f"--fast) gives a point per chunk."))
    return blocks


def _phase_blocks(rec) -> list:
    """The estimates against the number of crank phases K (records.phase_policy)."""
    table = getattr(rec, "phase_policy", None)
    if table is None:
        return []
    from topomod.study.tolerance.phases import settled_phases

    counts = sorted(table.phases.unique())
    study_k = rec.study.monte_carlo.phases
    shown = [q for q in table.quantity.unique() if q.startswith("P(")] + \
        [q for q in tolerance_outputs(rec, required_only=True) if q in set(table.quantity)]
    rows = []
    for q in shown:
        sub = table[table.quantity == q].set_index("phases")
        cells = [(_pct(sub.estimate[k], sub.se[k]) if sub.kind[k] == "probability"
                  else estimate(sub.estimate[k], sub.se[k], ".4g")) for k in counts]
        words, unit = output_label(q) if not q.startswith("P(") else (q, "")
        rows.append([q if q.startswith("P(") else f"mean of the worst {words} [{unit}]", *cells])
    settled = settled_phases(table)
    n = int(table.samples.max())
    verdict = (f"at K = {settled} every violation probability lies within two paired standard errors of its "
               f"value at K = {counts[-1]} (at most a few samples change their verdict)" if settled is not None else
               f"no K below {counts[-1]} comes within two paired standard errors of K = {counts[-1]} for every "
               f"requirement, so the probabilities at the study's K = {study_k} are those of K sampled phases, "
               f"below the worst case over the whole period by the rise the table shows")
    return [
        ("h", 3, "Crank phases K"),
        ("p", f"Each sample keeps its worst case over K crank phases, spread over the period the errors need "
              f"(docs/tolerance.md section 2); more phases find rarer mesh positions. One set of {n} error samples "
              f"(stream phase_policy), evaluated at every K of the sweep, with standard errors: " + verdict + ". "
              "Choose K where the curves have flattened for the requirements that matter, or read the study's "
              "probabilities as lower bounds by the rise that remains (the largest K of the sweep is itself a "
              "sample of the phases)."),
        ("table", ["quantity", *[f"K = {k}" for k in counts]], rows),
        ("figure", "phase_policy.png"),
    ]


def tolerance_blocks(rec) -> list:
    """The tolerance-study sections (blocks of :func:`topomod.study.report.render._blocks`); [] without a tolerance study."""
    if rec.tolerance is None:
        return []
    return (_settings_blocks(rec) + _as_ground_blocks(rec) + _distribution_blocks(rec) + _violation_blocks(rec) + _sobol_blocks(rec)
            + _contribution_blocks(rec) + _allocation_blocks(rec) + _convergence_blocks(rec) + _phase_blocks(rec))


# -- full-precision tables ------------------------------------------------------------------

def _violation_table(summary: dict, method: str) -> list[dict]:
    rows = [{"method": method, "event": name, "sense": r["sense"], "limit": r["limit"], **{
        k: r[k] for k in ("violations", "samples", "p")}, "low": r["interval"][0], "high": r["interval"][1]}
        for name, r in summary["requirements"].items()]
    for name in ("interference", "any_violation"):
        r = summary[name]
        rows.append({"method": method, "event": name, "sense": "", "limit": math.nan, "violations": r["violations"],
                     "samples": r["samples"], "p": r["p"], "low": r["interval"][0], "high": r["interval"][1]})
    return rows


def tolerance_tables(rec) -> dict[str, pd.DataFrame]:
    """tables/<name>.csv of the tolerance study, full precision; {} without one."""
    if rec.tolerance is None:
        return {}
    runs = [("mc", rec.tolerance)] + ([("qmc", rec.tolerance_qmc)] if rec.tolerance_qmc is not None else [])
    tables = {
        "tolerances": pd.DataFrame(rec.tolerance.summary["tolerances"]),
        "tolerance_outputs": pd.DataFrame([{"method": m, "output": name, **o} for m, r in runs
                                           for name, o in r.summary["outputs"].items()]),
        "violations": pd.DataFrame([row for m, r in runs for row in _violation_table(r.summary, m)]),
        "convergence": pd.concat([r.history.assign(method=m) for m, r in runs if r.history is not None],
                                 ignore_index=True),
    }
    if getattr(rec, "phase_policy", None) is not None:
        tables["phase_policy"] = rec.phase_policy
    if rec.tolerance.sobol is not None:
        tables["sobol"] = rec.tolerance.sobol
    if rec.tolerance.contributions is not None:
        tables["contributions"] = rec.tolerance.contributions
    if rec.allocation is not None:
        d = rec.allocation.to_dict()
        tables["allocation"] = pd.DataFrame(d["tolerances"])
        tables["allocation_requirements"] = pd.DataFrame(d["requirements"])
    return tables


def tolerance_json(rec) -> dict | None:
    """tolerance.json: both runs' summaries and the allocation record; None without a tolerance study."""
    if rec.tolerance is None:
        return None
    return {"monte_carlo": rec.tolerance.summary,
            "quasi_monte_carlo": None if rec.tolerance_qmc is None else rec.tolerance_qmc.summary,
            "allocation": None if rec.allocation is None else rec.allocation.to_dict()}
