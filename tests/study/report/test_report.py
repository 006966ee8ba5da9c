"""Tests of study/report.py, study/report_tolerance.py, study/report_inference.py, study/figures.py and
study/figures_inference.py: golden Markdown, self-contained HTML, atomic writing, the tolerance-study
sections, the identification section.

The golden file tests/reference/seed_report.md is the Markdown report of study/seed.toml with
``fast=True``.  It is regenerated only on purpose, after reading the diff and checking that every
changed number is intended::

    TOPOMOD_UPDATE_GOLDEN=1 .venv/bin/python -m pytest tests/study/report/test_report.py -k golden

(the test then rewrites the file and skips; commit the new file with the change that caused it).  It is rendered
with GOLDEN_MANIFEST, a fixed manifest, so the provenance in its header (time, commit, run id) does not change
per run.
Files are located from this file and written to tmp_path, never the working directory.
"""

from __future__ import annotations

import base64
import dataclasses
import difflib
import html
import io
import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import matplotlib.image
import matplotlib.text
import numpy as np
import pandas as pd
import pytest
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from topomod.study.report import figures
from topomod.study.report import figures_inference
from topomod.study.report import numbers
from topomod.study.report import render as report
from topomod.study.report import inference as report_inference
from topomod.study.report import tolerance as report_tolerance
from topomod.study.run import build_records
from topomod.study.studyfile.schema import load_study, load_study_text
from topomod.study.studyfile.tolerances import SENSED_OUTPUTS

ROOT = Path(__file__).resolve().parents[3]
SEED = ROOT / "study" / "seed.toml"
GOLDEN = ROOT / "tests" / "reference" / "seed_report.md"
PNG = b"\x89PNG\r\n\x1a\n"
HOSTILE_TITLE = "<script>alert(1)</script>"
HOSTILE_DESCRIPTION = "<img src=x onerror=alert(2)>"
TOLERANCE_HEADINGS = ("## Tolerance study", "### Output distributions", "### Violation probabilities",
                      "### Sobol indices", "### Contribution table", "### Tolerance allocation",
                      "### Estimate against sample count")
FIT_HEADINGS = ("## Identification of the as-ground modification", "### Sampler and diagnostics", "### Parameters",
                "### Fit to the data",
                "### Notes of the fit", "### Derived outputs")
TOLERANCE_TABLES_OF_THE_SEED = ("tolerances", "tolerance_outputs", "violations", "convergence", "phase_policy",
                                "sobol", "contributions", "allocation", "allocation_requirements")


def _without_tables(text: str, drop) -> str:
    """The study text without the TOML tables whose header starts with one of ``drop``."""
    out, skip = [], False
    for line in text.splitlines(keepends=True):
        if line.startswith("["):
            skip = line.startswith(tuple(drop))
        if not skip:
            out.append(line)
    return "".join(out)


@pytest.fixture(scope="module")
def records():
    return build_records(load_study(SEED), fast=True)


@pytest.fixture(scope="module")
def seed_pngs(records):
    """Every figure of the seed records, rendered once for the module (about 13 s): the figure makers' output."""
    return {"figures": figures.make_figures(records), "inference": figures_inference.make_inference_figures(records)}


@pytest.fixture
def rendered_once(monkeypatch, seed_pngs):
    """write_report takes the module's one rendering of the seed figures instead of drawing them again: for the
    tests of the report directory (files, atomicity), not of the figures (those are tested on seed_pngs)."""
    cached = lambda part: lambda records, on_figure=None: dict(seed_pngs[part])
    monkeypatch.setattr(report, "make_figures", cached("figures"))
    monkeypatch.setattr(report, "make_inference_figures", cached("inference"))


@pytest.fixture(scope="module")
def nominal_records():
    """The seed without [tolerances.*], [requirements], [monte_carlo], [allocation] and [inference*]: no
    tolerance study and no fit."""
    text = _without_tables(SEED.read_text(encoding="utf-8"),
                           ("[tolerances", "[requirements]", "[monte_carlo]", "[allocation]", "[inference"))
    study = load_study_text(text, name="nominal")
    assert study.tolerances is None and not study.requirements and not study.inference.data
    return build_records(study, fast=True)


@pytest.fixture(scope="module")
def hostile(records):
    """The seed with a script as title and an image tag as description, given by an override."""
    text = SEED.read_text(encoding="utf-8")
    text = re.sub(r'^title = ".*"$', f'title = "{HOSTILE_TITLE}"', text, count=1, flags=re.M)
    study = load_study_text(text, name="hostile", overrides=[f'study.description="{HOSTILE_DESCRIPTION}"'],
                            base=SEED.parent)
    assert study.title == HOSTILE_TITLE
    return dataclasses.replace(records, study=study, notes=["<b>bold</b> & <i>note</i>"])


# -- Markdown ------------------------------------------------------------------------------------

#: A Monte Carlo or MCMC number of a rerun may differ from the golden one by this many combined standard
#: errors (sqrt(2) se: both are estimates): at 5 a pass fails by chance with probability 6e-7 per number.
GOLDEN_SE = 5.0
_MARKED = re.compile(re.escape(numbers.MARK_OPEN) + "([^" + numbers.MARK_SEP + "]*)" + re.escape(numbers.MARK_SEP)
                     + "([^" + numbers.MARK_CLOSE + "]*)" + re.escape(numbers.MARK_CLOSE))
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?"


def _quantum(text: str) -> float:
    """The unit of the last printed digit of a number; for a whole number without a decimal point, the unit of
    its last non-zero digit (an estimate may be rounded to tens or hundreds: 470 for 468)."""
    mantissa, _, exponent = text.lower().partition("e")
    whole, point, decimals = mantissa.partition(".")
    if not point and not exponent:
        digits = whole.lstrip("+-")
        return 10.0 ** (len(digits) - len(digits.rstrip("0"))) if digits.strip("0") else 1.0
    return 10.0 ** (int(exponent or 0) - len(decimals))


def _strip_marks(marked: str) -> str:
    return _MARKED.sub(lambda m: m.group(1), marked)


def golden_problems(marked: str, golden: str) -> list[str]:
    """Compare a marked rendering (topomod.study.report.render.marked_estimates) with a plain golden text, line by line:
    the deterministic text exactly; each estimate within GOLDEN_SE combined standard errors (plus half a unit
    of the last printed digit of both); each word decided by an estimate one of its alternatives."""
    new, old = marked.splitlines(), golden.splitlines()
    if len(new) != len(old):
        return [f"{len(new)} lines rendered, {len(old)} in the golden file"]
    problems = []
    for number, (line, expected) in enumerate(zip(new, old), 1):
        pattern, checks, end = [], [], 0
        for m in _MARKED.finditer(line):
            pattern.append(re.escape(line[end:m.start()]))
            text, info = m.groups()
            if info.startswith("choice:"):
                alternatives = json.loads(base64.b64decode(info[len("choice:"):]))
                pattern.append("(" + "|".join(re.escape(report._md(a)) for a in alternatives) + ")")
                checks.append(None)
            else:
                value, se = (float(x) for x in info.split(numbers.MARK_SEP))
                pattern.append(f"({_NUMBER})")
                checks.append((text, value, se))
            end = m.end()
        pattern.append(re.escape(line[end:]))
        found = re.fullmatch("".join(pattern), expected)
        if found is None:
            problems.append(f"line {number}: text differs\n  golden: {expected}\n  now:    {_strip_marks(line)}")
            continue
        for got, check in zip(found.groups(), checks):
            if check is None:
                continue
            text, value, se = check
            # a whole number's trailing zeros may be rounding, but no coarser than its error allows
            rounding = min(_quantum(got), 10.0 ** (math.floor(math.log10(se)) + 1))
            allowed = GOLDEN_SE * math.sqrt(2.0) * se + 0.5 * (rounding + _quantum(text))
            if abs(float(got) - value) > allowed:
                problems.append(f"line {number}: {text} (se {se:.3g}) against the golden {got}: differs by "
                                f"{abs(float(got) - value) / se:.1f} se, more than {GOLDEN_SE:g} sqrt(2) se")
    return problems


