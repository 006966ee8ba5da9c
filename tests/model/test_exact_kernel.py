"""The compiled exact clearance against the numpy reference of topomod.model.exact, and against the
independent geometric oracle of tests/model/conftest.py (issue 8, items 1-2).

The kernel computes the same gaps per sample (to rounding) and takes the flanks up by another iteration (Newton on
exact closing rates over candidate pins, where the reference uses secant slopes on every pin), which stops at the
same tolerance: gaps agree within 1e-9 mm; clearances within 1e-9 mm and free angles and closing angles within
1e-9 relative (plus 1e-9 mm / r'_c, the same length at the largest arm, for angles near zero), each widened by the
band in which both take-ups may stop (:func:`_take_up_band`, which matters only where a pin of small arm decides);
which pins have a closing angle, the jammed flanks (free angle -inf), the interference and convergence flags
exactly; on unconverged samples see :func:`_assert_same`.  On > 10^4 random designs: perturbed gears, rotation,
shift, equidistant (interference and jammed flanks included), relief of every fit and none, manufacturing
errors of SPEC section 5 as geometry (model.deviations.exact_arguments: pin positions and radii, housing
offset, eccentricity, disc shift, profile size and shift, per-tooth pitch errors), random crank phases; and the
tip-pin family of :func:`test_take_up_with_a_tip_pin_that_hardly_closes`.
"""

from __future__ import annotations

import math
import threading
import warnings

import numba
import numpy as np
import pytest

from topomod.model.batch import take
from topomod.model.clearance import clearance
from topomod.model.deviations import Deviations, exact_arguments
from topomod.model.errors import ConvergenceWarning, GeometryError, ModelInputError
from topomod.model.exact import TAKE_UP_TOL
from topomod.model.exact_kernel import exact_clearance as compiled
from topomod.model.params import Gear, Modification, Relief

LENGTH = 1e-9  # mm
REL = 1e-9
ANGLE = 1e-9 / 85.8  # rad: 1e-9 mm at the arm r'_c of the seed
DESIGNS = 2600  # per relief fit (three) and without relief: 4 x 2600 > 10^4


def _random_case(rng, size, fit, per_tooth_size=False):
    """Perturbed seed gears, modifications and manufacturing errors at random phases, as exact_clearance arguments
    (with ``per_tooth_size`` each tooth its own size error)."""
    gear = Gear(pins=40, teeth=39, pin_circle_radius=rng.uniform(114.4, 114.6, size),
                pin_radius=rng.uniform(4.98, 5.02, size), eccentricity=rng.uniform(2.19, 2.21, size), face_width=10.0)
    relief = None
    if fit is not None:
        phi1 = np.radians(rng.uniform(15.0, 45.0, size))
        relief = Relief(working_segment=(phi1, phi1 + np.radians(rng.uniform(60.0, 120.0, size))),
                        root_clearance=rng.uniform(0.0, 0.06, size), tip_clearance=rng.uniform(0.0, 0.06, size),
                        exponent=rng.uniform(2.0, 15.0, size), fit=fit)
    # equidistant down to -10 um: interference on part of the batch; on a twentieth -50 ... -20 um: jammed flanks
    equidistant = np.where(rng.random(size) < 0.05, rng.uniform(-0.05, -0.02, size), rng.uniform(-0.01, 0.02, size))
    mod = Modification(rotation=rng.uniform(0.0, 5e-4, size), shift=rng.uniform(-0.01, 0.01, size),
                       equidistant=equidistant, relief=relief)
    dev = Deviations(pin_radius=rng.normal(0.0, 2e-3, (size, 40)), pin_radial=rng.normal(0.0, 3e-3, (size, 40)),
                     pin_angular=rng.normal(0.0, 2e-5, (size, 40)), housing_offset_x=rng.normal(0.0, 3e-3, size),
                     housing_offset_y=rng.normal(0.0, 3e-3, size), eccentricity=rng.normal(0.0, 2e-3, size),
                     disc_shift=rng.normal(0.0, 2e-3, size),
                     profile_size=rng.normal(0.0, 3e-3, (size, 39) if per_tooth_size else size),
                     profile_shift=rng.normal(0.0, 2e-3, size), tooth_pitch=rng.normal(0.0, 1.5e-5, (size, 39)))
    phase = rng.uniform(0.0, 2.0 * np.pi, size)
    as_ground, kwargs = exact_arguments(gear, mod, dev, phase)
    return gear, as_ground, phase, kwargs


