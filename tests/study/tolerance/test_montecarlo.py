"""The Monte Carlo forward model per sample (study/tolerance/montecarlo.py): both senses of torque and the torsional
stiffness (issue 12 items 3 and 4), checked against the per-pin results of evaluate_stage on the same samples,
reduced here without the Monte Carlo's reduction code."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from topomod.model.deviations import exact_arguments, first_order_gap
from topomod.model.evaluate import evaluate_stage, flank_windup
from topomod.model.stage import stage_arguments
from topomod.study.studyfile.schema import load_study, load_study_text
from topomod.model.errors import ModelInputError
from topomod.study.studyfile.tolerances import SENSED_OUTPUTS
from topomod.study.tolerance.montecarlo import OUTPUT_NAMES, ChunkSpec, crank_phases, evaluate_draws, run_chunk
from topomod.study.tolerance.propagation import run_tolerance

SEED = Path(__file__).resolve().parents[3] / "study" / "seed.toml"
#: N*mm/rad -> N*m/arcmin, written out (1e-3 N*m per N*mm, pi/(180*60) rad per arcmin).
TO_NM_PER_ARCMIN = 1e-3 * math.pi / (180.0 * 60.0)
#: rad -> arcsec, written out.
TO_ARCSEC = 180.0 * 3600.0 / math.pi


@pytest.fixture(scope="module")
def seed_study():
    return load_study(SEED)


# the exact take-up is solved to ~1e-11 mm of clearance, each sense on its own: against the ~1.5 um approach at T_c
# that is up to ~1e-8 relative in a load (1.1e-9 seen in F_max); the closed forms are symmetric to rounding
SYMMETRY_RTOL = {"consistent": 1e-9, "exact": 1e-8}

#: Absolute tolerance of a transmission error [arcsec]: rounding with the closed forms; with the exact path a
#: difference of free angles each solved to ~1e-11 mm of clearance, ~2.3e-13 rad = 5e-8 arcsec at the 85.8 mm arm
#: (2e-8 arcsec at the arm, times the two ends of the difference and a margin): 1e-7.  Relative to the seed's
#: 0.23 arcsec that is 4e-7, above SYMMETRY_RTOL, which holds for the loads.
TE_ATOL = {"consistent": 1e-9, "exact": 1e-7}


@pytest.mark.parametrize("model", ["consistent", "exact"])
def test_the_centre_design_gives_equal_senses(seed_study, model):
    """Every error at the centre of its distribution (common to all pins: symmetric about the eccentric axis) and
    phases at the fractions (k + 1/2)/K of their mesh periods, a set symmetric under f -> 1 - f: the worst case of
    the counterclockwise sense over the phases is that of the clockwise one (the left flank at f is the mirror of
    the right at 1 - f).  An analytic symmetry: 1e-9 relative with the closed forms, 1e-8 with the exact path (its
    solver tolerance, :data:`SYMMETRY_RTOL`; the transmission error to :data:`TE_ATOL`), teeth in contact exactly;
    both clearance models."""
    study = seed_study
    psi = crank_phases(study.gear.pins, study.gear.teeth, 8, True)
    out = evaluate_draws(study, np.full((1, study.tolerances.dimension), 0.5), psi,
                         {name: 0.0 for name in study.tolerances.layout}, clearance_model=model)
    rtol = SYMMETRY_RTOL[model]
    for name, (cw, ccw) in SENSED_OUTPUTS.items():
        assert np.isfinite(out[cw]).all(), name
        atol = TE_ATOL[model] if name == "transmission_error_arcsec" else 0.0
        np.testing.assert_allclose(out[ccw], out[cw], rtol=rtol, atol=atol, err_msg=name)
        np.testing.assert_allclose(out[name], out[cw], rtol=rtol, atol=atol, err_msg=name)
    assert out["teeth_in_contact_clockwise"] == out["teeth_in_contact_counterclockwise"]


def _reference(study, u, psi, model):
    """Per sample and sense the worst case over the phases ``psi`` of the loads and the stiffness, from
    evaluate_stage's per-pin arrays (one call per phase) and flank_windup, reduced here; the errors enter as the
    first-order gaps (``consistent``) or as geometry (``exact``, deviations.exact_arguments), as the model takes
    them."""
    dev, mod, crank = study.tolerances.errors(u, study)
    load = study.load
    args = stage_arguments(load, study.options, crank_bearing_clearance=crank, clearance_model=model)
    low, high = 0.5 * load.rated_output_torque, load.rated_output_torque
    per_phase = []
    for p in psi:
        if model == "consistent":
            design, errors = mod, dict(extra_gap=first_order_gap(study.gear, dev, p))
        else:
            design, errors = exact_arguments(study.gear, mod, dev, p)
        res = evaluate_stage(study.gear, study.material, design, phase=p, **errors, **args)
        rows = {}
        for sense, result in ((1, res.load), (-1, res.load_negative)):
            windup = [flank_windup(study.gear, study.material, res.clearance, t * load.disc_share, sense,
                                   hertz=study.options.hertz, approach=study.options.approach) for t in (low, high)]
            rows[sense] = dict(teeth=result.contact.sum(axis=-1).astype(float), force=result.reference_force,
                               pin=result.forces.max(axis=-1),
                               stress=np.where(result.contact, result.stress, 0.0).max(axis=-1),
                               stiffness=(high - low) / (windup[1] - windup[0]) * TO_NM_PER_ARCMIN,
                               # the loaded output angle theta_s + beta_el,s(T_c) (without its sign and the play,
                               # which leave the peak-to-peak alone)
                               angle=(res.clearance.free_angle[:, 0 if sense == 1 else 1]
                                      + flank_windup(study.gear, study.material, res.clearance, load.disc_torque,
                                                     sense, hertz=study.options.hertz,
                                                     approach=study.options.approach)) * TO_ARCSEC)
        per_phase.append((res.interference, rows))
    bad = np.any([b for b, _ in per_phase], axis=0)
    worst = {"teeth": np.min, "force": np.max, "pin": np.max, "stress": np.max, "stiffness": np.min,
             "angle": lambda v, axis: np.max(v, axis=axis) - np.min(v, axis=axis)}
    return bad, {(sense, q): np.where(bad, np.nan, f([rows[sense][q] for _, rows in per_phase], axis=0))
                 for sense in (1, -1) for q, f in worst.items()}


@pytest.mark.parametrize("model", ["consistent", "exact"])
def test_per_sense_outputs_equal_evaluate_stage_on_the_same_samples(seed_study, model):
    """The seed's per-pin and per-tooth errors break the symmetry: the two senses differ sample by sample.  Each
    sense's worst case over K = 4 phases, and the worse of the two, against the reference above (1e-12 relative,
    with either clearance model: the compiled exact path computes each sample on its own, so the Monte Carlo's
    batches and the reference's one-phase calls give the same bits or rounding apart; teeth in contact exactly;
    NaN for the same interfering samples); both clearance models, exact the study's."""
    study = seed_study
    u = np.random.default_rng(7).random((48, study.tolerances.dimension))
    psi = crank_phases(study.gear.pins, study.gear.teeth, 4, True)
    out = evaluate_draws(study, u, psi, clearance_model=model)
    bad, ref = _reference(study, u, psi, model)
    assert np.array_equal(out["interference"], bad)
    names = {"teeth": "teeth_in_contact", "force": "max_contact_force_N", "pin": "max_pin_force_N",
             "stress": "max_contact_stress_MPa", "stiffness": "torsional_stiffness_Nm_per_arcmin",
             "angle": "transmission_error_arcsec"}
    for q, name in names.items():
        for sense, key in zip((1, -1), SENSED_OUTPUTS[name]):
            # the transmission error is a difference of angles ~1e3 times larger: 1e-9 relative
            np.testing.assert_allclose(out[key], ref[sense, q], rtol=1e-9 if q == "angle" else 1e-12, atol=0,
                                       err_msg=key)
        pick = np.fmin if q in ("teeth", "stiffness") else np.fmax
        np.testing.assert_allclose(out[name], np.where(bad, np.nan, pick(ref[1, q], ref[-1, q])), rtol=1e-9,
                                   err_msg=name)
    ok = ~bad
    assert ok.sum() >= 40
    # the senses differ: in the stress of nearly every sample, in the teeth in contact of some
    cw, ccw = SENSED_OUTPUTS["max_contact_stress_MPa"]
    assert np.mean(np.abs(out[ccw][ok] / out[cw][ok] - 1) > 1e-3) > 0.8
    cw, ccw = SENSED_OUTPUTS["teeth_in_contact"]
    assert np.any(out[ccw][ok] != out[cw][ok])


