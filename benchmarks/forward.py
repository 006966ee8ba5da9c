"""Speed of the batched forward model against a loop of batch-size-1 calls, measured in one run.

Prints samples per second of
  1. the closed-form load solve: `consistent` clearance + load distribution of
     one sense, on 10^5 perturbed designs, evaluated chunk by chunk as the Monte
     Carlo pipeline does (topomod.model.batch.CHUNK samples per call);
  2. the whole stage (evaluate_stage: clearance, load at +-T_c, wind-up at +-B)
     on the same 10^5 designs in one call (per-pin results of every sample kept);
  3. the exact clearance path (point-to-profile distance, take-up) on 2000 designs, as the
     Monte Carlo uses it (free angles and clearances) and with every pin's closing angle;
and for each the ratio against calling the same public function once per
sample (batch size 1) on a subset, in the same process.  Single-threaded:
the numpy element-wise kernels use one core.

Run: ``.venv/bin/python benchmarks/forward.py`` (or ``make bench``).
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from topomod.model.batch import CHUNK, take
from topomod.model.clearance import clearance
from topomod.model.evaluate import evaluate_stage, flank_load
from topomod.model.params import Gear, Material, Modification, Relief

MATERIAL = Material(youngs_modulus=2.06e5, poisson_ratio=0.3)
TORQUE, BAND = 230e3, 0.03 * 418.18e3 * 0.55


def designs(count: int, seed: int = 1):
    """The seed gear with manufacturing-sized perturbations of every dimension and of the modification."""
    rng = np.random.default_rng(seed)
    n = lambda mean, sd: mean + rng.normal(0.0, sd, count)
    gear = Gear(pins=40, teeth=39, pin_circle_radius=n(114.5, 0.002), pin_radius=n(5.0, 0.001),
                eccentricity=n(2.2, 0.001), face_width=10.0)
    relief = Relief(working_segment=(np.pi / 6, 3 * np.pi / 4), root_clearance=n(0.04, 0.002),
                    tip_clearance=n(0.04, 0.002), exponent=n(5 * np.sqrt(2), 0.05))
    mod = Modification(rotation=n(0.02 / 85.8, 2e-6), equidistant=n(0.0, 0.0005) + 0.001, relief=relief)
    return gear, mod


def rate(count: int, fn, repeat: int = 3, clock=time.process_time) -> float:
    """``count`` over the best of ``repeat`` calls of ``fn`` on ``clock`` (CPU time by default) [1/s]."""
    best = np.inf
    for _ in range(repeat):
        start = clock()
        fn()
        best = min(best, clock() - start)
    return count / best


def per_second(count: int, fn) -> float:
    """Wall-clock rate of one call."""
    return rate(count, fn, 1, clock=time.perf_counter)


def load_solve(gear, mod):
    clr = clearance(gear, mod, 0.0, model="consistent")
    return flank_load(gear, MATERIAL, clr, TORQUE, 1, hertz="corrected", approach="puttock-thwaite")


def chunked_load_solve(gear, mod, count):
    for start in range(0, count, CHUNK):
        sl = slice(start, min(start + CHUNK, count))
        load_solve(take(gear, sl), take(mod, sl))


def single(gear, mod, i):
    sl = slice(i, i + 1)
    return take(gear, sl), take(mod, sl)


def report(name, batched, looped):
    print(f"{name:44s} {batched:12.0f} /s   loop of batch-1 calls {looped:9.0f} /s   ratio {batched / looped:7.1f}")


def main():
    big, loop_n, exact_n, exact_loop_n = 100_000, 300, 2000, 40
    gear, mod = designs(big)
    load_solve(*single(gear, mod, 0))  # warm up imports and caches
    rate = per_second(big, lambda: chunked_load_solve(gear, mod, big))
    loop = per_second(loop_n, lambda: [load_solve(*single(gear, mod, i)) for i in range(loop_n)])
    report("closed-form load solve (10^5, chunked)", rate, loop)

    stage = lambda g, m: evaluate_stage(g, MATERIAL, m, disc_torque=TORQUE, band_torque=BAND,
                                        clearance_model="consistent")
    rate = per_second(big, lambda: stage(gear, mod))
    loop = per_second(loop_n, lambda: [stage(*single(gear, mod, i)) for i in range(loop_n)])
    report("whole stage, consistent (10^5, one call)", rate, loop)

    g2, m2 = designs(exact_n, seed=2)
    for refine, label in ((False, "take-up and clearances"), (True, "+ every pin's closing angle")):
        exact = lambda g, m: clearance(g, m, 0.0, model="exact", refine_closing=refine)
        rate = per_second(exact_n, lambda: exact(g2, m2))
        loop = per_second(exact_loop_n, lambda: [exact(*single(g2, m2, i)) for i in range(exact_loop_n)])
        report(f"exact path, {label} ({exact_n})", rate, loop)


if __name__ == "__main__":
    main()
