"""A profile trace and a lost-motion test of the same disc fitted together (issue 9, item 6).

The profile fixes the mesh part (rotation, tip clearance); the lost-motion test's dead band then holds
2 u/R_k + b_o (crank play per side, other stage's backlash), and only that: fit.json and the report must say that
this combination is fixed by the data and its split only by the priors.  The lost-motion test is simulated with
crank play 0.6' and backlash 1.0' (2 and 2 prior sd of their half-normal priors, 0.3' and 0.5'): a dead band well
above zero, so that the priors' bound at 0 does not confine the parts (with the simulator's defaults, 0.15' and
0.25', the fixed total 0.55' and the bound >= 0 confine each part to [0, 0.55' / weight], and each part's
posterior sd drops to about 0.45 of its prior's although the data say nothing about the split).

One joint fit through the command line (fit.json), one profile-only and one lost-motion-only fit in process: about
50 + 15 + 15 s on the loaded 2-core machine, hence slow.  Seeds were fixed before the first run.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

import topomod.study.identification as fit_module
from topomod.inference.fit import PRIOR_ONLY_RATIO
from topomod.inference.identifiability import COMBINATION_RATIO
from topomod.inference.io import write_lost_motion_csv, write_profile_csv
from topomod.inference.simulate import simulate_lost_motion, simulate_profile
from topomod.study.cli import main
from topomod.study.report import inference as report_inference
from topomod.study.identification import design_of, fit_study
from topomod.study.studyfile.schema import load_study

ROOT = Path(__file__).resolve().parents[2]
FORWARD_TEXT = (ROOT / "study" / "seed.toml").read_text().split("\n# ----")[0] + "\n"
JOINT_INFERENCE = """
[inference]
walkers = 24
steps = 1500
seed = 3
map_starts = 1
check_every = 100
[inference.priors]
root_clearance_mm = { fixed = 0.04 }
exponent_per_rad = { fixed = 7.0710678 }
alignment_rad = { fixed = 0.0 }
offset_x_mm = { fixed = 0.0 }
offset_y_mm = { fixed = 0.0 }
"""
CRANK, BACKLASH = 0.6, 1.0  # arcmin, the simulated truth of the lost-motion test
MESH = ("rotation_rad", "tip_clearance_mm")


@pytest.fixture(scope="module")
def fits(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("joint")
    study_path = tmp / "joint.toml"
    study_path.write_text(FORWARD_TEXT + JOINT_INFERENCE)
    study = load_study(study_path)
    data, meta = simulate_profile(design_of(study), seed=21, name=study.name, teeth=(1, 20), points_per_flank=15,
                                  noise_um=0.5, alignment_arcsec=0.0, offset_x_um=0.0, offset_y_um=0.0)
    profile = tmp / "profile.csv"
    write_profile_csv(profile, data, {k: str(v) for k, v in meta.items()})
    data, meta = simulate_lost_motion(design_of(study), seed=22, name=study.name, points=41,
                                      crank_play_arcmin=CRANK, other_backlash_arcmin=BACKLASH)
    lost_motion = tmp / "lm.csv"
    write_lost_motion_csv(lost_motion, data, {k: str(v) for k, v in meta.items()})
    caught = []

    def keep(*args, **kwargs):
        caught.append(fit_study(*args, **kwargs))
        return caught[-1]

    with pytest.MonkeyPatch.context() as mp:  # the outcome behind fit.json, for the report's blocks
        mp.setattr(fit_module, "fit_study", keep)
        out = tmp / "fit"
        assert main(["fit", str(study_path), "--data", str(profile), "--data", str(lost_motion), "--out", str(out),
                     "--quiet"]) == 0
    joint = json.loads((out / "fit.json").read_text())
    alone = {"profile": fit_study(study, [profile], walkers=8, steps=1500, seed=4).record,
             "lost-motion": fit_study(study, [lost_motion], walkers=16, steps=1000, seed=5).record}
    return {"joint": joint, "outcome": caught[0], "study": study, **alone}


def _ess(record, name):
    """The effective sample size of a sampled parameter (the diagnostics follow the sampled names, as 'map')."""
    return float(record["diagnostics"]["ess"][list(record["map"]).index(name)])


def _sd_se(record, name):
    """The MCMC standard error of a posterior sd: sd / sqrt(2 ESS)."""
    return record["parameters"][name]["sd"] / math.sqrt(2.0 * _ess(record, name))


@pytest.mark.slow
def test_the_dead_band_combination_is_fixed_and_its_parts_are_left_to_the_priors(fits):
    """From fit.json of `topomod fit STUDY --data profile.csv --data lm.csv`: one combination of the crank play and
    the other stage's backlash, weights 2 : 1 (the dead band holds 2 u/R_k + b_o), with posterior sd below half its
    prior sd and its mean within 3 sd of the simulated 2 x 0.6' + 1.0'; each part prior-dominated (posterior sd >=
    PRIOR_ONLY_RATIO prior sd, fit.py's 'informed' false), and the split not fixed."""
    r = fits["joint"]
    assert sorted(d["kind"] for d in r["data"]) == ["lost-motion", "profile"]
    assert min(r["diagnostics"]["ess"]) >= 200, r["diagnostics"]["ess"]
    found = [c for c in r["combinations"] if {t["parameter"] for t in c["terms"]}
             == {"crank_play_arcmin:lm", "other_backlash_arcmin:lm"}]
    assert len(found) == 1, r["combinations"]
    c = found[0]
    weight = {t["parameter"]: t["weight"] for t in c["terms"]}
    assert weight["other_backlash_arcmin:lm"] == 1.0
    assert weight["crank_play_arcmin:lm"] == pytest.approx(2.0, abs=0.1)  # rounded to 2 digits: 1.9 .. 2.1
    assert c["unit"] == "arcmin" and c["ratio"] < COMBINATION_RATIO and c["split_ratio"] >= COMBINATION_RATIO
    truth = weight["crank_play_arcmin:lm"] * CRANK + BACKLASH
    assert abs(c["mean"] - truth) <= 3 * c["sd"], (c["mean"], c["sd"], truth)
    for name in ("crank_play_arcmin:lm", "other_backlash_arcmin:lm"):
        p = r["parameters"][name]
        assert p["informed"] is False and p["sd"] >= PRIOR_ONLY_RATIO * p["prior"]["sd"], (name, p)
        assert {q["parameter"]: q["prior_only"] for q in c["parts"]}[name] is True
    assert "is fixed by the data" in c["text"] and "the split between them only by the priors" in c["text"]
    # nothing else is reported: the other directions of this posterior are single, informed parameters
    assert len(r["combinations"]) == 1


@pytest.mark.slow
def test_the_profile_fixes_the_mesh_part(fits):
    """The joint fit's rotation and tip clearance sds are no larger than the profile-only fit's by more than 3 MCMC
    standard errors of their difference, and smaller than the lost-motion-only fit's (where the tip clearance is
    not in the model: its prior sd)."""
    joint, profile, lm = fits["joint"], fits["profile"], fits["lost-motion"]
    for name in MESH:
        sd, alone = joint["parameters"][name]["sd"], profile["parameters"][name]["sd"]
        assert sd <= alone + 3 * math.hypot(_sd_se(joint, name), _sd_se(profile, name)), (name, sd, alone)
    assert joint["parameters"]["rotation_rad"]["sd"] < lm["parameters"]["rotation_rad"]["sd"]
    assert lm["parameters"]["tip_clearance_mm"]["from"] == "prior (not in this data's model)"
    assert joint["parameters"]["tip_clearance_mm"]["sd"] < lm["parameters"]["tip_clearance_mm"]["sd"]
    assert min(profile["diagnostics"]["ess"]) >= 150 and min(lm["diagnostics"]["ess"]) >= 100


@pytest.mark.slow
def test_the_report_states_the_combination(fits):
    """The identification section says which combination the data fix and that the split is the priors'."""
    outcome = fits["outcome"]
    assert outcome.record["combinations"] == fits["joint"]["combinations"]

    class Rec:  # what the identification section reads of the records
        fit, study, summary = outcome, fits["study"], {}

    blocks = report_inference.inference_blocks(Rec)
    lead = next(i for i, b in enumerate(blocks) if b[0] == "p" and b[1].startswith("Only a combination is identified"))
    kind, items = blocks[lead + 1]
    assert kind == "list" and len(items) == 1
    text = items[0]
    assert text.startswith("2 x crank play per side (crank_play_arcmin:lm) + other stage's backlash "
                           "(other_backlash_arcmin:lm) = ")
    assert " arcmin is fixed by the data (posterior sd " in text
    assert "the split between them only by the priors" in text and "(prior only)" in text
    c = outcome.record["combinations"][0]
    mean = float(text.split(" = ")[1].split(" +- ")[0])
    assert abs(mean - c["mean"]) <= max(c["mean_se"], 1e-12) * 10  # printed to the digits its error supports
