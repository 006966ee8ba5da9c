"""hypothesis invariants of the forward model (STYLE.md, tests): batch = single, zero modification
gives zero clearance and backlash, forces never negative and zero out of contact, moments balance
the torque, backlash monotone in each clearance-increasing modification, unit round trips.

Every test keeps ``max_examples`` small and ``deadline=None`` so the file runs in seconds; the
strategies stay inside the valid parameter ranges of model/params.py.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, assume, given, settings
from hypothesis import strategies as st

from topomod.model.clearance import clearance
from topomod.model.errors import ConvergenceWarning, GeometryError
from topomod.model.evaluate import evaluate_stage
from topomod.model.params import Gear, Material, Modification, Relief

MATERIAL = Material(youngs_modulus=2.06e5, poisson_ratio=0.3)
SEED_GEAR = Gear(pins=40, teeth=39, pin_circle_radius=114.5, pin_radius=5.0, eccentricity=2.2, face_width=10.0)
T_C = 230_000.0
BAND = 6_900.0
FAST = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])

design = st.fixed_dictionaries(dict(
    rotation=st.floats(0.0, 5e-4),
    equidistant=st.floats(0.0, 0.02),
    shift=st.floats(-0.02, 0.0),
    relief=st.one_of(st.none(), st.fixed_dictionaries(dict(
        phi1=st.floats(0.3, 0.8), phi2=st.floats(1.8, 2.6), mu1=st.floats(0.0, 0.05), mu2=st.floats(0.0, 0.05),
        kappa=st.floats(3.0, 10.0), fit=st.sampled_from(["lsq", "endpoints", "continuous"])))),
    phase=st.floats(0.0, 2 * math.pi / 40, exclude_max=True, allow_subnormal=False),
))


def relief_of(r, size=None):
    if r is None:
        return None
    return Relief(working_segment=(r["phi1"], r["phi2"]), root_clearance=r["mu1"], tip_clearance=r["mu2"],
                  exponent=r["kappa"], fit=r["fit"])


def modification(d) -> Modification:
    return Modification(rotation=d["rotation"], equidistant=d["equidistant"], shift=d["shift"],
                        relief=relief_of(d["relief"]))


def stacked(designs, fit):
    """One batched Modification (S,) from S designs sharing the relief fit (every design gets a relief)."""
    col = lambda k: np.array([d[k] for d in designs])
    rel = lambda k: np.array([d["relief"][k] for d in designs])
    relief = Relief(working_segment=(rel("phi1"), rel("phi2")), root_clearance=rel("mu1"), tip_clearance=rel("mu2"),
                    exponent=rel("kappa"), fit=fit)
    return Modification(rotation=col("rotation"), equidistant=col("equidistant"), shift=col("shift"), relief=relief)


def evaluate(mod, phase, model, torque=T_C, approach="puttock-thwaite"):
    """evaluate_stage on the seed gear; a non-converged sample is rejected (``assume``), not failed.

    The exact take-up can stop at its iteration cap when the minimising pin is near the tip (a
    known, reported weakness: test_exact.py::test_take_up_converges_when_the_tip_pin_decides); the
    invariants here are about converged results, so such examples are discarded.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        res = evaluate_stage(SEED_GEAR, MATERIAL, mod, disc_torque=torque, band_torque=BAND, phase=phase,
                             clearance_model=model, approach=approach)
    assume(np.all(res.converged))
    return res


with_relief = design.filter(lambda d: d["relief"] is not None)


# ----------------------------------------------------------------------------------------------
# batch = single
# ----------------------------------------------------------------------------------------------
@FAST
@given(designs=st.lists(with_relief, min_size=2, max_size=4), fit=st.sampled_from(["lsq", "endpoints", "continuous"]),
       model=st.sampled_from(["consistent", "paper"]))
def test_batch_equals_single_closed_forms(designs, fit, model):
    """A batch of S random designs equals each design evaluated alone, to 1e-12 (closed-form clearances).

    Relative 1e-12 on forces, angles and F_max, 1e-12 mm on clearances: both are per-sample
    computations, so only rounding may differ.
    """
    for d in designs:
        d["relief"]["fit"] = fit
    phase = np.array([d["phase"] for d in designs])
    batch = evaluate(stacked(designs, fit), phase, model)
    for s, d in enumerate(designs):
        one = evaluate(modification(d), d["phase"], model)
        np.testing.assert_allclose(batch.clearance.clearance[s], one.clearance.clearance, rtol=0, atol=1e-12)
        np.testing.assert_allclose(batch.clearance.free_angle[s], one.clearance.free_angle, rtol=1e-12, atol=0)
        np.testing.assert_allclose(batch.load.forces[s], one.load.forces, rtol=1e-12, atol=0)
        np.testing.assert_allclose(batch.load.reference_force[s], one.load.reference_force, rtol=1e-12)
        np.testing.assert_allclose(batch.lost_motion[s], one.lost_motion, rtol=1e-12)
        np.testing.assert_allclose(batch.backlash[s], one.backlash, rtol=1e-12)