#: The manifest the golden report is rendered with: the provenance that changes per run (time, commit, run id) is
#: fixed here, so the golden file tests the header's format, not this run's clock or checkout.
GOLDEN_MANIFEST = {"run_id": "20261221T120000Z-0123abcd", "created_utc": "2026-12-21T12:00:00+00:00", "seed": 0,
                   "code": {"version": "0.1.0", "commit": "0123456789abcdef0123456789abcdef01234567", "dirty": False},
                   "command": ["topomod", "run", "study/seed.toml", "--fast"],
                   "study": {"sha256": None}}  # None: the header falls back on the records' sha256


def test_markdown_matches_golden(records):
    """Deterministic text exactly; Monte Carlo and MCMC numbers within their standard error (see golden_problems)."""
    with numbers.marked_estimates():
        marked = report.render_markdown(records, GOLDEN_MANIFEST)
    text = report.render_markdown(records, GOLDEN_MANIFEST)
    assert _strip_marks(marked) == text, "the marked rendering is the report with marks"
    if os.environ.get("TOPOMOD_UPDATE_GOLDEN") == "1":
        GOLDEN.parent.mkdir(exist_ok=True)
        GOLDEN.write_text(text, encoding="utf-8", newline="\n")
        pytest.skip(f"golden file {GOLDEN.name} rewritten (TOPOMOD_UPDATE_GOLDEN=1)")
    expected = GOLDEN.read_text(encoding="utf-8")
    problems = golden_problems(marked, expected)
    if problems:
        diff = "".join(difflib.unified_diff(expected.splitlines(True), text.splitlines(True),
                                            fromfile=f"golden {GOLDEN.name}", tofile="render_markdown(seed)"))
        pytest.fail("report differs from the golden file (see the module docstring to update):\n"
                    + "\n".join(problems) + f"\n\nfull diff:\n{diff}", pytrace=False)


def test_golden_comparison_can_fail():
    """The comparison is not a check that always passes: a number moved by 10 combined errors, a changed word and
    a word outside its alternatives are caught; a number moved by one error and an alternative word pass."""
    with numbers.marked_estimates():
        line = (f"p = {numbers.estimate(0.5, 0.01, '.3f')} after {numbers.estimate(128, 4.0, integer=True)} draws, status "
                f"{numbers.choice('unreliable', ['unreliable', 'tentative'])}.")
    assert _strip_marks(line) == "p = 0.500 after 128 draws, status unreliable."
    assert golden_problems(line, "p = 0.500 after 128 draws, status unreliable.") == []
    assert golden_problems(line, "p = 0.514 after 122 draws, status tentative.") == []
    assert golden_problems(line, "p = 0.64 after 128 draws, status unreliable.")  # 14 se
    assert golden_problems(line, "p = 0.500 after 200 draws, status unreliable.")  # 18 se, 200 not a rounded 128
    assert golden_problems(line, "p = 0.500 after 128 draws, status converged.")  # not an alternative
    assert golden_problems(line, "p = 0.500 after 128 samples, status unreliable.")  # deterministic text
    assert golden_problems(line + "\nmore", "p = 0.500 after 128 draws, status unreliable.")  # line count


@pytest.mark.parametrize("value, se, spec, text", [
    (0.039571, 1.8e-5, ".5g", "0.039571"), (2.3272e-4, 2.6e-8, ".4e", "2.32720e-04"), (2005.83, 11.0, ".2f", "2006"),
    (1558.52, 0.5, ".2f", "1558.5"), (4.004, 0.306, ".3f", "4.00"), (-1e-4, 0.01, ".3f", "0.000"),
    (7.0048, 0.0035, ".4f", "7.0048"), (0.0029402, 2e-6, ".5g", "0.0029402"), (3.0, float("nan"), ".2f", "3.00"),
    (1234.5, 150.0, ".1f", "1230"), (0.1234, 0.04, ".3f", "0.12")])
def test_estimates_print_the_digits_their_error_supports(value, se, spec, text):
    """The last digit is at the decade of the error's leading digit, one finer when that digit is 1..3.5."""
    assert numbers.estimate(value, se, spec) == text


def test_markdown_is_pure(records):
    text = report.render_markdown(records)
    assert text == report.render_markdown(records)
    assert str(ROOT) not in text and str(SEED) not in text
    assert not re.search(r"\b20\d\d-\d\d-\d\d\b", text), "no dates in the report text"


def test_markdown_shows_every_summary_key_and_the_seed_discrepancy(records):
    text = report.render_markdown(records)
    s = records.summary
    for key in s:
        assert f"| {key} |" in text, key
    assert f"| max_contact_force_N | {s['max_contact_force_N']:.2f} | N |" in text
    assert f"| lost_motion_arcmin | {s['lost_motion_arcmin']:.4f} | arcmin |" in text
    assert f"rotation_rad = {s['rotation_rad']:.4e} rad" in text
    assert "The seed's F_max = 393.27 N does not follow from its inputs" in text
    assert f"The results use the '{s['clearance_model']}' clearance model" in text
    for name in figures.figures_for(records):
        assert f"(figures/{name})" in text


def test_number_formatting_has_no_negative_zero():
    assert numbers.num(-1e-12, ".3f") == "0.000"
    assert numbers.num(1e-12, "+.4f") == "0.0000"
    assert numbers.num(0.80357, "+.4f") == "+0.8036"
    assert numbers.num(float("nan")) == numbers.num(None) == "-"


def test_markdown_escapes_hostile_strings(hostile):
    text = report.render_markdown(hostile)
    assert not re.search(r"(?<!\\)<", text), "every '<' is escaped, so no raw HTML"
    assert "# \\<script>alert(1)\\</script>\n" in text


# -- HTML ----------------------------------------------------------------------------------------

def test_html_is_self_contained(records, seed_pngs):
    pngs = seed_pngs["figures"] | seed_pngs["inference"]
    page = report.render_html(records, pngs)
    assert page.startswith("<!DOCTYPE html>")
    links = [link for link in re.findall(r'(?:src|href)\s*=\s*"([^"]*)"', page) if not link.startswith("#")]
    assert links and all(link.startswith("data:image/png;base64,") for link in links)
    assert not re.search(r"(src|href)\s*=\s*['\"]?https?://", page)
    assert "<link" not in page and "<script" not in page and "@import" not in page
    images = re.findall(r'<img src="data:image/png;base64,([^"]+)"', page)
    assert len(images) == len(figures.figures_for(records)) + len(figures_inference.inference_figures(records))
    assert len(images) == len(figures.FIGURES) + 5 + len(figures_inference.INFERENCE_FIGURES)
    assert all(base64.b64decode(data).startswith(PNG) for data in images)
    for key in records.summary:  # the same content as the Markdown
        assert f"<td>{key}</td>" in page


def test_html_escapes_hostile_strings(hostile):
    page = report.render_html(hostile, {})
    assert HOSTILE_TITLE not in page and "<img" not in page and "<b>" not in page
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "&lt;img src=x onerror=alert(2)&gt;" in page
    assert "&lt;b&gt;bold&lt;/b&gt; &amp; &lt;i&gt;note&lt;/i&gt;" in page
    assert "<title>Topomod report: &lt;script&gt;" in page


