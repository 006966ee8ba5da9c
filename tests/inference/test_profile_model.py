"""The profile observation model against the independent tooth-outline oracle (issue 9, items 1-2).

The oracle, tests/oracles/tooth_outline.py (see its README.md), shares no code with the project: a
dense polyline of the closed, modified tooth outline (both flanks, the tip cut, the root segment and the
relief steps, alignment and offset applied) intersected with each point's normal line, refined on the
exact flank formulas.  Its own accuracy is about 1e-13 mm (README "Measured accuracy"), so the
tolerance of 0.01 um = 1e-5 mm asked by the issue measures the model alone.

Points: every 0.5 deg from 0 to 180 deg, plus points clustered geometrically near the root, around both
relief steps (which the rotation slides by about 0.3-0.6 deg) and within 2 deg of the tip, on both
flanks of several teeth.  Designs: the seed (study/seed.toml, mounted as in data/profile_seed.csv), a
rotation of 5e-4 rad, no relief (with an equidistant and a shift), and unequal root and tip clearances
with a non-nominal exponent and working segment under the endpoints, continuous and lsq fits.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from topomod.inference.profile_model import profile_deviation
from topomod.inference.simulate import simulate_profile
from topomod.model.params import Gear, Modification, Relief
from topomod.study.identification import design_of
from topomod.study.studyfile.schema import load_study

ROOT = Path(__file__).resolve().parents[2]
TOL = 1e-5  # 0.01 um [mm], issue 9


def _oracle():
    name = "topomod_oracle_tooth_outline"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, ROOT / "tests" / "oracles" / "tooth_outline.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


GEAR_KW = dict(pins=40, teeth=39, pin_circle_radius=114.5, pin_radius=5.0, eccentricity=2.2)
GEAR = Gear(**GEAR_KW, face_width=10.0)
SEED_ROTATION = 0.02 / (2.2 * 39)  # 0.02 mm side clearance at r'_c (SPEC section 4): 2.331e-4 rad
SEED_MOUNT = dict(alignment=7.2722e-5, offset_x=0.003, offset_y=-0.002)

# design name: rotation [rad], equidistant, shift [mm], relief (oracle form) or None, mounting, teeth
SEED_RELIEF = dict(phi1=math.radians(30.0), phi2=math.radians(135.0), mu1=0.04, mu2=0.04, kappa=7.0710678,
                   fit="lsq")
OTHER_RELIEF = dict(phi1=math.radians(25.0), phi2=math.radians(140.0), mu1=0.032, mu2=0.047, kappa=6.2)
OTHER_MOUNT = dict(alignment=-4.0e-5, offset_x=-0.002, offset_y=0.004)
DESIGNS = {
    "seed": (SEED_ROTATION, 0.0, 0.0, SEED_RELIEF, SEED_MOUNT, (1, 14, 39)),
    "rotation 5e-4": (5e-4, 0.0, 0.0, SEED_RELIEF, SEED_MOUNT, (1, 27)),
    "no relief": (SEED_ROTATION, 0.002, -0.001, None, OTHER_MOUNT, (2, 20)),
    "unequal, endpoints": (3e-4, 0.0, 0.0, OTHER_RELIEF | {"fit": "endpoints"}, OTHER_MOUNT, (1, 33)),
    "unequal, continuous": (3e-4, 0.0, 0.0, OTHER_RELIEF | {"fit": "continuous"}, OTHER_MOUNT, (5, 39)),
    "unequal, lsq": (3e-4, 0.0, 0.0, OTHER_RELIEF | {"fit": "lsq"}, OTHER_MOUNT, (12,)),
}


def _modification(rotation, equidistant, shift, relief):
    if relief is None:
        return Modification(rotation=rotation, equidistant=equidistant, shift=shift)
    return Modification(rotation=rotation, equidistant=equidistant, shift=shift,
                        relief=Relief(working_segment=(relief["phi1"], relief["phi2"]),
                                      root_clearance=relief["mu1"], tip_clearance=relief["mu2"],
                                      exponent=relief["kappa"], fit=relief["fit"]))


def _phi(relief):
    """Mesh angles [rad]: every 0.5 deg, and clusters at the root, around the steps and at the tip."""
    deg = [np.arange(0.0, 180.0 + 1e-9, 0.5), np.geomspace(1e-4, 1.0, 25), 180.0 - np.geomspace(1e-4, 2.0, 40),
           np.linspace(178.0, 180.0, 21)]
    if relief is not None:
        for limit in (relief["phi1"], relief["phi2"]):
            step = math.degrees(limit)
            deg += [step + np.linspace(-1.0, 1.0, 81), step + np.geomspace(1e-4, 1.0, 12),
                    step - np.geomspace(1e-4, 1.0, 12)]
    return np.radians(np.unique(np.clip(np.concatenate(deg), 0.0, 180.0)))


def _points(teeth, relief):
    phi = _phi(relief)
    tooth = np.repeat(np.asarray(teeth), 2 * phi.size)
    flank = np.tile(np.repeat([1, -1], phi.size), len(teeth))
    return tooth, flank, np.tile(phi, 2 * len(teeth))


_CACHE: dict = {}


def _reference(name):
    """Oracle deviations of a design at its points (computed once per session)."""
    if name not in _CACHE:
        rotation, equidistant, shift, relief, mount, teeth = DESIGNS[name]
        tooth, flank, phi = _points(teeth, relief)
        ref = _oracle().deviation(tooth, flank, phi, **GEAR_KW, rotation=rotation, equidistant=equidistant,
                                  shift=shift, relief=relief, **mount)
        _CACHE[name] = (tooth, flank, phi, ref)
    return _CACHE[name]


@pytest.mark.parametrize("name", list(DESIGNS))
def test_deviation_matches_the_oracle_from_root_to_tip(name):
    rotation, equidistant, shift, relief, mount, teeth = DESIGNS[name]
    tooth, flank, phi, ref = _reference(name)
    assert np.all(np.isfinite(ref))  # the oracle finds the surface at every point
    model = profile_deviation(GEAR, _modification(rotation, equidistant, shift, relief), tooth, flank, phi, **mount)
    assert model.shape == phi.shape and np.all(np.isfinite(model))  # no point refused
    err = np.abs(model - ref)
    worst = int(np.argmax(err))
    assert err[worst] < TOL, (f"{name}: |model - oracle| = {err[worst] * 1e3:.3g} um at tooth {tooth[worst]}, "
                              f"flank {flank[worst]}, phi = {math.degrees(phi[worst]):.4f} deg")


def test_batch_rows_match_the_oracle():
    """Samples (S,) x points (n,): each row of one batched call equals the oracle of its own design."""
    names = ("seed", "rotation 5e-4")
    tooth, flank, phi, _ = _reference("seed")
    keep = np.isin(tooth, (1,))  # tooth 1 is in both designs' point sets
    refs = []
    for name in names:
        t2, f2, p2, r2 = _reference(name)
        sel = t2 == 1
        assert np.array_equal(p2[sel], phi[keep])
        refs.append(r2[sel])
    mod = _modification(np.array([SEED_ROTATION, 5e-4]), 0.0, 0.0, SEED_RELIEF)
    mount = {k: np.full(2, v) for k, v in SEED_MOUNT.items()}
    model = profile_deviation(GEAR, mod, tooth[keep], flank[keep], phi[keep], **mount)
    assert model.shape == (2, int(keep.sum()))
    assert np.max(np.abs(model - np.stack(refs))) < TOL


def test_the_old_tip_error_would_be_caught():
    """Near 167 deg the old model intersected the other flank's formula past its domain, with the relief
    clipped to the full tip clearance: a virtual surface.  Measured with the old model on main (77412f8),
    seed design mounted as above, tooth 1, left flank, 167.4 deg: -40.819 um.  The oracle gives about
    -13.6 um there (issue 9); the model must agree with the oracle, not with the virtual surface."""
    old_value = -40.819e-3
    tooth, flank, phi = np.array([1]), np.array([-1]), np.radians([167.4])
    ref = _oracle().deviation(tooth, flank, phi, **GEAR_KW, rotation=SEED_ROTATION, relief=SEED_RELIEF,
                              **SEED_MOUNT)[0]
    assert abs(ref - old_value) > 20e-3  # the tolerance of this file separates the two by a factor 2e3
    assert ref == pytest.approx(-13.58e-3, abs=0.01e-3)
    model = profile_deviation(GEAR, _modification(SEED_ROTATION, 0.0, 0.0, SEED_RELIEF), tooth, flank, phi,
                              **SEED_MOUNT)[0]
    assert abs(model - ref) < TOL


def test_simulate_without_noise_matches_the_oracle():
    """`topomod simulate --noise 0` on the seed study: every written value agrees with the oracle."""
    study = load_study(ROOT / "study" / "seed.toml")
    data, meta = simulate_profile(design_of(study), seed=3, name=study.name, noise_um=0.0, phi_min_deg=0.0,
                                  phi_max_deg=180.0)
    mod = study.modification
    relief = dict(phi1=float(mod.relief.working_segment[0]), phi2=float(mod.relief.working_segment[1]),
                  mu1=float(mod.relief.root_clearance), mu2=float(mod.relief.tip_clearance),
                  kappa=float(mod.relief.exponent), fit=mod.relief.fit)
    g = study.gear
    ref = _oracle().deviation(data.tooth, data.flank, data.phi, pins=g.pins, teeth=g.teeth,
                              pin_circle_radius=float(g.pin_circle_radius), pin_radius=float(g.pin_radius),
                              eccentricity=float(g.eccentricity), rotation=float(mod.rotation), relief=relief,
                              alignment=meta["truth_alignment_rad"], offset_x=meta["truth_offset_x_mm"],
                              offset_y=meta["truth_offset_y_mm"])
    assert np.max(np.abs(data.deviation - ref)) < TOL


@pytest.mark.parametrize("flank, phi", [(1, -1e-9), (-1, math.pi + 1e-9), (0, 1.0)])
def test_points_off_the_flank_are_refused(flank, phi):
    from topomod.model.errors import ModelInputError

    with pytest.raises(ModelInputError, match="phi|flank"):
        profile_deviation(GEAR, _modification(SEED_ROTATION, 0.0, 0.0, SEED_RELIEF), np.array([1]), np.array([flank]),
                          np.array([phi]))
