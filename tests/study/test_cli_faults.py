"""The exit-status contract of ``topomod`` under faults (issue 11, items 5, 6 and 8).

A table of bad inputs across study keys, data files, options and output paths: each ends with status 2, one
line on stderr (no traceback), nothing on stdout, nothing written (the tree under ``tmp_path`` is as before:
no output, no temporary, no lock) and no computing started (the entry points of the computing are replaced by
a function that raises, which would end as status 4).  Then the faults of a running command, in subprocesses:
Ctrl-C (130, one line), SIGKILL at a point of ``fit`` and ``run`` (the next writer cleans up), a full disk
(RLIMIT_FSIZE) and library output with ``--json``.
"""

from __future__ import annotations

import importlib
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from topomod.study.cli import main

ROOT = Path(__file__).resolve().parents[2]
SEED = ROOT / "study" / "seed.toml"
DATA = ROOT / "data"
#: The seed with its data path absolute, so that a copy in tmp_path finds the data.
SEED_TEXT = SEED.read_text(encoding="utf-8").replace('"../data/', f'"{DATA.as_posix()}/')
#: Small sizes for the commands that would compute (they never get that far here).
ALLOCATE = ("--set", "allocation.samples=64", "--set", "allocation.phases=1", "--set", "monte_carlo.phases=1")
FIT = ("--steps", "5", "--set", "inference.map_starts=1")
POLL = 0.05  # seconds between two looks at a subprocess's progress
DEADLINE = 600.0  # generous: the machine is shared; a test waits for an event, never for a fixed time


# -- building bad inputs ------------------------------------------------------------------------------

def _drop(text: str, table: str) -> str:
    """``text`` without the table ``[table]`` and its sub-tables."""
    out, skip = [], False
    for line in text.splitlines(keepends=True):
        header = re.match(r"^\[\[?([^\]]+)\]\]?", line)
        if header:
            name = header.group(1).strip()
            skip = name == table or name.startswith(table + ".")
        if not skip:
            out.append(line)
    return "".join(out)


def study_text(top: str = "", drop: tuple = (), replace: tuple = (), append: str = "") -> str:
    """The seed's text with top-level keys ``top`` before its first table, tables ``drop`` removed, the
    ``(old, new)`` pairs of ``replace`` applied (each must occur) and ``append`` at the end."""
    text = SEED_TEXT
    for table in drop:
        text = _drop(text, table)
    for old, new in replace:
        assert old in text, old
        text = text.replace(old, new)
    return f"{top}\n{text}\n{append}"


def _gear(pins: int) -> tuple:
    """A valid gear of ``pins`` pins: the seed's K1, pins half as wide as their spacing allows."""
    import math

    radius = 114.5
    return (("pins = 40", f"pins = {pins}"), ("teeth = 39", f"teeth = {pins - 1}"),
            ("pin_radius_mm = 5.0", f"pin_radius_mm = {0.5 * radius * math.sin(math.pi / pins)!r}"),
            ("eccentricity_mm = 2.2", f"eccentricity_mm = {0.768 * radius / pins!r}"))


def _trace(rows: list[str], header: str = "tooth,flank,phi_rad,deviation_um") -> str:
    return "# kind: profile\n" + header + "\n" + "".join(r + "\n" for r in rows)


_GOOD_ROWS = [f"1,right,{0.1 + 0.05 * i!r},{-20.0 + i!r}" for i in range(20)]

#: Bad data files for ``fit --data``: name -> text (None: the file is absent; "<folder>": a folder).
DATA_FILES = {
    "absent": None,
    "a_folder": "<folder>",
    "empty": "",
    "header_only": _trace([]),
    "unknown_columns": _trace(_GOOD_ROWS, header="tooth,side,angle,dev"),
    "not_a_number": _trace(_GOOD_ROWS[:-1] + ["1,right,0.2,abc"]),
    "nan_value": _trace(_GOOD_ROWS[:-1] + ["1,right,0.3,nan"]),
    "beyond_1_mm": _trace(_GOOD_ROWS[:-1] + ["1,right,1.5,1e9"]),
    "duplicated_row": _trace(_GOOD_ROWS + [_GOOD_ROWS[3]]),
    "too_few_rows": _trace(_GOOD_ROWS[:3]),
    "unknown_flank": _trace(_GOOD_ROWS[:-1] + ["1,middle,1.4,2.0"]),
    "lost_motion_beyond_1_degree": "# kind: lost-motion\ntorque_Nm,angle_arcsec,branch\n"
                                   + "".join(f"{10.0 * i!r},{i!r},loading\n" for i in range(19)) + "200,1e7,loading\n",
    "not_utf8": b"\xff\xfe\x00tooth,flank\n",
}


