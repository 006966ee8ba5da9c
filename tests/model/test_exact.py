"""Tests of model/exact.py: the exact clearance path against an independent brute-force oracle,
and the closed forms against the exact path (SPEC section 2, check V3).

The oracle (tests/model/conftest.py, :class:`Oracle`) rebuilds the closed modified profile from
the SPEC text alone and measures gap_i(beta) as the distance from the rotated pin centre to a
dense sampling of every smooth piece inside |t - t_i| <= pi, refined locally to machine precision,
and to the closing segments.  Measured agreement with the model on the seed designs: 2e-12 mm.

Tolerance of exact-vs-oracle comparisons: 1e-9 mm.  It is 500x the measured agreement, 1e-3 of
the 1 um scale of the clearances, and 30x below the smallest physically meaningful margin in the
seed study (pin 3 is in contact by 0.03 um, SPEC V6), so any error that could change a result fails.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from topomod.model.clearance import clearance
from topomod.model.errors import ConvergenceWarning
from topomod.model.exact import close_profile, exact_clearance
from topomod.model.params import Modification, Relief

ARCMIN = 180 * 60 / math.pi
DEG = math.pi / 180
ORACLE_TOL = 1e-9  # mm, see the module docstring


def mixed_design():
    """A design exercising every piece: continuous relief, equidistant, shift, rotation."""
    rel = Relief(working_segment=(0.4, 2.3), root_clearance=0.03, tip_clearance=0.05, exponent=6.0, fit="continuous")
    return Modification(rotation=1e-3, equidistant=0.004, shift=-0.003, relief=rel)


DESIGNS = {
    "topological": lambda s: (s.gear, s.topological, 0.0),
    "classical": lambda s: (s.gear, s.classical, 0.0),
    "e1-unmodified": lambda s: (s.gear_e1, Modification(), 0.0),
    "mixed-phase": lambda s: (s.gear, mixed_design(), 0.037),
    "endpoints-phase": lambda s: (s.gear, Modification(rotation=s.rotation, equidistant=0.002,
                                                       relief=Relief(working_segment=(0.5, 2.4), root_clearance=0.02,
                                                                     tip_clearance=0.03, exponent=8.0,
                                                                     fit="endpoints")), 0.1),
}


def test_oracle_self_checks(seed, oracle_for, spec_ref, printed):
    """The oracle against facts that need no model: it must not share a mistake with the exact path.

    (a) The standard profile is the envelope of the pins: gap 0 at all 40 pins (root and tip pins
    included) at a phase inside the exact path's defect band (psi = 0.13); (b) an equidistant
    offset of 0.01 mm moves every distance by exactly 0.01 mm (offset curve); (c) turning both
    flanks by dd is undone by turning the disc back by beta = dd (a working pin touches again);
    (d) its lsq relief reproduces SPEC V8's m1, m2.  Tolerance 1e-11 mm (the oracle's
    resolution, 2e-12 mm measured) and half a unit of the printed digits.
    """
    zero = oracle_for(seed.gear, Modification())
    assert max(abs(zero.gap(i, 0.0, 0.13)) for i in range(40)) < 1e-11
    offset = oracle_for(seed.gear, Modification(equidistant=0.01))
    assert max(abs(offset.gap(i, 0.0, 0.07) - 0.01) for i in range(40)) < 1e-11
    turned = oracle_for(seed.gear, Modification(rotation=seed.rotation))
    assert abs(turned.gap(7, seed.rotation)) < 1e-11
    m1, m2 = oracle_for(seed.gear, seed.topological).m
    printed(m1, spec_ref["v8"]["lsq_m1_5digits_mm"], what="oracle m1")
    printed(m2, spec_ref["v8"]["lsq_m2_5digits_mm"], what="oracle m2")


@pytest.mark.parametrize("name", sorted(DESIGNS))
def test_exact_gaps_and_clearances_match_oracle(name, seed, oracle_for):
    """gap_i(0) and Delta_i = gap_i(theta) of every flank pin against the brute-force oracle (SPEC section 2).

    The oracle is evaluated at the model's free angle theta of the pin's flank, so this checks the
    gap function; the take-up itself is checked by test_free_angle_is_smallest_oracle_root.
    Tolerance ORACLE_TOL = 1e-9 mm (module docstring).
    """
    gear, mod, psi = DESIGNS[name](seed)
    c = exact_clearance(gear, mod, psi)
    assert c.converged
    oracle = oracle_for(gear, mod)
    for i in range(40):
        f = c.flank[i]
        assert f == oracle.flank(i, psi)
        if f == 0:
            assert np.isnan(c.gap[i]) and np.isnan(c.clearance[i])
            continue
        theta = c.free_angle[0 if f > 0 else 1]
        assert abs(c.gap[i] - oracle.gap(i, 0.0, psi)) < ORACLE_TOL, (name, i, "g0")
        assert abs(c.clearance[i] - oracle.gap(i, theta, psi)) < ORACLE_TOL, (name, i, "Delta")


@pytest.mark.slow
def test_seed_design_matches_oracle_over_a_mesh_period(seed, oracle_for):
    """The seed's topological design at 16 crank phases over one mesh period, every flank pin, against the oracle.

    The relief pieces split the flank, so this design is not affected by the nearest-point defect
    (measured agreement 2e-12 mm at every phase sampled).  Tolerance ORACLE_TOL.  Slow: ~1200
    oracle distance evaluations.
    """
    phases = np.arange(16) / 16 * 2 * np.pi / 40
    c = exact_clearance(seed.gear, seed.topological, phases)
    oracle = oracle_for(seed.gear, seed.topological)
    for k, psi in enumerate(phases):
        for i in range(40):
            f = c.flank[k, i]
            if f == 0:
                continue
            assert abs(c.gap[k, i] - oracle.gap(i, 0.0, psi)) < ORACLE_TOL, (psi, i)
            theta = c.free_angle[k, 0 if f > 0 else 1]
            assert abs(c.clearance[k, i] - oracle.gap(i, theta, psi)) < ORACLE_TOL, (psi, i)


@pytest.mark.parametrize("name", ["topological", "classical", "mixed-phase"])
def test_free_angle_is_smallest_oracle_root(name, seed, oracle_for):
    """SPEC section 2: theta = min_i beta_i, beta_i the root of gap_i(beta) = 0 (found by Brent on the oracle).

    The minimum is attained at the pin(s) nearest phi0 (topological: every working pin; classical:
    pin 4 at 36 deg).  Tolerance 1e-9 relative (the oracle root is converged to 1e-14 relative; the
    model stops its take-up Newton at a clearance of 1e-11 mm, i.e. 1e-13 rad at l ~ 80 mm).
    """
    gear, mod, psi = DESIGNS[name](seed)
    c = exact_clearance(gear, mod, psi)
    oracle = oracle_for(gear, mod)
    for sense, flank in ((0, 1), (1, -1)):
        pins = [i for i in range(40) if c.flank[i] == flank]
        # the smallest root is among the pins with the smallest linear estimate g0/l (checked: 3 suffice)
        order = sorted(pins, key=lambda i: c.gap[i] / abs(c.arm[i]))[:3]
        roots = [oracle.closing_angle(i, psi) for i in order]
        assert c.free_angle[sense] == pytest.approx(min(roots), rel=1e-9), (name, sense)


@pytest.mark.parametrize("which", ["rotation", "topological"])
def test_v3_rotation_closes_all_working_pins_at_once(which, seed):
    """SPEC V3 / section 2 table: with a rotation the exact beta_i = dd on every working pin (conjugate flank).

    Rotation only: every flank pin; topological: the pins on the working segment (30..135 deg, pins
    4..15 and 25..36).  Tolerance 1e-9 relative (measured 1e-11).
    """
    mod = Modification(rotation=seed.rotation) if which == "rotation" else seed.topological
    c = exact_clearance(seed.gear, mod)
    working = [i for i in range(40) if c.flank[i] != 0] if which == "rotation" else list(range(4, 16)) + list(range(25, 37))
    np.testing.assert_allclose(c.closing_angle[working], seed.rotation, rtol=1e-9)
    np.testing.assert_allclose(c.free_angle, seed.rotation, rtol=1e-9)
    np.testing.assert_allclose(c.clearance[working], 0.0, rtol=0, atol=ORACLE_TOL)


def test_closing_angle_is_the_root_of_the_gap(seed, oracle_for):
    """SPEC section 2: "beta_i is the root of gap_i(beta) = 0 for the pin's flank".

    BUG (reported): exact_clearance returns closing_angle = theta + Delta_i/l_i plus one Newton
    step; where gap_i(beta) is not linear (relief pins) that is not the root.  Seed topological
    design, model vs oracle root [rad]: pin 1 (9 deg) 4.1028e-4 vs 4.2048e-4 (-2.4 %), pin 18
    5.2370e-4 vs 5.2471e-4 (-0.19 %), pin 19 (171 deg) 2.3815e-3 vs 3.5156e-3 (-32 %); the model's
    own gap at its closing angle is +0.63 um (pin 1) and +2.46 um (pin 19), not zero.  theta and
    Delta_i are not affected (the take-up is iterated to convergence at the minimising pins).
    Tolerance 1e-9 relative as for the working pins.
    """
    c = exact_clearance(seed.gear, seed.topological)
    oracle = oracle_for(seed.gear, seed.topological)
    for i in (1, 2, 3, 16, 17, 18, 19):
        assert c.closing_angle[i] == pytest.approx(oracle.closing_angle(i), rel=1e-9), i


def test_v3_consistent_gap_before_take_up(seed):
    """SPEC V3: `consistent` agrees with the exact path to < 0.1 um for 18 <= phi <= 162 deg
    (seed gear, Dr_rp = +0.01, Dr_p = -0.01) -- for the gap before take-up g0.

    Tolerance: SPEC's 0.1 um.  g0 in fact agrees at every pin, 9 and 171 deg included (measured
    largest difference 0.030 um at 9 deg), which the second assertion records with the same 0.1 um.
    """
    exact = exact_clearance(seed.gear, seed.classical)
    closed = clearance(seed.gear, seed.classical, model="consistent")
    in_range = list(range(2, 19))  # 18 .. 162 deg
    assert np.max(np.abs(exact.gap[in_range] - closed.gap[in_range])) < 1e-4
    right = list(range(1, 20))
    assert np.max(np.abs(exact.gap[right] - closed.gap[right])) < 1e-4


def test_v3_consistent_clearance_after_take_up_from_27_deg(seed):
    """SPEC V3 for the clearance after take-up Delta_i: < 0.1 um from 27 to 162 deg (pins 3..18).

    Tolerance: SPEC's 0.1 um (measured largest difference 0.060 um at 27 deg, < 0.04 um beyond).
    At 18 deg the difference is 0.24 um: see test_v3_clearance_discrepancy_at_18_deg.
    """
    exact = exact_clearance(seed.gear, seed.classical)
    closed = clearance(seed.gear, seed.classical, model="consistent")
    pins = list(range(3, 19))
    assert np.max(np.abs(exact.clearance[pins] - closed.clearance[pins])) < 1e-4
    left = [40 - i for i in pins]
    assert np.max(np.abs(exact.clearance[left] - closed.clearance[left])) < 1e-4


def test_v3_clearance_discrepancy_at_18_deg(seed, oracle_for):
    """Documents that SPEC V3's range is too wide for Delta_i: at 18 deg `consistent` is 0.24 um off.

    SPEC V3 says `consistent` agrees with the exact path to < 0.1 um for 18 <= phi <= 162 deg.  For
    the gap before take-up this holds; for the clearance after take-up it does not at 18 deg (pin 2):
    exact 3.0817 um (confirmed by the brute-force oracle), consistent 3.3255 um.  Reason: the
    closed form takes gap_i(beta) = g0_i - beta*l_i, linear in beta with the nominal arm l_2 =
    73.88 mm.  Near the root the concave flank is nearly conformal with the pin (rho = 5.21 mm
    against r_rp = 5 mm), so the nearest point slides along the flank and the contact normal turns
    as the disc turns: the local arm -d gap/d beta is 74.45 mm at beta = 0 and 75.69 mm at theta
    (measured on the oracle), gap_2(beta) is concave, and the linear take-up over-estimates the
    clearance left.  From 27 deg on the difference is < 0.07 um.
    Asserted: the difference lies in [0.2, 0.3] um (measured 0.2439 um); the exact value matches the
    oracle to ORACLE_TOL; the oracle's arm at theta exceeds l_2 by more than 2 % and the one at 0 by
    more than 0.5 % (measured 2.45 % and 0.77 %).
    """
    exact = exact_clearance(seed.gear, seed.classical)
    closed = clearance(seed.gear, seed.classical, model="consistent")
    diff = closed.clearance[2] - exact.clearance[2]
    assert 2e-4 < diff < 3e-4
    assert exact.clearance[2] == pytest.approx(3.0817e-3, abs=1e-7)
    assert closed.clearance[2] == pytest.approx(3.3255e-3, abs=1e-7)
    oracle = oracle_for(seed.gear, seed.classical)
    theta = exact.free_angle[0]
    assert abs(oracle.gap(2, theta) - exact.clearance[2]) < ORACLE_TOL
    h = 1e-7  # rad: the gap changes by ~7 nm, far above the oracle's 1e-12 mm resolution
    arm0 = -(oracle.gap(2, h) - oracle.gap(2, 0.0)) / h
    arm_theta = -(oracle.gap(2, theta) - oracle.gap(2, theta - h)) / h
    nominal = abs(exact.arm[2])
    assert arm0 > 1.005 * nominal and arm_theta > 1.02 * nominal
    # concave in beta: the mid-point lies above the chord
    assert oracle.gap(2, 0.5 * theta) > 0.5 * (oracle.gap(2, 0.0) + oracle.gap(2, theta)) + 1e-5


def test_v3_exact_take_up(seed, spec_ref, printed):
    """SPEC section 2 / V3: the exact take-up for Dr_rp = +0.01, Dr_p = -0.01 is theta = 0.6590'.

    Half-unit tolerance of the printed digits (0.00005').  `consistent` (0.6594') is not compared
    with a SPEC number; `paper` (0.6570') is in test_clearance.py.
    """
    c = exact_clearance(seed.gear, seed.classical)
    printed(c.free_angle[0], spec_ref["v3"]["theta_exact_arcmin"], scale=ARCMIN, what="exact theta+")
    printed(c.free_angle[1], spec_ref["v3"]["theta_exact_arcmin"], scale=ARCMIN, what="exact theta-")


def test_section2_relief_step_pin3(seed, spec_ref, printed, oracle_for, nearest):
    """SPEC section 2: seed pin 3 at 27 deg, nearest point on the junction: 1.161 um; a local search gives 1.376 um.

    The exact value is the model's Delta_3; the "local" value is the oracle's distance to the root
    relief piece alone, continued past phi1 as the smooth formula (what a Newton step from t = phi_i
    on the pin's own piece finds).  Tolerance: half a unit of the printed digit (0.0005 um).
    """
    c = exact_clearance(seed.gear, seed.topological)
    ref = spec_ref["section2"]
    printed(c.clearance[3], ref["pin3_exact_um"], scale=1e3, what="pin 3 exact")
    oracle = oracle_for(seed.gear, seed.topological)
    cx, cy = oracle.pin_centre(3)
    qx, qy = oracle.to_disc(cx, cy, c.free_angle[0])
    t3 = -2 * math.pi * 3 * 39 / 40
    origin = 2 * math.pi * math.floor(t3 / (2 * math.pi))
    local, _ = nearest(lambda t: oracle.point(t, 1, "root", origin), t3 - 0.3, t3 + 0.3, qx, qy)
    printed(local - 5.0, ref["pin3_local_um"], scale=1e3, what="pin 3 local")


def test_section2_closed_forms_off_the_working_segment(seed, spec_ref, printed):
    """SPEC section 2: off the working segment the closed forms are not accurate: at 9 deg exact 11.35 um,
    consistent 13.16 um (the difference, 1.81 um, is reported, not claimed as agreement).

    Half-unit tolerance of the printed digits (0.005 um).
    """
    exact = exact_clearance(seed.gear, seed.topological)
    closed = clearance(seed.gear, seed.topological, model="consistent")
    ref = spec_ref["section2"]
    printed(exact.clearance[1], ref["pin1_exact_um"], scale=1e3, what="9 deg exact")
    printed(closed.clearance[1], ref["pin1_consistent_um"], scale=1e3, what="9 deg consistent")
    assert (closed.clearance[1] - exact.clearance[1]) * 1e3 == pytest.approx(1.81, abs=0.01)


def test_tip_overlap_is_cut(seed, spec_ref, printed, oracle_for):
    """SPEC section 2: the per-flank rotation makes the two flanks overlap at the tip by about 2*dd*r (0.05 mm).

    The raw right and left flank tip points (t = pi, rotated by -dd and +dd) lie 2 dd |P(pi)| apart;
    the closed profile cuts the right flank before the tip (phi_hi < pi).  Tolerance: half a unit of
    the printed 0.05 mm for the SPEC number; 1e-9 relative for the chord 2 r sin(dd) ~ 2 r dd.
    """
    oracle = oracle_for(seed.gear, seed.topological)
    right = np.array(oracle.point(math.pi, 1, "tip", 0.0))
    left = np.array(oracle.point(math.pi, -1, "tip", 0.0))
    sep = float(np.hypot(*(right - left)))
    printed(sep, spec_ref["geometry"]["tip_overlap_mm"], what="tip overlap")
    assert sep == pytest.approx(2 * math.hypot(*right) * math.sin(seed.rotation), rel=1e-9)
    cut = close_profile(seed.gear, seed.topological).cut
    assert cut[0, 0] == 0.0 and 3.1 < cut[0, 1] < math.pi
    # no cut without rotation
    assert close_profile(seed.gear, seed.classical).cut[0, 1] == math.pi


def test_tip_cut_newton_equals_find_root(seed):
    """The tip cut of close_profile (a safeguarded Newton) is the root that scipy's bracketed find_root
    gives for the crossing of the right flank (model.profile.modified_profile) with the tip axis, on a
    batch of rotations, reliefs, equidistant and shift modifications; also when the iteration cap leaves
    every sample to find_root.  Tolerance 1e-14 rad: both stop at 1e-15 rad + 1e-15 relative."""
    from scipy.optimize import elementwise

    import topomod.model.exact as exact_module
    from topomod.model.profile import modified_profile

    rng = np.random.default_rng(12)
    n = 40
    relief = Relief(working_segment=(math.radians(30.0), math.radians(135.0)), root_clearance=rng.uniform(0, 0.1, n),
                    tip_clearance=rng.uniform(0, 0.1, n), exponent=rng.uniform(2.0, 20.0, n), fit="lsq")
    mod = Modification(rotation=rng.uniform(1e-5, 0.01, n), equidistant=rng.uniform(-0.02, 0.02, n),
                       shift=rng.uniform(-0.02, 0.02, n), relief=relief)
    w = math.pi / seed.gear.teeth

    def side(t, k):  # > 0 on the right flank's side of the tip axis (clockwise angle -w)
        one = Modification(rotation=mod.rotation[k], equidistant=mod.equidistant[k], shift=mod.shift[k],
                           relief=Relief(working_segment=relief.working_segment,
                                         root_clearance=relief.root_clearance[k],
                                         tip_clearance=relief.tip_clearance[k], exponent=relief.exponent[k]))
        x, y = modified_profile(seed.gear, one, t)
        return x * math.cos(w) + y * math.sin(w)

    expected = np.array([elementwise.find_root(lambda t, k=k: side(t, k), (math.pi / 2, math.pi),
                                               tolerances=dict(xatol=1e-15, xrtol=1e-15)).x for k in range(n)])
    assert np.max(np.abs(close_profile(seed.gear, mod).cut[:, 1] - expected)) < 1e-14
    cap = exact_module.CROSSING_ITERATIONS
    try:
        exact_module.CROSSING_ITERATIONS = 1  # every sample goes on to the find_root fallback
        assert np.max(np.abs(close_profile(seed.gear, mod).cut[:, 1] - expected)) < 1e-14
    finally:
        exact_module.CROSSING_ITERATIONS = cap


def test_v2_seed_k1_reading_exact_gaps(seed, spec_ref, printed):
    """SPEC V2 through the exact path: with K1 = a*z_c/r_p and no modification the gaps are negative, -2.4 um at worst.

    Half a unit of the printed digit.  The unmodified disc therefore does not fit (interference).
    """
    c = exact_clearance(seed.gear_e1, Modification())
    printed(np.nanmin(c.gap), spec_ref["v2"]["e1_cut_um"], scale=1e3, what="E1 exact gap")
    assert c.interference


def test_unmodified_gear_has_zero_gaps(seed):
    """SPEC section 1: the standard profile touches every pin (~1e-9 mm), so every gap and both free angles vanish.

    At psi = 0 and 0.05 rad (the phase sweep is test_unmodified_gear_has_zero_gaps_at_every_phase).
    Tolerance 1e-9 mm (SPEC section 1's figure) and 1e-9/r'_c rad.
    """
    c = exact_clearance(seed.gear, Modification(), np.array([0.0, 0.05]))
    on = c.flank != 0
    assert np.max(np.abs(c.gap[on])) < 1e-9 and np.max(np.abs(c.clearance[on])) < 1e-9
    assert np.max(np.abs(c.free_angle)) < 1e-9 / 85.8


# Regression (fixed): the nearest-point Newton once clipped a step that overshot a bracket end to that end and
# could cycle between the two ends: pins at 15.7..17.6 deg got gaps ~0.02-0.026 mm too large on profiles
# without a root-relief piece.  It now takes a regula falsi point inside the bracket instead.


def test_unmodified_gear_has_zero_gaps_at_every_phase(seed):
    """SPEC V2 through the exact path: the standard profile touches all pins at any crank phase.

    BUG (reported): over 60 phases of one mesh period the exact gap of the unmodified seed gear is
    ~1e-14 mm except for the pin whose mesh angle lies in about 15.7..17.6 deg (pin 1 at
    psi = 0.118..0.150 rad) or 342.4..344.3 deg (pin 38 at psi = 0.007..0.040 rad), where it is
    0.021-0.026 mm (e.g. psi = 0.13: pin 1 at 16.45 deg, gap 0.02550 mm; the oracle and the V2
    test of the model's own standard_profile give 3e-14 mm).  Cause (traced): on the single working
    piece [0, pi], started at pi/2 without a warm start, the bracketed Newton reaches t = 30.31 deg
    with bracket [0, 30.31 deg]; from there the Newton step lands at -4.2 deg, within half a bracket
    width of the lower end, so it is clipped to t = 0 (accepted, bracket unchanged); from t = 0 the
    step overshoots the upper end and is clipped to 30.31 deg.  The iterate cycles between the two
    bracket ends (the bracket never shrinks, the step is never below PARAM_TOL) until max_iter, and
    the better end, 30.31 deg, is returned: gap 0.0255 mm instead of 0 (the root is at 16.45 deg;
    plain bisection on that step converges).  The take-up then starts from that wrong gap.
    Tolerance 1e-9 mm (SPEC section 1).
    """
    phases = np.linspace(0, 2 * np.pi / 40, 61)[:-1]
    c = exact_clearance(seed.gear, Modification(), phases)
    on = c.flank != 0
    assert np.max(np.abs(c.gap[on])) < 1e-9
    assert np.max(np.abs(c.clearance[on])) < 1e-9


def test_exact_matches_oracle_in_the_phase_band(seed, oracle_for):
    """The same defect on the V3 design: at psi = 0.1319 rad pin 1 (16.56 deg) has exact g0 0.04203 mm,
    the oracle 0.01766 mm (`consistent` 0.01769 mm).  Tolerance ORACLE_TOL.
    """
    psi = 0.1319
    c = exact_clearance(seed.gear, seed.classical, psi)
    oracle = oracle_for(seed.gear, seed.classical)
    for i in (1, 38):
        assert abs(c.gap[i] - oracle.gap(i, 0.0, psi)) < ORACLE_TOL, i


def test_left_right_symmetry(seed):
    """At psi = 0 the symmetric design gives pin 40 - i the same gap and clearance as pin i (1e-11 mm)."""
    c = exact_clearance(seed.gear, seed.topological)
    right = np.arange(1, 20)
    np.testing.assert_allclose(c.gap[40 - right], c.gap[right], rtol=0, atol=1e-11)
    np.testing.assert_allclose(c.clearance[40 - right], c.clearance[right], rtol=0, atol=1e-11)


# ----------------------------------------------------------------------------------------------
# manufacturing and assembly error hooks (SPEC section 5)
# ----------------------------------------------------------------------------------------------
def test_error_hooks_match_oracle(seed, oracle_for):
    """pin_dx, pin_dy, pin_radius_delta, disc_dx, disc_dy move the geometry exactly (no linearisation).

    Random per-pin errors of a few um on the classical design at a non-zero phase, against the oracle
    fed with the same displaced geometry.  Tolerance ORACLE_TOL.
    """
    rng = np.random.default_rng(11)
    dx, dy, dr = (rng.uniform(-3e-3, 3e-3, 40) for _ in range(3))
    mod = Modification(equidistant=0.02, shift=-0.01)
    psi = 0.07
    c = exact_clearance(seed.gear, mod, psi, pin_dx=dx, pin_dy=dy, pin_radius_delta=dr, disc_dx=2e-3, disc_dy=-1e-3)
    oracle = oracle_for(seed.gear, mod)
    for i in range(0, 40, 3):
        if c.flank[i] == 0:
            continue
        theta = c.free_angle[0 if c.flank[i] > 0 else 1]
        kw = dict(dx=dx[i], dy=dy[i], radius_delta=dr[i], disc_dx=2e-3, disc_dy=-1e-3)
        assert abs(c.gap[i] - oracle.gap(i, 0.0, psi, **kw)) < ORACLE_TOL, i
        assert abs(c.clearance[i] - oracle.gap(i, theta, psi, **kw)) < ORACLE_TOL, i


def _first_order_cases(seed, d):
    """(name, pin_dx, pin_dy, disc_dx, SPEC section 5 e_j) for an error of size d [mm] at psi = 0."""
    phi = 2 * np.pi * np.arange(40) / 40
    k1 = 2.2 * 40 / 114.5
    s = 1 + k1**2 - 2 * k1 * np.cos(phi)
    arm = 85.8 * np.sin(phi) / np.sqrt(s)  # signed
    cx, cy = 114.5 * np.sin(phi), 114.5 * np.cos(phi) - 2.2
    nx, ny = cx / (114.5 * np.sqrt(s)), (cy - 2.2 * 39) / (114.5 * np.sqrt(s))
    dtheta = d / 114.5
    zero = np.zeros(40)
    return [
        ("radial", d * np.sin(phi), d * np.cos(phi), 0.0, d * (1 - k1 * np.cos(phi)) / np.sqrt(s)),
        ("angular", 114.5 * dtheta * np.cos(phi), -114.5 * dtheta * np.sin(phi), 0.0, dtheta * 40 / 39 * arm),
        ("housing", zero + 0.6 * d, zero + 0.8 * d, 0.0, d * (0.6 * nx + 0.8 * ny)),
        ("disc shift", zero, zero, d, -(d / 85.8) * arm),
    ]


def test_section5_first_order_error_terms(seed):
    """SPEC section 5 table: the first-order change e_j of the gap for pin radial and angular position,
    housing offset and disc shift, against the exact path on the seed gear (sign conventions included).

    Errors of d = 2 um and 1 um at psi = 0.  Two checks, both of which a wrong sign or factor fails:
    the first-order term captures the exact change to 1 % of d (measured remainder <= 0.66 % of d,
    at the nearly conformal root pins), and the remainder is second order: halving d divides it by
    4 (to 10 %) at every flank pin where it is above 1e-11 mm (rounding of the gaps is ~1e-14 mm).
    """
    base = exact_clearance(seed.gear, Modification())
    on = base.flank != 0
    d = 2e-3
    for (name, px, py, ddx, e), (_, px2, py2, ddx2, e2) in zip(_first_order_cases(seed, d), _first_order_cases(seed, d / 2)):
        with warnings.catch_warnings():
            warnings.simplefilter("error", ConvergenceWarning)
            r = exact_clearance(seed.gear, Modification(), pin_dx=px, pin_dy=py, disc_dx=ddx).gap - base.gap - e
            r2 = exact_clearance(seed.gear, Modification(), pin_dx=px2, pin_dy=py2, disc_dx=ddx2).gap - base.gap - e2
        assert np.max(np.abs(r[on])) <= 0.01 * d, name
        big = on & (np.abs(r) > 1e-11)
        assert big.sum() >= 10, name
        np.testing.assert_allclose(r[big] / r2[big], 4.0, rtol=0.1, err_msg=name)


def test_section5_first_order_terms_on_a_modified_profile(seed):
    """Characterises SPEC section 5's table on a modified profile (V3 design, g0 = 16-19 um).

    With a gap present the nearest point of the modified flank is not on the nominal contact
    normal n_j, so the table's coefficients are off by a term of order (modification x error): the
    remainder is first order in d.  Measured for d = 2 um: up to 1.53 % of d at the root pins
    (9 and 18 deg and their mirrors) and up to 0.23 % of d from 27 to 153 deg.  Asserted bounds:
    2 % and 0.3 % of d.  This is a property of the first-order table, not of the model; the
    closed-form error terms inherit it.
    """
    base = exact_clearance(seed.gear, seed.classical)
    d = 2e-3
    root = [1, 2, 38, 39]
    middle = [i for i in range(3, 38) if base.flank[i] != 0]
    for name, px, py, ddx, e in _first_order_cases(seed, d):
        r = np.abs(exact_clearance(seed.gear, seed.classical, pin_dx=px, pin_dy=py, disc_dx=ddx).gap - base.gap - e)
        assert np.max(r[root]) <= 0.02 * d, name
        assert np.max(r[middle]) <= 0.003 * d, name


def test_pin_radius_error_is_exact(seed):
    """SPEC section 5: a pin radius error dr changes the gap by exactly -dr (an offset of the pin circle).

    Tolerance 1e-15 mm (rounding of a subtraction).
    """
    base = exact_clearance(seed.gear, seed.topological)
    dr = np.linspace(-1e-3, 1e-3, 40)
    c = exact_clearance(seed.gear, seed.topological, pin_radius_delta=dr)
    on = base.flank != 0
    np.testing.assert_allclose(c.gap[on] - base.gap[on], -dr[on], rtol=0, atol=1e-15)


@pytest.mark.parametrize("engine", ["numpy", "kernel"])
def test_tooth_rotations_alike_are_the_disc_turned(seed, engine):
    """Per-tooth geometry (tooth_rotation with z_c columns) against facts of the fold: all teeth at 0 is the folded
    disc; all teeth turned by one angle g is the disc turned by g (a scalar tooth_rotation, which the code adds to
    the disc's rotation), so every gap changes and the free angles move by -g (right flank) and +g (left flank);
    a row of the wrong width is refused.  Three phases, one of them inside a mesh period.  Tolerance 1e-12 mm and
    1e-14 rad: the two paths fold by other floating-point operations (measured 5e-14 mm); the oracle of the
    turned teeth is tests/model/test_tooth_pitch_oracle.py."""
    from topomod.model import exact_kernel
    from topomod.model.errors import ModelInputError

    run = exact_clearance if engine == "numpy" else exact_kernel.exact_clearance
    phases, g = np.array([0.0, 0.05, 0.11]), 1e-5
    folded = run(seed.gear, seed.topological, phases)
    zero = run(seed.gear, seed.topological, phases, tooth_rotation=np.zeros((3, 39)))
    alike = run(seed.gear, seed.topological, phases, tooth_rotation=np.full((3, 39), g))
    turned = run(seed.gear, seed.topological, phases, tooth_rotation=g)
    for a, b in ((zero, folded), (alike, turned)):
        np.testing.assert_allclose(a.gap, b.gap, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.clearance, b.clearance, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.free_angle, b.free_angle, rtol=0, atol=1e-14)
    on = folded.flank != 0
    assert np.all(np.abs(turned.gap[on] - folded.gap[on]) > 1e-6 * np.abs(folded.arm[on]))
    np.testing.assert_allclose(turned.free_angle - folded.free_angle, np.broadcast_to([-g, g], (3, 2)), rtol=0,
                               atol=1e-12)
    with pytest.raises(ModelInputError, match="tooth_rotation has 40 columns; expected 39"):
        run(seed.gear, seed.topological, tooth_rotation=np.zeros(40))


@pytest.mark.parametrize("engine", ["numpy", "kernel"])
def test_tooth_profiles_alike_are_the_modification(seed, engine):
    """Per-tooth profiles (tooth_equidistant, tooth_flank_rotation with z_c columns: every tooth closed on its own)
    against the modification they add to: all teeth at 0 is the nominal disc, all teeth with the same additions
    is the modification with them added; a row of the wrong width is refused.  Tolerances as in
    test_tooth_rotations_alike_are_the_disc_turned (measured 5e-14 mm); the oracle of per-tooth profiles is
    tests/model/test_tooth_profile_oracle.py."""
    import dataclasses

    from topomod.model import exact_kernel
    from topomod.model.errors import ModelInputError

    run = exact_clearance if engine == "numpy" else exact_kernel.exact_clearance
    mod, phases, de, dd = seed.topological, np.array([0.0, 0.05, 0.11]), 2e-3, 1e-5
    cases = ((dict(tooth_equidistant=np.zeros((3, 39))), mod),
             (dict(tooth_equidistant=np.full((3, 39), de), tooth_flank_rotation=np.full((1, 39), dd)),
              dataclasses.replace(mod, equidistant=de, rotation=mod.rotation + dd)))
    for kwargs, same in cases:
        a, b = run(seed.gear, mod, phases, **kwargs), run(seed.gear, same, phases)
        np.testing.assert_allclose(a.gap, b.gap, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.clearance, b.clearance, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.free_angle, b.free_angle, rtol=0, atol=1e-14)
    with pytest.raises(ModelInputError, match="tooth_equidistant has 2 columns; expected 39"):
        run(seed.gear, mod, tooth_equidistant=np.zeros(2))
    with pytest.raises(ModelInputError, match=r"a tooth's modification .* rotation = .* is out of range"):
        run(seed.gear, mod, tooth_flank_rotation=np.full(39, -1e-3))


def test_non_convergence_is_a_flag_and_a_warning(seed):
    """STYLE.md: non-convergence is a ConvergenceWarning plus a per-sample flag, never an exception."""
    with pytest.warns(ConvergenceWarning):
        c = exact_clearance(seed.gear, seed.classical, max_iter=1)
    assert not c.converged
    assert exact_clearance(seed.gear, seed.classical).converged


def test_take_up_converges_when_the_tip_pin_decides(seed):
    """FINDING (fixed): the take-up 'Newton' uses the fixed slope |l_i| of the nominal arm, so it
    converges linearly where gap_i(beta) is not linear in beta, and the default max_iter = 12 can
    be too few.  Example found by hypothesis: seed gear, lsq relief (phi1, phi2) = (0.5, 2.0) rad,
    mu1 = 0.03125 mm, mu2 = 0, kappa = 3 (the lsq fit with mu2 = 0 adds 0.005 um of material at
    the tip, so the tip pins interfere), psi = 0.001953125 rad: the left-flank free angle is decided
    by pin 20 at 180.11 deg (arm 0.095 mm, g0 = -4.6 nm); after 12 iterations the flank's smallest
    clearance is still -2.8e-10 mm
    (tol 1e-11), converged = False and a ConvergenceWarning, which under the project's pytest
    configuration is an error when raised through evaluate_stage.  It converges by 20 iterations
    to theta- = -3.95249e-5 rad.
    """
    rel = Relief(working_segment=(0.5, 2.0), root_clearance=0.03125, tip_clearance=0.0, exponent=3.0, fit="lsq")
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        c = exact_clearance(seed.gear, Modification(relief=rel), 0.001953125)
    assert c.converged


def test_subnormal_phase_raises_no_warning(seed):
    """FINDING (fixed): at a subnormal crank phase (psi = 5e-324 rad) the pins at 0 and 180 deg
    have arms ~1e-322 mm; exact_clearance computes gap0/lever for all pins before masking the
    root/tip ones, and numpy's 'overflow encountered in divide' is raised from topomod.model.exact (an error
    under the project's warnings-as-errors configuration).  The errstate there ignores divide and
    invalid but not over.  Found by hypothesis (phase 2.2e-313).
    """
    rel = Relief(working_segment=(0.5, 2.0), root_clearance=0.03125, tip_clearance=0.0, exponent=3.0, fit="lsq")
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        exact_clearance(seed.gear, Modification(relief=rel), 5e-324)
