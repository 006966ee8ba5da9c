"""Speed of the identification: log-posterior evaluations per second and time to 2000 effective samples.

Prints, measured in one run on the shipped profile set data/profile_seed.csv with the seed study
(8 free parameters: rotation, root and tip clearance, exponent, alignment, mounting eccentricity x/y,
noise):
  1. log-posterior evaluations per second for 64 walkers in one vectorised call and for one walker
     per call, with the observation model's compiled kernel (the default) and with its numpy
     reference (``engine="numpy"``), and the ratios;
  2. the time of the MAP start (``fit_data``'s settings) plus one emcee run of 64 walkers, continued by 100
     steps at a time (exact resume from a checkpoint in a temporary folder) until the smallest effective
     sample size reaches 2000, at most 4000 steps (the script says whether it did): wall time, and the
     process's CPU time, which is what one core would take when the machine is shared (the script is single
     threaded).

Run: ``.venv/bin/python benchmarks/inference.py`` (or ``make bench``).
"""

from __future__ import annotations

import os
import tempfile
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
from topomod.model.trace import ENGINES, deviation_at
from topomod.study.identification import design_of
from topomod.study.studyfile.schema import load_study

ROOT = Path(__file__).resolve().parents[1]


def main():
    study = load_study(ROOT / "study" / "seed.toml")
    data = read_data(ROOT / "data" / "profile_seed.csv", gear=study.gear)
    post = build_posterior(design_of(study), [data], priors=study.inference.priors)
    rng = np.random.default_rng(0)
    theta = post.priors.sample(rng, 64)
    theta[:, 0] = np.abs(theta[:, 0])
    rates = {}
    for engine in ENGINES:
        with mock.patch.object(profile_model, "deviation_at", partial(deviation_at, engine=engine)):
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

    t0, c0 = time.perf_counter(), time.process_time()
    theta_map, _, _ = map_estimate(post, post.priors.bounds, starts=study.inference.map_starts,
                                   rng=np.random.default_rng(1), sample=post.priors.sample, max_eval=MAP_EVALUATIONS)
    t_map, c_map = time.perf_counter() - t0, time.process_time() - c0
    # 64 walkers; tau ~ 75 steps for this posterior from the MAP, so (steps - 2 tau) * 64 / tau >= 2000 needs
    # ~2500 steps: start with 2000 and continue 100 steps at a time (the chain is that of one uninterrupted run)
    walkers, steps, cap = 64, 2000, 4000
    t1, c1 = time.perf_counter(), time.process_time()
    with tempfile.TemporaryDirectory() as tmp:
        while True:
            result = run_emcee(post, theta_map, walkers=walkers, steps=steps, seed=2, check_every=100,
                               bounds=post.priors.bounds, backend=Path(tmp) / "chain.h5", resume=True)
            if min(result.ess) >= 2000 or steps >= cap:
                break
            steps += 100
    t_mcmc, c_mcmc = time.perf_counter() - t1, time.process_time() - c1
    print(f"MAP start ({study.inference.map_starts} starts)        : {t_map:6.1f} s wall, {c_map:6.1f} s CPU")
    print(f"emcee, {walkers} walkers x {result.n_steps} steps : {t_mcmc:6.1f} s wall, {c_mcmc:6.1f} s CPU; min ESS "
          f"{min(result.ess):.0f}, tau_max {max(result.tau):.1f}, acceptance {result.acceptance:.2f}, status "
          f"{result.status}")
    reached = "reached" if min(result.ess) >= 2000 else "NOT reached"
    print(f"MAP + emcee, 2000 effective samples {reached}: {t_map + t_mcmc:6.1f} s wall, {c_map + c_mcmc:6.1f} s CPU "
          f"(issue 9: at most 30 s on one core)")

if __name__ == "__main__":
    main()
