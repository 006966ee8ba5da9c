"""Tests of model/relief.py: the topological tip/root relief of SPEC section 2 and check V8.

The independent oracle of the fits is the conftest's :meth:`Oracle.fit`: the SPEC text solved
with a column-scaled ``numpy.linalg.lstsq`` (lsq), the 2x2 system (endpoints) and the printed
closed form (continuous).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from topomod.model.errors import ModelInputError
from topomod.model.params import Relief
from topomod.model.relief import RELIEF_FITS, SEGMENT_TOL, fit_relief, relief_offset

PHI1, PHI2 = math.pi / 6, 3 * math.pi / 4
KAPPA = 5 * math.sqrt(2)


def relief(fit="lsq", kappa=KAPPA, mu1=0.04, mu2=0.04, segment=(PHI1, PHI2)):
    return Relief(working_segment=segment, root_clearance=mu1, tip_clearance=mu2, exponent=kappa, fit=fit)


def test_v8_lsq_coefficients(spec_ref, printed):
    """SPEC V8 / section 2: the lsq fit with kappa = 5*sqrt(2) gives m1 = 9.004e-12 mm, m2 = 0.03998 mm,
    "to every digit (9.0044e-12, 0.039976)".

    Tolerance: half a unit of the last printed digit, for both the 4- and the 5-digit prints.
    """
    ref = spec_ref["v8"]
    shape = fit_relief(relief())
    printed(shape.m1, ref["lsq_m1_mm"], what="m1")
    printed(shape.m2, ref["lsq_m2_mm"], what="m2")
    printed(shape.m1, ref["lsq_m1_5digits_mm"], what="m1 (5 digits)")
    printed(shape.m2, ref["lsq_m2_5digits_mm"], what="m2 (5 digits)")


def test_v8_lsq_kappa_7071(spec_ref, printed):
    """SPEC section 2: with kappa = 7.071 (the seed's rounded exponent) m1 = 9.0063e-12 mm; half-unit tolerance."""
    printed(fit_relief(relief(kappa=7.071)).m1, spec_ref["v8"]["lsq_m1_kappa_7071_mm"], what="m1(7.071)")


def test_endpoints_fit(spec_ref, printed):
    """SPEC section 2: the endpoints fit passes exactly through mu1 and mu2 (m2 = 0.04000 mm for the seed).

    Exactness: 1e-15 mm, a few ulps of 0.04 mm (the 2x2 solve is well conditioned after scaling).
    """
    shape = fit_relief(relief("endpoints"))
    printed(shape.m2, spec_ref["v8"]["endpoints_m2_mm"], what="m2 endpoints")
    assert relief_offset(0.0, shape) == pytest.approx(0.04, abs=1e-15)
    assert relief_offset(math.pi, shape) == pytest.approx(0.04, abs=1e-15)


@pytest.mark.parametrize("fit", ["lsq", "endpoints"])
def test_steps_at_the_segment_limits(fit, spec_ref, printed):
    """SPEC section 2 / E7: both two-term fits leave a step of 0.99 um at pi/6 and 0.155 um at 3 pi/4.

    The step is the one-sided limit of the two-term form at the limit (the relief is zero on the
    closed segment).  Tolerance: half a unit of the printed digit.
    """
    shape = fit_relief(relief(fit))
    eps = 1e-9  # outside the 1e-12 rad segment tolerance; the form changes by ~1e-10 um over it
    inside = relief_offset(np.array([PHI1, PHI2]), shape)
    assert np.all(inside == 0.0)
    printed(relief_offset(PHI1 - eps, shape), spec_ref["v8"]["step_phi1_um"], scale=1e3, what="step at pi/6")
    printed(relief_offset(PHI2 + eps, shape), spec_ref["v8"]["step_phi2_um"], scale=1e3, what="step at 3pi/4")


def test_continuous_fit_is_zero_at_the_limits_and_hits_mu():
    """SPEC section 2: the continuous fit is zero at phi1 and phi2 and equals mu1, mu2 at root and tip.

    Tolerances: at phi1 - 2e-12 rad (just outside the segment tolerance) the exact form is
    mu*kappa*2e-12/(e^(kappa*phi) - 1) < 1e-13 mm; at the root and the tip the form is mu1 and mu2
    to rounding (1e-16 mm).
    """
    shape = fit_relief(relief("continuous", mu1=0.04, mu2=0.03))
    assert np.isnan(shape.m1) and np.isnan(shape.m2)
    values = relief_offset(np.array([PHI1 - 2e-12, PHI2 + 2e-12]), shape)
    assert np.all(np.abs(values) < 1e-13)
    assert np.all(values >= 0)
    assert relief_offset(0.0, shape) == pytest.approx(0.04, abs=1e-16)
    assert relief_offset(math.pi, shape) == pytest.approx(0.03, abs=1e-16)


@pytest.mark.parametrize("fit", sorted(RELIEF_FITS))
def test_zero_on_the_closed_segment_with_tolerance(fit):
    """SPEC section 2: zero on the closed segment [phi1, phi2], compared with a tolerance of 1e-12 rad."""
    shape = fit_relief(relief(fit))
    phi = np.array([PHI1 - 0.5 * SEGMENT_TOL, PHI1, 1.0, 2.0, PHI2, PHI2 + 0.5 * SEGMENT_TOL])
    assert np.all(relief_offset(phi, shape) == 0.0)
    outside = relief_offset(np.array([PHI1 - 1e-6, PHI2 + 1e-6]), shape)
    assert np.all(outside > 0)
    assert SEGMENT_TOL == 1e-12


@pytest.mark.parametrize("fit", sorted(RELIEF_FITS))
def test_relief_matches_independent_oracle_on_a_grid(fit, oracle_for, seed):
    """The relief on a 2001-point grid of [0, pi] against the SPEC text solved independently.

    Tolerance 1e-14 mm: the relief is at most 0.04 mm, so this is a few ulps; both sides are the
    same formula evaluated in a different arrangement.
    """
    from topomod.model.params import Modification

    rel = relief(fit, mu1=0.05, mu2=0.03)
    oracle = oracle_for(seed.gear, Modification(relief=rel))
    phi = np.linspace(0, math.pi, 2001)
    got = relief_offset(phi, fit_relief(rel))
    branch = np.where(phi < PHI1 - 1e-12, 0, np.where(phi > PHI2 + 1e-12, 2, 1))
    want = np.select([branch == 0, branch == 2],
                     [oracle.relief(phi, "root"), oracle.relief(phi, "tip")], 0.0)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)


