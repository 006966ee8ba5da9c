"""The report of a study: Markdown and self-contained HTML text, and the report directory.

The text is a pure function of the result records (:class:`topomod.study.run.Records`) and the run's manifest
(:func:`topomod.study.report.manifest.build_manifest`): the date, run id, commit and command line appear only in
the header's provenance table, read from the manifest (rendered without one, the report has none of them), no
machine path appears in it but as typed in that table's command line, and every number has a fixed
format per quantity (um 3 decimals, arcmin 4, forces 2 (1 per pin), MPa 1) or, for a Monte Carlo or MCMC
estimate, the digits its standard error supports (:mod:`topomod.study.report.numbers`), so the Markdown is
golden-tested.  Both renderers read one list of blocks built by :func:`blocks`, so Markdown and
HTML show the same content; the tolerance-study sections come from :mod:`topomod.study.report.tolerance`
(only when the records hold a tolerance study), the identification section from
:mod:`topomod.study.report.inference` (only when they hold a fit).  :func:`write_report` writes
``reports/<study>/<run_id>/`` atomically.
"""

from __future__ import annotations

import base64
import html
import os
import re
import shlex
import shutil
import tempfile
from pathlib import Path

import numpy as np

from topomod.files import folder_mode, to_json
from topomod.progress import reporter
from topomod.study.report.figures import figures_for, make_figures
from topomod.study.report.figures_inference import inference_figures, make_inference_figures
from topomod.study.report.inference import BORDERLINE_SE, chain_statuses, inference_blocks
from topomod.study.report.nominal import input_blocks, nominal_blocks
from topomod.study.report.numbers import choice, se_proportion, set_choice
from topomod.study.report.tolerance import tolerance_blocks, tolerance_json, tolerance_tables

__all__ = ["TABLES", "blocks", "verdict", "provenance_blocks", "anchors", "render_markdown", "render_html", "write_report"]

#: Records tables written to tables/<name>.csv.
TABLES = ("pins", "profile", "relief", "torque_angle", "phase_sweep", "transmission", "transmission_spectrum",
          "two_disc_split", "seed_comparison", "errata", "readings")

#: Heading levels listed in the table of contents.
TOC_LEVELS = (2, 3)


def blocks(rec, manifest: dict | None = None) -> list:
    """The report as a list of blocks ('h', level, text), ('p', text), ('list', items), ('table', head, rows),
    ('figure', name) (in the section it belongs to; the caption from the figure registries), ('toc',) (the
    table of contents of the level-2 and -3 headings), which both renderers read.

    ``manifest``: the run's manifest (:func:`topomod.study.report.manifest.build_manifest`), whose provenance
    the header shows; None: the header says that the report was rendered without one."""
    notes = list(rec.notes) or ["None: the nominal design does not interfere and every solver converged."]
    st = rec.study
    return ([("h", 1, st.title), ("p", f"Topomod report of the study '{st.name}'."), ("p", verdict(rec))]
            + provenance_blocks(rec, manifest) + [("p", "Contents:"), ("toc",)]
            + nominal_blocks(rec) + tolerance_blocks(rec) + inference_blocks(rec)
            + [("h", 2, "Notes"), ("list", notes)] + input_blocks(rec)
            + [("p", "manifest.json holds the whole run record (versions of every package, platform, the study "
                     "after overrides, random streams); tables/*.csv hold the full-precision records.")])


# -- header -----------------------------------------------------------------------------------

def _nominal_violations(rec) -> list[str] | None:
    """Requirements the design without errors violates: worst over the allocation's phases when there is an
    allocation, else at psi = 0 (summary.json); None without requirements."""
    reqs = rec.study.requirements
    if not reqs:
        return None
    if rec.allocation is not None:
        return list(rec.allocation.nominal_violated)
    return [r.output for r in reqs
            if bool(r.violated(np.array([np.nan if rec.summary.get(r.output) is None
                                         else float(rec.summary[r.output])]))[0])]


def verdict(rec) -> str:
    """One sentence: requirements met by the nominal design and at the stated widths, the allocation feasible
    and verified, the identification converged.  A part decided by a Monte Carlo or MCMC estimate near its
    threshold goes through :func:`choice`."""
    parts = []
    bad = _nominal_violations(rec)
    where = "worst over the crank phases" if rec.allocation is not None else "at psi = 0"
    if rec.summary.get("interference"):
        parts.append("the nominal design interferes with the pins")
    elif bad is None:
        parts.append("no requirements in the study")
    else:
        parts.append(f"the nominal design ({where}) " + (f"violates {', '.join(bad)}" if bad else
                                                          "meets every requirement"))
    tol = rec.tolerance
    targeted = [r for r in rec.study.requirements if r.target is not None]
    if tol is not None and targeted:
        got = {r.output: tol.summary["requirements"].get(r.output) for r in targeted}
        order = [r.output for r in targeted if got[r.output] is not None]
        target = {r.output: r.target for r in targeted}
        above = [n for n in order if got[n]["p"] > target[n]]
        near = [n for n in order if abs(got[n]["p"] - target[n])
                <= BORDERLINE_SE * se_proportion(got[n]["p"], got[n]["samples"])]

        def stated(names):
            return ("at the stated widths P(violation) is above its target for " + ", ".join(names) if names else
                    "at the stated widths every P(violation) meets its target")
        parts.append(set_choice(stated, above, near, order))
    a = rec.allocation
    if a is not None:
        parts.append("allocation " + ("feasible" if a.feasible else "infeasible") + " and verification "
                     + ("passed" if a.passed else "FAILED"))
    if getattr(rec, "fit", None) is not None:
        status, statuses = chain_statuses(rec)

        def said(word):
            return "identification converged" if word == "converged" else \
                f"identification NOT converged (status '{word}')"
        parts.append(choice(said(status), {said(o) for o in statuses}))
    return "Verdict: " + "; ".join(parts) + "."


