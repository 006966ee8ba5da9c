"""Tolerance allocation: the cheapest widths whose violation probabilities meet their targets (nlopt COBYLA).

Design variables: the width of every tolerance as a factor s_k of its stated width
(log s_k within [log lower, log upper]).  Cost: sum c_k / s_k^p, c_k from
``[allocation.cost]`` (default 1) and p = ``cost_exponent``, so the stated widths
cost sum c_k and doubling a width halves its term.  The draws are fixed (common
random numbers): the error values are the inverse CDFs of the same uniforms with
the widths scaled about each distribution's centre, so every probability is a
smooth function of the widths once the violation indicator 1[y beyond the limit] is
replaced by a logistic of width h = smoothing x |limit| (for the integer teeth
in contact: centred half a tooth beyond the limit, width 0.1 tooth).  Interference counts as a violation of every requirement.  The
constraint is on the one-sided 95 % Wilson upper bound of each smoothed
probability.  The optimum is then checked with an independent, fresh Monte Carlo
run ``verify_factor`` (>= 4) times larger, with the plain indicator: the allocation
passes when every fresh point estimate meets its target.

The binding requirement is named from what actually limits the widths, in this order: a requirement
already violated by the centre design (every error at the centre of its distribution, i.e. all widths
-> 0: no allocation can meet it); for an infeasible result, one whose constraint is still above its
target with every width at the lower bound (none within the bounds can), else the one furthest above
its target at the least infeasible point; for a feasible one, the most nearly active constraint at the
optimum (within :data:`ACTIVE_FRACTION` of its target).  When COBYLA saw no feasible point but the lower width
bounds are feasible, its least infeasible point is narrowed by one common factor until every constraint holds
(:func:`_narrowed`): the result is then feasible, a little dearer than COBYLA's point.  ``binding_reason`` says
which case applies, ``active`` lists every requirement within that margin of (or above) its target at the chosen point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import nlopt
import numpy as np
from scipy import special

from topomod.progress import reporter

from .intervals import wilson_upper
from .montecarlo import CHUNK, ChunkSpec, crank_phases, evaluate_draws, run_chunk

__all__ = ["AllocationResult", "allocate", "XTOL_REL", "PATH_RTOL", "MAX_EVALUATIONS", "ACTIVE_FRACTION"]

#: COBYLA's relative step tolerance on the log width factors.
XTOL_REL = 1e-3
#: How far COBYLA's end point moves when the forward model changes in its last bits (another machine's wheels, a
#: kernel that stops elsewhere in its tolerance band): on the seed study's 150 evaluations the path diverges and
#: the factors moved by up to 1.8 % (2026-12-25, two exact kernels whose clearances differ by ~1e-14 mm).  The
#: report prints the factors to this relative error, not to XTOL_REL; the sampling error of the allocation (other
#: draws) is larger still and not estimated.
PATH_RTOL = 0.02
#: COBYLA's evaluation budget (constraint evaluations on the fixed draws).
MAX_EVALUATIONS = 150
#: A constraint is active when its bound is within this fraction of its target (COBYLA stops within ~3 %
#: of an active target on the seed study: 4.86 % and 4.92 % against 5 %, the inactive ones at <= 3.9 %).
ACTIVE_FRACTION = 0.05


@dataclass(frozen=True)
class AllocationResult:
    """Widths before and after, cost, probabilities (optimised, smoothed bound, fresh verification)."""

    names: tuple
    units: tuple
    stated: tuple
    """Stated widths in the file's units (3 sigma or half range)."""
    scales: tuple
    """Chosen width factors s_k."""
    cost_before: float
    cost_after: float
    requirements: tuple
    """Requirement output names."""
    targets: tuple
    smoothed_upper: tuple
    """95 % upper bound of the smoothed probability at the optimum (the constraint)."""
    verified: tuple
    """Fresh Monte Carlo point estimates at the optimum."""
    verified_upper: tuple
    """Their 95 % Wilson upper bounds."""
    feasible: bool
    """True when the optimiser met every constraint."""
    passed: bool
    """True when every fresh point estimate meets its target."""
    binding: str | None
    """The requirement that limits the widths (module docstring), None when none is active."""
    evaluations: int
    optimiser: str
    samples: int
    verify_samples: int
    phases: int = 0
    """Crank phases per sample in the optimisation."""
    verify_phases: int = 0
    """Crank phases per sample in the verification (the study's)."""
    binding_reason: str = ""
    """Why ``binding`` binds: 'violated at the nominal design', 'above its target at the lower width bounds',
    'above its target at the least infeasible point', 'active at the optimum', or 'none active'."""
    active: tuple = ()
    """Requirements within ACTIVE_FRACTION of (or above) their target at the chosen point."""
    nominal: tuple = ()
    """Each requirement's output at the centre design (every error at its centre), worst over the phases."""
    nominal_violated: tuple = ()
    """Requirements that the centre design already violates."""

    def to_dict(self) -> dict:
        return {
            "tolerances": [{"name": n, "unit": u, "stated": s0, "scale": s, "allocated": s0 * s}
                           for n, u, s0, s in zip(self.names, self.units, self.stated, self.scales)],
            "cost_before": self.cost_before, "cost_after": self.cost_after,
            "requirements": [{"output": r, "target": t, "smoothed_upper95": su, "verified": v, "verified_upper95": vu}
                             for r, t, su, v, vu in zip(self.requirements, self.targets, self.smoothed_upper,
                                                        self.verified, self.verified_upper)],
            "feasible": self.feasible, "passed": self.passed, "binding": self.binding,
            "binding_reason": self.binding_reason, "active": list(self.active),
            "nominal": dict(zip(self.requirements, self.nominal)), "violated_at_nominal": list(self.nominal_violated),
            "evaluations": self.evaluations, "optimiser": self.optimiser, "samples": self.samples,
            "verify_samples": self.verify_samples, "phases": self.phases, "verify_phases": self.verify_phases,
        }


