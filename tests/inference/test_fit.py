"""Validation of the identification (issue 4, item 7): recovery, coverage, grid posterior, resume, bad data.

The data seeds below were fixed before the first fit was run.  Statistical checks
state their tolerance; coverage runs over 100 replicates so that no result rests on
one lucky seed.
"""

from __future__ import annotations

import json
import dataclasses
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from topomod.inference.io import read_data, write_profile_csv
from topomod.inference.posterior import build_posterior
from topomod.inference.profile_model import first_order_deviation, profile_deviation
from topomod.inference.simulate import simulate_lost_motion, simulate_profile
from topomod.study.cli import main
from topomod.study.identification import design_of, fit_study
from topomod.study.studyfile.schema import load_study, load_study_text

ROOT = Path(__file__).resolve().parents[2]
SEED_TEXT = (ROOT / "study" / "seed.toml").read_text()
FORWARD_TEXT = SEED_TEXT.split("\n# ----")[0] + "\n"  # the design, without tolerance and inference tables
DATA_SEEDS = {"recovery": 1001, "grid": 7, "resume": 11}  # coverage: tests/inference/test_coverage.py


SMALL_INFERENCE = """
[inference]
walkers = 16
steps = 3000
seed = 3
map_starts = 2
check_every = 100
[inference.priors]
root_clearance_mm = { fixed = 0.04 }
tip_clearance_mm = { fixed = 0.04 }
exponent_per_rad = { fixed = 7.0710678 }
alignment_rad = { fixed = 0.0 }
offset_x_mm = { fixed = 0.0 }
offset_y_mm = { fixed = 0.0 }
"""


def small_study(priors: str = "", extra: str = ""):
    """The seed design with only rotation_rad and noise_um free (the cheap configuration)."""
    return load_study_text(FORWARD_TEXT + SMALL_INFERENCE + priors + extra, name="small")


def small_data(study, seed, tmp_path, rotation=None, noise_um=0.5, name="d.csv", points=15):
    import dataclasses

    if rotation is not None:
        study = dataclasses.replace(study, modification=dataclasses.replace(study.modification, rotation=rotation))
    data, meta = simulate_profile(design_of(study), seed=seed, name=study.name, teeth=(1, 20), points_per_flank=points,
                                  noise_um=noise_um, alignment_arcsec=0.0, offset_x_um=0.0, offset_y_um=0.0)
    path = tmp_path / name
    write_profile_csv(path, data, {k: str(v) for k, v in meta.items()})
    return path


def test_exact_deviation_against_first_order_and_a_polyline_oracle():
    """The exact deviation agrees with its linearisation to 0.2 um away from the tip and from the relief steps
    (within ~0.3 deg of a step the rotation slides the step under the normal: up to 1 um), and with an
    independent oracle (intersection of the normal line with a 2e5-point polyline of the modified,
    turned and shifted flank) to 1e-6 mm everywhere it is defined."""
    study = load_study(ROOT / "study" / "seed.toml")
    g, m = study.gear, study.modification
    phi = np.radians(np.concatenate([np.linspace(5, 28, 10), np.linspace(32, 133, 12), np.linspace(137, 150, 8)]))
    tooth, flank = np.full(phi.size, 7), np.tile([1, -1], 15)
    kw = dict(alignment=3e-5, offset_x=2e-3, offset_y=-1e-3)
    exact = profile_deviation(g, m, tooth, flank, phi, **kw)
    linear = first_order_deviation(g, m, tooth, flank, phi, **kw)
    assert np.max(np.abs(exact - linear)) < 2e-4
    # oracle: polyline of the modified profile (topomod.model.profile.modified_profile), turned and shifted
    from topomod.inference.profile_model import profile_parameter, standard_point
    from topomod.model.profile import modified_profile

    t = profile_parameter(tooth, flank, phi)
    px, py, nx, ny = standard_point(g, t)
    for i in range(phi.size):
        tt = np.linspace(t[i] - 0.05, t[i] + 0.05, 200001)
        x, y = modified_profile(g, m, tt)
        c, s = math.cos(kw["alignment"]), math.sin(kw["alignment"])
        x, y = x * c + y * s + kw["offset_x"], -x * s + y * c + kw["offset_y"]
        side = (x - px[i]) * ny[i] - (y - py[i]) * nx[i]  # which side of the normal line
        k = np.flatnonzero(np.sign(side[:-1]) != np.sign(side[1:]))[0]
        w = side[k] / (side[k] - side[k + 1])
        qx, qy = x[k] + w * (x[k + 1] - x[k]), y[k] + w * (y[k + 1] - y[k])
        assert exact[i] == pytest.approx((qx - px[i]) * nx[i] + (qy - py[i]) * ny[i], abs=1e-6)