def _take_up_band(reference):
    """Per sample and flank, how far two take-ups may end apart in the free angle [rad]: each stops once the flank's
    smallest clearance is within TAKE_UP_TOL of zero, so the deciding pin's clearances differ by up to 2 TAKE_UP_TOL,
    and the angle by that over its closing rate, about its arm |l_d| (2.4e-11 rad for a tip pin of arm 0.42 mm; up
    to 0.35 of it seen).  Every other pin's clearance then differs by its own arm times that angle.  0 where the
    flank did not settle or jammed (those are compared otherwise)."""
    band = np.zeros(reference.free_angle.shape)
    for f, sense in enumerate((1, -1)):
        on = reference.flank == sense
        deciding = np.argmin(np.where(on, np.abs(reference.clearance), np.inf), axis=-1)
        arm = np.abs(np.take_along_axis(reference.arm, deciding[..., None], axis=-1)[..., 0])
        ok = np.isfinite(reference.free_angle[..., f]) & on.any(axis=-1)
        band[..., f] = np.where(ok, 2.0 * TAKE_UP_TOL / np.where(ok, arm, 1.0), 0.0)
    return band


def _assert_same(kernel, reference, loose: float = 1e-4):
    """The agreement of the module docstring; returns the per-pin mask of the strict comparison.

    Strict on the pins of every flank that settled in a converged sample and of every jammed flank (its
    clearances are those at the jam limit): 1e-9 mm, 1e-9 relative, widened on a settled flank by the band in which
    both take-ups may stop (:func:`_take_up_band`).  The others are the flanks of a sample stopped at the iteration
    cap: there the flags are compared exactly, the clearances and finite free angles within ``loose`` [mm] (at r'_c
    for angles; measured: 1.6e-5 mm on the designs without relief, where 0.8 % of the samples have a flank that
    interferes and stops at the cap: an unfinished iterate, which amplifies the 1e-12 mm the gaps differ by), the
    closing angles (a secant iteration started from that state, hundreds of rad where it runs away) not at all.
    Downstream such a design carries converged = False.
    """
    assert np.array_equal(kernel.flank, reference.flank)
    assert np.array_equal(kernel.converged, reference.converged)
    assert np.array_equal(kernel.interference, reference.interference)
    theta_k, theta_r = kernel.free_angle, reference.free_angle
    assert np.array_equal(np.isneginf(theta_k), np.isneginf(theta_r))
    settled = np.isfinite(theta_r) & reference.converged[..., None]
    band = _take_up_band(reference)
    assert np.all(np.abs(theta_k[settled] - theta_r[settled]) <= REL * np.abs(theta_r[settled]) + ANGLE
                  + band[settled])
    other = np.isfinite(theta_r) & ~settled
    assert np.all(np.abs(theta_k[other] - theta_r[other]) <= loose / 85.8)
    flank = reference.flank
    decided = settled | np.isneginf(theta_r)  # a jammed flank's clearances are those at the jam limit, in both
    strict = np.where(flank > 0, decided[..., :1], np.where(flank < 0, decided[..., 1:], False))
    gap_k, gap_r = kernel.gap, reference.gap  # before take-up: no iteration involved
    assert np.array_equal(np.isnan(gap_k), np.isnan(gap_r)) and np.array_equal(np.isnan(gap_r), flank == 0)
    assert np.nanmax(np.abs(gap_k - gap_r)) < LENGTH
    for name in ("clearance", "closing_angle"):
        a, b = getattr(kernel, name)[strict], getattr(reference, name)[strict]
        assert np.array_equal(np.isnan(a), np.isnan(b)), name
        ok = ~np.isnan(b)
        if name == "clearance":  # a pin of arm l_i moves by l_i times the take-up's band in the free angle
            per_pin = np.where(flank > 0, band[..., :1], np.where(flank < 0, band[..., 1:], 0.0))
            tol = LENGTH + (np.abs(reference.arm) * per_pin)[strict][ok]
        else:
            tol = REL * np.abs(b[ok]) + ANGLE
        assert np.all(np.abs(a[ok] - b[ok]) <= tol), name
    rest = (flank != 0) & ~strict
    a, b = kernel.clearance[rest], reference.clearance[rest]
    assert np.array_equal(np.isnan(a), np.isnan(b))
    assert np.nanmax(np.abs(a - b), initial=0.0) < loose
    return strict


