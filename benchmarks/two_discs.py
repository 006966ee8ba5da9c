"""The two-disc unit (model/reducer.py) under the seed study's tolerances: its cost against the one-disc Monte Carlo
forward model, and the torque split it gives, one run.

Draws 4096 samples of study/seed.toml's [tolerances] twice (numpy's default_rng(2026), a benchmark's own stream):
disc A takes the first draw, disc B the second, except for the errors of the pins and the housing, which are one
set seen by both discs (disc B takes disc A's pin radius, radial and angular position and housing offset); the
eccentricity, crank phase, profile size and shift and tooth pitch errors and the as-ground modification are each
disc's own.  Each sample at a uniform crank phase, `consistent` clearance.  Prints the CPU time
(time.process_time) of
  1. model.evaluate.stage_outputs for disc A (one disc at the study's T_c and band torque; the one-disc Monte Carlo);
  2. model.reducer.evaluate_reducer for the two discs (split at T_c/disc_share, at the band and over the stiffness
     range, both senses);
  3. model.reducer.unit_outputs (the same and each disc's load distribution at its torque, both senses: what a
     two-disc Monte Carlo calls: ``topomod tolerance --discs 2``, study/tolerance/montecarlo.py unit_rows);
their ratio, and the percentiles of the share of disc A and of the heavier disc at T_c/disc_share.

Run: ``.venv/bin/python benchmarks/two_discs.py``.  The load kernel's first call compiles it (a warm-up call here).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from topomod.model.evaluate import stage_outputs
from topomod.model.reducer import evaluate_reducer, unit_outputs
from topomod.model.stage import stage_arguments
from topomod.study.studyfile.schema import load_study

SAMPLES = 4096
PIN_FIELDS = ("pin_radius", "pin_radial", "pin_angular", "housing_offset_x", "housing_offset_y")


def main() -> None:
    study = load_study(Path(__file__).resolve().parents[1] / "study" / "seed.toml",
                       ["options.clearance_model=consistent"])
    tol, load, opts = study.tolerances, study.load, study.options
    rng = np.random.default_rng(2026)
    dev_a, mod_a, _ = tol.errors(rng.random((SAMPLES, tol.dimension)), study)
    dev_b, mod_b, _ = tol.errors(rng.random((SAMPLES, tol.dimension)), study)
    dev_b = dataclasses.replace(dev_b, **{name: getattr(dev_a, name) for name in PIN_FIELDS})
    phase = rng.uniform(0.0, 2.0 * np.pi, SAMPLES)
    common = dict(clearance_model="consistent", hertz=opts.hertz, approach=opts.approach)
    arguments = stage_arguments(load, opts, clearance_model="consistent")
    stage_outputs(study.gear, study.material, study.modification, **arguments)  # warm-up (kernel compile/cache)

    start = time.process_time()
    stage_outputs(study.gear, study.material, mod_a, deviations=dev_a, phase=phase, **arguments)
    one = time.process_time() - start
    start = time.process_time()
    inputs = dict(modification_b=mod_b, deviations=dev_a, deviations_b=dev_b, phase=phase,
                  output_torque=load.output_torque, rated_output_torque=load.rated_output_torque,
                  band=opts.lost_motion_band, **common)
    unit = evaluate_reducer(study.gear, study.material, mod_a, **inputs)
    two = time.process_time() - start
    start = time.process_time()
    outputs = unit_outputs(study.gear, study.material, mod_a, **inputs)
    full = time.process_time() - start
    print(f"{SAMPLES} samples, CPU time: one disc (stage_outputs) {one:.2f} s, two discs (evaluate_reducer) "
          f"{two:.2f} s, ratio {two / one:.1f}; {two / SAMPLES * 1e3:.2f} ms per sample; unit_outputs {full:.2f} s")
    print("unit_outputs, clockwise: teeth in contact of the heavier disc p01 %.0f p50 %.0f; larger F_max p50 %.1f "
          "p99 %.1f N"
          % tuple(np.nanpercentile(outputs["teeth_in_contact"], [1, 50]).tolist()
                  + np.nanpercentile(outputs["max_contact_force"], [50, 99]).tolist()))
    ok = ~unit.interference
    share = unit.share[ok]
    heavier = np.max(np.maximum(share, 1.0 - share), axis=-1)
    print(f"interference {np.mean(unit.interference):.4f}, converged {np.mean(unit.converged):.4f}")
    print("share of disc A at T = %.2f N*m, clockwise: p01 %.3f p50 %.3f p99 %.3f"
          % ((load.output_torque / 1e3,) + tuple(np.percentile(share[:, 0], [1, 50, 99]))))
    print("heavier disc (worse sense): p50 %.3f p90 %.3f; above disc_share %.2f in %.1f %% of the samples"
          % (np.median(heavier), np.percentile(heavier, 90), load.disc_share, 100 * np.mean(heavier > load.disc_share)))


if __name__ == "__main__":
    main()