def provenance_blocks(rec, manifest: dict | None) -> list:
    """The run's provenance from its manifest: topomod version, git commit, UTC time, run id, seed, command line,
    study sha256 (a table), or one sentence without a manifest."""
    if manifest is None:
        return [("p", f"Provenance: rendered without a run manifest; study sha256 {rec.study.source_sha256}.")]
    code, study = manifest.get("code") or {}, manifest.get("study") or {}
    commit = code.get("commit")
    if commit:
        commit += " (work tree with uncommitted changes)" if code.get("dirty") else ""
    else:
        commit = "- (not run from a git checkout)"
    command = manifest.get("command")
    seed = manifest.get("seed")
    rows = [["topomod version", code.get("version") or "-"], ["git commit", commit],
            ["manifest written (UTC)", manifest.get("created_utc") or "-"],
            ["run id (UTC start time and hash)", manifest.get("run_id") or "-"],
            ["seed", "-" if seed is None else str(seed)],
            ["command line", shlex.join(map(str, command)) if command else "-"],
            ["study file sha256", study.get("sha256") or rec.study.source_sha256]]
    return [("table", ["provenance", "value"], rows)]


# -- renderers ------------------------------------------------------------------------------

def _slug(text: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped (word characters, '-' and ' ' kept),
    spaces to '-'."""
    return re.sub(r"[^\w\- ]", "", str(text).lower(), flags=re.UNICODE).replace(" ", "-")


def anchors(items: list) -> dict[int, str]:
    """Block index -> anchor of every heading, unique as GitHub makes them (a repeated slug gets -1, -2, ...)."""
    seen, out = {}, {}
    for i, (kind, *args) in enumerate(items):
        if kind != "h":
            continue
        slug = _slug(args[1]) or "section"
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        out[i] = slug if count == 0 else f"{slug}-{count}"
    return out


def _captions(records) -> dict[str, str]:
    """File name -> caption of every figure the records have."""
    return {name: caption for name, (caption, _) in (figures_for(records) | inference_figures(records)).items()}


def _numbered(items: list, captions: dict) -> dict[int, tuple[int, str, str]]:
    """Block index -> (figure number, file name, caption) of every figure block whose figure the records have,
    numbered in report order."""
    out, k = {}, 0
    for i, (kind, *args) in enumerate(items):
        if kind == "figure" and args[0] in captions:
            k += 1
            out[i] = (k, args[0], captions[args[0]])
    return out


def _md(text) -> str:
    """Markdown-safe text: no emphasis from '*', no raw HTML from '<', no table break from '|'."""
    text = str(text).replace("\\", "\\\\").replace("\n", " ")
    return text.replace("*", "\\*").replace("<", "\\<").replace("|", "\\|")


def _md_link(text) -> str:
    """Text inside a Markdown link or image: also no ']' or '[' that would end it."""
    return _md(text).replace("[", "\\[").replace("]", "\\]")


def render_markdown(records, manifest: dict | None = None) -> str:
    """The report as Markdown, a pure function of the records and the run's manifest; figures inline as
    ``![caption](figures/NAME)``."""
    items = blocks(records, manifest)
    ids, figs = anchors(items), _numbered(items, _captions(records))
    out = []
    for i, (kind, *args) in enumerate(items):
        if kind == "h":
            out.append("#" * args[0] + " " + _md(args[1]))
        elif kind in ("p", "list"):
            out.append(_md(args[0]) if kind == "p" else "\n".join(f"- {_md(item)}" for item in args[0]))
        elif kind == "table":
            lines = ["| " + " | ".join(_md(h) for h in args[0]) + " |", "|" + "---|" * len(args[0])]
            out.append("\n".join(lines + ["| " + " | ".join(_md(c) for c in row) + " |" for row in args[1]]))
        elif kind == "toc":
            out.append("\n".join("  " * (items[j][1] - TOC_LEVELS[0]) + f"- [{_md_link(items[j][2])}](#{ids[j]})"
                                 for j in ids if items[j][1] in TOC_LEVELS))
        elif kind == "figure" and i in figs:
            k, name, caption = figs[i]
            out.append(f"![Figure {k}: {_md_link(caption)}](figures/{name})\n\n"
                       f"Figure {k} (figures/{name}): {_md(caption)}")
    return "\n\n".join(out) + "\n"


_CSS = ("body{font-family:sans-serif;max-width:70em;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;font-size:0.9em}th,td{border:1px solid #bbb;padding:0.2em 0.5em;"
        "text-align:left;vertical-align:top}th{background:#eee}img{max-width:100%}figure{margin:1em 0}"
        "figcaption{color:#444}nav ul{margin:0.2em 0}p.verdict{font-weight:bold}")


def render_html(records, figures: dict[str, bytes], manifest: dict | None = None) -> str:
    """The report as one self-contained HTML page; PNGs embedded as data: URIs, all text escaped; every heading
    has an id, which the table of contents links to."""
    esc = html.escape
    items = blocks(records, manifest)
    ids, figs = anchors(items), _numbered(items, _captions(records))
    body = []
    for i, (kind, *args) in enumerate(items):
        if kind == "h":
            body.append(f'<h{args[0]} id="{esc(ids[i])}">{esc(args[1])}</h{args[0]}>')
        elif kind == "p":
            verdict_class = ' class="verdict"' if str(args[0]).startswith("Verdict: ") else ""
            body.append(f"<p{verdict_class}>{esc(args[0])}</p>")
        elif kind == "list":
            body.append("<ul>" + "".join(f"<li>{esc(item)}</li>" for item in args[0]) + "</ul>")
        elif kind == "table":
            head = "".join(f"<th>{esc(str(h))}</th>" for h in args[0])
            rows = "".join("<tr>" + "".join(f"<td>{esc(str(c))}</td>" for c in row) + "</tr>" for row in args[1])
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        elif kind == "toc":
            entries, level = [], TOC_LEVELS[0]
            for j in ids:
                if items[j][1] not in TOC_LEVELS:
                    continue
                while level < items[j][1]:
                    entries.append("<ul>")
                    level += 1
                while level > items[j][1]:
                    entries.append("</ul>")
                    level -= 1
                entries.append(f'<li><a href="#{esc(ids[j])}">{esc(items[j][2])}</a></li>')
            entries.extend("</ul>" * (level - TOC_LEVELS[0]))
            body.append('<nav id="contents"><ul>' + "".join(entries) + "</ul></nav>")
        elif kind == "figure" and i in figs:
            k, name, caption = figs[i]
            label = esc(f"Figure {k}: {caption} (figures/{name})")
            fid = esc("figure-" + _slug(name.removesuffix(".png")))
            if name in figures:
                data = base64.b64encode(figures[name]).decode("ascii")
                body.append(f'<figure id="{fid}"><img src="data:image/png;base64,{data}" alt="{esc(caption)}">'
                            f"<figcaption>{label}</figcaption></figure>")
            else:
                body.append(f'<p id="{fid}">{label}: not rendered</p>')
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{esc('Topomod report: ' + records.study.title)}</title>\n<style>{_CSS}</style>\n</head>\n"
            "<body>\n" + "\n".join(body) + "\n</body>\n</html>\n")


# -- the report directory -------------------------------------------------------------------

def _refuse_nonempty(out_dir: Path) -> None:
    if out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise FileExistsError(f"report directory {out_dir} exists and is not empty; choose a new run id")


def write_report(records, out_dir: Path, manifest: dict, progress=None) -> Path:
    """Write the report directory ``out_dir`` atomically and return it.

    Everything is rendered in memory, written to a hidden temporary directory beside ``out_dir``
    and renamed to ``out_dir``; on any failure the temporary directory is removed and nothing is
    left.  Raises FileExistsError when ``out_dir`` exists and is not empty.  ``progress``: a
    :class:`topomod.progress.Reporter` (stage "report: figures").
    """
    out_dir = Path(out_dir)
    _refuse_nonempty(out_dir)
    count = len(figures_for(records)) + len(inference_figures(records))
    with reporter(progress).stage("report: figures", count, unit="figures") as stage:
        figures = make_figures(records, stage.update) | make_inference_figures(records, stage.update)
    dump = lambda obj, **kw: to_json(obj, **kw).encode("utf-8")
    files = {"report.md": render_markdown(records, manifest).encode("utf-8"),
             "index.html": render_html(records, figures, manifest).encode("utf-8"),
             "summary.json": dump(records.summary, sort_keys=True), "manifest.json": dump(manifest, default=str)}
    files |= {f"figures/{name}": data for name, data in figures.items()}
    tables = {name: getattr(records, name) for name in TABLES} | tolerance_tables(records)
    files |= {f"tables/{name}.csv": table.to_csv(index=False, lineterminator="\n").encode("utf-8")
              for name, table in tables.items()}
    if (tolerance := tolerance_json(records)) is not None:
        files["tolerance.json"] = dump(tolerance)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".tmp", dir=out_dir.parent))
    try:
        tmp.chmod(folder_mode())  # mkdtemp makes it private; a report directory is ordinary output
        for rel, data in files.items():
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            (tmp / rel).write_bytes(data)
        _refuse_nonempty(out_dir)
        os.replace(tmp, out_dir)  # atomic on one filesystem; replaces an empty directory on POSIX
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir
