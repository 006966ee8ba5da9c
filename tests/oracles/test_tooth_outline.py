"""Tests of the independent tooth-outline oracle itself (tests/oracles/tooth_outline.py).

The oracle is loaded by file path (the suite runs with --import-mode=importlib), independent of the
working directory.  Expected values come from SPEC.md sections 0-2 and data/README.md only.
"""

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest


def _load():
    name = "topomod_oracle_tooth_outline"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, Path(__file__).resolve().with_name("tooth_outline.py"))
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


to = _load()

GEAR = dict(pins=40, teeth=39, pin_circle_radius=114.5, pin_radius=5.0, eccentricity=2.2)
K1 = 2.2 * 40 / 114.5
RC = 2.2 * 39  # r'_c
SEED_ROTATION = 0.02 / RC
SEED_RELIEF = dict(phi1=math.radians(30.0), phi2=math.radians(135.0), mu1=0.04, mu2=0.04,
                   kappa=5.0 * math.sqrt(2.0), fit="lsq")
SEED = dict(GEAR, rotation=SEED_ROTATION, relief=SEED_RELIEF)
RHO_MIN = 4.055  # SPEC section 1: smallest convex |rho| of the seed's actual profile [mm]


def _gear():
    return to._Gear(40, 39, 114.5, 5.0, 2.2)


def _arm(phi):
    return RC * np.sin(phi) / np.sqrt(1.0 + K1**2 - 2.0 * K1 * np.cos(phi))


def _normal(tooth, flank, phi):
    t = to.nominal_parameter(np.full(phi.size, tooth), flank, phi)
    P = to.standard_point(t, _gear())
    n = to.standard_normal(t, _gear())
    return P, n


def _dev(tooth, flank, phi, **kw):
    phi = np.asarray(phi, float)
    return to.deviation(np.full(phi.size, tooth), np.full(phi.size, flank), phi, **kw)


FULL = np.radians(np.linspace(0.0, 180.0, 91))
INTERIOR = np.radians(np.linspace(10.0, 170.0, 81))


# ---------------------------------------------------------------------------------------- frame


def test_normal_is_outward_and_matches_the_parametric_derivative():
    for flank in (1, -1):
        (px, py), (nx, ny) = _normal(3, flank, FULL)
        assert np.all(nx * px + ny * py > 0.0)  # away from the disc centre
        assert np.allclose(np.hypot(nx, ny), 1.0, atol=1e-14)
        t = to.nominal_parameter(np.full(FULL.size, 3), flank, FULL)
        h = 1e-30
        x, y = to._curve(t + 1j * h, _gear(), 114.5, K1, 5.0, 0.0)
        dx, dy = np.imag(x) / h, np.imag(y) / h
        norm = np.hypot(dx, dy)
        assert np.allclose(nx, dy / norm, atol=1e-13) and np.allclose(ny, -dx / norm, atol=1e-13)


def test_root_of_tooth_one_on_plus_y():
    x, y = to.standard_point(0.0, _gear())
    assert abs(x) < 1e-14 and y == pytest.approx(114.5 - 2.2 - 5.0, abs=1e-12)
    xt, yt = to.standard_point(math.pi, _gear())
    assert math.hypot(xt, yt) == pytest.approx(114.5 + 2.2 - 5.0, abs=1e-12)


# ---------------------------------------------------------------------------------------- relief


def test_seed_lsq_coefficients():
    m1, m2 = to.relief_coefficients(SEED_RELIEF)
    assert m1 == pytest.approx(9.0044e-12, rel=5e-5)
    assert m2 == pytest.approx(0.039976, rel=5e-5)
    m1b, _ = to.relief_coefficients(dict(SEED_RELIEF, kappa=7.071))
    assert m1b == pytest.approx(9.0063e-12, rel=5e-5)