def _case(argv, fragment, study=None, files=None, id=None):
    return pytest.param(argv, fragment, study, files or {}, id=id)


#: (argv with {study}, {out}, {data} and {tmp} placeholders, fragment of the message, study text or None for
#: the seed, {relative path: text or "<folder>" or "<lock>" or "<link>"} files to create first).
CASES = [
    # -- study keys: mistyped tables (AttributeError before issue 11) and values out of range
    _case(["evaluate", "{study}"], "[requirements] in ", study_text(top="requirements = 5", drop=("requirements",)),
          id="requirements=5"),
    _case(["tolerance", "{study}"], "[requirements] in ", study_text(top="requirements = [1, 2]",
                                                                   drop=("requirements",)), id="requirements=list"),
    _case(["evaluate", "{study}"], "[[correlations]] in ", study_text(top="correlations = [1, 2]"),
          id="correlations=[1,2]"),
    _case(["tolerance", "{study}"], "[[correlations]] in ", study_text(top='correlations = "x"'),
          id="correlations=str"),
    _case(["allocate", "{study}", *ALLOCATE], "[[correlations]] in ", study_text(append="[correlations]\nx = 1\n"),
          id="correlations=table"),
    _case(["evaluate", "{study}", "--set", "correlations.x=1"], "[[correlations]] is an array of tables",
          id="set-correlations.x"),
    _case(["evaluate", "{study}"], "must name two different errors",
          study_text(append='[[correlations]]\nerrors = [["pin_radius"], "eccentricity"]\ncoefficient = 0.5\n'),
          id="correlations-errors-nested"),
    _case(["evaluate", "{study}"], "unknown key coeficient",
          study_text(append='[[correlations]]\nerrors = ["pin_radius", "pin_radial_position"]\ncoeficient = 0.5\n'),
          id="correlations-unknown-key"),
    _case(["evaluate", "{study}"], "allowed: -1 <= rho <= 1",
          study_text(append='[[correlations]]\nerrors = ["pin_radius", "pin_radial_position"]\ncoefficient = 2\n'),
          id="correlations-coefficient-2"),
    _case(["evaluate", "{study}"], "[tolerances] in ", study_text(top="tolerances = 0", drop=("tolerances",)),
          id="tolerances=0"),
    _case(["evaluate", "{study}", "--set", "tolerances.pin_radius=5"], "must be a table", id="set-tolerance-number"),
    _case(["tolerance", "{study}"], "|tolerance_um| <= 1000",
          study_text(replace=(("tolerance_um = 1.0", "tolerance_um = 1e300"),)), id="tolerance-1e300-um"),
    _case(["allocate", "{study}", *ALLOCATE], "|sigma_arcsec| <= 1200",
          study_text(replace=(("tolerance_arcsec = 5.0", "sigma_arcsec = 1e9"),)), id="sigma-1e9-arcsec"),
    _case(["run", "{study}", "--fast", "--out", "{out}"], "|min_um| <= 1000",
          study_text(replace=(("min_um = -2.0", "min_um = -2000.0"),)), id="min-2000-um"),
    _case(["evaluate", "{study}"], "must be a finite number",
          study_text(replace=(("tolerance_um = 1.0", "tolerance_um = nan"),)), id="tolerance-nan"),
    _case(["evaluate", "{study}"], "[requirements] backlash_arcmin target",
          study_text(replace=(("backlash_arcmin = { max = 2.8 }", 'backlash_arcmin = { max = 2.8, target = "x" }'),)),
          id="requirement-target-str"),
    _case(["evaluate", "{study}", "--set", "requirements.backlash_arcmin=5"], "allowed: { max = X }",
          id="set-requirement-number"),
    _case(["evaluate", "{study}", "--set", "requirements.bogus={ max = 1 }"], "unknown requirement",
          id="set-requirement-unknown"),
    _case(["evaluate", "{study}", "--set", "inference.priors.rotation_rad=5"], "[inference.priors]",
          id="set-prior-number"),
    _case(["evaluate", "{study}", "--set", "inference.data.files=5"], "[inference.data]", id="set-data-files-number"),
    _case(["evaluate", "{study}", "--set", "allocation.cost.pin_radius=true"], "a finite weight > 0",
          id="set-cost-bool"),
    _case(["evaluate", "{study}", "--set", "gear.pin_radius_mm=inf"], "pin_radius_mm", id="set-inf"),
    _case(["evaluate", "{study}", "--set", "options.hertz=wrong"], "corrected", id="set-unknown-name"),
    _case(["evaluate", "{study}", "--set", "material.poisson_ratio=0.7"], "poisson_ratio", id="set-poisson"),
    _case(["evaluate", "{study}", "--set", "material.disc_poisson_ratio=0.7"], "disc_poisson_ratio = 0.7",
          id="set-disc-poisson"),
    _case(["evaluate", "{study}", "--set", "material.pin_youngs_modulus_MPa=-2e5"], "pin_youngs_modulus_MPa = -2",
          id="set-pin-modulus"),
    _case(["tolerance", "{study}", "--set", "monte_carlo.sobol_samples=100"], "sobol_samples = 100",
          id="set-sobol-100"),
    _case(["allocate", "{study}", "--set", "allocation.target=2"], "target", id="set-target-2"),
    _case(["fit", "{study}", "--set", "inference.noise=cauchy"], "noise", id="set-noise-unknown"),
    _case(["evaluate", "{study}", "--set", "gear.pins=10000", "--set", "gear.teeth=9999"], "K1",
          id="10000-pins-seed-geometry"),
    _case(["tolerance", "{study}", "--set", "gear.pins=10000", "--set", "gear.teeth=9999"], "K1",
          id="10000-pins-seed-geometry-tolerance"),
    _case(["evaluate", "{study}"], "unknown table [bogus]", study_text(append="[bogus]\nx = 1\n"), id="unknown-table"),
    _case(["evaluate", "{study}"], "TOML syntax error", study_text(append="[gear\n"), id="toml-syntax"),
    _case(["evaluate", "{study}"], "[study] in ", study_text(top='study = "x"', drop=("study",)), id="study=str"),
    _case(["fit", "{study}", *FIT], "[inference.data]",
          study_text(replace=((f"{DATA.as_posix()}/profile_seed.csv", "{tmp}/absent.csv"),)), id="study-data-absent"),
    _case(["evaluate", "{tmp}/absent.toml"], "cannot read study file", id="study-absent"),
    _case(["evaluate", "{tmp}/folder.toml"], "cannot read study file", files={"folder.toml": "<folder>"},
          id="study-is-a-folder"),
    _case(["evaluate", "{tmp}/latin1.toml"], "not UTF-8", files={"latin1.toml": b"title = \"\xe9\"\n"},
          id="study-not-utf8"),
    # -- design limits of the methods (Sobol dimension), before any computing
    _case(["tolerance", "{study}", "--samples", "16"], "the Sobol-index design", study_text(replace=_gear(6000)),
          id="6000-pins-tolerance-sobol"),
    _case(["tolerance", "{study}", "--samples", "16", "--no-sobol", "--qmc"], "scrambled Sobol points",
          study_text(replace=_gear(6000)), id="6000-pins-tolerance-qmc"),
    _case(["tolerance", "{study}", "--samples", "16", "--no-sobol"], "scrambled Sobol points",
          study_text(replace=_gear(6000) + (('method = "mc"', 'method = "qmc"'),)), id="6000-pins-study-qmc"),
    _case(["allocate", "{study}", *ALLOCATE], "scrambled Sobol points", study_text(replace=_gear(6000)),
          id="6000-pins-allocate"),
    _case(["run", "{study}", "--fast", "--out", "{out}"], "the Sobol-index design", study_text(replace=_gear(6000)),
          id="6000-pins-run"),
    _case(["tolerance", "{study}", "--samples", "16"], "the Sobol-index design", study_text(replace=_gear(3000)),
          id="3000-pins-tolerance-sobol"),
    # -- data files named by an option
    *[_case(["fit", "{study}", "--data", "{data}", "--out", "{out}", *FIT], "data.csv", id=f"data-{name}")
      for name in DATA_FILES],
    _case(["fit", "{study}", "--data", str(DATA / "profile_seed.csv"), "--kind", "lost-motion", "--out", "{out}",
           *FIT], "lost-motion", id="data-kind-mismatch"),
    _case(["fit", "{study}", "--data", str(DATA / "profile_seed.csv"), "--walkers", "3", "--out", "{out}", *FIT],
          "--walkers 3", id="walkers-too-few"),
    # -- options
    _case(["run", "{study}", "--seed", "-1"], "--seed", id="seed-negative"),
    _case(["fit", "{study}", "--steps", "0"], "--steps 0 is out of range; allowed: >= 1", id="steps-0"),
    _case(["fit", "{study}", "--walkers", "x"], "must be an integer, >= 4", id="walkers-x"),
    _case(["tolerance", "{study}", "--phases", "2000"], "1 <= phases <= 1024", id="phases-2000"),
    _case(["tolerance", "{study}", "--sobol-samples", "1"], "a power of two >= 16", id="sobol-samples-1"),
    _case(["tolerance", "{study}", "--samples", "0"], "allowed: >= 1", id="samples-0"),
    _case(["tolerance", "{study}", "--stop-halfwidth", "0.7"], "--stop-halfwidth", id="stop-halfwidth-0.7"),
    _case(["tolerance", "{study}", "--scheduler-timeout", "0"], "--scheduler-timeout", id="scheduler-timeout-0"),
    _case(["tolerance", "{study}", "--workers", "0"], "positive integer", id="workers-0"),
    _case(["simulate", "{study}", "--kind", "profile", "--seed", "1", "--noise", "-1", "--out", "{out}"], "--noise",
          id="noise-negative"),
    _case(["simulate", "{study}", "--kind", "profile", "--seed", "1", "--outliers", "0.6", "--out", "{out}"],
          "--outliers", id="outliers-0.6"),
    _case(["simulate", "{study}", "--kind", "bogus", "--seed", "1", "--out", "{out}"], "invalid choice",
          id="kind-bogus"),
    _case(["evaluate", "{study}", "--phase-deg", "nan"], "--phase-deg", id="phase-deg-nan"),
    _case(["evaluate", "{study}", "--bogus"], "unrecognized arguments", id="unknown-option"),
    _case(["bogus"], "invalid choice", id="unknown-command"),
    # -- output paths, each refused before any computing
    _case(["run", "{study}", "--fast", "--out", "{tmp}/a_file"], "exists and is not a folder",
          files={"a_file": "keep me"}, id="run-out-a-file"),
    _case(["run", "{study}", "--fast", "--out", "{tmp}/full"], "not empty", files={"full/x": "keep me"},
          id="run-out-not-empty"),
    _case(["run", "{study}", "--fast", "--out", "{tmp}/a_file/report"], "is not a folder",
          files={"a_file": "keep me"}, id="run-out-below-a-file"),
    _case(["run", "{study}", "--fast", "--out", "{tmp}/link"], "broken symbolic link",
          files={"link": "<link>"}, id="run-out-broken-link"),
    _case(["run", "{study}", "--fast", "--out", "{tmp}/busy"], "is being written by PID",
          files={".busy.lock": "<lock>"}, id="run-out-locked"),
    _case(["fit", "{study}", "--out", "{tmp}/a_file", *FIT], "exists and is not a folder",
          files={"a_file": "keep me"}, id="fit-out-a-file"),
    _case(["fit", "{study}", "--out", "{tmp}/a_file/fit", *FIT], "is not a folder", files={"a_file": "keep me"},
          id="fit-out-below-a-file"),
    _case(["fit", "{study}", "--out", "{tmp}/old", *FIT], "holds a previous chain",
          files={"old/chain.h5": "a chain"}, id="fit-out-has-a-chain"),
    _case(["fit", "{study}", "--out", "{tmp}/old", "--resume", *FIT], "cannot resume",
          files={"old/chain.h5": "not HDF5"}, id="fit-resume-not-hdf5"),
    _case(["allocate", "{study}", *ALLOCATE, "--out", "{tmp}/folder"], "is a folder; a file name is needed",
          files={"folder/x": "keep me"}, id="allocate-out-a-folder"),
    _case(["allocate", "{study}", *ALLOCATE, "--out", "{tmp}/a_file/allocation.json"], "is not a folder",
          files={"a_file": "keep me"}, id="allocate-out-below-a-file"),
    _case(["allocate", "{study}", *ALLOCATE, "--out", "{tmp}/link"], "broken symbolic link", files={"link": "<link>"},
          id="allocate-out-broken-link"),
    _case(["simulate", "{study}", "--kind", "profile", "--seed", "1", "--out", "{tmp}/folder"], "is a folder",
          files={"folder/x": "keep me"}, id="simulate-out-a-folder"),
    _case(["simulate", "{study}", "--kind", "lost-motion", "--seed", "1", "--out", "{tmp}/a_file/x.csv"],
          "is not a folder", files={"a_file": "keep me"}, id="simulate-out-below-a-file"),
    _case(["simulate", "{study}", "--kind", "profile", "--seed", "1", "--out", "{tmp}/busy.csv"],
          "is being written by PID", files={".busy.csv.lock": "<lock>"}, id="simulate-out-locked"),
    # a previous result is never overwritten
    _case(["allocate", "{study}", *ALLOCATE, "--out", "{tmp}/allocation.json"], "exists (a previous result",
          files={"allocation.json": "{}"}, id="allocate-out-exists"),
    _case(["simulate", "{study}", "--kind", "lost-motion", "--seed", "1", "--out", "{tmp}/old.csv"],
          "exists (a previous result", files={"old.csv": "keep me"}, id="simulate-out-exists"),
]


