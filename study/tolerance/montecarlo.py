"""Monte Carlo propagation of the tolerances: draws, crank phases, worst case, chunk tasks.

A run is a sequence of chunks of :data:`CHUNK` samples (a power of two, never
dependent on the number of workers).  Chunk ``i`` of a plain Monte Carlo run draws
from its own stream, child ``i`` of the run's named stream (``monte_carlo``, or
``allocation_verification``: :mod:`topomod.streams`); chunk ``i`` of a quasi Monte
Carlo run is the segment ``[i*CHUNK, (i+1)*CHUNK)`` of one Sobol sequence scrambled
by its stream (``quasi_monte_carlo`` or ``allocation_draws``; ``fast_forward``).  With
``[monte_carlo] discs = 2`` a sample is the two-disc unit (:func:`unit_rows`): its row of uniforms holds disc
B's own errors after disc A's (ToleranceModel.layout_b), from the same chunk stream.  Each sample is evaluated
at K crank phases
psi_k = (2 pi/z_p)(floor(k N/K) + (k + 1/2)/K), N = z_p over one crank turn or
z_p*z_c over one output turn when tooth errors are on, and keeps its worst case.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import qmc

from topomod import streams
from topomod.model.stage import stage_arguments
from topomod.model.batch import take_rows
from topomod.model.evaluate import stage_outputs

from topomod.study.studyfile.tolerances import MC_OUTPUTS, SENSED_OUTPUTS

__all__ = ["CHUNK", "crank_phases", "ChunkSpec", "draws", "evaluate_draws", "run_chunk", "OUTPUT_NAMES"]

#: Samples per chunk (a power of two: Sobol segments stay balanced).
CHUNK = 4096

#: Reductions over a sample's K crank phases (tolerances.MC_OUTPUTS): the worst case, or the peak-to-peak of the
#: transmission error (the loaded output angle's max - min over the phases).
REDUCTIONS = {"max": np.max, "min": np.min, "ptp": np.ptp}

#: Outputs of every sample, in the units of ``topomod evaluate --json`` (the loads and the torsional stiffness per
#: torque sense and the worse of the two: topomod.study.studyfile.tolerances.MC_OUTPUTS).
OUTPUT_NAMES = tuple(MC_OUTPUTS)


def crank_phases(pins: int, teeth: int, count: int, tooth_errors: bool) -> np.ndarray:
    """The K crank phases of the issue: psi_k = (2 pi/z_p)(floor(k N/K) + (k + 1/2)/K) [rad]."""
    turns = pins * teeth if tooth_errors else pins
    k = np.arange(count)
    return 2.0 * np.pi / pins * (np.floor(k * turns / count) + (k + 0.5) / count)


@dataclass(frozen=True)
class ChunkSpec:
    """Everything a chunk task needs (sent once per worker)."""

    study: object
    """topomod.study.studyfile.schema.Study with tolerances."""
    method: str
    """'mc' or 'qmc'."""
    seed: int
    """The run's seed; the draws come from its named stream (topomod.streams)."""
    phases: np.ndarray
    """Crank phases of every sample [rad]."""
    samples: int
    """Total samples of the run (the last chunk may be shorter)."""
    scales: dict | None = None
    """Width factor per error (allocation), None for the stated widths."""
    keep_inputs: int = 0
    """Samples at the start of the run whose error values are returned (regression)."""
    stream: str | None = None
    """Named random stream of the draws (topomod.streams.STREAMS); None: 'monte_carlo' or 'quasi_monte_carlo'."""

    @property
    def random_stream(self) -> str:
        return self.stream or ("quasi_monte_carlo" if self.method == "qmc" else "monte_carlo")
    clearance_model: str | None = None
    """Clearance model of the run; None: the study's ``[monte_carlo] clearance_model`` (exact by default)."""

    @property
    def chunks(self) -> int:
        return math.ceil(self.samples / CHUNK)


def draws(spec: ChunkSpec, index: int) -> np.ndarray:
    """Uniform draws ``(n, D)`` of chunk ``index``."""
    tol = spec.study.tolerances
    n = min(CHUNK, spec.samples - index * CHUNK)
    if spec.method == "qmc":
        engine = qmc.Sobol(d=tol.dimension, scramble=True, seed=streams.generator(spec.seed, spec.random_stream))
        if index:  # fast_forward(0) is refused by scipy
            engine.fast_forward(index * CHUNK)
        return engine.random(n)
    rng = np.random.default_rng(streams.child(streams.stream(spec.seed, spec.random_stream), index))
    first = rng.random((n, tol.disc_dimension))
    if tol.dimension == tol.disc_dimension:
        return first
    # two discs: disc B's own block after disc A's, from the same stream (disc A draws what one disc would)
    return np.concatenate([first, rng.random((n, tol.dimension - tol.disc_dimension))], axis=1)


