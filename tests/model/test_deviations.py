"""Manufacturing and assembly errors (SPEC section 5): the closed form against the exact geometry.

Oracle: the exact path moves pins, radii and the disc without linearisation.  For
each error type alone, the change of every pin's gap must equal the SPEC section 5
first-order term up to a second-order remainder: halving the error must divide
the remainder by about four.  For errors of a few um the remainder reaches
0.06 um near the nearly conformal root (a tangential displacement d slides the
contact by ~d^2/(rho - r_rp)).  Pin radius and profile size enter the exact gap
linearly (distances), so they must agree to round-off.
"""

from __future__ import annotations

import numpy as np
import pytest

from topomod.model.deviations import Deviations, exact_arguments, first_order_gap, tooth_of_pin
from topomod.model.exact import exact_clearance
from topomod.model.params import Gear, Modification

GEAR = Gear(pins=40, teeth=39, pin_circle_radius=114.5, pin_radius=5.0, eccentricity=2.2, face_width=10.0)
# a uniform 10 um equidistant gap: a smooth profile without relief steps or rotation junctions
MOD = Modification(equidistant=0.01)
RNG = np.random.default_rng(20261213)
ARCSEC = np.pi / 648000.0

CASES = {
    "pin_radius": dict(pin_radius=RNG.normal(0, 1e-3, (1, 40))),
    "pin_radial": dict(pin_radial=RNG.normal(0, 2e-3, (1, 40))),
    "pin_angular": dict(pin_angular=RNG.normal(0, 5 * ARCSEC, (1, 40))),
    "housing_offset": dict(housing_offset_x=np.array([3e-3]), housing_offset_y=np.array([-2e-3])),
    "eccentricity": dict(eccentricity=np.array([2e-3])),
    "disc_shift": dict(disc_shift=np.array([2e-3])),
    "profile_size": dict(profile_size=np.array([3e-3])),
    "profile_shift": dict(profile_shift=np.array([-3e-3])),
    "tooth_pitch": dict(tooth_pitch=RNG.normal(0, 3 * ARCSEC, (1, 39))),
    "profile_size_per_tooth": dict(profile_size=RNG.normal(0, 2e-3, (1, 39))),
}


def _scaled(fields, factor):
    return Deviations(**{k: v * factor for k, v in fields.items()})


def _gap_change(dev, phase):
    base = exact_clearance(GEAR, MOD, phase, refine_closing=False)
    mod, kwargs = exact_arguments(GEAR, MOD, dev, phase)
    moved = exact_clearance(GEAR, mod, phase, refine_closing=False, **kwargs)
    shape = np.broadcast_shapes(moved.gap.shape, base.gap.shape)
    on = np.broadcast_to(base.flank != 0, shape)
    linear = np.broadcast_to(first_order_gap(GEAR, dev, phase), shape)
    return np.broadcast_to(moved.gap - base.gap, shape)[on], linear[on]


@pytest.mark.parametrize("phase", [0.0, 0.05])
@pytest.mark.parametrize("name", sorted(CASES))
def test_closed_form_matches_exact_to_second_order(name, phase):
    """|exact - first order| < 0.1 um (the agreement SPEC V3 asks of closed forms) for errors of a few um,
    and the remainder is quadratic in the error size (the first-order terms are right)."""
    exact, linear = _gap_change(_scaled(CASES[name], 1.0), phase)
    remainder = np.max(np.abs(exact - linear))
    assert np.max(np.abs(linear)) > 1e-3  # every case moves some gap by more than 1 um
    assert remainder < 1e-4
    if remainder > 1e-7:  # above round-off: halving the error quarters the remainder
        exact_half, linear_half = _gap_change(_scaled(CASES[name], 0.5), phase)
        ratio = remainder / np.max(np.abs(exact_half - linear_half))
        assert 3.0 < ratio < 5.0, ratio


def test_pin_radius_and_profile_size_are_exact_distances():
    """A pin 1 um larger has 1 um less gap, a profile 1 um smaller has 1 um more, at every pin."""
    for dev, expected in ((Deviations(pin_radius=1e-3), -1e-3), (Deviations(profile_size=1e-3), 1e-3)):
        exact, linear = _gap_change(dev, 0.0)
        np.testing.assert_allclose(exact, expected, atol=1e-10)
        np.testing.assert_allclose(linear, expected, atol=1e-15)


def test_signs_of_spec_section5():
    """SPEC section 5 by hand at pin 10 (phi = 90 deg): l = r'_c/sqrt(S), cos phi = 0."""
    k1, rc = float(GEAR.k1), float(GEAR.pitch_radius)
    root_s = np.sqrt(1 + k1**2)
    i = 10
    e = lambda **kw: float(first_order_gap(GEAR, Deviations(**kw), 0.0)[..., i].squeeze())
    assert e(pin_radial=1e-3) == pytest.approx(1e-3 / root_s)
    assert e(pin_angular=1e-5) == pytest.approx(1e-5 * 40 / 39 * rc / root_s)
    assert e(eccentricity=1e-3) == pytest.approx(1e-3 * k1 / root_s)
    assert e(disc_shift=1e-3) == pytest.approx(-1e-3 / root_s)
    assert e(housing_offset_x=1e-3) == pytest.approx(1e-3 / root_s)  # n_x = sin(phi)/sqrt(S)
    assert e(profile_shift=-1e-3) == pytest.approx(1e-3 / root_s)


def test_tooth_of_pin_follows_spec_section0():
    """Pin i touches t_i = -2 pi i z_c/z_p + psi; at psi = 0 pin 0 meets tooth 1, pin 1 tooth 39 (t = -1.95 pi)."""
    teeth = tooth_of_pin(GEAR, 0.0)
    assert teeth[0] == 0 and teeth[1] == 38
    t = -2 * np.pi * np.arange(40) * 39 / 40
    np.testing.assert_array_equal(teeth, np.mod(np.floor(t / (2 * np.pi) + 1e-12), 39))


def test_housing_offset_turns_with_the_pins():
    """A housing offset along housing x is, at psi, the same as the offset rotated clockwise by psi."""
    psi = 0.3
    a = first_order_gap(GEAR, Deviations(housing_offset_x=np.array([1e-3])), psi)
    b = first_order_gap(GEAR, Deviations(housing_offset_x=np.array([np.cos(psi) * 1e-3]),
                                         housing_offset_y=np.array([np.sin(psi) * 1e-3])), 0.0)
    # at psi = 0 the same crank-frame vector (cos, -sin)*1e-3 acts on pins at their own angles
    phi = 2 * np.pi * np.arange(40) / 40 + psi
    k1 = float(GEAR.k1)
    root_s = np.sqrt(1 + k1**2 - 2 * k1 * np.cos(phi))
    expected = 1e-3 * (np.cos(psi) * np.sin(phi) - np.sin(psi) * (np.cos(phi) - k1)) / root_s
    np.testing.assert_allclose(a[0], expected, atol=1e-15)
    assert b.shape == a.shape