def test_a_requirement_reads_the_sense_it_names(seed_study):
    """teeth_in_contact read counterclockwise, the stress clockwise, the pin force the worse of the two: each
    requirement's violation count is that of its own output on the run's samples (recomputed from the chunk's
    per-sample outputs), and differs from what another sense would give (so the check can fail).  The limits were
    placed on the samples of the `consistent` path, which the study asks for here (with the exact path, the
    default, teeth in contact >= 7 counterclockwise is violated on the very samples of the worse sense)."""
    text = SEED.read_text().split("[requirements]")[0] + """
[requirements]
teeth_in_contact = { min = 7, torque_sense = "counterclockwise" }
max_contact_stress_MPa = { max = 1250.0, torque_sense = "clockwise" }
max_pin_force_N = { max = 1100.0 }
torsional_stiffness_Nm_per_arcmin = { min = 2500.0, torque_sense = "worse" }
""" + "[monte_carlo]" + SEED.read_text().split("[monte_carlo]")[1]
    study = load_study_text(text, name="senses", base=SEED.parent, overrides=["monte_carlo.clearance_model=consistent"])
    assert [r.key for r in study.requirements] == ["teeth_in_contact_counterclockwise",
                                                   "max_contact_stress_clockwise_MPa", "max_pin_force_N",
                                                   "torsional_stiffness_Nm_per_arcmin"]
    result = run_tolerance(study, samples=512, phases=2, seed=5, sobol=False)
    psi = crank_phases(study.gear.pins, study.gear.teeth, 2, True)
    chunk = run_chunk(ChunkSpec(study=study, method="mc", seed=5, phases=psi, samples=512), 0)
    s = result.summary
    assert set(OUTPUT_NAMES) <= set(s["outputs"])

    def count(name, limit, sense):
        v = chunk[name]
        return int(np.sum(np.isnan(v) | ((v < limit) if sense == "min" else (v > limit))))

    for r in study.requirements:
        record = s["requirements"][r.output]
        assert record["torque_sense"] == r.torque_sense and record["reads"] == r.key
        assert record["violations"] == count(r.key, r.limit, r.sense), r.output
        others = {count(k, r.limit, r.sense) for k in (r.output, *SENSED_OUTPUTS[r.output]) if k != r.key}
        assert record["violations"] not in others, r.output


