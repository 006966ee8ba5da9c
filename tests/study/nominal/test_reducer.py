"""The two discs of a study (topomod.study.nominal.reducer): the [load] torque_split option, the evaluate --json keys
and the report's records.  The split itself is checked against independent oracles in tests/model/test_reducer.py;
here the edges: units (literal factors), the option's effect, the one-line refusal, nulls on interference."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from topomod.study.cli import main

ROOT = Path(__file__).resolve().parents[3]
SEED = ROOT / "study" / "seed.toml"
ARCMIN = 10800 / math.pi          # arcmin per rad, literal
ARCSEC = 648000 / math.pi         # arcsec per rad, literal
TO_EDGE = 1e-3 * math.pi / 10800  # N*mm/rad -> N*m/arcmin


def evaluate_json(capsys, *extra):
    status = main(["evaluate", str(SEED), "--json", *extra])
    out, err = capsys.readouterr()
    assert status == 0, err
    return json.loads(out)


def test_fixed_split_keeps_the_one_disc_figures_and_reports_the_unit(capsys):
    """Default "fixed": the one-disc keys are those of T_c = 230 N*m at share 0.55; the unit's keys are the model's
    two-disc figures at T = 230/0.55 N*m in arcmin, arcsec and N*m/arcmin; identical discs share 0.5."""
    from topomod.model.reducer import evaluate_reducer, unit_transmission_error
    from topomod.study.studyfile.schema import load_study

    s = evaluate_json(capsys)
    study = load_study(SEED)
    assert s["torque_split"] == "fixed"
    assert s["two_disc_output_torque_Nm"] == pytest.approx(230 / 0.55, rel=1e-12)
    unit = evaluate_reducer(study.gear, study.material, study.modification, output_torque=230e3 / 0.55,
                            rated_output_torque=418.18e3, band=0.03)
    assert s["two_disc_share"] == pytest.approx(list(unit.share), rel=1e-12)
    assert s["two_disc_share"] == pytest.approx([0.5, 0.5], rel=1e-9)
    assert s["two_disc_torques_Nm"] == pytest.approx([115 / 0.55] * 2, rel=1e-9)
    assert s["unit_lost_motion_arcmin"] == pytest.approx(float(unit.lost_motion) * ARCMIN, rel=1e-12)
    assert s["unit_backlash_arcmin"] == pytest.approx(float(unit.backlash) * ARCMIN, rel=1e-12)
    assert s["unit_torsional_stiffness_Nm_per_arcmin"] == pytest.approx(float(np.min(unit.stiffness)) * TO_EDGE,
                                                                        rel=1e-12)
    te = unit_transmission_error(study.gear, study.material, study.modification, torques=(0.01 * 418.18e3,
                                                                                          230e3 / 0.55))
    assert s["unit_transmission_error_arcsec"] == pytest.approx(float(np.max(te.peak_to_peak[1])) * ARCSEC,
                                                                rel=1e-12)
    # the one-disc keys stay those of the fixed share 0.55 (the unit's 0.5 winds up less at the band)
    assert s["unit_lost_motion_arcmin"] < s["lost_motion_arcmin"]


def test_computed_split_sets_the_disc_torque_and_share(capsys):
    """"computed": the one-disc figures become those of the computed share 0.5 of 418.18 N*m: the same as a fixed
    study with disc_torque 209.09 N*m and disc_share 0.5 (to the split's 1e-9), and its stiffness and lost motion
    equal the unit's."""
    computed = evaluate_json(capsys, "--set", "load.torque_split=computed")
    half = evaluate_json(capsys, "--set", f"load.disc_torque_Nm={115 / 0.55!r}", "--set", "load.disc_share=0.5")
    assert computed["torque_split"] == "computed"
    for key in ("max_contact_force_N", "max_contact_stress_MPa", "lost_motion_arcmin",
                "torsional_stiffness_Nm_per_arcmin", "band_stiffness_Nm_per_arcmin", "transmission_error_arcsec"):
        assert computed[key] == pytest.approx(half[key], rel=1e-8), key
    for one, unit in (("lost_motion_arcmin", "unit_lost_motion_arcmin"),
                      ("torsional_stiffness_Nm_per_arcmin", "unit_torsional_stiffness_Nm_per_arcmin")):
        assert computed[one] == pytest.approx(computed[unit], rel=1e-8)
    assert computed["teeth_in_contact"] == half["teeth_in_contact"]


def test_unknown_split_is_refused_on_one_line(capsys):
    status = main(["evaluate", str(SEED), "--set", "load.torque_split=half"])
    _, err = capsys.readouterr()
    assert status == 2 and err.count("\n") == 1
    assert "torque_split" in err and '"half"' in err and '"fixed", "computed"' in err


def test_interference_gives_null_unit_keys(capsys):
    s = evaluate_json(capsys, "--set", "modification.equidistant_mm=-0.03")
    assert s["interference"] is True
    for key in ("two_disc_share", "two_disc_band_share", "two_disc_torques_Nm", "unit_lost_motion_arcmin",
                "unit_torsional_stiffness_Nm_per_arcmin", "unit_band_stiffness_Nm_per_arcmin",
                "unit_transmission_error_arcsec", "unit_dead_band_arcmin"):
        assert s[key] is None, key


def test_split_records_looser_disc_b_carries_less():
    """The report's table: disc B ground smaller (looser) carries less, monotone in the profile-size error, and a disc B that
    never closes leaves the unit's lost motion that of disc A alone at the whole band torque."""
    from topomod.model.evaluate import evaluate_stage
    from topomod.study.nominal.reducer import SPLIT_PROFILE_SIZE_UM, split_records
    from topomod.study.studyfile.schema import load_study

    study = load_study(SEED, ["options.clearance_model=consistent"])
    table = split_records(study)["two_disc_split"]
    assert list(table.disc_b_profile_size_um) == list(SPLIT_PROFILE_SIZE_UM)
    assert table.share_disc_a_cw.iloc[0] == pytest.approx(0.5, rel=1e-9)
    assert np.all(np.diff(table.share_disc_a_cw) >= 0) and table.share_disc_a_cw.iloc[-1] == 1.0
    alone = evaluate_stage(study.gear, study.material, study.modification, disc_torque=230e3,
                           band_torque=0.03 * 418.18e3, clearance_model="consistent")
    assert table.unit_lost_motion_arcmin.iloc[-1] == pytest.approx(float(alone.lost_motion) * ARCMIN, rel=1e-9)


def test_computed_split_is_applied_when_the_study_is_read():
    """Every command reads the resolved load case (load_study), the document keeps the file's values; "fixed"
    leaves the load case as the file gives it."""
    from topomod.model.stage import stage_arguments
    from topomod.study.studyfile.schema import load_study

    fixed = load_study(SEED)
    assert (fixed.load.disc_torque, fixed.load.disc_share) == (230e3, 0.55)
    study = load_study(SEED, ["load.torque_split=computed"])
    assert study.load.disc_share == pytest.approx(0.5, rel=1e-9)
    assert study.load.disc_torque == pytest.approx(0.5 * 230e3 / 0.55, rel=1e-9)
    assert study.load.output_torque == pytest.approx(230e3 / 0.55, rel=1e-12)
    assert study.document["load"]["disc_torque_Nm"] == 230.0 and study.document["load"]["disc_share"] == 0.55
    # the Monte Carlo's stage call reads it: the band torque at the computed share
    assert stage_arguments(study.load, study.options)["band_torque"] == pytest.approx(0.03 * 418.18e3 * 0.5,
                                                                                      rel=1e-9)
