"""Tests of model/profile.py: the profile formulas, the envelope check V2 and the curvature check V4.

Oracles: the conftest's :class:`Oracle` evaluates the SPEC section 2 formula written out
independently; the envelope is measured as the distance from each pin centre to a dense,
locally refined sampling of the model's curve (``nearest``); curvature is compared with a
five-point finite-difference curvature of the parametric curve, as 1/rho.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

from topomod.model.params import Gear, Modification, Relief
from topomod.model.profile import (curvature_radius, curvature_radius_numeric, modified_profile, standard_profile,
                           theoretical_profile)

DEG = math.pi / 180


def disc_frame_pin(gear: Gear, i: int, phase: float):
    """Centre of pin i in the disc frame at crank phase psi (SPEC section 0, computed here from the text).

    Crank frame: O_p + r_p (sin phi_i, cos phi_i), O_p = (0, -a); the disc has turned clockwise by
    i_H*psi, so a crank-frame point is seen turned counter-clockwise by that angle.
    """
    rp, a = float(gear.pin_circle_radius), float(gear.eccentricity)
    phi = 2 * math.pi * i / gear.pins + phase
    x, y = rp * math.sin(phi), rp * math.cos(phi) - a
    ang = gear.pins / gear.teeth * phase
    c, s = math.cos(ang), math.sin(ang)
    return x * c - y * s, x * s + y * c


def contact_parameter(gear: Gear, i: int, phase: float) -> float:
    """t_i = -2 pi i z_c/z_p + psi (SPEC section 0)."""
    return -2 * math.pi * i * gear.teeth / gear.pins + phase


def fd_inverse_radius(fn, t, h=3e-3):
    """Signed 1/rho of the curve fn(t) by five-point central differences, + where concave seen from outside.

    Concave seen from outside the disc: the curvature vector points away from O_c, i.e. the left
    normal N = (-y', x') (along which the signed curvature k = (x'y'' - y'x'')/|P'|^3 bends the
    curve) has the sign of N.P times k.  This is independent of the direction of t.
    """
    p = lambda s: np.array(fn(s))
    d1 = (-p(t + 2 * h) + 8 * p(t + h) - 8 * p(t - h) + p(t - 2 * h)) / (12 * h)
    d2 = (-p(t + 2 * h) + 16 * p(t + h) - 30 * p(t) + 16 * p(t - h) - p(t - 2 * h)) / (12 * h * h)
    k = (d1[0] * d2[1] - d1[1] * d2[0]) / np.hypot(*d1) ** 3
    pt = p(t)
    outward = np.sign(-d1[1] * pt[0] + d1[0] * pt[1])
    return k * outward


# tolerance of the finite-difference curvature [1/mm]: with h = 3e-3 rad the truncation O(h^4) is
# ~1e-9 and the roundoff 16*eps*|P|/(12 h^2 |P'|^2) ~ 4e-9 (|P| ~ 110 mm, |P'| ~ 2.5 mm/rad): 1e-7
# is 25x that and 1e-6 of the largest curvature of the seed profile (0.25 1/mm)
FD_TOL = 1e-7


# ----------------------------------------------------------------------------------------------
# formulas
# ----------------------------------------------------------------------------------------------
def _oracle_points(oracle, t):
    out = np.empty((2, t.size))
    for n, tt in enumerate(t):
        origin = 2 * math.pi * math.floor(tt / (2 * math.pi))
        side = 1 if tt - origin < math.pi else -1
        phi_r = tt - origin if side > 0 else origin + 2 * math.pi - tt
        branch = "work"
        if oracle.segment is not None:
            phi1, phi2 = oracle.segment
            branch = "root" if phi_r < phi1 - 1e-12 else ("tip" if phi_r > phi2 + 1e-12 else "work")
        out[:, n] = oracle.point(tt, side, branch, origin)
    return out


@pytest.mark.parametrize("which", ["topological", "mixed", "e1"])
def test_modified_profile_matches_spec_formula(which, seed, oracle_for):
    """topomod.model.profile.modified_profile against SPEC section 2's formula written out by the oracle.

    Random profile parameters over the whole closed profile t in [0, 2 pi z_c).  Tolerance 1e-11 mm:
    coordinates of ~110 mm and trigonometric arguments up to 2 pi z_c ~ 245 rad carry a rounding
    of ~1e-13 mm, so 1e-11 leaves a factor 100 and is still far below any physical gap (1e-6 mm).
    """
    rel = Relief(working_segment=(0.4, 2.3), root_clearance=0.03, tip_clearance=0.05, exponent=6.0, fit="continuous")
    gear, mod = {
        "topological": (seed.gear, seed.topological),
        "mixed": (seed.gear, Modification(rotation=1e-3, equidistant=0.02, shift=-0.015, relief=rel)),
        "e1": (seed.gear_e1, Modification(rotation=4e-4, equidistant=-0.01, shift=0.01, relief=seed.relief)),
    }[which]
    t = np.random.default_rng(7).uniform(0, 2 * math.pi * 39, 400)
    x, y = modified_profile(gear, mod, t)
    want = _oracle_points(oracle_for(gear, mod), t)
    np.testing.assert_allclose(x, want[0], rtol=0, atol=1e-11)
    np.testing.assert_allclose(y, want[1], rtol=0, atol=1e-11)


def test_standard_and_theoretical_profiles_match_spec_formula(seed, oracle_for):
    """SPEC section 1: the standard profile is the section-2 curve with no modification; the theoretical has r_rp = 0.

    Tolerance 1e-11 mm as in the modified-profile test.
    """
    oracle = oracle_for(seed.gear, Modification())
    t = np.linspace(-3.0, 2 * math.pi * 39, 777)
    np.testing.assert_allclose(np.array(standard_profile(seed.gear, t)), _oracle_points(oracle, t), rtol=0, atol=1e-11)
    np.testing.assert_allclose(np.array(theoretical_profile(seed.gear, t)), np.array(oracle.theoretical(t)),
                               rtol=0, atol=1e-11)


@pytest.mark.parametrize("phase", [0.0, 0.3 * 2 * math.pi / 40, 0.77 * 2 * math.pi / 40, 2.0])
def test_pin_centres_lie_on_the_theoretical_profile(seed, phase):
    """SPEC sections 0-1: at crank phase psi the centre of pin i lies on the theoretical profile at t_i.

    This pins down the frame and sign conventions (disc turned clockwise by i_H psi, t_i =
    -2 pi i z_c/z_p + psi).  Tolerance 1e-10 mm: rounding of ~100 mm coordinates with trigonometric
    arguments up to ~240 rad.
    """
    g = seed.gear
    for i in range(40):
        x, y = theoretical_profile(g, contact_parameter(g, i, phase))
        px, py = disc_frame_pin(g, i, phase)
        assert math.hypot(x - px, y - py) < 1e-10, (i, phase)


# ----------------------------------------------------------------------------------------------
# V2: envelope
# ----------------------------------------------------------------------------------------------
def _pin_to_standard_profile(gear: Gear, i: int, phase: float, nearest) -> float:
    """Distance from pin i's centre to the model's standard profile within |t - t_i| <= pi, minus r_rp."""
    t_i = contact_parameter(gear, i, phase)
    px, py = disc_frame_pin(gear, i, phase)
    dist, _ = nearest(lambda t: standard_profile(gear, t), t_i - math.pi, t_i + math.pi, px, py)
    return dist - float(gear.pin_radius)


@pytest.mark.parametrize("phase", [0.0, 0.3 * 2 * math.pi / 40, 0.5 * 2 * math.pi / 40, 0.9 * 2 * math.pi / 40, 2.0])
def test_v2_standard_profile_touches_every_pin(seed, phase, spec_ref, nearest):
    """SPEC V2: the standard profile touches all z_p pins to < 1e-6 mm at any crank phase.

    The distance is measured independently (dense sampling of the model's curve, refined to
    machine precision) for all 40 pins, root and tip pins included.  Tolerance: SPEC's 1e-6 mm;
    SPEC section 1 states ~1e-9 mm, which the second assertion checks (measured: ~1e-13 mm).
    """
    gaps = np.array([_pin_to_standard_profile(seed.gear, i, phase, nearest) for i in range(40)])
    assert np.max(np.abs(gaps)) < spec_ref["v2"]["touch_tolerance_mm"]
    assert np.max(np.abs(gaps)) < 1e-9


def test_v2_seed_k1_reading_cuts_into_the_pins(seed, spec_ref, printed, nearest):
    """SPEC V2 / E1: with K1 = a*z_c/r_p the seed's profile cuts 2.4 um into the pins (pins stay put).

    Measured as the most negative distance-minus-radius over the pins at psi = 0; tolerance half a
    unit of the printed digit (0.05 um).  Every pin but the root and tip ones is cut into.
    """
    gaps = np.array([_pin_to_standard_profile(seed.gear_e1, i, 0.0, nearest) for i in range(40)])
    printed(gaps.min(), spec_ref["v2"]["e1_cut_um"], scale=1e3, what="E1 cut")
    assert np.sum(gaps < -1e-6) >= 36


# ----------------------------------------------------------------------------------------------
# V4: curvature
# ----------------------------------------------------------------------------------------------
def test_v4_curvature_formula_against_finite_differences(seed):
    """SPEC V4: rho(phi) of section 1 against finite differences of the parametric curve, as 1/rho.

    Compared as 1/rho because rho is infinite at the inflection.  Both flanks, 3001 points each;
    tolerance FD_TOL = 1e-7 1/mm (see its derivation above).
    """
    g = seed.gear
    t = np.concatenate([np.linspace(0.001, math.pi - 0.001, 3001), np.linspace(math.pi + 0.001, 2 * math.pi - 0.001, 3001)])
    fd = fd_inverse_radius(lambda s: standard_profile(g, s), t)
    np.testing.assert_allclose(fd, 1 / curvature_radius(g, t), rtol=0, atol=FD_TOL)
    # the model's own analytic-derivative curvature agrees to rounding (1e-12 1/mm)
    np.testing.assert_allclose(1 / curvature_radius_numeric(g, t), 1 / curvature_radius(g, t), rtol=0, atol=1e-12)


def test_v4_seed_k1_reading_curvature_is_that_of_its_curve(seed):
    """Under SPEC section 2's "k1 = a*zc/rp replaces K1 everywhere" (E1 switch) the model's standard
    profile is a different curve, and the section-1 formula evaluated with the replaced K1 is not its
    curvature: measured on the seed gear, |1/rho_formula - 1/rho_curve| reaches 0.0322 1/mm near
    40.5 deg, and at phi0 the formula says convex, -70.82 mm, where the drawn curve is concave,
    +55.90 mm.  (Found while writing these tests; fixed:) curvature_radius therefore uses the
    parametric derivatives under that reading, so the Hertz stresses and W_max of an E1 run use the
    drawn flank's curvature.  Oracle: finite differences of the drawn curve (FD_TOL).
    """
    g = seed.gear_e1
    t = np.linspace(0.001, math.pi - 0.001, 3001)
    fd = fd_inverse_radius(lambda s: standard_profile(g, s), t)
    np.testing.assert_allclose(fd, 1 / curvature_radius_numeric(g, t), rtol=0, atol=FD_TOL)
    np.testing.assert_allclose(1 / curvature_radius(g, t), fd, rtol=0, atol=FD_TOL)
    k1, rp, zp = float(g.k1), float(g.pin_circle_radius), g.pins
    s_ = 1 + k1**2 - 2 * k1 * np.cos(t)
    formula = rp * s_**1.5 / (k1 * (1 + zp) * np.cos(t) - (1 + zp * k1**2)) + float(g.pin_radius)
    assert 0.030 < np.abs(1 / formula - fd).max() < 0.034
    phi0 = float(g.phi0)
    s0 = 1 - k1**2
    assert rp * s0**1.5 / (k1 * (1 + zp) * k1 - (1 + zp * k1**2)) + 5.0 == pytest.approx(-70.82, abs=0.01)
    assert float(curvature_radius(g, np.array([phi0]))[0]) == pytest.approx(55.90, abs=0.01)


def test_v4_seed_curvature_values(seed, spec_ref, printed):
    """SPEC section 1: rho(phi0) = -68.25 mm, inflection at 38.60 deg, smallest convex |rho| = 4.055 mm
    near 74 deg, rho = 5.21 mm at the root (concave, nearly conformal with the 5 mm pin).

    Each number is found on the finite-difference curvature (independent of the formula):
    the inflection by Brent's method on 1/rho, the smallest convex |rho| by a bounded scalar
    minimisation.  Tolerance: half a unit of each printed digit; "near 74 deg" is taken as 74 +- 0.5.
    """
    ref = spec_ref["geometry"]
    g = seed.gear
    inv = lambda t: float(fd_inverse_radius(lambda s: standard_profile(g, s), np.array([t]))[0])
    printed(1 / inv(float(g.phi0)), ref["rho_phi0_mm"], what="rho(phi0)")
    printed(brentq(inv, 30 * DEG, 45 * DEG, xtol=1e-12), ref["inflection_deg"], scale=1 / DEG, what="inflection")
    best = minimize_scalar(inv, bounds=(50 * DEG, 100 * DEG), method="bounded", options=dict(xatol=1e-9))
    printed(-1 / best.fun, ref["min_convex_rho_mm"], what="min convex |rho|")
    printed(best.x, ref["min_convex_at_deg"], scale=1 / DEG, what="where")
    root = 1 / inv(1e-2)  # t = 0 itself is fine for the formula; the stencil is centred, so any small t
    printed(curvature_radius(g, 0.0), ref["root_rho_mm"], what="rho(0) formula")
    assert root == pytest.approx(float(curvature_radius(g, 1e-2)), rel=1e-6)
    assert curvature_radius(g, 0.0) > 5.0  # concave and just larger than the pin: no interference at the root


@pytest.mark.parametrize("ecc", [2.2, 0.5])
def test_theoretical_min_convex_radius_against_finite_differences(ecc, nearest):
    """SPEC section 1: |rho0|min of the theoretical profile, both branches of the closed form.

    a = 2.2 (K1 = 0.77 > (z_c - 1)/(2 z_c + 1) = 0.48): the interior minimum; a = 0.5 (K1 = 0.17):
    the tip value r_p(1 + K1)^2/(z_p K1 + 1).  The oracle is the smallest convex |rho| of the
    finite-difference curvature of the theoretical curve on a 20001-point grid refined by a bounded
    minimisation.  Tolerance 1e-6 relative: the FD curvature error (< 1e-7 1/mm) over 1/rho ~ 0.1-1.
    """
    g = Gear(pins=40, teeth=39, pin_circle_radius=114.5, pin_radius=0.3, eccentricity=ecc, face_width=10.0)
    fn = lambda s: theoretical_profile(g, s)
    t = np.linspace(1e-3, math.pi, 20001)
    inv = fd_inverse_radius(fn, t)
    j = int(np.argmin(inv))  # most negative 1/rho: the smallest convex radius
    lo, hi = t[max(j - 1, 0)], t[min(j + 1, t.size - 1)]
    if j == t.size - 1:  # at the tip: the grid's last point is the minimum
        value = -1 / inv[j]
    else:
        res = minimize_scalar(lambda s: float(fd_inverse_radius(fn, np.array([s]))[0]), bounds=(lo, hi),
                              method="bounded", options=dict(xatol=1e-10))
        value = -1 / res.fun
    assert float(g.min_convex_radius) == pytest.approx(value, rel=1e-6)


def test_curvature_signs(seed):
    """SPEC section 1 sign convention: + concave (root region), - convex (around phi0 and the tip)."""
    g = seed.gear
    assert curvature_radius(g, 10 * DEG) > 0
    assert curvature_radius(g, 60 * DEG) < 0
    assert curvature_radius(g, 179 * DEG) < 0