@pytest.mark.parametrize("fit", ["lsq", "endpoints", "continuous", None])
def test_kernel_equals_the_numpy_reference_on_random_designs(fit):
    rng = np.random.default_rng([8, {"lsq": 1, "endpoints": 2, "continuous": 3, None: 4}[fit]])
    gear, mod, phase, kwargs = _random_case(rng, DESIGNS, fit)
    with warnings.catch_warnings():  # a few jammed designs do not converge (both engines; asserted below)
        warnings.simplefilter("ignore", ConvergenceWarning)
        kernel = clearance(gear, mod, phase, **kwargs)
        reference = clearance(gear, mod, phase, engine="numpy", **kwargs)
    strict = _assert_same(kernel, reference)
    # not vacuous: fitting and interfering designs, jammed flanks, pins with and without a closing angle
    assert np.mean(reference.converged) > 0.98 and np.mean(strict[reference.flank != 0]) > 0.5
    assert np.isneginf(reference.free_angle).any(axis=-1).mean() > 0.1
    assert 0.05 < np.mean(reference.interference) < 0.9
    on = reference.flank != 0
    assert 0.5 < np.mean(np.isfinite(reference.closing_angle[on])) < 1.0


def test_kernel_equals_the_numpy_reference_with_per_tooth_profiles():
    """Every tooth closed on its own: per-tooth size errors (exact_arguments' tooth_equidistant) and per-tooth flank
    rotations on top of the random designs, with pitch errors; the same comparison and tolerances."""
    rng = np.random.default_rng(87)
    gear, mod, phase, kwargs = _random_case(rng, 1500, "lsq", per_tooth_size=True)
    assert np.shape(kwargs["tooth_equidistant"]) == (1500, 39)
    kwargs["tooth_flank_rotation"] = rng.uniform(0.0, 4e-5, (1500, 39))  # a rotation stays >= 0 (Modification)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        kernel = clearance(gear, mod, phase, **kwargs)
        reference = clearance(gear, mod, phase, engine="numpy", **kwargs)
    _assert_same(kernel, reference)
    assert np.mean(reference.converged) > 0.98 and 0.05 < np.mean(reference.interference) < 0.9


def test_monte_carlo_call_without_closing_angles():
    """refine_closing=False (the Monte Carlo path): only the pins that set the free angle have one, in both."""
    rng = np.random.default_rng(86)
    gear, mod, phase, kwargs = _random_case(rng, 3000, "lsq")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        kernel = clearance(gear, mod, phase, refine_closing=False, **kwargs)
        reference = clearance(gear, mod, phase, refine_closing=False, engine="numpy", **kwargs)
    _assert_same(kernel, reference)
    assert 0.0 < np.mean(np.isfinite(reference.closing_angle[reference.flank != 0])) < 0.5


