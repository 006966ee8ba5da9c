"""The compiled load solve against the numpy reference of topomod.model.load (issue 8, item 2).

The kernel repeats the numpy solver's steps per sample, so the two must agree to rounding: F_max,
delta_max and the largest stress within 1e-9 relative, every pin force within 1e-9 of the larger of
F_max and the largest pin force of its sample (a force near zero has no useful relative error; a pin
pressed in by a negative clearance can carry more than F_max), and the contact set, the teeth in contact and
the convergence flags exactly, on > 10^4 random designs: perturbed gears, rotation, shift, equidistant
(interference included), relief of every fit, manufacturing errors, crank phases, torques from 1e-6 to
1e6 N*mm (one pin in contact at the small end), both senses, every Hertz constant and approach form,
iteration caps that stop part of the batch.  Agreement with the independent solution of SPEC section 3
(Brent on the scalar torque balance) is tests/model/test_load.py, which runs both engines.
"""

from __future__ import annotations

import dataclasses
import threading
import warnings

import numba
import numpy as np
import pytest

from topomod.model.clearance import clearance
from topomod.model.deviations import Deviations, first_order_gap
from topomod.model.errors import ConvergenceWarning, ModelInputError
from topomod.model.evaluate import flank_load, flank_solves, flank_stiffness, flank_windup, stage_outputs
from topomod.model.load import (APPROACHES, HERTZ_CONSTANTS, LoadResult, elastic_approach, load_and_approaches,
                                load_distribution, pin_curvature)
from topomod.model.load_kernel import solve, solve_torques
from topomod.model.params import Gear, Material, Modification, Relief

REL = 1e-9
MATERIAL = Material(youngs_modulus=2.06e5, poisson_ratio=0.3)
DESIGNS = 3000  # per (hertz, approach) pair: 4 x 3000 = 12 000, both senses each


def _random_stage(rng, size):
    """Perturbed seed gears with random modifications and errors at random phases: the flank clearances."""
    gear = Gear(pins=40, teeth=39, pin_circle_radius=rng.uniform(114.4, 114.6, size),
                pin_radius=rng.uniform(4.98, 5.02, size), eccentricity=rng.uniform(2.19, 2.21, size), face_width=10.0)
    phi1 = np.radians(rng.uniform(15.0, 45.0, size))
    fits = ["lsq", "endpoints", "continuous"]
    relief = Relief(working_segment=(phi1, phi1 + np.radians(rng.uniform(60.0, 120.0, size))),
                    root_clearance=rng.uniform(0.0, 0.06, size), tip_clearance=rng.uniform(0.0, 0.06, size),
                    exponent=rng.uniform(2.0, 15.0, size), fit=fits[rng.integers(3)])
    # equidistant down to -10 um: the dead band goes negative (interference) on part of the batch
    mod = Modification(rotation=rng.uniform(0.0, 5e-4, size), shift=rng.uniform(-0.01, 0.01, size),
                       equidistant=rng.uniform(-0.01, 0.02, size), relief=relief)
    dev = Deviations(pin_radius=rng.normal(0.0, 2e-3, (size, 40)), pin_radial=rng.normal(0.0, 3e-3, (size, 40)),
                     pin_angular=rng.normal(0.0, 2e-5, (size, 40)), housing_offset_x=rng.normal(0.0, 3e-3, size),
                     eccentricity=rng.normal(0.0, 2e-3, size), profile_size=rng.normal(0.0, 3e-3, size))
    phase = rng.uniform(0.0, 2.0 * np.pi / 40, size)
    clr = clearance(gear, mod, phase, model="consistent", extra_gap=first_order_gap(gear, dev, phase))
    return gear, mod, dev, phase, clr


