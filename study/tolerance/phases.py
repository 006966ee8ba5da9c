"""How the worst case over K crank phases grows with K: the phase-sampling policy of a tolerance study.

Every Monte Carlo sample keeps the worst value of each output over its K crank phases
(:func:`topomod.study.tolerance.montecarlo.crank_phases`, docs/tolerance.md section 2).  More phases find rarer
mesh positions, so every worst-case estimate grows (or, for teeth in contact, falls) with K and the violation
probabilities with it; K is a choice of the study, not a numerical detail.  :func:`phase_policy` measures it: one
set of error samples, drawn once from the run's named stream ``phase_policy``, evaluated at each K of
:data:`PHASE_COUNTS`, so that the estimates at different K differ by the phases only (common random numbers).

For each K and output it gives the mean of the worst case with its standard error, and for each requirement the
violation probability (interference counts as a violation, as in the Monte Carlo) with its standard error.  The
report shows them against K; docs/tolerance.md section 2 says how to choose K from them: the smallest K from which
K whose violation probabilities lie within the paired Monte Carlo error of those at the sweep's largest K
(:func:`settled_phases`), or, where none does, the largest K the budget allows, reading the probabilities as
lower bounds.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from topomod import streams
from topomod.progress import reporter
from topomod.study.studyfile.tolerances import MC_OUTPUTS

from .montecarlo import crank_phases, evaluate_draws

__all__ = ["PHASE_COUNTS", "POLICY_SAMPLES", "FAST_POLICY", "ROWS_PER_CALL", "phase_policy", "settled_phases"]

#: The K of the sweep (doubling: a worst case can only grow between nested designs, and these are nearly nested).
PHASE_COUNTS = (1, 2, 4, 8, 16, 32, 64)
#: Error samples of the sweep (the same samples at every K).
POLICY_SAMPLES = 1024
#: ``--fast``: fewer samples and K up to 32.
FAST_POLICY = dict(samples=256, counts=PHASE_COUNTS[:-1])
#: Sample-phase rows per model call (bounds the memory of the per-pin arrays).
ROWS_PER_CALL = 16384


def phase_policy(study, *, samples: int = POLICY_SAMPLES, counts=PHASE_COUNTS, seed: int = 0,
                 progress=None) -> pd.DataFrame:
    """The worst-case estimates of every output and requirement against the number of crank phases K.

    One row per (K, quantity): ``phases``, ``quantity`` (an output of ``topomod evaluate --json``, or
    ``P(NAME violated)`` for a requirement, or ``P(interference)``), ``kind`` ('mean' or 'probability'),
    ``estimate``, ``se`` (standard error of the sample mean or proportion), ``samples`` (the samples it rests on:
    those without interference for a mean), and for a probability ``to_last`` / ``to_last_se``: the estimate
    minus that at the largest K and its standard error, paired over the same samples (the share of samples whose
    verdict changes between the two).  ``progress``: a :class:`topomod.progress.Reporter` (stage
    "tolerance: crank phases K").
    """
    tol = study.tolerances
    tooth = tol.per_tooth
    u = streams.generator(seed, "phase_policy").random((samples, tol.dimension))
    rows, flags = [], {}
    with reporter(progress).stage("tolerance: crank phases K", len(counts), unit="K values") as stage:
        for k in counts:
            psi = crank_phases(study.gear.pins, study.gear.teeth, k, tooth)
            per_call = max(1, ROWS_PER_CALL // k)
            parts = [evaluate_draws(study, u[i:i + per_call], psi) for i in range(0, samples, per_call)]
            out = {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}
            rows += _mean_rows(out, k)
            flags[k] = {f"P({r.output} violated)": r.violated(out[r.key]) for r in study.requirements}
            flags[k]["P(interference)"] = out["interference"]
            stage.update()
    last = flags[counts[-1]]
    for k in counts:
        for name, f in flags[k].items():
            p = float(np.count_nonzero(f)) / samples
            change = f.astype(float) - last[name]
            rows.append(dict(phases=k, quantity=name, kind="probability", estimate=p,
                             se=math.sqrt(p * (1 - p) / samples), samples=samples, to_last=float(change.mean()),
                             to_last_se=float(change.std(ddof=1) / math.sqrt(samples)) if samples > 1 else math.nan))
    return pd.DataFrame(rows)


def _mean_rows(out: dict, k: int) -> list[dict]:
    rows = []
    for name in MC_OUTPUTS:
        values = out[name][np.isfinite(out[name])]
        m = values.size
        rows.append(dict(phases=k, quantity=name, kind="mean", estimate=float(values.mean()) if m else math.nan,
                         se=float(values.std(ddof=1) / math.sqrt(m)) if m > 1 else math.nan, samples=m))
    return rows


def settled_phases(table: pd.DataFrame, z: float = 2.0) -> int | None:
    """The smallest K of the sweep below its largest whose violation probabilities all lie within ``z`` paired
    standard errors of those at the largest K (``to_last`` against ``to_last_se``: with common samples, a change
    of m verdicts in n samples is m/n with an error of about sqrt(m)/n, so z = 2 allows about 4 samples); None when
    none does or the study has no requirement.  Relative to the largest K of the sweep, which is itself a sample
    of the phases.  The means of the worst cases are not part of the rule: a maximum over more phases keeps growing
    a little, systematically."""
    p = table[(table.kind == "probability") & table.quantity.str.startswith("P(")
              & (table.quantity != "P(interference)")]
    if p.empty:
        return None
    counts = sorted(p.phases.unique())
    for k in counts[:-1]:
        rows = p[p.phases == k]
        if bool((rows.to_last.abs() <= z * rows.to_last_se.fillna(0.0)).all()):
            return int(k)
    return None
