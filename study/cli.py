"""The ``topomod`` command line: ``evaluate`` and ``run`` (more subcommands come with later issues).

``main(argv=None) -> int`` so that tests call it in process.  Exit status: 0
success, 2 bad input (one line on stderr, no traceback, nothing written).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from model.errors import ModelInputError

__all__ = ["main", "COMMANDS"]

EXIT_OK, EXIT_BAD_INPUT = 0, 2


class _Parser(argparse.ArgumentParser):
    """argparse that reports through our error path (status 2, one line)."""

    def error(self, message):
        raise ModelInputError(message if self.prog == "topomod" else f"{self.prog}: {message}")


def _add_study(parser, set_option=True):
    parser.add_argument("study", type=Path, help="study file (TOML)")
    if set_option:
        parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                            help="override a study key, e.g. options.clearance_model=paper (repeatable)")


def _format_text(s: dict) -> str:
    """Human-readable summary of ``evaluate``."""
    fmt = lambda v, spec: "null" if v is None else format(v, spec)
    lines = [f"study {s['study']}: clearance model {s['clearance_model']}, Hertz {s['hertz']}, "
             f"approach {s['approach']}, K1 = {s['K1']:.6f}",
             f"  free angle per side (right, left)  {fmt(s['free_angle_per_side_arcmin'], '.4f')}'  "
             f"{fmt(s['free_angle_left_arcmin'], '.4f')}'",
             f"  dead band / backlash / lost motion  {fmt(s['dead_band_arcmin'], '.4f')}'  "
             f"{fmt(s['backlash_arcmin'], '.4f')}'  {fmt(s['lost_motion_arcmin'], '.4f')}'"]
    if s["interference"]:
        lines.append("  INTERFERENCE: the disc does not fit (negative dead band); no load results")
    else:
        lines += [f"  teeth in contact  {s['teeth_in_contact']} (pins {s['first_pin']}..{s['last_pin']})",
                  f"  F_max (at r'_c) {s['max_contact_force_N']:.2f} N, max pin force {s['max_pin_force_N']:.2f} N, "
                  f"max deformation {s['max_deformation_um']:.3f} um, max stress {s['max_contact_stress_MPa']:.1f} MPa"]
    lines.append("  pin  phi[deg]  clearance[um]  force[N]")
    forces = s["contact_forces_N"] or [None] * len(s["pins"])
    for pin, phi, clr, force in zip(s["pins"], s["pin_angles_deg"], s["clearance_um"], forces):
        lines.append(f"  {pin:3d}  {phi:8.3f}  {fmt(clr, '13.4f')}  {fmt(force, '8.2f')}")
    if not s["converged"]:
        lines.append("  WARNING: an iterative solver did not converge")
    return "\n".join(lines)


def cmd_evaluate(args) -> int:
    from study.analysis import evaluate_study, summary
    from study.schema import load_study

    study = load_study(args.study, args.overrides)
    record = summary(study, evaluate_study(study))
    print(json.dumps(record, indent=2, allow_nan=False) if args.json else _format_text(record))
    return EXIT_OK


def cmd_run(args) -> int:
    from study import manifest as mf
    from study.analysis import build_records
    from study.report import write_report
    from study.schema import load_study

    study = load_study(args.study, args.overrides)
    run = mf.run_id(study, args.seed)
    out = args.out if args.out is not None else Path("reports") / study.name / run
    if out.exists() and any(out.iterdir()):
        raise ModelInputError(f"--out {out} exists and is not empty; choose a new folder")
    records = build_records(study, fast=args.fast)
    manifest = mf.build_manifest(study, seed=args.seed, command=mf.command_line(args.argv), run=run, fast=args.fast)
    path = write_report(records, out, manifest)
    print(f"report: {path / 'index.html'}")
    print(f"        {path / 'report.md'}")
    return EXIT_OK


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seed {text!r} must be a non-negative integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"--seed {value} must be a non-negative integer")
    return value


def _setup_evaluate(p):
    _add_study(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")


def _setup_run(p):
    _add_study(p)
    p.add_argument("--out", type=Path, default=None, help="output folder (default reports/<study>/<run_id>/)")
    p.add_argument("--seed", type=_seed, default=0, help="random seed, recorded in the manifest (default 0)")
    p.add_argument("--fast", action="store_true", help="coarser curves and fewer crank phases (CI)")


#: Subcommands: name -> (help, argument setup, handler).
COMMANDS = {
    "evaluate": ("evaluate the nominal design at crank phase 0", _setup_evaluate, cmd_evaluate),
    "run": ("run the study and write the report", _setup_run, cmd_run),
}


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="topomod", description="Topologically modified cycloid-pin stage of RV reducers.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name, (text, setup, handler) in COMMANDS.items():
        p = sub.add_parser(name, help=text, description=text)
        setup(p)
        p.set_defaults(handler=handler)
    return parser


def main(argv=None) -> int:
    """Entry point of ``topomod``; returns the exit status."""
    try:
        args = build_parser().parse_args(argv)
        args.argv = argv
        return args.handler(args)
    except ModelInputError as exc:
        print(f"topomod: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (FileExistsError, FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        print(f"topomod: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
