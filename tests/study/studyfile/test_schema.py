"""Tests of study/schema.py: the seed study, every bad-input message, the --set overrides.

Files are located from this file and written to tmp_path, never the working directory.
"""

from __future__ import annotations

import hashlib
import math
import re
import tomllib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from topomod.model.clearance import CLEARANCE_MODELS
from topomod.model.errors import ModelInputError
from topomod.study.studyfile.schema import (SCHEMA, StudyError, apply_overrides, load_study, load_study_text,
                          parse_override)

SEED = Path(__file__).resolve().parents[3] / "study" / "seed.toml"
FULL_SEED_TEXT = SEED.read_text(encoding="utf-8")
# The forward-model part of the seed (issue 2): without the tolerance study and the crank circle
# radius it needs, so that every key below is unique and the crank-radius rule can be exercised.
SEED_TEXT = re.sub(r"^crank_circle_radius_mm = .*\n", "", FULL_SEED_TEXT.split("\n# ----")[0] + "\n", flags=re.M)


def edit(text: str, key: str, value: str | None) -> str:
    """Replace the line ``key = ...`` of the seed (keys are unique in it); None deletes it."""
    pattern = re.compile(rf"^{re.escape(key)} = .*$", re.M)
    assert len(pattern.findall(text)) == 1, key
    return pattern.sub("" if value is None else f"{key} = {value}", text)


def add(text: str, table: str, line: str) -> str:
    """Insert a line right after the header of ``[table]``."""
    header = f"[{table}]\n"
    assert header in text, table
    return text.replace(header, header + line + "\n", 1)


def drop_table(text: str, table: str, following: str) -> str:
    """Remove ``[table]`` up to the header of ``[following]``."""
    return text[:text.index(f"[{table}]\n")] + text[text.index(f"[{following}]\n"):]


def drop_relief(text: str) -> str:
    return drop_table(text, "modification.relief", "load")


def error(text: str, overrides=()) -> str:
    """The message of the StudyError raised by loading ``text`` as seed.toml."""
    with pytest.raises(StudyError) as info:
        load_study_text(text, name="seed", overrides=overrides, base=SEED.parent)
    message = str(info.value)
    assert "\n" not in message
    return message


def test_seed_loads_in_internal_units():
    study = load_study(SEED)
    assert study.name == "seed" and study.path == SEED
    assert study.title == "Seed gear: topological modification (corrected model)"
    assert study.source_sha256 == hashlib.sha256(SEED.read_bytes()).hexdigest()
    assert study.document == tomllib.loads(FULL_SEED_TEXT)
    assert study.overrides == ()
    gear = study.gear
    assert (gear.pins, gear.teeth) == (40, 39)
    assert float(gear.pin_circle_radius) == 114.5 and float(gear.pin_radius) == 5.0
    assert float(gear.eccentricity) == 2.2 and float(gear.face_width) == 10.0
    assert gear.k1_definition == "a*zp/rp"
    assert float(gear.k1) == pytest.approx(0.768559, abs=5e-7)  # SPEC section 0
    assert float(study.material.youngs_modulus) == 2.06e5 and float(study.material.poisson_ratio) == 0.3
    mod = study.modification
    assert study.rotation_key == "rotation_side_clearance_mm" and study.rotation_value == 0.02
    assert float(mod.rotation) == pytest.approx(0.02 / 85.8, rel=1e-12)
    assert float(mod.rotation) == pytest.approx(2.331e-4, rel=1e-3)  # SPEC section 4, E6
    assert float(mod.equidistant) == 0.0 and float(mod.shift) == 0.0
    relief = mod.relief
    assert [float(p) for p in relief.working_segment] == pytest.approx([math.pi / 6, 3 * math.pi / 4], rel=1e-15)
    assert float(relief.root_clearance) == 0.04 and float(relief.tip_clearance) == 0.04
    assert float(relief.exponent) == pytest.approx(5 * math.sqrt(2), abs=1e-7)
    assert relief.fit == "lsq"
    load = study.load
    assert load.disc_torque == 230000.0
    assert load.rated_output_torque == pytest.approx(418180.0)
    assert load.disc_share == 0.55
    assert load.crank_bearing_clearance == 0.0 and load.crank_circle_radius == 55.0  # assumed, for the tolerance
    assert [t.name for t in study.tolerances.tolerances][:3] == ["pin_radius", "pin_radial_position",
                                                                 "pin_angular_position"]
    assert study.monte_carlo.clearance_model == "exact" and study.allocation.target == 0.05
    assert {r.output for r in study.requirements} == {"backlash_arcmin", "lost_motion_arcmin", "teeth_in_contact",
                                                      "max_contact_stress_MPa"}
    opts = study.options
    assert (opts.clearance_model, opts.hertz, opts.approach, opts.k1) == ("exact", "corrected", "puttock-thwaite", "a*zp/rp")
    assert opts.lost_motion_band == 0.03


