"""The ``topomod`` CLI in process (``main(argv) -> int``), with tmp_path; bad input exits 2, writes nothing."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from topomod.study.cli import main

ROOT = Path(__file__).resolve().parents[2]
SEED = ROOT / "study" / "seed.toml"


def run_cli(capsys, *argv):
    status = main(list(argv))
    out, err = capsys.readouterr()
    return status, out, err


def evaluate_json(capsys, *extra):
    status, out, err = run_cli(capsys, "evaluate", str(SEED), "--json", *extra)
    assert status == 0, err
    return json.loads(out)


def test_evaluate_paper_reproduces_spec_v6(capsys):
    """SPEC V6 with the `paper` clearance: 15 pins in contact, pins 2..16, F_max = 296.5 N (1 % per the issue)."""
    s = evaluate_json(capsys, "--set", "options.clearance_model=paper")
    assert s["clearance_model"] == "paper"
    assert (s["teeth_in_contact"], s["first_pin"], s["last_pin"]) == (15, 2, 16)
    assert s["max_contact_force_N"] == pytest.approx(296.5, rel=0.01)
    assert s["max_contact_force_N"] == pytest.approx(296.515, abs=0.01)  # our value to 0.01 N, SPEC gives 296.5


def test_evaluate_consistent_and_johnson(capsys):
    """SPEC V6: `consistent` 14 pins (3..16), 344.1 N; with the Johnson approach 13 pins, 345.5 N."""
    s = evaluate_json(capsys, "--set", "options.clearance_model=consistent")
    assert (s["teeth_in_contact"], s["first_pin"], s["last_pin"]) == (14, 3, 16)
    assert s["max_contact_force_N"] == pytest.approx(344.1, abs=0.05)
    s = evaluate_json(capsys, "--set", "options.clearance_model=consistent", "--set", "options.approach=johnson")
    assert s["teeth_in_contact"] == 13
    assert s["max_contact_force_N"] == pytest.approx(345.5, abs=0.05)


def test_evaluate_json_keys_and_per_pin_lists(capsys):
    """Every key the issue lists; per-pin lists cover pins 1..19 (0 < phi < pi) in order; units in names."""
    s = evaluate_json(capsys)
    keys = {"K1", "relief_m1_mm", "relief_m2_mm", "teeth_in_contact", "first_pin", "last_pin",
            "max_contact_force_N", "max_pin_force_N", "max_deformation_um", "max_contact_stress_MPa",
            "contact_forces_N", "clearance_um", "free_angle_per_side_arcmin", "free_angle_left_arcmin",
            "dead_band_arcmin", "backlash_arcmin", "lost_motion_arcmin", "interference", "converged"}
    assert keys <= set(s)
    assert s["pins"] == list(range(1, 20))
    assert len(s["contact_forces_N"]) == len(s["clearance_um"]) == 19
    assert s["clearance_model"] == "exact" and s["converged"] and not s["interference"]
    assert s["K1"] == pytest.approx(0.768559, abs=1e-6)
    assert s["relief_m1_mm"] == pytest.approx(9.0044e-12, rel=1e-4)
    assert s["relief_m2_mm"] == pytest.approx(0.039976, rel=1e-5)
    # rotation-only take-up (SPEC section 4): theta = Delta-delta = 0.02 mm / r'_c per side
    assert s["free_angle_per_side_arcmin"] == pytest.approx(math.degrees(0.02 / 85.8) * 60, rel=1e-9)  # ditto
    # the two sides are solved separately to 1e-11 mm of clearance: 1e-11/85.8 mm/2.3e-4 rad ~ 5e-10 relative
    assert s["dead_band_arcmin"] == pytest.approx(2 * s["free_angle_per_side_arcmin"], rel=1e-9)
    assert s["max_pin_force_N"] < s["max_contact_force_N"]


def test_evaluate_json_stiffness_in_newton_metres_per_arcmin(capsys):
    """Issue 12, items 2-3: torsional_stiffness_Nm_per_arcmin (50-100 % of the rated output torque) and
    band_stiffness_Nm_per_arcmin, the smaller of the two senses, converted from the model's N*mm/rad by the
    literal factor 1e-3 N*m/N*mm x pi/10800 rad/arcmin (1e-12 relative)."""
    from topomod.model.evaluate import torsional_stiffness
    from topomod.study.nominal.records import evaluate_study
    from topomod.study.studyfile.schema import load_study

    s = evaluate_json(capsys)
    study = load_study(SEED)
    rated, band = torsional_stiffness(study.gear, study.material, evaluate_study(study).clearance,
                                      rated_output_torque=418.18e3, disc_share=0.55, band=0.03, hertz="corrected",
                                      approach="puttock-thwaite")
    factor = 1e-3 * math.pi / 10800
    assert s["torsional_stiffness_Nm_per_arcmin"] == pytest.approx(float(np.min(rated)) * factor, rel=1e-12)
    assert s["band_stiffness_Nm_per_arcmin"] == pytest.approx(float(np.min(band)) * factor, rel=1e-12)
    assert 0 < s["band_stiffness_Nm_per_arcmin"] < s["torsional_stiffness_Nm_per_arcmin"]
    assert main(["evaluate", str(SEED)]) == 0
    assert "torsional stiffness (50-100 % rated)" in capsys.readouterr().out


def test_evaluate_json_transmission_error_in_arcsec(capsys):
    """Issue 12, items 1 and 3: the peak-to-peak transmission error at T_c and at the light load (1 % of the rated
    output torque x disc share = 2.29999 N*m on one disc), the worse sense, converted from rad by the literal factor
    648000/pi; over the nominal design's mesh period (9 deg, 16 phases) whatever --phase-deg says.  The nominal
    seed design is not zero: the wind-up ripple over the mesh period (model.md section 12)."""
    from topomod.model.transmission import transmission_error
    from topomod.study.studyfile.schema import load_study

    s = evaluate_json(capsys, "--phase-deg", "3")
    study = load_study(SEED)
    te = transmission_error(study.gear, study.material, study.modification, torques=(0.01 * 418.18e3 * 0.55, 230e3))
    factor = 648000 / math.pi
    assert s["transmission_error_arcsec"] == pytest.approx(float(np.max(te.peak_to_peak[1])) * factor, rel=1e-12)
    assert s["kinematic_transmission_error_arcsec"] == pytest.approx(float(np.max(te.peak_to_peak[0])) * factor,
                                                                     rel=1e-12)
    assert 0.1 < s["transmission_error_arcsec"] < 0.5 and s["kinematic_transmission_error_arcsec"] < 0.01
    assert s["transmission_error_period_deg"] == 9.0 and s["transmission_error_phases"] == 16
    assert s["kinematic_disc_torque_Nm"] == pytest.approx(2.29999, rel=1e-12)
    assert s["transmission_error_orders"] == [1, 39, 40, 1560]
    amplitudes = s["transmission_error_order_amplitudes_arcsec"]
    assert [a for pair in amplitudes[:3] for a in pair] == [0.0] * 6 and min(amplitudes[3]) > 0
    assert main(["evaluate", str(SEED)]) == 0
    assert "transmission error (peak-to-peak over 9 deg of crank, 16 phases)" in capsys.readouterr().out
    status, _, err = run_cli(capsys, "evaluate", str(SEED), "--set", "options.kinematic_load=0")
    assert status == 2 and "kinematic_load" in err and err.count("\n") == 1


def test_evaluate_continuous_fit_has_null_coefficients(capsys):
    s = evaluate_json(capsys, "--set", "modification.relief.fit=continuous")
    assert s["relief_m1_mm"] is None and s["relief_m2_mm"] is None


@pytest.mark.parametrize("overrides, dead_band", [
    # no rotation, the disc 3 um too fat: a finite negative dead band (the flanks open when turned back)
    (["modification.equidistant_mm=-0.003", "modification.rotation_rad=0.0"], "negative"),
    # 30 um too fat against a 20 um rotation gap: the pins near the root are jammed, no rotation frees them
    (["modification.equidistant_mm=-0.03"], "null"),
])
def test_interference_gives_null_load_keys(capsys, overrides, dead_band):
    """A disc that does not fit gets the interference flag and no load results (SPEC section 2)."""
    s = evaluate_json(capsys, *(arg for o in overrides for arg in ("--set", o)))
    assert s["interference"] is True and s["converged"] is True
    if dead_band == "negative":
        assert s["dead_band_arcmin"] < 0
    else:
        assert s["dead_band_arcmin"] is None and s["free_angle_per_side_arcmin"] is None
    for key in ("teeth_in_contact", "max_contact_force_N", "contact_forces_N", "lost_motion_arcmin",
                "torsional_stiffness_Nm_per_arcmin", "band_stiffness_Nm_per_arcmin", "transmission_error_arcsec",
                "kinematic_transmission_error_arcsec", "transmission_error_order_amplitudes_arcsec"):
        assert s[key] is None


def test_evaluate_text_output(capsys):
    status, out, _ = run_cli(capsys, "evaluate", str(SEED))
    assert status == 0
    assert "teeth in contact  14 (pins 3..16)" in out
    assert out.count("\n") > 20


@pytest.mark.parametrize("argv, fragment", [
    (["evaluate", "missing.toml"], "cannot read study file"),
    (["evaluate", str(SEED), "--set", "gear.pin_radus_mm=3"], "did you mean gear.pin_radius_mm"),
    (["evaluate", str(SEED), "--set", "options.hertz=wrong"], "corrected"),
    (["evaluate", str(SEED), "--set", "gear.pin_radius_mm=inf"], "pin_radius_mm"),
    (["evaluate", str(SEED), "--set", "gear.teeth=40"], "teeth"),
    (["evaluate", str(SEED), "--set", "gear.eccentricity_mm=3.0"], "K1"),
    (["evaluate", str(SEED), "--set", "gear.pin_radius_mm=9.5"], "overlap"),
    (["evaluate", str(SEED), "--set", "modification.relief.working_segment_deg=[120, 30]"], "working_segment_deg"),
    (["evaluate", str(SEED), "--set", "load.disc_torque_Nm=0"], "disc_torque_Nm"),
    (["run", str(SEED), "--seed", "-1"], "--seed"),
    (["bogus"], "invalid choice"),
    (["simulate", str(SEED), "--kind", "profile", "--seed", "1", "--noise", "-1", "--out", "never.csv"], "--noise -1"),
    (["simulate", str(SEED), "--kind", "lost-motion", "--seed", "1", "--noise", "nan", "--out", "never.csv"],
     "--noise nan"),
    (["tolerance", str(SEED), "--scheduler-timeout", "0"], "--scheduler-timeout"),
    # sizes: the ranges of the study keys (one source, the schema), on the command line and in the file
    (["tolerance", str(SEED), "--sobol-samples", "8"], "--sobol-samples 8 is out of range; allowed: a power of two >= 16"),
    (["tolerance", str(SEED), "--sobol-samples", "100"], "allowed: a power of two >= 16"),
    (["tolerance", str(SEED), "--set", "monte_carlo.sobol_samples=100"], "sobol_samples = 100"),
    (["tolerance", str(SEED), "--set", "monte_carlo.sobol_samples=8"], "sobol_samples = 8"),
    (["tolerance", str(SEED), "--samples", "0", "--qmc"], "--samples 0 is out of range; allowed: >= 1"),
    (["tolerance", str(SEED), "--phases", "1025"], "allowed: 1 <= phases <= 1024"),
    (["evaluate", str(SEED), "--phase-deg", "nan"], "--phase-deg 'nan' must be a finite number"),
    (["evaluate", str(SEED), "--phase-deg", "inf"], "--phase-deg 'inf'"),
    (["evaluate", str(SEED), "--phase-deg", "ten"], "--phase-deg 'ten'"),
])
def test_bad_input_exits_2_with_one_line(capsys, argv, fragment):
    status, out, err = run_cli(capsys, *argv)
    assert status == 2
    assert fragment in err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert out == ""


def test_bad_run_writes_nothing(capsys, tmp_path):
    out = tmp_path / "report"
    status, _, err = run_cli(capsys, "run", str(SEED), "--out", str(out), "--set", "material.poisson_ratio=0.7")
    assert status == 2 and "poisson_ratio" in err
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_run_writes_report(capsys, tmp_path):
    out = tmp_path / "report"
    status, stdout, err = run_cli(capsys, "run", str(SEED), "--fast", "--out", str(out), "--seed", "7")
    assert status == 0, err
    assert str(out / "index.html") in stdout
    # every stage of the run reports on stderr (not a terminal here: lines), in order, and only there
    started = [line.removeprefix("topomod: ").removesuffix(": started").split(": started (")[0]
               for line in err.splitlines() if ": started" in line]
    assert started == ["nominal design", "transmission error", "tolerance: Monte Carlo", "tolerance: Sobol indices",
                       "tolerance: quasi Monte Carlo", "allocation: optimisation", "allocation: verification",
                       "tolerance: crank phases K", "fit: MAP search", "fit: emcee", "report: figures"]
    assert all(line.startswith("topomod: ") for line in err.splitlines()) and "topomod:" not in stdout
    assert sum(": done, " in line for line in err.splitlines()) == len(started)
    for name in ("index.html", "report.md", "summary.json", "manifest.json"):
        assert (out / name).is_file(), name
    assert list((out / "figures").glob("*.png")) and list((out / "tables").glob("*.csv"))
    summary = json.loads((out / "summary.json").read_text())
    status, evaluated, _ = run_cli(capsys, "evaluate", str(SEED), "--json")
    assert summary == json.loads(evaluated)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["seed"] == 7 and manifest["fast"] is True
    assert len(manifest["study"]["sha256"]) == 64
    assert {"numpy", "scipy", "python"} <= set(manifest["versions"])
    assert "commit" in manifest["code"] and manifest["command"][:2] == ["topomod", "run"]
    # a second run into the same, now non-empty folder is refused and changes nothing
    before = sorted(p.name for p in out.iterdir())
    status, _, err = run_cli(capsys, "run", str(SEED), "--fast", "--out", str(out))
    assert status == 2 and "not empty" in err
    assert sorted(p.name for p in out.iterdir()) == before


def test_python_dash_m_topomod_is_the_same_command():
    proc = subprocess.run([sys.executable, "-m", "topomod", "evaluate", str(SEED), "--json"], capture_output=True,
                          text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["teeth_in_contact"] == 14


def _one_line_error(capsys, *argv, fragment):
    status, out, err = run_cli(capsys, *argv)
    assert status == 2, err
    assert fragment in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert out == ""


def test_unreachable_scheduler_exits_2_within_its_timeout(capsys):
    """Nothing listens on port 1 of the loopback: a refused connection, retried until the timeout, then one line
    (the default timeout is 10 s; 1 s here keeps the test short)."""
    pytest.importorskip("distributed")
    _one_line_error(capsys, "tolerance", str(SEED), "--samples", "16", "--scheduler", "tcp://127.0.0.1:1",
                    "--scheduler-timeout", "1", fragment="no Dask scheduler answered within 1 s")


def test_run_out_an_existing_file_exits_2_and_keeps_it(capsys, tmp_path):
    target = tmp_path / "a_file"
    target.write_text("keep me")
    _one_line_error(capsys, "run", str(SEED), "--fast", "--out", str(target), fragment="is not a folder")
    assert target.read_text() == "keep me" and sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


@pytest.mark.parametrize("file_name", ["...toml", ".hidden.toml", "..toml"])
def test_a_study_name_with_a_path_meaning_is_refused(capsys, tmp_path, file_name, monkeypatch):
    """The stem names reports/<study>/: '..', '.' or a hidden name would write outside reports/ or hide it."""
    study = tmp_path / file_name
    study.write_text(SEED.read_text().replace('"../data/', f'"{ROOT / "data"}/'))
    monkeypatch.chdir(tmp_path)
    for command in (["evaluate"], ["run", "--fast"], ["fit"]):
        _one_line_error(capsys, command[0], str(study), *command[1:], fragment="cannot name the folder reports/<study>/")
    assert sorted(p.name for p in tmp_path.iterdir()) == [file_name]


def test_a_missing_data_file_is_refused_when_the_study_is_loaded(capsys, tmp_path):
    """[inference.data] names a file that is not there: exit 2 at load time, before any computing, for every
    command (not after the nominal records and the tolerance study, as before)."""
    study = tmp_path / "nodata.toml"
    study.write_text(SEED.read_text())  # ../data/profile_seed.csv does not exist beside tmp_path
    for command in ("evaluate", "run", "tolerance", "fit"):
        _one_line_error(capsys, command, str(study), fragment="[inference.data]")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nodata.toml"]


def test_readme_exit_status_table_is_the_cli_s():
    """The README's exit-status table lists exactly the statuses the CLI returns, in order."""
    from topomod.study.cli import EXIT_STATUS

    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    table = readme.split("**Exit status**", 1)[1]
    statuses = [int(m) for m in __import__("re").findall(r"^\| `(\d+)` \|", table, flags=__import__("re").M)]
    assert statuses == sorted(EXIT_STATUS), (statuses, EXIT_STATUS)