@FAST
@given(designs=st.lists(with_relief, min_size=2, max_size=3), fit=st.sampled_from(["lsq", "endpoints", "continuous"]))
def test_batch_equals_single_exact(designs, fit):
    """The same invariant through the exact path, to the exact path's own accuracy.

    The exact take-up stops at a clearance of tol = 1e-11 mm, and a converged sample's clearances
    may depend on its batch below that (test_evaluate.py documents 1.3e-14 mm, failing the 1e-12
    identity).  Asserted: clearances to 1e-11 mm; free angles to 1e-11 mm / 50 mm (the smallest arm
    of a minimising pin); F_max, pin forces and lost motion to a relative 4e-11/delta_max (a
    clearance change c moves a pin force by F_max*c/delta_max; factor 4 for the sum over pins).
    """
    for d in designs:
        d["relief"]["fit"] = fit
    phase = np.array([d["phase"] for d in designs])
    batch = evaluate(stacked(designs, fit), phase, "exact")
    for s, d in enumerate(designs):
        one = evaluate(modification(d), d["phase"], "exact")
        np.testing.assert_allclose(batch.clearance.clearance[s], one.clearance.clearance, rtol=0, atol=1e-11)
        np.testing.assert_allclose(batch.clearance.free_angle[s], one.clearance.free_angle, rtol=0, atol=1e-11 / 50)
        rel = 4e-11 / float(one.load.max_deformation)
        f_max = float(one.load.reference_force)
        np.testing.assert_allclose(batch.load.forces[s], one.load.forces, rtol=0, atol=rel * f_max)
        np.testing.assert_allclose(batch.load.reference_force[s], f_max, rtol=rel)


# ----------------------------------------------------------------------------------------------
# zero modification
# ----------------------------------------------------------------------------------------------
gears = st.fixed_dictionaries(dict(
    pins=st.integers(10, 60), pin_circle_radius=st.floats(60.0, 200.0), k1=st.floats(0.5, 0.9),
    radius_fraction=st.floats(0.3, 0.9), phase_fraction=st.floats(0.0, 1.0, exclude_max=True),
))


def gear_of(g) -> Gear:
    """A valid gear: eccentricity from K1, pin radius a fraction of the smaller of the undercut and overlap limits."""
    zp, rp = g["pins"], g["pin_circle_radius"]
    ecc = g["k1"] * rp / zp
    probe = Gear(pins=zp, teeth=zp - 1, pin_circle_radius=rp, pin_radius=1e-3, eccentricity=ecc, face_width=10.0)
    limit = min(float(probe.min_convex_radius), rp * math.sin(math.pi / zp))
    return Gear(pins=zp, teeth=zp - 1, pin_circle_radius=rp, pin_radius=g["radius_fraction"] * limit,
                eccentricity=ecc, face_width=10.0)


@FAST
@given(g=gears, model=st.sampled_from(["consistent", "paper"]))
def test_zero_modification_closed_forms(g, model):
    """No modification: zero gap, clearance, free angles and backlash (closed forms: exactly, to 1e-15 scale)."""
    gear = gear_of(g)
    c = clearance(gear, Modification(), g["phase_fraction"] * 2 * math.pi / gear.pins, model=model)
    on = c.flank != 0
    assert np.all(np.abs(c.gap[on]) <= 1e-15) and np.all(np.abs(c.clearance[on]) <= 1e-15)
    assert np.all(np.abs(c.free_angle) <= 1e-15)


@settings(max_examples=12, deadline=None, derandomize=True)
@given(g=gears)
def test_zero_modification_exact_at_zero_phase(g):
    """No modification through the exact path at psi = 0: |gap| < 1e-9 mm (SPEC section 1), backlash < 1e-9/r'_c.

    derandomize: the examples are the same in every run (the phase-sweep case below is a known defect).
    """
    gear = gear_of(g)
    c = clearance(gear, Modification(), 0.0, model="exact")
    on = c.flank != 0
    assert np.max(np.abs(c.gap[on])) < 1e-9 and np.max(np.abs(c.clearance[on])) < 1e-9
    assert abs(c.dead_band) < 1e-9 / float(gear.pitch_radius)


@pytest.mark.filterwarnings("ignore:mypy_extensions.TypedDict is deprecated:DeprecationWarning")
@settings(max_examples=100, deadline=None, derandomize=True, phases=[Phase.explicit, Phase.generate])
@given(g=gears)
def test_zero_modification_exact_at_any_phase(g):
    """No modification through the exact path at a random crank phase: |gap| < 1e-9 mm.

    FAILS on the model (reported): about 8 % of random gears and phases (measured on 300) give a pin
    a gap of tens of micrometres, the defect documented in test_exact.py; 100 examples make a miss
    improbable (0.92^100 = 3e-4) and derandomize keeps the examples fixed from run to run.  No
    shrinking: the first failing example is enough and shrinking costs seconds.
    """
    gear = gear_of(g)
    c = clearance(gear, Modification(), g["phase_fraction"] * 2 * math.pi / gear.pins, model="exact")
    on = c.flank != 0
    assert np.max(np.abs(c.gap[on])) < 1e-9