def test_defaults_of_a_minimal_study():
    text = drop_relief(SEED_TEXT)
    text = text[:text.index("[options]")]
    for key in ("equidistant_mm", "shift_mm", "disc_share", "crank_bearing_clearance_mm"):
        text = edit(text, key, None)
    study = load_study_text(text)
    assert study.name == "study" and study.path is None
    assert study.source_sha256 == hashlib.sha256(text.encode()).hexdigest()
    assert study.modification.relief is None
    assert study.load.disc_share == 0.55 and study.options.lost_motion_band == 0.03
    assert study.options.clearance_model == next(iter(CLEARANCE_MODELS))
    assert study.options.k1 == "a*zp/rp"
    assert study.monte_carlo.clearance_model == "exact"  # the Monte Carlo's default too (issue 8 item 3)


def test_relief_defaults():
    text = edit(edit(SEED_TEXT, "working_segment_deg", None), "fit", None)
    relief = load_study_text(text).modification.relief
    assert [float(p) for p in relief.working_segment] == pytest.approx([math.radians(30), math.radians(135)])
    assert relief.fit == "lsq"


def test_file_errors(tmp_path):
    bad = tmp_path / "seed.toml"
    bad.write_text(edit(SEED_TEXT, "pins", "= 40"))
    line = SEED_TEXT.splitlines().index("pins = 40") + 1
    with pytest.raises(StudyError, match=rf"TOML syntax error in seed\.toml.*line {line}\b"):
        load_study(bad)
    with pytest.raises(StudyError, match="cannot read study file"):
        load_study(tmp_path / "missing.toml")
    assert issubclass(StudyError, ModelInputError)