def test_version():
    import topomod

    proc = subprocess.run([sys.executable, "-m", "topomod", "--version"], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0 and proc.stdout.strip() == f"topomod {topomod.__version__}"


# -- the exit-status contract of every path --------------------------------------------------------

def _raise_in_evaluate(monkeypatch, exc):
    import topomod.study.nominal.records as records

    def boom(*args, **kwargs):
        raise exc

    monkeypatch.setattr(records, "evaluate_study", boom)


def test_an_unexpected_exception_is_one_line_with_the_traceback_in_a_log(capsys, monkeypatch, tmp_path):
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)  # re-read TMPDIR
    _raise_in_evaluate(monkeypatch, RuntimeError("a bug"))
    status, out, err = run_cli(capsys, "evaluate", str(SEED))
    assert status == 4 and out == "" and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert "internal error: RuntimeError: a bug" in err
    (log,) = tmp_path.glob("topomod-internal-error-*.log")
    assert str(log) in err and "Traceback" in log.read_text() and "a bug" in log.read_text()


def test_debug_prints_the_traceback(capsys, monkeypatch):
    _raise_in_evaluate(monkeypatch, RuntimeError("a bug"))
    status, _, err = run_cli(capsys, "evaluate", str(SEED), "--debug")
    assert status == 4 and "Traceback" in err and err.strip().splitlines()[-1].startswith("topomod: internal error")