def _assert_same(kernel, reference, torque):
    """The agreement of the module docstring, and the counts that make it not vacuous."""
    assert np.array_equal(kernel.converged, reference.converged)
    assert np.array_equal(kernel.contact, reference.contact)
    assert np.array_equal(kernel.teeth_in_contact, reference.teeth_in_contact)
    f_max = reference.reference_force
    np.testing.assert_allclose(kernel.reference_force, f_max, rtol=REL, atol=0)
    np.testing.assert_allclose(kernel.max_deformation, reference.max_deformation, rtol=REL, atol=0)
    scale = np.maximum(f_max, reference.max_pin_force)[:, None]  # pressed-in pins can carry more than F_max
    assert np.all(np.abs(kernel.forces - reference.forces) <= REL * scale)
    # the largest pin force to the same scale as every pin force: a pin barely in contact carries a force whose
    # relative rounding is that of its small excess (5e-8 N pins apart by 2e-14 N at F_max 1e-4 N, numpy 2.4.6)
    assert np.all(np.abs(kernel.max_pin_force - reference.max_pin_force) <= REL * scale[:, 0])
    # stress ~ sqrt(force): each pin's stress to half its force's relative error, REL * scale / F_i (REL where the
    # pin carries the scale; a pin barely in contact, 5e-8 N against F_max 206 N, ends up 2e-7 relative apart)
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = np.nanmax(np.where(reference.forces > 0, reference.stress * REL * (1.0 + 0.5 * scale / reference.forces),
                                   0.0), axis=-1, initial=0.0)
    assert np.all(np.abs(kernel.max_stress - reference.max_stress) <= np.maximum(bound, REL * reference.max_stress))
    # the residual sum F_i l_i - T_c to the moment of those pin-force errors at the largest arm drawn here (85.8 mm):
    # at 4e-6 N*mm with F_max 206 N the residuals are 5e-12 and 7e-12 N*mm, rounding of forces of order F_max
    moment = scale[:, 0] * 85.8 * reference.teeth_in_contact
    assert np.all(np.abs(kernel.residual - reference.residual) <= REL * (torque + moment))


@pytest.mark.parametrize("hertz", list(HERTZ_CONSTANTS))
@pytest.mark.parametrize("approach", list(APPROACHES))
def test_kernel_equals_the_numpy_reference_on_random_designs(hertz, approach):
    rng = np.random.default_rng([8, list(HERTZ_CONSTANTS).index(hertz), list(APPROACHES).index(approach)])
    gear, _, _, _, clr = _random_stage(rng, DESIGNS)
    # 1e-6 ... 1e6 N*mm log-uniform on a third of the samples, 10^5 ... 10^6 on the rest (the seed: 2.3e5)
    torque = np.where(rng.random(DESIGNS) < 1 / 3, 10.0 ** rng.uniform(-6.0, 6.0, DESIGNS),
                      rng.uniform(1e5, 1e6, DESIGNS))
    counts = []
    for sense in (1, -1):
        kw = dict(hertz=hertz, approach=approach)
        kernel = flank_load(gear, MATERIAL, clr, torque, sense, **kw)
        reference = flank_load(gear, MATERIAL, clr, torque, sense, **kw, engine="numpy")
        _assert_same(kernel, reference, torque)
        assert reference.converged.all()
        counts.append(reference.teeth_in_contact)
    counts = np.concatenate(counts)
    assert np.mean(counts == 1) > 0.1 and np.mean(counts >= 10) > 0.1  # one pin alone, and many
    assert 0.02 < np.mean(clr.interference) < 0.9  # the load of interfering designs is solved too (then masked)


def test_kernel_equals_the_reference_on_synthetic_pins():
    """Arms and clearances drawn directly: negative clearances of the exact path's size (pins pressed in by up to
    1e-12 mm), excluded pins (0, NaN, inf),
    pins of equal tau, 1 to 40 loaded pins, tiny and large torques; 10^4 samples."""
    rng = np.random.default_rng(81)
    n, zp = 10_000, 40
    phi = np.broadcast_to(2 * np.pi * np.arange(zp) / zp, (n, zp))
    lever = np.where(rng.random((n, zp)) < rng.uniform(0.02, 1.0, (n, 1)), rng.uniform(1.0, 85.8, (n, zp)), 0.0)
    clr = rng.choice([0.0, 1.0], (n, zp)) * rng.exponential(rng.uniform(1e-5, 1e-2, (n, 1)), (n, zp))
    clr -= rng.choice([0.0, 1.0], (n, zp), p=[0.9, 0.1]) * rng.uniform(0.0, 1e-12, (n, zp))  # the exact path's
    clr[rng.random((n, zp)) < 0.05] = np.nan
    clr[rng.random((n, zp)) < 0.02] = np.inf
    lever[rng.random((n, zp)) < 0.02] = np.nan
    lever[:, 7], clr[:, 7] = rng.uniform(1.0, 85.8, n), rng.uniform(0.0, 1e-3, n)  # one loaded pin at least
    torque = 10.0 ** rng.uniform(-6.0, 6.0, n)
    gear = Gear(pins=zp, teeth=zp - 1, pin_circle_radius=114.5, pin_radius=5.0, eccentricity=2.2, face_width=10.0)
    kernel = load_distribution(gear, MATERIAL, lever, clr, torque, phi=phi)
    reference = load_distribution(gear, MATERIAL, lever, clr, torque, phi=phi, engine="numpy")
    _assert_same(kernel, reference, torque)
    assert reference.converged.all()
    assert np.mean(reference.teeth_in_contact == 1) > 0.05 and reference.teeth_in_contact.max() > 20


