"""Tests of model/evaluate.py: the seed case V6 and the whole-stage evaluation on batches.

V6 (SPEC section 6): T_c = 230 N*m, psi = 0, pins at 9 deg steps, lsq relief, corrected Hertz.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from topomod.model.clearance import clearance
from topomod.model.evaluate import evaluate_stage, torsional_stiffness
from topomod.model.load import load_distribution
from topomod.model.params import Modification, Relief


def run(seed, model="exact", approach="puttock-thwaite", **kw):
    return evaluate_stage(seed.gear, seed.material, kw.pop("mod", seed.topological), disc_torque=seed.disc_torque,
                          band_torque=seed.band_torque, clearance_model=model, approach=approach, **kw)


def contact_set(res):
    return set(np.flatnonzero(res.load.contact).tolist())


@pytest.mark.parametrize("model, approach, key", [
    ("paper", "puttock-thwaite", "paper"),
    ("consistent", "puttock-thwaite", "consistent"),
    ("consistent", "johnson", "johnson"),
])
def test_v6_seed_case(seed, spec_ref, printed, model, approach, key):
    """SPEC V6: paper -> 15 pins (2..16), F_max = 296.5 N; consistent -> 14 pins (3..16), 344.1 N;
    consistent + Johnson -> 13 pins, 345.5 N.

    Counts and pin numbers exactly; F_max to half a unit of the printed digit (0.05 N).
    """
    ref = spec_ref["v6"]
    res = run(seed, model, approach)
    assert res.converged
    load = res.load
    assert int(load.teeth_in_contact) == ref[f"{key}_pins"]
    if key != "johnson":
        first, last = load.pin_range()
        assert (int(first), int(last)) == (ref[f"{key}_first"], ref[f"{key}_last"])
    printed(load.reference_force, ref[f"{key}_f_max_N"], what=f"F_max {key}")


def test_v6_pin3_is_marginal_in_the_consistent_model(seed, spec_ref, printed):
    """SPEC V6: with `consistent` pin 3 is in contact by a margin of 0.03 um (delta_3 - Delta_3).

    Half a unit of the printed digit (0.005 um).
    """
    res = run(seed, "consistent")
    c, load = res.clearance, res.load
    margin = abs(c.arm[3]) / 85.8 * load.max_deformation - c.clearance[3]
    printed(margin, spec_ref["v6"]["consistent_pin3_margin_um"], scale=1e3, what="pin 3 margin")
    assert load.contact[3]


@pytest.mark.parametrize("approach", ["puttock-thwaite", "johnson"])
def test_v6_exact_and_consistent_agree_except_marginal_pins(seed, approach):
    """The exact path and `consistent` give the same contact set except pins whose margin is within the
    closed forms' error at that pin.

    A pin's margin is m_i = delta_i - Delta_i (in contact iff m_i > 0).  The two models differ in
    Delta_i off the working segment (pin 3: 1.161 vs 1.428 um; pin 16: 0.468 vs 0.470 um) and in
    delta_max (1.48 vs 1.51 um).  Puttock-Thwaite: both give pins 3..16 (exact F_max 337.4 N, no
    SPEC value).  Johnson: the sets differ at both ends, exact 3..15, consistent 4..16: pin 3 has
    margins +0.13 (exact) / -0.12 um (consistent) and pin 16 -0.001 / +0.002 um.  Asserted: every
    pin in the symmetric difference has |m_i| below the difference of the two models' m_i at that
    pin, i.e. it flips only because of the closed forms' error, and |m_i| < 0.3 um in both models.
    """
    exact, closed = run(seed, "exact", approach), run(seed, "consistent", approach)
    diff = contact_set(exact) ^ contact_set(closed)
    if approach == "puttock-thwaite":
        assert diff == set()
        assert (int(exact.load.teeth_in_contact), *map(int, exact.load.pin_range())) == (14, 3, 16)
    else:
        assert diff == {3, 16}

    def margins(res):
        return np.abs(res.clearance.arm) / 85.8 * res.load.max_deformation - res.clearance.clearance

    me, mc = margins(exact), margins(closed)
    for i in diff:
        assert abs(me[i]) < abs(me[i] - mc[i]) and abs(mc[i]) < abs(me[i] - mc[i]), i
        assert abs(me[i]) < 3e-4 and abs(mc[i]) < 3e-4, i


def test_v6_seed_force_not_reproducible(seed, spec_ref, printed):
    """SPEC V6 / E12: the seed's 393.27 N does not follow from its inputs: every reading gives 290-345.5 N,
    and with zero-clearance working pins (30..135 deg: pins 4..15, nothing else loaded) F_max is 345.5 N:
    the ceiling, since any further loaded pin takes a share of the torque and lowers F_max (so no
    reading with zero-clearance working pins can reach 393.27 N).  F_max there is independent of the
    contact approach (zero clearances: F_max = T_c/(r'_c sum (l_i/r'_c)^2)).

    Half a unit of the printed 345.5; the range check is exact.
    """
    ref = spec_ref["v6"]
    values = [float(run(seed, model, approach).load.reference_force)
              for model in ("paper", "consistent", "exact") for approach in ("puttock-thwaite", "johnson")]
    ceiling = []
    c = run(seed, "consistent").clearance
    lever = np.where(c.flank == 1, np.abs(c.arm), 0.0)
    clear = np.full(40, np.nan)
    clear[4:16] = 0.0
    for approach in ("puttock-thwaite", "johnson"):
        res = load_distribution(seed.gear, seed.material, lever, clear, seed.disc_torque, phi=c.phi, approach=approach)
        ceiling.append(float(res.reference_force))
        printed(res.reference_force, ref["zero_clearance_ceiling_N"], what=f"ceiling {approach}")
    assert ceiling[0] == pytest.approx(ceiling[1], rel=1e-12)
    assert all(ref["every_reading_low_N"] <= v <= ceiling[0] * (1 + 1e-12) for v in values), values
    assert max(values) < ref["seed_claim_N"] - 40


def _batch_and_singles(seed, model):
    rot = np.array([1e-4, 2.331e-4, 3e-4])
    phase = np.array([0.0, 0.02, 0.09])
    batch = evaluate_stage(seed.gear, seed.material, Modification(rotation=rot, relief=seed.relief),
                           disc_torque=seed.disc_torque, band_torque=seed.band_torque, phase=phase, clearance_model=model)
    singles = [evaluate_stage(seed.gear, seed.material, Modification(rotation=float(rot[s]), relief=seed.relief),
                              disc_torque=seed.disc_torque, band_torque=seed.band_torque, phase=float(phase[s]),
                              clearance_model=model) for s in range(3)]
    return batch, singles


def _assert_batch_equals_single(batch, singles):
    """Every field of sample s of the batch equals the single evaluation to 1e-12 (relative; 1e-12 mm absolute)."""
    for s, one in enumerate(singles):
        np.testing.assert_allclose(batch.clearance.clearance[s], one.clearance.clearance, rtol=0, atol=1e-12)
        np.testing.assert_allclose(batch.clearance.free_angle[s], one.clearance.free_angle, rtol=1e-12)
        assert batch.load.reference_force[s] == pytest.approx(float(one.load.reference_force), rel=1e-12)
        np.testing.assert_allclose(batch.load.forces[s], one.load.forces, rtol=1e-12, atol=0)
        for name in ("backlash", "lost_motion", "dead_band"):
            assert getattr(batch, name)[s] == pytest.approx(float(getattr(one, name)), rel=1e-12), name


def test_result_shapes_and_batch_equals_single(seed):
    """evaluate_stage on a batch (S,) gives batch-shaped fields, each sample as evaluated alone (1e-12 relative).

    `consistent` clearances: the closed forms and the load solve are per-sample, so the results agree
    to rounding.
    """
    batch, singles = _batch_and_singles(seed, "consistent")
    assert batch.clearance.gap.shape == (3, 40) and batch.clearance.free_angle.shape == (3, 2)
    assert batch.load.forces.shape == (3, 40) and batch.load.reference_force.shape == (3,)
    assert batch.backlash.shape == (3,) and batch.lost_motion.shape == (3,) and batch.windup_band.shape == (3, 2)
    _assert_batch_equals_single(batch, singles)


def test_exact_batch_equals_single_to_1e12(seed):
    """STYLE.md invariant "batch result equals single result", to 1e-12, through the exact path.

    FINDING (fixed): the exact take-up loop keeps re-evaluating the nearest points of samples
    that have converged while others iterate, each time from a new warm start, so a sample's
    clearances depend on its batch at the 1e-14 mm level (measured 1.3e-14 mm; the solver's own
    tolerance is 1e-11 mm).  That moves F_max by 9e-13 relative and pin forces by up to 1.8e-11
    relative (3.2e-9 N at pin 14 of sample 0).  Well inside the solver's accuracy, but not the
    1e-12 identity asked for.
    """
    batch, singles = _batch_and_singles(seed, "exact")
    _assert_batch_equals_single(batch, singles)


def test_chunked_batch_equals_unchunked(seed):
    """A batch larger than the chunk size (topomod.model.batch.CHUNK) gives the same per-sample results (1e-12)."""
    from topomod.model.batch import CHUNK

    size = CHUNK + 7
    rng = np.random.default_rng(3)
    eq = rng.uniform(0.0, 0.02, size)
    mod = Modification(equidistant=eq, rotation=2e-4)
    res = evaluate_stage(seed.gear, seed.material, mod, disc_torque=seed.disc_torque, band_torque=seed.band_torque,
                         clearance_model="consistent")
    assert res.load.reference_force.shape == (size,)
    pick = [0, CHUNK - 1, CHUNK, size - 1]
    small = evaluate_stage(seed.gear, seed.material, Modification(equidistant=eq[pick], rotation=2e-4),
                           disc_torque=seed.disc_torque, band_torque=seed.band_torque, clearance_model="consistent")
    np.testing.assert_allclose(res.load.reference_force[pick], small.load.reference_force, rtol=1e-12)
    np.testing.assert_allclose(res.lost_motion[pick], small.lost_motion, rtol=1e-12)


def test_seed_k1_reading_unmodified_disc_does_not_fit(seed):
    """SPEC V2 / E1: with K1 = a*z_c/r_p the unmodified seed disc cuts 2.4 um into the pins: interference, NaN load."""
    res = evaluate_stage(seed.gear_e1, seed.material, Modification(), disc_torque=seed.disc_torque,
                         band_torque=seed.band_torque)
    assert res.interference and np.isnan(res.load.reference_force)


def test_relief_fit_switch_changes_only_the_relief_pins(seed):
    """The `continuous` fit removes the steps at the segment limits: the working pins keep zero clearance,
    the relief pins change (SPEC section 2); the free angle stays dd (1e-9 relative).
    """
    cont = Relief(working_segment=seed.relief.working_segment, root_clearance=0.04, tip_clearance=0.04,
                  exponent=5 * math.sqrt(2), fit="continuous")
    a = run(seed, mod=seed.topological)
    b = run(seed, mod=Modification(rotation=seed.rotation, relief=cont))
    np.testing.assert_allclose(b.clearance.free_angle, seed.rotation, rtol=1e-9)
    np.testing.assert_allclose(b.clearance.clearance[4:16], 0.0, atol=1e-9)
    assert np.all(np.abs(a.clearance.clearance[[1, 2, 3, 16, 17, 18]] - b.clearance.clearance[[1, 2, 3, 16, 17, 18]]) > 1e-5)


# ----------------------------------------------------------------------------------------------
# Torsional stiffness (issue 12, item 2)
# ----------------------------------------------------------------------------------------------
RATED = 418.18e3  # N*mm, the seed study's rated output torque


def _analytic_windup(disc_torque, spec_load, k1=2.2 * 40 / 114.5, rc=2.2 * 39):
    """beta_el = W(F_max)/r'_c of the unmodified seed gear at psi = 0, written out: every right-flank pin
    i = 1..19 carries load with zero clearance, so F_max = T_c/sum(l_i^2/r'_c), l_i = r'_c sin(phi_i)/sqrt(S_i)
    (SPEC V1), and W is the conftest's Puttock-Thwaite approach at rho(phi0) (SPEC section 3)."""
    phi = 2 * np.pi * np.arange(1, 20) / 40
    lever = rc * np.sin(phi) / np.sqrt(1 + k1**2 - 2 * k1 * np.cos(phi))
    force = disc_torque / np.sum(lever**2 / rc)
    return spec_load.approach_spec(force, spec_load.rho_spec(math.acos(k1))) / rc


@pytest.mark.parametrize("share", [0.55, 1.0])
def test_torsional_stiffness_against_the_analytic_windup(seed, spec_load, share):
    """Output side, with the disc share: K = (T - T/2)/(beta_el(s T) - beta_el(s T/2)) (Nabtesco's b/a) and
    K_band = band T/beta_el(s band T), against the wind-up written out independently (no solver: the ideal
    profile's load distribution is linear, SPEC V1).  Both senses (the unmodified gear is symmetric).
    Tolerance 1e-9 relative: the exact path's gaps are ~1e-14 mm, the solver's residual 1e-12; for the band slope
    3e-9, since there delta_max = 4.4e-5 mm and gaps of rounding size (up to 6e-14 mm, either engine) move it by
    ~1.4e-9 relative (measured 1.004e-9 with the compiled exact clearance)."""
    clr = clearance(seed.gear, Modification(), 0.0, model="exact")
    rated, band = torsional_stiffness(seed.gear, seed.material, clr, rated_output_torque=RATED, disc_share=share,
                                      band=0.03, hertz="corrected", approach="puttock-thwaite")
    want = 0.5 * RATED / (_analytic_windup(share * RATED, spec_load) - _analytic_windup(0.5 * share * RATED, spec_load))
    want_band = 0.03 * RATED / _analytic_windup(share * 0.03 * RATED, spec_load)
    np.testing.assert_allclose(rated, [want, want], rtol=1e-9)
    np.testing.assert_allclose(band, [want_band, want_band], rtol=3e-9)
    # the Hertz contact stiffens with load: the band (low-torque) slope is the smaller
    assert np.all(band < rated)


def test_torsional_stiffness_ignores_the_free_angle_and_follows_the_tangent(seed, spec_load):
    """A rotation modification only shifts each branch by Delta-delta (every working pin closes at once, SPEC V3):
    the slopes equal those of the unmodified gear.  And the secant lies between the tangents at its ends, the
    tangent of the analytic wind-up by central finite differences (step 1e-4 of the torque).
    Tolerance 1e-7 relative: measured 2e-8 (the rotated flank's exact-path clearances are ~1e-12 mm instead of
    ~5e-14 mm, and a slope is a difference of two wind-ups)."""
    args = dict(rated_output_torque=RATED, disc_share=0.55, band=0.03, hertz="corrected", approach="puttock-thwaite")
    plain = torsional_stiffness(seed.gear, seed.material, clearance(seed.gear, Modification(), 0.0, model="exact"),
                                **args)
    rotated = torsional_stiffness(seed.gear, seed.material,
                                  clearance(seed.gear, Modification(rotation=2.331e-4), 0.0, model="exact"), **args)
    np.testing.assert_allclose(rotated[0], plain[0], rtol=1e-7)
    np.testing.assert_allclose(rotated[1], plain[1], rtol=1e-7)
    tangent = lambda t, h=1e-4: 2 * h * t / (_analytic_windup(0.55 * t * (1 + h), spec_load)
                                            - _analytic_windup(0.55 * t * (1 - h), spec_load))
    assert tangent(0.5 * RATED) < plain[0][0] < tangent(RATED)


def test_torsional_stiffness_is_nan_where_the_disc_interferes(seed):
    """An interfering sample gets NaN slopes; its neighbours in the batch keep theirs."""
    mod = Modification(equidistant=np.array([0.0, -0.01]))
    clr = clearance(seed.gear, mod, 0.0, model="consistent")
    assert clr.interference.tolist() == [False, True]
    rated, band = torsional_stiffness(seed.gear, seed.material, clr, rated_output_torque=RATED, disc_share=0.55,
                                      band=0.03, hertz="corrected", approach="puttock-thwaite")
    assert np.all(np.isfinite(rated[0])) and np.all(np.isnan(rated[1])) and np.all(np.isnan(band[1]))


@pytest.mark.parametrize("model", ["consistent", "exact"])
def test_the_two_senses_mirror_each_other_on_a_symmetric_design(seed, model):
    """Issue 12 item 4: stage_outputs solves both senses.  A design without per-pin errors is symmetric about the
    eccentric axis (the left flank is the mirror of the right, SPEC section 2), and the pins at crank phase psi are
    the mirror of those at -psi: so the counterclockwise loads at psi are the clockwise ones at -psi (an analytic
    symmetry, 1e-9 relative; teeth in contact exactly), and at psi = 0 the two senses are equal.  Random
    modifications and phases, with enough clearance spread that the senses differ at one phase."""
    from topomod.model.evaluate import SENSE_SUFFIXES, stage_outputs

    rng = np.random.default_rng(12)
    size = 64 if model == "consistent" else 12
    relief = Relief(working_segment=(math.radians(30.0), math.radians(135.0)), root_clearance=rng.uniform(0, 0.05, size),
                    tip_clearance=rng.uniform(0, 0.05, size), exponent=7.0710678)
    mod = Modification(rotation=rng.uniform(1e-4, 3e-4, size), equidistant=rng.uniform(0.0, 0.005, size),
                       shift=rng.uniform(-0.005, 0.0, size), relief=relief)
    psi = rng.uniform(0.0, 2 * np.pi / 40, size)
    psi[:4] = 0.0
    kw = dict(disc_torque=seed.disc_torque, band_torque=seed.band_torque, clearance_model=model,
              rated_output_torque=418.18e3, disc_share=0.55)
    here, mirror = (stage_outputs(seed.gear, seed.material, mod, phase=p, **kw) for p in (psi, -psi))
    cw, ccw = SENSE_SUFFIXES
    for name in ("max_contact_force", "max_pin_force", "max_contact_stress", "torsional_stiffness"):
        np.testing.assert_allclose(here[name + ccw], mirror[name + cw], rtol=1e-9, err_msg=name)
        np.testing.assert_allclose(here[name + ccw][:4], here[name + cw][:4], rtol=1e-9, err_msg=name)
    assert np.array_equal(here["teeth_in_contact" + ccw], mirror["teeth_in_contact" + cw])
    assert not here["interference"].any() and here["converged"].all()
    # not vacuous: away from psi = 0 the two senses of one phase differ
    assert np.mean(np.abs(here["max_contact_force" + ccw] / here["max_contact_force"] - 1)[4:] > 1e-6) > 0.5


@pytest.mark.parametrize("model, size", [("consistent", 400), ("paper", 400), ("exact", 16)])
def test_the_two_entries_of_the_pipeline_agree(seed, model, size):
    """Issue 7: evaluate_stage (per-pin arrays) and stage_outputs (per-sample scalars) are one pipeline.  The
    scalars of stage_outputs are the reductions of evaluate_stage's per-pin results, written out here, for both
    senses; for the exact path stage_outputs skips the per-pin closing angles (refine_closing=False), which must
    change neither the free angles nor the loads (bit for bit; the exact path's own tolerance is 1e-11 mm).  Random
    modifications down to -8 um equidistant, so part of the batch interferes (NaN loads in both)."""
    from topomod.model.evaluate import stage_outputs

    rng = np.random.default_rng([7, size])
    mod = Modification(rotation=rng.uniform(0.0, 3e-4, size), equidistant=rng.uniform(-0.008, 0.01, size),
                       relief=seed.relief)
    psi = rng.uniform(0.0, 2 * np.pi / 40, size)
    kw = dict(disc_torque=seed.disc_torque, band_torque=seed.band_torque, phase=psi, clearance_model=model)
    full, scalars = evaluate_stage(seed.gear, seed.material, mod, **kw), stage_outputs(seed.gear, seed.material, mod,
                                                                                         **kw)
    bad = full.interference
    assert np.array_equal(scalars["interference"], bad) and 0 < bad.sum() < size
    assert np.array_equal(scalars["free_angle_right"], full.clearance.free_angle[:, 0])
    assert np.array_equal(scalars["lost_motion"], full.lost_motion, equal_nan=True)
    for suffix, load in (("", full.load), ("_counterclockwise", full.load_negative)):
        teeth = np.where(bad, np.nan, load.contact.sum(axis=-1))
        assert np.array_equal(scalars["teeth_in_contact" + suffix], teeth, equal_nan=True)
        assert np.array_equal(scalars["max_contact_force" + suffix], load.reference_force, equal_nan=True)
        stress = np.where(bad, np.nan, np.where(load.contact, load.stress, 0.0).max(axis=-1))
        assert np.array_equal(scalars["max_contact_stress" + suffix], stress, equal_nan=True)
    assert np.array_equal(scalars["converged"], full.converged)


@pytest.mark.parametrize("failing_solve", [0, 1, 2], ids=["band", "stiffness-low", "stiffness-high"])
def test_a_wind_up_that_does_not_converge_clears_the_converged_flag(seed, monkeypatch, failing_solve):
    """The band and stiffness wind-ups are load solves too: a sample whose wind-up solve reports no convergence
    is not converged in evaluate_stage or stage_outputs (their flags once covered the clearance and the two
    T_c loads only).  The solve is made to fail on the second sample of three by wrapping load_and_approaches
    (the fused solves of a sense: the band wind-up, then the stiffness's at 50 % and 100 % of the rated torque)."""
    import topomod.model.evaluate as ev

    real = ev.load_and_approaches

    def failing(*args, **kwargs):
        load, approaches = real(*args, **kwargs)
        approaches = list(approaches)
        if failing_solve < len(approaches):
            delta, ok = approaches[failing_solve]
            ok = np.array(ok, copy=True)
            ok[..., 1] = False
            approaches[failing_solve] = delta, ok
        return load, tuple(approaches)

    mod = Modification(rotation=np.full(3, 2e-4), relief=seed.relief)
    kw = dict(disc_torque=seed.disc_torque, band_torque=seed.band_torque, clearance_model="consistent")
    stiffness = {"rated_output_torque": 4.18e5, "disc_share": 0.55}
    assert ev.evaluate_stage(seed.gear, seed.material, mod, **kw).converged.all()
    assert ev.stage_outputs(seed.gear, seed.material, mod, **kw, **stiffness)["converged"].all()
    monkeypatch.setattr(ev, "load_and_approaches", failing)
    expected = [True, False, True] if failing_solve == 0 else [True, True, True]  # no stiffness solves here
    assert ev.evaluate_stage(seed.gear, seed.material, mod, **kw).converged.tolist() == expected
    assert ev.stage_outputs(seed.gear, seed.material, mod, **kw)["converged"].tolist() == expected
    assert ev.stage_outputs(seed.gear, seed.material, mod, **kw, **stiffness)["converged"].tolist() == \
        [True, False, True]