def test_ctrl_c_exits_130_with_one_line(capsys, monkeypatch):
    _raise_in_evaluate(monkeypatch, KeyboardInterrupt())
    status, out, err = run_cli(capsys, "evaluate", str(SEED))
    assert status == 130 and out == "" and err.strip().splitlines() == [err.strip()] and "interrupted" in err


def test_a_failing_write_exits_2_naming_the_path(capsys, monkeypatch, tmp_path):
    """A full disk (ENOSPC from the writer) is one line naming the file the user gave, exit 2, nothing left."""
    import errno

    from topomod import files

    target = tmp_path / "allocation_data.csv"

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(target))

    monkeypatch.setattr(files, "write_atomic", full)
    monkeypatch.setattr("topomod.inference.io.write_atomic", full)
    status, out, err = run_cli(capsys, "simulate", str(SEED), "--kind", "profile", "--seed", "1", "--out", str(target))
    assert status == 2 and out == "" and err.strip() == f"topomod: error: {target}: No space left on device"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_a_short_chain_still_writes_fit_json_with_nulls(capsys, tmp_path):
    """--steps 2: tau is not defined (NaN); fit.json and --json hold null there and the status unreliable."""
    out = tmp_path / "fit"
    status, stdout, err = run_cli(capsys, "fit", str(SEED), "--steps", "2", "--set", "inference.map_starts=1",
                                  "--out", str(out), "--json")
    assert status == 0, err
    for record in (json.loads(stdout), json.loads((out / "fit.json").read_text())):
        assert record["diagnostics"]["status"] == "unreliable"
        assert None in record["diagnostics"]["tau"] and record["diagnostics"]["n_steps"] == 2


