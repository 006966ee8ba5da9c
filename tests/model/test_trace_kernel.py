"""The compiled trace kernel against the numpy reference of topomod.model.trace (issue 8, item 2).

The kernel repeats the numpy steps per sample and point, so the two must agree to rounding: within
1e-9 mm on 10^4 random designs (gear, rotation, shift, equidistant, relief of every fit, working
segment, alignment and offsets all drawn), at points from root to tip on both flanks of random teeth.
Agreement with exact geometry that shares no code with either is tests/inference/test_profile_model.py
(the default engine is the kernel).
"""

from __future__ import annotations

import numpy as np
import pytest

from topomod.model.errors import GeometryError, ModelInputError
from topomod.model.params import Gear, Modification, Relief
from topomod.model.trace import normal_deviation

TOL = 1e-9  # mm
DESIGNS_PER_FIT = 3400  # x 3 fits + the designs without relief: > 10^4


def _points(rng, n, teeth):
    phi = np.concatenate([[0.0, np.pi, 1e-7, np.pi - 1e-7], rng.uniform(0.0, np.pi, n - 4)])
    return rng.integers(1, teeth + 1, n), rng.choice([-1, 1], n), phi


def _random_designs(rng, size, fit):
    gear = Gear(pins=40, teeth=39, pin_circle_radius=rng.uniform(114.4, 114.6, size),
                pin_radius=rng.uniform(4.98, 5.02, size), eccentricity=rng.uniform(2.19, 2.21, size), face_width=10.0)
    relief = None
    if fit is not None:
        phi1 = np.radians(rng.uniform(15.0, 45.0, size))
        relief = Relief(working_segment=(phi1, phi1 + np.radians(rng.uniform(60.0, 120.0, size))),
                        root_clearance=rng.uniform(0.0, 0.1, size), tip_clearance=rng.uniform(0.0, 0.1, size),
                        exponent=rng.uniform(1.0, 20.0, size), fit=fit)
    mod = Modification(rotation=rng.uniform(0.0, 1.5e-3, size), shift=rng.uniform(-0.01, 0.01, size),
                       equidistant=rng.uniform(-0.01, 0.01, size), relief=relief)
    mount = dict(alignment=rng.normal(0.0, 5e-4, size), offset_x=rng.normal(0.0, 0.01, size),
                 offset_y=rng.normal(0.0, 0.01, size))
    return gear, mod, mount


@pytest.mark.parametrize("fit", ["lsq", "endpoints", "continuous", None])
def test_kernel_equals_the_numpy_reference_on_random_designs(fit):
    rng = np.random.default_rng({"lsq": 1, "endpoints": 2, "continuous": 3, None: 4}[fit])
    size = DESIGNS_PER_FIT if fit is not None else 1000
    gear, mod, mount = _random_designs(rng, size, fit)
    tooth, flank, phi = _points(rng, 30, gear.teeth)
    with np.errstate(all="ignore"):
        reference = normal_deviation(gear, mod, tooth, flank, phi, **mount, engine="numpy")
    kernel = normal_deviation(gear, mod, tooth, flank, phi, **mount)
    assert kernel.shape == reference.shape == (size, phi.size)
    assert np.array_equal(np.isnan(kernel), np.isnan(reference))
    assert np.isfinite(reference).mean() > 0.999  # the comparison is not vacuous
    err = np.nanmax(np.abs(kernel - reference))
    assert err < TOL, err


def test_shared_design_with_batched_mounting_and_scalar_calls():
    """One design, alignments per sample (the kernel's design rows), and an unbatched call: shapes and values."""
    rng = np.random.default_rng(5)
    gear = Gear(pins=40, teeth=39, pin_circle_radius=114.5, pin_radius=5.0, eccentricity=2.2, face_width=10.0)
    mod = Modification(rotation=2.3e-4, relief=Relief(working_segment=(np.radians(30.0), np.radians(135.0)),
                                                      root_clearance=0.04, tip_clearance=0.04, exponent=7.07))
    tooth, flank, phi = _points(rng, 50, gear.teeth)
    alignment = rng.normal(0.0, 5e-4, 7)
    for kw in (dict(alignment=alignment), dict()):
        kernel = normal_deviation(gear, mod, tooth, flank, phi, **kw)
        reference = normal_deviation(gear, mod, tooth, flank, phi, **kw, engine="numpy")
        assert kernel.shape == reference.shape == ((7, 50) if kw else (50,))
        assert np.max(np.abs(kernel - reference)) < TOL


def test_kernel_refuses_what_the_reference_refuses():
    """A rotation past pi/z_c (possible only with more than 157 teeth: the modification refuses >= 0.02 rad)."""
    gear = Gear(pins=200, teeth=199, pin_circle_radius=114.5, pin_radius=0.8, eccentricity=0.4, face_width=10.0)
    too_far = Modification(rotation=np.array([2e-4, 0.0199]))
    for engine in ("compiled", "numpy"):
        with pytest.raises(GeometryError, match=r"first values \[0\.0199\]\) rad turns a flank past"):
            normal_deviation(gear, too_far, [1], [1], [1.0], engine=engine)
    with pytest.raises(ModelInputError, match="engine = 'fortran' is not known"):
        normal_deviation(gear, Modification(), [1], [1], [1.0], engine="fortran")