# -- figures -------------------------------------------------------------------------------------

def test_plot_functions_take_and_return_axes(records):
    calls = {"profile": lambda ax: figures.plot_profile(records.profile, ax=ax),
             "clearance": lambda ax: figures.plot_clearance(records.relief, records.pins, ax=ax),
             "forces": lambda ax: figures.plot_forces(records.pins, records.summary["max_contact_force_N"], ax=ax),
             "torque_angle": lambda ax: figures.plot_torque_angle(records.torque_angle, records.lost_motion,
                                                                  records.summary, ax=ax),
             "phase": lambda ax: figures.plot_phase(records.phase_sweep, ax=ax)}
    for name, call in calls.items():
        ax = call(None)
        assert isinstance(ax, Axes), name
        assert ax.get_xlabel() and ax.get_ylabel(), name
        given = Figure().add_subplot()
        assert call(given) is given, name


def test_profile_magnification_is_round_and_stated(records):
    m = figures.magnification(records.profile.deviation_um, 4.06)
    assert m in {k * 10.0 ** e for k in (1, 2, 5) for e in range(-3, 6)}
    ax = figures.plot_profile(records.profile)
    assert any(f"x{m:g}" in text.get_text() for text in ax.get_legend().get_texts())
    assert ax.get_aspect() == 1.0


def test_make_figures_gives_png_of_every_figure(records, seed_pngs):
    pngs = seed_pngs["figures"]
    assert list(pngs) == list(figures.FIGURES) + list(figures.TOLERANCE_FIGURES)
    assert all(data.startswith(PNG) and len(data) > 10_000 for data in pngs.values())
    if "matplotlib.pyplot" in sys.modules:  # nothing registered with pyplot
        assert not sys.modules["matplotlib.pyplot"].get_fignums()


# -- the report directory ------------------------------------------------------------------------

def _expected(records) -> list[str]:
    """Every file of a report directory of the records."""
    tolerance = records.tolerance is not None
    return (["index.html", "report.md", "summary.json", "manifest.json"] + ["tolerance.json"] * tolerance
            + [f"figures/{name}" for name in figures.figures_for(records)]
            + [f"figures/{name}" for name in figures_inference.inference_figures(records)]
            + [f"tables/{name}.csv" for name in report.TABLES + TOLERANCE_TABLES_OF_THE_SEED * tolerance])


def _leftovers(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))


def test_write_report_creates_every_file(records, tmp_path, rendered_once):
    out = tmp_path / "reports" / "seed" / "run-1"
    manifest = {"run_id": "run-1", "seed": 0, "study_sha256": records.study.source_sha256}
    assert report.write_report(records, out, manifest) == out
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()) == sorted(_expected(records))
    assert _leftovers(out.parent) == []
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert set(summary) == set(records.summary)
    assert summary["max_contact_force_N"] == pytest.approx(records.summary["max_contact_force_N"], rel=1e-15)
    assert json.loads((out / "manifest.json").read_text(encoding="utf-8")) == manifest
    assert (out / "report.md").read_text(encoding="utf-8") == report.render_markdown(records, manifest)
    assert "| run id (UTC start time and hash) | run-1 |" in (out / "report.md").read_text(encoding="utf-8")
    for name in report.TABLES:
        table = pd.read_csv(out / "tables" / f"{name}.csv", keep_default_na=False)
        assert list(table.columns) == list(getattr(records, name).columns), name
        assert len(table) == len(getattr(records, name)), name
    assert (out / "figures" / "profile.png").read_bytes().startswith(PNG)


def test_summary_json_writes_nan_as_null(records, tmp_path, rendered_once):
    odd = dataclasses.replace(records, summary={**records.summary, "lost_motion_arcmin": float("nan"),
                                                "extra_um": np.float64("inf")})
    report.write_report(odd, tmp_path / "run", {})
    text = (tmp_path / "run" / "summary.json").read_text(encoding="utf-8")
    summary = json.loads(text)
    assert summary["lost_motion_arcmin"] is None and summary["extra_um"] is None
    assert "NaN" not in text and "Infinity" not in text
    assert list(summary) == sorted(summary)


def test_write_report_accepts_an_empty_out_dir(records, tmp_path, rendered_once):
    out = tmp_path / "run"
    out.mkdir()
    report.write_report(records, out, {})
    assert (out / "index.html").is_file() and _leftovers(tmp_path) == []


def test_write_report_refuses_a_non_empty_out_dir(records, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "keep.txt").write_text("earlier run", encoding="utf-8")
    with pytest.raises(FileExistsError, match="not empty"):
        report.write_report(records, out, {})
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    assert _leftovers(tmp_path) == []


def test_a_failing_figure_leaves_nothing(records, tmp_path, monkeypatch):
    def boom(*args, **kwargs):
        raise RuntimeError("figure failed")
    monkeypatch.setattr(figures, "plot_phase", boom)
    out = tmp_path / "run"
    with pytest.raises(RuntimeError, match="figure failed"):
        report.write_report(records, out, {})
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_a_failure_while_writing_leaves_nothing(records, tmp_path, monkeypatch, rendered_once):
    original, calls = Path.write_bytes, []

    def flaky(self, data):
        calls.append(self.name)
        if len(calls) == 5:
            raise OSError(28, "No space left on device")
        return original(self, data)
    monkeypatch.setattr(Path, "write_bytes", flaky)
    out = tmp_path / "run"
    with pytest.raises(OSError, match="No space"):
        report.write_report(records, out, {})
    assert len(calls) == 5
    assert not out.exists() and list(tmp_path.iterdir()) == []


# -- the tolerance study -------------------------------------------------------------------------

def _cells(text: str, *first: str, width: int | None = None) -> list[str]:
    """The cells of the one table row of ``text`` that starts with the cells ``first`` (and has ``width``
    cells, to tell tables apart)."""
    head = "| " + " | ".join(first) + " |"
    rows = [line for line in text.splitlines() if line.startswith(head)
            and (width is None or line.count(" | ") == width - 1)]
    assert len(rows) == 1, f"{len(rows)} rows start with {head!r}"
    return [c.strip() for c in rows[0].strip().strip("|").split(" | ")]


def _section(text: str, heading: str) -> str:
    """The text from the heading line ``heading`` (e.g. '### Parameters') to the next heading of its level or above."""
    start = text.index(heading + "\n")
    body = start + len(heading) + 1
    level = len(heading.split(" ")[0])
    end = re.search(rf"^#{{1,{level}}} ", text[body:], flags=re.M)
    return text[start:body + end.start()] if end else text[start:]


def _shows(cell: str, value: float, scale: float = 1.0) -> bool:
    """``cell`` (a number, optionally with ' %') is ``value * scale`` rounded to its printed digits."""
    number = cell.removesuffix(" %")
    return abs(float(number) - value * scale) <= 0.5 * _quantum(number) * (1 + 1e-9)


def _shows_interval(cell: str, pair, scale: float = 100.0) -> bool:
    low, high = cell.removesuffix(" %").split(" .. ")
    return _shows(low, pair[0], scale) and _shows(high, pair[1], scale)


