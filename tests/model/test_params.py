"""Tests of model/params.py: derived quantities of the seed gear and every refusal at the boundary.

SPEC section 1 requires that K1 >= 1, an undercut and overlapping pins are refused with a clear
error; STYLE.md requires the whole message: the parameter, the value and the valid range.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from topomod.model.errors import GeometryError, ModelInputError
from topomod.model.params import Gear, Material, Modification, Relief

SEED_GEAR = dict(pins=40, teeth=39, pin_circle_radius=114.5, pin_radius=5.0, eccentricity=2.2, face_width=10.0)


def gear(**change) -> Gear:
    return Gear(**{**SEED_GEAR, **change})


def test_error_hierarchy():
    """GeometryError is a ModelInputError is a ValueError (STYLE.md: errors)."""
    assert issubclass(GeometryError, ModelInputError)
    assert issubclass(ModelInputError, ValueError)


def test_seed_derived_quantities(seed, spec_ref, printed):
    """SPEC section 0: K1 = a*z_p/r_p = 0.768559, i_H = 1.025641, r'_c = a*z_c = 85.8 mm, phi0 = 39.775 deg.

    Tolerance: half a unit of the last printed digit (the numbers are rounded in SPEC).
    """
    ref = spec_ref["geometry"]
    g = seed.gear
    printed(g.k1, ref["k1"], what="K1")
    printed(g.ratio, ref["ratio"], what="i_H")
    printed(g.pitch_radius, ref["pitch_radius_mm"], what="r'_c")
    printed(g.phi0, ref["phi0_deg"], scale=180 / math.pi, what="phi0")
    # the two readings of K1 (SPEC E1): the geometric one stays a*z_p/r_p
    assert seed.gear_e1.k1 == pytest.approx(2.2 * 39 / 114.5, rel=1e-15)
    assert seed.gear_e1.k1_geometric == pytest.approx(2.2 * 40 / 114.5, rel=1e-15)


def test_theoretical_min_convex_radius_seed(seed, spec_ref):
    """SPEC section 1: |rho0|min = r_p*sqrt(27(1 - K1^2) z_c/(z_p + 1)^3) = 9.054 mm for the seed (> 5 mm).

    The formula gives 9.05470 mm: SPEC's "9.054" is that value truncated, not rounded (rounded it
    is 9.055, which is also what SPEC's own "smallest convex |rho| = 4.055 mm" of the actual profile
    implies, 4.055 + r_rp).  The test asserts the truncation reading, [9.054, 9.055), and the
    rounding to 9.055: a tolerance of one unit of the last printed digit, not half, because that
    is all a truncated number supports.
    """
    value = float(seed.gear.min_convex_radius)
    assert spec_ref["geometry"]["theoretical_min_convex_rho_mm"] == "9.054"
    assert 9.054 <= value < 9.055
    assert f"{value:.3f}" == "9.055"
    assert value > 5.0  # no undercut for the seed


@pytest.mark.parametrize("change, words", [
    (dict(eccentricity=3.0), ("K1", "eccentricity", "< 1")),              # K1 = 1.048
    (dict(eccentricity=2.2, pin_circle_radius=88.0), ("K1",)),             # K1 = 1.0 exactly
    (dict(pin_radius=8.99), ("pin_radius", "overlap")),                   # r_p sin(pi/z_p) = 8.98 mm
    (dict(eccentricity=2.8, pin_radius=5.0), ("pin_radius", "undercut")),  # |rho0|min = 2.95 mm
])
def test_geometry_refused(change, words):
    """SPEC section 1: K1 >= 1, overlapping pins and an undercut raise GeometryError naming the parameter."""
    with pytest.raises(GeometryError) as info:
        gear(**change)
    for word in words:
        assert word in str(info.value)


def test_overlap_and_undercut_limits_are_where_spec_puts_them(spec_ref):
    """SPEC section 1: pins overlap when r_rp >= r_p sin(pi/z_p) = 8.98 mm; |rho0|min = 9.054 mm.

    Just inside both limits the gear is built; just outside each it is refused (1e-9 relative margin,
    far below any tolerance a designer uses and far above rounding).
    """
    limit = 114.5 * math.sin(math.pi / 40)
    assert f"{limit:.2f}" == spec_ref["geometry"]["overlap_limit_mm"]
    gear(pin_radius=limit * (1 - 1e-9))
    with pytest.raises(GeometryError, match="overlap"):
        gear(pin_radius=limit * (1 + 1e-9))
    # undercut limit below the overlap limit: a = 2.5 mm gives |rho0|min ~ 6.4 mm
    g = gear(eccentricity=2.5, pin_radius=1.0)
    rho_min = float(g.min_convex_radius)
    assert rho_min < limit
    gear(eccentricity=2.5, pin_radius=rho_min * (1 - 1e-9))
    with pytest.raises(GeometryError, match="undercut"):
        gear(eccentricity=2.5, pin_radius=rho_min * (1 + 1e-9))


def test_batch_with_one_bad_sample_is_refused():
    """A batch is validated sample by sample: one K1 >= 1 among good ones is refused."""
    with pytest.raises(GeometryError, match="K1"):
        gear(eccentricity=np.array([2.0, 2.2, 3.0]))


@pytest.mark.parametrize("change, word", [
    (dict(teeth=38), "teeth"),
    (dict(teeth=40), "teeth"),
    (dict(pins=2, teeth=1), "pins"),
    (dict(pins=40.0), "pins"),
    (dict(pin_radius=-5.0), "pin_radius"),
    (dict(face_width=0.0), "face_width"),
    (dict(eccentricity=float("nan")), "eccentricity"),
    (dict(pin_circle_radius=np.ones((2, 2))), "pin_circle_radius"),
    (dict(k1_definition="a*zp/rc"), "k1"),
])
def test_bad_gear_input(change, word):
    """teeth != pins - 1 and other bad inputs raise ModelInputError naming the parameter (STYLE.md)."""
    with pytest.raises(ModelInputError) as info:
        gear(**change)
    assert word in str(info.value)


def test_unknown_k1_definition_lists_allowed_names():
    """STYLE.md: the registry drives the error message listing the allowed names."""
    with pytest.raises(ModelInputError) as info:
        gear(k1_definition="zp")
    assert "'a*zp/rp'" in str(info.value) and "'a*zc/rp'" in str(info.value)


@pytest.mark.parametrize("kwargs, word", [
    (dict(youngs_modulus=0.0, poisson_ratio=0.3), "youngs_modulus"),
    (dict(youngs_modulus=2.06e5, poisson_ratio=0.5), "poisson_ratio"),
    (dict(youngs_modulus=2.06e5, poisson_ratio=-0.1), "poisson_ratio"),
])
def test_bad_material(kwargs, word):
    with pytest.raises(ModelInputError) as info:
        Material(**kwargs)
    assert word in str(info.value)


def test_material_compliance():
    """2(1 - nu^2)/E of GCr15 [1/MPa]."""
    m = Material(youngs_modulus=2.06e5, poisson_ratio=0.3)
    assert m.compliance == pytest.approx(2 * (1 - 0.09) / 2.06e5, rel=1e-15)


def test_one_material_compliance_is_the_old_formula_bit_for_bit():
    """A study that names only the single material keeps its results bit for bit: the pair's compliance
    (1 - nu^2)/E + (1 - nu^2)/E equals the former 2.0*(1 - nu^2)/E exactly, for any E and nu."""
    e = np.array([2.06e5, 7.0e4, 1.13e5, 3.3e3, 2.1e5 * (1 + 1e-9)])
    nu = np.array([0.3, 0.33, 0.342, 0.0, 0.4999])
    m = Material(youngs_modulus=e, poisson_ratio=nu)
    np.testing.assert_array_equal(m.compliance, 2.0 * (1.0 - nu**2) / e)
    np.testing.assert_array_equal(m.part("pin")[0], e)
    np.testing.assert_array_equal(m.part("disc")[1], nu)


def test_two_materials_combined_compliance():
    """1/E* = (1 - nu_p^2)/E_p + (1 - nu_d^2)/E_d (Johnson, Contact Mechanics, ch. 4), written out by hand for
    steel (206 GPa, 0.3) on aluminium (70 GPa, 0.33): 0.91/206000 + 0.8911/70000 = 1.71475...e-5 per MPa;
    symmetric in the two parts.  Tolerance: 1e-15 relative (rounding)."""
    m = Material(pin_youngs_modulus=2.06e5, pin_poisson_ratio=0.3, disc_youngs_modulus=7.0e4,
                 disc_poisson_ratio=0.33)
    by_hand = 0.91 / 206000.0 + 0.8911 / 70000.0
    assert float(m.compliance) == pytest.approx(by_hand, rel=1e-15)
    swapped = Material(disc_youngs_modulus=2.06e5, disc_poisson_ratio=0.3, pin_youngs_modulus=7.0e4,
                       pin_poisson_ratio=0.33)
    assert float(swapped.compliance) == pytest.approx(by_hand, rel=1e-15)
    # a common value with one part's own: the other part takes the common one
    mixed = Material(youngs_modulus=2.06e5, poisson_ratio=0.3, disc_youngs_modulus=7.0e4, disc_poisson_ratio=0.33)
    assert float(mixed.compliance) == pytest.approx(by_hand, rel=1e-15)
    assert tuple(map(float, mixed.part("pin"))) == (2.06e5, 0.3)
    assert tuple(map(float, mixed.part("disc"))) == (7.0e4, 0.33)


@pytest.mark.parametrize("kwargs, words", [
    (dict(poisson_ratio=0.3), ["pin_youngs_modulus is missing", "give youngs_modulus (both parts)"]),
    (dict(youngs_modulus=2e5, pin_poisson_ratio=0.3), ["disc_poisson_ratio is missing"]),
    (dict(youngs_modulus=2e5, poisson_ratio=0.3, disc_youngs_modulus=0.0), ["disc_youngs_modulus = 0", "> 0 MPa"]),
    (dict(youngs_modulus=2e5, poisson_ratio=0.3, pin_poisson_ratio=0.5), ["pin_poisson_ratio = 0.5", "0 <= nu < 0.5"]),
    (dict(youngs_modulus=2e5, poisson_ratio=0.3, disc_poisson_ratio=float("nan")), ["disc_poisson_ratio", "finite"]),
])
def test_bad_two_materials(kwargs, words):
    with pytest.raises(ModelInputError) as info:
        Material(**kwargs)
    for word in words:
        assert word in str(info.value), (word, str(info.value))


RELIEF = dict(working_segment=(math.pi / 6, 3 * math.pi / 4), root_clearance=0.04, tip_clearance=0.04,
              exponent=5 * math.sqrt(2))


@pytest.mark.parametrize("change, word", [
    (dict(fit="quadratic"), "fit"),
    (dict(working_segment=(3 * math.pi / 4, math.pi / 6)), "working_segment"),
    (dict(working_segment=(0.0, 1.0)), "working_segment"),
    (dict(working_segment=(1.0, math.pi)), "working_segment"),
    (dict(working_segment=1.0), "working_segment"),
    (dict(root_clearance=-0.01), "root_clearance"),
    (dict(tip_clearance=-0.01), "tip_clearance"),
    (dict(exponent=0.0), "exponent"),
    (dict(exponent=1e-300), "exponent"),  # positive, but the relief fits are NaN there (params.KAPPA_RANGE)
    (dict(exponent=201.0), "exponent"),
])
def test_bad_relief(change, word):
    with pytest.raises(ModelInputError) as info:
        Relief(**{**RELIEF, **change})
    assert word in str(info.value)


@pytest.mark.parametrize("change, word", [
    (dict(rotation=-1e-4), "rotation"),
    (dict(rotation=0.02), "rotation"),
    (dict(equidistant=1.5), "equidistant"),
    (dict(shift=float("inf")), "shift"),
    (dict(relief="lsq"), "relief"),
])
def test_bad_modification(change, word):
    with pytest.raises(ModelInputError) as info:
        Modification(**change)
    assert word in str(info.value)


def test_material_survives_replace_and_batch_slicing():
    """dataclasses.replace (the chunked evaluation slices every field) keeps what was given: a common constant
    with one part's own stays valid, and slicing a batch of disc moduli slices the compliance."""
    import dataclasses

    m = Material(youngs_modulus=2.06e5, poisson_ratio=0.3, disc_youngs_modulus=np.array([7e4, 7.1e4, 6.9e4]))
    again = dataclasses.replace(m)
    np.testing.assert_array_equal(again.compliance, m.compliance)
    part = dataclasses.replace(m, disc_youngs_modulus=m.disc_youngs_modulus[1:])
    np.testing.assert_array_equal(part.compliance, m.compliance[1:])