# -- evaluate --phase-deg -------------------------------------------------------------------------

def test_evaluate_at_a_crank_phase_records_it_and_one_mesh_period_renumbers_the_pins(capsys):
    """psi = 360/z_p deg (9 deg for 40 pins) moves every pin onto its neighbour's place: the same stage with the
    pins renumbered by one.  psi + 360 is psi (taken modulo one crank turn, recorded reduced)."""
    zero, period = evaluate_json(capsys), evaluate_json(capsys, "--phase-deg", "9")
    assert zero["phase_deg"] == 0.0 and period["phase_deg"] == 9.0
    assert period["pins"] == [p - 1 for p in zero["pins"]]
    assert (period["first_pin"], period["last_pin"]) == (zero["first_pin"] - 1, zero["last_pin"] - 1)
    assert period["pin_angles_deg"] == pytest.approx(zero["pin_angles_deg"], abs=1e-9)
    # the take-up solves to ~1e-11 mm of clearance: equal to ~1e-9 relative, not bit for bit
    for key in ("max_contact_force_N", "dead_band_arcmin", "lost_motion_arcmin", "max_contact_stress_MPa"):
        assert period[key] == pytest.approx(zero[key], rel=1e-8), key
    assert period["teeth_in_contact"] == zero["teeth_in_contact"]
    half = evaluate_json(capsys, "--phase-deg", "4.5")
    assert half["teeth_in_contact"] != zero["teeth_in_contact"]  # mid-period: another contact set (13, not 14)
    assert evaluate_json(capsys, "--phase-deg", "364.5") == half
    negative = evaluate_json(capsys, "--phase-deg", "-355.5")
    assert negative["phase_deg"] == pytest.approx(4.5, abs=1e-12)
    assert negative["max_contact_force_N"] == pytest.approx(half["max_contact_force_N"], rel=1e-12)