def test_relief_fits_and_steps():
    # SPEC section 2: steps of 0.99 um at pi/6 and 0.155 um at 3pi/4 (lsq)
    lo, hi = to.relief_value([math.radians(30.0) - 1e-9, math.radians(135.0) + 1e-9], SEED_RELIEF)
    assert lo == pytest.approx(0.99e-3, abs=0.01e-3) and hi == pytest.approx(0.155e-3, abs=0.001e-3)
    assert np.all(to.relief_value(np.radians([30.0, 80.0, 135.0]), SEED_RELIEF) == 0.0)
    m1, m2 = to.relief_coefficients(dict(SEED_RELIEF, fit="endpoints"))
    assert m2 == pytest.approx(0.04000, abs=1e-6)
    ends = to.relief_value([0.0, math.pi], dict(SEED_RELIEF, fit="endpoints"))
    assert np.allclose(ends, [0.04, 0.04], atol=1e-15)
    cont = dict(SEED_RELIEF, fit="continuous")
    assert to.relief_coefficients(cont) is None
    v = to.relief_value([0.0, math.radians(30.0) - 1e-10, math.radians(135.0) + 1e-10, math.pi], cont)
    assert np.allclose(v, [0.04, 0.0, 0.0, 0.04], atol=1e-10)


# ---------------------------------------------------------------------------------------- deviation


def test_unmodified_profile_has_zero_deviation():
    for flank in (1, -1):
        assert np.max(np.abs(_dev(1, flank, FULL, **GEAR))) < 1e-9
        assert np.max(np.abs(_dev(39, flank, FULL, **GEAR))) < 1e-9


def test_equidistant():
    for flank in (1, -1):
        d = _dev(7, flank, INTERIOR, **GEAR, equidistant=0.01)
        assert np.max(np.abs(d + 0.01)) < 1e-7


@pytest.mark.parametrize("fit", ["lsq", "endpoints", "continuous"])
def test_pure_relief_is_minus_the_relief(fit):
    # with a varying offset the ground point at t is P(t) - dr(phi) n(t): exact, on every piece
    relief = dict(SEED_RELIEF, fit=fit)
    phi = np.radians(np.linspace(0.25, 179.75, 72))
    for flank in (1, -1):
        d = _dev(2, flank, phi, **GEAR, relief=relief, equidistant=0.002)
        assert np.max(np.abs(d + 0.002 + to.relief_value(phi, relief))) < 1e-11


def test_shift_first_order():
    phi = np.radians(np.linspace(18.0, 162.0, 49))
    S = 1.0 + K1**2 - 2.0 * K1 * np.cos(phi)
    for shift in (-1e-4, -1e-3):
        d = _dev(4, 1, phi, **GEAR, shift=shift)
        g0 = -shift * (1.0 - K1 * np.cos(phi)) / np.sqrt(S)
        assert np.max(np.abs(d + g0)) < 60.0 * shift**2  # second order (5.1e-8 mm at 1e-3)


def test_small_rotation_first_order():
    for flank in (1, -1):
        err = {}
        for dd in (1e-6, 1e-5):
            d = _dev(5, flank, INTERIOR, **GEAR, rotation=dd)
            err[dd] = np.max(np.abs(d + dd * np.abs(_arm(INTERIOR))))
            assert np.max(np.abs(d + dd * np.abs(_arm(INTERIOR))) / (dd * np.abs(_arm(INTERIOR)))) < 2e-3
        assert err[1e-6] < 1e-9
        assert 80.0 < err[1e-5] / err[1e-6] < 120.0  # the residual is second order


def test_pure_offset_first_order():
    for e in ((3e-4, -2e-4), (3e-5, -2e-5)):
        for flank in (1, -1):
            (px, py), (nx, ny) = _normal(3, flank, FULL)
            d = _dev(3, flank, FULL, **GEAR, offset_x=e[0], offset_y=e[1])
            bound = 1.2 * (e[0] ** 2 + e[1] ** 2) / (2.0 * RHO_MIN)
            assert np.max(np.abs(d - (e[0] * nx + e[1] * ny))) < max(bound, 1e-12)


def test_alignment_first_order():
    alpha = 1e-7
    for flank in (1, -1):
        (px, py), (nx, ny) = _normal(11, flank, FULL)
        d = _dev(11, flank, FULL, **GEAR, alignment=alpha)
        # clockwise turn: displacement alpha*(y, -x)
        assert np.max(np.abs(d - alpha * (py * nx - px * ny))) < 1e-10


def test_all_teeth_alike_without_mounting_errors():
    phi = np.radians(np.linspace(0.0, 180.0, 19))
    ref = _dev(1, 1, phi, **SEED)
    for tooth in (2, 20, 39):
        assert np.max(np.abs(_dev(tooth, 1, phi, **SEED) - ref)) < 1e-11
        assert np.max(np.abs(_dev(tooth, -1, phi, **SEED) - ref)) < 1e-11