def _violation_soft(values, req, smoothing):
    """Logistic violation of each sample; NaN (interference) is 1.

    The integer teeth in contact violates 'min = m' at m - 1 or fewer: the logistic is
    centred half a tooth below the limit, with width 0.1 tooth.
    """
    limit, h = req.limit, (smoothing * abs(req.limit) if req.limit else smoothing)
    if req.output == "teeth_in_contact":
        limit, h = (limit - 0.5, 0.1) if req.sense == "min" else (limit + 0.5, 0.1)
    excess = (values - limit) if req.sense == "max" else (limit - values)
    soft = special.expit(excess / h)
    return np.where(np.isnan(values), 1.0, soft)


def _draws(study, samples, seed):
    spec = ChunkSpec(study=study, method="qmc", seed=seed, phases=np.zeros(1), samples=samples,
                     stream="allocation_draws")
    from .montecarlo import draws
    return np.concatenate([draws(spec, i) for i in range(spec.chunks)])


def _centre(study, phases) -> dict:
    """Outputs of the centre design (every error at the centre of its distribution: all widths -> 0; an as-ground
    modification at its posterior mean), worst over ``phases``; ``(1,)`` each."""
    tol = study.tolerances
    return evaluate_draws(study, np.full((1, tol.dimension), 0.5), phases, {name: 0.0 for name in tol.layout})


def _binding(reqs, targets, g, feasible, nominal_violated, at_lower):
    """(binding requirement or None, reason, active requirements): see the module docstring."""
    active = tuple(r.output for r, gj, t in zip(reqs, g, targets) if gj >= -ACTIVE_FRACTION * t)
    if nominal_violated:
        return nominal_violated[0], "violated at the nominal design", active
    if not feasible:
        if at_lower is not None and np.any(at_lower > 1e-4):
            return reqs[int(np.argmax(at_lower))].output, "above its target at the lower width bounds", active
        return reqs[int(np.argmax(g))].output, "above its target at the least infeasible point", active
    if not active:
        return None, "none active", active
    return reqs[int(np.argmax(g))].output, "active at the optimum", active


#: Bisection steps of the common narrowing of an infeasible COBYLA point (:func:`_narrowed`).
NARROWING_STEPS = 12


def _narrowed(constraints, x: np.ndarray, lowest: float) -> np.ndarray:
    """The least infeasible point ``x`` (log widths) with every width narrowed by one common factor, just enough
    for every constraint to hold (bisection on the factor, :data:`NARROWING_STEPS` evaluations; the widths at
    ``lowest`` are feasible, the caller has checked).  COBYLA on the integer teeth-in-contact constraint often ends
    a fraction of a per cent outside the feasible set, with no feasible point seen: narrowing all widths together
    keeps the proportions it found and lowers every violation probability."""
    shifted = lambda t: np.maximum(x - t, lowest)
    lo, hi = 0.0, float(np.max(x - lowest))  # infeasible at lo; at hi every width is at the lower bound
    for _ in range(NARROWING_STEPS):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if np.all(constraints(shifted(mid)) <= 1e-4) else (mid, hi)
    return shifted(hi)