def test_evaluate_text_names_the_crank_phase(capsys):
    status, out, err = run_cli(capsys, "evaluate", str(SEED), "--phase-deg", "4.5")
    assert status == 0 and err == ""
    assert "crank phase 4.5 deg" in out.splitlines()[0] and "teeth in contact  13 (pins 3..15)" in out


# -- tolerance: the Sobol table of the text output ---------------------------------------------------

TINY_TOLERANCE = ("tolerance", str(SEED), "--samples", "16", "--sobol-samples", "16", "--phases", "1")


def test_tolerance_text_shows_the_sobol_table_of_the_json(capsys):
    status, out, _ = run_cli(capsys, *TINY_TOLERANCE, "--json", "--quiet")
    assert status == 0
    sobol = json.loads(out)["sobol"]
    status, text, _ = run_cli(capsys, *TINY_TOLERANCE, "--quiet")
    assert status == 0
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("  Sobol indices (16 rows"))
    rows = iter(lines[start + 2:])
    cell = lambda v: "-" if v is None else f"{v:.3f}"
    for output, groups in sobol.items():
        assert next(rows).strip() == output
        for group, v in groups.items():
            numbers = next(rows).replace("[", " ").replace("]", " ").replace(",", " ").split()
            assert numbers == [group] + [cell(v[k]) for k in ("total_order", "total_low", "total_high",
                                                              "first_order", "first_low", "first_high")]
    assert next(rows, None) is None