# ---------------------------------------------------------------------------------------- seed


def test_tip_crossing_of_the_seed():
    # SPEC section 2: the flanks overlap within about 1.0 deg of pi (2.2 deg at 5e-4 rad); the
    # crossing of the symmetric flanks is on the tooth axis, so the overlap is 2 (pi - phi_cross).
    kw = dict(GEAR, equidistant=0.0, shift=0.0, relief=SEED_RELIEF)
    c = math.degrees(math.pi - to.tip_crossing_phi(1, **kw, rotation=SEED_ROTATION))
    assert 0.0 < c < 1.0
    assert 2.0 * c == pytest.approx(1.0, rel=0.1)
    c5 = math.degrees(math.pi - to.tip_crossing_phi(1, **kw, rotation=5e-4))
    assert 2.0 * c5 == pytest.approx(2.2, rel=0.1)
    assert to.tip_crossing_phi(1, **dict(kw, rotation=0.0)) == math.pi  # no overlap without rotation


def test_seed_continuous_near_tip_and_root():
    mount = dict(SEED, alignment=7.2722e-5, offset_x=0.003, offset_y=-0.002)
    tip = np.radians(np.arange(178.0, 180.0 + 1e-9, 0.01))
    root = np.radians(np.arange(0.0, 2.0 + 1e-9, 0.01))
    for kw in (SEED, mount):
        for flank in (1, -1):
            for phi in (tip, root):
                d = _dev(1, flank, phi, **kw)
                assert np.all(np.isfinite(d))
                assert np.max(np.abs(np.diff(d))) < 0.05e-3  # no jump above 0.05 um
    # the two flanks meet at the tip and at the root (same nominal point)
    for kw in (SEED, mount):
        assert _dev(1, 1, [math.pi], **kw)[0] == pytest.approx(_dev(1, -1, [math.pi], **kw)[0], abs=1e-12)
        assert _dev(2, 1, [0.0], **kw)[0] == pytest.approx(_dev(1, -1, [0.0], **kw)[0], abs=1e-12)


def test_seed_first_order_on_the_working_segment():
    # deviation = -rotation*|l| to first order (zero relief on [30, 135] deg); the rotation also
    # slides the flank tangentially by up to rotation*|P| (26 um), which bends the surface away from
    # the fixed normal by at most (rotation*|P|)^2 / (2 |rho|min) = 0.084 um (0.050 um measured)
    phi = np.radians(np.linspace(32.0, 133.0, 21))
    bound = (SEED_ROTATION * (114.5 + 2.2 - 5.0)) ** 2 / (2.0 * RHO_MIN)
    for flank in (1, -1):
        d = _dev(1, flank, phi, **SEED)
        err = np.abs(d + SEED_ROTATION * _arm(phi))
        assert err.max() < bound
        assert err.max() > 0.02e-3  # the second-order term is there (the oracle is not linearised)


def test_convergence_under_refinement():
    phi = np.radians(np.arange(0.0, 180.0 + 1e-9, 2.5))
    mount = dict(SEED, alignment=7.2722e-5, offset_x=0.003, offset_y=-0.002)
    for flank in (1, -1):
        a = _dev(1, flank, phi, **mount, vertices=10000)
        b = _dev(1, flank, phi, **mount, vertices=20000)
        assert np.max(np.abs(a - b)) < 1e-9
        # the plain polyline (no refinement) converges to the refined value as h^2
        p1 = _dev(1, flank, phi, **mount, vertices=25000, refine=False)
        p2 = _dev(1, flank, phi, **mount, vertices=50000, refine=False)
        e1, e2 = np.max(np.abs(p1 - b)), np.max(np.abs(p2 - b))
        assert e1 < 2e-7 and e2 < e1 / 3.0


def test_outline_is_closed_and_inside_the_standard_tooth():
    x, y = to.tooth_outline(1, **SEED, neighbours=True)
    assert np.all(np.isfinite(x)) and x.size > 1000
    seg = np.hypot(np.diff(x), np.diff(y))
    assert seg.max() < 0.1  # root gap (~0.05 mm) and steps are short straight segments
    r = np.hypot(x, y)
    assert r.max() < 114.5 + 2.2 - 5.0 and r.min() > 114.5 - 2.2 - 5.0 - 0.05