@pytest.mark.parametrize(("key", "value", "expected"), [
    # key, value written in the file, substrings of the message
    ("pins", "40.0", ["[gear] pins = 40.0", "wrong type", "an integer"]),
    ("pins", "true", ["pins = true", "wrong type (bool)", "an integer"]),
    ("pin_radius_mm", "true", ["[gear] pin_radius_mm = true", "wrong type (bool)", "a number"]),
    ("pin_radius_mm", '"5"', ['pin_radius_mm = "5"', "wrong type (str)", "a number, > 0"]),
    ("pin_radius_mm", "inf", ["pin_radius_mm = inf", "not finite"]),
    ("face_width_mm", "nan", ["face_width_mm = nan", "not finite"]),
    ("pin_radius_mm", "0", ["pin_radius_mm = 0", "out of range", "allowed: > 0"]),
    ("face_width_mm", "-10", ["[gear] face_width_mm = -10", "allowed: > 0"]),
    ("youngs_modulus_MPa", "0", ["[material] youngs_modulus_MPa = 0", "> 0"]),
    ("teeth", "38", ["[gear]", "teeth = 38", "pins - 1 = 39"]),
    ("eccentricity_mm", "3.0", ["[gear]", "K1 (eccentricity_mm*pins/pin_circle_radius_mm) = 1.04", "0 < K1 < 1"]),
    ("eccentricity_mm", "2.8", ["[gear]", "pin_radius_mm = 5.0", "undercuts", "|rho0|min = 2.9"]),
    ("pin_radius_mm", "9", ["[gear]", "pin_radius_mm = 9.0", "overlap", "< r_p*sin(pi/z_p) = 8.98"]),
    ("poisson_ratio", "0.6", ["[material]", "poisson_ratio = 0.6", "0 <= nu < 0.5"]),
    ("working_segment_deg", "[0, 135]", ["[modification.relief] working_segment_deg = [0, 135]",
                                         "0 < start < end < 180"]),
    ("working_segment_deg", "[30, 180]", ["working_segment_deg = [30, 180]", "out of range"]),
    ("working_segment_deg", "[135, 30]", ["working_segment_deg = [135, 30]", "not increasing"]),
    ("working_segment_deg", "[30]", ["working_segment_deg = [30]", "wrong type", "two angles"]),
    ("working_segment_deg", "30", ["working_segment_deg = 30", "wrong type"]),
    ("root_clearance_mm", "-0.01", ["[modification.relief] root_clearance_mm = -0.01", "allowed: >= 0"]),
    ("tip_clearance_mm", "-1", ["tip_clearance_mm = -1", ">= 0"]),
    ("exponent_per_rad", "0", ["exponent_per_rad = 0", "> 0"]),
    ("exponent_per_rad", "500", ["exponent_per_rad = 500.0", "0.001 <= kappa <= 200"]),
    ("fit", '"spline"', ['[modification.relief] fit = "spline"', '"lsq", "endpoints", "continuous"']),
    ("rotation_side_clearance_mm", "-0.02", ["rotation_side_clearance_mm = -0.02", ">= 0"]),
    ("rotation_side_clearance_mm", "5", ["[modification]", "rotation_side_clearance_mm / r'_c", "< 0.02 rad"]),
    ("equidistant_mm", "2", ["[modification]", "equidistant_mm = 2.0", "|value| < 1 mm"]),
    ("disc_torque_Nm", "0", ["[load] disc_torque_Nm = 0", "allowed: > 0"]),
    ("rated_output_torque_Nm", "-418", ["rated_output_torque_Nm = -418", "> 0"]),
    ("disc_share", "1.5", ["[load] disc_share = 1.5", "0 < disc_share <= 1"]),
    ("crank_bearing_clearance_mm", "-0.001", ["crank_bearing_clearance_mm = -0.001", ">= 0"]),
    ("crank_bearing_clearance_mm", "0.005", ["missing key [load] crank_circle_radius_mm",
                                             "crank_bearing_clearance_mm = 0.005", "> 0"]),
    ("clearance_model", '"papr"', ['[options] clearance_model = "papr"', "not known",
                                   '"exact", "consistent", "paper"', 'did you mean "paper"?']),
    ("hertz", '"old"', ['hertz = "old"', '"corrected", "seed"']),
    ("approach", '"hertz"', ['approach = "hertz"', '"puttock-thwaite", "johnson"']),
    ("k1", '"a*z/r"', ['k1 = "a*z/r"', '"a*zp/rp", "a*zc/rp"']),
    ("k1", "1", ["k1 = 1", "wrong type (int)", '"a*zp/rp"']),
    ("lost_motion_band", "1", ["[options] lost_motion_band = 1", "0 < lost_motion_band < 1"]),
    ("title", "3", ["[study] title = 3", "a string"]),
])
def test_bad_value(key, value, expected):
    message = error(edit(SEED_TEXT, key, value))
    for part in expected + ["in <seed>"]:
        assert part in message, (part, message)


def test_unknown_key_suggests_nearest(tmp_path):
    bad = tmp_path / "seed.toml"
    bad.write_text(SEED_TEXT.replace("pin_radius_mm", "pin_radus_mm"))
    with pytest.raises(StudyError) as info:
        load_study(bad)
    assert str(info.value) == "unknown key [gear] pin_radus_mm in seed.toml; did you mean pin_radius_mm?"
    assert "allowed: " in error(add(SEED_TEXT, "load", "zzz = 1"))


