"""Speed of the tolerance-study pipeline (sampling, clearance, load, backlash), measured in one run.

Prints sample-phases per second (one sample of the errors evaluated at one crank
phase) of the seed study's tolerances
  1. with the closed-form clearance (`consistent`, SPEC section 5 terms) for 10^6
     sample-phases (125 000 samples x 8 phases), in process and on 2 local processes;
  2. with the exact clearance path on 2048 samples x 8 phases;
and the ratio of each against a loop calling the same public function
(topomod.study.tolerance.montecarlo.evaluate_draws) with batch size 1.

Run: ``.venv/bin/python benchmarks/tolerance.py`` (or ``make bench``).
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pathlib import Path

import numpy as np

from topomod.study.tolerance.executors import InProcess, Processes
from topomod.study.tolerance.montecarlo import crank_phases, evaluate_draws
from topomod.study.tolerance.propagation import run_tolerance
from topomod.study.studyfile.schema import load_study

SEED = Path(__file__).resolve().parents[1] / "study" / "seed.toml"


def timed(fn):
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def loop_rate(study, model, count, phases):
    rng = np.random.default_rng(0)
    u = rng.random((count, study.tolerances.dimension))
    seconds = timed(lambda: [evaluate_draws(study, u[i:i + 1], phases, clearance_model=model)
                             for i in range(count)])
    return count * phases.size / seconds


def main():
    study = load_study(SEED)
    k = 8
    phases = crank_phases(study.gear.pins, study.gear.teeth, k, tooth_errors=True)
    samples = 125_000
    run = lambda executor, n, model: run_tolerance(study, samples=n, phases=k, seed=1, sobol=False,
                                                   executor=executor, clearance_model=model)
    run(InProcess(), 4096, "consistent")  # warm up
    one = timed(lambda: run(InProcess(), samples, "consistent"))
    with Processes(2) as ex:
        run(ex, 8192, "consistent")  # start the workers
        two = timed(lambda: run(ex, samples, "consistent"))
    loop = loop_rate(study, "consistent", 200, phases)
    total = samples * k
    print(f"closed form, 10^6 sample-phases, in process : {one:6.2f} s  {total / one:10.0f} /s  "
          f"ratio to batch-1 loop ({loop:.0f} /s) {total / one / loop:6.1f}")
    print(f"closed form, 10^6 sample-phases, 2 processes: {two:6.2f} s  {total / two:10.0f} /s  "
          f"ratio to batch-1 loop {total / two / loop:6.1f}")
    exact_n = 2048
    ex_time = timed(lambda: run(InProcess(), exact_n, "exact"))
    ex_loop = loop_rate(study, "exact", 20, phases)
    print(f"exact path, {exact_n} x {k} sample-phases, in process: {ex_time:6.2f} s  "
          f"{exact_n * k / ex_time:10.0f} /s  ratio to batch-1 loop ({ex_loop:.0f} /s) "
          f"{exact_n * k / ex_time / ex_loop:6.1f}")


if __name__ == "__main__":
    main()