def test_tolerance_qmc_text_says_the_count_was_rounded_up(capsys):
    status, out, _ = run_cli(capsys, "tolerance", str(SEED), "--samples", "20", "--qmc", "--no-sobol", "--phases",
                             "1", "--quiet")
    assert status == 0 and "32 samples (20 requested, rounded up to a power of two)" in out


# -- progress on stderr ---------------------------------------------------------------------------

class _Terminal:
    """A stderr that says it is a terminal (tqdm writes to it)."""

    def __init__(self):
        import io

        self.buffer = io.StringIO()

    def isatty(self):
        return True

    def write(self, text):
        return self.buffer.write(text)

    def flush(self):
        pass


def test_progress_lines_on_a_non_terminal_stderr_and_nothing_on_stdout(capsys, monkeypatch):
    import topomod.progress

    monkeypatch.setattr(topomod.progress, "LINE_INTERVAL", 0.0)  # a line at every update: no waiting
    status, out, err = run_cli(capsys, *TINY_TOLERANCE, "--json")
    assert status == 0
    json.loads(out)  # stdout is the JSON object alone
    lines = err.splitlines()
    assert lines[0] == "topomod: tolerance: Monte Carlo: started (16 samples)"
    assert "topomod: tolerance: Monte Carlo: 16/16 samples, " in lines[1] and lines[1].endswith(" s elapsed")
    assert lines[2].startswith("topomod: tolerance: Monte Carlo: done, 16/16 samples in ")
    assert lines[3] == "topomod: tolerance: Sobol indices: started (160 samples)"  # (2 + 8 groups) x 16 rows
    assert lines[-1].startswith("topomod: tolerance: Sobol indices: done, 160/160 samples in ")
    assert all(line.startswith("topomod: tolerance: ") for line in lines)