def allocate(study, *, seed: int = 0, executor=None, progress=None) -> AllocationResult:
    """Run the allocation of the study's ``[allocation]`` (see the module docstring).

    ``progress``: a :class:`topomod.progress.Reporter` (stages "allocation: optimisation" and
    "allocation: verification").
    """
    progress = reporter(progress)
    opts, tol = study.allocation, study.tolerances
    reqs = study.requirements
    names = tuple(t.name for t in tol.tolerances)
    cost_w = np.array([opts.cost.get(n, 1.0) for n in names])
    tooth = tol.per_tooth
    phases = crank_phases(study.gear.pins, study.gear.teeth, opts.phases or study.monte_carlo.phases, tooth)
    # the fresh verification evaluates the worst case over the study's own crank phases
    verify_phases = crank_phases(study.gear.pins, study.gear.teeth, study.monte_carlo.phases, tooth)
    u = _draws(study, opts.samples, seed)
    targets = np.array([r.target if r.target is not None else opts.target for r in reqs])
    centre = _centre(study, verify_phases)
    nominal = tuple(float(centre[r.key][0]) for r in reqs)
    nominal_violated = tuple(r.output for r in reqs if r.violated(centre[r.key])[0])
    cache = {}
    ticking = {"stage": None}  # the optimisation stage while COBYLA runs: one tick per new evaluation

    def constraints(x):
        key = tuple(np.round(x, 12))
        if key not in cache:
            scales = dict(zip(names, np.exp(x)))
            out = evaluate_draws(study, u, phases, scales)
            soft = np.array([_violation_soft(out[r.key], r, opts.smoothing).mean() for r in reqs])
            cache[key] = wilson_upper(soft, u.shape[0]) - targets
            if ticking["stage"] is not None:
                ticking["stage"].update()
        return cache[key]

    def cost(x):
        return float(np.sum(cost_w * np.exp(-opts.cost_exponent * np.asarray(x))))

    n = len(names)
    opt = nlopt.opt(nlopt.LN_COBYLA, n)
    opt.set_lower_bounds([math.log(opts.lower)] * n)
    # a bounded error (a clearance, the relief) may not widen past its physical range
    upper = [math.log(min(opts.upper, tol.max_scales.get(name, math.inf))) for name in names]
    opt.set_upper_bounds(upper)
    opt.set_min_objective(lambda x, grad: cost(x))
    opt.add_inequality_mconstraint(lambda result, x, grad: result.__setitem__(slice(None), constraints(x)),
                                   [1e-4] * len(reqs))
    opt.set_xtol_rel(XTOL_REL)
    opt.set_maxeval(MAX_EVALUATIONS)
    opt.set_initial_step([0.3] * n)
    with progress.stage("allocation: optimisation", MAX_EVALUATIONS, unit="evaluations",
                        cap=True) as ticking["stage"]:
        try:
            opt.optimize(np.zeros(n))
        except nlopt.RoundoffLimited:  # COBYLA stalls on the noise floor; the points seen are still valid
            pass
    ticking["stage"] = None
    # the best feasible point COBYLA saw, else the least infeasible
    points = [(np.array(k), v) for k, v in cache.items()]
    feasible_points = [(cost(p), p) for p, v in points if np.all(v <= 1e-4)]
    if feasible_points:
        x = min(feasible_points, key=lambda t: t[0])[1]
        feasible = True
    else:
        x = min(points, key=lambda t: np.max(t[1]))[0]
        feasible = False
    # infeasible: which requirement no width within the bounds can meet (one more evaluation, at the lower bounds)
    at_lower = None if feasible or nominal_violated else constraints(np.full(n, math.log(opts.lower)))
    if not feasible and not nominal_violated and np.all(at_lower <= 1e-4):
        x, feasible = _narrowed(constraints, x, math.log(opts.lower)), True
    g, evaluations = constraints(x), len(cache)
    binding, reason, active = _binding(reqs, targets, g, feasible, nominal_violated, at_lower)
    scales = dict(zip(names, np.exp(x)))
    verify = int(opts.verify_factor * opts.samples)
    verify = CHUNK * math.ceil(verify / CHUNK)
    spec = ChunkSpec(study=study, method="mc", seed=seed, phases=verify_phases, samples=verify,
                     scales=scales, stream="allocation_verification")
    counts = np.zeros(len(reqs))
    seen = 0
    chunks = (run_chunk(spec, i) for i in range(spec.chunks)) if executor is None else \
        (r for _, r in executor.map_ordered(run_chunk, spec, range(spec.chunks)))
    with progress.stage("allocation: verification", verify, unit="samples") as stage:
        for result in chunks:
            for j, r in enumerate(reqs):
                counts[j] += np.sum(r.violated(result[r.key]))
            seen += result["interference"].size
            stage.update(result["interference"].size)
    verified = counts / seen
    return AllocationResult(
        names=names, units=tuple(t.unit for t in tol.tolerances), stated=tuple(t.width() for t in tol.tolerances),
        scales=tuple(float(s) for s in np.exp(x)), cost_before=float(cost_w.sum()), cost_after=cost(x),
        requirements=tuple(r.output for r in reqs), targets=tuple(float(t) for t in targets),
        smoothed_upper=tuple(float(v) for v in g + targets), verified=tuple(float(v) for v in verified),
        verified_upper=tuple(float(v) for v in wilson_upper(verified, seen)), feasible=feasible,
        passed=bool(np.all(verified <= targets)), binding=binding,
        evaluations=evaluations, optimiser="nlopt LN_COBYLA", samples=int(u.shape[0]), verify_samples=int(seen),
        phases=int(phases.size), verify_phases=int(verify_phases.size), binding_reason=reason, active=active,
        nominal=nominal, nominal_violated=nominal_violated)