def test_tolerance_sections_follow_the_records(records):
    text = report.render_markdown(records)
    positions = [text.index(h + "\n") for h in TOLERANCE_HEADINGS]
    assert positions == sorted(positions)
    assert text.index("## Seed paper vs this model") < positions[0] < text.index("## Notes")
    mc, qmc = records.tolerance.summary, records.tolerance_qmc.summary
    assert "Widths: SPEC section 5 typical column" in text
    assert f"| samples | {mc['samples']} (requested {mc['samples_requested']}) |" in text
    assert f"| seed | {mc['seed']} |" in text and f"| chunk size | {mc['chunk']} samples |" in text
    assert "interference counts as a violation of every requirement" in text
    assert "keeps its worst case over them" in text
    for t in records.study.tolerances.tolerances:  # every tolerance with its width and unit
        assert re.search(rf"\| {t.name} \| {t.distribution} \| [^|]+ \| {t.width():.3f} \| {t.unit} \|", text), t.name
    for name, o in mc["outputs"].items():  # every output with its n and percentile source
        assert re.search(rf"\| {name} \|.*\| {o['n']} \| {'exact' if o['exact_percentiles'] else 'histogram'}", text)
    for r in records.study.requirements:  # MC and QMC side by side
        a, b = mc["requirements"][r.output], qmc["requirements"][r.output]
        sign = "\\<=" if r.sense == "max" else ">="
        # the loads: the torque sense the requirement reads (the seed's: the worse of the two, by default)
        sense = {"worse": " (worse of both senses)"}.get(r.torque_sense, f" ({r.torque_sense})") \
            if r.output in SENSED_OUTPUTS else ""
        cells = _cells(text, r.output, f"{sign} {r.limit:g}{sense}", width=8)
        assert cells[2] == f"{a['violations']} / {a['samples']}" and cells[5] == f"{b['violations']} / {b['samples']}"
        assert _shows(cells[3], a["p"], 100.0) and _shows_interval(cells[4], a["interval"]), r.output
        assert _shows(cells[6], b["p"], 100.0) and _shows_interval(cells[7], b["interval"]), r.output
    assert f"| interference | - | {mc['interference']['violations']} / {mc['samples']} |" in text
    cells = _cells(text, "any (at least one requirement, interference included)")
    assert _shows(cells[3], mc["any_violation"]["p"], 100.0) and _shows(cells[6], qmc["any_violation"]["p"], 100.0)
    assert "linearisation at the nominal point is not defined where working pins tie" in text
    assert "regression on the Monte Carlo sample" in text or "regression of each output" in text
    for row in records.tolerance.sobol[records.tolerance.sobol.output == "backlash_arcmin"].itertuples():
        cells = _cells(text, "backlash_arcmin", row.group)
        assert _shows(cells[2], row.first_order) and _shows_interval(cells[3], (row.first_low, row.first_high), 1.0)
        assert _shows(cells[4], row.total_order) and _shows_interval(cells[5], (row.total_low, row.total_high), 1.0)
    d = records.allocation.to_dict()
    for t in d["tolerances"]:
        cells = _cells(text, t["name"], t["unit"], f"{t['stated']:.3f}", "1")
        assert _shows(cells[4], t["scale"]) and _shows(cells[5], t["allocated"]), t["name"]
    cost = re.search(rf"Cost {d['cost_before']:.4f} at the stated widths, ({_NUMBER}) allocated\.", text)
    assert cost and _shows(cost.group(1), d["cost_after"])
    assert f"{d['evaluations']} evaluations of the constraints" in text and f"{d['verify_samples']} samples" in text
    assert ("met every constraint (feasible)" if d["feasible"] else "(infeasible)") in text
    assert f"binding requirement: {d['binding']}" in text
    assert ("Verification passed" if d["passed"] else "Verification FAILED") in text
    rows = re.findall(r"^\| (MC|QMC) \| \d+ \| \d+ \| \d+ \|", text, flags=re.M)
    assert len(rows) == len(records.tolerance.history) + len(records.tolerance_qmc.history)


def test_no_tolerance_sections_without_a_tolerance_study(nominal_records, tmp_path):
    assert nominal_records.tolerance is None and nominal_records.allocation is None
    text = report.render_markdown(nominal_records)
    assert not any(h in text for h in TOLERANCE_HEADINGS)
    assert "tolerance_histograms.png" not in text and "sobol.png" not in text
    assert report_tolerance.tolerance_blocks(nominal_records) == []
    assert list(figures.figures_for(nominal_records)) == list(figures.FIGURES)
    out = report.write_report(nominal_records, tmp_path / "run", {})
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()) == sorted(
        _expected(nominal_records))
    assert not (out / "tolerance.json").exists()


def test_write_report_writes_the_tolerance_figures_and_tables(records, tmp_path, rendered_once):
    out = report.write_report(records, tmp_path / "run", {})
    for name in figures.TOLERANCE_FIGURES:
        data = (out / "figures" / name).read_bytes()
        assert data.startswith(PNG) and len(data) > 10_000, name
    saved = json.loads((out / "tolerance.json").read_text(encoding="utf-8"))
    any_violation = records.tolerance.summary["any_violation"]
    assert saved["monte_carlo"]["any_violation"]["violations"] == any_violation["violations"]
    assert saved["quasi_monte_carlo"]["method"] == "qmc"
    assert saved["allocation"]["binding"] == records.allocation.binding
    sobol = pd.read_csv(out / "tables" / "sobol.csv")
    assert len(sobol) == len(records.tolerance.sobol)
    assert sobol.total_order.to_numpy() == pytest.approx(records.tolerance.sobol.total_order.to_numpy(), rel=1e-12)
    convergence = pd.read_csv(out / "tables" / "convergence.csv")
    assert set(convergence.method) == {"mc", "qmc"}


def test_tolerance_strings_are_escaped(records):
    summary = {**records.tolerance.summary, "executor": "<script>x()</script>", "interval": "wilson <b>95%</b>"}
    hostile = dataclasses.replace(records, tolerance=dataclasses.replace(records.tolerance, summary=summary))
    text = report.render_markdown(hostile)
    assert not re.search(r"(?<!\\)<", text)
    assert "| executor | \\<script>x()\\</script> |" in text
    page = report.render_html(hostile, {})
    assert "<script" not in page and "<b>" not in page
    assert "&lt;script&gt;x()&lt;/script&gt;" in page and "wilson &lt;b&gt;95%&lt;/b&gt;" in page


def test_tolerance_study_without_requirements(records):
    text = _without_tables(SEED.read_text(encoding="utf-8"), ("[requirements]", "[allocation]"))
    study = load_study_text(text, name="free", base=SEED.parent)
    assert study.tolerances is not None and not study.requirements
    free = dataclasses.replace(records, study=study, allocation=None)
    md = report.render_markdown(free)
    assert "No [requirements] in the study: no allocation." in md
    assert "| backlash_arcmin | \\<=" not in md  # no requirement rows, only interference and any
    assert "| interference | - |" in md
    assert "for the main outputs" in md
    assert figures.tolerance_outputs(free, required_only=True) == figures.ALWAYS_SHOWN
    assert figures.make_figures(free).keys() == figures.figures_for(records).keys() - {"allocation.png"}


def test_allocation_verdicts(records):
    alloc = records.allocation
    failed = dataclasses.replace(alloc, feasible=False, passed=False,
                                 verified=(1.0,) + alloc.verified[1:])
    text = report.render_markdown(dataclasses.replace(records, allocation=failed))
    assert "did not meet every constraint (infeasible)" in text
    assert "the least infeasible point found" in text
    assert f"Verification FAILED: fresh estimates above their target: {alloc.requirements[0]}." in text
    assert f"| {alloc.requirements[0]} |" in text and "| 100.000 % |" in text