@pytest.mark.parametrize("max_iter", [1, 2, 3, 4])
def test_non_convergence_flags_are_equal(max_iter):
    """An iteration cap that stops part of the batch: the same flags (and the same unfinished F_max), a warning each."""
    rng = np.random.default_rng([82, max_iter])
    gear, _, _, _, clr = _random_stage(rng, 2000)
    torque = 10.0 ** rng.uniform(-3.0, 6.0, 2000)
    lever, clear = np.where(clr.flank == 1, np.abs(clr.arm), 0.0), np.where(clr.flank == 1, clr.clearance, np.nan)
    results = []
    for engine in ("compiled", "numpy"):
        with pytest.warns(ConvergenceWarning, match="did not converge"):
            results.append(load_distribution(gear, MATERIAL, lever, clear, torque, phi=clr.phi, max_iter=max_iter,
                                             engine=engine))
    _assert_same(*results, torque)
    assert 0.0 < np.mean(results[1].converged) < 1.0 or max_iter == 1
    assert not results[1].converged.all()


def test_elastic_approach_equals_the_reference():
    rng = np.random.default_rng(83)
    gear, _, _, _, clr = _random_stage(rng, 3000)
    lever = np.where(clr.flank == -1, np.abs(clr.arm), 0.0)
    clear = np.where(clr.flank == -1, clr.clearance, np.nan)
    band = 10.0 ** rng.uniform(0.0, 5.0, 3000)
    (w_k, ok_k), (w_n, ok_n) = (elastic_approach(gear, MATERIAL, lever, clear, band, phi=clr.phi, engine=e)
                                for e in ("compiled", "numpy"))
    assert np.array_equal(ok_k, ok_n) and ok_n.all()
    np.testing.assert_allclose(w_k, w_n, rtol=REL, atol=0)


def test_stage_outputs_equal_the_reference():
    """The Monte Carlo's forward model (consistent clearance with manufacturing errors): every output, NaN where
    the disc interferes, teeth in contact exactly."""
    rng = np.random.default_rng(84)
    gear, mod, dev, phase, _ = _random_stage(rng, 3000)
    kw = dict(disc_torque=230e3, band_torque=6.9e3, deviations=dev, phase=phase)
    kernel = stage_outputs(gear, MATERIAL, mod, **kw)
    reference = stage_outputs(gear, MATERIAL, mod, **kw, engine="numpy")
    for name in ("interference", "converged", "teeth_in_contact", "free_angle_right", "dead_band"):
        assert np.array_equal(kernel[name], reference[name], equal_nan=name == "teeth_in_contact"), name
    for name in ("max_contact_force", "max_pin_force", "max_contact_stress", "lost_motion"):
        np.testing.assert_allclose(kernel[name], reference[name], rtol=REL, atol=0, err_msg=name)
    assert 0.02 < np.mean(reference["interference"]) < 0.9


def test_same_bits_on_one_or_two_threads_and_off_the_main_thread():
    """The samples are independent: 1 or 2 numba threads, the serial loop, and a call from another thread
    (which takes the serial loop) give the same bits."""
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba has one thread on this machine")
    rng = np.random.default_rng(85)
    _, _, _, _, clr = _random_stage(rng, 3000)
    lev = np.where(clr.flank == 1, np.abs(clr.arm), 0.0)
    args = (lev / 85.8, lev, np.where(clr.flank == 1, clr.clearance, np.inf), np.full(3000, 2.3e5),
            np.full(3000, 2.8e-7), np.full(3000, 14.0))
    kw = dict(tol=1e-12, max_iter=60, step_tol=1e-8, forces=True)
    before = numba.get_num_threads()
    try:
        runs = []
        for threads in (1, 2):
            numba.set_num_threads(threads)
            runs.append(solve(*args, **kw, parallel=True))
    finally:
        numba.set_num_threads(before)
    runs.append(solve(*args, **kw, parallel=False))
    other = []
    worker = threading.Thread(target=lambda: other.append(solve(*args, **kw)))
    worker.start()
    worker.join()
    runs += other
    assert len(runs) == 4 and runs[0][2].all()
    for run in runs[1:]:
        for a, b in zip(runs[0], run):
            assert np.array_equal(a, b)