# ----------------------------------------------------------------------------------------------
# forces and moments
# ----------------------------------------------------------------------------------------------
@FAST
@given(d=design, model=st.sampled_from(["consistent", "paper", "exact"]), torque=st.floats(1e4, 1e6),
       approach=st.sampled_from(["puttock-thwaite", "johnson"]))
def test_forces_non_negative_and_moments_balance(d, model, torque, approach):
    """SPEC section 3: F_i >= 0, zero out of contact, > 0 in contact; sum F_i |l_i| = T_c to 1e-9 relative,
    for both senses of torque (right flank under +T_c, left under -T_c)."""
    res = evaluate(modification(d), d["phase"], model, torque=torque, approach=approach)
    assume(not res.interference)
    c = res.clearance
    for load, sense in ((res.load, 1), (res.load_negative, -1)):
        assert np.all(load.forces >= 0)
        assert np.all(load.forces[~load.contact] == 0) and np.all(load.forces[load.contact] > 0)
        assert not np.any(load.contact & (c.flank != sense))
        moment = np.sum(load.forces * np.where(c.flank == sense, np.abs(c.arm), 0.0))
        assert moment == pytest.approx(torque, rel=1e-9)


# ----------------------------------------------------------------------------------------------
# monotone backlash
# ----------------------------------------------------------------------------------------------
@FAST
@given(d=design, which=st.sampled_from(["equidistant", "shift", "rotation"]), step=st.floats(1e-5, 5e-3),
       model=st.sampled_from(["consistent", "exact"]))
def test_backlash_monotone_in_clearance_increasing_modifications(d, which, step, model):
    """More equidistant, a more negative shift, or more rotation removes material: the backlash grows.

    step: 1e-5..5e-3 mm (rotation: step/r'_c rad).  The growth is at least of order step/r'_c >=
    1e-7 rad, far above the take-up tolerance (1e-11 mm / 50 mm = 2e-13 rad), so a strict increase
    is asserted; and by no more than the largest g0 change over the smallest arm of a working pin
    (the free angle is a minimum of g0/l over the pins, to first order).
    """
    base = modification(d)
    change = dict(equidistant=d["equidistant"] + step, shift=d["shift"] - step,
                  rotation=d["rotation"] + step / 85.8)
    if which == "rotation":
        assume(change["rotation"] < 0.02)
    moved = Modification(**{**dict(rotation=d["rotation"], equidistant=d["equidistant"], shift=d["shift"]),
                            which: change[which]}, relief=relief_of(d["relief"]))
    before = evaluate(base, d["phase"], model).backlash
    after = evaluate(moved, d["phase"], model).backlash
    assert after > before


# ----------------------------------------------------------------------------------------------
# units
# ----------------------------------------------------------------------------------------------
@settings(max_examples=50, deadline=None)
@given(x=st.floats(-10.0, 10.0, allow_subnormal=False))
def test_unit_round_trips(x, spec_ref, printed, units):
    """rad -> arcmin -> rad, rad -> arcsec -> rad and rad -> deg -> rad are identities (to 2 ulps).

    The model has no unit-conversion function (SPEC: internal units are rad, conversions happen at
    the edges; the project's edge constant is topomod.study.nominal.records.ARCMIN, not importable without pandas
    in the model's test environment), so the round trips are checked with the exact definitions
    used by these tests, which must reproduce SPEC's printed 1 rad = 3437.747' = 206 264.8".
    """
    arcmin, arcsec = units
    printed(arcmin, spec_ref["v5"]["arcmin_per_rad"], what="arcmin per rad")
    printed(arcsec, spec_ref["v5"]["arcsec_per_rad"], what="arcsec per rad")
    assert (x * arcmin) / arcmin == pytest.approx(x, rel=4.5e-16, abs=0)
    assert (x * arcsec) / arcsec == pytest.approx(x, rel=4.5e-16, abs=0)
    assert math.radians(math.degrees(x)) == pytest.approx(x, rel=4.5e-16, abs=0)
    assert (x * arcmin) / 60 == pytest.approx(math.degrees(x), rel=4.5e-16, abs=0)


def test_gear_of_strategy_is_valid():
    """The geometry strategy builds only valid gears (so no example is silently rejected)."""
    for zp, k1, frac in ((10, 0.5, 0.9), (60, 0.9, 0.9), (40, 0.768, 0.3)):
        try:
            gear_of(dict(pins=zp, pin_circle_radius=100.0, k1=k1, radius_fraction=frac, phase_fraction=0.0))
        except GeometryError as err:  # pragma: no cover - a failure here is the test failing
            pytest.fail(str(err))