def test_unknown_and_malformed_tables():
    assert "unknown table [gaer] in <seed>; did you mean [gear]?" in error(SEED_TEXT + "\n[gaer]\nx = 1\n")
    assert "unknown table [tolerance] in <seed>; did you mean [tolerances]?" in error(
        SEED_TEXT + "\n[tolerance]\nx = 1\n")
    assert "unknown error [tolerances.x]" in error(SEED_TEXT + "\n[tolerances.x]\ntolerance_um = 1\n")
    assert "unknown table [modification.extra]" in error(SEED_TEXT + "\n[modification.extra]\nx = 1\n")
    assert "[gear] in <seed> must be a table, got 5" in error("gear = 5\n" + drop_table(SEED_TEXT, "gear", "material"))


def test_missing_keys_and_tables():
    assert "missing key [gear] pins in <seed>; required: an integer" in error(edit(SEED_TEXT, "pins", None))
    message = error(edit(SEED_TEXT, "tip_clearance_mm", None))
    assert "missing key [modification.relief] tip_clearance_mm" in message and ">= 0" in message
    message = error(SEED_TEXT.replace("[material]", "[materials]"))
    assert "unknown table [materials]" in message and "did you mean [material]?" in message
    text = drop_table(SEED_TEXT, "material", "modification")
    assert "missing key [material] youngs_modulus_MPa" in error(text)


def test_pin_and_disc_materials():
    """[material]: the single material is the default of both parts; pin_* and disc_* give a part its own
    constants (issue 12, item 7); the single-material seed keeps its compliance exactly."""
    seed = load_study_text(SEED_TEXT, name="seed", base=SEED.parent).material
    assert float(seed.compliance) == 2.0 * (1.0 - 0.3**2) / 2.06e5
    alu = load_study_text(add(SEED_TEXT, "material", "disc_youngs_modulus_MPa = 7.0e4\ndisc_poisson_ratio = 0.33"),
                          name="seed", base=SEED.parent).material
    assert tuple(map(float, alu.part("pin"))) == (2.06e5, 0.3)
    assert tuple(map(float, alu.part("disc"))) == (7.0e4, 0.33)
    parts = "\n".join(["[material]", "pin_youngs_modulus_MPa = 2.06e5", "pin_poisson_ratio = 0.3",
                       "disc_youngs_modulus_MPa = 7.0e4", "disc_poisson_ratio = 0.33", ""])
    only_parts = drop_table(SEED_TEXT, "material", "modification").replace("[modification]\n",
                                                                          parts + "[modification]\n", 1)
    assert float(load_study_text(only_parts, name="seed", base=SEED.parent).material.compliance) == \
        pytest.approx(0.91 / 2.06e5 + 0.8911 / 7.0e4, rel=1e-15)
    # a part constant that nothing gives: a missing key naming both ways to give it
    message = error(only_parts.replace("disc_poisson_ratio = 0.33\n", ""))
    assert "missing key [material] poisson_ratio" in message and "pin_poisson_ratio and disc_poisson_ratio" in message
    # a common constant neither part uses is refused, in the file's key names
    message = error(add(only_parts, "material", "youngs_modulus_MPa = 2.1e5"))
    assert "[material] youngs_modulus_MPa = 210000.0" in message and "used by neither part" in message
    assert "pin_youngs_modulus_MPa" in message
    message = error(SEED_TEXT, overrides=["material.disc_poisson_ratio=0.5"])
    assert "[material]" in message and "disc_poisson_ratio = 0.5" in message and "0 <= nu < 0.5" in message
    message = error(SEED_TEXT, overrides=["material.pin_youngs_modulus_MPa=0"])
    assert "[material] pin_youngs_modulus_MPa = 0" in message and "> 0" in message


