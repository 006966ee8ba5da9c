"""Tests of model/clearance.py: the closed forms `consistent` and `paper` of SPEC section 2.

Each closed form is checked against the SPEC table written out here from its text (independent
of the model's arrangement), and its take-up against its definition: `consistent` takes
theta = min over the flank's pins of g0_i/l_i, `paper` takes theta = Delta-c/r'_c at phi0.  The
comparison with the exact geometric path is in test_exact.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from topomod.model.clearance import CLEARANCE_MODELS, clearance, closed_form_gap, radial_clearance, side_clearance
from topomod.model.errors import ModelInputError
from topomod.model.params import Modification
from topomod.model.relief import fit_relief, relief_offset

ARCMIN = 180 * 60 / math.pi


def table(gear, phi):
    """K1, S, l/r'_c and r'_c of SPEC sections 0 and 2 at mesh angles phi (right flank, phi in (0, pi))."""
    k1 = 2.2 * 40 / 114.5 if gear.k1_definition == "a*zp/rp" else 2.2 * 39 / 114.5
    s = 1 + k1**2 - 2 * k1 * np.cos(phi)
    return k1, s, np.sin(phi) / np.sqrt(s), 2.2 * 39


RIGHT = np.arange(1, 20)  # right-flank pins at psi = 0 (SPEC section 0)
PHI = 2 * np.pi * RIGHT / 40


@pytest.mark.parametrize("model", ["consistent", "paper"])
def test_flanks_and_arms(seed, model):
    """Per-pin fields: phi_i, l_i = r'_c sin phi/sqrt(S), flank numbers; NaN at the root and tip pins."""
    c = clearance(seed.gear, seed.classical, model=model)
    k1, s, unit, rc = table(seed.gear, c.phi)
    np.testing.assert_allclose(c.arm, rc * unit, rtol=1e-14, atol=1e-13)
    assert c.flank[RIGHT].tolist() == [1] * 19 and c.flank[[0, 20]].tolist() == [0, 0]
    assert np.isnan(c.gap[[0, 20]]).all() and np.isnan(c.clearance[[0, 20]]).all()
    assert c.converged.all() and c.model == model


def test_consistent_equidistant(seed):
    """SPEC section 2 table, equidistant Dr_rp: g0 = Dr_rp, theta = min g0/l = Dr_rp/max l_i, Delta = g0 - theta l.

    The table's take-up Dr_rp/r'_c is the phi0 value; with pins at 9 deg steps the largest arm is
    l(36 deg) = 0.99764 r'_c, so theta is 0.24 % larger.  Tolerances 1e-15 mm / 1e-13 relative:
    the same few operations done in another order.
    """
    mod = Modification(equidistant=0.01)
    c = clearance(seed.gear, mod, model="consistent")
    k1, s, unit, rc = table(seed.gear, PHI)
    np.testing.assert_allclose(c.gap[RIGHT], 0.01, rtol=0, atol=1e-15)
    theta = 0.01 / (rc * unit.max())
    np.testing.assert_allclose(c.free_angle, [theta, theta], rtol=1e-13)
    np.testing.assert_allclose(c.clearance[RIGHT], 0.01 - theta * rc * unit, rtol=0, atol=1e-15)
    assert theta * rc / 0.01 == pytest.approx(1 / 0.99764, rel=1e-5)
    assert np.min(c.clearance[RIGHT]) == pytest.approx(0.0, abs=1e-15)


def test_consistent_shift(seed):
    """SPEC section 2 table, shift Dr_p: g0 = -Dr_p (1 - K1 cos phi)/sqrt(S); theta = min g0/l.

    The continuous minimum of g0/l is -Dr_p sqrt(1 - K1^2)/r'_c (the table's take-up, at phi0);
    over the discrete pins the minimum is at pin 4 (36 deg, the pin nearest phi0 = 39.8 deg), where
    (1 - K1 cos 36)/sin 36 = 0.6434 against sqrt(1 - K1^2) = 0.6398: theta is 0.57 % larger.
    Tolerance 1e-15 mm on g0 (rounding).
    """
    mod = Modification(shift=-0.01)
    c = clearance(seed.gear, mod, model="consistent")
    k1, s, unit, rc = table(seed.gear, PHI)
    g0 = 0.01 * (1 - k1 * np.cos(PHI)) / np.sqrt(s)
    np.testing.assert_allclose(c.gap[RIGHT], g0, rtol=0, atol=1e-15)
    theta = np.min(g0 / (rc * unit))
    assert c.free_angle[0] == pytest.approx(theta, rel=1e-13)
    assert int(np.argmin(g0 / (rc * unit))) == 3  # pin 4
    table_theta = 0.01 * math.sqrt(1 - k1**2) / rc
    assert theta / table_theta == pytest.approx(0.01 * (1 - k1 * math.cos(PHI[3])) / math.sin(PHI[3]) / rc / table_theta,
                                                rel=1e-13)
    assert 1.005 < theta / table_theta < 1.006
    np.testing.assert_allclose(c.clearance[RIGHT], g0 - theta * rc * unit, rtol=0, atol=1e-15)