def _assert_bits(a, b, name=""):
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), name


def _assert_same_load_bits(fused: LoadResult, separate: LoadResult):
    for field in dataclasses.fields(LoadResult):
        _assert_bits(getattr(fused, field.name), getattr(separate, field.name), field.name)


@pytest.mark.parametrize("engine", ["compiled", "numpy"])
@pytest.mark.parametrize("max_iter", [60, 3])
def test_fused_solves_equal_the_separate_calls(engine, max_iter):
    """load_and_approaches (one set-up, one kernel call for all torques) is bit for bit load_distribution at the first
    torque and elastic_approach at each of the others, and flank_solves is flank_load, flank_windup and
    flank_stiffness, on random designs with errors (interfering ones included), per-sample torques from 1e-3 to
    1e6 N*mm and a scalar one, both senses, flank_solves with the stage's shared curvature (pin_curvature); with an
    iteration cap that stops part of the batch too (the same unfinished results and flags).  Also pin columns that
    are not contiguous (the np.take path of the set-up), and one design with torques of different shapes."""
    rng = np.random.default_rng([86, max_iter, engine == "numpy"])
    n = 1500 if engine == "compiled" else 400
    gear, _, _, _, clr = _random_stage(rng, n)
    assert 0.02 < np.mean(clr.interference) < 0.9
    torques = [10.0 ** rng.uniform(-3.0, 6.0, n), 10.0 ** rng.uniform(0.0, 5.0, n), 2.3e5,
               rng.uniform(1e5, 1e6, n)]
    kw = dict(hertz="corrected", approach="puttock-thwaite", engine=engine)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        for sense in (1, -1):
            lever = np.where(clr.flank == sense, np.abs(clr.arm), 0.0)
            clear = np.where(clr.flank == sense, clr.clearance, np.nan)
            load, approaches = load_and_approaches(gear, MATERIAL, lever, clear, torques[0], torques[1:], phi=clr.phi,
                                                   max_iter=max_iter, **kw)
            _assert_same_load_bits(load, load_distribution(gear, MATERIAL, lever, clear, torques[0], phi=clr.phi,
                                                           max_iter=max_iter, **kw))
            assert len(approaches) == 3
            for torque, (delta, ok) in zip(torques[1:], approaches):
                sep_delta, sep_ok = elastic_approach(gear, MATERIAL, lever, clear, torque, phi=clr.phi,
                                                     max_iter=max_iter, **kw)
                _assert_bits(delta, sep_delta, "delta_max")
                _assert_bits(ok, sep_ok, "converged")
            if max_iter == 3:
                assert not load.converged.all() and not all(ok.all() for _, ok in approaches)
                continue
            assert load.converged.all() and np.mean(load.teeth_in_contact == 1) > 0.01
            rated = dict(rated_output_torque=torques[3] / 0.55, disc_share=0.55)
            fused, (windup, ok_band), (slope, ok_slope) = flank_solves(gear, MATERIAL, clr, sense,
                                                                       disc_torque=torques[0],
                                                                       band_torque=torques[1], **rated, **kw,
                                                                       curvature=pin_curvature(gear, clr.phi))
            _assert_same_load_bits(fused, flank_load(gear, MATERIAL, clr, torques[0], sense, **kw))
            for a, b in zip((windup, ok_band), flank_windup(gear, MATERIAL, clr, torques[1], sense, **kw,
                                                              with_converged=True)):
                _assert_bits(a, b, "windup")
            for a, b in zip((slope, ok_slope), flank_stiffness(gear, MATERIAL, clr, sense, **rated, **kw,
                                                                 with_converged=True)):
                _assert_bits(a, b, "stiffness")
            assert flank_solves(gear, MATERIAL, clr, sense, disc_torque=torques[0], band_torque=torques[1],
                                **kw)[2] is None
        # loaded pins 2, 3, 7, 30 only: non-contiguous columns
        lever = np.where(np.isin(np.arange(40), [2, 3, 7, 30]), np.abs(clr.arm) + 1.0, 0.0)
        clear = np.abs(np.nan_to_num(clr.clearance, nan=1e-3))
        load, ((delta, ok),) = load_and_approaches(gear, MATERIAL, lever, clear, torques[0], (torques[2],),
                                                   phi=clr.phi, max_iter=max_iter, **kw)
        _assert_same_load_bits(load, load_distribution(gear, MATERIAL, lever, clear, torques[0], phi=clr.phi,
                                                       max_iter=max_iter, **kw))
        for a, b in zip((delta, ok), elastic_approach(gear, MATERIAL, lever, clear, torques[2], phi=clr.phi,
                                                      max_iter=max_iter, **kw)):
            _assert_bits(a, b, "delta_max")
        assert np.all(load.forces[:, [0, 1, 4, 5, 6, 8, 20, 31, 39]] == 0) and load.forces[:, 30].max() > 0
        # one design, torques of different shapes: each result on its own batch, as from its separate call
        one = Gear(pins=40, teeth=39, pin_circle_radius=114.5, pin_radius=5.0, eccentricity=2.2, face_width=10.0)
        clr1 = clearance(one, Modification(rotation=2.3e-4), model="consistent")
        for disc, band, rated in ((2.3e5, torques[1][:3], 4e5), (torques[0][:3], 7e3, 4e5), (2.3e5, 7e3, [4e5, 5e5])):
            fused, (windup, ok_band), (slope, ok_slope) = flank_solves(
                one, MATERIAL, clr1, 1, disc_torque=disc, band_torque=band, rated_output_torque=rated,
                disc_share=0.55, **kw)
            _assert_same_load_bits(fused, flank_load(one, MATERIAL, clr1, disc, 1, **kw))
            for a, b in zip((windup, ok_band), flank_windup(one, MATERIAL, clr1, band, 1, **kw, with_converged=True)):
                _assert_bits(a, b, "windup")
            for a, b in zip((slope, ok_slope), flank_stiffness(one, MATERIAL, clr1, 1, rated_output_torque=rated,
                                                                 disc_share=0.55, **kw, with_converged=True)):
                _assert_bits(a, b, "stiffness")


