"""Tests of study/identification.py: the study's edge of the identification (issue 7, item 4).

The fingerprint that a fit records must keep its meaning when inference stopped reading the study:
``--modification-from`` (study/studyfile/asground.py) compares its table digests with the study's.  The expected
fingerprint below was printed by the code of main at 164681f, where ``posterior_fingerprint(study, posterior)`` read
the study document itself, for this study text, override and data file; the digests are sha256 of fixed inputs, so
they are the same on every machine.
"""

from __future__ import annotations

from topomod import __version__
from topomod.files import table_digest
from topomod.inference.fit import posterior_fingerprint
from topomod.inference.io import read_data
from topomod.inference.options import Design
from topomod.inference.posterior import OBSERVATION_MODEL_REVISION, build_posterior
from topomod.study.identification import RUN_KEYS, design_of, fit_source
from topomod.study.studyfile.schema import load_study_text

STUDY = '''
[study]
title = "fingerprint"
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
rotation_rad = 2.3e-4
[modification.relief]
root_clearance_mm = 0.04
tip_clearance_mm = 0.04
exponent_per_rad = 7.0710678
[load]
disc_torque_Nm = 230.0
rated_output_torque_Nm = 418.18
[inference]
walkers = 24
steps = 800
noise = "student-t"
[inference.priors]
rotation_rad = { uniform = [0.0, 5e-4] }
'''
CSV = "tooth,flank,phi_rad,deviation_um\n" + "".join(
    f"{t},{f},{p!r},{d:.6f}\n" for t in (1, 20) for f in ("right", "left") for p, d in
    ((0.5, -12.5), (0.9, -19.75), (1.3, -20.125), (1.7, -18.5), (2.1, -14.0)))

#: As printed by main at 164681f (the observation model's line is built from the version, as it was).
MAIN_FINGERPRINT = {
    "data file trace.csv": "sha256 ba4f0d511e0a0a35f991a31394a66c2bea5d1e7e997912d09cf6e80a5992623d",
    "noise model": "student-t (dof 4.0)",
    "prior of rotation_rad": "{\"uniform\": [0.0, 0.0005]}",
    "prior of root_clearance_mm": "{\"uniform\": [0.0, 0.1]}",
    "prior of tip_clearance_mm": "{\"uniform\": [0.0, 0.1]}",
    "prior of exponent_per_rad": "{\"uniform\": [1.0, 20.0]}",
    "prior of alignment_rad:trace": "{\"normal\": [0.0, 0.0005]}",
    "prior of offset_x_mm:trace": "{\"normal\": [0.0, 0.01]}",
    "prior of offset_y_mm:trace": "{\"normal\": [0.0, 0.01]}",
    "prior of noise_um:trace": "{\"halfnormal\": 1.0}",
    "parameters": "rotation_rad, root_clearance_mm, tip_clearance_mm, exponent_per_rad, alignment_rad:trace, "
                  "offset_x_mm:trace, offset_y_mm:trace, noise_um:trace",
    "study table [gear]": "sha256 5820d31846b9f0066933c762855d512232223023bcafe9af6b95fa390028e43a",
    "study table [material]": "sha256 bfaa17e0d8cf07d4d1f41d1a1725185b5f1364d26bd9e7bd591cdfdc0dac5769",
    "study table [modification]": "sha256 d9b0e44a6a55acab900152144b084b44a20f4a62c712ed3d5d9382c330c86fe9",
    "study table [load]": "sha256 4c837f3bff348dde34a81b7246d778b66cdf7cc9e91850c1bb78d44abe175686",
    "study table [inference]": "sha256 83390bd86c188222b25b833c0fbc59b74db628413a71ad9ebe3d76ad8e244961",
    "study table [options]": "sha256 087f58c9e78cf9184d7c594ee10228173c3c90d3d04174fdfdbd76b4a9872de4",
    "observation model": f"topomod {__version__}, revision {OBSERVATION_MODEL_REVISION}",
}


def _study(overrides=("options.hertz=seed",)):
    return load_study_text(STUDY, name="fp", overrides=list(overrides))


def test_the_fingerprint_of_a_study_is_the_one_main_recorded(tmp_path):
    (tmp_path / "trace.csv").write_text(CSV)
    study = _study()
    opts = study.inference
    post = build_posterior(design_of(study), [read_data(tmp_path / "trace.csv", gear=study.gear)],
                           priors=opts.priors, noise=opts.noise, dof=opts.student_dof)
    fingerprint = posterior_fingerprint(fit_source(study), post)
    assert fingerprint == MAIN_FINGERPRINT
    assert list(fingerprint) == list(MAIN_FINGERPRINT)  # the order a mismatch is reported in


def test_the_source_digests_what_the_posterior_depends_on():
    """The [study] text is left out, the run keys of [inference] do not count, every other key does."""
    base = fit_source(_study())
    assert base.name == "fp" and "study" not in base.tables
    assert base.tables["gear"] == table_digest(_study().document["gear"])
    steer = fit_source(_study(["options.hertz=seed", "inference.walkers=40", "inference.seed=3",
                               "inference.steps=10", "inference.map_starts=2", "study.title=other"]))
    assert steer.tables == base.tables and set(RUN_KEYS) >= {"walkers", "seed", "steps", "map_starts"}
    moved = fit_source(_study(["options.hertz=seed", "inference.noise=gaussian"]))
    assert moved.tables["inference"] != base.tables["inference"]
    assert {k: v for k, v in moved.tables.items() if k != "inference"} == \
        {k: v for k, v in base.tables.items() if k != "inference"}
    other = fit_source(_study(["options.hertz=seed", "gear.face_width_mm=12.0"]))
    assert other.tables["gear"] != base.tables["gear"]


def test_the_design_is_the_studys_model_objects():
    study = _study()
    design = design_of(study)
    assert isinstance(design, Design)
    assert (design.gear, design.material, design.modification, design.load, design.stage) == \
        (study.gear, study.material, study.modification, study.load, study.options)
