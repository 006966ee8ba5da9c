"""Tests of inference/parameters.py (and the relief errors of study/tolerance/errors.py): the relief's parameters
are found by their scope, not by retyped lists (issue 7, item 4).

The oracles are the lists that were retyped, as they stood in main at 164681f (inference/posterior.py,
inference/fit.py, study/studyfile/asground.py ``_FIELDS``, study/studyfile/tolerances.py), and the model's
dataclasses themselves.
"""

from __future__ import annotations

import dataclasses

from topomod.inference.parameters import MODIFICATION_FIELDS, MODIFICATION_PARAMETERS, PARAMETERS, RELIEF_PARAMETERS
from topomod.model.params import Modification, Relief
from topomod.study.studyfile.asground import modification_parameters
from topomod.study.studyfile.schema import load_study_text
from topomod.study.tolerance.errors import ERRORS, RELIEF_ERRORS

FORWARD = """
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
[load]
disc_torque_Nm = 230.0
rated_output_torque_Nm = 418.18
"""
RELIEF = """
[modification.relief]
root_clearance_mm = 0.04
tip_clearance_mm = 0.04
exponent_per_rad = 7.0710678
"""


def test_the_derived_lists_are_the_ones_that_were_retyped():
    assert RELIEF_PARAMETERS == ("root_clearance_mm", "tip_clearance_mm", "exponent_per_rad")
    assert MODIFICATION_PARAMETERS == ("rotation_rad", *RELIEF_PARAMETERS)
    assert MODIFICATION_FIELDS == {"rotation_rad": "rotation", "root_clearance_mm": "root_clearance",
                                   "tip_clearance_mm": "tip_clearance", "exponent_per_rad": "exponent"}
    assert RELIEF_ERRORS == ("root_clearance", "tip_clearance", "exponent", "working_segment")


def test_every_field_is_a_field_of_the_model_and_every_scale_is_one():
    relief = {f.name for f in dataclasses.fields(Relief)}
    modification = {f.name for f in dataclasses.fields(Modification)}
    assert {MODIFICATION_FIELDS[n] for n in RELIEF_PARAMETERS} <= relief
    assert MODIFICATION_FIELDS["rotation_rad"] in modification
    assert all(PARAMETERS[n][0] == 1.0 for n in MODIFICATION_PARAMETERS)  # posterior values are field values
    assert set(RELIEF_ERRORS) == relief & set(ERRORS)  # the relief's shape name 'fit' is not an error


def test_the_as_ground_parameters_follow_the_relief():
    assert modification_parameters(load_study_text(FORWARD).modification) == ("rotation_rad",)
    assert modification_parameters(load_study_text(FORWARD + RELIEF).modification) == MODIFICATION_PARAMETERS
