"""The two-disc unit in the Monte Carlo (``[monte_carlo] discs = 2``; issue 12 item 6).

Oracles, none of which goes through evaluate_draws' two-disc path:
* two identical discs (disc B's own uniforms forced equal to disc A's, on errors that keep the disc at psi + pi the
  mirror of the disc at psi: eccentricity, profile size, a pin radius common to all pins, the crank-bearing play) are
  the one-disc Monte Carlo at disc_share 0.5, the case that tests/model/test_reducer.py asserts for the model:
  1e-9 relative, teeth in contact exactly;
* a direct call of topomod.model.reducer.unit_outputs on the errors of disc A and disc B rebuilt here from the
  chunk's stream, reduced over the phases here;
* the run itself: the same numbers twice, and with one or two worker processes.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from topomod import streams
from topomod.model.reducer import unit_outputs
from topomod.study.cli import main
from topomod.study.report.text import format_tolerance
from topomod.study.report.tolerance import _settings_blocks
from topomod.study.studyfile.schema import load_study, load_study_text
from topomod.study.studyfile.tolerances import SENSED_OUTPUTS
from topomod.study.tolerance.executors import InProcess, Processes
from topomod.study.tolerance.montecarlo import CHUNK, OUTPUT_NAMES, ChunkSpec, crank_phases, evaluate_draws, run_chunk
from topomod.study.tolerance.propagation import _groups_columns, run_tolerance

ROOT = Path(__file__).resolve().parents[3]
SEED = ROOT / "study" / "seed.toml"
#: rad -> arcmin and arcsec, N*mm/rad -> N*m/arcmin, written out.
ARCMIN = 180.0 * 60.0 / math.pi
ARCSEC = 180.0 * 3600.0 / math.pi
NM_PER_ARCMIN = 1e-3 * math.pi / (180.0 * 60.0)
#: The errors both discs see, written out (the pins, the housing, the one crank-bearing play of the model).
SHARED = {"pin_radius", "pin_radial_position", "pin_angular_position", "housing_offset", "crank_bearing_clearance"}


def _without(text: str, tables: tuple) -> str:
    """The study text without the ``[tolerances.NAME]`` tables named (each up to the next table header)."""
    for name in tables:
        text = re.sub(rf"^\[tolerances\.{name}\].*?(?=^\[)", "", text, flags=re.S | re.M)
    return text


@pytest.fixture(scope="module")
def mirror_texts():
    """The seed study with only errors that leave disc B at psi + pi the same as disc A at psi (z_p even), at
    disc_share 0.5."""
    text = _without(SEED.read_text(), ("pin_radial_position", "pin_angular_position", "housing_offset",
                                       "tooth_pitch"))
    text = text.replace('tolerance_um = 1.0\nper = "pin"', 'tolerance_um = 1.0\nper = "all"')
    return text, ["load.disc_share=0.5"]


def test_identical_discs_are_the_one_disc_monte_carlo_at_half_share(mirror_texts):
    text, overrides = mirror_texts
    one = load_study_text(text, name="mirror", overrides=overrides, base=SEED.parent)
    two = load_study_text(text, name="mirror", overrides=[*overrides, "monte_carlo.discs=2"], base=SEED.parent)
    tol1, tol2 = one.tolerances, two.tolerances
    assert {t.name for t in tol1.tolerances} == {"pin_radius", "eccentricity", "crank_bearing_clearance",
                                                 "profile_size"}
    assert tol1.dimension == 4 and tol2.dimension == 6  # disc B: its own eccentricity and profile size
    u = np.random.default_rng(11).random((24, tol1.dimension))
    psi = crank_phases(one.gear.pins, one.gear.teeth, 3, False)
    # disc B's own uniforms = disc A's (the test hook: the columns after disc A's, in study order of its own errors)
    own = [k for t in tol1.tolerances if t.name not in SHARED for k in range(*tol1.layout[t.name].indices(4))]
    a = evaluate_draws(one, u, psi)
    b = evaluate_draws(two, np.concatenate([u, u[:, own]], axis=1), psi)
    assert not a["interference"].any() and a["converged"].all() and b["converged"].all()
    for name in OUTPUT_NAMES:
        if name.startswith("teeth_in_contact"):
            np.testing.assert_array_equal(b[name], a[name], err_msg=name)
        else:
            # the transmission error, a difference of loaded angles ~1e3 times larger, also 1e-7 arcsec: disc B's
            # exact take-up (the default path) stops elsewhere in its 1e-11 mm band (at psi + pi), ~2e-8 arcsec at
            # the 85.8 mm arm per free angle, as in test_montecarlo.py (1.6e-11 arcsec seen)
            atol = 1e-7 if name.startswith("transmission_error") else 0.0
            np.testing.assert_allclose(b[name], a[name], rtol=1e-9, atol=atol, err_msg=name)
    # not vacuous: disc B's own errors drawn independently change the unit; its backlash is the tighter disc's
    # (the smaller free angle per sense), so never above disc A's alone, and below it where disc B is tighter
    c = evaluate_draws(two, np.concatenate([u, np.random.default_rng(12).random((24, 2))], axis=1), psi)
    assert np.all(c["backlash_arcmin"] <= a["backlash_arcmin"] * (1 + 1e-12))
    assert np.mean(c["backlash_arcmin"] < a["backlash_arcmin"] * (1 - 1e-6)) > 0.25
    assert np.mean(np.abs(c["lost_motion_arcmin"] / a["lost_motion_arcmin"] - 1) > 1e-6) > 0.9


@pytest.fixture(scope="module")
def seed_two():
    return load_study(SEED, ["monte_carlo.discs=2"])


def test_samples_equal_a_direct_unit_outputs_call(seed_two):
    """Chunk 0 of a plain Monte Carlo run of the seed (per-pin pin errors, per-tooth pitch errors: disc B differs
    from disc A), 5 samples at K = 3 phases, against unit_outputs on the errors rebuilt from the chunk's stream:
    disc A the first block of uniforms, disc B's own errors a second block (study order, the shared ones skipped),
    reduced over the phases here."""
    study = seed_two
    tol = study.tolerances
    n, seed = 5, 9
    psi = crank_phases(study.gear.pins, study.gear.teeth, 3, True)
    got = run_chunk(ChunkSpec(study=study, method="mc", seed=seed, phases=psi, samples=n), 0)
    rng = np.random.default_rng(streams.child(streams.stream(seed, "monte_carlo"), 0))
    one = sum(tol.columns(t) for t in tol.tolerances)
    u_a = rng.random((n, one))
    own = [t for t in tol.tolerances if t.name not in SHARED]
    u_own = rng.random((n, sum(tol.columns(t) for t in own)))
    u_b, start = u_a.copy(), 0
    for t in own:
        width = tol.columns(t)
        u_b[:, tol.layout[t.name]] = u_own[:, start:start + width]
        start += width
    dev_a, mod_a, crank = tol.errors(u_a, study)
    dev_b, mod_b, _ = tol.errors(u_b, study)
    # no correlations in the seed: the shared columns give disc B the very pin errors of disc A
    for field in ("pin_radius", "pin_radial", "pin_angular", "housing_offset_x", "housing_offset_y"):
        np.testing.assert_array_equal(getattr(dev_b, field), getattr(dev_a, field))
    assert not np.allclose(dev_b.tooth_pitch, dev_a.tooth_pitch) and not np.allclose(dev_b.profile_size,
                                                                                     dev_a.profile_size)
    load, opts = study.load, study.options
    per_phase = [unit_outputs(study.gear, study.material, mod_a, modification_b=mod_b, deviations=dev_a,
                              deviations_b=dev_b, phase=p, output_torque=load.disc_torque / load.disc_share,
                              rated_output_torque=load.rated_output_torque, band=opts.lost_motion_band,
                              crank_bearing_clearance=crank, crank_circle_radius=load.crank_circle_radius,
                              clearance_model=study.monte_carlo.clearance_model, hertz=opts.hertz,
                              approach=opts.approach)
                 for p in psi]
    stack = lambda key: np.stack([o[key] for o in per_phase], axis=1)
    assert not got["interference"].any()
    expected = {"backlash_arcmin": stack("backlash").max(axis=1) * ARCMIN,
                "lost_motion_arcmin": stack("lost_motion").max(axis=1) * ARCMIN,
                "dead_band_arcmin": stack("dead_band").max(axis=1) * ARCMIN}
    for sense, suffix in zip(("clockwise", "counterclockwise"), ("", "_counterclockwise")):
        names = dict(zip(("teeth_in_contact", "max_contact_stress_MPa", "max_pin_force_N",
                          "torsional_stiffness_Nm_per_arcmin", "transmission_error_arcsec"),
                         (SENSED_OUTPUTS[k][0 if sense == "clockwise" else 1] for k in (
                             "teeth_in_contact", "max_contact_stress_MPa", "max_pin_force_N",
                             "torsional_stiffness_Nm_per_arcmin", "transmission_error_arcsec"))))
        expected[names["teeth_in_contact"]] = stack("teeth_in_contact" + suffix).min(axis=1)
        expected[names["max_contact_stress_MPa"]] = stack("max_contact_stress" + suffix).max(axis=1)
        expected[names["max_pin_force_N"]] = stack("max_pin_force" + suffix).max(axis=1)
        expected[names["torsional_stiffness_Nm_per_arcmin"]] = (stack("torsional_stiffness" + suffix).min(axis=1)
                                                                * NM_PER_ARCMIN)
        expected[names["transmission_error_arcsec"]] = np.ptp(stack("output_angle" + suffix), axis=1) * ARCSEC
    for name, value in expected.items():
        np.testing.assert_allclose(got[name], value, rtol=1e-12, atol=0, err_msg=name)
    # and the unit differs from one disc at the seed's disc_share on the same disc A
    one_disc = evaluate_draws(load_study(SEED), u_a, psi)
    assert np.all(np.abs(one_disc["lost_motion_arcmin"] / got["lost_motion_arcmin"] - 1) > 1e-3)


def test_the_two_disc_run_is_reproducible_and_the_same_with_one_or_two_workers(seed_two):
    """Two chunks (CHUNK + 8 samples, one phase would take ~10 s of CPU: chunk 1 alone here) drawn in any order,
    and a small run in process twice and in two worker processes (the spawned workers get the two-disc study)."""
    psi = np.array([0.1])
    spec = ChunkSpec(study=seed_two, method="mc", seed=4, phases=psi, samples=CHUNK + 8)
    first, again = run_chunk(spec, 1), run_chunk(spec, 1)
    assert first["backlash_arcmin"].shape == (8,)
    for name in OUTPUT_NAMES:
        np.testing.assert_array_equal(first[name], again[name])
    kwargs = dict(samples=24, method="mc", phases=2, seed=3, sobol=False)
    a = run_tolerance(seed_two, executor=InProcess(), **kwargs).summary
    b = run_tolerance(seed_two, executor=InProcess(), **kwargs).summary
    with Processes(2) as ex:
        c = run_tolerance(seed_two, executor=ex, **kwargs).summary
    one = run_tolerance(load_study(SEED), executor=InProcess(), **kwargs).summary
    # the report's settings table says so (and only then: the one-disc report is unchanged)
    for summary, study, expected in ((a, seed_two, 1), (one, load_study(SEED), 0)):
        record = SimpleNamespace(study=study, tolerance=SimpleNamespace(summary=summary), tolerance_qmc=None)
        rows = next(b for b in _settings_blocks(record) if b[0] == "table")[2]
        assert sum(row[0] == "discs per sample" and "two discs" in row[1] for row in rows) == expected
        assert ("two discs" in format_tolerance(summary).splitlines()[0]) == bool(expected)
    for s in (a, b, c, one):
        s.pop("executor")
    assert a == b == c and a["discs"] == 2
    assert one["discs"] == 1 and one["outputs"] != a["outputs"]


def test_the_widths_scale_both_discs():
    """Every width at 0 (the allocation's centre design) puts disc B at the centre too: then the seed's two discs
    are identical and mirror each other, and the unit at disc_share 0.5 is the one-disc run, whatever the draws."""
    one = load_study(SEED, ["load.disc_share=0.5"])
    two = load_study(SEED, ["load.disc_share=0.5", "monte_carlo.discs=2"])
    zero = {t.name: 0.0 for t in one.tolerances.tolerances}
    u = np.random.default_rng(3).random((6, two.tolerances.dimension))
    psi = crank_phases(one.gear.pins, one.gear.teeth, 2, True)
    a = evaluate_draws(one, u[:, :one.tolerances.dimension], psi, zero)
    b = evaluate_draws(two, u, psi, zero)
    for name in ("backlash_arcmin", "lost_motion_arcmin", "max_contact_stress_MPa", "transmission_error_arcsec"):
        np.testing.assert_allclose(b[name], a[name], rtol=1e-9, atol=1e-9 if name.startswith("trans") else 0,
                                   err_msg=name)
    widths = dict(zero, profile_size=1.0)  # disc B's own profile size at its width: the unit is no longer one disc
    c = evaluate_draws(two, u, psi, widths)
    assert np.all(np.abs(c["lost_motion_arcmin"] / evaluate_draws(one, u[:, :one.tolerances.dimension], psi,
                                                                  widths)["lost_motion_arcmin"] - 1) > 1e-6)


@pytest.mark.slow
def test_two_chunks_in_two_worker_processes_equal_in_process(seed_two):
    kwargs = dict(samples=CHUNK + 16, method="mc", phases=1, seed=5, sobol=False)
    a = run_tolerance(seed_two, executor=InProcess(), **kwargs).summary
    with Processes(2) as ex:
        b = run_tolerance(seed_two, executor=ex, **kwargs).summary
    a.pop("executor"), b.pop("executor")
    assert a == b


def test_sobol_groups_cover_both_discs_columns_once(seed_two):
    tol = seed_two.tolerances
    columns = np.concatenate([cols for _, cols in _groups_columns(seed_two)])
    assert np.array_equal(np.sort(columns), np.arange(tol.dimension))
    groups = dict(_groups_columns(seed_two))
    assert groups["profile_size"].size == 2 and groups["pin_radius"].size == seed_two.gear.pins
    assert groups["tooth_pitch"].size == 2 * seed_two.gear.teeth


@pytest.mark.parametrize("argv, fragment", [
    (["--discs", "3"], "discs = 3"), (["--discs", "two"], "discs = \"two\""), (["--set", "monte_carlo.discs=0"],
                                                                                "discs = 0")])
def test_a_bad_discs_value_is_refused_in_one_line(capsys, argv, fragment):
    status = main(["tolerance", str(SEED), *argv, "--samples", "16", "--no-sobol"])
    err = capsys.readouterr().err
    assert status == 2, err
    assert fragment in err and "1 <= discs <= 2" in err and len(err.strip().splitlines()) == 1