def model_for(study, requested=None) -> str:
    """The clearance model of a tolerance run: ``requested`` or ``[monte_carlo] clearance_model``."""
    return requested or study.monte_carlo.clearance_model


def evaluate_draws(study, u: np.ndarray, phases: np.ndarray, scales=None, clearance_model=None) -> dict:
    """Worst case over the crank phases of every sample's outputs, ``(n,)`` each, JSON units (:data:`OUTPUT_NAMES`).

    An output of one value per torque sense is reduced over the phases sense by sense; the worse of the two senses
    is then the worse of the two worst cases (the worst over phases and senses).  The transmission error is the
    peak-to-peak over the K phases of the loaded output angle of each sense: K phases spread over the period the
    errors need sample it only coarsely (a lower bound; 0 at K = 1; docs/tolerance.md section 2).  Interference at any phase makes
    the sample interfering: its load outputs are NaN.
    """
    n, k = u.shape[0], phases.size
    rows = np.repeat(np.arange(n), k)
    out = (unit_rows if study.tolerances.discs == 2 else stage_rows)(study, u, rows, np.tile(phases, n), scales,
                                                                      model_for(study, clearance_model))
    result = {}
    interference = out["interference"].reshape(n, k).any(axis=1)
    for name, (worst, key, factor) in MC_OUTPUTS.items():
        if key is None:
            continue
        values = out[key].reshape(n, k) * factor
        with np.errstate(invalid="ignore"):
            reduced = REDUCTIONS[worst](values, axis=1)
        result[name] = np.where(interference, np.nan, reduced)
    for name, senses in SENSED_OUTPUTS.items():
        pick = np.minimum if MC_OUTPUTS[name][0] == "min" else np.maximum
        result[name] = pick(*(result[s] for s in senses))
    result["interference"] = interference
    result["converged"] = out["converged"].reshape(n, k).all(axis=1)
    return result


def stage_rows(study, u: np.ndarray, rows: np.ndarray, phase: np.ndarray, scales, clearance_model: str) -> dict:
    """One disc at the study's disc share: topomod.model.evaluate.stage_outputs on the (sample, phase) rows ``rows``
    of the draws ``u`` ``(n, D)``."""
    n = u.shape[0]
    dev, mod, crank_clearance = study.tolerances.errors(u, study, scales)
    return stage_outputs(
        take_rows(study.gear, rows, n), study.material, take_rows(mod, rows, n),
        deviations=take_rows(dev, rows, n), phase=phase,
        rated_output_torque=study.load.rated_output_torque, disc_share=study.load.disc_share,
        **stage_arguments(study.load, study.options,
                          crank_bearing_clearance=np.broadcast_to(crank_clearance, (n,))[rows],
                          clearance_model=clearance_model))


def unit_rows(study, u: np.ndarray, rows: np.ndarray, phase: np.ndarray, scales, clearance_model: str) -> dict:
    """The two-disc unit (``[monte_carlo] discs = 2``): topomod.model.reducer.unit_outputs on the (sample, phase)
    rows, disc A at each phase and disc B at phase + pi, each with its own errors (ToleranceModel.disc_errors) on
    the shared pins, the output torque T_c/disc_share split between them as the model computes it."""
    from topomod.model.reducer import unit_outputs  # scipy's elementwise root finder: only for two discs

    n = u.shape[0]
    dev_a, mod_a, dev_b, mod_b, crank_clearance = study.tolerances.disc_errors(u, study, scales)
    load, options = study.load, study.options
    return unit_outputs(
        take_rows(study.gear, rows, n), study.material, take_rows(mod_a, rows, n),
        modification_b=take_rows(mod_b, rows, n), deviations=take_rows(dev_a, rows, n),
        deviations_b=take_rows(dev_b, rows, n), phase=phase, output_torque=load.output_torque,
        rated_output_torque=load.rated_output_torque, band=options.lost_motion_band,
        crank_bearing_clearance=np.broadcast_to(crank_clearance, (n,))[rows],
        crank_circle_radius=load.crank_circle_radius, clearance_model=clearance_model, hertz=options.hertz,
        approach=options.approach)


def run_chunk(spec: ChunkSpec, index: int) -> dict:
    """The task of one chunk: draws, evaluation, worst case; plus the error values of the first samples."""
    u = draws(spec, index)
    result = evaluate_draws(spec.study, u, spec.phases, spec.scales, spec.clearance_model)
    start = index * CHUNK
    if start < spec.keep_inputs:
        keep = min(u.shape[0], spec.keep_inputs - start)
        values = spec.study.tolerances.values(u[:keep], spec.scales)  # in layout order: ToleranceModel.value_layout
        result["inputs"] = np.concatenate([values[name] for name in spec.study.tolerances.layout], axis=1)
    result["index"] = index
    return result
