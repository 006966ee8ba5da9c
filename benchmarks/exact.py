"""Speed of the exact path: the compiled kernel against the numpy reference and a batch-1 loop, one run.

Inputs: perturbed seed designs (benchmarks/forward.py's generator) with manufacturing errors of the seed
study's size as geometry (model.deviations.exact_arguments: pin radius, radial and angular position, housing
offset, eccentricity, profile size, per-tooth pitch), at random crank phases.  Prints samples per second
(one sample = one design at one crank phase) of
  1. the exact clearance as the Monte Carlo calls it (free angles and clearances, refine_closing=False):
     clearance(..., engine="numpy") in chunks of model.batch.CHUNK (the reference), engine="compiled" in
     one call on 1 and on 2 numba threads, and loops of batch-size-1 calls of both engines;
  2. the exact whole stage, stage_outputs(..., clearance_model="exact") (clearance, loads at +-T_c, wind-up at
     +-B), with the compiled kernel and with the numpy reference (CLEARANCE_MODELS["exact"] pointed at the
     numpy engine for this measurement only), against the issue's target of 10^5 /s on one core, and the
     `consistent` stage for comparison;
  3. the tolerance pipeline, `topomod tolerance study/seed.toml --samples N --phases 8 --no-sobol
     --set monte_carlo.clearance_model=...` in process, for exact (compiled and numpy) and consistent, against
     a loop of batch-1 calls of the pipeline's per-sample function (montecarlo.evaluate_draws, 8 phases);
and the ratios.  Sections 1-2 take CPU time on one numba thread (time.process_time) unless said, best of
three; section 3 wall time of one run (it includes the regression contributions and the report tables).

Run: ``.venv/bin/python benchmarks/exact.py`` (or ``make bench``).  A warm-up call loads (or, after an
install, compiles) the kernels first; that time is excluded here (docs/model.md gives it).
"""

from __future__ import annotations

import contextlib
import functools
import io
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numba
import numpy as np

from forward import BAND, MATERIAL, TORQUE, designs, rate
from tolerance import loop_rate
from topomod.model import clearance as clearance_module
from topomod.model.batch import CHUNK, take
from topomod.model.clearance import clearance
from topomod.model.deviations import Deviations, exact_arguments
from topomod.model.evaluate import stage_outputs
from topomod.study.cli import main as cli
from topomod.study.studyfile.schema import load_study
from topomod.study.tolerance.montecarlo import crank_phases

TARGET = 1e5  # exact whole stage, samples/s on one core (issue 8)
SEED = Path(__file__).resolve().parents[1] / "study" / "seed.toml"


def errors(count: int, seed: int = 2):
    """Manufacturing errors of the seed study's size (study/seed.toml, 3 sigma = the tolerance) and crank phases."""
    rng = np.random.default_rng(seed)
    n = lambda sd, shape: rng.normal(0.0, sd, shape)
    dev = Deviations(pin_radius=n(1e-3 / 3, (count, 40)), pin_radial=n(3e-3 / 3, (count, 40)),
                     pin_angular=n(np.radians(5 / 3600) / 3, (count, 40)), housing_offset_x=n(2e-3 / 3, count),
                     housing_offset_y=n(2e-3 / 3, count), eccentricity=n(2e-3 / 3, count),
                     profile_size=n(1e-3, count), tooth_pitch=n(np.radians(3 / 3600) / 3, (count, 39)))
    return dev, rng.uniform(0.0, 2 * np.pi, count)


@contextlib.contextmanager
def numpy_exact():
    """The exact clearance model by the numpy engine (for the reference timings of the whole stage only)."""
    models = clearance_module.CLEARANCE_MODELS
    original = models["exact"]
    models["exact"] = functools.partial(original, engine="numpy")
    try:
        yield
    finally:
        models["exact"] = original


def tolerance_seconds(model: str, samples: int, numpy_engine: bool = False) -> float:
    argv = ["tolerance", str(SEED), "--samples", str(samples), "--phases", "8", "--no-sobol", "--quiet",
            "--set", f"monte_carlo.clearance_model={model}"]
    start = time.perf_counter()
    with (numpy_exact() if numpy_engine else contextlib.nullcontext()), contextlib.redirect_stdout(io.StringIO()):
        assert cli(argv) == 0
    return time.perf_counter() - start