def test_consistent_rotation(seed):
    """SPEC section 2 table, rotation: g0 = dd*l, theta = dd, Delta = 0 (conjugate: all working pins close at once).

    Tolerances: theta to 1e-13 relative, Delta to 1e-15 mm (g0/l - dd is rounding).
    """
    c = clearance(seed.gear, Modification(rotation=seed.rotation), model="consistent")
    np.testing.assert_allclose(c.free_angle, seed.rotation, rtol=1e-13)
    np.testing.assert_allclose(c.clearance[c.flank != 0], 0.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(c.closing_angle[c.flank != 0], seed.rotation, rtol=1e-13)


def test_consistent_topological(seed):
    """SPEC section 2 table, topological: g0 = dd*l + Dr_rp(phi); theta = dd; consistent Delta = Dr_rp(phi).

    The relief is the model's (its own tests are in test_relief.py).  Tolerance 1e-15 mm.
    """
    c = clearance(seed.gear, seed.topological, model="consistent")
    k1, s, unit, rc = table(seed.gear, PHI)
    rel = relief_offset(PHI, fit_relief(seed.relief))
    np.testing.assert_allclose(c.gap[RIGHT], seed.rotation * rc * unit + rel, rtol=0, atol=1e-15)
    np.testing.assert_allclose(c.free_angle, seed.rotation, rtol=1e-13)
    np.testing.assert_allclose(c.clearance[RIGHT], rel, rtol=0, atol=1e-15)
    # working pins (30 .. 135 deg: pins 4 .. 15) carry no clearance
    assert np.all(c.clearance[4:16] == pytest.approx(0.0, abs=1e-15))


def test_paper_forms(seed):
    """SPEC section 2, `paper`: the textbook clearance Delta as printed and theta = Delta-c/r'_c at phi0.

    Equidistant Dr_rp (1 - sin phi/sqrt S); shift -Dr_p (1 - K1 cos phi - sqrt(1 - K1^2) sin phi)/sqrt(S);
    relief Dr_rp(phi)(1 - sin phi/sqrt S) (the seed's E8).  Tolerance 1e-15 mm.
    """
    mod = Modification(rotation=seed.rotation, equidistant=0.01, shift=-0.01, relief=seed.relief)
    c = clearance(seed.gear, mod, model="paper")
    k1, s, unit, rc = table(seed.gear, PHI)
    rel = relief_offset(PHI, fit_relief(seed.relief))
    want = (0.01 * (1 - unit) + 0.01 * (1 - k1 * np.cos(PHI) - math.sqrt(1 - k1**2) * np.sin(PHI)) / np.sqrt(s)
            + rel * (1 - unit))
    np.testing.assert_allclose(c.clearance[RIGHT], want, rtol=0, atol=1e-15)
    delta_c = 0.01 + 0.01 * math.sqrt(1 - k1**2) + seed.rotation * rc
    np.testing.assert_allclose(c.free_angle, delta_c / rc, rtol=1e-14)
    np.testing.assert_allclose(c.gap[RIGHT], want + delta_c / rc * rc * unit, rtol=0, atol=1e-15)


def test_v3_paper_take_up(seed, spec_ref, printed):
    """SPEC section 2 / V3: `paper` gives theta = 0.6570' for Dr_rp = +0.01, Dr_p = -0.01 (exact: 0.6590').

    Half-unit tolerance of the printed digits (0.00005').
    """
    c = clearance(seed.gear, seed.classical, model="paper")
    printed(c.free_angle[0], spec_ref["v3"]["theta_paper_arcmin"], scale=ARCMIN, what="paper theta")
    printed(c.free_angle[1], spec_ref["v3"]["theta_paper_arcmin"], scale=ARCMIN, what="paper theta (left)")


def test_side_and_radial_clearance(seed):
    """SPEC section 2: Delta-c = Dr_rp - Dr_p sqrt(1 - K1^2) + dd r'_c; Delta-j = Dr_rp - Dr_p, no rotation term.

    The seed's rotation 0.02/85.8 rad is a side clearance of 0.02 mm exactly (1e-15 mm).
    """
    k1 = 2.2 * 40 / 114.5
    mod = Modification(rotation=1e-4, equidistant=0.012, shift=-0.007)
    assert side_clearance(seed.gear, mod) == pytest.approx(0.012 + 0.007 * math.sqrt(1 - k1**2) + 1e-4 * 85.8, rel=1e-14)
    assert radial_clearance(mod) == pytest.approx(0.019, rel=1e-14)
    assert side_clearance(seed.gear, seed.topological) == pytest.approx(0.02, abs=1e-15)
    assert radial_clearance(seed.topological) == 0.0


@pytest.mark.parametrize("model", ["consistent", "paper"])
def test_left_flank_mirrors_right_flank(seed, model):
    """At psi = 0 the nominal design is symmetric: pin 40 - i (left) mirrors pin i (right) exactly."""
    c = clearance(seed.gear, Modification(rotation=seed.rotation, equidistant=0.003, shift=-0.004, relief=seed.relief),
                  model=model)
    left = 40 - RIGHT
    np.testing.assert_allclose(c.gap[left], c.gap[RIGHT], rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(c.clearance[left], c.clearance[RIGHT], rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(c.arm[left], -c.arm[RIGHT], rtol=1e-13)
    assert c.free_angle[0] == pytest.approx(c.free_angle[1], rel=1e-13)


def test_closed_form_gap_is_linear_in_the_modifications(seed):
    """`consistent` g0 is the sum of the table's g0 column over the modifications present (SPEC section 2)."""
    phi = np.linspace(0.1, 3.0, 30)
    flank = np.ones(30, int)
    parts = [Modification(rotation=seed.rotation), Modification(equidistant=0.01), Modification(shift=-0.01),
             Modification(relief=seed.relief)]
    total = Modification(rotation=seed.rotation, equidistant=0.01, shift=-0.01, relief=seed.relief)
    np.testing.assert_allclose(closed_form_gap(seed.gear, total, phi, flank),
                               sum(closed_form_gap(seed.gear, m, phi, flank) for m in parts), rtol=0, atol=1e-16)


def test_seed_k1_reading_replaces_k1_in_the_closed_forms(seed):
    """SPEC section 2: k1 = a*zc/rp replaces K1 in S, l_i and the closed forms (the pins stay where they are)."""
    c = clearance(seed.gear_e1, seed.classical, model="consistent")
    k1, s, unit, rc = table(seed.gear_e1, PHI)
    np.testing.assert_allclose(c.arm[RIGHT], rc * unit, rtol=1e-14)
    np.testing.assert_allclose(c.gap[RIGHT], 0.01 + 0.01 * (1 - k1 * np.cos(PHI)) / np.sqrt(s), rtol=0, atol=1e-15)
    assert np.all(np.abs(c.arm[RIGHT] - clearance(seed.gear, seed.classical, model="consistent").arm[RIGHT]) > 1e-3)


def test_batch_phase_equals_single(seed):
    """A batch of phases (S,) gives each phase's own result (closed forms: bitwise up to rounding 1e-15)."""
    phases = np.array([0.0, 0.03, 0.11])
    batch = clearance(seed.gear, seed.topological, phases, model="consistent")
    assert batch.gap.shape == (3, 40) and batch.free_angle.shape == (3, 2)
    for s, psi in enumerate(phases):
        one = clearance(seed.gear, seed.topological, psi, model="consistent")
        np.testing.assert_allclose(batch.gap[s], one.gap, rtol=1e-15, atol=1e-18)
        np.testing.assert_allclose(batch.clearance[s], one.clearance, rtol=1e-15, atol=1e-18)
        np.testing.assert_allclose(batch.free_angle[s], one.free_angle, rtol=1e-15)


def test_unknown_model_lists_allowed_names(seed):
    """STYLE.md: the registry drives the error message."""
    with pytest.raises(ModelInputError) as info:
        clearance(seed.gear, seed.classical, model="textbook")
    for name in CLEARANCE_MODELS:
        assert repr(name) in str(info.value)
