"""Fit the as-ground modification to data: MAP start by nlopt, emcee with checkpoints, summary and derived outputs.

:func:`fit_data` reads the data files (their kind from their columns), builds the
posterior (:mod:`topomod.inference.posterior`), finds a multi-start MAP point
(:func:`topomod.inference.sampler.map_estimate`), starts the walkers in a small ball around
it and samples with ``emcee.EnsembleSampler(vectorize=True)`` until converged (chain
>= 50 tau_max, tau stable to 1 % between checks, acceptance in [0.15, 0.7]) or at
the step cap, checkpointing to an HDF5 file so that ``resume`` continues a killed
run to the requested length.  The checkpoint holds the posterior's fingerprint
(:func:`posterior_fingerprint`): a resume under other data, noise model, priors,
study or observation model is refused before any computing, naming what differs.  The result holds, for each parameter, the posterior
mean, sd and 5/50/95 % quantiles next to the prior's, a flag where the data taught
(almost) nothing, the diagnostics, and the posterior of the derived outputs (dead
band, teeth in contact, F_max at the study's torque) over thinned draws.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from topomod import __version__, streams
from topomod.progress import reporter
from topomod.model.errors import ModelInputError
from topomod.model.evaluate import stage_outputs
from topomod.model.stage import stage_arguments

from .identifiability import combinations
from .io import read_data
from .parameters import RELIEF_PARAMETERS
from .posterior import OBSERVATION_MODEL_REVISION, PARAMETERS, build_posterior
from .priors import prior_from_spec
from .sampler import check_resume, map_estimate, run_emcee
from topomod.model.units import ARCMIN_PER_RAD, ARCSEC_PER_RAD, DEG_PER_RAD, NM_PER_NMM, UM_PER_MM

__all__ = ["FitOutcome", "FigureDraws", "fit_data", "posterior_fingerprint", "posterior_rows",
           "DERIVED_DRAWS", "PRIOR_ONLY_RATIO", "PRIOR_SUMMARY_DRAWS", "POSTERIOR_SAMPLE_ROWS", "PREDICTIVE_DRAWS",
           "TRACE_WALKERS", "FIGURE_PRIOR_DRAWS"]

#: Posterior draws used for the derived outputs.
DERIVED_DRAWS = 256
#: A posterior sd above this fraction of the prior sd: the data taught (almost) nothing.
PRIOR_ONLY_RATIO = 0.8
#: Independent prior draws behind the prior summaries (mean, sd, quantiles) of the fit record.
PRIOR_SUMMARY_DRAWS = 20000
#: Most rows of ``posterior_samples`` in the fit record: the flat samples after burn-in and thinning, every k-th
#: row when there are more (what ``tolerance --modification-from`` resamples; about 1.1 MB of indented JSON at 8
#: parameters).
POSTERIOR_SAMPLE_ROWS = 4096


def posterior_rows(flat: np.ndarray) -> np.ndarray:
    """The rows of ``flat`` (n, P) kept in the fit record: all of them, or evenly spaced ones when more than
    :data:`POSTERIOR_SAMPLE_ROWS`."""
    if flat.shape[0] <= POSTERIOR_SAMPLE_ROWS:
        return flat
    return flat[np.linspace(0, flat.shape[0] - 1, POSTERIOR_SAMPLE_ROWS).round().astype(int)]


#: Posterior draws of the figures' predictive band and median prediction.
PREDICTIVE_DRAWS = 100
#: Walkers drawn in each trace panel of the figures.
TRACE_WALKERS = 12
#: Independent prior draws of each free parameter behind the figures' prior histograms and corner diagonal.
FIGURE_PRIOR_DRAWS = 4000


@dataclass(frozen=True)
class FigureDraws:
    """What the identification figures draw from the fit, computed once by the fit (from the seed's
    'figure_draws' stream: child 0 the predictive draws, 1 the trace walkers, 3 the prior-only parameters; child
    2 is reserved for the corner plot), so that the figures only plot."""

    predictive: dict
    """Data tag -> predictions ``(PREDICTIVE_DRAWS, n)`` at posterior samples [um for a profile, arcmin for lost
    motion]."""
    walkers: np.ndarray
    """Indices of the walkers shown in the trace panels, increasing, ``(TRACE_WALKERS,)`` at most."""
    prior_only: dict
    """Name -> prior draws ``(FIGURE_PRIOR_DRAWS,)`` of each parameter the record reports at its prior (not in
    this data's model) [units of the name]."""
    noise: dict
    """Data tag -> posterior median of its noise scale [um or arcsec], None when the record has none."""


@dataclass
class FitOutcome:
    """Everything ``topomod fit --json`` prints and the report's identification section shows."""

    record: dict
    posterior: object
    """topomod.inference.posterior.Posterior (for a caller that evaluates it; the report does not)."""
    result: object
    """topomod.inference.sampler.FitResult."""
    datasets: list
    """The data sets fitted, tagged (kind, tag, branches used), in order."""
    prior_draws: np.ndarray
    """Independent prior draws of the free parameters ``(FIGURE_PRIOR_DRAWS, P)`` [units of the names]."""
    names: list = dataclasses.field(default_factory=list)
    """The free parameters, the columns of the chain."""
    figure_draws: FigureDraws | None = None


def _prior_summary(prior, rng):
    draws = prior.sample(rng, PRIOR_SUMMARY_DRAWS) if not prior.fixed else np.full(2, prior.value)
    q = np.quantile(draws, [0.05, 0.5, 0.95])
    return {"mean": float(np.mean(draws)), "sd": float(np.std(draws)), "q05": float(q[0]), "q50": float(q[1]),
            "q95": float(q[2]), "describe": prior.describe()}


def _derived(posterior, flat, rng) -> dict:
    """Dead band, teeth in contact and F_max at the design's torque over thinned posterior draws."""
    design = posterior.design
    take = flat[rng.choice(flat.shape[0], size=min(DERIVED_DRAWS, flat.shape[0]), replace=False)]
    full = posterior.priors.full(take)
    mod = posterior.modification(full)
    if np.ndim(mod.rotation) == 0:
        mod = dataclasses.replace(mod, rotation=np.full(full.shape[0], float(mod.rotation)))
    out = stage_outputs(design.gear, design.material, mod, **stage_arguments(design.load, design.stage))
    record = {}
    for name, key, factor in (("dead_band_arcmin", "dead_band", ARCMIN_PER_RAD), ("teeth_in_contact", "teeth_in_contact", 1),
                              ("max_contact_force_N", "max_contact_force", 1.0)):
        v = np.asarray(out[key], float) * factor
        v = v[np.isfinite(v)]
        q = np.quantile(v, [0.05, 0.5, 0.95]) if v.size else [math.nan] * 3
        record[name] = {"mean": float(np.mean(v)) if v.size else None, "sd": float(np.std(v)) if v.size else None,
                        "q05": float(q[0]), "q50": float(q[1]), "q95": float(q[2]), "draws": int(v.size)}
    record["interference_probability"] = float(np.mean(out["interference"]))
    return record


def posterior_fingerprint(source, posterior) -> dict:
    """Everything that defines the posterior of a fit, ``{what: value}`` (strings, in the order a mismatch is
    reported): each data file's sha256 (by file name), the noise model, every prior as resolved (the fixed ones
    too, full precision), the free parameters in order, the digest of each input table of ``source`` (a
    :class:`topomod.inference.options.FitSource`; for a study, :func:`topomod.study.identification.fit_source`:
    the sha256 of each table's canonical JSON after the overrides) and the observation model (topomod's version
    and :data:`OBSERVATION_MODEL_REVISION`).  The checkpoint stores it; a resume compares it key by key
    (:func:`topomod.inference.sampler.check_resume`)."""
    fp = {}
    for i, d in enumerate(posterior.datasets):
        name = Path(str(d.path)).name if d.path is not None else f"data set {i + 1}"
        digest = getattr(d, "sha256", None)
        fp[f"data file {name}"] = f"sha256 {digest}" if digest else "not read from a file"
    fp["noise model"] = posterior.noise + (f" (dof {posterior.dof!r})" if posterior.noise == "student-t" else "")
    for name, prior in posterior.priors.priors.items():
        fp[f"prior of {name}"] = json.dumps(prior.spec())
    fp["parameters"] = ", ".join(posterior.names)
    for table, digest in source.tables.items():
        fp[f"study table [{table}]"] = digest
    fp["observation model"] = f"topomod {__version__}, revision {OBSERVATION_MODEL_REVISION}"
    return fp


#: A data point whose residual at the posterior median exceeds this many robust noise scales is listed as suspect
#: (issue 9: an outlier that the gaussian noise model would otherwise absorb by inflating the noise).
SUSPECT_RESIDUAL = 5.0
#: 1 / Phi^-1(3/4): the median absolute deviation times this estimates a gaussian sd.
MAD_TO_SD = 1.482602218505602


def _suspects(posterior, flat) -> list[dict]:
    """The data points more than SUSPECT_RESIDUAL robust scales from the posterior median prediction.

    The residual of each point is standardised by MAD_TO_SD times the median absolute deviation of its file's
    residuals, not by the fitted noise scale: the outliers inflate a gaussian noise scale (two outliers of 8 and 6 um
    in 60 points of 0.5 um noise take it to about 1.4 um) and would hide behind it.  Each entry: file tag, data row
    (1-based, in file order), the point, the residual in the data's unit and standardised."""
    full = posterior.priors.full(np.median(flat, axis=0)[None, :])
    found = []
    for data in posterior.datasets:
        r, scale, _ = posterior.residuals(full, data)
        residual = r[0] * scale[0]
        robust = MAD_TO_SD * np.median(np.abs(residual - np.median(residual)))
        if not robust > 0:
            continue
        standardised = residual / robust
        for i in np.flatnonzero(np.abs(standardised) > SUSPECT_RESIDUAL):
            if data.kind == "profile":
                point = {"tooth": int(data.tooth[i]), "flank": "right" if data.flank[i] > 0 else "left",
                         "phi_deg": float(data.phi[i]) * DEG_PER_RAD, "residual_um": float(residual[i]) * UM_PER_MM}
            else:
                point = {"torque_Nm": float(data.torque[i]) * NM_PER_NMM,
                         "residual_arcsec": float(residual[i]) * ARCSEC_PER_RAD}
            found.append({"data": data.tag, "row": int(i) + 1, **point, "standardised": float(standardised[i])})
    return found


def _figure_draws(posterior, result, flat, parameters: dict, priors: dict, seed) -> FigureDraws:
    """The figures' draws (:class:`FigureDraws`), each from its child of the seed's 'figure_draws' stream."""
    figure = lambda k: np.random.default_rng(streams.child(streams.stream(seed, "figure_draws"), k))
    take = flat[figure(0).choice(len(flat), size=min(PREDICTIVE_DRAWS, len(flat)), replace=False)]
    full = posterior.priors.full(take)
    predictive = {d.tag: posterior.predict(full, d) * (UM_PER_MM if d.kind == "profile" else ARCMIN_PER_RAD)
                  for d in posterior.datasets}
    walkers = np.sort(figure(1).choice(result.n_walkers, min(TRACE_WALKERS, result.n_walkers), False))
    rng, prior_only = figure(3), {}
    for name, p in parameters.items():  # in the record's order, as the prior panels show them
        if not p.get("fixed") and name not in posterior.names:
            base = name.split(":")[0]
            prior_only[name] = prior_from_spec(base, priors.get(base, PARAMETERS[base][1])).sample(
                rng, FIGURE_PRIOR_DRAWS)
    noise = {}
    for d in posterior.datasets:
        p = parameters.get(("noise_um:" if d.kind == "profile" else "angle_noise_arcsec:") + d.tag)
        noise[d.tag] = None if p is None or p.get("q50") is None else p["q50"]
    return FigureDraws(predictive=predictive, walkers=walkers, prior_only=prior_only, noise=noise)


#: Evaluation cap of each local MAP run (BOBYQA from a prior draw): the seed posterior needs ~2500
#: to reach its mode from a prior draw (600 stopped 200 log units short, and the chain then spent its
#: burn-in walking to the mode).
MAP_EVALUATIONS = 3000


def fit_data(design, data_paths, options, *, source, kind=None, walkers=None, steps=None, seed=None, out_dir=None,
             resume=False, progress=None, map_starts=None) -> FitOutcome:
    """Fit the modification of ``design`` to the data files (see the module docstring).

    ``design`` a :class:`topomod.inference.options.Design`, ``options`` an
    :class:`topomod.inference.options.InferenceOptions` (``walkers``, ``steps``, ``seed``, ``map_starts`` given
    here replace its own), ``source`` a :class:`topomod.inference.options.FitSource` (the record's name and the
    fingerprint's table digests).  A study is turned into these by :func:`topomod.study.identification.fit_study`.
    ``progress``: a :class:`topomod.progress.Reporter`; stages "fit: MAP search" (posterior evaluations out
    of a nominal ``starts x (MAP_EVALUATIONS + 4)``: each start's budget and the 4 x starts start draws; a
    start that falls back to Nelder-Mead may exceed it) and "fit: emcee" (steps, with each convergence
    check).  None: silent.
    """
    walkers = walkers or options.walkers
    steps = steps or options.steps
    seed = options.seed if seed is None else seed
    datasets = [read_data(Path(p), gear=design.gear, kind=kind) for p in data_paths]
    if not datasets:
        raise ModelInputError("fit needs at least one --data file (or [inference] data in the study)")
    posterior = build_posterior(design, datasets, priors=options.priors, noise=options.noise, dof=options.student_dof)
    names = posterior.names
    if walkers < 2 * len(names):
        raise ModelInputError(f"--walkers {walkers} is too few for {len(names)} parameters; allowed: >= "
                              f"{2 * len(names)}")
    fingerprint = posterior_fingerprint(source, posterior)
    backend = None if out_dir is None else Path(out_dir) / "chain.h5"
    if backend is not None and resume:  # a chain of another posterior is refused now, not after the MAP search
        check_resume(backend, walkers=walkers, ndim=len(names), seed=streams.stream(seed, "emcee"),
                     fingerprint=fingerprint)
    # every draw from a named stream of the seed (topomod.streams): MAP starts, the walker ball and the sampler,
    # the prior summaries and the derived outputs never share one
    rng_map = streams.generator(seed, "map_starts")
    starts = map_starts or options.map_starts
    with reporter(progress).stage("fit: MAP search", starts * (MAP_EVALUATIONS + 4), unit="evaluations",
                                  cap=True) as stage:
        def counted(theta):
            stage.update(len(theta))
            return posterior(theta)

        theta_map, value, details = map_estimate(counted, posterior.priors.bounds, starts=starts, rng=rng_map,
                                                 sample=posterior.priors.sample, max_eval=MAP_EVALUATIONS)
    if backend is not None:
        backend.parent.mkdir(parents=True, exist_ok=True)
    result = run_emcee(posterior, theta_map, walkers=walkers, steps=steps, seed=streams.stream(seed, "emcee"),
                       backend=backend, resume=resume, check_every=options.check_every, progress=progress,
                       bounds=posterior.priors.bounds, fingerprint=fingerprint)
    summary = result.summary(names)
    rng_prior = streams.generator(seed, "prior_summaries")
    parameters = {}
    for name in posterior.priors.names:
        prior = posterior.priors.priors[name]
        entry = dict(summary[name]) if name in summary else {}
        entry["prior"] = _prior_summary(prior, rng_prior)
        entry["fixed"] = bool(prior.fixed)
        if name in summary:
            entry["informed"] = bool(entry["sd"] < PRIOR_ONLY_RATIO * entry["prior"]["sd"])
        parameters[name] = entry
    # the global parameters this data cannot inform keep their prior (e.g. the relief from lost motion)
    for name in RELIEF_PARAMETERS:
        if name not in parameters and design.modification.relief is not None:
            spec = options.priors.get(name, PARAMETERS[name][1])
            prior = prior_from_spec(name, spec)
            summary_of_prior = _prior_summary(prior, rng_prior)
            parameters[name] = {**summary_of_prior, "prior": summary_of_prior, "fixed": False, "informed": False,
                                "from": "prior (not in this data's model)"}
    kinds = sorted({d.kind for d in posterior.datasets})
    notes = []
    if "lost-motion" in kinds and "profile" not in kinds:
        notes.append("Lost motion alone measures the whole dead band: the rotation Delta-delta, the crank play and "
                     "the other stage's backlash add up, so Delta-delta is separated from them only by their "
                     "priors; the relief (root and tip clearances, exponent) does not enter the lost-motion model.")
    flat = result.samples if result.samples.size else result.chain.reshape(-1, len(names))
    derived = _derived(posterior, flat, streams.generator(seed, "derived_draws"))
    suspects = _suspects(posterior, flat)
    if suspects:
        where = "; ".join(f"{s['data']} row {s['row']}" for s in suspects[:5]) + (" ..." if len(suspects) > 5 else "")
        remedy = {"gaussian": "the gaussian noise model absorbs them by inflating the noise scale: check these "
                              "points, or fit with inference.noise = \"student-t\"",
                  "student-t": "the student-t model down-weights them"}[options.noise]
        notes.append(f"{len(suspects)} data point(s) lie more than {SUSPECT_RESIDUAL:g} robust noise scales from the "
                     f"posterior median prediction ({where}); {remedy}.")
    # the figures' draws, before the combinations' below
    prior_draws = posterior.priors.sample(rng_prior, FIGURE_PRIOR_DRAWS)
    # combinations the data fix while their parts are left to the priors (the split of a lost-motion dead band)
    fixed_combinations = combinations(names, flat, posterior.priors.sample(rng_prior, PRIOR_SUMMARY_DRAWS),
                                      ess=result.diagnostics()["ess"], prior_only_ratio=PRIOR_ONLY_RATIO,
                                      part_ratios={n: parameters[n]["sd"] / parameters[n]["prior"]["sd"] for n in names})
    record = {
        "study": source.name, "data": [{"path": str(d.path), "kind": d.kind, "points": int(np.size(
            d.deviation if d.kind == "profile" else d.angle)), "tag": d.tag} for d in posterior.datasets],
        "noise_model": options.noise,
        "student_dof": options.student_dof if options.noise == "student-t" else None,
        "parameters": parameters, "diagnostics": result.diagnostics(), "map": dict(zip(names, map(float, theta_map))),
        "map_log_posterior": float(value), "map_starts": details.get("starts") and len(details["starts"]),
        "derived": derived, "combinations": fixed_combinations, "suspects": suspects, "notes": notes, "seed": seed,
        "checkpoint": None if backend is None else str(backend), "fingerprint": fingerprint,
        "posterior_samples": {"names": list(names), "rows": posterior_rows(flat).tolist()},
    }
    return FitOutcome(record=record, posterior=posterior, result=result, datasets=posterior.datasets,
                      prior_draws=prior_draws, names=list(names),
                      figure_draws=_figure_draws(posterior, result, flat, parameters, options.priors, seed))