def test_convergence_figure_and_text_with_several_chunks(records):
    history = pd.DataFrame({"chunk": [0, 1, 2], "samples": [4096, 8192, 12288], "violations": [289, 570, 860],
                            "p": [289 / 4096, 570 / 8192, 860 / 12288], "low": [0.063, 0.065, 0.066],
                            "high": [0.079, 0.075, 0.074]})
    longer = dataclasses.replace(records, tolerance=dataclasses.replace(records.tolerance, history=history))
    text = report.render_markdown(longer)
    cells = _cells(text, "MC", "2", "12288", "860")
    assert _shows(cells[4], 860 / 12288, 100.0) and _shows_interval(cells[5], (0.066, 0.074))
    assert "Each run is one chunk" not in text
    ax = figures.plot_convergence(history, records.tolerance_qmc.history)
    assert ax.get_xscale() == "log" and ax.get_xlim()[0] <= 4096 and ax.get_xlim()[1] >= 12288
    assert len(ax.get_legend().get_texts()) == 2


def test_tolerance_plot_functions_take_and_return_axes(records):
    tol, req = records.tolerance, records.study.requirements[0]
    calls = {"histogram": lambda ax: figures.plot_histogram(
                 req.output, tol.histograms[req.output], tol.summary["outputs"][req.output], req,
                 tol.summary["requirements"][req.output]["p"], records.summary[req.output], ax=ax),
             "sobol": lambda ax: figures.plot_sobol(tol.sobol, req.output, ax=ax),
             "convergence": lambda ax: figures.plot_convergence(tol.history, records.tolerance_qmc.history, ax=ax)}
    for name, call in calls.items():
        ax = call(None)
        assert isinstance(ax, Axes) and ax.get_xlabel(), name
        given = Figure().add_subplot()
        assert call(given) is given, name
    ax = calls["histogram"](None)  # the requirement line is drawn and labelled
    assert any(f"requirement <= {req.limit:g}" in t.get_text() for t in ax.get_legend().get_texts())


def test_integer_outputs_are_drawn_as_bars(records):
    tol = records.tolerance
    assert figures._integer_valued(*tol.histograms["teeth_in_contact"])
    assert not figures._integer_valued(*tol.histograms["backlash_arcmin"])
    req = next(r for r in records.study.requirements if r.output == "teeth_in_contact")
    ax = figures.plot_histogram("teeth_in_contact", tol.histograms["teeth_in_contact"],
                                tol.summary["outputs"]["teeth_in_contact"], req)
    heights = [p.get_height() for p in ax.patches]
    assert sum(heights) == tol.summary["outputs"]["teeth_in_contact"]["n"]
    line = next(l for l in ax.get_lines() if l.get_label().startswith("requirement"))
    assert line.get_xdata()[0] == req.limit - 0.5  # between the violating and the passing bars


# -- the identification section (records.fit) ----------------------------------------------------

def _with_record(records, **changes):
    """The records with their fit record changed (the chain, posterior and data unchanged)."""
    return dataclasses.replace(records, fit=dataclasses.replace(records.fit, record={**records.fit.record,
                                                                                     **changes}))


def test_identification_section_follows_the_fit(records):
    fit, text = records.fit, report.render_markdown(records)
    r, d = fit.record, fit.record["diagnostics"]
    positions = [text.index(h + "\n") for h in FIT_HEADINGS]
    assert positions == sorted(positions)
    assert text.index("### Estimate against sample count") < positions[0] < text.index("## Notes\n")
    for data in r["data"]:  # the file by its name only, never a machine path
        assert f"| {Path(data['path']).name} | {data['kind']} | {data['points']} | {data['tag']} |" in text
    assert f"with a {r['noise_model']} noise model" in text
    assert f"| walkers | {d['n_walkers']} |" in text and f"| steps run | {d['n_steps']} (study's cap" in text
    assert f"| status | {d['status']} |" in text and f"| burn-in | {d['burn']} steps" in text
    assert _shows(_cells(text, "mean acceptance")[1], d["acceptance"])
    assert "converged when the chain is at least 50 tau_max long" in text
    assert "tentative when it is at least 20 tau_max long" in text
    assert ("This chain is NOT converged" in text) == (d["status"] != "converged")
    if d["status"] != "converged" and d["n_steps"] < records.study.inference.steps:
        assert "(--fast runs stop at 600 steps)" in text
    for name, tau, ess in zip(fit.posterior.names, d["tau"], d["ess"]):
        cells = _cells(_section(text, "### Sampler and diagnostics"), name, width=4)
        assert _shows(cells[1], tau) and _shows(cells[2], d["n_steps"] / tau) and _shows(cells[3], ess), name
    for name, p in r["parameters"].items():
        cells = _cells(text, name, p["prior"]["describe"])
        assert all(_shows(c, p[k]) for c, k in zip(cells[2:7], ("mean", "sd", "q05", "q50", "q95"))), name
        assert (cells[7] == "-") if r["map"].get(name) is None else _shows(cells[7], r["map"][name]), name
        assert _shows(cells[8], p["sd"] / p["prior"]["sd"]) and cells[9] == ("yes" if p["informed"] else "no"), name
    blind = [n for n, p in r["parameters"].items() if not p["informed"]]
    assert (f"The data taught (almost) nothing about {', '.join(blind)}" in text if blind else
            "The data inform every sampled parameter" in text)
    for key in ("dead_band_arcmin", "max_contact_force_N"):
        q = r["derived"][key]
        cells = _cells(text, key, width=10)
        assert all(_shows(c, q[k]) for c, k in zip(cells[4:9], ("mean", "sd", "q05", "q50", "q95"))), key
        assert cells[9] == str(q["draws"])
    share = re.search(rf"over the posterior draws: ({_NUMBER}) %\.", text)
    assert share and _shows(share.group(1), r["derived"]["interference_probability"], 100.0)
    for name in figures_inference.INFERENCE_FIGURES:
        assert f"(figures/{name})" in text


def test_no_identification_section_without_a_fit(records, nominal_records):
    unfitted = dataclasses.replace(records, fit=None)
    text = report.render_markdown(unfitted)
    assert not any(h in text for h in FIT_HEADINGS) and "fit_traces.png" not in text
    assert report_inference.inference_blocks(unfitted) == []
    assert figures_inference.inference_figures(unfitted) == {} == figures_inference.make_inference_figures(unfitted)
    full = report.render_markdown(records)  # the rest of the report is unchanged, but for the verdict and contents
    stripped = full[:full.index(FIT_HEADINGS[0])] + full[full.index("## Notes\n"):]
    fit_entries = [f"(#{report._slug(h.lstrip('# '))})" for h in FIT_HEADINGS]

    def rest(md):
        return [line for line in md.split("\n") if not line.startswith("Verdict: ")
                and not any(entry in line for entry in fit_entries)]
    assert rest(stripped) == rest(text)
    assert "identification" in full.split("\n")[4] and "identification" not in text.split("\n")[4]
    assert nominal_records.fit is None and FIT_HEADINGS[0] not in report.render_markdown(nominal_records)


def test_identification_status_and_prior_sentences(records):
    d = records.fit.record["diagnostics"]
    params = dict(records.fit.record["parameters"])
    first, last = list(params)[:2]
    params[first] = {**params[first], "informed": False}
    params["exponent_x_per_rad"] = {**params[last], "from": "prior (not in this data's model)", "informed": False}
    text = report.render_markdown(_with_record(records, parameters=params, diagnostics={**d, "status": "converged"}))
    assert "The chain is converged" in text and "NOT converged" not in text
    assert f"The data taught (almost) nothing about {first} (posterior sd >= 0.8 prior sd)" in text
    assert ("Marked 'from: prior (not in this data's model)' in the fit record, so reported at their prior: "
            "exponent_x_per_rad.") in text and "| no (prior) |" in text
    capped = {**d, "status": "tentative", "n_steps": records.study.inference.steps}
    text = report.render_markdown(_with_record(records, diagnostics=capped))
    assert "NOT converged (status 'tentative')" in text and "reached the study's step cap" in text
    best = float(np.max(records.fit.result.log_prob))
    assert ("the MAP search did not find the mode" in report.render_markdown(
        _with_record(records, map_log_posterior=best - 10.0)))
    assert "did not find the mode" not in report.render_markdown(_with_record(records, map_log_posterior=best))