def test_progress_bars_on_a_terminal(capsys, monkeypatch):
    terminal = _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    status = main(list(TINY_TOLERANCE) + ["--json"])
    out, _ = capsys.readouterr()
    assert status == 0
    json.loads(out)
    bars = terminal.buffer.getvalue()
    assert "tolerance: Monte Carlo" in bars and "tolerance: Sobol indices" in bars
    assert "16/16" in bars and "160/160" in bars and "samples/s" in bars
    assert "topomod:" not in bars  # bars, not lines


@pytest.mark.parametrize("argv", [
    TINY_TOLERANCE,
    ("evaluate", str(SEED)),
    # factors capped at 1 (the stated widths, P(any violation) ~ 0.1 against targets of 0.3): the optimum is the
    # bound, so the verification passes whatever path COBYLA takes on 64 samples (an allocation whose target binds
    # verified or not with the last bits of the clearances, and a failed verification prints its line)
    ("allocate", str(SEED), "--set", "allocation.samples=64", "--set", "allocation.phases=1",
     "--set", "allocation.target=0.3", "--set", "allocation.upper=1.0", "--set", "monte_carlo.phases=1"),
])
def test_quiet_prints_nothing_on_stderr(capsys, monkeypatch, argv):
    terminal = _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    status = main(list(argv) + ["--quiet"])
    out, _ = capsys.readouterr()
    assert status == 0, terminal.buffer.getvalue()
    assert terminal.buffer.getvalue() == "" and out


# -- allocate: the binding requirement ---------------------------------------------------------------

def test_allocate_names_a_requirement_the_nominal_design_already_violates(capsys, tmp_path):
    """backlash <= 1.5': the centre design already has 1.6' or more (the rotation gap alone is 1.60'), so no
    widths can meet it: binding backlash_arcmin, 'violated at the nominal design', with its value; exit 3."""
    out = tmp_path / "allocation.json"
    status, stdout, err = run_cli(capsys, "allocate", str(SEED), "--set", "requirements.backlash_arcmin={ max = 1.5 }",
                                  "--set", "allocation.samples=64", "--set", "allocation.phases=1",
                                  "--set", "monte_carlo.phases=1", "--out", str(out), "--quiet")
    assert status == 3
    record = json.loads(out.read_text())
    assert record["feasible"] is False
    assert record["binding"] == "backlash_arcmin" and record["binding_reason"] == "violated at the nominal design"
    assert record["violated_at_nominal"] == ["backlash_arcmin"] and record["nominal"]["backlash_arcmin"] > 1.5
    assert "binding requirement: backlash_arcmin (violated at the nominal design" in stdout
    assert err.count("\n") == 1 and "infeasible: backlash_arcmin (violated at the nominal design" in err
    assert f"backlash_arcmin = {record['nominal']['backlash_arcmin']:.4g} > 1.5" in err


