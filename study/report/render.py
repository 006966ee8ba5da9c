"""The report of a study: Markdown and self-contained HTML text, and the report directory.

The text is a pure function of the result records (:class:`topomod.study.run.Records`): no date, run id
or machine path appears in it (those belong to ``manifest.json``), and every number has a fixed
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
import shutil
import tempfile
from pathlib import Path


from topomod.files import folder_mode, to_json
from topomod.progress import reporter
from topomod.study.report.figures import figures_for, make_figures
from topomod.study.report.figures_inference import inference_figures, make_inference_figures
from topomod.study.report.inference import inference_blocks
from topomod.study.report.nominal import nominal_blocks
from topomod.study.report.tolerance import tolerance_blocks, tolerance_json, tolerance_tables

__all__ = ["TABLES", "blocks", "render_markdown", "render_html", "write_report"]

#: Records tables written to tables/<name>.csv.
TABLES = ("pins", "profile", "relief", "torque_angle", "phase_sweep", "seed_comparison", "errata", "readings")

def blocks(rec) -> list:
    """The report as a list of blocks ('h', level, text), ('p', text), ('list', items), ('table', head, rows),
    ('figures', [(name, caption)]), which both renderers read."""
    notes = list(rec.notes) or ["None: the nominal design does not interfere and every solver converged."]
    figures = [(name, caption) for name, (caption, _) in (figures_for(rec) | inference_figures(rec)).items()]
    return (nominal_blocks(rec) + tolerance_blocks(rec) + inference_blocks(rec)
            + [("h", 2, "Notes"), ("list", notes), ("h", 2, "Figures"), ("figures", figures),
               ("p", "Run details (date, versions, git commit, command) are in manifest.json; tables/*.csv "
                     "hold the full-precision records.")])


# -- renderers ------------------------------------------------------------------------------

def _md(text) -> str:
    """Markdown-safe text: no emphasis from '*', no raw HTML from '<', no table break from '|'."""
    text = str(text).replace("\\", "\\\\").replace("\n", " ")
    return text.replace("*", "\\*").replace("<", "\\<").replace("|", "\\|")


def render_markdown(records) -> str:
    """The report as Markdown, a pure function of the records."""
    out = []
    for kind, *args in blocks(records):
        if kind == "h":
            out.append("#" * args[0] + " " + _md(args[1]))
        elif kind in ("p", "list"):
            out.append(_md(args[0]) if kind == "p" else "\n".join(f"- {_md(item)}" for item in args[0]))
        elif kind == "table":
            lines = ["| " + " | ".join(_md(h) for h in args[0]) + " |", "|" + "---|" * len(args[0])]
            out.append("\n".join(lines + ["| " + " | ".join(_md(c) for c in row) + " |" for row in args[1]]))
        elif kind == "figures":
            out.append("\n".join(f"- Figure {i}: [{_md(caption)}](figures/{name})"
                                 for i, (name, caption) in enumerate(args[0], 1)))
    return "\n\n".join(out) + "\n"


_CSS = ("body{font-family:sans-serif;max-width:70em;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;font-size:0.9em}th,td{border:1px solid #bbb;padding:0.2em 0.5em;"
        "text-align:left;vertical-align:top}th{background:#eee}img{max-width:100%}figcaption{color:#444}")


def render_html(records, figures: dict[str, bytes]) -> str:
    """The report as one self-contained HTML page; PNGs embedded as data: URIs, all text escaped."""
    esc = html.escape
    body = []
    for kind, *args in blocks(records):
        if kind == "h":
            body.append(f"<h{args[0]}>{esc(args[1])}</h{args[0]}>")
        elif kind in ("p", "list"):
            body.append(f"<p>{esc(args[0])}</p>" if kind == "p" else
                        "<ul>" + "".join(f"<li>{esc(item)}</li>" for item in args[0]) + "</ul>")
        elif kind == "table":
            head = "".join(f"<th>{esc(str(h))}</th>" for h in args[0])
            rows = "".join("<tr>" + "".join(f"<td>{esc(str(c))}</td>" for c in row) + "</tr>" for row in args[1])
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        elif kind == "figures":
            for i, (name, caption) in enumerate(args[0], 1):
                label = esc(f"Figure {i}: {caption} (figures/{name})")
                if name in figures:
                    data = base64.b64encode(figures[name]).decode("ascii")
                    body.append(f'<figure><img src="data:image/png;base64,{data}" alt="{esc(caption)}">'
                                f"<figcaption>{label}</figcaption></figure>")
                else:
                    body.append(f"<p>{label}: not rendered</p>")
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
    files = {"report.md": render_markdown(records).encode("utf-8"),
             "index.html": render_html(records, figures).encode("utf-8"),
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