def main():
    big, ref_n, loop_n = 20_000, 4096, 100
    gear, mod = designs(big)
    dev, phase = errors(big)
    ground, kw = exact_arguments(gear, mod, dev, phase)
    exact = lambda engine, sl=slice(None): clearance(take(gear, sl), take(ground, sl), phase[sl], engine=engine,
                                                     refine_closing=False, **{k: take(v, sl) for k, v in kw.items()})

    def chunks(engine, count):
        for start in range(0, count, CHUNK):
            exact(engine, slice(start, min(start + CHUNK, count)))

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    exact("compiled", slice(0, 1))
    exact("compiled")  # warm-up: loads (or compiles) the serial and the parallel kernel
    rates = {"numpy": rate(ref_n, lambda: chunks("numpy", ref_n)),
             "compiled, 1 thread": rate(big, lambda: exact("compiled"))}
    if threads >= 2:
        numba.set_num_threads(2)
        rates["compiled, 2 threads (wall)"] = rate(big, lambda: exact("compiled"), clock=time.perf_counter)
        numba.set_num_threads(1)
    rates["loop numpy"] = rate(loop_n, lambda: [exact("numpy", slice(i, i + 1)) for i in range(loop_n)], 1)
    rates["loop compiled"] = rate(loop_n, lambda: [exact("compiled", slice(i, i + 1)) for i in range(loop_n)], 1)
    ref = rates["numpy"]
    print(f"1. exact clearance (Monte Carlo call), {big} perturbed seed designs with errors at random phases, "
          f"samples/s; CPU time, best of 3, ratios in this run")
    for key, r in rates.items():
        print(f"  {key:34s} {r:12.0f} /s   x{r / ref:7.2f} numpy")

    stage_n = 8192

    def stage(model, sl):
        return stage_outputs(take(gear, sl), MATERIAL, take(mod, sl), disc_torque=TORQUE, band_torque=BAND,
                             deviations=take(dev, sl), phase=phase[sl], clearance_model=model)

    stage("exact", slice(0, stage_n))
    srates = {"exact, compiled": rate(stage_n, lambda: stage("exact", slice(0, stage_n))),
              "consistent": rate(stage_n, lambda: stage("consistent", slice(0, stage_n)))}
    with numpy_exact():
        srates["exact, numpy reference"] = rate(ref_n, lambda: stage("exact", slice(0, ref_n)), repeat=1)
    srates["exact, loop of batch-1 calls"] = rate(
        loop_n, lambda: [stage("exact", slice(i, i + 1)) for i in range(loop_n)], repeat=1)
    numba.set_num_threads(threads)
    ref = srates["exact, numpy reference"]
    print(f"2. stage_outputs with deviations (clearance, loads at +-T_c, wind-up at +-B), {stage_n} samples, 1 thread")
    for key, r in srates.items():
        print(f"  {key:34s} {r:12.0f} /s   x{r / ref:7.2f} numpy   {r / TARGET:6.3f} of the target 1e5 /s")

    n = 4000
    for model in ("exact", "consistent"):  # warm-up: the kernels the pipeline uses beyond sections 1-2
        tolerance_seconds(model, 256)
    seconds = {"exact, compiled": tolerance_seconds("exact", n), "consistent": tolerance_seconds("consistent", n),
               "exact, numpy reference": tolerance_seconds("exact", n, numpy_engine=True)}
    study = load_study(SEED)
    loop = loop_rate(study, "exact", 40, crank_phases(study.gear.pins, study.gear.teeth, 8, tooth_errors=True))
    print(f"3. topomod tolerance study/seed.toml --samples {n} --phases 8 --no-sobol, in process, "
          f"{numba.get_num_threads()} numba threads, wall time of one run")
    for key, s in seconds.items():
        print(f"  {key:34s} {s:8.2f} s   {n * 8 / s:10.0f} sample-phases/s   "
              f"x{seconds['exact, numpy reference'] / s:6.2f} numpy   x{n * 8 / s / loop:6.1f} batch-1 loop")
    print(f"  {'exact, loop of batch-1 evaluate_draws':34s} {'':8s}     {loop:10.0f} sample-phases/s")


if __name__ == "__main__":
    main()
