"""Coverage of the identification's 90 % intervals with every parameter of the profile model free (issue 9, item 4).

In a file of its own, the longest test of the suite (minutes), so that pytest-xdist's ``--dist loadfile`` runs it
on one worker beside the rest of tests/inference/test_fit.py on the other.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from topomod.inference.posterior import build_posterior
from topomod.inference.simulate import simulate_profile
from topomod.study.identification import design_of
from topomod.study.studyfile.schema import load_study_text

ROOT = Path(__file__).resolve().parents[2]
FORWARD_TEXT = (ROOT / "study" / "seed.toml").read_text().split("\n# ----")[0] + "\n"  # the design only
COVERAGE_SEED = 500

#: Coverage (issue 9, item 4): the profile model's parameters in the order build_posterior gives them, and the
#: settings of each replicate's fit (chosen so that 100 replicates take minutes, with the ESS asserted).
COVERAGE_PARAMETERS = ("rotation_rad", "root_clearance_mm", "tip_clearance_mm", "exponent_per_rad", "alignment_rad",
                       "offset_x_mm", "offset_y_mm", "noise_um")
COVERAGE_FIT = dict(walkers=32, steps=1000, map_evaluations=1000, points_per_flank=10, min_ess=100)


@pytest.mark.slow
def test_coverage_of_the_90_percent_intervals_with_every_parameter_free():
    """100 replicates, every parameter of the profile model free (rotation, root and tip clearance, exponent,
    alignment, mounting eccentricity x and y, noise), each truth drawn from exactly the priors the fit uses (the
    default priors of PARAMETERS, all proper; checked against the posterior's own prior set).  Data by
    topomod.inference.simulate (2 teeth x 2 flanks x 10 points, 4 to 176 deg), the fit by the sampler's functions
    (one MAP start of at most 1000 evaluations, 32 walkers x 1000 steps, intervals from FitResult.summary as in
    fit_data).  Every replicate's smallest ESS is at least 100; the 90 % intervals of rotation, root clearance,
    tip clearance and exponent each cover the truth in a fraction within [0.79, 0.98] (the binomial sd of a 90 %
    rate over 100 replicates is 0.03).  The nuisances' coverage is reported in the message, not asserted."""
    from topomod.inference.io import ProfileData
    from topomod.inference.posterior import PARAMETERS
    from topomod.inference.priors import PriorSet
    from topomod.inference.sampler import map_estimate, run_emcee
    from topomod.model.units import ARCSEC_PER_RAD, UM_PER_MM

    study = load_study_text(FORWARD_TEXT, name="coverage")  # no [inference.priors]: the defaults of PARAMETERS
    names = [n if PARAMETERS[n][2] in ("global", "relief") else n + ":d" for n in COVERAGE_PARAMETERS]
    priors = PriorSet.from_spec({tagged: PARAMETERS[n][1] for n, tagged in zip(COVERAGE_PARAMETERS, names)})
    seed, cfg, n = COVERAGE_SEED, COVERAGE_FIT, 100
    hits, ess = np.zeros(len(names), int), []
    for k in range(n):
        truth = priors.sample(np.random.default_rng([seed, k]), 1)[0]
        rot, mu1, mu2, kappa, alpha, ex, ey, noise = truth
        relief = dataclasses.replace(study.modification.relief, root_clearance=mu1, tip_clearance=mu2, exponent=kappa)
        truth_study = dataclasses.replace(study, modification=dataclasses.replace(study.modification, rotation=rot,
                                                                                  relief=relief))
        data, _ = simulate_profile(design_of(truth_study), seed=seed + k, name=study.name, teeth=(1, 20),
                                   points_per_flank=cfg["points_per_flank"], noise_um=noise,
                                   alignment_arcsec=alpha * ARCSEC_PER_RAD, offset_x_um=ex * UM_PER_MM,
                                   offset_y_um=ey * UM_PER_MM)
        post = build_posterior(design_of(study), [ProfileData(tooth=data.tooth, flank=data.flank, phi=data.phi,
                                                              deviation=data.deviation, path=Path("d.csv"))])
        if k == 0:  # the truths come from exactly the priors the fit uses
            assert post.names == names and post.priors.to_dict() == priors.to_dict()
        start, _, _ = map_estimate(post, post.priors.bounds, starts=1, rng=np.random.default_rng([seed + 1, k]),
                                   sample=post.priors.sample, max_eval=cfg["map_evaluations"])
        result = run_emcee(post, start, walkers=cfg["walkers"], steps=cfg["steps"], seed=k, bounds=post.priors.bounds)
        summary = result.summary(names)
        hits += [summary[name]["q05"] <= value <= summary[name]["q95"] for name, value in zip(names, truth)]
        ess.append(float(result.ess.min()))
    rates = dict(zip(names, hits / n))
    assert min(ess) >= cfg["min_ess"], (min(ess), int(np.argmin(ess)), rates)
    for name in names[:4]:
        assert 0.79 <= rates[name] <= 0.98, (name, rates, np.median(ess))