def _make(root: Path, files: dict, study: str | None) -> Path:
    """Create the inputs of a case under ``root``; returns the study file."""
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        if text == "<folder>":
            path.mkdir()
        elif text == "<link>":
            path.symlink_to(root / "nowhere")
        elif text == "<lock>":  # held by this (live) process
            path.write_text(json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "command": "a test"}))
        else:
            (path.write_bytes if isinstance(text, bytes) else path.write_text)(text)
    path = root / "study.toml"
    path.write_text((study or SEED_TEXT).replace("{tmp}", root.as_posix()), encoding="utf-8")
    return path


def _tree(root: Path) -> dict:
    """Every path under ``root`` (links not followed) with its bytes (None for a folder or link)."""
    return {str(p.relative_to(root)): (p.read_bytes() if p.is_file() and not p.is_symlink() else None)
            for p in sorted(root.rglob("*"))}


class Computing(Exception):
    """Raised by the entry points of the computing in the table: a bad input must be refused before them."""


@pytest.fixture
def no_computing(monkeypatch):
    """Every entry point of the computing raises Computing (which main() would end with status 4, not 2)."""
    def refuse(*args, **kwargs):
        raise Computing("the computing started before the bad input was refused")

    targets = ("topomod.study.nominal.records.evaluate_study", "topomod.study.run.build_records",
               "topomod.study.tolerance.propagation.run_tolerance", "topomod.study.tolerance.allocation.allocate",
               "topomod.inference.fit.map_estimate", "topomod.inference.simulate.simulate_profile",
               "topomod.inference.simulate.simulate_lost_motion")
    for target in targets:  # imported before any patch: a module importing a patched name would keep the patch
        importlib.import_module(target.rpartition(".")[0])
    for target in targets:
        monkeypatch.setattr(target, refuse)