@settings(max_examples=40, deadline=None)
@given(phi1=st.floats(0.2, 1.2), width=st.floats(0.3, 1.5), mu1=st.floats(0.0, 0.1), mu2=st.floats(0.0, 0.1),
       kappa=st.floats(1.0, 12.0), fit=st.sampled_from(["lsq", "endpoints"]))
def test_two_term_fits_match_independent_lstsq(phi1, width, mu1, mu2, kappa, fit, oracle_for, seed):
    """(m1, m2) of the two-term fits against the oracle's column-scaled lstsq, for random inputs.

    Tolerance: 1e-12 relative to the largest relief value (the problems are solved in scaled
    bases of condition number < 1e3 for kappa <= 12, so 1e-12 leaves a factor ~10 over rounding).
    """
    from topomod.model.params import Modification

    phi2 = min(phi1 + width, math.pi - 0.1)
    rel = relief(fit, kappa=kappa, mu1=mu1, mu2=mu2, segment=(phi1, phi2))
    oracle = oracle_for(seed.gear, Modification(relief=rel))
    shape = fit_relief(rel)
    phi = np.linspace(0, math.pi, 101)
    scale = max(mu1, mu2, 1e-6)
    np.testing.assert_allclose(shape.m1 * np.exp(kappa * phi) + shape.m2 * np.exp(-kappa * phi),
                               oracle.relief(phi, "root"), rtol=0, atol=1e-12 * scale)


def test_derivatives_against_finite_differences():
    """d/dphi and d2/dphi2 of the relief against central differences (h = 1e-5 rad).

    Tolerance: truncation h^2 |f'''|/6 and roundoff eps*f/h^2 are both < 1e-8 of the derivative
    scale kappa^k * mu for this kappa; 1e-6 relative is a safe bound.
    """
    shape = fit_relief(relief())
    phi = np.array([0.1, 0.3, 2.5, 3.0])
    h = 1e-5
    f0, f1, f2 = relief_offset(phi, shape, derivatives=True)
    fp, fm = relief_offset(phi + h, shape), relief_offset(phi - h, shape)
    np.testing.assert_allclose(f1, (fp - fm) / (2 * h), rtol=1e-6)
    np.testing.assert_allclose(f2, (fp - 2 * f0 + fm) / h**2, rtol=1e-4)
    # zero on the working segment, derivatives included
    assert all(np.all(d == 0) for d in relief_offset(np.array([1.0, 2.0]), shape, derivatives=True))


def test_batch_relief_equals_single():
    """A batch of reliefs (S,) against points (S, P) gives each sample's own relief (STYLE: batch = single)."""
    mu1 = np.array([0.02, 0.04, 0.06])
    kappa = np.array([4.0, KAPPA, 9.0])
    batch = fit_relief(relief(mu1=mu1, kappa=kappa))
    phi = np.tile(np.linspace(0, math.pi, 50), (3, 1))
    got = relief_offset(phi, batch)
    for s in range(3):
        single = relief_offset(phi[s], fit_relief(relief(mu1=float(mu1[s]), kappa=float(kappa[s]))))
        np.testing.assert_allclose(got[s], single, rtol=1e-14, atol=1e-18)


def test_no_relief_is_zero():
    assert np.all(relief_offset(np.linspace(0, math.pi, 5), None) == 0.0)


def test_unknown_fit_lists_allowed():
    """STYLE.md: a name chosen from a registry; the error lists the allowed names."""
    with pytest.raises(ModelInputError) as info:
        relief("spline")
    for name in RELIEF_FITS:
        assert repr(name) in str(info.value)


@pytest.mark.parametrize("fit", ["lsq", "endpoints", "continuous"])
def test_the_smallest_exponent_allowed_gives_the_small_kappa_limit(fit):
    """At the lower end of params.KAPPA_RANGE every fit is still well conditioned: against kappa = 1e-2 (ten times
    larger, so the relief differs by its first-order change in kappa, O(kappa pi) ~ 3 % at most) it agrees to 5e-2
    relative and is finite and non-negative at the root, the tip and two relief points.  A bound set too low fails
    here: at 1e-8 the lsq and endpoints fits are 15 % off, at 1e-300 NaN."""
    from topomod.model.params import KAPPA_RANGE

    phi = np.array([0.0, 0.3, 2.5, math.pi])
    low = relief_offset(phi, fit_relief(relief(kappa=KAPPA_RANGE[0], fit=fit)))
    near = relief_offset(phi, fit_relief(relief(kappa=1e-2, fit=fit)))
    assert np.all(np.isfinite(low)) and np.all(low >= 0)
    np.testing.assert_allclose(low, near, rtol=5e-2)
