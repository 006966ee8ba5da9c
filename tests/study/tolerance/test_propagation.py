"""The tolerance study end to end: an analytic case, QMC against MC, executors, stopping, allocation, bad input.

Each statistical check uses a tolerance derived from the sample size (standard
errors) or averages over many seeds, so that no test passes or fails by the luck
of one seed.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from topomod.study.tolerance.allocation import allocate
from topomod.study.cli import main
from topomod.study.tolerance.executors import InProcess, Processes
from topomod.study.tolerance.montecarlo import CHUNK, ChunkSpec, crank_phases, evaluate_draws, run_chunk
from topomod.study.tolerance.propagation import run_tolerance
from topomod.study.studyfile.schema import load_study_text

ROOT = Path(__file__).resolve().parents[3]
SEED_TEXT = (ROOT / "study" / "seed.toml").read_text()
ARCMIN = 180 * 60 / math.pi

# An equidistant-only design: every pin has the same gap, so the free angle is g0 / max_i l_i (the closed forms,
# linear in the gap: the analytic normal below is theirs, so the design asks for `consistent`, not the default)
EQUIDISTANT = """
[study]
title = "equidistant"
[gear]
pins = 40
teeth = 39
pin_circle_radius_mm = 114.5
pin_radius_mm = 5.0
eccentricity_mm = 2.2
face_width_mm = 10.0
[material]
youngs_modulus_MPa = 2.06e5
poisson_ratio = 0.3
[modification]
rotation_rad = 0.0
equidistant_mm = 0.010
[load]
disc_torque_Nm = 230.0
rated_output_torque_Nm = 418.18
[monte_carlo]
clearance_model = "consistent"
"""


def study_with(extra: str, base: str = EQUIDISTANT, overrides=()):
    return load_study_text(base + extra, name="test", overrides=overrides)


def test_one_linear_error_gives_the_analytic_normal():
    """Profile size error delta_e ~ N(0, sigma) on a uniform equidistant gap Dr (SPEC 5: e_j = +delta_e at every pin).

    Every pin's gap is Dr + delta_e, so theta per side = (Dr + delta_e)/l_max and the dead band is
    2(Dr + delta_e)/l_max: normal with mean 2 Dr/l_max and sd 2 sigma/l_max, l_max the largest arm over
    the pins at the worst of the K crank phases (the smallest l_max).  Tolerance: 4 standard errors.
    """
    sigma = 1e-3  # 1 um
    study = study_with("\n[tolerances.profile_size]\ndistribution = 'normal'\nsigma_um = 1.0\n")
    n, phases = 8192, 4
    result = run_tolerance(study, samples=n, method="mc", phases=phases, seed=11, sobol=False)
    psi = crank_phases(40, 39, phases, False)
    phi = 2 * np.pi * np.arange(40)[None, :] / 40 + psi[:, None]
    k1, rc = float(study.gear.k1), float(study.gear.pitch_radius)
    l_max = np.min(np.max(rc * np.sin(phi) / np.sqrt(1 + k1 ** 2 - 2 * k1 * np.cos(phi)), axis=1))
    mean, sd = 2 * 0.010 / l_max * ARCMIN, 2 * sigma / l_max * ARCMIN
    out = result.summary["outputs"]["dead_band_arcmin"]
    assert out["mean"] == pytest.approx(mean, abs=4 * sd / math.sqrt(n))
    assert out["sd"] == pytest.approx(sd, rel=4 / math.sqrt(2 * n))
    for q, z in (("p01", -2.3263478740), ("p50", 0.0), ("p99", 2.3263478740)):
        assert out[q] == pytest.approx(mean + z * sd, abs=0.06 * sd + 4 * sd / math.sqrt(n))
    assert result.summary["interference"]["p"] == 0.0  # 10 um gap against 1 um sigma: 10 sigma away


def test_qmc_beats_mc_on_a_smooth_output():
    """RMSE of the mean lost motion over 16 seeds at N = 2^12: scrambled Sobol < 0.7 x plain MC.

    Reference mean from 2^15 Sobol points.  Smooth output: an equidistant design with common errors.
    """
    extra = """