@pytest.mark.parametrize("argv, fragment, study, files", CASES)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(capsys, tmp_path, no_computing, argv, fragment, study,
                                                         files, request):
    name = request.node.callspec.id
    if name.startswith("data-") and name.removeprefix("data-") in DATA_FILES:
        text = DATA_FILES[name.removeprefix("data-")]
        if text is not None:
            files = files | {"data.csv": text}
    study_path = _make(tmp_path, files, study)
    before = _tree(tmp_path)
    fill = {"{study}": str(study_path), "{out}": str(tmp_path / "out"), "{data}": str(tmp_path / "data.csv"),
            "{tmp}": str(tmp_path)}
    args = [fill.get(a, a.replace("{tmp}", str(tmp_path))) for a in argv]
    status = main(args)
    out, err = capsys.readouterr()
    assert status == 2, err
    assert fragment in err, err
    assert err.startswith("topomod: error: ") and len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err and out == ""
    assert not re.search(r"\.[a-z0-9_]{8}\.tmp\b", err), f"a temporary file named: {err}"
    assert _tree(tmp_path) == before  # nothing written, nothing left: no output, no temporary, no lock


def test_the_table_has_at_least_60_cases():
    assert len(CASES) >= 60


def test_messages_name_the_output_the_user_gave(capsys, tmp_path, no_computing):
    (tmp_path / "a_file").write_text("keep me")
    for argv in (["allocate", str(SEED), *ALLOCATE, "--out", str(tmp_path / "a_file" / "x.json")],
                 ["simulate", str(SEED), "--kind", "profile", "--seed", "1", "--out", str(tmp_path / "a_file" / "x")],
                 ["fit", str(SEED), "--out", str(tmp_path / "a_file"), *FIT]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert argv[argv.index("--out") + 1] in err and ".lock" not in err, err


# -- orphans of a killed writer -------------------------------------------------------------------------

def _dead_pid() -> int:
    """The PID of a process that has ended."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_the_next_run_removes_the_report_folder_of_a_killed_run(capsys, tmp_path, monkeypatch):
    """A run killed while writing its report leaves ``.<run>.<random>.tmp`` and its lock (dead PID) beside the
    report folder; the next run into that parent removes both kinds of leftover it may (the temporary folder, and
    the stale lock of its own target) before computing, one note each, and keeps what a live writer holds."""
    parent = tmp_path / "reports"
    parent.mkdir()
    killed = parent / ".20261221T000000Z-0123abcd.k2j4_x9q.tmp"
    (killed / "figures").mkdir(parents=True)
    (killed / "index.html").write_text("half a report")
    (parent / ".20261221T000000Z-0123abcd.lock").write_text(json.dumps(
        {"pid": _dead_pid(), "host": socket.gethostname(), "command": "topomod run"}))
    live = parent / ".busy.abcdefgh.tmp"  # another writer's, still running (its lock holds a live PID, pytest's parent)
    live.mkdir()
    (parent / ".busy.lock").write_text(json.dumps({"pid": os.getppid(), "host": socket.gethostname()}))
    unlocked = parent / ".other.zzzzzzzz.tmp"  # no lock at all: its writer is gone
    unlocked.mkdir()

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("topomod.study.run.build_records", interrupt)
    status = main(["run", str(SEED), "--fast", "--out", str(parent / "next")])
    err = capsys.readouterr().err
    assert status == 130 and err.strip().splitlines()[-1] == "topomod: interrupted (Ctrl-C)"
    assert not killed.exists() and not unlocked.exists() and live.is_dir()
    assert sum("removed" in line and "no longer runs" in line for line in err.splitlines()) == 2
    assert sorted(p.name for p in parent.iterdir()) == [".20261221T000000Z-0123abcd.lock", ".busy.abcdefgh.tmp",
                                                        ".busy.lock"]


# -- --json: stdout holds the one JSON object, whatever a library prints ---------------------------------------

def _noisy(original):
    def wrapped(*args, **kwargs):
        print("library noise on sys.stdout")
        sys.stdout.flush()
        os.write(1, b"C library noise on descriptor 1\n")
        return original(*args, **kwargs)
    return wrapped


def test_json_stdout_is_the_object_alone_when_a_library_prints(capfd, monkeypatch):
    import topomod.study.nominal.records as records

    monkeypatch.setattr(records, "evaluate_study", _noisy(records.evaluate_study))
    assert main(["evaluate", str(SEED), "--json"]) == 0
    out, err = capfd.readouterr()
    assert json.loads(out)["teeth_in_contact"] == 14
    assert "library noise on sys.stdout" in err and "C library noise on descriptor 1" in err
    # without --json the text output is stdout's, as before
    assert main(["evaluate", str(SEED)]) == 0
    out, _ = capfd.readouterr()
    assert "library noise on sys.stdout" in out and "teeth in contact" in out


def test_fit_json_stdout_parses_as_one_object(capfd, monkeypatch, tmp_path):
    """A short fit (few MAP evaluations, 2 steps) with emcee's sampling made noisy on both stdouts."""
    import topomod.inference.fit as fit

    monkeypatch.setattr(fit, "MAP_EVALUATIONS", 40)
    monkeypatch.setattr(fit, "run_emcee", _noisy(fit.run_emcee))
    status = main(["fit", str(SEED), "--json", "--steps", "2", "--set", "inference.map_starts=1",
                   "--out", str(tmp_path / "fit")])
    out, err = capfd.readouterr()
    assert status == 0, err
    record, end = json.JSONDecoder().raw_decode(out)
    assert out[end:].strip() == "" and record["diagnostics"]["n_steps"] == 2
    assert "library noise on sys.stdout" in err and "C library noise" in err


# -- faults of a running command, in subprocesses --------------------------------------------------------

def _topomod(*argv, preexec_fn=None, **kwargs):
    return subprocess.Popen([sys.executable, "-m", "topomod", *map(str, argv)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=preexec_fn, **kwargs)


def _wait_for(condition, proc, what: str):
    """Poll ``condition()`` until it holds; fail if ``proc`` ends first or after DEADLINE seconds."""
    end = time.monotonic() + DEADLINE
    while not condition():
        if proc.poll() is not None:
            pytest.fail(f"the command ended ({proc.returncode}) before {what}: {proc.stderr.read()}")
        if time.monotonic() > end:
            proc.kill()
            pytest.fail(f"no {what} within {DEADLINE} s")
        time.sleep(POLL)


def test_ctrl_c_during_fit_is_130_one_line_and_leaves_nothing(tmp_path):
    out = tmp_path / "fit"
    proc = _topomod("fit", SEED, "--out", out, "--quiet", "--set", "inference.map_starts=2")
    lock = tmp_path / ".fit.lock"
    _wait_for(lock.exists, proc, "the lock of --out (the fit holds it from its first check)")
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=DEADLINE)
    assert proc.returncode == 130, stderr
    assert stderr.strip().splitlines() == ["topomod: interrupted (Ctrl-C)"] and stdout == ""
    assert list(tmp_path.iterdir()) == []  # no lock, no folder, no temporary


def test_ctrl_c_inside_an_exec_of_a_string_is_still_130(tmp_path):
    """The cause of the Ctrl-C test's flake (about 3 runs in 20 exited -2, killed by SIGINT, after printing the
    line): a KeyboardInterrupt that propagates out of ``exec`` of a string (dataclasses and numba build code that
    way) makes CPython kill itself by SIGINT at exit, whatever main returned, when it runs a module with -m (as
    ``python -m topomod`` and this test's subprocesses; a script file exits by Py_Exit before that check).  Made
    deterministic: the command's work raises the interrupt inside such an exec; the process must end as main
    says, 130 and the one line."""
    script = tmp_path / "interrupted.py"
    script.write_text("import sys\n"
                      "import topomod.study.cli as cli\n"
                      "def work(args):\n"
                      "    exec('raise KeyboardInterrupt')\n"
                      "cli.COMMANDS['evaluate'] = (*cli.COMMANDS['evaluate'][:2], work)\n"
                      f"sys.exit(cli.main(['evaluate', {str(SEED)!r}]))\n", encoding="utf-8")
    proc = subprocess.run([sys.executable, "-m", "interrupted"], capture_output=True, text=True, timeout=DEADLINE,
                          cwd=tmp_path)
    assert proc.returncode == 130, proc.stderr
    assert proc.stderr.strip().splitlines() == ["topomod: interrupted (Ctrl-C)"] and proc.stdout == ""


def _iteration(chain: Path) -> int:
    import h5py

    with h5py.File(chain, "r") as f:
        return int(f["mcmc"].attrs["iteration"])


@pytest.mark.slow
def test_sigkill_during_fit_keeps_the_last_checkpoint_and_the_next_fit_resumes(capsys, tmp_path):
    """SIGKILL once the first checkpoint is there: the chain is a complete checkpoint, the lock is stale; the
    next fit --resume takes the lock over, removes a temporary checkpoint the killed one left, and continues."""
    out = tmp_path / "fit"
    argv = ["fit", str(SEED), "--out", str(out), "--quiet", "--set", "inference.map_starts=1",
            "--set", "inference.check_every=10"]
    proc = _topomod(*argv, "--steps", "100000")
    chain = out / "chain.h5"
    _wait_for(chain.exists, proc, "the first checkpoint")
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=DEADLINE)
    held = _iteration(chain)
    assert held >= 10 and held % 10 == 0
    orphan = out / ".chain.h5.zzzzzzzz.tmp"  # as a kill during a checkpoint's write leaves it
    orphan.write_bytes(b"half a checkpoint")
    status = main([*argv, "--resume", "--steps", str(held + 10), "--json"])
    stdout, err = capsys.readouterr()
    assert status == 0, err
    assert json.loads(stdout)["diagnostics"]["n_steps"] == held + 10
    assert "taken over" in err and f"removed {orphan}" in err and not orphan.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fit"]
    assert sorted(p.name for p in out.iterdir()) == ["chain.h5", "fit.json"]