@pytest.mark.parametrize("max_iter", [1, 2, 3])
def test_an_iteration_cap_flags_exactly_the_unsettled_samples(max_iter):
    """An iteration cap that stops part of the batch: a warning; where the kernel says converged, the uncapped
    reference's results; where it does not, a flank really is unsettled (its smallest clearance at the last
    rotation is not within the tolerance).  The kernel's take-up is Newton on exact closing rates where the flank
    does not interfere, the reference's is secant, so under a cap the two stop at different iterates."""
    rng = np.random.default_rng([87, max_iter])
    gear, mod, phase, kwargs = _random_case(rng, 1000, "continuous")
    with pytest.warns(ConvergenceWarning, match="exact take-up did not converge"):
        capped = clearance(gear, mod, phase, max_iter=max_iter, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        reference = clearance(gear, mod, phase, engine="numpy", **kwargs)
    both = capped.converged & reference.converged
    if both.any():  # none at a cap of 1: a first-order step does not reach 1e-11 mm
        _assert_same(take(capped, both), take(reference, both))
    for s in np.flatnonzero(~capped.converged):
        worst = [np.nanmin(capped.clearance[s][capped.flank[s] == sense]) for sense in (1, -1)]
        unsettled = [abs(w) >= 1e-11 and np.isfinite(t) for w, t in zip(worst, capped.free_angle[s])]
        assert any(unsettled), (s, worst)
    assert not capped.converged.all() and (capped.converged.any() or max_iter == 1)


def test_take_up_with_a_tip_pin_that_hardly_closes(seed):
    """FINDING (fixed; review of 2026-12-25): a tip relief of zero (or a fraction of a micrometre) with a rotation.
    A tip pin whose gap hardly changes with the rotation was a candidate of the take-up's Newton while the pins that
    close first were left out; the candidate passes then ran the rotation away to tens of radians and the sample
    stopped at the cap, converged = False, where the reference converges (kernel 94 % of 200 phases at a rotation
    of 2.5e-4 rad, reference 100 %).  The sweep of that case and 400 random designs of its family: flags equal to
    the reference's and the module's agreement, interference (the tip pins of mu2 = 0) included."""
    gear = seed.gear
    relief = lambda tip: Relief(working_segment=(0.5, 2.0), root_clearance=0.03125, tip_clearance=tip, exponent=3.0,
                                fit="lsq")
    rng = np.random.default_rng(5)
    n = 400
    tip = np.where(rng.random(n) < 0.5, 0.0, rng.uniform(0.0, 2e-4, n))
    cases = [(Modification(rotation=2.5e-4, relief=relief(0.0)), np.linspace(0.0, 2 * np.pi / 40, 200)),
             (Modification(rotation=rng.uniform(0.0, 3e-4, n), equidistant=rng.uniform(-2e-5, 5e-5, n),
                           relief=relief(tip)), rng.uniform(0.0, 2 * np.pi / 40, n))]
    for mod, phase in cases:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            kernel = clearance(gear, mod, phase)
            reference = clearance(gear, mod, phase, engine="numpy")
        assert reference.converged.all()
        _assert_same(kernel, reference)


def test_shapes_of_scalar_and_shared_design_calls(seed):
    """An unbatched call, one design at batched phases (the kernel's design rows), per-pin errors of one design."""
    phases = np.linspace(0.0, 2 * np.pi / 40, 7)
    rng = np.random.default_rng(88)
    cases = [dict(phase=0.1), dict(phase=phases),
             dict(phase=0.2, pin_dx=rng.normal(0, 2e-3, 40), pin_radius_delta=rng.normal(0, 1e-3, (5, 40)))]
    for kw in cases:
        phase = kw.pop("phase")
        kernel = clearance(seed.gear, seed.topological, phase, **kw)
        reference = clearance(seed.gear, seed.topological, phase, engine="numpy", **kw)
        assert kernel.gap.shape == reference.gap.shape and kernel.free_angle.shape == reference.free_angle.shape
        _assert_same(kernel, reference)


# the designs of tests/model/test_exact.py against the brute-force oracle, now through the kernel
def _mixed():
    rel = Relief(working_segment=(0.4, 2.3), root_clearance=0.03, tip_clearance=0.05, exponent=6.0, fit="continuous")
    return Modification(rotation=1e-3, equidistant=0.004, shift=-0.003, relief=rel)


ORACLE_DESIGNS = {
    "topological": lambda s: (s.gear, s.topological, 0.0),
    "classical-band": lambda s: (s.gear, s.classical, 0.1319),  # the phase band of defect F1
    "e1-unmodified": lambda s: (s.gear_e1, Modification(), 0.0),
    "mixed-phase": lambda s: (s.gear, _mixed(), 0.037),
}


@pytest.mark.parametrize("name", sorted(ORACLE_DESIGNS))
def test_kernel_matches_the_geometric_oracle(name, seed, oracle_for):
    """gap_i(0) and Delta_i = gap_i(theta) of every other flank pin against the brute-force oracle (SPEC
    section 2, exact definition), which calls no model function; 1e-9 mm as in test_exact.py."""
    gear, mod, psi = ORACLE_DESIGNS[name](seed)
    c = clearance(gear, mod, psi)
    oracle = oracle_for(gear, mod)
    checked = 0
    for i in range(0, 40, 2):
        f = c.flank[i]
        if f == 0:
            continue
        theta = c.free_angle[0 if f > 0 else 1]
        assert abs(c.gap[i] - oracle.gap(i, 0.0, psi)) < LENGTH, (name, i, "g0")
        assert abs(c.clearance[i] - oracle.gap(i, theta, psi)) < LENGTH, (name, i, "Delta")
        checked += 1
    assert checked >= 18


def test_kernel_error_hooks_and_closing_angles_match_the_oracle(seed, oracle_for):
    """Moved pins, radii and disc centre at a non-zero phase against the oracle fed the same geometry; and the
    closing angle of relief pins (the root of gap_i(beta) = 0) against Brent on the oracle (1e-9 relative)."""
    rng = np.random.default_rng(11)
    dx, dy, dr = (rng.uniform(-3e-3, 3e-3, 40) for _ in range(3))
    mod, psi = Modification(equidistant=0.02, shift=-0.01), 0.07
    c = clearance(seed.gear, mod, psi, pin_dx=dx, pin_dy=dy, pin_radius_delta=dr, disc_dx=2e-3, disc_dy=-1e-3)
    oracle = oracle_for(seed.gear, mod)
    for i in range(1, 40, 5):
        theta = c.free_angle[0 if c.flank[i] > 0 else 1]
        kw = dict(dx=dx[i], dy=dy[i], radius_delta=dr[i], disc_dx=2e-3, disc_dy=-1e-3)
        assert abs(c.gap[i] - oracle.gap(i, 0.0, psi, **kw)) < LENGTH, i
        assert abs(c.clearance[i] - oracle.gap(i, theta, psi, **kw)) < LENGTH, i
    top = clearance(seed.gear, seed.topological)
    oracle = oracle_for(seed.gear, seed.topological)
    for i in (1, 3, 17, 19):
        assert top.closing_angle[i] == pytest.approx(oracle.closing_angle(i), rel=1e-9), i


def test_same_bits_on_one_or_two_threads_and_off_the_main_thread():
    """The samples are independent: 1 or 2 numba threads, the serial loop and a call from another thread (which
    takes the serial loop) give the same bits."""
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba has one thread on this machine")
    rng = np.random.default_rng(89)
    gear, mod, phase, kwargs = _random_case(rng, 1500, "lsq")
    run = lambda **kw: compiled(gear, mod, phase, **kwargs, **kw)
    before = numba.get_num_threads()
    warnings.simplefilter("ignore", ConvergenceWarning)  # 5 jammed samples of 1500 (pytest restores the filters)
    try:
        runs = []
        for threads in (1, 2):
            numba.set_num_threads(threads)
            runs.append(run(parallel=True))
    finally:
        numba.set_num_threads(before)
    runs.append(run(parallel=False))
    worker = threading.Thread(target=lambda: runs.append(run()))
    worker.start()
    worker.join()
    assert len(runs) == 4
    fields = ("gap", "clearance", "closing_angle", "free_angle", "converged")
    for other in runs[1:]:
        for name in fields:
            assert np.array_equal(getattr(runs[0], name), getattr(other, name), equal_nan=name != "converged"), name


def test_compiled_refuses_what_the_reference_refuses():
    """A rotation past pi/z_c (possible only with many teeth) and an unknown engine."""
    gear = Gear(pins=200, teeth=199, pin_circle_radius=114.5, pin_radius=0.8, eccentricity=0.4, face_width=10.0)
    too_far = Modification(rotation=np.array([2e-4, 0.0199]))
    for engine in ("compiled", "numpy"):
        with pytest.raises(GeometryError, match=r"first values \[0\.0199\]\) rad turns a flank past"):
            clearance(gear, too_far, engine=engine)
    with pytest.raises(ModelInputError, match="engine = 'fortran' is not known"):
        clearance(gear, Modification(), engine="fortran")
    assert math.isfinite(clearance(gear, Modification(rotation=2e-4)).free_angle[0])
