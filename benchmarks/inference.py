"""Speed of the identification: log-posterior evaluations per second and time to 2000 effective samples.

Prints, measured in one run on the shipped profile set data/profile_seed.csv with the seed study
(8 free parameters: rotation, root and tip clearance, exponent, alignment, mounting eccentricity x/y,
noise):
  1. log-posterior evaluations per second for 64 walkers in one vectorised call and for one walker
     per call, with the observation model's compiled kernel (the default) and with its numpy
     reference (``engine="numpy"``), and the ratios;
  2. the wall time of the MAP start plus one emcee run of 64 walkers long enough for the smallest
     effective sample size to reach 2000 (3000 steps; the script says whether it did).

Run: ``.venv/bin/python benchmarks/inference.py`` (or ``make bench``).
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from functools import partial
from pathlib import Path
from unittest import mock

import numpy as np

from topomod.inference import profile_model
from topomod.inference.io import read_data
from topomod.inference.posterior import build_posterior
from topomod.inference.fit import MAP_EVALUATIONS
from topomod.inference.sampler import map_estimate, run_emcee
from topomod.model.trace import ENGINES, normal_deviation
from topomod.study.studyfile.schema import load_study

ROOT = Path(__file__).resolve().parents[1]


def main():
    study = load_study(ROOT / "study" / "seed.toml")
    data = read_data(ROOT / "data" / "profile_seed.csv", gear=study.gear)
    post = build_posterior(study, [data], priors=study.inference.priors)
    rng = np.random.default_rng(0)
    theta = post.priors.sample(rng, 64)
    theta[:, 0] = np.abs(theta[:, 0])
    rates = {}
    for engine in ENGINES:
        with mock.patch.object(profile_model, "normal_deviation", partial(normal_deviation, engine=engine)):
            post(theta)  # warm up (and compile)
            start = time.perf_counter()
            for _ in range(20):
                post(theta)
            batched = 20 * 64 / (time.perf_counter() - start)
            start = time.perf_counter()
            for i in range(64):
                post(theta[i:i + 1])
            rates[engine] = (batched, 64 / (time.perf_counter() - start))
        print(f"log-posterior, {engine:8s}: 64 walkers per call {rates[engine][0]:9.0f} evaluations/s; one walker "
              f"per call {rates[engine][1]:7.0f} /s")
    print(f"compiled / numpy             : {rates['compiled'][0] / rates['numpy'][0]:5.1f}x at 64 walkers per call, "
          f"{rates['compiled'][1] / rates['numpy'][1]:5.1f}x at one walker per call")

    t0 = time.perf_counter()
    theta_map, _, _ = map_estimate(post, post.priors.bounds, starts=study.inference.map_starts,
                                   rng=np.random.default_rng(1), sample=post.priors.sample, max_eval=MAP_EVALUATIONS)
    t_map = time.perf_counter() - t0
    # 64 walkers; tau ~ 90 steps for this posterior from the MAP, so (steps - 2 tau) * 64 / tau >= 2000
    # needs ~3000 steps
    walkers, steps = 64, 3000
    t1 = time.perf_counter()
    result = run_emcee(post, theta_map, walkers=walkers, steps=steps, seed=2, check_every=100,
                       bounds=post.priors.bounds)
    t_mcmc = time.perf_counter() - t1
    print(f"MAP start ({study.inference.map_starts} starts)        : {t_map:6.1f} s")
    print(f"emcee, {walkers} walkers x {result.n_steps} steps : {t_mcmc:6.1f} s; min ESS {min(result.ess):.0f}, "
          f"tau_max {max(result.tau):.1f}, acceptance {result.acceptance:.2f}, status {result.status}")
    reached = "reached" if min(result.ess) >= 2000 else "NOT reached"
    print(f"wall time, MAP + emcee, 2000 effective samples {reached}: {t_map + t_mcmc:6.1f} s (issue 9: at most 30 s)")


if __name__ == "__main__":
    main()
