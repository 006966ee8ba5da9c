"""Two discs, one reducer (topomod.model.reducer; issue 12 item 6).

Oracles, none of which calls the split solver:
* two identical error-free discs are today's one disc at disc_share 0.5 (topomod.model.evaluate and
  topomod.model.transmission, which know nothing of two discs): 1e-9 relative;
* a brute-force torque-angle curve per disc written from SPEC section 3 (tests/model/conftest.py's approach_spec and
  rho_spec, which call no model function): at a disc rotation beta beyond the free angle theta, delta_max =
  (beta - theta) r'_c, F_max by brentq on W(F_max) = delta_max, and T_d = F_max/delta_max sum (u_i delta_max -
  Delta_i)^+ |l_i|.  The common angle then comes from brentq on T_A(beta) + T_B(beta) = T, per sample: a root find
  in the angle, where the model solves for the share.  Only the clearance (an input of both) is shared.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from topomod.model.clearance import clearance
from topomod.model.deviations import Deviations
from topomod.model.evaluate import evaluate_stage, torsional_stiffness
from topomod.model.params import Modification
from topomod.model.reducer import evaluate_reducer, split_torque, unit_transmission_error
from topomod.model.transmission import transmission_error

RATED = 418_180.0      # rated output torque of the seed study [N*mm]
BAND = 0.03
OPTS = dict(hertz="corrected", approach="puttock-thwaite")
#: 1e-9 relative: the issue's tolerance; the wind-up is solved to ~1e-12 relative and the share to 1e-14.
REL = 1e-9


def _unit(seed, mod_b=None, **kw):
    kw = dict(output_torque=RATED, rated_output_torque=RATED, band=BAND, clearance_model="consistent") | kw
    return evaluate_reducer(seed.gear, seed.material, seed.topological, modification_b=mod_b, **OPTS, **kw)


class DiscCurve:
    """The torque-angle curve of one disc from SPEC section 3 (module docstring), seed gear and material."""

    def __init__(self, spec_load, clr, row, sense):
        col = 0 if sense > 0 else 1
        flank = np.asarray(clr.flank)[row]
        pick = flank == sense
        self.lever = np.abs(np.asarray(clr.arm)[row])[pick]
        self.clear = np.asarray(clr.clearance)[row][pick]
        self.theta = float(np.asarray(clr.free_angle)[row][col])
        k1 = 2.2 * 40 / 114.5
        self.rc = 2.2 * 39
        rho0 = spec_load.rho_spec(math.acos(k1))
        self.approach = lambda f: spec_load.approach_spec(f, rho0)

    def torque(self, beta):
        delta = (beta - self.theta) * self.rc
        if delta <= 0:
            return 0.0
        log_f = brentq(lambda x: self.approach(math.exp(x)) - delta, -30.0, 14.0, xtol=1e-15, rtol=8.9e-16)
        force = math.exp(log_f)
        return force / delta * float(np.sum(np.maximum(self.lever / self.rc * delta - self.clear, 0.0) * self.lever))


def oracle_split(curves, torque):
    """(T_A, T_B, beta) from brentq on T_A(beta) + T_B(beta) = torque."""
    start = min(c.theta for c in curves)
    balance = lambda beta: sum(c.torque(beta) for c in curves) - torque
    beta = brentq(balance, start, start + 2e-4, xtol=1e-22, rtol=8.9e-16, maxiter=500)
    return curves[0].torque(beta), curves[1].torque(beta), beta


# -- two identical discs are one disc at share 0.5 -------------------------------------------------------------

@pytest.mark.parametrize("model", ["consistent", "exact"])
def test_identical_discs_are_one_disc_at_half_share(seed, model):
    unit = _unit(seed, clearance_model=model)
    one = evaluate_stage(seed.gear, seed.material, seed.topological, disc_torque=0.5 * RATED,
                         band_torque=0.5 * BAND * RATED, clearance_model=model, **OPTS)
    rated, band = torsional_stiffness(seed.gear, seed.material, one.clearance, rated_output_torque=RATED,
                                      disc_share=0.5, band=BAND, **OPTS)
    for share in (unit.share, unit.rated_share, unit.band_share):
        np.testing.assert_allclose(share, 0.5, rtol=REL)
    np.testing.assert_allclose(unit.free_angle, one.clearance.free_angle, rtol=REL)
    np.testing.assert_allclose(unit.backlash, one.backlash, rtol=REL)
    np.testing.assert_allclose(unit.lost_motion, one.lost_motion, rtol=REL)
    np.testing.assert_allclose(unit.stiffness, rated, rtol=REL)
    # the band stiffness B/beta_el(B) through its wind-up, to 1e-12 mm of approach at r'_c = 85.8 mm: the band
    # wind-up is an approach of only 5e-5 mm, and disc B (at psi + pi) settles elsewhere in the take-up's band of
    # 1e-11 mm than the one disc, which shifts the split and the wind-up (measured: settled clearances 2.5e-14 mm
    # apart, 1.16e-9 relative in the stiffness with numpy 2.4.6 / scipy 1.17.1); 1e-12 mm is 40 times that, a
    # tenth of the band
    windup = lambda stiffness: BAND * RATED / stiffness
    np.testing.assert_allclose(windup(unit.band_stiffness), windup(band), rtol=REL, atol=1e-12 / 85.8)
    assert not unit.interference and unit.converged


def test_identical_discs_transmission_error_is_one_disc(seed):
    torques = (0.01 * RATED, RATED)
    unit = unit_transmission_error(seed.gear, seed.material, seed.topological, torques=torques,
                                   clearance_model="consistent", **OPTS)
    one = transmission_error(seed.gear, seed.material, seed.topological, torques=tuple(0.5 * t for t in torques),
                             clearance_model="consistent", **OPTS)
    assert unit.order == one.order and unit.phase.size == one.phase.size
    np.testing.assert_allclose(unit.peak_to_peak, one.peak_to_peak, rtol=1e-6)  # a difference of small numbers
    scale = np.max(np.abs(one.error))
    np.testing.assert_allclose(unit.error, one.error, rtol=0, atol=REL * float(np.max(one.takeup)) + 1e-6 * scale)


# -- a disc with more clearance carries less: against the brute-force split --------------------------------------

EXTRA_UM = np.array([0.1, 0.3, 0.6, 1.0])


def test_looser_disc_carries_less_and_matches_brentq(seed, spec_load):
    mod_b = dataclasses.replace(seed.topological, equidistant=EXTRA_UM * 1e-3)
    unit = _unit(seed, mod_b)
    assert np.all(unit.share > 0.5) and np.all(np.diff(unit.share[:, 0]) > 0)  # more clearance, less torque
    for row in range(EXTRA_UM.size):
        for col, sense in enumerate((1, -1)):
            curves = [DiscCurve(spec_load, c, row, sense) for c in unit.clearance]
            t_a, t_b, _ = oracle_split(curves, RATED)
            assert unit.disc_torque[row, col, 0] == pytest.approx(t_a, rel=REL)
            assert unit.disc_torque[row, col, 1] == pytest.approx(t_b, rel=REL)


def test_profile_size_error_of_one_disc_and_common_pin_errors(seed, spec_load):
    """Disc B ground 0.4 um small (profile size + removes material) and both discs on the same displaced pins,
    seen at their own phases (psi and psi + pi)."""
    rng = np.random.default_rng(12)
    pins = dict(pin_radial=rng.uniform(-2e-3, 5e-3, (1, 40)), pin_radius=rng.normal(0.0, 0.3e-3, (1, 40)))
    dev_a = Deviations(**pins)
    dev_b = Deviations(**pins, profile_size=0.4e-3)
    unit = _unit(seed, deviations=dev_a, deviations_b=dev_b, phase=np.radians(3.0))
    assert unit.converged.all() and not unit.interference.any()
    for col, sense in enumerate((1, -1)):
        curves = [DiscCurve(spec_load, c, 0, sense) for c in unit.clearance]
        t_a, t_b, _ = oracle_split(curves, RATED)
        assert unit.disc_torque[0, col, 0] == pytest.approx(t_a, rel=REL)
        assert unit.disc_torque[0, col, 1] == pytest.approx(t_b, rel=REL)


def test_torque_balance_at_the_common_angle(seed, spec_load):
    """Each disc's torque recomputed by the brute-force curve at the solver's common angle; the two sum to the
    applied torque (a check of the angle, not of T_A + T_B = x T + (1 - x) T)."""
    mod_b = dataclasses.replace(seed.topological, equidistant=0.3e-3)
    for torque in (0.05 * RATED, RATED):
        unit = evaluate_reducer(seed.gear, seed.material, seed.topological, modification_b=mod_b,
                                output_torque=torque, rated_output_torque=RATED, band=BAND,
                                clearance_model="consistent", **OPTS)
        flat = unit.clearance  # per-pin fields (1, z_p)
        split = split_torque(seed.gear, seed.material, flat, np.array([torque]), 1, **OPTS)
        curves = [DiscCurve(spec_load, c, 0, 1) for c in flat]
        total = sum(c.torque(float(split.angle[0])) for c in curves)
        assert total == pytest.approx(torque, rel=REL)
        assert abs(split.mismatch[0]) < 1e-12 * split.angle[0]


def test_free_disc_carries_nothing(seed, spec_load):
    """Disc B 20 um looser: it never closes at the rated torque, so disc A carries it all, at its one-disc angle."""
    mod_b = dataclasses.replace(seed.topological, equidistant=0.02)
    unit = _unit(seed, mod_b)
    assert np.all(unit.disc_torque[:, 1] == 0.0) and np.all(unit.share == 1.0)
    one = evaluate_stage(seed.gear, seed.material, seed.topological, disc_torque=RATED, band_torque=BAND * RATED,
                         clearance_model="consistent", **OPTS)
    np.testing.assert_allclose(unit.lost_motion, one.lost_motion, rtol=REL)
    np.testing.assert_allclose(unit.free_angle, one.clearance.free_angle, rtol=REL)


# -- symmetry and batching ---------------------------------------------------------------------------------------

def test_swapping_the_discs_swaps_the_split(seed):
    mod_b = dataclasses.replace(seed.topological, equidistant=0.5e-3)
    ab = _unit(seed, mod_b)
    ba = evaluate_reducer(seed.gear, seed.material, mod_b, modification_b=seed.topological, output_torque=RATED,
                          rated_output_torque=RATED, band=BAND, clearance_model="consistent", **OPTS)
    np.testing.assert_allclose(ab.share, 1.0 - ba.share, rtol=REL)
    np.testing.assert_allclose(ab.lost_motion, ba.lost_motion, rtol=REL)
    np.testing.assert_allclose(ab.stiffness, ba.stiffness, rtol=REL)
    # the design is mirror-symmetric: both senses alike
    np.testing.assert_allclose(ab.share[0], ab.share[1], rtol=REL)
    np.testing.assert_allclose(ab.stiffness[0], ab.stiffness[1], rtol=REL)


def test_batch_equals_single(seed):
    equidistant = np.array([0.0, 0.2e-3, 0.7e-3])
    phase = np.radians([0.0, 2.0, 5.0])
    mod_b = dataclasses.replace(seed.topological, equidistant=equidistant)
    batch = _unit(seed, mod_b, phase=phase, crank_bearing_clearance=0.004, crank_circle_radius=55.0)
    for j in range(equidistant.size):
        one = _unit(seed, dataclasses.replace(seed.topological, equidistant=equidistant[j]), phase=phase[j],
                    crank_bearing_clearance=0.004, crank_circle_radius=55.0)
        for name in ("free_angle", "backlash", "lost_motion", "stiffness", "band_stiffness", "disc_torque"):
            np.testing.assert_allclose(getattr(batch, name)[j], getattr(one, name), rtol=1e-12, err_msg=name)


def test_interference_is_flagged(seed):
    """Disc B alone interferes (a negative equidistant modification beyond the rotation's side clearance); and two
    discs that each fit alone but jam each other: disc centres shifted 0.03 mm (more than the 0.02 mm side
    clearance) in opposite senses, so one disc has no clockwise free angle left and the other no counterclockwise."""
    unit = _unit(seed, Modification(rotation=seed.rotation, equidistant=-0.03, relief=seed.relief))
    assert unit.interference
    assert np.all(np.isnan(unit.stiffness)) and np.isnan(unit.lost_motion)
    pair = _unit(seed, deviations=Deviations(disc_shift=0.03), deviations_b=Deviations(disc_shift=-0.03))
    assert not pair.clearance[0].interference.any() and not pair.clearance[1].interference.any()
    assert pair.dead_band < 0 and pair.interference
    assert np.all(np.isnan(pair.disc_torque)) and np.isnan(pair.lost_motion)


def test_unit_transmission_error_with_one_looser_disc_has_mesh_period(seed):
    mod_b = dataclasses.replace(seed.topological, equidistant=0.3e-3)
    te = unit_transmission_error(seed.gear, seed.material, seed.topological, modification_b=mod_b,
                                 torques=(RATED,), clearance_model="consistent", **OPTS)
    assert te.period == "mesh period"
    # the clearance model alone at each phase, and the min of the two discs' free angles: the recorded take-up
    for k, psi in enumerate(te.phase[:3]):
        a = clearance(seed.gear, seed.topological, psi, model="consistent").free_angle
        b = clearance(seed.gear, mod_b, psi + np.pi, model="consistent").free_angle
        np.testing.assert_allclose(te.takeup[:, k], np.minimum(a, b), rtol=1e-12)


def test_unit_transmission_error_with_a_free_disc_b_is_disc_a_alone(seed):
    """One pin 3 um inward (a crank-turn period) seen by both discs, disc B 20 um looser: disc B never closes, so
    the unit's transmission error is one disc's at the whole output torque (topomod.model.transmission, which
    knows nothing of two discs)."""
    radial = np.zeros((1, 40))
    radial[0, 7] = -3e-3
    dev = Deviations(pin_radial=radial)
    mod_b = dataclasses.replace(seed.topological, equidistant=0.02)
    torques = (0.01 * RATED, RATED)
    unit = unit_transmission_error(seed.gear, seed.material, seed.topological, modification_b=mod_b, deviations=dev,
                                   deviations_b=dev, torques=torques, per_mesh=4, clearance_model="consistent",
                                   **OPTS)
    one = transmission_error(seed.gear, seed.material, seed.topological, deviations=dev, torques=torques, per_mesh=4,
                             clearance_model="consistent", **OPTS)
    assert unit.period == one.period == "crank turn" and unit.phase.size == one.phase.size == 160
    scale = float(np.max(np.abs(one.error)))
    assert scale > 1e-6  # a few arcsec: the displaced pin shows
    np.testing.assert_allclose(unit.error, one.error, rtol=0, atol=REL * scale)


@pytest.mark.parametrize("case", ["identical", "disc B free"])
def test_unit_outputs_loads_are_each_discs_at_its_torque(seed, case):
    """The Monte Carlo's per-sample outputs: identical discs load each disc with T/2, a free disc B leaves disc A
    with T (one disc's evaluate_stage at that torque, both senses: the largest force and stress, the smaller
    count); the keys of evaluate.OUTPUTS are all there."""
    from topomod.model.evaluate import OUTPUTS
    from topomod.model.reducer import UNIT_OUTPUTS, unit_outputs

    mod_b = seed.topological if case == "identical" else dataclasses.replace(seed.topological, equidistant=0.02)
    disc = 0.5 * RATED if case == "identical" else RATED
    out = unit_outputs(seed.gear, seed.material, seed.topological, modification_b=mod_b, output_torque=RATED,
                       rated_output_torque=RATED, band=BAND, clearance_model="consistent", phase=np.radians(2.0),
                       **OPTS)
    assert set(OUTPUTS) <= set(out) and set(out) == set(UNIT_OUTPUTS)
    one = evaluate_stage(seed.gear, seed.material, seed.topological, disc_torque=disc, band_torque=BAND * disc,
                         phase=np.radians(2.0), clearance_model="consistent", **OPTS)
    for suffix, x in (("", one.load), ("_counterclockwise", one.load_negative)):  # each sense as stage_outputs
        assert out["max_contact_force" + suffix] == pytest.approx(float(x.reference_force), rel=REL)
        assert out["max_pin_force" + suffix] == pytest.approx(float(x.max_pin_force), rel=REL)
        assert out["max_contact_stress" + suffix] == pytest.approx(float(x.max_stress), rel=REL)
        assert out["teeth_in_contact" + suffix] == int(x.teeth_in_contact)
    # the loaded output angle: one disc's free angle and wind-up at its torque, signed by the sense
    rc = float(seed.gear.pitch_radius)
    for column, (suffix, x) in enumerate((("", one.load), ("_counterclockwise", one.load_negative))):
        expected = (1 - 2 * column) * (float(one.clearance.free_angle[column]) + float(x.max_deformation) / rc)
        assert out["output_angle" + suffix] == pytest.approx(expected, rel=1e-9)
    assert out["heavier_share"] == pytest.approx(0.5 if case == "identical" else 1.0, rel=REL)
    assert out["backlash"] == pytest.approx(float(one.backlash), rel=REL) and not out["interference"]


def test_unit_outputs_batch_and_interference(seed):
    from topomod.model.reducer import unit_outputs

    mod_b = Modification(rotation=seed.rotation, equidistant=np.array([0.0, 0.5e-3, -0.03]), relief=seed.relief)
    out = unit_outputs(seed.gear, seed.material, seed.topological, modification_b=mod_b, output_torque=RATED,
                       rated_output_torque=RATED, band=BAND, clearance_model="consistent", **OPTS)
    assert list(out["interference"]) == [False, False, True]
    assert np.isnan(out["max_contact_force"][2]) and np.isnan(out["heavier_share"][2])
    assert out["heavier_share"][0] == pytest.approx(0.5, rel=REL) and out["heavier_share"][1] > 0.5
    # a heavier disc carries more than T/2, so its force exceeds the equal split's
    assert out["max_contact_force"][1] > out["max_contact_force"][0]


@pytest.mark.slow
def test_batches_beyond_one_chunk(seed):
    """More samples than model.batch.CHUNK: the chunks are concatenated, clearances included."""
    from topomod.model.batch import CHUNK
    from topomod.model.reducer import unit_outputs

    equidistant = np.linspace(0.0, 1e-3, CHUNK + 3)
    mod_b = dataclasses.replace(seed.topological, equidistant=equidistant)
    batch = _unit(seed, mod_b)
    assert batch.clearance_b.gap.shape == (CHUNK + 3, 40) and batch.share.shape == (CHUNK + 3, 2)
    out = unit_outputs(seed.gear, seed.material, seed.topological, modification_b=mod_b, output_torque=RATED,
                       rated_output_torque=RATED, band=BAND, clearance_model="consistent", **OPTS)
    for j in (0, CHUNK + 2):
        one = _unit(seed, dataclasses.replace(seed.topological, equidistant=equidistant[j]))
        np.testing.assert_allclose(batch.share[j], one.share, rtol=1e-12)
        np.testing.assert_allclose(batch.clearance_b.clearance[j], one.clearance_b.clearance[0], rtol=1e-12)
    assert out["heavier_share"][-1] == pytest.approx(float(np.max(np.maximum(batch.share[-1], 1 - batch.share[-1]))),
                                                     rel=1e-12)


def test_odd_pin_count_discs_half_a_mesh_period_apart():
    """z_p = 11: disc B at psi + pi is half a mesh period from disc A, so the split is not 0.5 (measured 0.497-0.503
    over the period); advancing the crank by pi swaps the discs' places: share_A(psi + pi) = 1 - share_A(psi)."""
    from topomod.model.params import Gear, Material

    gear = Gear(pins=11, teeth=10, pin_circle_radius=50.0, pin_radius=3.0, eccentricity=1.5, face_width=8.0)
    material = Material(youngs_modulus=2.06e5, poisson_ratio=0.3)
    kw = dict(output_torque=50e3, rated_output_torque=50e3, band=BAND, clearance_model="consistent", **OPTS)
    psi = np.radians([5.0, 10.0])
    here = evaluate_reducer(gear, material, Modification(rotation=2e-4), phase=psi, **kw)
    there = evaluate_reducer(gear, material, Modification(rotation=2e-4), phase=psi + np.pi, **kw)
    assert np.all(np.abs(here.share - 0.5) > 1e-3)
    np.testing.assert_allclose(there.share, 1.0 - here.share, rtol=1e-9)


@settings(max_examples=12, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(looser_um=st.floats(0.0, 3.0), fraction=st.floats(0.01, 1.0), phase_deg=st.floats(0.0, 9.0),
       sense=st.sampled_from([1, -1]))
def test_invariant_balance_and_order(seed, spec_load, looser_um, fraction, phase_deg, sense):
    """Any looseness of disc B, torque and phase: the brute-force torques of both discs at the solver's common angle
    sum to the applied torque (1e-9), and the looser disc never carries more."""
    mod_b = dataclasses.replace(seed.topological, equidistant=looser_um * 1e-3)
    torque = fraction * RATED
    unit = _unit(seed, mod_b, output_torque=torque, phase=np.radians(phase_deg))
    split = split_torque(seed.gear, seed.material, unit.clearance, np.array([torque]), sense, **OPTS)
    curves = [DiscCurve(spec_load, c, 0, sense) for c in unit.clearance]
    assert sum(c.torque(float(split.angle[0])) for c in curves) == pytest.approx(torque, rel=REL)
    assert split.torque[0, 1] <= split.torque[0, 0] * (1 + 1e-12)


def test_a_wind_up_that_does_not_converge_clears_the_units_flags(seed, monkeypatch):
    """The split's wind-ups are load solves: one that reports no convergence (made to fail here by wrapping the
    wind-up the reducer calls) makes the unit's converged False, in evaluate_reducer and in the transmission error
    (which once kept the clearances' flags only).  Disc B 0.3 um looser, so both discs carry torque."""
    import topomod.model.reducer as red

    mod_b = dataclasses.replace(seed.topological, equidistant=0.3e-3)
    assert bool(np.all(_unit(seed, mod_b).converged))
    te_kw = dict(modification_b=mod_b, torques=(RATED,), clearance_model="consistent", **OPTS)
    assert bool(np.all(unit_transmission_error(seed.gear, seed.material, seed.topological, **te_kw).converged))
    real = red.flank_windup

    def failing(*args, **kwargs):
        windup, ok = real(*args, **kwargs)
        return windup, np.zeros_like(np.asarray(ok, bool))

    monkeypatch.setattr(red, "flank_windup", failing)
    assert not np.any(_unit(seed, mod_b).converged)
    assert not np.any(unit_transmission_error(seed.gear, seed.material, seed.topological, **te_kw).converged)