@pytest.mark.parametrize("entry, fragment", [
    ('backlash_arcmin = { max = 2.8, torque_sense = "clockwise" }', "has one value for both senses"),
    ('teeth_in_contact = { min = 5, torque_sense = "both" }', "torque_sense = 'both'"),
    ('teeth_in_contact = { min = 5, torque_sense = "clockwize" }', "did you mean clockwise"),
    ('teeth_in_contact = { min = 5, torque_sense = 1 }', "torque_sense = 1"),
])
def test_a_bad_torque_sense_is_refused_in_one_line(entry, fragment):
    text = SEED.read_text().split("[requirements]")[0] + "[requirements]\n" + entry + "\n"
    with pytest.raises(ModelInputError, match="torque_sense") as info:
        load_study_text(text, name="bad")
    assert fragment in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("model", ["consistent", "exact"])
def test_transmission_error_is_the_mesh_period_series_of_the_transmission_model_at_the_mc_phases(seed_study, model):
    """Without per-pin or per-tooth errors (the centre design) the stage repeats every mesh period, and the K phases
    of the Monte Carlo lie at the fractions (k + 1/2)/K of their periods: the odd points of
    topomod.model.transmission.transmission_error sampled at 2K phases per mesh period (its own code path: the
    wind-up by flank_windup, the series by its own stacking).  Their peak-to-peak is the Monte Carlo's transmission
    error of each sense (1e-9 relative, 1e-9 arcsec; the phases differ by whole mesh periods, a rounding of psi;
    with the exact path 1e-7 arcsec, its take-up solved to ~1e-11 mm ~ 2e-8 arcsec at the 85.8 mm arm), below that
    over all 2K points, and far from 0; both clearance models."""
    from topomod.model.transmission import transmission_error

    study, k = seed_study, 8
    u = np.full((1, study.tolerances.dimension), 0.5)
    scales = {name: 0.0 for name in study.tolerances.layout}
    psi = crank_phases(study.gear.pins, study.gear.teeth, k, True)
    out = evaluate_draws(study, u, psi, scales, clearance_model=model)
    dev, mod, _ = study.tolerances.errors(u, study, scales)
    te = transmission_error(study.gear, study.material, mod, torques=(study.load.disc_torque,), deviations=dev,
                            per_mesh=2 * k, clearance_model=model, hertz=study.options.hertz,
                            approach=study.options.approach)
    assert te.period == "mesh period" and te.phase.size == 2 * k
    series = te.error[0, 0] * TO_ARCSEC            # (sense, 2K)
    for s, key in enumerate(SENSED_OUTPUTS["transmission_error_arcsec"]):
        odd = np.ptp(series[s, 1::2])
        np.testing.assert_allclose(out[key], odd, rtol=1e-9, atol=TE_ATOL[model], err_msg=key)
        assert 0.01 < odd <= np.ptp(series[s]) * (1 + 1e-12)