[tolerances.profile_size]
tolerance_um = 3.0
[tolerances.eccentricity]
tolerance_um = 2.5
[tolerances.housing_offset]
tolerance_um = 3.0
"""
    study = study_with(extra)
    psi = np.array([0.01])
    def mean_of(method, seed, n):
        spec = ChunkSpec(study=study, method=method, seed=seed, phases=psi, samples=n)
        values = np.concatenate([run_chunk(spec, i)["lost_motion_arcmin"] for i in range(spec.chunks)])
        return values.mean()
    truth = mean_of("qmc", 999, 1 << 15)
    err = {m: np.sqrt(np.mean([(mean_of(m, s, 1 << 12) - truth) ** 2 for s in range(16)])) for m in ("mc", "qmc")}
    assert err["qmc"] < 0.7 * err["mc"], err


def _seed_study(overrides=()):
    return load_study_text(SEED_TEXT, name="seed", overrides=overrides, base=ROOT / "study")


@pytest.mark.slow
def test_executors_give_identical_numbers_and_stop_at_the_same_sample():
    """In process, two local processes and a Dask LocalCluster: the same summary, bit for bit, with the
    stopping rule on (it must stop every executor after the same chunk)."""
    distributed = pytest.importorskip("distributed")
    from topomod.study.tolerance.executors import DaskCluster

    study = _seed_study()
    kwargs = dict(samples=6 * CHUNK, method="mc", phases=2, seed=5, sobol=False, stop_halfwidth=0.02)
    results = [run_tolerance(study, executor=InProcess(), **kwargs).summary]
    with Processes(2) as ex:
        results.append(run_tolerance(study, executor=ex, **kwargs).summary)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, DaskCluster(cluster.scheduler_address) as ex:
        results.append(run_tolerance(study, executor=ex, **kwargs).summary)
    for other in results[1:]:
        other = {k: v for k, v in other.items() if k != "executor"}
        assert other == {k: v for k, v in results[0].items() if k != "executor"}
    assert results[0]["stopped_early"] and results[0]["samples"] < 6 * CHUNK


@pytest.mark.slow
def test_in_process_and_processes_agree_bit_for_bit():
    study = _seed_study()
    kwargs = dict(samples=2 * CHUNK, method="qmc", phases=2, seed=3, sobol=False)
    a = run_tolerance(study, executor=InProcess(), **kwargs).summary
    with Processes(2) as ex:
        b = run_tolerance(study, executor=ex, **kwargs).summary
    a.pop("executor"), b.pop("executor")
    assert a == b


def test_chunks_are_independent_of_how_they_are_grouped():
    """Chunk i draws from SeedSequence(seed, spawn_key=(i,)) / the i-th Sobol segment: any order, same values."""
    study = _seed_study()
    spec = ChunkSpec(study=study, method="qmc", seed=1, phases=np.array([0.1]), samples=3 * CHUNK)
    forward = [run_chunk(spec, i)["dead_band_arcmin"] for i in range(3)]
    backward = [run_chunk(spec, i)["dead_band_arcmin"] for i in (2, 1, 0)][::-1]
    for f, b in zip(forward, backward):
        np.testing.assert_array_equal(f, b)


def test_interference_counts_as_violation_and_is_not_clipped():
    """A profile 7 um too large on average (the 20 um rotation gap leaves ~7.5 um at pin 16) interferes often:
    flagged, NaN outputs, counted in every requirement."""
    study = _seed_study(["tolerances.profile_size.mean_um=-7.0"])
    u = np.random.default_rng(0).random((512, study.tolerances.dimension))
    out = evaluate_draws(study, u, np.array([0.05]))
    bad = out["interference"]
    assert 0.05 < bad.mean() < 0.95
    assert np.all(np.isnan(out["teeth_in_contact"][bad])) and np.all(np.isfinite(out["teeth_in_contact"][~bad]))
    for req in study.requirements:
        assert np.all(req.violated(out[req.output])[bad])


@pytest.mark.slow
def test_allocation_lowers_the_cost_and_the_fresh_run_verifies_it():
    """Loose targets (10 %): wider tolerances are allowed, the cost drops and a fresh 4x run meets the targets.

    The loads read the clockwise sense and the clearance is `consistent`, the case this test was built on.  With
    the default (the worse of both senses) COBYLA's 150 evaluations end at a feasible point with no requirement
    active (cost 7.74 from 8.00, the largest verified probability 0.056 against 0.10): the integer
    teeth-in-contact constraint is flat inside a small trust region.  The exact path (the default since issue 8
    item 3) stalls the same way at the clockwise sense: feasible, cheaper, verified, no requirement active.  That
    stall is a known limitation (docs/tolerance.md, allocation), not asserted away."""
    study = _seed_study(["allocation.target=0.10", "allocation.samples=512", "monte_carlo.clearance_model=consistent",
                         'requirements.teeth_in_contact={ min = 5, torque_sense = "clockwise" }',
                         'requirements.max_contact_stress_MPa={ max = 1450.0, torque_sense = "clockwise" }'])
    result = allocate(study, seed=2)
    assert result.feasible and result.passed
    assert result.cost_after < result.cost_before
    assert result.verify_samples >= 4 * 512
    assert all(v <= t for v, t in zip(result.verified, result.targets))
    assert result.binding_reason == "active at the optimum" and result.binding in result.active
    assert not result.nominal_violated


def test_the_binding_requirement_is_the_one_that_limits_the_widths():
    """Order: violated at the nominal design; infeasible: above target even at the lower width bounds, else the
    largest excess at the least infeasible point; feasible: the most nearly active (within 5 % of its target)."""
    from topomod.study.studyfile.tolerances import Requirement
    from topomod.study.tolerance.allocation import ACTIVE_FRACTION, _binding

    reqs = tuple(Requirement(name, "max", 1.0, None) for name in "abc")
    targets = np.full(3, 0.05)
    assert ACTIVE_FRACTION * 0.05 == pytest.approx(0.0025)
    g = np.array([-0.01, -0.001, -0.002])  # b and c within 0.0025 of their target
    assert _binding(reqs, targets, g, True, (), None) == ("b", "active at the optimum", ("b", "c"))
    assert _binding(reqs, targets, np.full(3, -0.01), True, (), None) == (None, "none active", ())
    g = np.array([0.3, 0.01, -0.02])
    assert _binding(reqs, targets, g, False, (), np.array([-0.04, 0.002, -0.05])) == (
        "b", "above its target at the lower width bounds", ("a", "b"))
    assert _binding(reqs, targets, g, False, (), np.full(3, -0.04))[:2] == (
        "a", "above its target at the least infeasible point")
    assert _binding(reqs, targets, g, False, ("c",), None)[:2] == ("c", "violated at the nominal design")


def test_infeasible_allocation_exits_3_and_names_the_binding_requirement(tmp_path, capsys):
    path = tmp_path / "hard.toml"
    text = SEED_TEXT.replace("teeth_in_contact = { min = 5 }", "teeth_in_contact = { min = 14 }")
    path.write_text(text.replace('"../data/', f'"{ROOT / "data"}/'))  # the study's data files, from tmp_path
    out = tmp_path / "allocation.json"
    status = main(["allocate", str(path), "--set", "allocation.samples=128", "--out", str(out), "--json"])
    captured = capsys.readouterr()
    assert status == 3
    assert "infeasible" in captured.err and "teeth_in_contact" in captured.err
    import json
    record = json.loads(out.read_text())
    assert record["feasible"] is False and record["binding"] == "teeth_in_contact"


@pytest.mark.parametrize("override, fragment", [
    ("tolerances.pin_radus.tolerance_um=1", "did you mean pin_radius"),
    ("tolerances.pin_radius.distribution=lognormal", "distribution = 'lognormal'"),
    ("tolerances.pin_radius.tolerance_um=-1", "negative width"),
    ("tolerances.pin_radial_position.min_um=6.0", "must be < max"),
    ("requirements.efficiency={ max = 1 }", "the model cannot evaluate it"),
    ('requirements.teeth_in_contact={ min = 5, torque_sense = "both" }', "torque_sense = 'both'"),
    ('requirements.backlash_arcmin={ max = 2.8, torque_sense = "clockwise" }', "one value for both senses"),
    ("tolerances.pin_radius.per=tooth", "per = 'tooth'"),
    ("tolerances.eccentricity.tolerance_mils=1", "unknown key"),
])
def test_bad_tolerance_input_exits_2(capsys, override, fragment):
    status = main(["tolerance", str(ROOT / "study" / "seed.toml"), "--set", override, "--samples", "16"])
    err = capsys.readouterr().err
    assert status == 2, err
    assert fragment in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_correlation_matrix_must_be_positive_semidefinite(tmp_path, capsys):
    text = SEED_TEXT + """