def test_one_flank_refuses_a_free_alignment(tmp_path):
    study = load_study(ROOT / "study" / "seed.toml")
    data, _ = simulate_profile(design_of(study), seed=1, name=study.name, teeth=(1,), points_per_flank=15)
    keep = data.flank > 0
    from topomod.inference.io import ProfileData
    one = ProfileData(tooth=data.tooth[keep], flank=data.flank[keep], phi=data.phi[keep],
                      deviation=data.deviation[keep], path=tmp_path / "right.csv")
    with pytest.raises(ValueError, match="only one flank"):
        build_posterior(design_of(study), [one])
    post = build_posterior(design_of(study), [one], priors={"alignment_rad": {"fixed": 0.0}})
    assert "alignment_rad:right" not in post.names


def test_log_posterior_is_vectorised_and_minus_inf_outside_the_prior(tmp_path):
    study = small_study()
    post = build_posterior(design_of(study), [read_data(small_data(study, 3, tmp_path), gear=study.gear)],
                           priors=study.inference.priors)
    theta = np.array([[2.3e-4, 0.5], [2.4e-4, 0.6], [-1e-4, 0.5], [2.3e-4, -1.0]])
    lp = post(theta)
    assert lp.shape == (4,) and np.all(np.isfinite(lp[:2])) and np.all(lp[2:] == -np.inf)
    np.testing.assert_allclose(lp[:2], [post(theta[i:i + 1])[0] for i in range(2)], rtol=1e-12)


@pytest.mark.slow
def test_recovers_the_documented_truth_of_the_shipped_profile_set():
    """data/profile_seed.csv (seed 1001): every parameter's posterior mean within 3 posterior sd of the truth in
    its metadata, status converged."""
    study = load_study(ROOT / "study" / "seed.toml")
    data_path = ROOT / "data" / "profile_seed.csv"
    meta = read_data(data_path, gear=study.gear).metadata
    outcome = fit_study(study, [data_path])
    record = outcome.record
    assert record["diagnostics"]["status"] == "converged"
    truth = {"rotation_rad": float(meta["truth_rotation_rad"]), "root_clearance_mm": float(meta["truth_root_clearance_mm"]),
             "tip_clearance_mm": float(meta["truth_tip_clearance_mm"]),
             "exponent_per_rad": float(meta["truth_exponent_per_rad"]),
             "alignment_rad:profile_seed": float(meta["truth_alignment_rad"]),
             "offset_x_mm:profile_seed": float(meta["truth_offset_x_mm"]),
             "offset_y_mm:profile_seed": float(meta["truth_offset_y_mm"]),
             "noise_um:profile_seed": float(meta["noise_um"])}
    for name, value in truth.items():
        p = record["parameters"][name]
        assert abs(p["mean"] - value) <= 3 * p["sd"], (name, p["mean"], p["sd"], value)


def test_two_parameter_posterior_matches_a_grid(tmp_path):
    """Rotation and noise free: emcee (ESS >= 2000) against a brute-force 241 x 241 grid of the same
    log-posterior; means within 0.1 posterior sd, sds within 10 %."""
    study = small_study(extra="")
    path = small_data(study, DATA_SEEDS["grid"], tmp_path)
    outcome = fit_study(study, [path], walkers=32, steps=4000, seed=5)
    diag = outcome.record["diagnostics"]
    assert min(diag["ess"]) >= 2000, diag
    post = outcome.posterior
    p = outcome.record["parameters"]
    mu = [p["rotation_rad"]["mean"], p["noise_um:d"]["mean"]]
    sd = [p["rotation_rad"]["sd"], p["noise_um:d"]["sd"]]
    a = np.linspace(mu[0] - 6 * sd[0], mu[0] + 6 * sd[0], 241)
    b = np.linspace(max(mu[1] - 6 * sd[1], 1e-3), mu[1] + 6 * sd[1], 241)
    aa, bb = np.meshgrid(a, b, indexing="ij")
    lp = post(np.column_stack([aa.ravel(), bb.ravel()])).reshape(aa.shape)
    w = np.exp(lp - lp.max())
    w /= w.sum()
    grid_mean = [np.sum(w * aa), np.sum(w * bb)]
    grid_sd = [np.sqrt(np.sum(w * (aa - grid_mean[0]) ** 2)), np.sqrt(np.sum(w * (bb - grid_mean[1]) ** 2))]
    for k in range(2):
        assert abs(mu[k] - grid_mean[k]) <= 0.1 * grid_sd[k]
        assert sd[k] == pytest.approx(grid_sd[k], rel=0.10)


