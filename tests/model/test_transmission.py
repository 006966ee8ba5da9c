"""Tests of model/transmission.py: the transmission error over the period the errors need (issue 12, item 1).

Oracles share no code with the module: the first-order free angle of SPEC section 5 written out here (force arm,
gap change per error, the relief from the conftest oracle's own fit), the load reference of the conftest (its own
Brent solve of the torque balance with the SPEC section 3 approach), an exact rigid-rotation argument, and
synthetic sinusoids for the FFT.  About 6 s in all (loaded machine).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from topomod.model.deviations import Deviations
from topomod.model.errors import ModelInputError
from topomod.model.params import Modification
from topomod.model.transmission import (clearance_with_errors, fundamental_order, main_orders, order_amplitudes,
                                        period_phases, transmission_error)

ARCSEC = 180 * 3600 / math.pi  # arcsec per rad, exact definition
ARCMIN = 180 * 60 / math.pi
K1 = 2.2 * 40 / 114.5
RC = 2.2 * 39  # r'_c [mm]
LIGHT = 0.01 * 418.18e3 * 0.55  # 1 % of the rated output torque on one disc [N*mm]


def te(seed, mod=None, deviations=None, model="exact", torques=(LIGHT, 230e3), **kw):
    return transmission_error(seed.gear, seed.material, seed.topological if mod is None else mod, torques=torques,
                              deviations=deviations, clearance_model=model, **kw)


def first_order_pins(oracle, rotation, psi, e=lambda i, phi, arm: 0.0):
    """SPEC sections 2 and 5 to first order, written out: per phase and sense s, the levers |l_i| and gaps
    g_i = Delta-delta*|l_i| + relief(phi_i^R) + e_i of the pins of flank s (NaN elsewhere), with
    l_i = r'_c sin(phi_i)/sqrt(S_i) signed and ``e(i, phi, l)`` the gap change of pin i of SPEC section 5.
    Returns (lever, gap), each ``(len(psi), 2, 40)`` [mm]."""
    phi1, phi2 = oracle.segment
    lever = np.zeros((len(psi), 2, 40))
    gap = np.full((len(psi), 2, 40), np.nan)
    for n, p in enumerate(psi):
        for i in range(40):
            phi = (2 * math.pi * i / 40 + p) % (2 * math.pi)
            if 1e-12 < phi < math.pi - 1e-12:
                side, right = 0, phi
            elif math.pi + 1e-12 < phi < 2 * math.pi - 1e-12:
                side, right = 1, 2 * math.pi - phi
            else:
                continue
            arm = RC * math.sin(phi) / math.sqrt(1 + K1**2 - 2 * K1 * math.cos(phi))
            branch = "root" if right < phi1 - 1e-12 else "tip" if right > phi2 + 1e-12 else "work"
            lever[n, side, i] = abs(arm)
            gap[n, side, i] = rotation * abs(arm) + float(oracle.relief(right, branch)) + e(i, phi, arm)
    return lever, gap


def first_order_free_angle(oracle, rotation, psi, e=lambda i, phi, arm: 0.0):
    """theta_s(psi) = min over the pins of flank s of g_i/|l_i| (:func:`first_order_pins`), ``(len(psi), 2)``
    [theta+, theta-] [rad]."""
    lever, gap = first_order_pins(oracle, rotation, psi, e)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.nanmin(np.where(lever > 0, gap / lever, np.nan), axis=-1)


def centred(x, axis=-1):
    return x - np.mean(x, axis=axis, keepdims=True)


# -- the nominal design ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("model", ["exact", "consistent"])
def test_nominal_take_up_gives_no_transmission_error(seed, model):
    """Issue 12: zero for the nominal design, below 1e-9 arcmin: the free angle of the conjugate topological design
    is Delta-delta at every phase (SPEC V3), so its take-up part of the transmission error is zero, both senses."""
    result = te(seed, model=model)
    assert result.period == "mesh period" and result.phase.size == 16
    assert np.max(np.ptp(result.takeup, axis=-1)) * ARCMIN < 1e-9
    assert np.allclose(result.takeup, seed.rotation, rtol=0, atol=1e-13)


def test_unmodified_profile_loaded_error_is_the_wind_up_of_the_load_reference(seed, spec_load):
    """The loaded transmission error of the unmodified profile (zero clearance at every pin, so no take-up) is the
    phase variation of the wind-up delta_max/r'_c alone: compared with the conftest's SPEC section 3 approach (the
    SPEC section 3 approach at rho(phi0), F_max = T_c r'_c / sum l_i^2 of V1) at each of the 16 phases.  The wind-up is solved to 1e-12 relative of the
    torque; 1e-12 rad is 7e-8 of it.  (It is not zero: summing sin^2/S over the pins of half the circle varies with
    the phase by ~1e-3 relative, 0.0045 arcsec here.)"""
    result = te(seed, mod=Modification(), model="consistent", torques=(230e3,))
    windup = []
    for p in result.phase:
        phi = 2 * np.pi * np.arange(40) / 40 + p
        right = (np.mod(phi, 2 * np.pi) > 1e-12) & (np.mod(phi, 2 * np.pi) < np.pi - 1e-12)
        lever = np.where(right, RC * np.sin(phi) / np.sqrt(1 + K1**2 - 2 * K1 * np.cos(phi)), 0.0)
        force = 230e3 * RC / np.sum(lever**2)  # every right-flank pin at zero clearance: F_max (SPEC V1)
        windup.append(spec_load.approach_spec(force, spec_load.rho_spec(math.acos(K1))) / RC)
    expected = centred(np.array(windup))
    np.testing.assert_allclose(result.error[0, 0], expected, rtol=0, atol=1e-12)
    assert 1e-3 < result.peak_to_peak[0, 0] * ARCSEC < 1e-2  # the ripple the docstring states, not zero


# -- a single displaced pin (SPEC section 5) ----------------------------------------------------------------------
PIN_ERRORS = {
    # pin 5 moved inward by 3 um: e = dR (1 - K1 cos phi)/sqrt(S)
    "radial": (dict(pin_radial=-3e-3), 5,
               lambda phi, arm, d: d * (1 - K1 * math.cos(phi)) / math.sqrt(1 + K1**2 - 2 * K1 * math.cos(phi))),
    # pin 11 turned counterclockwise by 5 arcsec: e = d theta (z_p/z_c) l (signed arm)
    "angular": (dict(pin_angular=-5 / ARCSEC), 11, lambda phi, arm, d: d * 40 / 39 * arm),
}


def _one_pin(kind):
    fields, pin, gap_change = PIN_ERRORS[kind]
    (name, value), = fields.items()
    column = np.zeros((1, 40))
    column[0, pin] = value
    return Deviations(**{name: column}), pin, lambda i, phi, arm: gap_change(phi, arm, value) if i == pin else 0.0


@pytest.mark.parametrize("kind", PIN_ERRORS)
def test_single_displaced_pin_gives_the_first_order_transmission_error(seed, oracle_for, spec_load, kind):
    """One pin out of place, `consistent` model, a whole crank turn, both senses.  The take-up of each sense at each
    phase is the SPEC section 5 first-order free angle written out independently (the pin closes early wherever its
    gap change beats the relief), to round-off (1e-9 arcsec).  The kinematic transmission error, at 1 % of the rated
    torque, is that take-up plus the wind-up delta_max/r'_c of the conftest's own torque balance on the oracle's
    clearances after take-up, signed by the sense, minus the mean (1e-6 arcsec: both solves to ~1e-12 relative).
    At this light load the proud pin alone carries it at a short arm, so the wind-up is not negligible (up to 5")."""
    deviations, pin, change = _one_pin(kind)
    result = te(seed, deviations=deviations, model="consistent")
    assert result.period == "crank turn" and result.phase.size == 16 * 40
    oracle_design = oracle_for(seed.gear, seed.topological)
    oracle = first_order_free_angle(oracle_design, seed.rotation, result.phase, change)
    np.testing.assert_allclose(centred(result.takeup[0].T, 0) * ARCSEC, centred(oracle, 0) * ARCSEC, rtol=0,
                               atol=1e-9)
    # radial: both senses dip by up to 15"; angular (counterclockwise pin): the right flank by i_H*5" = 5.13" only
    assert np.max(np.ptp(oracle, axis=0)) * ARCSEC > 5.0
    lever, gap = first_order_pins(oracle_design, seed.rotation, result.phase, change)
    windup = np.array([[spec_load.reference_load(lever[n, s], np.where(lever[n, s] > 0, gap[n, s] - oracle[n, s]
                                                                       * lever[n, s], np.nan), LIGHT)[1] / RC
                        for s in range(2)] for n in range(result.phase.size)])
    expected = centred((oracle + windup) * np.array([1.0, -1.0]), 0)
    np.testing.assert_allclose(result.error[0, 0].T * ARCSEC, expected * ARCSEC, rtol=0, atol=1e-6)


@pytest.mark.parametrize("kind", PIN_ERRORS)
def test_single_displaced_pin_exact_geometry_agrees_on_the_working_segment(seed, oracle_for, kind):
    """The exact path against the first-order free angle at the phases where the displaced pin meshes on its working
    segment [30, 135] deg (or not at all, on the other flank): within 0.05 arcsec (measured 0.021" radial,
    0.0002" angular: the second-order terms of the 3 um move on the convex flank).  Where the pin is in a relief
    zone the closed forms are not accurate (SPEC section 2: the nearest point is on the relief step near 30 deg, and
    the relief curve is first order only): there the exact take-up is up to 2.4-2.5 arcsec lower, which this test
    does not hide but does not bound either (docs/validation.md)."""
    deviations, pin, change = _one_pin(kind)
    result = te(seed, deviations=deviations, model="exact", torques=(LIGHT,))
    oracle = first_order_free_angle(oracle_for(seed.gear, seed.topological), seed.rotation, result.phase, change)
    phi = np.mod(2 * np.pi * pin / 40 + result.phase, 2 * np.pi)
    for s, (on, right) in enumerate((((phi > 0) & (phi < np.pi), phi), (phi > np.pi, 2 * np.pi - phi))):
        mask = ~on | ((right >= np.pi / 6) & (right <= 3 * np.pi / 4))
        assert 0.4 < mask.mean() < 1
        np.testing.assert_allclose(result.takeup[0, s][mask] * ARCSEC, oracle[mask, s] * ARCSEC, rtol=0, atol=0.05)


def test_common_pin_angular_error_is_a_constant_shift(seed):
    """All pins turned by the same angle is a rigid turn of the pin ring: exactly the nominal free angle plus
    i_H*delta-theta at every phase (the disc must follow the pins), removed by the mean; the transmission error is the
    nominal one moved by delta-theta of crank phase (exact geometry)."""
    shift = 4 / ARCSEC
    nominal, turned = te(seed), te(seed, deviations=Deviations(pin_angular=np.full((1, 40), shift)))
    assert turned.period == "mesh period"  # a common error keeps the pins alike
    # 3e-10 rad: the exact path moves a turned pin along its tangent (deviations.exact_arguments), which puts it
    # r_p*dtheta^2/2 = 2.2e-8 mm outward of the turned position, ~1.5e-10 rad of take-up; the same at every phase
    np.testing.assert_allclose(turned.takeup[0] - nominal.takeup,
                               np.broadcast_to([[40 / 39 * shift], [-40 / 39 * shift]], (2, 16)), rtol=0, atol=3e-10)
    # the wind-up pattern moves with the pins by delta-theta of crank phase: bounded by twice the steepest slope of
    # the nominal series times delta-theta (~1e-9 rad), plus the tangent-line offset
    slope = np.max(np.abs(np.diff(nominal.error, axis=-1))) / np.diff(nominal.phase)[0]
    np.testing.assert_allclose(turned.error[0], nominal.error, rtol=0, atol=2 * slope * shift + 3e-10)
    assert 2 * slope * shift < 5e-9


@pytest.mark.parametrize("radius, swing_arcsec", [(-1e-3, (0.005, 0.01)), (1e-3, (0.5, 1.0))])
def test_common_pin_radius_error_keeps_the_mesh_period_and_follows_first_order(seed, oracle_for, radius,
                                                                               swing_arcsec):
    """A common pin-radius error keeps every pin alike: the series repeats every mesh period and has no component at
    the orders 1, z_c, z_p.  It is not a constant shift, though (issue 12 expected "none"): larger pins close first
    at the working pin of the smallest arm (near the end of the working segment), smaller pins at the largest arm,
    and which pin that is changes with the phase.  The take-up follows the first-order oracle (consistent model,
    round-off) and its swing is stated: 0.005-0.01" for -1 um, 0.5-1" for +1 um."""
    result = te(seed, deviations=Deviations(pin_radius=radius), model="consistent")
    assert result.period == "mesh period" and result.phase.size == 16
    oracle = first_order_free_angle(oracle_for(seed.gear, seed.topological), seed.rotation, result.phase,
                                    lambda i, phi, arm: -radius)
    np.testing.assert_allclose(result.takeup.T, oracle, rtol=0, atol=1e-14)
    assert swing_arcsec[0] < np.ptp(oracle[:, 0]) * ARCSEC < swing_arcsec[1]
    amplitudes = result.amplitudes(main_orders(seed.gear))
    assert np.all(amplitudes[..., :3] == 0.0) and np.all(amplitudes[..., 3] > 0)


# -- period rule ------------------------------------------------------------------------------------------------
def _varying(count, value=1e-3):
    x = np.zeros((1, count))
    x[0, 1] = value
    return x


@pytest.mark.parametrize("deviations, order", [
    (None, 40 * 39),
    (Deviations(pin_radius=np.full((1, 40), 1e-3), eccentricity=2e-3, disc_shift=1e-3, profile_size=2e-3), 40 * 39),
    (Deviations(pin_radial=_varying(40)), 39),
    (Deviations(housing_offset_x=1e-3), 39),
    (Deviations(tooth_pitch=_varying(39, 1e-5)), 40),
    (Deviations(tooth_pitch=np.full((1, 39), 1e-5)), 40 * 39),
    (Deviations(profile_size=_varying(39, 1e-3)), 40),
    (Deviations(profile_size=np.full((1, 39), 1e-3)), 40 * 39),
    (Deviations(pin_angular=_varying(40, 1e-5), tooth_pitch=_varying(39, 1e-5)), 1),
])
def test_period_rule(seed, deviations, order):
    """D = gcd(z_p z_c, z_c if the pins differ or the housing is offset, z_p if the teeth differ)."""
    assert fundamental_order(seed.gear, deviations) == order
    assert period_phases(seed.gear, order, 4).size == 4 * 40 * 39 // order


@pytest.mark.parametrize("deviations, period, not_period", [
    # tooth errors alone: back after 2 pi z_c/z_p (351 deg), not after a crank turn
    (Deviations(tooth_pitch=np.array([np.linspace(-2e-5, 2e-5, 39) ** 3 * 1e9])), 2 * np.pi * 39 / 40, 2 * np.pi),
    # pin errors: back after a crank turn, not after a mesh period
    (Deviations(pin_radial=np.array([np.sin(np.arange(40) * 0.7) * 2e-3])), 2 * np.pi, 2 * np.pi / 40),
])
def test_the_stated_period_is_a_period_of_the_clearance_and_a_shorter_one_is_not(seed, deviations, period,
                                                                                  not_period):
    """The period claim against the model itself at 7 arbitrary phases: the free angles at psi + P equal those at
    psi to round-off, and at psi + (the next shorter candidate) they do not."""
    psi = np.array([0.013, 0.4, 1.1, 2.0, 3.3, 4.4, 5.9])
    at = lambda p: clearance_with_errors(seed.gear, seed.topological, p,
                                         Deviations(**{k: np.repeat(getattr(deviations, k), 7, axis=0)
                                                       if np.ndim(getattr(deviations, k)) == 2
                                                       else getattr(deviations, k)
                                                       for k in ("pin_radial", "tooth_pitch")}),
                                         "consistent").free_angle
    base = at(psi)
    np.testing.assert_allclose(at(psi + period), base, rtol=0, atol=1e-15)
    assert np.max(np.abs(at(psi + not_period) - base)) > 1e-7


# -- FFT and peak-to-peak ---------------------------------------------------------------------------------------
def test_fft_recovers_the_amplitude_of_a_synthetic_sinusoid():
    """A*cos(2 pi m x + c) over one output turn x in [0, 1) (D = 1) gives A at order m, and over one crank turn
    (D = z_c = 39, sampled over 1/39 of the output turn) at order m = 39 k; other orders 0, beyond Nyquist NaN."""
    n = 1000
    x = np.arange(n) / n
    series = 2.5 * np.cos(2 * np.pi * 40 * x + 0.3) + 0.7 * np.sin(2 * np.pi * 1 * x) + 0.1 * np.cos(2 * np.pi * 39 * x)
    np.testing.assert_allclose(order_amplitudes(series, 1, (1, 39, 40, 41, 499)), [0.7, 0.1, 2.5, 0.0, 0.0],
                               atol=1e-12)
    assert np.isnan(order_amplitudes(series, 1, (500,))[0])
    crank = 1.5 * np.cos(2 * np.pi * 2 * x - 1.0)  # two cycles per crank turn = order 78 per output turn
    np.testing.assert_allclose(order_amplitudes(np.stack([crank, 2 * crank]), 39, (1, 39, 40, 78)),
                               [[0, 0, 0, 1.5], [0, 0, 0, 3.0]], atol=1e-12)


def test_peak_to_peak_is_max_minus_min_of_the_output_angle(seed):
    """peak_to_peak is max - min of the series of each torque and sense, which the mean does not change: the sorted
    extremes of s*(theta_s + beta_el,s) recomputed from the components."""
    dev = Deviations(pin_radial=np.array([np.sin(np.arange(40) * 0.7) * 2e-3, np.cos(np.arange(40)) * 1e-3]))
    result = te(seed, deviations=dev, model="consistent")
    for sample in range(2):
        for t in range(2):
            for s, sign in enumerate((1, -1)):
                angle = np.sort(sign * (result.takeup[sample, s] + result.windup[sample, t, s]))
                assert result.peak_to_peak[sample, t, s] == pytest.approx(angle[-1] - angle[0], rel=1e-12, abs=1e-18)
    assert np.all(result.peak_to_peak > 0)


def test_batch_equals_single(seed):
    """Two designs in one call give what each gives alone."""
    rows = np.array([np.sin(np.arange(40) * 0.7) * 2e-3, np.cos(np.arange(40)) * 1e-3])
    both = te(seed, deviations=Deviations(pin_radial=rows), model="consistent")
    for k in range(2):
        one = te(seed, deviations=Deviations(pin_radial=rows[k:k + 1]), model="consistent")
        np.testing.assert_array_equal(both.error[k], one.error[0])


@pytest.mark.parametrize("kwargs, fragment", [
    (dict(per_mesh=1), "per_mesh = 1"),
    (dict(torques=(0.0,)), "torques"),
    (dict(torques=(-5.0, 1.0)), "torques"),
    (dict(model="paper", deviations=Deviations(pin_radius=1e-3)), "paper"),
])
def test_bad_input_names_the_parameter(seed, kwargs, fragment):
    with pytest.raises(ModelInputError, match=fragment):
        te(seed, **kwargs)
    with pytest.raises(ModelInputError, match="order 0"):
        order_amplitudes(np.zeros(8), 1, (0,))


def test_a_wind_up_that_does_not_converge_clears_converged(seed, monkeypatch):
    """The transmission error's wind-ups are load solves: one that reports no convergence makes the result's
    converged False (it once kept the clearance's flag only).  Made to fail on the second sample of two by wrapping
    the wind-up the module calls."""
    import topomod.model.transmission as tm

    dev = Deviations(pin_radial=np.array([np.sin(np.arange(40) * 0.7) * 2e-3, np.cos(np.arange(40)) * 1e-3]))
    assert bool(np.all(te(seed, deviations=dev, model="consistent").converged))
    real = tm.flank_windup

    def failing(gear, *args, **kwargs):
        windup, ok = real(gear, *args, **kwargs)
        # the rows are (sample, phase) pairs, sample-major: the second half of the rows is the second sample
        ok = np.array(ok, copy=True)
        ok[ok.shape[0] // 2:] = False
        return windup, ok

    monkeypatch.setattr(tm, "flank_windup", failing)
    converged = np.asarray(te(seed, deviations=dev, model="consistent").converged)
    assert converged.reshape(2, -1)[0].all() and not converged.reshape(2, -1)[1].any()