def test_identification_strings_are_escaped(records):
    data = [{**records.fit.record["data"][0], "path": "/x/<img src=x onerror=y()>.csv", "tag": "<b>t</b>"}]
    hostile = _with_record(records, data=data, notes=["<i>lost</i> & <motion>"], noise_model="<em>gauss</em>")
    text = report.render_markdown(hostile)
    assert not re.search(r"(?<!\\)<", text)
    assert "| \\<img src=x onerror=y()>.csv | profile |" in text and "- \\<i>lost\\</i> & \\<motion>" in text
    page = report.render_html(hostile, {})
    assert "<img" not in page and "<b>" not in page and "<i>" not in page and "<em>" not in page
    assert "&lt;img src=x onerror=y()&gt;.csv" in page and "&lt;b&gt;t&lt;/b&gt;" in page
    assert "&lt;i&gt;lost&lt;/i&gt; &amp; &lt;motion&gt;" in page and "&lt;em&gt;gauss&lt;/em&gt;" in page
    assert "/x/" not in text and "/x/" not in page


def test_fit_figures_are_png_of_the_registry(records, seed_pngs):
    pngs = seed_pngs["inference"]
    assert list(pngs) == list(figures_inference.INFERENCE_FIGURES)
    assert all(data.startswith(PNG) and len(data) > 10_000 for data in pngs.values())
    if "matplotlib.pyplot" in sys.modules:
        assert not sys.modules["matplotlib.pyplot"].get_fignums()


def test_fit_figures_only_plot_the_records(records, seed_pngs):
    """issue 7, item 4: the figures are a pure function of the records; the fit outcome without its posterior
    (nothing left to call back) draws the same bytes."""
    detached = dataclasses.replace(records, fit=dataclasses.replace(records.fit, posterior=None))
    assert figures_inference.make_inference_figures(detached) == seed_pngs["inference"]


def test_the_fits_figure_draws_are_the_named_streams_draws(records):
    """The predictive draws the fit stores: the exact trace model (topomod.inference.profile_model.profile_deviation,
    not the posterior's prepared points) at the posterior rows that child 0 of the fit seed's 'figure_draws' stream
    picks, in um; the trace walkers child 1's; the noise scale the record's posterior median."""
    from topomod import streams
    from topomod.inference.profile_model import profile_deviation

    fit, study = records.fit, records.study
    draws, rows = fit.figure_draws, fit.result.samples
    data = fit.datasets[0]
    pick = np.random.default_rng(streams.child(streams.stream(fit.record["seed"], "figure_draws"), 0))
    take = rows[pick.choice(len(rows), size=min(figures_inference.PREDICTIVE_DRAWS, len(rows)), replace=False)]
    col = {n: take[:, k] for k, n in enumerate(fit.names)}
    relief = dataclasses.replace(study.modification.relief, root_clearance=col["root_clearance_mm"],
                                 tip_clearance=col["tip_clearance_mm"], exponent=col["exponent_per_rad"])
    mod = dataclasses.replace(study.modification, rotation=col["rotation_rad"], relief=relief)
    tag = ":" + data.tag
    exact = profile_deviation(study.gear, mod, data.tooth, data.flank, data.phi, alignment=col["alignment_rad" + tag],
                              offset_x=col["offset_x_mm" + tag], offset_y=col["offset_y_mm" + tag]) * 1e3
    assert draws.predictive[data.tag].shape == exact.shape == (figures_inference.PREDICTIVE_DRAWS, len(data.phi))
    assert np.max(np.abs(draws.predictive[data.tag] - exact)) < 1e-9  # um; the two paths agree to ~1e-11 mm
    walkers = np.random.default_rng(streams.child(streams.stream(fit.record["seed"], "figure_draws"), 1))
    assert draws.walkers.tolist() == sorted(walkers.choice(fit.result.n_walkers, 12, False).tolist())
    assert draws.noise[data.tag] == fit.record["parameters"]["noise_um" + tag]["q50"]
    assert draws.prior_only == {}  # a profile fit samples every parameter it reports


def test_inference_plot_functions_take_and_return_axes(records):
    fit, fi = records.fit, figures_inference
    res, name, data = fit.result, fit.names[0], fit.datasets[0]
    pred = fit.figure_draws.predictive[data.tag]
    assert pred.shape == (fi.PREDICTIVE_DRAWS, len(data.phi))
    calls = {"trace": lambda ax: fi.plot_trace(res.chain[:, :4, 0], name, res.burn, fit.record["map"][name], ax=ax),
             "marginal": lambda ax: fi.plot_marginal(res.samples[:, 0], name, fit.record["map"][name], ax=ax),
             "pair": lambda ax: fi.plot_pair(res.samples[:, 0], res.samples[:, 1], fit.names[:2], ax=ax),
             "prior": lambda ax: fi.plot_prior_posterior(fit.prior_draws[:, 0], res.samples[:, 0], name, ax=ax),
             "predictive": lambda ax: fi.plot_predictive(data, pred, -1, ax=ax),
             "residuals": lambda ax: fi.plot_residuals(data, pred, 1, 0.5, ax=ax)}
    for label, call in calls.items():
        ax = call(None)
        assert isinstance(ax, Axes) and (ax.get_xlabel() or ax.get_title()), label
        given = Figure().add_subplot()
        assert call(given) is given, label
    ax = fi.plot_prior_posterior(fit.prior_draws[:, 0], fit.prior_draws[:1000, 0], name, informed=False)
    assert "prior only" in ax.get_title()
    ax = fi.plot_trace(res.chain[:, :4, 0], name, res.burn)
    assert any(f"burn-in {res.burn} steps" in h.get_label() for h in ax.patches)


# -- the header, the contents and the figures in their sections (issue 13, items 2 and 3) -----------

def test_header_has_title_verdict_and_the_manifests_provenance(records):
    manifest = {**GOLDEN_MANIFEST, "code": {**GOLDEN_MANIFEST["code"], "dirty": True},
                "command": ["topomod", "run", "my study.toml", "--seed", "7"], "seed": 7}
    lines = report.render_markdown(records, manifest).split("\n")
    assert lines[0] == f"# {records.study.title}"
    verdict = next(line for line in lines[:8] if line.startswith("Verdict: "))
    a, status = records.allocation, records.fit.record["diagnostics"]["status"]
    assert f"allocation {'feasible' if a.feasible else 'infeasible'} and verification " \
           f"{'passed' if a.passed else 'FAILED'}" in verdict
    assert ("identification converged" if status == "converged" else
            f"identification NOT converged (status '{status}')") in verdict
    assert ("meets every requirement" if not a.nominal_violated else "violates") in verdict
    head = "\n".join(lines[:20])
    code = GOLDEN_MANIFEST["code"]
    assert f"| topomod version | {code['version']} |" in head
    assert f"| git commit | {code['commit']} (work tree with uncommitted changes) |" in head
    assert f"| manifest written (UTC) | {GOLDEN_MANIFEST['created_utc']} |" in head
    assert f"| run id (UTC start time and hash) | {GOLDEN_MANIFEST['run_id']} |" in head and "| seed | 7 |" in head
    assert "| command line | topomod run 'my study.toml' --seed 7 |" in head  # shell-quoted, as typed
    assert f"| study file sha256 | {records.study.source_sha256} |" in head
    bare = report.render_markdown(records)  # no manifest: said so, nothing per run printed
    assert "Provenance: rendered without a run manifest" in bare and "| git commit |" not in bare
    page = report.render_html(records, {}, manifest)
    assert '<p class="verdict">Verdict: ' in page and "<td>manifest written (UTC)</td>" in page