def test_rotation_exactly_one():
    both = error(add(SEED_TEXT, "modification", "rotation_rad = 0.0002"))
    assert "[modification] rotation_rad or rotation_side_clearance_mm" in both
    assert "both given (rotation_rad = 0.0002, rotation_side_clearance_mm = 0.02)" in both
    assert "exactly one" in both
    neither = error(edit(SEED_TEXT, "rotation_side_clearance_mm", None))
    assert "rotation_rad or rotation_side_clearance_mm in <seed>: missing; allowed: exactly one" in neither
    assert "rotation_rad = -0.001" in error(edit(SEED_TEXT, "rotation_side_clearance_mm", None).replace(
        "[modification]\n", "[modification]\nrotation_rad = -0.001\n"))


def test_rotation_rad_and_crank_radius():
    text = edit(SEED_TEXT, "rotation_side_clearance_mm", "0.0")
    study = load_study_text(edit(text, "rotation_side_clearance_mm", None).replace(
        "[modification]\n", "[modification]\nrotation_rad = 0.005\n"))
    assert study.rotation_key == "rotation_rad" and float(study.modification.rotation) == 0.005
    text = add(edit(SEED_TEXT, "crank_bearing_clearance_mm", "0.005"), "load", "crank_circle_radius_mm = 60")
    load = load_study_text(text).load
    assert load.crank_bearing_clearance == 0.005 and load.crank_circle_radius == 60.0


# -- overrides ------------------------------------------------------------------------------

@pytest.mark.parametrize(("text", "path", "value"), [
    ("options.clearance_model=paper", ("options", "clearance_model"), "paper"),
    ('options.clearance_model="paper"', ("options", "clearance_model"), "paper"),
    ("options.k1=a*zc/rp", ("options", "k1"), "a*zc/rp"),
    ("study.title = New title", ("study", "title"), "New title"),
    ("modification.relief.exponent_per_rad=7", ("modification", "relief", "exponent_per_rad"), 7),
    ("modification.relief.exponent_per_rad=7.5", ("modification", "relief", "exponent_per_rad"), 7.5),
    ("modification.relief.working_segment_deg=[30, 120]", ("modification", "relief", "working_segment_deg"), [30, 120]),
    ("load.disc_share=true", ("load", "disc_share"), True),
])
def test_parse_override(text, path, value):
    got_path, got = parse_override(text)
    assert got_path == path and got == value and type(got) is type(value)


@pytest.mark.parametrize(("text", "expected"), [
    ("gear.pin_radius_mm=inf", ["[gear] pin_radius_mm = inf", "not finite"]),
    ("gear.pin_radius_mm=-inf", ["not finite"]),
    ("options.lost_motion_band=nan", ["lost_motion_band = nan", "0 < lost_motion_band < 1"]),
    ("modification.relief.working_segment_deg=[30, inf]", ["not finite"]),
    ("gear.pin_radus_mm=5", ["unknown override path gear.pin_radus_mm", "did you mean gear.pin_radius_mm?"]),
    ("relief.fit=lsq", ["unknown override path relief.fit", "did you mean modification.relief.fit?"]),
    ("gear=5", ["unknown override path gear"]),
    ("gear.pins", ["must read section.key=value"]),
    ("gear.pins=", ["has no value"]),
])
def test_parse_override_refuses(text, expected):
    with pytest.raises(StudyError) as info:
        parse_override(text)
    for part in expected:
        assert part in str(info.value), (part, str(info.value))


def test_overrides_recorded_and_applied():
    sets = ["options.clearance_model=paper", "modification.relief.exponent_per_rad=7", "gear.face_width_mm=12"]
    study = load_study(SEED, overrides=sets)
    assert study.overrides == tuple(sets)
    assert study.options.clearance_model == "paper"
    assert float(study.modification.relief.exponent) == 7.0 and float(study.gear.face_width) == 12.0
    assert study.document["options"]["clearance_model"] == "paper"
    assert study.document["modification"]["relief"]["exponent_per_rad"] == 7
    assert study.source_sha256 == hashlib.sha256(SEED.read_bytes()).hexdigest()
    study = load_study(SEED, overrides=["options.k1=a*zc/rp"])
    assert study.gear.k1_definition == "a*zc/rp" and float(study.gear.k1) == pytest.approx(2.2 * 39 / 114.5)