def test_kernel_torque_columns_equal_one_solve_each():
    """solve_torques on K torque columns (pins sorted once per sample) is bit for bit K calls of solve, the pin
    forces of the asked column included, on the parallel and the serial loop."""
    rng = np.random.default_rng(87)
    n = 3000
    _, _, _, _, clr = _random_stage(rng, n)
    lev = np.where(clr.flank == 1, np.abs(clr.arm), 0.0)
    args = (lev / 85.8, lev, np.where(clr.flank == 1, clr.clearance, np.inf))
    consts = (np.full(n, 2.8e-7), rng.uniform(12.0, 16.0, n))
    torques = np.stack([10.0 ** rng.uniform(-3.0, 6.0, n) for _ in range(3)], axis=-1)
    kw = dict(tol=1e-12, max_iter=60, step_tol=1e-8)
    for parallel in (True, False):
        x, iterations, done, forces = solve_torques(*args, torques, *consts, **kw, force_column=1, parallel=parallel)
        assert x.shape == iterations.shape == done.shape == (n, 3) and done.all()
        for k in range(3):
            one = solve(*args, torques[:, k], *consts, **kw, forces=k == 1, parallel=parallel)
            for a, b in zip((x[:, k], iterations[:, k], done[:, k]), one[:3]):
                _assert_bits(a, b)
        _assert_bits(forces, one_forces := solve(*args, torques[:, 1], *consts, **kw, forces=True)[3])
        assert one_forces.max() > 0
        assert solve_torques(*args, torques, *consts, **kw, force_column=None, parallel=parallel)[3] is None


def test_compiled_refuses_what_the_reference_refuses():
    """Zero torque, a flank without a loaded pin, an unknown engine: the same ModelInputError from both engines."""
    gear = Gear(pins=40, teeth=39, pin_circle_radius=114.5, pin_radius=5.0, eccentricity=2.2, face_width=10.0)
    clr = clearance(gear, Modification(rotation=2.3e-4), model="consistent")
    lever, clear = np.where(clr.flank == 1, np.abs(clr.arm), 0.0), np.where(clr.flank == 1, clr.clearance, np.nan)
    for engine in ("compiled", "numpy"):
        with pytest.raises(ModelInputError, match="torque"):
            load_distribution(gear, MATERIAL, lever, clear, 0.0, phi=clr.phi, engine=engine)
        with pytest.raises(ModelInputError, match="torque"):
            elastic_approach(gear, MATERIAL, lever, clear, np.array([1.0, -1e-9]), phi=clr.phi, engine=engine)
        with pytest.raises(ModelInputError, match="force arm"):
            load_distribution(gear, MATERIAL, np.zeros(40), clear, 1e5, phi=clr.phi, engine=engine)
    with pytest.raises(ModelInputError, match="engine = 'fortran' is not known"):
        load_distribution(gear, MATERIAL, lever, clear, 1e5, phi=clr.phi, engine="fortran")
