"""Tests of study/report.py and study/figures.py: golden Markdown, self-contained HTML, atomic writing.

The golden file tests/reference/seed_report.md is the Markdown report of study/seed.toml with
``fast=True``.  It is regenerated only on purpose, after reading the diff and checking that every
changed number is intended::

    TOPOMOD_UPDATE_GOLDEN=1 .venv/bin/python -m pytest tests/study/test_report.py -k golden

(the test then rewrites the file and skips; commit the new file with the change that caused it).
Files are located from this file and written to tmp_path, never the working directory.
"""

from __future__ import annotations

import base64
import dataclasses
import difflib
import json
import os
import re
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from study import figures, report
from study.analysis import build_records
from study.schema import load_study, load_study_text

ROOT = Path(__file__).resolve().parents[2]
SEED = ROOT / "study" / "seed.toml"
GOLDEN = ROOT / "tests" / "reference" / "seed_report.md"
PNG = b"\x89PNG\r\n\x1a\n"
HOSTILE_TITLE = "<script>alert(1)</script>"
HOSTILE_DESCRIPTION = "<img src=x onerror=alert(2)>"


@pytest.fixture(scope="module")
def records():
    return build_records(load_study(SEED), fast=True)


@pytest.fixture(scope="module")
def hostile(records):
    """The seed with a script as title and an image tag as description, given by an override."""
    text = SEED.read_text(encoding="utf-8")
    text = re.sub(r'^title = ".*"$', f'title = "{HOSTILE_TITLE}"', text, count=1, flags=re.M)
    study = load_study_text(text, name="hostile", overrides=[f'study.description="{HOSTILE_DESCRIPTION}"'])
    assert study.title == HOSTILE_TITLE
    return dataclasses.replace(records, study=study, notes=["<b>bold</b> & <i>note</i>"])


# -- Markdown ------------------------------------------------------------------------------------

def test_markdown_matches_golden(records):
    text = report.render_markdown(records)
    if os.environ.get("TOPOMOD_UPDATE_GOLDEN") == "1":
        GOLDEN.parent.mkdir(exist_ok=True)
        GOLDEN.write_text(text, encoding="utf-8", newline="\n")
        pytest.skip(f"golden file {GOLDEN.name} rewritten (TOPOMOD_UPDATE_GOLDEN=1)")
    expected = GOLDEN.read_text(encoding="utf-8")
    if text != expected:
        diff = "".join(difflib.unified_diff(expected.splitlines(True), text.splitlines(True),
                                            fromfile=f"golden {GOLDEN.name}", tofile="render_markdown(seed)"))
        pytest.fail(f"report differs from the golden file (see the module docstring to update):\n{diff}",
                    pytrace=False)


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
    for name in figures.FIGURES:
        assert f"(figures/{name})" in text


def test_number_formatting_has_no_negative_zero():
    assert report._num(-1e-12, ".3f") == "0.000"
    assert report._num(1e-12, "+.4f") == "0.0000"
    assert report._num(0.80357, "+.4f") == "+0.8036"
    assert report._num(float("nan")) == report._num(None) == "-"


def test_markdown_escapes_hostile_strings(hostile):
    text = report.render_markdown(hostile)
    assert not re.search(r"(?<!\\)<", text), "every '<' is escaped, so no raw HTML"
    assert "# \\<script>alert(1)\\</script>\n" in text


# -- HTML ----------------------------------------------------------------------------------------

def test_html_is_self_contained(records):
    page = report.render_html(records, figures.make_figures(records))
    assert page.startswith("<!DOCTYPE html>")
    links = re.findall(r'(?:src|href)\s*=\s*"([^"]*)"', page)
    assert links and all(link.startswith("data:image/png;base64,") for link in links)
    assert not re.search(r"(src|href)\s*=\s*['\"]?https?://", page)
    assert "<link" not in page and "<script" not in page and "@import" not in page
    images = re.findall(r'<img src="data:image/png;base64,([^"]+)"', page)
    assert len(images) == len(figures.FIGURES)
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


def test_make_figures_gives_png_of_every_figure(records):
    pngs = figures.make_figures(records)
    assert list(pngs) == list(figures.FIGURES)
    assert all(data.startswith(PNG) and len(data) > 10_000 for data in pngs.values())
    if "matplotlib.pyplot" in sys.modules:  # nothing registered with pyplot
        assert not sys.modules["matplotlib.pyplot"].get_fignums()


# -- the report directory ------------------------------------------------------------------------

EXPECTED = (["index.html", "report.md", "summary.json", "manifest.json"]
            + [f"figures/{name}" for name in figures.FIGURES] + [f"tables/{name}.csv" for name in report.TABLES])


def _leftovers(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))


def test_write_report_creates_every_file(records, tmp_path):
    out = tmp_path / "reports" / "seed" / "run-1"
    manifest = {"run_id": "run-1", "seed": 0, "study_sha256": records.study.source_sha256}
    assert report.write_report(records, out, manifest) == out
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()) == sorted(EXPECTED)
    assert _leftovers(out.parent) == []
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert set(summary) == set(records.summary)
    assert summary["max_contact_force_N"] == pytest.approx(records.summary["max_contact_force_N"], rel=1e-15)
    assert json.loads((out / "manifest.json").read_text(encoding="utf-8")) == manifest
    assert (out / "report.md").read_text(encoding="utf-8") == report.render_markdown(records)
    for name in report.TABLES:
        table = pd.read_csv(out / "tables" / f"{name}.csv", keep_default_na=False)
        assert list(table.columns) == list(getattr(records, name).columns), name
        assert len(table) == len(getattr(records, name)), name
    assert (out / "figures" / "profile.png").read_bytes().startswith(PNG)


def test_summary_json_writes_nan_as_null(records, tmp_path):
    odd = dataclasses.replace(records, summary={**records.summary, "lost_motion_arcmin": float("nan"),
                                                "extra_um": np.float64("inf")})
    report.write_report(odd, tmp_path / "run", {})
    text = (tmp_path / "run" / "summary.json").read_text(encoding="utf-8")
    summary = json.loads(text)
    assert summary["lost_motion_arcmin"] is None and summary["extra_um"] is None
    assert "NaN" not in text and "Infinity" not in text
    assert list(summary) == sorted(summary)


def test_write_report_accepts_an_empty_out_dir(records, tmp_path):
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


def test_a_failure_while_writing_leaves_nothing(records, tmp_path, monkeypatch):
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