def test_override_errors_name_the_override():
    message = error(SEED_TEXT, ["load.disc_share=true"])
    assert "[load] disc_share = true" in message and "--set load.disc_share=true" in message
    assert "a number" in message
    assert 'clearance_model = "papr"' in error(SEED_TEXT, ["options.clearance_model=papr"])


def test_rotation_key_swap():
    study = load_study(SEED, overrides=["modification.rotation_rad=0.0002"])
    assert study.rotation_key == "rotation_rad" and study.rotation_value == 0.0002
    assert "rotation_side_clearance_mm" not in study.document["modification"]
    back = load_study(SEED, overrides=["modification.rotation_rad=0.0002", "modification.rotation_side_clearance_mm=0.01"])
    assert back.rotation_key == "rotation_side_clearance_mm"
    assert float(back.modification.rotation) == pytest.approx(0.01 / 85.8)


def test_override_creates_relief_table():
    text = drop_relief(SEED_TEXT)
    assert load_study_text(text).modification.relief is None
    message = error(text, ["modification.relief.exponent_per_rad=7"])
    assert "missing key [modification.relief] root_clearance_mm" in message
    sets = ["modification.relief.exponent_per_rad=7", "modification.relief.root_clearance_mm=0.03",
            "modification.relief.tip_clearance_mm=0.05"]
    relief = load_study_text(text, overrides=sets).modification.relief
    assert float(relief.exponent) == 7.0 and float(relief.tip_clearance) == 0.05
    assert [float(p) for p in relief.working_segment] == pytest.approx([math.radians(30), math.radians(135)])


def test_apply_overrides_leaves_input_alone():
    document = tomllib.loads(SEED_TEXT)
    new = apply_overrides(document, ["gear.pins=41", (("gear", "teeth"), 40)])
    assert (new["gear"]["pins"], new["gear"]["teeth"]) == (41, 40)
    assert document == tomllib.loads(SEED_TEXT)
    with pytest.raises(StudyError, match=r"\[modification\] is not a table"):
        apply_overrides({"modification": 3}, ["modification.relief.fit=lsq"])


def test_option_names_are_the_registry_names():
    """The study file offers exactly the clearance models the model has, the first as the default (the names
    live in model/stage.py so that loading a study does not import the exact geometry)."""
    assert tuple(SCHEMA["options"].key("clearance_model").choices) == tuple(CLEARANCE_MODELS)
    assert load_study(SEED).options.clearance_model == next(iter(CLEARANCE_MODELS))
    for name in CLEARANCE_MODELS:
        assert load_study(SEED, overrides=[f"options.clearance_model={name}"]).options.clearance_model == name
    assert all(f'"{name}"' in error(SEED_TEXT, ["options.clearance_model=nope"]) for name in CLEARANCE_MODELS)


def test_every_schema_key_is_settable():
    for path, table in SCHEMA.items():
        for key in table.keys:
            assert parse_override(f"{path}.{key.name}=1")[0] == (*path.split("."), key.name)


@settings(max_examples=60, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False))
def test_float_override_round_trips(value):
    assert parse_override(f"modification.shift_mm={value!r}") == (("modification", "shift_mm"), value)


@settings(max_examples=40, deadline=None)
@given(st.floats(min_value=1e-3, max_value=1e6) | st.integers(min_value=1, max_value=10**6))
def test_torque_override_converts_to_n_mm(value):
    study = load_study(SEED, overrides=[f"load.disc_torque_Nm={value!r}"])
    assert study.load.disc_torque == pytest.approx(float(value) * 1e3, rel=1e-15)
    assert study.document["load"]["disc_torque_Nm"] == value