[tolerances.crank_phase]
tolerance_um = 2.0
[[correlations]]
errors = ["eccentricity", "crank_phase"]
coefficient = 0.9
[[correlations]]
errors = ["eccentricity", "profile_size"]
coefficient = 0.9
[[correlations]]
errors = ["crank_phase", "profile_size"]
coefficient = -0.9
"""
    path = tmp_path / "corr.toml"
    path.write_text(text)
    status = main(["tolerance", str(path), "--samples", "16"])
    err = capsys.readouterr().err
    assert status == 2 and "not positive semi-definite" in err


def test_gaussian_copula_gives_the_stated_correlation():
    """Two common normal errors with rho = 0.6: the sample correlation of the drawn values is 0.6 +- 4/sqrt(n)."""
    study = study_with("""
[tolerances.eccentricity]
tolerance_um = 3.0
[tolerances.crank_phase]
tolerance_um = 3.0
[[correlations]]
errors = ["eccentricity", "crank_phase"]
coefficient = 0.6
""")
    n = 20000
    u = np.random.default_rng(4).random((n, study.tolerances.dimension))
    v = study.tolerances.values(u)
    r = np.corrcoef(v["eccentricity"][:, 0], v["crank_phase"][:, 0])[0, 1]
    assert r == pytest.approx(0.6, abs=4 / math.sqrt(n))
    assert [g for g, _ in study.tolerances.groups] == ["eccentricity+crank_phase"]


def test_an_infeasible_cobyla_point_is_narrowed_by_one_common_factor_until_feasible():
    """_narrowed: the widths keep their proportions (one common shift in log width, floored at the lower bound)
    and end just inside the feasible set.  A monotone stand-in for the constraints (the violation probability
    grows with every width): g(x) = sum(exp(2 x)) / 3 - 1, infeasible at x = (0.3, 0.1, -0.2)."""
    from topomod.study.tolerance.allocation import NARROWING_STEPS, _narrowed

    calls = []

    def constraints(x):
        calls.append(np.array(x))
        return np.array([np.exp(2 * np.asarray(x)).sum() / 3 - 1.0])

    x0, lowest = np.array([0.3, 0.1, -0.2]), math.log(0.25)
    assert constraints(x0)[0] > 0
    calls.clear()
    x = _narrowed(constraints, x0, lowest)
    assert len(calls) == NARROWING_STEPS
    assert constraints(x)[0] <= 1e-4
    shift = x0 - x
    np.testing.assert_allclose(shift, shift[0], rtol=1e-12)  # one factor for every width
    # just inside: the exact common shift t solves sum(exp(2 (x0 - t))) = 3
    exact = 0.5 * math.log(np.exp(2 * x0).sum() / 3)
    assert exact <= shift[0] <= exact + (x0.max() - lowest) / 2 ** NARROWING_STEPS * 1.0001
    # a width that the shift would take below the lower bound stays at it
    x = _narrowed(lambda v: np.array([np.exp(2 * v).sum() - 3.1]), np.array([0.5, lowest + 0.01, 0.0]), lowest)
    assert x[1] == lowest and np.exp(2 * x).sum() - 3.1 <= 1e-4