#: Libraries that take most of a command's start-up (scipy ~0.5-1.5 s, numba ~1 s, the rest less): a refused input
#: must not wait for them.  Checked by the modules a fresh interpreter has loaded when the refusal comes, not by a
#: clock (issue 11 item 6: "every bad-input error of this kind comes within a second").
HEAVY = ("scipy", "numba", "emcee", "h5py", "matplotlib", "pandas")

_REFUSALS = {
    "evaluate-bad-key": ["evaluate", "{seed}", "--set", "gear.pins=1"],
    "tolerance-bad-phases": ["tolerance", "{seed}", "--set", "monte_carlo.phases=2000"],
    "tolerance-qmc-limit": ["tolerance", "{seed}", "--qmc", "--no-sobol", "--set", "gear.pins=6000", "--set",
                            "gear.teeth=5999", "--set", f"gear.pin_radius_mm={0.5 * 114.5 * math.sin(math.pi / 6000)!r}",
                            "--set", f"gear.eccentricity_mm={0.768 * 114.5 / 6000!r}"],
    "allocate-out-exists": ["allocate", "{seed}", "--out", "{tmp}/old.json"],
    "run-out-not-empty": ["run", "{seed}", "--out", "{tmp}"],
    "fit-missing-data": ["fit", "{seed}", "--data", "{tmp}/missing.csv"],
    "fit-out-a-file": ["fit", "{seed}", "--out", "{tmp}/old.json"],
    "simulate-out-exists": ["simulate", "{seed}", "--kind", "profile", "--seed", "1", "--out", "{tmp}/old.json"],
    "study-data-missing": ["run", "{tmp}/study.toml"],
    "tolerance-fit-missing": ["tolerance", "{seed}", "--modification-from", "{tmp}/missing.json"],
    "run-fit-not-a-fit": ["run", "{seed}", "--modification-from", "{tmp}/old.json", "--out", "{tmp}/new"],
}


@pytest.mark.parametrize("name", list(_REFUSALS))
def test_bad_input_is_refused_before_the_heavy_imports(tmp_path, name):
    (tmp_path / "old.json").write_text("{}")
    (tmp_path / "study.toml").write_text(SEED.read_text().replace('"../data/profile_seed.csv"', '"missing.csv"'))
    argv = [a.replace("{seed}", str(SEED)).replace("{tmp}", str(tmp_path)) for a in _REFUSALS[name]]
    script = ("import sys, json; from topomod.study.cli import main; status = main(sys.argv[1:]); "
              f"print(json.dumps([status, sorted({{m.split('.')[0] for m in sys.modules}} & set({HEAVY!r}))]))")
    proc = subprocess.run([sys.executable, "-c", script, *argv], capture_output=True, text=True, cwd=tmp_path,
                          timeout=120)
    status, heavy = json.loads(proc.stdout.strip().splitlines()[-1])
    assert status == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert heavy == [], f"{name}: refused only after importing {heavy}: {proc.stderr.strip()}"
    assert _REFUSAL_FRAGMENTS[name] in proc.stderr


_REFUSAL_FRAGMENTS = {"evaluate-bad-key": "pins = 1", "tolerance-bad-phases": "phases = 2000",
                      "tolerance-qmc-limit": "scrambled Sobol points", "allocate-out-exists": "(a previous result",
                      "run-out-not-empty": "is not empty", "fit-missing-data": "--data", "fit-out-a-file": "not a folder",
                      "simulate-out-exists": "(a previous result", "study-data-missing": "missing.csv",
                      "tolerance-fit-missing": "missing.json", "run-fit-not-a-fit": "old.json"}