@pytest.mark.slow
def test_sigkill_during_run_leaves_a_stale_lock_that_the_next_run_takes_over(capsys, tmp_path, monkeypatch):
    out = tmp_path / "report"
    proc = _topomod("run", SEED, "--fast", "--out", out)
    lines = []

    def tolerance_started():
        line = proc.stderr.readline()  # blocks until the next progress line (or the end: then poll() says so)
        lines.append(line)
        return "tolerance: Monte Carlo: started" in line
    _wait_for(tolerance_started, proc, "the tolerance study")
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=DEADLINE)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".report.lock"]  # no report, no temporary folder

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("topomod.study.run.build_records", interrupt)
    assert main(["run", str(SEED), "--fast", "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert "which no longer runs; taken over" in err
    assert list(tmp_path.iterdir()) == []


def _file_size_limit(limit: int):
    def apply():
        import resource

        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return apply


def test_a_full_disk_in_simulate_is_exit_2_naming_the_file(tmp_path):
    """RLIMIT_FSIZE of 1000 bytes: the CSV cannot be written (EFBIG, as a full disk's ENOSPC)."""
    target = tmp_path / "sim" / "profile.csv"
    proc = _topomod("simulate", SEED, "--kind", "profile", "--seed", "1", "--out", target,
                    preexec_fn=_file_size_limit(1000))
    stdout, stderr = proc.communicate(timeout=DEADLINE)
    assert proc.returncode == 2, stderr
    assert stderr.strip().splitlines() == [f"topomod: error: {target}: File too large"] and stdout == ""
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_a_full_disk_in_fit_is_exit_2_not_a_segfault(tmp_path):
    """The HDF5 checkpoint grows past RLIMIT_FSIZE: one line naming chain.h5 (it was a segfault inside HDF5)."""
    out = tmp_path / "fit"
    proc = _topomod("fit", SEED, "--out", out, "--quiet", "--steps", "400", "--set", "inference.map_starts=1",
                    "--set", "inference.check_every=10", preexec_fn=_file_size_limit(100_000))
    stdout, stderr = proc.communicate(timeout=DEADLINE)
    assert proc.returncode == 2, stderr
    assert stderr.strip().splitlines() == [f"topomod: error: {out / 'chain.h5'}: File too large"]
    assert not list(tmp_path.rglob("*.tmp")) and not list(tmp_path.rglob("*.lock"))
    assert not (out / "fit.json").exists()


@pytest.mark.slow
def test_a_full_disk_in_run_is_exit_2_naming_the_report_folder(tmp_path):
    out = tmp_path / "report"
    proc = _topomod("run", SEED, "--fast", "--quiet", "--out", out, preexec_fn=_file_size_limit(20_000))
    stdout, stderr = proc.communicate(timeout=DEADLINE)
    assert proc.returncode == 2, stderr
    (line,) = stderr.strip().splitlines()
    assert line.startswith(f"topomod: error: {out}: File too large (writing the report")
    assert list(tmp_path.iterdir()) == []


def test_a_full_disk_in_allocate_is_exit_2_naming_the_file(tmp_path):
    """allocate --out under a 1000-byte file-size limit: the computing runs, the write fails, one line names the
    --out file; no file, no temporary, no lock is left."""
    target = tmp_path / "allocation.json"
    proc = _topomod("allocate", SEED, *ALLOCATE, "--set", "allocation.target=0.3", "--quiet", "--out", target,
                    preexec_fn=_file_size_limit(1000))
    stdout, stderr = proc.communicate(timeout=DEADLINE)
    assert proc.returncode == 2, stderr
    assert stderr.strip().splitlines() == [f"topomod: error: {target}: File too large"] and stdout == ""
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root writes into a read-only folder")
def test_an_unwritable_out_is_refused_before_computing(capsys, tmp_path, no_computing):
    folder = tmp_path / "read_only"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        for argv in (["simulate", str(SEED), "--kind", "profile", "--seed", "1", "--out", str(folder / "x.csv")],
                     ["run", str(SEED), "--fast", "--out", str(folder / "report")],
                     ["fit", str(SEED), "--out", str(folder / "fit"), *FIT]):
            assert main(argv) == 2
            err = capsys.readouterr().err
            assert f"no permission to write in {folder}" in err and len(err.strip().splitlines()) == 1
        assert list(folder.iterdir()) == []
    finally:
        folder.chmod(0o755)
