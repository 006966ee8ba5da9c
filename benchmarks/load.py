"""Speed of the closed-form load solve: the compiled kernel against the numpy reference and a batch-1 loop, one run.

Inputs as in issue 8: 10^5 perturbed seed designs (benchmarks/forward.py's generator), their `consistent`
clearances at crank phase 0 computed beforehand, 19 right-flank pins, corrected Hertz, Puttock-Thwaite,
T_c = 230 N*m.  Prints designs per second of
  1. model.load.load_distribution, engine="numpy" (the reference), in chunks of model.batch.CHUNK designs
     as the Monte Carlo pipeline calls it (stage_outputs is chunked);
  2. the same with engine="compiled" (the default), same chunks, and in one call;
  3. the kernel alone (model.load_kernel.solve on the prepared arrays: Newton and pin forces, no numpy
     set-up, stress or result arrays), on 1 and on 2 numba threads;
  4. a loop of batch-size-1 load_distribution calls (both engines) on a subset;
  5. the Monte Carlo's forward model stage_outputs (consistent clearance, load at +-T_c, wind-up at +-B) with each
     engine, for the share of the load solve in it; without and with the torsional stiffness as the Monte Carlo
     asks for it (rated_output_torque = TORQUE/0.55, disc_share = 0.55: two more wind-ups per sense; all four solves
     of a sense from one set-up and one kernel call, model.load.load_and_approaches);
and the ratios between them and against the issue's target (2 x 10^6 /s on one core).  Each figure is the
best of three repetitions.  The numpy parts run on one thread; the kernel on one numba thread unless said.

Run: ``.venv/bin/python benchmarks/load.py`` (or ``make bench``).  The first run after an install also
compiles the kernel (cached next to model/load_kernel.py); that time is excluded here (a warm-up call).
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numba
import numpy as np

from forward import BAND, MATERIAL, TORQUE, designs, rate
from topomod.model.batch import CHUNK, take
from topomod.model.clearance import clearance
from topomod.model.evaluate import stage_outputs
from topomod.model.load import STEP_TOL, _prepare, load_distribution
from topomod.model.load_kernel import solve

TARGET = 2e6  # designs/s on one core (issue 8)
SHARE = 0.55  # disc share of the output torque, as the seed's Monte Carlo


def best_rate(count: int, fn, repeat: int = 3) -> float:
    """Wall-clock rate, best of ``repeat`` calls (forward.rate)."""
    return rate(count, fn, repeat, clock=time.perf_counter)


def main():
    big, loop_n = 100_000, 300
    gear, mod = designs(big)
    clr = clearance(gear, mod, 0.0, model="consistent")
    lever = np.where(clr.flank == 1, np.abs(clr.arm), 0.0)
    clear = np.where(clr.flank == 1, clr.clearance, np.nan)
    phi = clr.phi
    kw = dict(hertz="corrected", approach="puttock-thwaite")

    def chunks(engine):
        for start in range(0, big, CHUNK):
            sl = slice(start, min(start + CHUNK, big))
            load_distribution(take(gear, sl), MATERIAL, lever[sl], clear[sl], TORQUE, phi=phi[sl], engine=engine, **kw)

    def single(engine, i):
        sl = slice(i, i + 1)
        load_distribution(take(gear, sl), MATERIAL, lever[sl], clear[sl], TORQUE, phi=phi[sl], engine=engine, **kw)

    p = _prepare(gear, MATERIAL, lever, clear, TORQUE, phi, kw["hertz"], kw["approach"])
    kernel_args = (p["unit"], p["lev"], p["clr"], p["torque"], p["alpha"], p["beta"])
    kernel = lambda: solve(*kernel_args, tol=1e-12, max_iter=60, step_tol=STEP_TOL, forces=True)

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    single("compiled", 0)  # warm-up: loads (or compiles) the kernel
    rates = {}
    rates["numpy"] = best_rate(big, lambda: chunks("numpy"))
    rates["compiled"] = best_rate(big, lambda: chunks("compiled"))
    rates["compiled, one call"] = best_rate(big, lambda: load_distribution(gear, MATERIAL, lever, clear, TORQUE,
                                                                           phi=phi, **kw))
    rates["kernel, 1 thread"] = best_rate(big, kernel)
    if threads >= 2:
        numba.set_num_threads(2)
        rates["kernel, 2 threads"] = best_rate(big, kernel)
        numba.set_num_threads(1)
    rates["loop numpy"] = best_rate(loop_n, lambda: [single("numpy", i) for i in range(loop_n)], repeat=1)
    rates["loop compiled"] = best_rate(loop_n, lambda: [single("compiled", i) for i in range(loop_n)], repeat=1)
    stiffness = dict(rated_output_torque=TORQUE / SHARE, disc_share=SHARE)  # as the Monte Carlo passes them
    stage = lambda engine, **kw: stage_outputs(gear, MATERIAL, mod, disc_torque=TORQUE, band_torque=BAND,
                                               engine=engine, **kw)
    stage_n = 20_000
    gear, mod = take(gear, slice(0, stage_n)), take(mod, slice(0, stage_n))
    rates["stage numpy"] = best_rate(stage_n, lambda: stage("numpy"))
    rates["stage compiled"] = best_rate(stage_n, lambda: stage("compiled"))
    rates["stage numpy, stiffness"] = best_rate(stage_n, lambda: stage("numpy", **stiffness))
    rates["stage compiled, stiffness"] = best_rate(stage_n, lambda: stage("compiled", **stiffness))
    numba.set_num_threads(threads)

    ref = rates["numpy"]
    print(f"closed-form load solve, {big} perturbed seed designs, 19 pins, designs/s (best of 3); ratios in this run")
    lines = [("load_distribution, numpy reference, chunks of %d" % CHUNK, "numpy"),
             ("load_distribution, compiled, chunks of %d" % CHUNK, "compiled"),
             ("load_distribution, compiled, one call", "compiled, one call"),
             ("kernel alone, 1 thread", "kernel, 1 thread"),
             ("kernel alone, 2 threads", "kernel, 2 threads"),
             ("loop of batch-1 calls, numpy", "loop numpy"),
             ("loop of batch-1 calls, compiled", "loop compiled")]
    for label, key in lines:
        if key in rates:
            r = rates[key]
            print(f"  {label:48s} {r:12.0f} /s   x{r / ref:7.2f} numpy   {r / TARGET:6.3f} of the target")
    print(f"  compiled chunks / batch-1 compiled loop: {rates['compiled'] / rates['loop compiled']:.0f}x; "
          f"kernel 2 threads / 1 thread: {rates.get('kernel, 2 threads', np.nan) / rates['kernel, 1 thread']:.2f}")
    for label, suffix in (("load +-T_c, wind-up +-B", ""),
                          ("and stiffness at 0.5, 1.0 x TORQUE/0.55 as the Monte Carlo", ", stiffness")):
        numpy_, compiled = rates["stage numpy" + suffix], rates["stage compiled" + suffix]
        print(f"stage_outputs (consistent, {label}), {stage_n} designs: numpy {numpy_:.0f} /s, "
              f"compiled {compiled:.0f} /s, x{compiled / numpy_:.2f}")


if __name__ == "__main__":
    main()
