"""The pipeline of ``topomod run``: every result record of a study, from which the report is a pure function.

The nominal design (:mod:`topomod.study.nominal`), then with ``[tolerances]`` the tolerance study on plain and
quasi Monte Carlo and with ``[requirements]`` the allocation (:mod:`topomod.study.tolerance`), then with
``[inference.data]`` the identification (:mod:`topomod.study.identification`, :mod:`topomod.inference.fit`).
Nothing is written here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import pandas as pd

from topomod.progress import reporter
from topomod.study.nominal.records import evaluate_study, nominal_tables, summary
from topomod.study.nominal.reducer import split_records
from topomod.study.nominal.seed_paper import seed_tables
from topomod.study.nominal.transmission import SAMPLED_DESIGNS, transmission_records

__all__ = ["Records", "build_records", "tolerance_records", "FAST_TOLERANCE", "FAST_FIT_STEPS"]


@dataclass(frozen=True)
class Records:
    """Everything a report shows, as plain tables; a report is a pure function of this."""

    study: object
    """The study (topomod.study.studyfile.schema.Study)."""
    summary: dict
    """The JSON record of the nominal design (summary.json)."""
    pins: pd.DataFrame
    """Right-flank pins: angle, arm, relief, gap and clearance of the three models, force, stress."""
    profile: pd.DataFrame
    """One tooth, standard and modified profile and the normal deviation."""
    relief: pd.DataFrame
    """Relief Delta-r_rp(phi) on the right flank."""
    torque_angle: pd.DataFrame
    """Output torque against output angle, input locked, no friction."""
    phase_sweep: pd.DataFrame
    """F_max, teeth in contact, dead band against crank phase over one mesh period."""
    seed_comparison: pd.DataFrame
    """Every published number of the seed beside this model's."""
    errata: pd.DataFrame
    """The seed's errors (SPEC section 7) and their effect on this gear."""
    readings: pd.DataFrame
    """F_max and contact set under every reading of the seed's switches (SPEC V6, E12)."""
    lost_motion: dict
    """Band torque and lost motion marks for the torque-angle figure."""
    transmission: pd.DataFrame
    """Transmission error against crank phase of the nominal design and the sampled designs, both loads and senses."""
    transmission_spectrum: pd.DataFrame
    """Amplitude of the transmission error per order per output turn, same designs."""
    transmission_meta: dict
    """Periods, phase counts, clearance models and peak-to-peak values of the transmission-error records."""
    two_disc_split: pd.DataFrame | None = None
    """The torque split of the two discs and the unit's figures against a profile-size error of disc B."""
    two_discs: dict | None = None
    """The nominal two-disc unit's per-sense figures (topomod.study.nominal.reducer.split_records)."""
    notes: list = field(default_factory=list)
    """Flags worth a sentence in the report (interference, non-convergence)."""
    tolerance: object = None
    """topomod.study.tolerance.propagation.ToleranceResult of the plain Monte Carlo run, None without [tolerances]."""
    tolerance_qmc: object = None
    """The same study with scrambled Sobol points (estimate against sample count), no Sobol indices."""
    allocation: object = None
    """study.allocation.AllocationResult, None without [requirements]."""
    phase_policy: pd.DataFrame | None = None
    """The worst-case estimates against the number of crank phases K (topomod.study.tolerance.phases), None
    without [tolerances]."""
    fit: object = None
    """topomod.inference.fit.FitOutcome of the study's [inference.data] files, None without data."""



#: Tolerance-study sizes of ``--fast`` runs (the golden report uses them).
FAST_TOLERANCE = dict(samples=4096, sobol_samples=64, allocation_samples=512)
#: emcee step cap of ``--fast`` runs (the status then says how far the chain got).
FAST_FIT_STEPS = 600


def tolerance_records(study, *, fast: bool, seed: int | None = None, executor=None, progress=None):
    """(plain MC result, QMC result, allocation) of a study with tolerances; sizes from [monte_carlo].
    ``progress``: a :class:`topomod.progress.Reporter` for their stages."""
    from topomod.study.tolerance.allocation import allocate
    from topomod.study.tolerance.propagation import run_tolerance

    mc = study.monte_carlo
    seed = mc.seed if seed is None else seed
    samples = FAST_TOLERANCE["samples"] if fast else mc.samples
    common = dict(samples=samples, phases=mc.phases, seed=seed, executor=executor,
                  stop_halfwidth=mc.stop_halfwidth, progress=progress)
    plain = run_tolerance(study, method="mc", sobol_samples=FAST_TOLERANCE["sobol_samples"] if fast
                          else mc.sobol_samples, **common)
    # the QMC comparison run: the largest power of two not above the MC sample count
    quasi = run_tolerance(study, method="qmc", sobol=False, **(common | {"samples": 1 << int(math.log2(samples))}))
    allocation = None
    if study.requirements and study.tolerances.tolerances:  # an as-ground modification alone has no width to allocate
        if fast:
            study = replace(study, allocation=replace(study.allocation, samples=FAST_TOLERANCE["allocation_samples"]))
        allocation = allocate(study, seed=seed, executor=executor, progress=progress)
    return plain, quasi, allocation


def build_records(study, *, fast: bool = False, seed: int | None = None, executor=None, progress=None) -> Records:
    """All result records of a study.  ``fast`` uses coarser curves, fewer phases and samples (CI).

    ``progress``: a :class:`topomod.progress.Reporter`; stages "nominal design", then those of the tolerance
    study, the allocation and the fit (None: silent).
    """
    with reporter(progress).stage("nominal design", 4, unit="parts") as stage:
        result = evaluate_study(study)
        s = summary(study, result)
        stage.update()
        tables = nominal_tables(study, result, fast=fast)
        stage.update()
        comparison, errata, readings = seed_tables(study, result)
        stage.update()
        two_discs = split_records(study)
        stage.update()
    designs = 1 + (SAMPLED_DESIGNS[fast] if study.tolerances is not None else 0)
    with reporter(progress).stage("transmission error", designs, unit="designs") as stage:
        transmission = transmission_records(study, fast=fast, seed=seed, stage=stage)
    sweep = tables["phase_sweep"]
    notes = []
    if s["interference"]:
        notes.append("The disc interferes with the pins (negative dead band): no load results.")
    if not s["converged"] or not bool(sweep.converged.all()):
        notes.append("An iterative solver did not converge for some evaluations; their values are flagged.")
    tolerance = tolerance_qmc = allocation = fit = phase_table = None
    if study.tolerances is not None:
        from topomod.study.tolerance.phases import FAST_POLICY, phase_policy

        tolerance, tolerance_qmc, allocation = tolerance_records(study, fast=fast, seed=seed, executor=executor,
                                                                 progress=progress)
        phase_table = phase_policy(study, **(FAST_POLICY if fast else {}),
                                   seed=study.monte_carlo.seed if seed is None else seed, progress=progress)
    if study.inference is not None and study.inference.data:
        from topomod.study.identification import fit_study

        fit = fit_study(study, study.inference.data, steps=FAST_FIT_STEPS if fast else None,
                        map_starts=1 if fast else None, progress=progress)
    return Records(study=study, summary=s, **tables, **transmission, **two_discs, seed_comparison=comparison,
                   errata=errata, readings=readings, notes=notes, tolerance=tolerance, tolerance_qmc=tolerance_qmc,
                   allocation=allocation, fit=fit, phase_policy=phase_table)
