"""Tests of study/tolerance/errors.py: the relief's errors from uniform draws (ToleranceModel.errors).

Uniform tolerances have a hand-written inverse CDF, nominal + low + u (high - low), which is the oracle here; it
shares no code with the model's Tolerance.ppf.  A working segment draws its start and end from two columns.
"""

from __future__ import annotations

import math

import numpy as np

from topomod.study.studyfile.schema import load_study_text
from topomod.study.tolerance.errors import RELIEF_ERRORS

STUDY = """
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
working_segment_deg = [30.0, 135.0]
root_clearance_mm = 0.04
tip_clearance_mm = 0.03
exponent_per_rad = 7.0
[load]
disc_torque_Nm = 230.0
rated_output_torque_Nm = 418.18
[tolerances.root_clearance]
distribution = "uniform"
min_um = -2.0
max_um = 4.0
[tolerances.working_segment]
distribution = "uniform"
min_deg = -1.0
max_deg = 1.0
[tolerances.exponent]
distribution = "uniform"
min_per_rad = -0.5
max_per_rad = 0.5
"""


def test_each_drawn_relief_error_adds_to_its_field_and_the_others_stay():
    study = load_study_text(STUDY)
    model = study.tolerances
    layout = model.layout
    assert [name for name in layout] == ["root_clearance", "working_segment", "exponent"]
    u = np.array([[0.0, 0.5, 0.25, 1.0], [0.5, 0.0, 1.0, 0.75]])
    _, mod, clearance = model.errors(u, study)
    relief = mod.relief
    np.testing.assert_allclose(relief.root_clearance, 0.04 + 1e-3 * (-2.0 + 6.0 * u[:, 0]), rtol=0, atol=1e-15)
    start, end = relief.working_segment
    np.testing.assert_allclose(start, math.radians(30.0) + np.radians(-1.0 + 2.0 * u[:, 1]), rtol=0, atol=1e-15)
    np.testing.assert_allclose(end, math.radians(135.0) + np.radians(-1.0 + 2.0 * u[:, 2]), rtol=0, atol=1e-15)
    np.testing.assert_allclose(relief.exponent, 7.0 + (-0.5 + u[:, 3]), rtol=0, atol=1e-14)
    assert float(relief.tip_clearance) == 0.03 and relief.fit == study.modification.relief.fit  # not drawn
    assert float(mod.rotation) == 2.3e-4 and np.all(clearance == 0.0)
    assert set(layout) <= set(RELIEF_ERRORS)


def test_profile_size_per_tooth_draws_one_size_per_tooth_and_spreads_the_phases():
    """``[tolerances.profile_size] per = "tooth"``: z_c columns of draws, each tooth's size from its own (the
    uniform inverse CDF by hand), as Deviations.profile_size (S, z_c); the stage then repeats only every disc
    pass (ToleranceModel.per_tooth), as with tooth pitch.  The default stays one size for the disc."""
    tol = "[tolerances.profile_size]\ndistribution = \"uniform\"\nmin_um = -3.0\nmax_um = 1.0\n"
    common = load_study_text(STUDY + tol).tolerances
    model = load_study_text(STUDY + tol + "per = \"tooth\"\n").tolerances
    assert common.layout["profile_size"] == slice(4, 5) and not common.per_tooth
    assert model.layout["profile_size"] == slice(4, 4 + 39) and model.per_tooth
    study = load_study_text(STUDY + tol + "per = \"tooth\"\n")
    u = np.random.default_rng(3).random((2, model.dimension))
    dev, _, _ = model.errors(u, study)
    assert dev.profile_size.shape == (2, 39)
    np.testing.assert_allclose(dev.profile_size, 1e-3 * (-3.0 + 4.0 * u[:, 4:43]), rtol=0, atol=1e-15)