def test_verdict_follows_the_records(records):
    alloc = records.allocation
    failed = dataclasses.replace(alloc, feasible=False, passed=False, nominal_violated=("backlash_arcmin",))
    d = records.fit.record["diagnostics"]
    other = _with_record(dataclasses.replace(records, allocation=failed), diagnostics={**d, "status": "converged"})
    verdict = report.verdict(other)
    assert "violates backlash_arcmin" in verdict and "allocation infeasible and verification FAILED" in verdict
    assert "identification converged" in verdict
    reqs = records.tolerance.summary["requirements"]
    name = records.study.requirements[0].output
    above = {**records.tolerance.summary, "requirements": {**reqs, name: {**reqs[name], "p": 0.9}}}
    worse = dataclasses.replace(records, tolerance=dataclasses.replace(records.tolerance, summary=above))
    assert f"at the stated widths P(violation) is above its target for {name}" in report.verdict(worse)
    assert report.verdict(dataclasses.replace(records, fit=None, allocation=None, tolerance=None)).count(";") == 0


def test_contents_link_every_section_and_every_anchor_resolves(records, seed_pngs):
    text = report.render_markdown(records, GOLDEN_MANIFEST)
    headings = re.findall(r"^(#{2,3}) (.+)$", text, flags=re.M)
    toc = re.findall(r"^( *)- \[(.+)\]\(#([^)]+)\)$", text, flags=re.M)
    assert [(len(h) - 2, t) for h, t in headings] == [(len(indent) // 2, t) for indent, t, _ in toc]
    assert [a for _, _, a in toc] == [report._slug(t) for _, t in headings]  # GitHub's anchors of the headings
    assert len(set(a for _, _, a in toc)) == len(toc)
    page = report.render_html(records, seed_pngs["figures"] | seed_pngs["inference"], GOLDEN_MANIFEST)
    targets = re.findall(r'href="#([^"]+)"', page)
    ids = re.findall(r'\bid="([^"]+)"', page)
    assert len(targets) == len(headings) and len(ids) == len(set(ids))
    assert set(targets) <= set(ids), set(targets) - set(ids)


def test_anchors_are_unique_like_githubs():
    items = [("h", 2, "Notes"), ("p", "x"), ("h", 3, "Notes"), ("h", 2, "Why 0.02 mm, not 0.005 rad?")]
    assert report.anchors(items) == {0: "notes", 2: "notes-1", 3: "why-002-mm-not-0005-rad"}


#: The section each figure is shown in (inline, after that heading and before the next one).
FIGURE_SECTIONS = {"profile.png": "## Key results", "clearance.png": "## Clearance per pin",
                   "forces.png": "## Load distribution", "torque_angle.png": "## Backlash and lost motion",
                   "phase.png": "## Crank phase sweep", "transmission_error.png": "## Transmission error",
                   "transmission_spectrum.png": "## Transmission error", "tolerance_histograms.png": "### Output distributions",
                   "sobol.png": "### Sobol indices", "allocation.png": "### Tolerance allocation",
                   "convergence.png": "### Estimate against sample count", "phase_policy.png": "### Crank phases K",
                   "fit_traces.png": "### Sampler and diagnostics", "fit_corner.png": "### Parameters",
                   "fit_priors.png": "### Parameters", "fit_predictive.png": "### Fit to the data",
                   "fit_residuals.png": "### Fit to the data"}


def test_figures_are_inline_in_their_sections_with_captions(records):
    text = report.render_markdown(records)
    registry = figures.figures_for(records) | figures_inference.inference_figures(records)
    assert set(registry) == set(FIGURE_SECTIONS)
    images = re.findall(r"^!\[Figure (\d+): (.+)\]\(figures/([\w.]+)\)$", text, flags=re.M)
    assert [name for _, _, name in images] == [n for n in FIGURE_SECTIONS if n in registry]
    assert [int(k) for k, _, _ in images] == list(range(1, len(images) + 1))
    for k, caption, name in images:
        assert f"(figures/{name})" in _section(text, FIGURE_SECTIONS[name]), name
        assert f"\nFigure {k} (figures/{name}): {report._md(registry[name][0])}\n" in text
        assert ":" in registry[name][0], f"{name}: the caption says what to read from the figure"
    assert "## Figures" not in text


def test_input_echo_is_an_appendix_at_the_end(records):
    text = report.render_markdown(records)
    appendix = _section(text, "## Appendix: inputs")
    assert re.findall(r"^## .*$", text, flags=re.M)[-1] == "## Appendix: inputs"
    assert "| gear.pins | 40 |" in appendix and "| gear.pins |" not in text.replace(appendix, "")
    assert "is in the appendix" in _section(text, "## Study")


def test_report_md_of_a_run_shows_its_figures_inline(records, tmp_path, rendered_once):
    out = report.write_report(records, tmp_path / "run", GOLDEN_MANIFEST)
    text = (out / "report.md").read_text(encoding="utf-8")
    for name in re.findall(r"^!\[[^\]]*\]\(figures/([\w.]+)\)$", text, flags=re.M):
        assert (out / "figures" / name).read_bytes().startswith(PNG), name


# -- the figures of issue 13, item 3, and issue 11, item 7 -------------------------------------------

def test_sobol_figure_shows_total_order_and_only_resolved_first_order(records):
    sobol = records.tolerance.sobol
    output = records.study.requirements[0].output
    rows = sobol[sobol.output == output]
    forced = sobol.copy()  # one group resolved, the others not
    mask = forced.output == output
    forced.loc[mask, ["first_low", "first_high"]] = [-0.2, 0.3]
    first = forced.index[mask][0]
    forced.loc[first, ["first_order", "first_low", "first_high"]] = [0.5, 0.3, 0.7]
    ax = figures.plot_sobol(forced, output)
    bars = [p for p in ax.patches if p.get_height() == pytest.approx(0.6)]
    assert len(bars) == len(rows)  # a total-order bar per group
    assert [b.get_width() for b in bars] == pytest.approx(np.clip(rows.total_order, *figures.SOBOL_RANGE))
    diamonds = [l for l in ax.get_lines() if l.get_marker() == "D"]
    assert len(diamonds) == 1 and list(diamonds[0].get_xdata()) == [0.5]
    assert f"{len(rows) - 1} of {len(rows)} first-order indices not resolved" in ax.get_title()
    # an interval wholly below 0 is estimator error (an index is >= 0): not resolved, not drawn
    assert list(figures.resolved([0.1, -0.1, -0.3], [0.2, 0.1, -0.1])) == [True, False, False]


def test_allocation_figure_shows_widths_before_and_after_and_the_cost(records):
    d = records.allocation.to_dict()
    ax = figures.plot_allocation(d, records.study.allocation.lower, records.study.allocation.upper)
    widths = [p.get_width() for p in ax.patches]
    n = len(d["tolerances"])
    assert widths[:n] == [1.0] * n and widths[n:] == pytest.approx([t["scale"] for t in d["tolerances"]])
    texts = [t.get_text() for t in ax.texts]
    for t in d["tolerances"]:
        assert f"{t['stated']:.3g} -> {t['allocated']:.3g} {t['unit']}" in texts
    assert [t.get_text() for t in ax.get_yticklabels()] == [t["name"] for t in d["tolerances"]]
    cost = figures.plot_allocation_cost(d)
    assert [p.get_height() for p in cost.patches] == pytest.approx([d["cost_before"], d["cost_after"]])
    assert f"{d['cost_after']:.3f}" in [t.get_text() for t in cost.texts]


def test_corner_plot_has_sigma_contours_prior_map_and_truth(records):
    from matplotlib.collections import LineCollection
    from matplotlib.contour import ContourSet

    ax = figures_inference._corner(records)
    fig, p = ax.figure, len(records.fit.names)
    assert len(fig.axes) == p * p
    pair = fig.axes[p]  # row 1, column 0
    contours = [c for c in pair.collections if isinstance(c, (ContourSet, LineCollection))]
    assert contours, "no contours in a pair panel"
    assert figures_inference.SIGMA_LEVELS == pytest.approx((0.3935, 0.8647), abs=1e-4)
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any("1- and 2-sigma" in t for t in legend) and any("prior" in t for t in legend)
    truths = [report_inference.truth_of(records.fit, n) for n in records.fit.names]
    assert any(t is not None for t in truths), "the seed's data are simulated"
    assert any("truth" in t for t in legend)
    green = [l for l in fig.axes[0].get_lines() if l.get_color() == "C2"]
    assert green, "a truth line on the first diagonal panel"
    measured = [_tagged(d, dataclasses.replace(d._data, metadata={})) for d in records.fit.datasets]
    plain = dataclasses.replace(records, fit=dataclasses.replace(records.fit, datasets=measured))
    fig = figures_inference._corner(plain).figure
    assert not any("truth" in t.get_text() for t in fig.legends[0].get_texts())
    assert not [l for l in fig.axes[0].get_lines() if l.get_color() == "C2"]


def _tagged(d, data=None, **extra):
    """A data set of the posterior (topomod.inference.posterior._Tagged) with its data or extra attributes
    (tag, ...) replaced."""
    return type(d)(d._data if data is None else data, {**d._extra, **extra})


def test_file_derived_names_are_plain_text_in_figures(records):
    """issue 11, item 7: a data file named like prof_$\\foo$.csv names data sets and parameters; mathtext would
    fail on it (and did, after the whole computation)."""
    name = r"prof_$\foo$"
    fit, data = records.fit, records.fit.datasets[0]
    hostile = _tagged(data, tag=name)
    pred = fit.figure_draws.predictive[data.tag]
    for ax in (figures_inference.plot_predictive(hostile, pred, 1),
               figures_inference.plot_residuals(hostile, pred, 1, 0.5),
               figures_inference.plot_trace(fit.result.chain[:, :4, 0], f"noise_um:{name}", fit.result.burn)):
        assert any(name in t.get_text() for t in ax.figure.findobj(matplotlib.text.Text))
        assert figures._png(ax).startswith(PNG)
    with pytest.raises(ValueError):  # the same text drawn as mathtext fails: the test can fail
        ax = Figure().add_subplot()
        FigureCanvasAgg(ax.figure)
        ax.set_title(name)
        ax.figure.savefig(io.BytesIO(), format="png")


# -- the page in a browser -----------------------------------------------------------------------

_BROWSERS = ("chromium", "chromium-browser", "google-chrome")
_CHECK_SCRIPT = ('<script>window.addEventListener("load",function(){var r={images:Array.from(document.images).map('
                 'function(i){return [i.complete,i.naturalWidth,i.naturalHeight];}),links:Array.from('
                 'document.querySelectorAll(\'a[href^="#"]\')).map(function(a){var h=a.getAttribute("href");'
                 'return [h,document.getElementById(h.slice(1))!==null];})};var pre=document.createElement("pre");'
                 'pre.id="topomod-check";pre.textContent=JSON.stringify(r);document.body.appendChild(pre);});'
                 '</script>')


def _browser():
    return next((path for name in _BROWSERS if (path := shutil.which(name))), None)


@pytest.mark.skipif(_browser() is None, reason="no headless Chromium on PATH (Debian: apt-get install chromium)")
def test_index_html_in_headless_chromium(records, tmp_path, rendered_once):
    """index.html opened in headless Chromium: the screenshot is not blank, every figure loads (decoded, with its
    size), every in-page link has its target.  The check script goes into a copy of the page only: the report
    itself has no script."""
    out = report.write_report(records, tmp_path / "run", GOLDEN_MANIFEST)
    page = (out / "index.html").read_text(encoding="utf-8")
    checked = tmp_path / "checked.html"
    checked.write_text(page.replace("</body>", _CHECK_SCRIPT + "</body>"), encoding="utf-8")
    common = [_browser(), "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
              f"--user-data-dir={tmp_path / 'profile'}"]
    dom = subprocess.run(common + ["--virtual-time-budget=10000", "--dump-dom", checked.as_uri()],
                         capture_output=True, text=True, timeout=120, check=True).stdout
    found = re.search(r'<pre id="topomod-check">(.*?)</pre>', dom, flags=re.S)
    assert found, "the check script did not run"
    result = json.loads(html.unescape(found.group(1)))
    pngs = seed_pngs_sizes(out)
    assert len(result["images"]) == len(pngs)
    assert all(done and w > 0 and h > 0 for done, w, h in result["images"])
    assert [(w, h) for _, w, h in result["images"]] == pngs  # each image is the PNG of its figure, decoded
    assert result["links"] and all(ok for _, ok in result["links"]), [h for h, ok in result["links"] if not ok]
    shot = tmp_path / "shot.png"
    subprocess.run(common + ["--window-size=1200,1600", f"--screenshot={shot}", (out / "index.html").as_uri()],
                   capture_output=True, timeout=120, check=True)
    pixels = matplotlib.image.imread(shot)[..., :3]
    assert pixels.shape[:2] == (1600, 1200)
    assert float(np.ptp(pixels)) > 0.5 and (pixels.reshape(-1, 3).std(axis=0) > 0.05).all(), "a blank page"
    dark = (pixels.mean(axis=2) < 0.5).mean()
    assert 0.005 < dark < 0.5, f"{dark:.3%} dark pixels: not a page of text"


def seed_pngs_sizes(out: Path) -> list[tuple[int, int]]:
    """(width, height) of every figure of the page, in page order, read from the PNG headers."""
    page = (out / "index.html").read_text(encoding="utf-8")
    sizes = []
    for data in re.findall(r'<img src="data:image/png;base64,([^"]+)"', page):
        raw = base64.b64decode(data)
        sizes.append((int.from_bytes(raw[16:20], "big"), int.from_bytes(raw[20:24], "big")))
    return sizes


def test_suspect_points_are_listed_in_the_identification_section(records):
    """A fit record with suspect points gets a table of them under 'Fit to the data'; the seed's has none."""
    assert records.fit.record["suspects"] == [] and "Suspect points" not in report.render_markdown(records)
    suspect = {"data": "profile_seed", "row": 17, "tooth": 1, "flank": "left", "phi_deg": 65.46, "residual_um": 8.03,
               "standardised": 24.5}
    fit = dataclasses.replace(records.fit, record={**records.fit.record, "suspects": [suspect]})
    text = _section(report.render_markdown(dataclasses.replace(records, fit=fit)), "### Fit to the data")
    assert "Suspect points: 1 data point(s) more than 5 robust noise scales" in text
    assert "| profile_seed | 17 | tooth 1, left, phi 65.46 deg | 8.03 um | 24.5 |" in text
