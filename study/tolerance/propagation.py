"""The tolerance study: Monte Carlo run, violation probabilities, Sobol indices, contribution table.

:func:`run_tolerance` maps the chunk tasks of :mod:`topomod.study.tolerance.montecarlo` over an
executor (:mod:`topomod.study.tolerance.executors`), reduces them strictly in chunk order
(:mod:`topomod.study.tolerance.reduction`), so that every executor gives the same numbers bit
for bit and the stopping rule stops every executor at the same sample.
Statistics are over the non-interfering samples (NaN outputs); the interference
probability is reported beside them and counts as a violation of every
requirement.  Sobol indices use their own pick-freeze sample (``sobol_samples``
rows of a scrambled Sobol design, A and B from its two halves of columns), one
group per independent tolerance (correlated ones share a group).  The
contribution table regresses each output on the error values of the first
samples of the Monte Carlo run (at most ``REGRESSION_SAMPLES``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy.stats import qmc

from topomod import streams
from topomod.progress import reporter
from topomod.study.studyfile.asground import GROUP as ASGROUND_GROUP, OUTPUTS as ASGROUND_OUTPUTS
from topomod.study.studyfile.schema import check_value

from .executors import InProcess
from .montecarlo import CHUNK, OUTPUT_NAMES, ChunkSpec, crank_phases, evaluate_draws, model_for, run_chunk
from .sensitivity import ab_matrix, regression_contributions, sobol_indices
from .reduction import Reduction, stop_rule

__all__ = ["ToleranceResult", "run_tolerance", "REGRESSION_SAMPLES", "sobol_study"]

#: Samples of the Monte Carlo run used for the regression contribution table.
REGRESSION_SAMPLES = 16384


@dataclass
class ToleranceResult:
    """Everything the JSON and the report show of a tolerance study."""

    summary: dict
    """JSON record: settings, per output mean/sd/p01/p50/p99, violations with intervals, Sobol indices."""
    histograms: dict = field(default_factory=dict)
    """output -> (counts, edges)."""
    history: pd.DataFrame | None = None
    """Estimate of P(any violation) against the sample count, with its interval."""
    sobol: pd.DataFrame | None = None
    """Sobol indices, one row per (output, group)."""
    contributions: pd.DataFrame | None = None
    """Regression contribution table, one row per (output, group), with R^2."""


def _violations(study, chunk):
    flags = {r.output: r.violated(chunk[r.key]) for r in study.requirements}
    flags["interference"] = chunk["interference"]
    return flags


def run_tolerance(study, *, samples: int, method: str = "mc", phases: int = 8, seed: int = 0, executor=None,
                  stop_halfwidth: float | None = None, sobol_samples: int = 512, sobol: bool = True,
                  clearance_model: str | None = None, progress=None) -> ToleranceResult:
    """Propagate the study's tolerances; see the module docstring.

    ``samples`` counts model evaluations per crank phase, i.e. samples of the errors;
    a QMC run rounds it up to a power of two.  ``progress``: a :class:`topomod.progress.Reporter`
    (stages "tolerance: Monte Carlo" or "tolerance: quasi Monte Carlo", then "tolerance: Sobol indices").
    """
    tol = study.tolerances
    tooth = tol.per_tooth
    psi = crank_phases(study.gear.pins, study.gear.teeth, phases, tooth)
    requested = samples
    if method == "qmc":
        samples = 1 << max(0, math.ceil(math.log2(samples)))
    spec = ChunkSpec(study=study, method=method, seed=seed, phases=psi, samples=samples,
                     keep_inputs=min(samples, REGRESSION_SAMPLES), clearance_model=clearance_model)
    executor = executor or InProcess()
    reduction = Reduction()
    kept_x, kept_y = [], {name: [] for name in OUTPUT_NAMES}
    progress = reporter(progress)
    label = "tolerance: quasi Monte Carlo" if method == "qmc" else "tolerance: Monte Carlo"
    stopped_at = None
    not_converged = 0
    results = executor.map_ordered(run_chunk, spec, range(spec.chunks))
    try:
        with progress.stage(label, samples, unit="samples", cap=stop_halfwidth is not None) as stage:
            for index, chunk in results:
                reduction.add_chunk({"outputs": {name: chunk[name] for name in OUTPUT_NAMES},
                                     "violations": _violations(study, chunk)})
                not_converged += int(np.count_nonzero(~chunk["converged"]))
                if "inputs" in chunk:
                    kept_x.append(chunk["inputs"])
                    for name in OUTPUT_NAMES:
                        kept_y[name].append(chunk[name][: chunk["inputs"].shape[0]])
                stage.update(chunk["interference"].size)
                if stop_halfwidth is not None and stop_rule(reduction.violations, halfwidth=stop_halfwidth):
                    stopped_at = reduction.violations.samples
                    break
    finally:
        close = getattr(results, "close", None)
        if close is not None:
            close()
    record = reduction.to_dict()
    outputs = {name: {k: s[k] for k in ("n", "n_nan", "mean", "sd", "min", "max", "p01", "p05", "p50", "p95",
                                          "p99", "exact_percentiles", "resolution") if k in s}
               for name, s in record["outputs"].items()}
    violations = record["violations"]
    requirements = {r.output: {"sense": r.sense, "limit": r.limit, "torque_sense": r.torque_sense, "reads": r.key,
                               **violations[r.output]}
                    for r in study.requirements}
    summary = {
        "study": study.name, "method": method, "seed": seed, "samples_requested": requested,
        "samples": record["samples"], "stopped_early": stopped_at is not None,
        "stop_halfwidth": stop_halfwidth, "phases": phases, "phases_deg": [float(np.degrees(p)) for p in psi],
        "phase_span": "output turn" if tooth else "crank turn", "chunk": CHUNK,
        "clearance_model": model_for(study, clearance_model), "discs": tol.discs, "executor": repr(executor),
        "interval": f"{record['interval_method']} {record['confidence']:.0%}",
        "outputs": outputs, "requirements": requirements, "any_violation": violations["any"],
        "interference": violations["interference"], "not_converged": not_converged,
        "tolerances": [{"name": t.name, "distribution": t.distribution, "per": t.per, "unit": t.unit,
                        "width": t.width()} for t in tol.tolerances],
    }
    result = ToleranceResult(summary=summary,
                             histograms={n: reduction.outputs[n].histogram() for n in OUTPUT_NAMES},
                             history=reduction.violations.estimate_history("any"))
    if kept_x:
        result.contributions = _contributions(study, np.concatenate(kept_x),
                                              {k: np.concatenate(v) for k, v in kept_y.items()})
    if sobol:
        result.sobol = sobol_study(study, sobol_samples, psi, seed, clearance_model, progress=progress)
        summary["sobol"] = _sobol_record(result.sobol)
        summary["sobol_samples"] = sobol_samples
    if tol.as_ground is not None:
        summary["as_ground"] = as_ground_record(tol.as_ground, summary)
    return result


def as_ground_record(as_ground, summary: dict) -> dict:
    """The as-ground block of the JSON: the fit file (path, sha256, status, posterior rows and means), the predicted
    outputs of the as-ground disc (:data:`asground.OUTPUTS`, the Monte Carlo statistics of ``outputs``: its
    modification drawn from the posterior together with the other tolerances) and, with Sobol indices, the share
    of their spread due to identification uncertainty (the group's first- and total-order indices)."""
    sobol = summary.get("sobol")
    return {**as_ground.record(), "group": ASGROUND_GROUP,
            "predicted": {name: summary["outputs"][name] for name in ASGROUND_OUTPUTS},
            "identification_share": None if sobol is None else
            {name: sobol[name][ASGROUND_GROUP] for name in ASGROUND_OUTPUTS}}


def _groups_columns(study, values: bool = False):
    """(group, columns) of the uniform draws, or with ``values`` of the error values (the regression's inputs)."""
    tol = study.tolerances
    if not values:  # with two discs a group holds its errors' columns of both discs (ToleranceModel.draw_columns)
        return [(label, np.concatenate([tol.draw_columns(m) for m in members])) for label, members in tol.groups]
    layout = tol.value_layout  # disc A's error values (two discs: the regression reads disc A's, docs/tolerance.md)
    return [(label, np.concatenate([np.arange(layout[m].start, layout[m].stop) for m in members]))
            for label, members in tol.groups]


def _contributions(study, x, y) -> pd.DataFrame:
    groups = _groups_columns(study, values=True)
    rows = []
    for name in OUTPUT_NAMES:
        values = y[name]
        ok = np.isfinite(values)
        if ok.sum() <= x.shape[1] + 1 or np.nanstd(values) == 0:
            continue
        table, r2 = regression_contributions(x[ok], values[ok], groups)
        for _, row in table.iterrows():
            rows.append({"output": name, "group": row["group"], "share": row["share"], "r2": r2,
                         "samples": int(ok.sum())})
    return pd.DataFrame(rows)


def sobol_study(study, n: int, phases: np.ndarray, seed: int, clearance_model=None, progress=None) -> pd.DataFrame:
    """First- and total-order Sobol indices of every output for every tolerance group (``n`` rows: a power of
    two in the range of ``[monte_carlo] sobol_samples``)."""
    check_value("sobol_samples", "monte_carlo", "sobol_samples", n)
    tol = study.tolerances
    d = tol.dimension
    engine = qmc.Sobol(d=2 * d, scramble=True, seed=streams.generator(seed, "sobol_design"))
    base = engine.random(n)
    a, b = base[:, :d], base[:, d:]
    groups = _groups_columns(study)
    with reporter(progress).stage("tolerance: Sobol indices", (2 + len(groups)) * n, unit="samples") as stage:
        def evaluate(u):
            out = evaluate_draws(study, u, phases, None, clearance_model)
            stage.update(u.shape[0])
            return out

        f_a, f_b = evaluate(a), evaluate(b)
        f_ab = [evaluate(ab_matrix(a, b, cols)) for _, cols in groups]
    rows = []
    for name in OUTPUT_NAMES:
        table = sobol_indices(f_a[name], f_b[name], np.stack([f[name] for f in f_ab]),
                              groups=[label for label, _ in groups],
                              seed=streams.stream(seed, "sobol_bootstrap"))
        table.insert(0, "output", name)
        rows.append(table)
    return pd.concat(rows, ignore_index=True)


def _sobol_record(table: pd.DataFrame) -> dict:
    out = {}
    for name, sub in table.groupby("output", sort=False):
        out[name] = {row["group"]: {k: (None if not np.isfinite(row[k]) else float(row[k]))
                                    for k in ("first_order", "first_low", "first_high", "total_order",
                                              "total_low", "total_high")}
                     for _, row in sub.iterrows()}
    return out