@pytest.mark.slow
def test_resume_after_a_kill_equals_an_uninterrupted_run(tmp_path):
    """topomod fit killed (SIGKILL) after its first checkpoints, resumed with --resume: the chain equals that
    of an uninterrupted run of the same length and seed, exactly."""
    study_path = tmp_path / "small.toml"
    data = small_data(small_study(), DATA_SEEDS["resume"], tmp_path)
    study_path.write_text(FORWARD_TEXT + SMALL_INFERENCE + 'rotation_rad = { uniform = [0.0, 0.01] }\n')
    # a run that cannot converge early: the step cap decides its length
    args = ["fit", str(study_path), "--data", str(data), "--steps", "1500", "--seed", "9"]
    killed = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "topomod", *args, "--out", str(killed)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    chain = killed / "chain.h5"
    deadline = time.time() + 120
    import h5py
    while time.time() < deadline:
        time.sleep(0.5)
        if chain.exists():
            try:
                with h5py.File(chain, "r") as f:
                    if int(f["mcmc"].attrs["iteration"]) >= 300:
                        break
            except (OSError, KeyError):
                continue
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert chain.exists()
    assert main([*args, "--out", str(killed), "--resume", "--json"]) == 0
    assert main([*args, "--out", str(tmp_path / "whole"), "--json"]) == 0
    with h5py.File(chain, "r") as f, h5py.File(tmp_path / "whole" / "chain.h5", "r") as g:
        np.testing.assert_array_equal(f["mcmc"]["chain"][...], g["mcmc"]["chain"][...])
        assert f["mcmc"].attrs["iteration"] == g["mcmc"].attrs["iteration"]


def test_lost_motion_only_keeps_the_relief_at_its_prior_and_says_so(tmp_path):
    study = small_study()
    data, meta = simulate_lost_motion(design_of(study), seed=5, name=study.name, points=81)
    from topomod.inference.io import write_lost_motion_csv
    path = tmp_path / "lm.csv"
    write_lost_motion_csv(path, data, {k: str(v) for k, v in meta.items()})
    outcome = fit_study(study, [path], walkers=16, steps=300, seed=1)
    assert any("Lost motion alone" in n for n in outcome.record["notes"])
    assert outcome.record["parameters"]["root_clearance_mm"]["informed"] is False
    # the figures' draws of the parameters shown at their prior (issue 7, item 4) follow the study's priors
    # (SMALL_INFERENCE fixes them), not the defaults of PARAMETERS (uniform)
    prior_only = outcome.figure_draws.prior_only
    assert list(prior_only) == ["root_clearance_mm", "tip_clearance_mm", "exponent_per_rad"]
    for name, value in zip(prior_only, [0.04, 0.04, 7.0710678]):
        assert prior_only[name].shape == (4000,) and np.all(prior_only[name] == value)
    assert set(outcome.figure_draws.predictive) == {"lm"}
    assert outcome.figure_draws.predictive["lm"].shape == (100, 81)  # arcmin, one row per posterior draw
    assert outcome.figure_draws.noise["lm"] == outcome.record["parameters"]["angle_noise_arcsec:lm"]["q50"]


@pytest.mark.parametrize("content, fragment", [
    ("tooth,flank,phi_rad,deviation_um\n" + "1,right,0.5,abc\n" * 12, "deviation_um"),
    ("tooth,flank,phi_rad,deviation_um\n" + "1,middle,0.5,1.0\n" * 12, "flank"),
    ("tooth,flank,phi_rad,deviation_um\n" + "1,right,4.0,1.0\n" * 12, "phi_rad"),
    ("tooth,flank,phi_rad,deviation_um\n" + "99,right,0.5,1.0\n" * 12, "tooth"),
    ("tooth,flank,phi_rad\n" + "1,right,0.5\n" * 12, "deviation_um"),
    ("tooth,flank,phi_rad,deviation_um\n1,right,0.5,1.0\n", "at least 10"),
    ("tooth,flank,phi_rad,deviation_um\n" + "".join(f"1,right,0.{k}1,2000\n" for k in range(12)), "physical bound"),
    ("tooth,flank,phi_rad,deviation_um\n" + "".join(f"1,right,0.{k}1,1.0\n" for k in range(11)) + "1,left,0.5,1\n"
     + "1,right,0.01,1.0\n", "bad.csv:14: duplicate of line 2"),
])
def test_bad_data_file_exits_2(tmp_path, capsys, content, fragment):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    status = main(["fit", str(ROOT / "study" / "seed.toml"), "--data", str(path), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert status == 2 and "bad.csv" in err and fragment in err and "Traceback" not in err
    assert not (tmp_path / "o" / "fit.json").exists()


def test_resume_refuses_a_chain_of_another_posterior_naming_what_differs(tmp_path, capsys, monkeypatch):
    """issue 11 item 1: the checkpoint knows what it samples.  Another data file, noise model, prior, study table or
    observation model: exit 2 before any computing, one line naming what differs, chain and fit.json untouched;
    the same posterior resumes (and a data file moved to another folder is the same data)."""
    import hashlib
    import shutil

    import h5py

    from topomod.inference import fit as fit_module

    study = tmp_path / "small.toml"
    study.write_text(FORWARD_TEXT + SMALL_INFERENCE)
    data = small_data(small_study(), DATA_SEEDS["resume"], tmp_path)
    out = tmp_path / "o"
    base = ["fit", str(study), "--steps", "100", "--out", str(out), "--json", "--set", "inference.map_starts=1"]
    assert main([*base, "--data", str(data)]) == 0
    capsys.readouterr()
    chain, record = (out / "chain.h5").read_bytes(), (out / "fit.json").read_text()
    held = json.loads(record)["fingerprint"]
    assert held["data file d.csv"] == "sha256 " + hashlib.sha256(data.read_bytes()).hexdigest()
    assert held["noise model"] == "gaussian" and held["parameters"] == "rotation_rad, noise_um:d"

    (tmp_path / "other").mkdir()
    other = small_data(small_study(), DATA_SEEDS["resume"] + 1, tmp_path / "other")  # also named d.csv
    sha = lambda p: hashlib.sha256(p.read_bytes()).hexdigest()[:12]
    cases = [
        (["--data", str(other)], f"data file d.csv differs (sha256 {sha(data)}.. in the chain, sha256 {sha(other)}.. "
                                 f"now)"),
        (["--data", str(data), "--set", "inference.noise=student-t"],
         "noise model differs (gaussian in the chain, student-t (dof 4.0) now)"),
        (["--data", str(data), "--set", "inference.priors.rotation_rad={uniform=[0.0,0.002]}"],
         'prior of rotation_rad differs ({"uniform": [0.0, 0.001]} in the chain, {"uniform": [0.0, 0.002]} now)'),
        (["--data", str(data), "--set", "load.disc_share=0.6"], "study table [load] differs (sha256 "),
    ]
    for extra, difference in cases:
        assert main([*base, "--resume", *extra]) == 2
        out_text, err = capsys.readouterr()
        assert out_text == "" and err.count("\n") == 1 and "Traceback" not in err
        assert err.startswith(f"topomod: error: cannot resume {out / 'chain.h5'}: {difference}"), err
        assert (out / "chain.h5").read_bytes() == chain and (out / "fit.json").read_text() == record
    monkeypatch.setattr(fit_module, "OBSERVATION_MODEL_REVISION", fit_module.OBSERVATION_MODEL_REVISION + 1)
    assert main([*base, "--resume", "--data", str(data)]) == 2
    assert "observation model differs (topomod " in capsys.readouterr().err
    monkeypatch.undo()

    moved = tmp_path / "moved" / "d.csv"
    moved.parent.mkdir()
    shutil.copy(data, moved)
    assert main([*base, "--steps", "200", "--resume", "--data", str(moved)]) == 0  # map_starts: not the posterior
    with h5py.File(out / "chain.h5", "r") as f:
        assert int(f["mcmc"].attrs["iteration"]) == 200


@pytest.mark.parametrize("noise", ["gaussian", "student-t"])
def test_planted_outliers_are_listed_as_suspect_points(tmp_path, noise):
    """Two data rows moved by +8 um and -6 um (16 and 12 noise sd): fit.json lists exactly those two rows, with the
    residual near the planted offset, and a note says what to do; no other of the 60 points is listed.  (With the
    gaussian model the fitted noise scale grows to about 1.4 um, behind which the -6 um point would hide: the
    listing standardises by a robust scale.)"""
    study = small_study()
    study = dataclasses.replace(study, inference=dataclasses.replace(study.inference, noise=noise))
    clean = small_data(study, DATA_SEEDS["recovery"], tmp_path, noise_um=0.5)
    lines = clean.read_text().splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith("tooth,"))
    planted = {7: 8.0, 41: -6.0}  # data row (1-based) -> offset [um]
    for row, offset in planted.items():
        k, f, p, d = lines[first + row].split(",")
        lines[first + row] = f"{k},{f},{p},{float(d) + offset:.6f}"
    path = tmp_path / "planted.csv"
    path.write_text("\n".join(lines) + "\n")
    outcome = fit_study(study, [path], walkers=16, steps=400, seed=2, map_starts=1)
    suspects = outcome.record["suspects"]
    assert sorted(s["row"] for s in suspects) == sorted(planted)
    for s in suspects:
        assert s["data"] == "planted" and abs(s["residual_um"] - planted[s["row"]]) < 1.5
        assert abs(s["standardised"]) > 5
    note = next(n for n in outcome.record["notes"] if "robust noise scales from the posterior median" in n)
    assert "planted row 7" in note and ("student-t" in note)
